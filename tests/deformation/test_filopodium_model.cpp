// SPDX-License-Identifier: GPL-3.0-or-later
// From the geometry module's dense trees to beam trees and back (deformation_module/filopodium_model.h).
#include <gtest/gtest.h>

#include <cmath>

#include "common/error.h"
#include "deformation_module/filopodium_model.h"
#include "deformation_module/rotation.h"
#include "tests/deformation/tet_fixtures.h"
#include "tests/support/expect.h"

using namespace filogen::deformation;

namespace {

constexpr double kLc = 0.05;  // l_c [µm]
constexpr double kExact = 1e-12;

struct Body {
  std::unique_ptr<TetBody> body;
  Eigen::VectorXd x;
  Body() {
    const auto m = filogen::deformation::testing::make_box_mesh(2, 2, 2, Eigen::Vector3d(4, 4, 4), Eigen::Vector3d(-4, -2, -2));
    body = std::make_unique<TetBody>(m.vertices, m.tetrahedra, BodyMaterial{});
    x = body->rest_positions();
  }
};

/// A primary branch of `count` compartments along `dir` from the origin (node ids as the
/// geometry module makes them), optionally a side branch of `side` compartments leaving
/// primary node `at` at `angle`.
FilopodiumNodes tree(int count, const Eigen::Vector3d& dir, int side = 0, int at = 0, double angle = 1.0) {
  FilopodiumNodes f;
  f.filopodium = 3;
  f.base_tetrahedron = 0;
  f.base_barycentric = {0.25, 0.25, 0.25, 0.25};
  f.base_radius_um = 0.2;
  auto add = [&](std::int64_t id, Eigen::Vector3d p, std::int32_t branch, std::int32_t parent) {
    f.id.push_back(id);
    f.position.push_back(p);
    f.radius.push_back(0.2 - 0.1 * f.id.size() / (count + side + 1.0));
    f.branch.push_back(branch);
    f.parent.push_back(parent);
    f.force.push_back(Eigen::Vector3d::Zero());
  };
  const std::int64_t root = std::int64_t{3} << 32;
  add(root, Eigen::Vector3d::Zero(), 0, -1);
  for (int k = 0; k < count; ++k) add(root | (k + 1), dir * kLc * (k + 1), 0, k);
  if (side > 0) {
    const Eigen::Vector3d d2 = exp_map(Eigen::Vector3d(0, 0, angle)) * dir;
    const int mother = at + 1;  // local index of primary node `at`
    for (int k = 0; k < side; ++k)
      add(root | (std::int64_t{1} << 20) | (k + 1), f.position[mother] + d2 * kLc * (k + 1), 1,
          k == 0 ? mother : static_cast<std::int32_t>(f.id.size()) - 1);
  }
  return f;
}

BeamModelSettings settings(double element_um = 0.25) {
  BeamModelSettings s;
  s.element_length_um = element_um;
  s.compartment_um = kLc;
  return s;
}

}  // namespace

TEST(FilopodiumModel, BeamNodesAreBaseStrideNodesAndTipWithRestLengthsSummingToTheBranch) {
  Body b;
  RestFrames rest;
  const auto m = build_beam_model(tree(60, Eigen::Vector3d::UnitX()), {}, rest, *b.body, b.x, settings());
  ASSERT_TRUE(m.has_beam);
  // stride 5: nodes at depth 5, 10, …, 60 (the tip) plus the base.
  EXPECT_EQ(m.body.tree.node_count(), 13);
  double length = 0.0;
  for (const auto& e : m.body.tree.elements()) length += e.rest_length_um;
  EXPECT_NEAR(length, 3.0, kExact);
  // Leaves first: the base is the last beam node.
  EXPECT_EQ(m.beam_node[0], m.body.base_node());
  EXPECT_EQ(m.beam_node[60], 0);
  // Unstrained at the start, and the tree comes back exactly from the beam state.
  EXPECT_LT(m.body.tree.energy(m.body.state), 1e-20);
  std::vector<Eigen::Vector3d> p;
  std::vector<NodeState> st;
  tree_node_states(m, m.body, *b.body, b.x, p, st);
  for (std::size_t i = 0; i < p.size(); ++i) EXPECT_LT((p[i] - m.nodes.position[i]).norm(), 1e-12) << i;
}

TEST(FilopodiumModel, AStrideNodeTooCloseToTheTipIsDropped) {
  Body b;
  RestFrames rest;
  // 61 compartments: node 60 is a stride node one compartment from the tip; it is dropped.
  const auto m = build_beam_model(tree(61, Eigen::Vector3d::UnitX()), {}, rest, *b.body, b.x, settings());
  EXPECT_EQ(m.body.tree.node_count(), 13);
  EXPECT_EQ(m.beam_node[60], -1);
  for (const auto& e : m.body.tree.elements()) EXPECT_GE(e.rest_length_um, 2.5 * kLc - kExact);
}

TEST(FilopodiumModel, InterpolatedNodesFollowABentBeamOnItsArc) {
  Body b;
  RestFrames rest;
  auto m = build_beam_model(tree(60, Eigen::Vector3d::UnitX()), {}, rest, *b.body, b.x, settings(0.5));
  // Bend the beam state into a quarter circle of arc length 3 µm in the x-y plane.
  const double radius = 3.0 / (M_PI / 2);
  std::vector<double> s_of(m.body.tree.node_count());
  for (std::size_t i = 0; i < m.nodes.id.size(); ++i)
    if (m.beam_node[i] >= 0) s_of[m.beam_node[i]] = kLc * static_cast<double>(i);
  auto arc = [&](double s) { return Eigen::Vector3d(radius * std::sin(s / radius), radius * (1 - std::cos(s / radius)), 0); };
  for (int k = 0; k < m.body.tree.node_count(); ++k) {
    m.body.state.position[k] = arc(s_of[k]);
    m.body.state.rotation[k] = exp_map(Eigen::Vector3d(0, 0, s_of[k] / radius)) * m.body.state.rotation[k];
  }
  std::vector<Eigen::Vector3d> p;
  std::vector<NodeState> st;
  tree_node_states(m, m.body, *b.body, b.x, p, st);
  // Cubic Hermite between nodes 0.5 µm apart on a 1.9 µm radius: within 1e-4 µm of the arc.
  for (std::size_t i = 0; i < p.size(); ++i) EXPECT_NEAR((p[i] - Eigen::Vector3d(0, radius, 0)).norm(), radius, 1e-4) << i;
}

TEST(FilopodiumModel, PersistingNodesKeepTheirStateAndNewNodesInheritTheirParents) {
  Body b;
  RestFrames rest;
  const auto f = tree(30, Eigen::Vector3d::UnitY());
  std::unordered_map<std::int64_t, NodeState> previous;
  const Eigen::Matrix3d R = frame_from_direction(Eigen::Vector3d::UnitY(), Eigen::Vector3d(0.3, 0, 1));
  for (int k = 0; k <= 20; ++k) {
    NodeState s;
    s.rotation = R;
    s.velocity << 0.1 * k, 0, 0, 0, 0, 0.01;
    previous[f.id[k]] = s;
  }
  const auto m = build_beam_model(f, previous, rest, *b.body, b.x, settings());
  std::vector<Eigen::Vector3d> p;
  std::vector<NodeState> st;
  tree_node_states(m, m.body, *b.body, b.x, p, st);
  EXPECT_LT((st[20].rotation - R).norm(), kExact);        // a beam node (depth 20) that persisted
  EXPECT_NEAR(st[20].velocity(0), 2.0, kExact);
  EXPECT_LT((st[30].rotation - R).norm(), kExact);        // the new tip inherits the frame
  EXPECT_NEAR(st[30].velocity(0), 2.0, kExact);           // … and its parent's velocity
  // The base's rest rotation was recorded relative to its tetrahedron.
  ASSERT_TRUE(rest.base.count(3));
  EXPECT_LT((rest.base.at(3) - R).norm(), 1e-9);          // the rest body's tetrahedron has R = I
}

TEST(FilopodiumModel, ANewSideBranchStartsUnstrainedAndKeepsItsRestAngle) {
  Body b;
  RestFrames rest;
  const auto f = tree(40, Eigen::Vector3d::UnitX(), 20, 19, 60.0 * M_PI / 180);
  const auto m = build_beam_model(f, {}, rest, *b.body, b.x, settings());
  EXPECT_LT(m.body.tree.energy(m.body.state), 1e-18);
  ASSERT_TRUE(rest.branch.count({3, 1}));
  EXPECT_NEAR(log_map(rest.branch.at({3, 1})).norm(), 60.0 * M_PI / 180, 1e-9);
  // Next step the geometry has bent the daughter to 80°: the rest angle stays 60°, so the
  // daughter is now strained.
  const auto f2 = tree(40, Eigen::Vector3d::UnitX(), 20, 19, 80.0 * M_PI / 180);
  const auto m2 = build_beam_model(f2, {}, rest, *b.body, b.x, settings());
  EXPECT_GT(m2.body.tree.energy(m2.body.state), 1e-6);
}

TEST(FilopodiumModel, AChildBeforeItsParentIsRejected) {
  Body b;
  RestFrames rest;
  auto f = tree(5, Eigen::Vector3d::UnitX());
  f.parent[2] = 4;
  try {
    build_beam_model(f, {}, rest, *b.body, b.x, settings());
    FAIL() << "accepted";
  } catch (const filogen::InputError& e) {
    EXPECT_CONTAINS(e.what(), "parents must come first");
  }
}
