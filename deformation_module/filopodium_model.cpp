// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/filopodium_model.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "deformation_module/rotation.h"

namespace filogen::deformation {
namespace {

/// Shortest beam element at a branch tip, in compartments (see build_beam_model).
constexpr double kMinElementCompartments = 1.5;

Eigen::Matrix3d slerp(const Eigen::Matrix3d& A, const Eigen::Matrix3d& B, double t) {
  return exp_map(t * log_map(B * A.transpose())) * A;
}

}  // namespace

BeamModel build_beam_model(const FilopodiumNodes& nodes, const std::unordered_map<std::int64_t, NodeState>& previous,
                           RestFrames& rest, const TetBody& cell, const Eigen::VectorXd& x,
                           const BeamModelSettings& settings) {
  BeamModel model;
  model.nodes = nodes;
  const std::size_t n = nodes.id.size();
  if (n == 0 || nodes.parent[0] != -1)
    throw InputError("filopodium " + std::to_string(nodes.filopodium) + ": its first node is not a base");
  const double lc = settings.compartment_um;
  const int stride = std::max(1, static_cast<int>(std::lround(settings.element_length_um / lc)));

  // Children, depth within the own branch, and whether a node is a branch point or a tip.
  std::vector<std::vector<std::int32_t>> children(n);
  for (std::size_t i = 1; i < n; ++i) {
    const auto p = nodes.parent[i];
    if (p < 0 || static_cast<std::size_t>(p) >= i)
      throw InputError("filopodium " + std::to_string(nodes.filopodium) + ": node " + std::to_string(nodes.id[i]) +
                       " has parent index " + std::to_string(p) + " (parents must come first)");
    children[static_cast<std::size_t>(p)].push_back(static_cast<std::int32_t>(i));
  }
  std::vector<int> depth(n, 0);        // 1 for the first node of a branch
  std::vector<char> tip(n, 0), branch_point(n, 0), first_of_side_branch(n, 0);
  for (std::size_t i = 1; i < n; ++i) {
    const auto p = static_cast<std::size_t>(nodes.parent[i]);
    const bool same_branch = p != 0 && nodes.branch[p] == nodes.branch[i];
    depth[i] = same_branch ? depth[p] + 1 : 1;
    if (!same_branch && p != 0) {
      branch_point[p] = 1;
      first_of_side_branch[i] = 1;
    }
    if (!same_branch && p == 0 && nodes.branch[i] != 0) first_of_side_branch[i] = 1;  // defensive
  }
  for (std::size_t i = 1; i < n; ++i) {
    bool has_same = false;
    for (auto c : children[i]) has_same |= nodes.branch[static_cast<std::size_t>(c)] == nodes.branch[i];
    tip[i] = !has_same;
  }
  // Rest arc length from the base.
  std::vector<double> s(n, 0.0);
  for (std::size_t i = 1; i < n; ++i) {
    const auto p = static_cast<std::size_t>(nodes.parent[i]);
    s[i] = s[p] + (tip[i] ? std::max((nodes.position[i] - nodes.position[p]).norm(), 1e-3 * lc) : lc);
  }
  // Distance (in compartments) to the own branch's tip, for the merge rule.
  std::vector<int> to_tip(n, 0);
  for (std::size_t i = n; i-- > 1;) {
    int best = 0;
    for (auto c : children[i])
      if (nodes.branch[static_cast<std::size_t>(c)] == nodes.branch[i]) best = to_tip[static_cast<std::size_t>(c)] + 1;
    to_tip[i] = best;
  }
  std::vector<char> selected(n, 0);
  selected[0] = 1;
  for (std::size_t i = 1; i < n; ++i) {
    const bool stride_node = depth[i] % stride == 0 && 2 * to_tip[i] >= stride;
    selected[i] = tip[i] || branch_point[i] || stride_node;
  }
  // A tip closer than kMinElementCompartments to its last beam node (a side branch one
  // compartment long, a tip segment of a few nm) would make an element far shorter than its
  // radius, no longer a beam and numerically wild: it and the nodes before it ride rigidly on
  // that beam node instead.
  std::vector<std::int32_t> rides_on(n, -1);  // tree node index of the carrier
  for (std::size_t i = 1; i < n; ++i) {
    if (!selected[i] || !tip[i] || branch_point[i]) continue;
    std::size_t a = static_cast<std::size_t>(nodes.parent[i]);
    while (!selected[a]) a = static_cast<std::size_t>(nodes.parent[a]);
    if (s[i] - s[a] >= kMinElementCompartments * lc) continue;
    selected[i] = 0;
    for (std::size_t k = i; k != a; k = static_cast<std::size_t>(nodes.parent[k])) rides_on[k] = static_cast<std::int32_t>(a);
  }

  // ---- frames of the tree nodes at the start of the step -----------------------------------
  std::vector<Eigen::Matrix3d> frame(n);
  std::vector<Eigen::Matrix<double, 6, 1>> velocity(n, Eigen::Matrix<double, 6, 1>::Zero());
  auto known = [&](std::size_t i) { return previous.find(nodes.id[i]); };
  const Eigen::Matrix3d R_tet = cell.rotation(x, nodes.base_tetrahedron);
  // The base.
  if (auto it = known(0); it != previous.end()) {
    frame[0] = it->second.rotation;
    velocity[0] = it->second.velocity;
  } else if (auto r = rest.base.find(nodes.filopodium); r != rest.base.end()) {
    frame[0] = R_tet * r->second;
  } else {
    Eigen::Vector3d dir = n > 1 ? (nodes.position[1] - nodes.position[0]).eval() : Eigen::Vector3d::UnitX();
    if (dir.norm() < 1e-12) dir = Eigen::Vector3d::UnitX();
    frame[0] = frame_from_direction(dir.normalized());
  }
  if (!rest.base.count(nodes.filopodium)) rest.base[nodes.filopodium] = R_tet.transpose() * frame[0];
  std::vector<Eigen::Matrix3d> offset(n, Eigen::Matrix3d::Identity());  // Q_a of the element ending at node i
  for (std::size_t i = 1; i < n; ++i) {
    const auto p = static_cast<std::size_t>(nodes.parent[i]);
    if (first_of_side_branch[i]) {
      const auto key = std::make_pair(nodes.filopodium, nodes.branch[i]);
      auto r = rest.branch.find(key);
      if (r == rest.branch.end()) {
        // A new side branch: its rest frame is its mother's frame turned onto its first segment.
        const Eigen::Matrix3d& Rm = frame[p];
        Eigen::Vector3d dir = nodes.position[i] - nodes.position[p];
        if (dir.norm() < 1e-12) dir = Rm.col(0);
        const Eigen::Matrix3d Rd = rotation_between(Rm.col(0), dir.normalized()) * Rm;
        r = rest.branch.emplace(key, Rm.transpose() * Rd).first;
      }
      offset[i] = r->second;
    }
    if (auto it = known(i); it != previous.end()) {
      frame[i] = it->second.rotation;
      velocity[i] = it->second.velocity;
    } else {
      frame[i] = frame[p] * offset[i];
      velocity[i] = velocity[p];
    }
  }

  // ---- beam nodes, numbered leaves-first (every parent after its children) -----------------------
  std::vector<std::int32_t> order;  // selected tree nodes in file order (parents first)
  for (std::size_t i = 0; i < n; ++i)
    if (selected[i]) order.push_back(static_cast<std::int32_t>(i));
  const auto count = static_cast<std::int32_t>(order.size());
  model.beam_node.assign(n, -1);
  for (std::int32_t k = 0; k < count; ++k) model.beam_node[static_cast<std::size_t>(order[static_cast<std::size_t>(k)])] = count - 1 - k;
  model.element.assign(n, -1);
  model.parameter.assign(n, 0.0);
  model.body.id = nodes.filopodium;
  model.body.base.tetrahedron = nodes.base_tetrahedron;
  model.body.base.barycentric = nodes.base_barycentric;
  model.body.base.rest_rotation = rest.base[nodes.filopodium];
  model.body.base_radius_um = nodes.base_radius_um;
  // Riders keep their offset and frame in their carrier's frame (the base's for a filopodium
  // without elements, which then moves rigidly with its tetrahedron).
  model.carrier.assign(n, -1);
  model.offset.assign(n, Eigen::Vector3d::Zero());
  model.relative_frame.assign(n, Eigen::Matrix3d::Identity());
  for (std::size_t i = 1; i < n; ++i) {
    const std::size_t a = count < 2 ? 0 : (rides_on[i] >= 0 ? static_cast<std::size_t>(rides_on[i]) : SIZE_MAX);
    if (a == SIZE_MAX) continue;
    model.carrier[i] = static_cast<std::int32_t>(a);
    model.offset[i] = frame[a].transpose() * (nodes.position[i] - nodes.position[a]);
    model.relative_frame[i] = frame[a].transpose() * frame[i];
  }
  if (count < 2) return model;  // a base alone (and its riders): it moves with the body

  std::vector<BeamElement> elements;
  for (std::size_t i = 1; i < n; ++i) {
    if (!selected[i]) continue;
    // Walk up to the previous selected node; the nodes passed lie on this element.
    std::vector<std::size_t> inside;
    std::size_t a = static_cast<std::size_t>(nodes.parent[i]);
    while (!selected[a]) {
      inside.push_back(a);
      a = static_cast<std::size_t>(nodes.parent[a]);
    }
    // The element's first tree node (child of `a` on this path) tells whether it starts a side branch.
    const std::size_t first = inside.empty() ? i : inside.back();
    const bool side_start = first_of_side_branch[first];
    BeamElement e;
    e.a = model.beam_node[a];
    e.b = model.beam_node[i];
    e.radius_um = 0.5 * (nodes.radius[a] + nodes.radius[i]);
    e.rest_length_um = s[i] - s[a];
    if (side_start) e.rest_offset_a = offset[first];
    const auto index = static_cast<std::int32_t>(elements.size());
    for (auto k : inside) {
      model.element[k] = index;
      model.parameter[k] = (s[k] - s[a]) / (s[i] - s[a]);
    }
    elements.push_back(e);
  }
  model.has_beam = true;
  model.body.tree = BeamTree(count, elements, settings.material);
  model.body.state.position.resize(static_cast<std::size_t>(count));
  model.body.state.rotation.resize(static_cast<std::size_t>(count));
  model.body.velocity = Eigen::VectorXd::Zero(6 * count);
  model.body.external = Eigen::VectorXd::Zero(6 * count);
  for (std::size_t i = 0; i < n; ++i) {
    const auto b = model.beam_node[i];
    if (b < 0) continue;
    model.body.state.position[static_cast<std::size_t>(b)] = nodes.position[i];
    model.body.state.rotation[static_cast<std::size_t>(b)] = frame[i];
    model.body.velocity.segment<6>(6 * b) = velocity[i];
  }
  // Tip forces (and any node force) go to the beam node the tree node belongs to, or are split
  // between the ends of its element.
  for (std::size_t i = 0; i < n; ++i) {
    if (nodes.force[i].squaredNorm() == 0.0) continue;
    if (model.beam_node[i] >= 0) {
      model.body.external.segment<3>(6 * model.beam_node[i]) += nodes.force[i];
    } else if (model.carrier[i] >= 0) {  // a rider: the force and its moment on the carrier
      const auto c = model.beam_node[static_cast<std::size_t>(model.carrier[i])];
      model.body.external.segment<3>(6 * c) += nodes.force[i];
      model.body.external.segment<3>(6 * c + 3) +=
          (nodes.position[i] - nodes.position[static_cast<std::size_t>(model.carrier[i])]).cross(nodes.force[i]);
    } else {
      const auto& e = elements[static_cast<std::size_t>(model.element[i])];
      const double t = model.parameter[i];
      model.body.external.segment<3>(6 * e.a) += (1.0 - t) * nodes.force[i];
      model.body.external.segment<3>(6 * e.b) += t * nodes.force[i];
    }
  }
  return model;
}

void tree_node_states(const BeamModel& model, const FilopodiumBody& body, const TetBody& cell, const Eigen::VectorXd& x,
                      std::vector<Eigen::Vector3d>& position, std::vector<NodeState>& state) {
  const std::size_t n = model.nodes.id.size();
  position.resize(n);
  state.resize(n);
  if (!model.has_beam) {
    const Eigen::Vector3d r = body.base.position(cell, x);
    const Eigen::Matrix3d R = body.base.rotation(cell, x);
    for (std::size_t i = 0; i < n; ++i) {
      position[i] = r + R * model.offset[i];
      state[i].rotation = R * model.relative_frame[i];
      state[i].velocity.setZero();
    }
    return;
  }
  const auto& elements = body.tree.elements();
  for (std::size_t i = 0; i < n; ++i) {
    if (model.carrier[i] >= 0) {
      const auto c = static_cast<std::size_t>(model.beam_node[static_cast<std::size_t>(model.carrier[i])]);
      const Eigen::Matrix3d& Rc = body.state.rotation[c];
      const Eigen::Vector3d arm = Rc * model.offset[i];
      position[i] = body.state.position[c] + arm;
      state[i].rotation = Rc * model.relative_frame[i];
      const Eigen::Matrix<double, 6, 1> vc = body.velocity.segment<6>(6 * static_cast<Eigen::Index>(c));
      state[i].velocity.head<3>() = vc.head<3>() + vc.tail<3>().cross(arm);
      state[i].velocity.tail<3>() = vc.tail<3>();
      continue;
    }
    const auto b = model.beam_node[i];
    if (b >= 0) {
      position[i] = body.state.position[static_cast<std::size_t>(b)];
      state[i].rotation = body.state.rotation[static_cast<std::size_t>(b)];
      state[i].velocity = body.velocity.segment<6>(6 * b);
      continue;
    }
    const BeamElement& e = elements[static_cast<std::size_t>(model.element[i])];
    const double t = model.parameter[i];
    const Eigen::Vector3d xa = body.state.position[static_cast<std::size_t>(e.a)];
    const Eigen::Vector3d xb = body.state.position[static_cast<std::size_t>(e.b)];
    const Eigen::Matrix3d Fa = body.state.rotation[static_cast<std::size_t>(e.a)] * e.rest_offset_a;
    const Eigen::Matrix3d Fb = body.state.rotation[static_cast<std::size_t>(e.b)] * e.rest_offset_b;
    const double L = (xb - xa).norm();
    const double h00 = 2 * t * t * t - 3 * t * t + 1, h10 = t * t * t - 2 * t * t + t;
    const double h01 = -2 * t * t * t + 3 * t * t, h11 = t * t * t - t * t;
    position[i] = h00 * xa + h10 * L * Fa.col(0) + h01 * xb + h11 * L * Fb.col(0);
    state[i].rotation = slerp(Fa, Fb, t);
    state[i].velocity = (1.0 - t) * body.velocity.segment<6>(6 * e.a) + t * body.velocity.segment<6>(6 * e.b);
  }
}

}  // namespace filogen::deformation
