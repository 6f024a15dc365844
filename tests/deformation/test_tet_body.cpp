// SPDX-License-Identifier: GPL-3.0-or-later
// Corotational tetrahedra (deformation_module/tet_body.h): patch test, rigid-motion invariance,
// finite-difference checks of gradient and stiffness, inversion recovery, input errors, lumped
// volumes, and the volumetric-locking report of a cantilever.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <Eigen/SVD>
#include <Eigen/Eigenvalues>
#include <cmath>
#include <iostream>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/error.h"
#include "deformation_module/tet_body.h"
#include "tests/deformation/tet_fixtures.h"
#include "tests/support/expect.h"

namespace fd = filogen::deformation;
using fd::BodyMaterial;
using fd::TetBody;
using fd::testing::box_boundary;
using fd::testing::CubeSplit;
using fd::testing::make_box_mesh;
using fd::testing::TetMesh;
using Eigen::Matrix3d;
using Eigen::Vector3d;
using Eigen::VectorXd;

namespace {

// Named tolerances.
constexpr double kPatchEnergyRel = 1e-12;    // energy of an affine field against V·Ψ(A)
constexpr double kPatchGradientRel = 1e-10;  // interior gradients against boundary gradients
constexpr double kPatchSolveRel = 1e-10;     // static solve against the affine field
constexpr double kRigidRel = 1e-12;          // rigid-motion force against a 1 % stretch
constexpr double kFdGradientRel = 1e-6;      // central differences of the energy
constexpr double kFdStiffnessRigidRel = 1e-6;
constexpr double kFdStiffnessStrainedRel = 5e-2;  // O(strain) at 1 % strain
constexpr double kRotationAbs = 1e-12;

BodyMaterial material(double nu = 0.4, bool nodal = false) {
  BodyMaterial m;
  m.young_modulus_pn_per_um2 = 1000;  // 1 kPa
  m.poisson = nu;
  m.average_nodal_pressure = nodal;
  return m;
}

TetBody box_body(int n, const BodyMaterial& m, CubeSplit split = CubeSplit::six) {
  TetMesh mesh = make_box_mesh(n, n, n, Vector3d(1, 1, 1), Vector3d(-0.5, -0.5, -0.5), split);
  return TetBody(mesh.vertices, mesh.tetrahedra, m);
}

/// x_v = A X_v + b for every rest vertex.
VectorXd affine(const TetBody& body, const Matrix3d& A, const Vector3d& b) {
  VectorXd x(3 * body.vertex_count());
  for (int v = 0; v < body.vertex_count(); ++v) x.segment<3>(3 * v) = A * body.rest_vertices()[v] + b;
  return x;
}

/// Ψ(F) for a non-inverted F, written independently of the library (R from the SVD).
double psi(const Matrix3d& F, const BodyMaterial& m) {
  Eigen::JacobiSVD<Matrix3d> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  const double tr = (R.transpose() * F - Matrix3d::Identity()).trace();
  return m.lame_mu() * (F - R).squaredNorm() + 0.5 * m.lame_lambda() * tr * tr;
}

Matrix3d random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0, 1);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  return q.normalized().toRotationMatrix();
}

Matrix3d random_matrix(std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1, 1);
  Matrix3d M;
  for (int i = 0; i < 9; ++i) M(i) = u(rng);
  return M;
}

VectorXd random_vector(std::mt19937& rng, Eigen::Index n) {
  std::uniform_real_distribution<double> u(-1, 1);
  VectorXd v(n);
  for (Eigen::Index i = 0; i < n; ++i) v(i) = u(rng);
  return v;
}

double max_abs(const VectorXd& v) { return v.cwiseAbs().maxCoeff(); }

/// Rows/columns of the free degrees of freedom.
std::vector<int> free_dofs(const std::vector<bool>& fixed_vertex) {
  std::vector<int> f;
  for (int v = 0; v < static_cast<int>(fixed_vertex.size()); ++v)
    if (!fixed_vertex[v])
      for (int c = 0; c < 3; ++c) f.push_back(3 * v + c);
  return f;
}

/// Solves K_ff u_f = r_f − K_fc u_c for u_f (u_c = the given u on the fixed dofs).
VectorXd static_solve(const Eigen::SparseMatrix<double>& K, const std::vector<bool>& fixed_vertex, const VectorXd& r,
                      VectorXd u, bool* ok = nullptr) {
  const std::vector<int> f = free_dofs(fixed_vertex);
  std::vector<int> map(K.rows(), -1);
  for (int i = 0; i < static_cast<int>(f.size()); ++i) map[f[i]] = i;
  std::vector<Eigen::Triplet<double>> trip;
  VectorXd rhs(f.size());
  for (int i = 0; i < static_cast<int>(f.size()); ++i) rhs(i) = r(f[i]);
  for (int col = 0; col < K.outerSize(); ++col)
    for (Eigen::SparseMatrix<double>::InnerIterator it(K, col); it; ++it) {
      const int i = map[it.row()];
      if (i < 0) continue;
      if (map[col] >= 0)
        trip.emplace_back(i, map[col], it.value());
      else
        rhs(i) -= it.value() * u(col);
    }
  Eigen::SparseMatrix<double> Kff(f.size(), f.size());
  Kff.setFromTriplets(trip.begin(), trip.end());
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Kff);
  if (ok) *ok = ldlt.info() == Eigen::Success;
  const VectorXd uf = ldlt.solve(rhs);
  for (int i = 0; i < static_cast<int>(f.size()); ++i) u(f[i]) = uf(i);
  return u;
}

class TetBodyMaterials : public ::testing::TestWithParam<bool> {};

}  // namespace

// 1. Patch test: an affine field is represented exactly.
TEST_P(TetBodyMaterials, PatchTestAffineEnergyGradientAndStaticSolve) {
  const BodyMaterial m = material(0.4, GetParam());
  for (CubeSplit split : {CubeSplit::six, CubeSplit::five}) {
    const int n = 4;
    const TetBody body = box_body(n, m, split);
    std::mt19937 rng(7);
    const Matrix3d A = Matrix3d::Identity() + 0.01 * random_matrix(rng);
    const Vector3d b(0.3, -0.2, 0.1);
    const VectorXd x = affine(body, A, b);
    EXPECT_NEAR(body.energy(x), 1.0 * psi(A, m), kPatchEnergyRel * psi(A, m));

    VectorXd g;
    body.internal_forces(x, g);
    const std::vector<bool> boundary = box_boundary(n, n, n);
    double gb = 0, gi = 0;
    for (int v = 0; v < body.vertex_count(); ++v)
      (boundary[v] ? gb : gi) = std::max(boundary[v] ? gb : gi, g.segment<3>(3 * v).norm());
    EXPECT_GT(gb, 0);
    EXPECT_LT(gi, kPatchGradientRel * gb);

    // Linear static solve with K at rest: prescribed affine boundary, free interior.
    Eigen::SparseMatrix<double> K;
    body.stiffness(body.rest_positions(), K);
    const VectorXd u_exact = x - body.rest_positions();
    VectorXd u0 = u_exact;
    for (int v = 0; v < body.vertex_count(); ++v)
      if (!boundary[v]) u0.segment<3>(3 * v).setZero();
    bool ok = false;
    const VectorXd u = static_solve(K, boundary, VectorXd::Zero(K.rows()), u0, &ok);
    ASSERT_TRUE(ok);
    EXPECT_LT(max_abs(u - u_exact), kPatchSolveRel * max_abs(u_exact));
  }
}

// 2. Rigid motions store no energy and produce no force.
TEST_P(TetBodyMaterials, RigidMotionHasZeroEnergyAndForce) {
  const BodyMaterial m = material(0.45, GetParam());
  const TetBody body = box_body(3, m);
  VectorXd g_stretch;
  const VectorXd x_stretch = affine(body, Eigen::Vector3d(1.01, 1, 1).asDiagonal(), Vector3d::Zero());
  body.internal_forces(x_stretch, g_stretch);
  const double e_stretch = body.energy(x_stretch);
  std::mt19937 rng(3);
  const std::vector<Matrix3d> rotations = {Eigen::AngleAxisd(std::numbers::pi / 2, Vector3d::UnitZ()).toRotationMatrix(),
                                           Eigen::AngleAxisd(std::numbers::pi / 2, Vector3d(1, 2, 3).normalized())
                                               .toRotationMatrix(),
                                           random_rotation(rng)};
  for (const Matrix3d& Q : rotations) {
    const VectorXd x = affine(body, Q, Vector3d(5, -3, 2));
    VectorXd g;
    body.internal_forces(x, g);
    EXPECT_LT(max_abs(g), kRigidRel * max_abs(g_stretch));
    EXPECT_LT(std::abs(body.energy(x)), kRigidRel * e_stretch);
    EXPECT_EQ(body.inverted_count(x), 0);
  }
}

// 3. The gradient is the exact derivative of the energy (central differences).
TEST_P(TetBodyMaterials, ForcesMatchFiniteDifferencesOfEnergy) {
  const BodyMaterial m = material(0.4, GetParam());
  const TetBody body = box_body(3, m);
  std::mt19937 rng(11);
  const Matrix3d Q = random_rotation(rng);
  const Matrix3d A = Q * (Matrix3d::Identity() + 0.1 * random_matrix(rng));
  VectorXd x = affine(body, A, Vector3d(1, 2, 3)) + 0.03 * random_vector(rng, 3 * body.vertex_count());
  VectorXd g;
  body.internal_forces(x, g);
  const double h = 1e-6;
  VectorXd g_fd(g.size());
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    VectorXd xp = x, xm = x;
    xp(i) += h;
    xm(i) -= h;
    g_fd(i) = (body.energy(xp) - body.energy(xm)) / (2 * h);
  }
  const double rel = (g_fd - g).norm() / g.norm();
  RecordProperty("relative_error", std::to_string(rel));
  EXPECT_LT(rel, kFdGradientRel);
}

// 4. The stiffness against differences of the gradient: exact at a rigid motion; at 1 % strain
//    the missing dR/dx term gives an O(strain) error (measured 6.2e-4 for the per-tet material and
//    1.4e-3 with nodal averaging on this mesh and seed; the rigid case gives ~1e-10, the
//    finite-difference error itself).
TEST_P(TetBodyMaterials, StiffnessMatchesFiniteDifferencesOfForces) {
  const BodyMaterial m = material(0.4, GetParam());
  const TetBody body = box_body(3, m);
  std::mt19937 rng(5);
  const Matrix3d Q = random_rotation(rng);
  const VectorXd d = random_vector(rng, 3 * body.vertex_count());
  auto fd_error = [&](const VectorXd& x) {
    Eigen::SparseMatrix<double> K;
    body.stiffness(x, K);
    const double h = 1e-6;
    VectorXd gp, gm;
    body.internal_forces(x + h * d, gp);
    body.internal_forces(x - h * d, gm);
    const VectorXd Kd = K * d;
    return ((gp - gm) / (2 * h) - Kd).norm() / Kd.norm();
  };
  const double rigid = fd_error(affine(body, Q, Vector3d(1, 1, 1)));
  const double strained = fd_error(affine(body, Q * (Matrix3d::Identity() + 0.01 * random_matrix(rng)), Vector3d::Zero()));
  std::cout << "stiffness FD relative error: rigid " << rigid << ", 1% strain " << strained << "\n";
  RecordProperty("rigid_relative_error", std::to_string(rigid));
  RecordProperty("strained_relative_error", std::to_string(strained));
  EXPECT_LT(rigid, kFdStiffnessRigidRel);
  EXPECT_LT(strained, kFdStiffnessStrainedRel);
}

// The matrix-free product (what a step reusing a factorization uses) equals the assembled K·v
// and g, for a rotated and strained body; K's diagonal stays above its rotation-free lower bound,
// which it meets for a single tetrahedron's vertex in some directions.
TEST_P(TetBodyMaterials, MatrixFreeProductEqualsTheAssembledStiffness) {
  const BodyMaterial m = material(0.4, GetParam());
  const TetBody body = box_body(3, m);
  std::mt19937 rng(8);
  const VectorXd x = affine(body, random_rotation(rng) * (Matrix3d::Identity() + 0.05 * random_matrix(rng)), Vector3d(1, 2, 3));
  const VectorXd v = random_vector(rng, 3 * body.vertex_count());
  Eigen::SparseMatrix<double> K;
  VectorXd g, g_free, Kv;
  body.internal_forces_and_stiffness(x, g, K);
  body.internal_forces_and_stiffness_product(x, v, g_free, Kv);
  constexpr double kRoundOffRel = 1e-12;
  const VectorXd Kv_assembled = K * v;
  EXPECT_LT((Kv - Kv_assembled).norm(), kRoundOffRel * Kv_assembled.norm());
  EXPECT_EQ(g_free, g);
  const VectorXd& bound = body.stiffness_diagonal_lower_bound();
  for (const VectorXd& positions : {x, body.rest_positions()}) {
    body.stiffness(positions, K);
    for (Eigen::Index i = 0; i < K.rows(); ++i) EXPECT_GE(K.coeff(i, i), bound(i) * (1 - kRoundOffRel)) << "DoF " << i;
  }
  EXPECT_GT(bound.minCoeff(), 0.0);
}

// The pattern is fixed, both triangles are stored, K is symmetric PSD with the 6 rigid modes in
// its kernel at rest.
TEST_P(TetBodyMaterials, StiffnessPatternIsFixedSymmetricAndPositiveSemiDefinite) {
  const BodyMaterial m = material(0.4, GetParam());
  const TetBody body = box_body(2, m);
  std::mt19937 rng(2);
  Eigen::SparseMatrix<double> K1, K2;
  body.stiffness(body.rest_positions(), K1);
  const VectorXd x = affine(body, random_rotation(rng) * (Matrix3d::Identity() + 0.2 * random_matrix(rng)),
                            Vector3d::Zero());
  K2 = K1;
  const double* values_before = K2.valuePtr();
  body.stiffness(x, K2);
  EXPECT_EQ(K2.valuePtr(), values_before);  // same pattern: values overwritten in place
  ASSERT_EQ(K1.nonZeros(), K2.nonZeros());
  EXPECT_TRUE(std::equal(K1.innerIndexPtr(), K1.innerIndexPtr() + K1.nonZeros(), K2.innerIndexPtr()));
  const Eigen::MatrixXd D = Eigen::MatrixXd(K2);
  EXPECT_LT((D - D.transpose()).norm(), 1e-13 * D.norm());
  const Eigen::VectorXd ev = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(D).eigenvalues();
  EXPECT_GT(ev(0), -1e-12 * ev(ev.size() - 1));
  // Rigid modes at rest: translations and infinitesimal rotations, and no other zero mode.
  const Eigen::MatrixXd D0 = Eigen::MatrixXd(K1);
  const Eigen::VectorXd ev0 = Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(D0).eigenvalues();
  const double top = ev0(ev0.size() - 1);
  EXPECT_LT(std::abs(ev0(5)), 1e-12 * top);
  EXPECT_GT(ev0(6), 1e-6 * top);
  std::cout << "rest stiffness: smallest non-rigid eigenvalue / largest = " << ev0(6) / top << "\n";
  for (int k = 0; k < 6; ++k) {
    VectorXd r(3 * body.vertex_count());
    for (int v = 0; v < body.vertex_count(); ++v) {
      Vector3d e = Vector3d::Zero();
      e(k % 3) = 1;
      r.segment<3>(3 * v) = k < 3 ? e : Vector3d(e.cross(body.rest_vertices()[v]));
    }
    EXPECT_LT((D0 * r).norm(), 1e-12 * D0.norm() * r.norm());
  }
  // And `internal_forces_and_stiffness` gives the same as the two calls.
  VectorXd g, g2;
  Eigen::SparseMatrix<double> K3;
  body.internal_forces(x, g);
  body.internal_forces_and_stiffness(x, g2, K3);
  EXPECT_EQ(g, g2);
  EXPECT_EQ((Eigen::MatrixXd(K3) - D).norm(), 0.0);
}

INSTANTIATE_TEST_SUITE_P(TetBody, TetBodyMaterials, ::testing::Values(false, true),
                         [](const auto& info) { return info.param ? "NodalPressure" : "PerTet"; });

// 5. Inverted elements: finite energy and forces, proper rotation, recovered by descent.
TEST(TetBody, InvertedTetHasProperRotationAndIsRecovered) {
  const BodyMaterial m = material(0.4);
  const std::vector<Vector3d> rest = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const TetBody body(rest, {{0, 1, 2, 3}}, m);
  VectorXd x = body.rest_positions();
  x.segment<3>(9) = Vector3d(0.2, 0.3, -0.4);  // vertex 3 pushed through the face (0, 1, 2)
  EXPECT_LT(body.volume(x, 0), 0);
  EXPECT_EQ(body.inverted_count(x), 1);
  const Matrix3d R = body.rotation(x, 0);
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  EXPECT_LT((R.transpose() * R - Matrix3d::Identity()).norm(), 1e-12);
  VectorXd g;
  body.internal_forces(x, g);
  ASSERT_TRUE(std::isfinite(body.energy(x)));
  ASSERT_TRUE(g.allFinite());
  // The gradient is still exact at an inverted configuration.
  VectorXd g_fd(12);
  for (int i = 0; i < 12; ++i) {
    VectorXd xp = x, xm = x;
    xp(i) += 1e-6;
    xm(i) -= 1e-6;
    g_fd(i) = (body.energy(xp) - body.energy(xm)) / 2e-6;
  }
  EXPECT_LT((g_fd - g).norm(), kFdGradientRel * g.norm());
  // Gradient descent with step 1/‖K‖∞ un-inverts it.
  Eigen::SparseMatrix<double> K;
  body.stiffness(body.rest_positions(), K);
  double row_sum = 0;
  const Eigen::MatrixXd Kd(K);
  for (int i = 0; i < 12; ++i) row_sum = std::max(row_sum, Kd.row(i).cwiseAbs().sum());
  int steps = 0;
  while (body.inverted_count(x) > 0 && steps < 200) {
    body.internal_forces(x, g);
    x -= g / row_sum;
    ++steps;
  }
  std::cout << "single tet un-inverted after " << steps << " gradient steps\n";
  EXPECT_EQ(body.inverted_count(x), 0);
  EXPECT_GT(body.volume(x, 0), 0);
}

// The polar rotation and the energy of one tet with D_m = I (so F = D_s) against independent
// SVD-based values, for well- and ill-conditioned F, and analytic values for inverted F.
TEST(TetBody, PolarDecompositionMatchesSvdAndInvertedAnalyticEnergy) {
  const BodyMaterial m = material(0.4);
  const std::vector<Vector3d> rest = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  const TetBody body(rest, {{0, 1, 2, 3}}, m);
  auto positions = [](const Matrix3d& F) {
    VectorXd x = VectorXd::Zero(12);
    for (int i = 0; i < 3; ++i) x.segment<3>(3 * (i + 1)) = F.col(i);
    return x;
  };
  std::mt19937 rng(21);
  for (const Vector3d& s : {Vector3d(1.1, 0.9, 1.0), Vector3d(3, 1, 1e-6), Vector3d(1e3, 1, 1e-3),
                            Vector3d(1, 1, 1), Vector3d(2, 2, 0.5)}) {
    const Matrix3d Q = random_rotation(rng), W = random_rotation(rng);
    const Matrix3d F = Q * s.asDiagonal() * W.transpose();  // R = Q Wᵀ
    const VectorXd x = positions(F);
    EXPECT_LT((body.rotation(x, 0) - Q * W.transpose()).cwiseAbs().maxCoeff(), 1e-10) << s.transpose();
    EXPECT_NEAR(body.energy(x), psi(F, m) / 6, 1e-12 * (psi(F, m) + m.lame_mu()));  // μ: scale at F = R
  }
  // Inverted: F = Q diag(1.2, 0.9, −0.3) Wᵀ has σ̂ = (1.2, 0.9, −0.3) and R = Q Wᵀ.
  const Matrix3d Q = random_rotation(rng), W = random_rotation(rng);
  const Matrix3d F = Q * Vector3d(1.2, 0.9, -0.3).asDiagonal() * W.transpose();
  const VectorXd x = positions(F);
  EXPECT_EQ(body.inverted_count(x), 1);
  EXPECT_LT((body.rotation(x, 0) - Q * W.transpose()).cwiseAbs().maxCoeff(), 1e-12);
  const double tr = 1.2 + 0.9 - 0.3 - 3;
  const double psi_inv = m.lame_mu() * (0.2 * 0.2 + 0.1 * 0.1 + 1.3 * 1.3) + 0.5 * m.lame_lambda() * tr * tr;
  EXPECT_NEAR(body.energy(x), psi_inv / 6, 1e-12 * psi_inv);
  // Positions of the wrong size are a programming error.
  EXPECT_THROW(body.energy(VectorXd::Zero(11)), std::invalid_argument);
}

TEST(TetBody, InvertedMeshIsRecoveredByStaticSteps) {
  const int n = 3;
  const TetMesh mesh = make_box_mesh(n, n, n, Vector3d(1, 1, 1));
  const TetBody body(mesh.vertices, mesh.tetrahedra, material(0.4));
  const std::vector<bool> boundary = box_boundary(n, n, n);
  VectorXd x = body.rest_positions();
  // Push interior vertex (1, 1, 1) through the opposite faces of its star.
  const int v = fd::testing::box_vertex(n, n, 1, 1, 1);
  x.segment<3>(3 * v) += Vector3d(0.45, 0.4, 0.42);
  const int inverted0 = body.inverted_count(x);
  EXPECT_GT(inverted0, 0);
  VectorXd g;
  body.internal_forces(x, g);
  ASSERT_TRUE(g.allFinite());
  ASSERT_TRUE(std::isfinite(body.energy(x)));
  for (int t = 0; t < body.tetrahedron_count(); ++t)
    EXPECT_NEAR(body.rotation(x, t).determinant(), 1.0, 1e-12);
  // Newton-like static steps with the corotated stiffness, boundary fixed.
  int steps = 0;
  double e_prev = body.energy(x);
  while (body.inverted_count(x) > 0 && steps < 20) {
    Eigen::SparseMatrix<double> K;
    body.internal_forces_and_stiffness(x, g, K);
    const VectorXd dx = static_solve(K, boundary, -g, VectorXd::Zero(x.size()));
    x += dx;
    ++steps;
    const double e = body.energy(x);
    EXPECT_LT(e, e_prev);
    e_prev = e;
  }
  std::cout << "mesh: " << inverted0 << " inverted tets, recovered after " << steps << " static steps\n";
  EXPECT_EQ(body.inverted_count(x), 0);
}

// 6. Bad rest meshes.
TEST(TetBody, RejectsDegenerateNegativeAndOutOfRangeTetrahedra) {
  const BodyMaterial m = material();
  std::vector<Vector3d> p = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {1, 1, 0}};
  auto message = [&](std::vector<std::array<std::int32_t, 4>> tets) -> std::string {
    try {
      TetBody body(p, tets, m);
    } catch (const filogen::InputError& e) {
      return e.what();
    }
    return "no error";
  };
  const std::string coplanar = message({{0, 1, 2, 3}, {0, 1, 4, 2}});  // tet 1: all in z = 0
  EXPECT_CONTAINS(coplanar, "tetrahedron 1");
  EXPECT_CONTAINS(coplanar, "vertices 0 1 4 2");
  EXPECT_CONTAINS(coplanar, "degenerate");
  EXPECT_CONTAINS(coplanar, "volume 0");
  const std::string negative = message({{0, 1, 2, 3}, {0, 2, 1, 3}});
  EXPECT_CONTAINS(negative, "tetrahedron 1");
  EXPECT_CONTAINS(negative, "negatively oriented");
  EXPECT_CONTAINS(negative, "volume -0.167");
  const std::string range = message({{0, 1, 2, 5}});
  EXPECT_CONTAINS(range, "tetrahedron 0");
  EXPECT_CONTAINS(range, "vertex 5");
  EXPECT_CONTAINS(message({{0, -1, 2, 3}}), "vertex -1");
  EXPECT_CONTAINS(message({{0, 1, 2, 2}}), "degenerate");
  BodyMaterial bad = m;
  bad.poisson = 0.5;
  EXPECT_THROW(TetBody(p, {{0, 1, 2, 3}}, bad), filogen::UsageError);
}

// 7. Lumped volumes and rotations.
TEST(TetBody, LumpedVolumesSumToMeshVolume) {
  const TetMesh mesh = make_box_mesh(3, 4, 5, Vector3d(1.5, 2, 0.7), Vector3d(1, 2, 3), CubeSplit::five);
  const TetBody body(mesh.vertices, mesh.tetrahedra, material());
  double sum = 0, tets = 0;
  for (double v : body.lumped_volume_um3()) sum += v;
  for (int t = 0; t < body.tetrahedron_count(); ++t) tets += body.rest_volume(t);
  EXPECT_NEAR(sum, 1.5 * 2 * 0.7, 1e-12 * 2.1);
  EXPECT_NEAR(tets, 1.5 * 2 * 0.7, 1e-12 * 2.1);
}

TEST(TetBody, RotationEqualsTheRigidRotation) {
  const TetBody body = box_body(2, material());
  std::mt19937 rng(9);
  for (int k = 0; k < 3; ++k) {
    const Matrix3d Q = random_rotation(rng);
    // Rigid, and rigid after a stretch along the axes (R of F = Q diag(s) is Q).
    for (const Vector3d& s : {Vector3d(1, 1, 1), Vector3d(1.2, 0.9, 1.05)}) {
      const VectorXd x = affine(body, Q * s.asDiagonal(), Vector3d(0.1, 0.2, 0.3));
      for (int t = 0; t < body.tetrahedron_count(); ++t)
        EXPECT_LT((body.rotation(x, t) - Q).cwiseAbs().maxCoeff(), kRotationAbs);
    }
  }
}

// 8. Volumetric locking of linear tetrahedra: a 10 × 1 × 1 µm cantilever (40 × 4 × 4 cubes, 6 tets
//    each), clamped at x = 0, tip shear load F, linear static solve with K at rest, tip deflection
//    against Timoshenko δ = FL³/(3EI) + FL/(κGA) (κ = 10(1+ν)/(12+11ν), square section).
//    Measured δ_FEM/δ_beam (per-tet volumetric strain | nodal-averaged, average_nodal_pressure):
//      ν = 0.3:   0.787 | 0.877      ν = 0.45:  0.598 | 0.849
//      ν = 0.49:  0.288 | 0.831      ν = 0.499: 0.053 | 0.817
//    Per-tet linear tetrahedra lock as ν → 0.5 (stiffer by 19× at 0.499); nodal averaging stays
//    within 7 % of its ν = 0.3 value. Part of the remaining gap to 1 is the coarse section (4 × 4
//    cubes) and the fully clamped root (which also blocks the Poisson contraction there).
TEST(TetBody, CantileverLockingReport) {
  const int nx = 40, ny = 4, nz = 4;
  const double L = 10, E = 1000, F = 1e-2;
  const TetMesh mesh = make_box_mesh(nx, ny, nz, Vector3d(L, 1, 1));
  std::vector<bool> clamped(mesh.vertices.size(), false);
  VectorXd f = VectorXd::Zero(3 * mesh.vertices.size());
  std::vector<int> tip;
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j) {
      clamped[fd::testing::box_vertex(nx, ny, 0, j, k)] = true;
      const int v = fd::testing::box_vertex(nx, ny, nx, j, k);
      tip.push_back(v);
      const double w = (j == 0 || j == ny ? 0.5 : 1.0) * (k == 0 || k == nz ? 0.5 : 1.0) / (ny * nz);
      f(3 * v + 1) = F * w;  // tip-face load, bilinear-consistent weights summing to F
    }
  for (bool nodal : {false, true})
    for (double nu : {0.3, 0.45, 0.49, 0.499}) {
      BodyMaterial m = material(nu, nodal);
      m.young_modulus_pn_per_um2 = E;
      const TetBody body(mesh.vertices, mesh.tetrahedra, m);
      Eigen::SparseMatrix<double> K;
      body.stiffness(body.rest_positions(), K);
      bool ok = false;
      const VectorXd u = static_solve(K, clamped, f, VectorXd::Zero(f.size()), &ok);
      ASSERT_TRUE(ok);
      ASSERT_TRUE(u.allFinite());
      double delta = 0;
      for (int v : tip) delta += u(3 * v + 1);
      delta /= static_cast<double>(tip.size());
      const double I = 1.0 / 12, A = 1, G = E / (2 * (1 + nu)), kappa = 10 * (1 + nu) / (12 + 11 * nu);
      const double beam = F * L * L * L / (3 * E * I) + F * L / (kappa * G * A);
      const double ratio = delta / beam;
      std::cout << "cantilever locking: " << (nodal ? "nodal-averaged" : "per-tet       ") << " nu = " << nu
                << "  delta_FEM/delta_beam = " << ratio << "\n";
      RecordProperty(std::string(nodal ? "nodal" : "pertet") + "_nu" + std::to_string(nu), std::to_string(ratio));
      EXPECT_TRUE(std::isfinite(ratio));
      EXPECT_GT(ratio, 0);
      EXPECT_LT(ratio, 1);
    }
}

// A vertex in no tetrahedron: zero gradient, zero lumped volume, its diagonal block in the pattern.
TEST(TetBody, VertexInNoTetrahedronIsInert) {
  for (bool nodal : {false, true}) {
    const std::vector<Vector3d> rest = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {5, 5, 5}};
    const TetBody body(rest, {{0, 1, 2, 3}}, material(0.4, nodal));
    VectorXd x = body.rest_positions();
    x(0) = 0.1;
    x.segment<3>(12) = Vector3d(7, 8, 9);
    VectorXd g;
    Eigen::SparseMatrix<double> K;
    body.internal_forces_and_stiffness(x, g, K);
    EXPECT_EQ(g.segment<3>(12).norm(), 0.0);
    EXPECT_GT(g.norm(), 0.0);
    EXPECT_EQ(body.lumped_volume_um3()[4], 0.0);
    EXPECT_EQ(K.rows(), 15);
    EXPECT_EQ(K.nonZeros(), 16 * 9 + 9);
    EXPECT_EQ(Eigen::MatrixXd(K).bottomRows(3).norm(), 0.0);
  }
}
