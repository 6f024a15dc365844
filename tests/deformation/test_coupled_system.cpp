// SPDX-License-Identifier: GPL-3.0-or-later
// Implicit Euler, base coupling and the hard cases of issue #4 (items 7 and 8).
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include <cmath>

#include "common/error.h"
#include "deformation_module/coupled_system.h"
#include "deformation_module/implicit_euler.h"
#include "deformation_module/rotation.h"
#include "tests/deformation/tet_fixtures.h"

using namespace filogen::deformation;
using filogen::deformation::testing::make_box_mesh;

namespace {

constexpr double kMachineTolerance = 1e-12;  // 200 steps of rounding

/// One spring–mass DoF through implicit_euler_system.
struct Oscillator {
  double m, k, x, v;
  void step(double h, const RayleighDamping& d = {}) {
    LinearizedObject o;
    o.mass = Eigen::VectorXd::Constant(1, m);
    o.drag = Eigen::VectorXd::Zero(1);
    o.K.resize(1, 1);
    o.K.insert(0, 0) = k;
    o.K.makeCompressed();
    o.g = Eigen::VectorXd::Constant(1, k * x);
    o.f = Eigen::VectorXd::Zero(1);
    Eigen::SparseMatrix<double> A;
    Eigen::VectorXd b;
    implicit_euler_system(o, Eigen::VectorXd::Constant(1, v), h, d, &A, b);
    const double dv = b(0) / A.coeff(0, 0);
    v += dv;
    x += h * v;
  }
  double energy() const { return 0.5 * m * v * v + 0.5 * k * x * x; }
};

}  // namespace

TEST(ImplicitEuler, SpringMassFollowsTheRecurrenceToMachinePrecision) {
  // x¹ = (x⁰ + h v⁰)/(1 + h²ω²), v¹ = (v⁰ − hω² x⁰)/(1 + h²ω²).
  Oscillator o{2.0, 50.0, 0.3, -1.0};
  double x = o.x, v = o.v;
  const double h = 0.05, w2 = o.k / o.m;
  for (int n = 0; n < 200; ++n) {
    o.step(h);
    const double x1 = (x + h * v) / (1 + h * h * w2), v1 = (v - h * w2 * x) / (1 + h * h * w2);
    x = x1;
    v = v1;
    ASSERT_NEAR(o.x, x, kMachineTolerance * (std::abs(x) + 1e-300) + 1e-300) << n;
    ASSERT_NEAR(o.v, v, kMachineTolerance * (std::abs(v) + 1e-300) + 1e-300) << n;
  }
}

TEST(ImplicitEuler, UndampedEnergyDropsByOneOverOnePlusOmegaSquaredHSquaredPerStep) {
  for (double h_omega : {0.01, 0.3, 1.0, 10.0, 1e4}) {  // 1e4: h·ω ≫ 1 stays stable
    Oscillator o{1.0, 4.0, 1.0, 0.5};
    const double h = h_omega / 2.0;
    for (int n = 0; n < 5; ++n) {
      const double e0 = o.energy();
      o.step(h);
      EXPECT_NEAR(o.energy() / e0, 1.0 / (1.0 + h_omega * h_omega), 1e-12) << h_omega;
    }
    EXPECT_TRUE(std::isfinite(o.x));
  }
}

namespace {

BeamMaterial filopodium_material(double E = 1e3) {
  BeamMaterial m;
  m.young_modulus_pn_per_um2 = E;
  m.poisson = 0.45;
  return m;
}

/// A straight filopodium of n elements from `base` along `dir`, numbered leaves-first (the
/// base is the last node, the tip node 0).
FilopodiumBody straight_filopodium(const Eigen::Vector3d& base, const Eigen::Vector3d& dir, int n, double length,
                                   double radius, const BeamMaterial& m, std::int32_t tet,
                                   const TetBody& body, const Eigen::VectorXd& x) {
  FilopodiumBody f;
  std::vector<BeamElement> e;
  for (int i = 0; i < n; ++i) e.push_back({i + 1, i, radius, length / n});
  f.tree = BeamTree(n + 1, e, m);
  const Eigen::Matrix3d R = frame_from_direction(dir.normalized());
  for (int i = 0; i <= n; ++i) {
    f.state.position.push_back(base + dir.normalized() * length * (n - i) / n);
    f.state.rotation.push_back(R);
  }
  f.velocity = Eigen::VectorXd::Zero(6 * (n + 1));
  f.external = Eigen::VectorXd::Zero(6 * (n + 1));
  f.base.tetrahedron = tet;
  // Barycentric coordinates of `base` in the tetrahedron.
  const auto& t = body.tetrahedra()[tet];
  Eigen::Matrix3d D;
  for (int c = 0; c < 3; ++c) D.col(c) = x.segment<3>(3 * t[c + 1]) - x.segment<3>(3 * t[0]);
  const Eigen::Vector3d l = D.inverse() * (base - x.segment<3>(3 * t[0]));
  f.base.barycentric = {1 - l.sum(), l(0), l(1), l(2)};
  f.base.rest_rotation = body.rotation(x, tet).transpose() * R;
  f.base_radius_um = radius;
  return f;
}

/// The tetrahedron whose centroid is nearest to p.
std::int32_t nearest_tet(const TetBody& body, const Eigen::VectorXd& x, const Eigen::Vector3d& p) {
  std::int32_t best = 0;
  double d = 1e300;
  for (std::int32_t t = 0; t < body.tetrahedron_count(); ++t) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (auto v : body.tetrahedra()[t]) c += 0.25 * x.segment<3>(3 * v);
    if ((c - p).norm() < d) {
      d = (c - p).norm();
      best = t;
    }
  }
  return best;
}

Handle hold_everything(const TetBody& body, const Eigen::VectorXd& x, double k) {
  Handle h;
  for (int i = 0; i < body.vertex_count(); ++i) {
    h.vertices.push_back(i);
    h.targets.push_back(x.segment<3>(3 * i));
  }
  h.stiffness_pn_per_um = k;
  return h;
}

Eigen::Vector3d tet_centroid(const TetBody& body, const Eigen::VectorXd& x, std::int32_t t) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (auto v : body.tetrahedra()[t]) c += 0.25 * x.segment<3>(3 * v);
  return c;
}

struct Scene {
  std::unique_ptr<TetBody> body;
  Eigen::VectorXd x;
  explicit Scene(double E = 5e4, double nu = 0.4, int cells = 4) {
    const auto mesh = make_box_mesh(cells, cells, cells / 2, Eigen::Vector3d(8, 8, 4), Eigen::Vector3d(-4, -4, -2));
    BodyMaterial m;
    m.young_modulus_pn_per_um2 = E;
    m.poisson = nu;
    body = std::make_unique<TetBody>(mesh.vertices, mesh.tetrahedra, m);
    x = body->rest_positions();
  }
};

}  // namespace

TEST(CoupledSystem, QuasiStaticTipDeflectionOnAStiffBodyIsTheCantilevers) {
  Scene s(1e9, 0.3);
  const Eigen::Vector3d surface_point(0.0, 0.0, 2.0);
  const auto tet = nearest_tet(*s.body, s.x, surface_point - Eigen::Vector3d(0, 0, 0.3));
  const Eigen::Vector3d base = tet_centroid(*s.body, s.x, tet);
  const double L = 3.0, r = 0.1, F = 2e-4;
  const BeamMaterial m = filopodium_material();
  auto f = straight_filopodium(base, Eigen::Vector3d::UnitZ(), 12, L, r, m, tet, *s.body, s.x);
  f.external(0) = F;  // tip force along x
  CouplingSettings cs;
  cs.step_s = 1.0;
  cs.damping = {0.1, 0.0};
  cs.tolerance_um = 1e-9;
  CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {f}, cs);
  const Handle hold = hold_everything(*s.body, s.x, 1e9);
  for (int n = 0; n < 30; ++n) sys.step(Eigen::VectorXd::Zero(s.x.size()), hold);
  const auto& out = sys.filopodia()[0];
  const double I = M_PI * std::pow(r, 4) / 4, A = M_PI * r * r;
  const double expected = F * L * L * L / (3 * m.young_modulus_pn_per_um2 * I) + F * L / (m.shear_correction() * m.shear_modulus() * A);
  EXPECT_NEAR((out.state.position[0] - base).x() / expected, 1.0, 1e-3);
  EXPECT_LT((out.state.position[out.base_node()] - base).norm(), 1e-6);
}

TEST(CoupledSystem, CoupledBaseStaysOnItsMappedPointWhileTheBodyMovesAndTurns) {
  Scene s;
  const auto tet = nearest_tet(*s.body, s.x, Eigen::Vector3d(3.5, 0, 0));
  const Eigen::Vector3d base = tet_centroid(*s.body, s.x, tet);
  auto f = straight_filopodium(base, Eigen::Vector3d::UnitX(), 8, 4.0, 0.2, filopodium_material(), tet, *s.body, s.x);
  f.external.segment<3>(0) = Eigen::Vector3d(0, 2.0, 1.0);
  CouplingSettings cs;
  cs.step_s = 0.5;
  cs.damping = {0.1, 0.1};
  cs.tolerance_um = 1e-5;
  CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {f}, cs);
  // Drive the whole body through a translation and a 60° turn with a handle on all vertices.
  Handle h = hold_everything(*s.body, s.x, 1e4);
  for (int n = 1; n <= 20; ++n) {
    const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(0, 0, M_PI / 3 * n / 20));
    for (std::size_t i = 0; i < h.vertices.size(); ++i)
      h.targets[i] = R * s.body->rest_vertices()[i] + Eigen::Vector3d(0.1 * n, 0, 0);
    const CouplingReport rep = sys.step(Eigen::VectorXd::Zero(s.x.size()), h);
    EXPECT_TRUE(rep.converged);
    EXPECT_LT(rep.violation_um, 1e-3) << n;   // linearization error of one step, µm
    EXPECT_LT(rep.violation_rad, 1e-3) << n;
  }
  const auto& out = sys.filopodia()[0];
  const Eigen::Vector3d r = out.base.position(*s.body, sys.body_positions());
  EXPECT_LT((out.state.position[out.base_node()] - r).norm(), 1e-3);
  // The filopodium turned with the body: its base frame is the tetrahedron's rotation times Ω.
  const Eigen::Matrix3d Rr = out.base.rotation(*s.body, sys.body_positions());
  EXPECT_LT(log_map(Rr * out.state.rotation[out.base_node()].transpose()).norm(), 1e-3);
}

namespace {

/// A scene with `count` filopodia of `branches` straight branches each on the box's side faces.
struct Crowd {
  Scene s;
  std::vector<FilopodiumBody> filopodia;
  Crowd(int count, int branches, double E_body, double E_filo, double nu = 0.4) : s(E_body, nu) {
    for (int k = 0; k < count; ++k) {
      const double a = 2 * M_PI * k / count;
      const Eigen::Vector3d dir(std::cos(a), std::sin(a), 0.0);
      const auto tet = nearest_tet(*s.body, s.x, 3.6 * dir / std::max(std::abs(dir.x()), std::abs(dir.y())) * 0.95);
      const Eigen::Vector3d base = tet_centroid(*s.body, s.x, tet);
      // Primary: 6 elements, nodes 0..6 with the base last; side branches of 2 elements leave
      // primary nodes, numbered before everything (leaves-first order is kept by putting each
      // branch's nodes before its mother node's index range).
      const int nb = std::max(0, branches - 1);
      const int side_nodes = 2 * nb, primary = 6;
      const int n = side_nodes + primary + 1;
      const BeamMaterial m = filopodium_material(E_filo);
      std::vector<BeamElement> e;
      FilopodiumBody f;
      f.state.position.resize(n);
      f.state.rotation.resize(n);
      const Eigen::Matrix3d R = frame_from_direction(dir);
      // Primary nodes side_nodes .. n-1 (tip first), base n-1.
      for (int i = 0; i <= primary; ++i) {
        const int node = side_nodes + i;
        f.state.position[node] = base + dir * 0.5 * (primary - i);
        f.state.rotation[node] = R;
        if (i < primary) e.push_back({node + 1, node, 0.15, 0.5});
      }
      for (int j = 0; j < nb; ++j) {
        const int mother = side_nodes + 1 + (j % (primary - 1));  // a primary node (not the tip)
        const Eigen::Matrix3d Q = exp_map(Eigen::Vector3d(0, 0, (j % 2 ? 1 : -1) * 1.0));
        const Eigen::Matrix3d Rd = R * Q;
        const int n1 = 2 * j + 1, n0 = 2 * j;  // n1 next to the mother, n0 the tip
        f.state.position[n1] = f.state.position[mother] + 0.4 * Rd.col(0);
        f.state.position[n0] = f.state.position[mother] + 0.8 * Rd.col(0);
        f.state.rotation[n1] = f.state.rotation[n0] = Rd;
        BeamElement first{mother, n1, 0.08, 0.4};
        first.rest_offset_a = Q;
        e.push_back(first);
        e.push_back({n1, n0, 0.08, 0.4});
      }
      f.tree = BeamTree(n, e, m);
      f.velocity = Eigen::VectorXd::Zero(6 * n);
      f.external = Eigen::VectorXd::Zero(6 * n);
      f.external.segment<3>(6 * side_nodes) = 1.0 * R.col(1);  // primary tip
      for (int j = 0; j < nb; ++j) f.external.segment<3>(6 * 2 * j) = 0.5 * R.col(2);
      f.base.tetrahedron = tet;
      const auto& t = s.body->tetrahedra()[tet];
      Eigen::Matrix3d D;
      for (int c = 0; c < 3; ++c) D.col(c) = s.x.segment<3>(3 * t[c + 1]) - s.x.segment<3>(3 * t[0]);
      const Eigen::Vector3d l = D.inverse() * (base - s.x.segment<3>(3 * t[0]));
      f.base.barycentric = {1 - l.sum(), l(0), l(1), l(2)};
      f.base.rest_rotation = s.body->rotation(s.x, tet).transpose() * R;
      f.base_radius_um = 0.15;
      f.id = k + 1;
      filopodia.push_back(f);
    }
  }
};

void expect_sane(const CoupledSystem& sys, const TetBody& body, double energy_bound) {
  EXPECT_TRUE(sys.body_positions().allFinite());
  EXPECT_EQ(body.inverted_count(sys.body_positions()), 0);
  for (const auto& f : sys.filopodia())
    for (const auto& p : f.state.position) ASSERT_TRUE(p.allFinite());
  const double e = sys.elastic_energy();
  EXPECT_TRUE(std::isfinite(e));
  EXPECT_LT(e, energy_bound);
}

/// Runs `steps` steps of h with random surface-like forces on the body and a handle at rest.
void run(CoupledSystem& sys, const TetBody& body, const Eigen::VectorXd& x, int steps, double body_force_pn) {
  const Handle hold = [&] {
    Handle h;
    for (int i = 0; i < body.vertex_count(); i += 7) {
      h.vertices.push_back(i);
      h.targets.push_back(x.segment<3>(3 * i));
    }
    h.stiffness_pn_per_um = 1e4;
    return h;
  }();
  Eigen::VectorXd f0 = Eigen::VectorXd::Zero(x.size());
  for (int i = 0; i < body.vertex_count(); ++i) f0(3 * i + (i % 3)) = (i % 2 ? 1 : -1) * body_force_pn;
  const IntegrationReport r = sys.integrate(steps * sys.settings().step_s,
                                            [&](double, const Eigen::VectorXd&, Eigen::VectorXd& f, Handle&) { f = f0; }, hold);
  EXPECT_TRUE(r.converged);
}

/// A coupled system of the crowd with nominal step h and the damping used throughout.
CoupledSystem damped_system(const Crowd& c, double h) {
  CouplingSettings cs;
  cs.step_s = h;
  cs.damping = {0.1, 0.1};
  return CoupledSystem(*c.s.body, c.s.x, Eigen::VectorXd::Zero(c.s.x.size()), c.filopodia, cs);
}

}  // namespace

TEST(CoupledSystemHardCases, HugeStepsAreStable) {
  // h·ω ≫ 1 for every elastic mode: one step of 20 s (a whole ΔT) and steps of 100 s.
  for (double h : {20.0, 100.0}) {
    Crowd c(6, 2, 5e4, 1e3);
    CoupledSystem sys = damped_system(c, h);
    run(sys, *c.s.body, c.s.x, 5, 10.0);
    expect_sane(sys, *c.s.body, 1e3);
  }
}

TEST(CoupledSystemHardCases, StiffnessContrastOf50To1AndMore) {
  for (double contrast : {50.0, 1e3, 1e5}) {
    Crowd c(4, 1, 1e3 * contrast, 1e3);
    CoupledSystem sys = damped_system(c, 0.5);
    run(sys, *c.s.body, c.s.x, 10, 1.0);
    expect_sane(sys, *c.s.body, 1e3);
  }
}

TEST(CoupledSystemHardCases, NearlyIncompressibleBody) {
  for (double nu : {0.49, 0.499}) {
    Crowd c(4, 1, 5e4, 1e3, nu);
    CoupledSystem sys = damped_system(c, 1.0);
    run(sys, *c.s.body, c.s.x, 10, 50.0);
    expect_sane(sys, *c.s.body, 1e3);
  }
}

TEST(CoupledSystemHardCases, FiftyFilopodiaWithFiveBranchesEach) {
  Crowd c(50, 5, 5e4, 1e3);
  CoupledSystem sys = damped_system(c, 1.0);
  run(sys, *c.s.body, c.s.x, 5, 1.0);
  expect_sane(sys, *c.s.body, 1e4);
}

TEST(CoupledSystemHardCases, ANinetyDegreeTurnInOneStep) {
  Crowd c(6, 2, 5e4, 1e3);
  CoupledSystem sys = damped_system(c, 5.0);
  // The handle turns by 90° within one step of 5 s (then holds for three more).
  const Handle h = hold_everything(*c.s.body, c.s.x, 1e4);
  const Eigen::Vector3d axis = Eigen::Vector3d::UnitX();
  const IntegrationReport r = sys.integrate(
      20.0,
      [&](double s, const Eigen::VectorXd&, Eigen::VectorXd& f, Handle& hd) {
        f.setZero(c.s.x.size());
        const Eigen::Matrix3d Rs = exp_map(std::min(1.0, 4.0 * s) * M_PI / 2 * axis);
        for (std::size_t i = 0; i < hd.vertices.size(); ++i) hd.targets[i] = Rs * c.s.body->rest_vertices()[i];
      },
      h);
  RecordProperty("rejected_steps", static_cast<int>(r.rejected_steps));
  const Eigen::Matrix3d R = exp_map(M_PI / 2 * axis);
  expect_sane(sys, *c.s.body, 1e4);
  // The body ends turned by 90° and the filopodia went with it.
  for (const auto& f : sys.filopodia()) {
    const Eigen::Matrix3d Rr = f.base.rotation(*c.s.body, sys.body_positions());
    EXPECT_LT(log_map(Rr * f.state.rotation[f.base_node()].transpose()).norm(), 1e-2);
  }
  EXPECT_LT(log_map(c.s.body->rotation(sys.body_positions(), 0) * R.transpose()).norm(), 1e-2);
}

TEST(CoupledSystemHardCases, VeryThinLongFilopodium) {
  // L/r = 1000: a 50 µm filopodium of radius 50 nm in 100 elements under a tip force.
  Scene s;
  const auto tet = nearest_tet(*s.body, s.x, Eigen::Vector3d(3.6, 0, 0));
  const Eigen::Vector3d base = tet_centroid(*s.body, s.x, tet);
  auto f = straight_filopodium(base, Eigen::Vector3d::UnitX(), 100, 50.0, 0.05, filopodium_material(), tet, *s.body, s.x);
  f.external.segment<3>(0) = Eigen::Vector3d(0, 0.05, 0);
  CouplingSettings cs;
  cs.step_s = 1.0;
  cs.damping = {0.1, 0.1};
  CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {f}, cs);
  const Handle hold = hold_everything(*s.body, s.x, 1e5);
  sys.integrate(10.0, [](double, const Eigen::VectorXd& x, Eigen::VectorXd& f, Handle&) { f.setZero(x.size()); }, hold);
  expect_sane(sys, *s.body, 1e3);
  // P L²/EI ≈ 2.5e4: the filopodium hangs along the force like a string; it stretches by at
  // most the tension over EA (F/EA = 0.64%) and the tip swings far sideways.
  const auto& out = sys.filopodia()[0];
  double length = 0;
  for (int i = 0; i < 100; ++i) length += (out.state.position[i + 1] - out.state.position[i]).norm();
  const double EA = 1e3 * M_PI * 0.05 * 0.05;
  EXPECT_GT(length, 50.0 - 1e-3);
  EXPECT_LT(length, 50.0 * (1.0 + 0.05 / EA) + 1e-3);
  EXPECT_GT(out.state.position[0].y(), 1.0);
}

TEST(CoupledSystem, BaseJacobianAppliesExactlyTheForceAndTorque) {
  Scene s;
  MappedBase b;
  b.tetrahedron = 5;
  b.barycentric = {0.1, 0.2, 0.3, 0.4};
  const Eigen::Matrix<double, 6, 12> H = base_jacobian(*s.body, s.x, b);
  Eigen::Matrix<double, 6, 1> lambda;
  lambda << 1.0, -2.0, 0.5, 0.3, 0.7, -0.4;
  const Eigen::Matrix<double, 12, 1> f = H.transpose() * lambda;
  const auto& t = s.body->tetrahedra()[5];
  const Eigen::Vector3d r = b.position(*s.body, s.x);
  Eigen::Vector3d F = Eigen::Vector3d::Zero(), tau = Eigen::Vector3d::Zero();
  for (int i = 0; i < 4; ++i) {
    F += f.segment<3>(3 * i);
    tau += (s.x.segment<3>(3 * t[i]) - r).cross(f.segment<3>(3 * i));
  }
  EXPECT_LT((F - lambda.head<3>()).norm(), 1e-12);
  EXPECT_LT((tau - lambda.tail<3>()).norm(), 1e-12);
  // And a rigid rotation rate of the vertices gives back that rate.
  const Eigen::Vector3d w(0.2, -0.1, 0.3), u(1, 2, 3);
  Eigen::Matrix<double, 12, 1> v;
  for (int i = 0; i < 4; ++i) v.segment<3>(3 * i) = u + w.cross(s.x.segment<3>(3 * t[i]) - r);
  const Eigen::Matrix<double, 6, 1> twist = H * v;
  EXPECT_LT((twist.head<3>() - u).norm(), 1e-12);
  EXPECT_LT((twist.tail<3>() - w).norm(), 1e-12);
}

namespace filogen::deformation {
namespace {

// The first internal step can be chosen (twice the previous interval's first accepted step, in
// the module): a filopodium relaxing to a new tip force within r_K is then not retried from the
// nominal h; the first accepted step is reported, and a guess above the nominal h is clamped.
TEST(CoupledSystemStepControl, AGivenFirstStepAvoidsRedoingItAndIsReported) {
  auto relax = [](double first_step_s) {
    Scene s;
    const auto tet = nearest_tet(*s.body, s.x, Eigen::Vector3d(3.6, 0, 0));
    const Eigen::Vector3d base = tet_centroid(*s.body, s.x, tet);
    auto f = straight_filopodium(base, Eigen::Vector3d::UnitX(), 8, 2.0, 0.1, filopodium_material(), tet, *s.body, s.x);
    f.external.segment<3>(6 * 0) = Eigen::Vector3d(0, 1.0, 0);  // node 0 is the tip (leaves first)
    CouplingSettings cs;
    cs.step_s = 5.0;
    cs.damping = {0.1, 0.1};
    CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {f}, cs);
    const Handle hold = hold_everything(*s.body, s.x, 1e5);
    return sys.integrate(20.0, [](double, const Eigen::VectorXd& x, Eigen::VectorXd& g, Handle&) { g.setZero(x.size()); },
                         hold, first_step_s);
  };
  const IntegrationReport cold = relax(0.0);
  ASSERT_GT(cold.rejected_steps, 0) << "the scene must need a short first step";
  ASSERT_GT(cold.first_step_s, 0.0);
  ASSERT_LT(cold.first_step_s, 5.0);
  const IntegrationReport warm = relax(cold.first_step_s);
  EXPECT_EQ(warm.first_step_s, cold.first_step_s);
  EXPECT_LT(warm.rejected_steps, cold.rejected_steps);
  EXPECT_EQ(relax(100.0).first_step_s, cold.first_step_s);  // clamped to the nominal h, then as cold
}

// The body indicator leaves out the body's translation, which adds no linearization error: a body
// dragged 10 µm in 20 s (2.5 µm per 5 s step, 12× the 5 %-of-R_eq limit) keeps the nominal step,
// while the same distance as a turn about its centre is still cut into shorter steps.
TEST(CoupledSystemStepControl, ATranslationKeepsTheNominalStepAndATurnDoesNot) {
  auto drag = [](bool turn) {
    Scene s;
    CouplingSettings cs;
    cs.step_s = 5.0;
    cs.damping = {0.1, 0.1};
    CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {}, cs);
    const Handle hold = hold_everything(*s.body, s.x, 1e5);
    const Eigen::Vector3d shift(10.0, 0.0, 0.0);
    const IntegrationReport r = sys.integrate(
        20.0,
        [&](double fraction, const Eigen::VectorXd& x, Eigen::VectorXd& f, Handle& h) {
          f.setZero(x.size());
          // A turn by 10 µm / 4 µm (the box's half-width) about z moves its rim as far.
          const Eigen::Matrix3d R = exp_map(fraction * 2.5 * Eigen::Vector3d::UnitZ());
          for (std::size_t i = 0; i < h.vertices.size(); ++i)
            h.targets[i] = turn ? Eigen::Vector3d(R * s.body->rest_vertices()[i]) : s.body->rest_vertices()[i] + fraction * shift;
        },
        hold);
    if (!turn) {  // it arrives, trailing the targets by the medium's drag against the springs (0.05 µm)
      const Eigen::VectorXd expected = s.x + shift.replicate(s.body->vertex_count(), 1);
      EXPECT_LT((sys.body_positions() - expected).lpNorm<Eigen::Infinity>(), 0.01 * shift.norm());
    }
    return r;
  };
  const IntegrationReport moved = drag(false);
  EXPECT_EQ(moved.steps, 4);
  EXPECT_EQ(moved.rejected_steps, 0);
  const IntegrationReport turned = drag(true);
  EXPECT_GT(turned.steps + turned.rejected_steps, 4);
}

// per_run factorizes the rest-state matrix once and reads it back in later processes. Four
// "frames" of 5 s that move the body 0.4 µm and turn it by 60° (through a handle on every vertex)
// while a tip force bends a filopodium: the result stays within a small fraction of the motion
// of the reference (a fresh factorization at every internal step), and a second run that finds
// the factor in the cache folder factorizes nothing and gives the same numbers bit for bit.
TEST(CoupledSystemFactorization, PerRunFollowsTheReferenceAndReadsItsFactorBack) {
  // Error / largest displacement, body and tip: ~1e-7 here (a stiff handle makes the motion
  // quasi-static, where every factorization gives the same state); the benchmark measures
  // the preset scenes (docs/benchmarks/deformation.txt).
  constexpr double kRelativeToMotion = 1e-5;
  const auto cache = std::filesystem::temp_directory_path() / ("filogen-per-run-" + std::to_string(::getpid()));
  std::filesystem::remove_all(cache);
  struct Result {
    Eigen::VectorXd x;
    Eigen::Vector3d tip;
    int factorizations;
  };
  auto simulate = [&](BodyFactorization mode) {
    Scene s;
    const auto tet = nearest_tet(*s.body, s.x, Eigen::Vector3d(3.5, 0, 0));
    auto f = straight_filopodium(tet_centroid(*s.body, s.x, tet), Eigen::Vector3d::UnitX(), 8, 4.0, 0.2,
                                 filopodium_material(), tet, *s.body, s.x);
    f.external.segment<3>(0) = Eigen::Vector3d(0, 2.0, 1.0);
    CouplingSettings cs;
    cs.step_s = 0.5;
    cs.damping = {0.1, 0.1};
    cs.tolerance_um = 1e-5;
    cs.body_factorization = mode;
    if (mode == BodyFactorization::per_run) cs.factor_cache_dir = cache;
    CoupledSystem sys(*s.body, s.x, Eigen::VectorXd::Zero(s.x.size()), {f}, cs);
    Handle h = hold_everything(*s.body, s.x, 1e4);
    const std::vector<Eigen::Vector3d> rest = s.body->rest_vertices();
    for (int frame = 0; frame < 4; ++frame) {
      auto loads = [&](double fraction, const Eigen::VectorXd& x, Eigen::VectorXd& g, Handle& handle) {
        g.setZero(x.size());
        const double t = (frame + fraction) / 4.0;
        const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(0, 0, M_PI / 3 * t));
        for (std::size_t i = 0; i < handle.vertices.size(); ++i)
          handle.targets[i] = R * rest[i] + Eigen::Vector3d(0.4 * t, 0, 0);
      };
      sys.integrate(5.0, loads, h);
    }
    const auto& out = sys.filopodia()[0];
    return Result{sys.body_positions(), out.state.position[0], sys.body_factorizations()};
  };
  const Result reference = simulate(BodyFactorization::per_internal_step);
  const Result first = simulate(BodyFactorization::per_run);
  const Result again = simulate(BodyFactorization::per_run);
  EXPECT_EQ(first.factorizations, 1);
  EXPECT_EQ(again.factorizations, 0);  // read from the cache folder
  EXPECT_EQ(again.x, first.x);
  EXPECT_EQ(again.tip, first.tip);
  // The base's rest-state compliance columns are kept next to the factor; a damaged file is
  // solved again, to the same bits.
  std::vector<std::filesystem::path> compliance;
  for (const auto& e : std::filesystem::directory_iterator(cache))
    if (e.path().filename().string().rfind("compliance-", 0) == 0) compliance.push_back(e.path());
  ASSERT_EQ(compliance.size(), 1u);
  std::filesystem::resize_file(compliance[0], std::filesystem::file_size(compliance[0]) - 8);
  const Result repaired = simulate(BodyFactorization::per_run);
  EXPECT_EQ(repaired.x, first.x);
  EXPECT_EQ(repaired.tip, first.tip);
  Scene s;
  const double body_motion = (reference.x - s.x).cwiseAbs().maxCoeff();
  ASSERT_GT(body_motion, 2.0);  // the 60° turn of an 8 µm box
  EXPECT_LT((first.x - reference.x).cwiseAbs().maxCoeff(), kRelativeToMotion * body_motion);
  EXPECT_LT((first.tip - reference.tip).norm(), kRelativeToMotion * body_motion);
  std::filesystem::remove_all(cache);
}

}  // namespace
}  // namespace filogen::deformation
