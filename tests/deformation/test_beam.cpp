// SPDX-License-Identifier: GPL-3.0-or-later
// Corotational Timoshenko beams against analytic answers (issue #4, item 7).
#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SparseCholesky>
#include <cmath>
#include <random>

#include "common/error.h"
#include "deformation_module/beam.h"
#include "deformation_module/rotation.h"

using namespace filogen::deformation;

namespace {

constexpr double kLinearTolerance = 1e-9;     // issue: tip deflection to 1e-9 relative
constexpr double kCorotationalTolerance = 1e-6;
constexpr double kElasticaTolerance = 0.01;   // issue: within 1% with 20 elements
constexpr double kFiniteDifferenceTolerance = 1e-6;

/// A straight cantilever along x from the origin, `n` elements.
struct Cantilever {
  BeamTree tree;
  BeamState state;
  Cantilever(int n, double length, double radius, const BeamMaterial& m, const Eigen::Matrix3d& R = Eigen::Matrix3d::Identity())
      : tree(make(n, length, radius, m)) {
    for (int i = 0; i <= n; ++i) {
      state.position.push_back(R * Eigen::Vector3d(length * i / n, 0, 0));
      state.rotation.push_back(R);
    }
  }
  static BeamTree make(int n, double length, double radius, const BeamMaterial& m) {
    std::vector<BeamElement> e;
    for (int i = 0; i < n; ++i) e.push_back({i, i + 1, radius, length / n});
    return BeamTree(n + 1, e, m);
  }
  std::vector<bool> clamped() const {
    std::vector<bool> f(tree.dof(), false);
    for (int i = 0; i < 6; ++i) f[i] = true;
    return f;
  }
};

double timoshenko_tip(double F, double L, double r, const BeamMaterial& m) {
  const double A = M_PI * r * r, I = M_PI * std::pow(r, 4) / 4.0;
  return F * L * L * L / (3.0 * m.young_modulus_pn_per_um2 * I) + F * L / (m.shear_correction() * m.shear_modulus() * A);
}

Eigen::VectorXd solve_linear(const Cantilever& c, const Eigen::VectorXd& load) {
  Eigen::VectorXd g;
  Eigen::SparseMatrix<double> K;
  c.tree.forces_and_stiffness(c.state, g, K);
  const int n = c.tree.dof();
  Eigen::SparseMatrix<double> Kf = K.bottomRightCorner(n - 6, n - 6);
  Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Kf);
  Eigen::VectorXd u = Eigen::VectorXd::Zero(n);
  u.tail(n - 6) = ldlt.solve(load.tail(n - 6));
  return u;
}

}  // namespace

TEST(Beam, LinearCantileverTipDeflectionIsTimoshenkoForAnyElementCount) {
  BeamMaterial m;
  m.young_modulus_pn_per_um2 = 1e3;
  m.poisson = 0.45;
  // A stubby beam (L/r = 4), where shear matters, and a slender one.
  for (double r : {0.5, 0.05})
    for (int n : {1, 2, 3, 7, 20}) {
      Cantilever c(n, 2.0, r, m);
      Eigen::VectorXd load = Eigen::VectorXd::Zero(c.tree.dof());
      load(6 * n + 1) = 0.3;  // tip force along y
      const Eigen::VectorXd u = solve_linear(c, load);
      const double expected = timoshenko_tip(0.3, 2.0, r, m);
      EXPECT_NEAR(u(6 * n + 1) / expected, 1.0, kLinearTolerance) << "r " << r << " n " << n;
    }
}

TEST(Beam, CorotationalSmallLoadMatchesTimoshenkoInAnyOrientation) {
  BeamMaterial m;
  // deflection/L ≈ 2e-5: the geometric nonlinearity is ≈ 1e-9 relative; round-off in the
  // axial forces limits the static solve to ≈ 1e-8, hence kCorotationalTolerance.
  const double r = 0.2, L = 3.0, F = 1e-5;
  const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(0.3, -1.1, 2.0));
  for (int n : {1, 4, 10}) {
    Cantilever c(n, L, r, m, R);
    Eigen::VectorXd load = Eigen::VectorXd::Zero(c.tree.dof());
    load.segment<3>(6 * n) = F * (R * Eigen::Vector3d::UnitZ());
    solve_static(c.tree, c.state, c.clamped(), load, 1, 1e-7 * F);
    const double tip = (c.state.position[n] - R * Eigen::Vector3d(L, 0, 0)).dot(R * Eigen::Vector3d::UnitZ());
    EXPECT_NEAR(tip / timoshenko_tip(F, L, r, m), 1.0, kCorotationalTolerance) << n;
  }
}

TEST(Beam, LargeDeflectionCantileverMatchesTheElastica) {
  // Mattiasson (1981): tip deflection v/L of an inextensible cantilever under a fixed-direction
  // end load with PL²/EI = 1, 2, 5, 10.
  const double load_factor[] = {1, 2, 5, 10};
  const double expected[] = {0.30172, 0.49346, 0.71379, 0.81061};
  BeamMaterial m;
  const double L = 10.0, r = 0.02;  // slender: shear and stretch far below 1e-3
  const double EI = m.young_modulus_pn_per_um2 * M_PI * std::pow(r, 4) / 4.0;
  for (int k = 0; k < 4; ++k) {
    Cantilever c(20, L, r, m);
    Eigen::VectorXd load = Eigen::VectorXd::Zero(c.tree.dof());
    load(6 * 20 + 1) = load_factor[k] * EI / (L * L);
    solve_static(c.tree, c.state, c.clamped(), load, 10, 1e-7 * load(6 * 20 + 1));
    EXPECT_NEAR(c.state.position[20].y() / L, expected[k], kElasticaTolerance * expected[k]) << load_factor[k];
  }
}

TEST(Beam, TipMomentTwoPiEIOverLClosesTheBeamIntoACircle) {
  BeamMaterial m;
  const double L = 5.0, r = 0.05;
  const double EI = m.young_modulus_pn_per_um2 * M_PI * std::pow(r, 4) / 4.0;
  const int n = 20;
  Cantilever c(n, L, r, m);
  Eigen::VectorXd load = Eigen::VectorXd::Zero(c.tree.dof());
  load(6 * n + 5) = 2.0 * M_PI * EI / L;  // moment about z
  solve_static(c.tree, c.state, c.clamped(), load, 20, 1e-10 * EI / L);
  // The tip comes back to the clamped base, turned by a full turn.
  EXPECT_LT(c.state.position[n].norm() / L, 1e-6);
  EXPECT_LT((c.state.rotation[n] - Eigen::Matrix3d::Identity()).norm(), 1e-6);
  // Every node lies on the circle of circumference L (the chords of an inscribed polygon).
  const double radius = L / (2.0 * n * std::sin(M_PI / n));
  for (int i = 0; i <= n; ++i)
    EXPECT_NEAR((c.state.position[i] - Eigen::Vector3d(0, radius, 0)).norm() / radius, 1.0, 1e-6) << i;
}

TEST(Beam, RigidMotionCostsNothing) {
  BeamMaterial m;
  Cantilever c(5, 2.0, 0.1, m);
  const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(0, 0, M_PI / 2));  // 90° about z
  for (auto& x : c.state.position) x = R * x + Eigen::Vector3d(1, 2, 3);
  for (auto& Q : c.state.rotation) Q = R * Q;
  Eigen::VectorXd g;
  c.tree.internal_forces(c.state, g);
  EXPECT_LT(g.norm(), 1e-12);
  EXPECT_LT(c.tree.energy(c.state), 1e-24);
}

namespace {
/// A bent, twisted, stretched tree with a branch, for the finite-difference checks.
struct Bent {
  BeamTree tree;
  BeamState state;
  Bent() : tree(make()) {
    std::mt19937 gen(7);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int i = 0; i < 5; ++i) {
      state.position.push_back(Eigen::Vector3d(0.5 * i, 0, 0) + 0.05 * Eigen::Vector3d(u(gen), u(gen), u(gen)));
      state.rotation.push_back(exp_map(0.2 * Eigen::Vector3d(u(gen), u(gen), u(gen))));
    }
    state.position[4] = state.position[2] + Eigen::Vector3d(0.2, 0.4, 0.1);
    const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(1.0, 0.5, -2.0));  // a large rigid rotation on top
    for (auto& x : state.position) x = R * x;
    for (auto& Q : state.rotation) Q = R * Q;
  }
  static BeamTree make() {
    BeamMaterial m;
    std::vector<BeamElement> e = {{0, 1, 0.2, 0.5}, {1, 2, 0.15, 0.5}, {2, 3, 0.1, 0.5}, {2, 4, 0.1, 0.45}};
    e[3].rest_offset_a = exp_map(Eigen::Vector3d(0, 0, 1.0));  // branching at 57°
    return BeamTree(5, e, m);
  }
};
}  // namespace

TEST(Beam, KinematicsJacobianIsTheDerivativeOfTheCoordinates) {
  // Central differences of d against the closed-form G, for each element of the bent tree and
  // for single elements at the edges of the formulas: no relative rotation (series branches),
  // a large one (2.5 rad), a branch point.
  constexpr double kStep = 1e-6, kJacobianTolerance = 1e-7;
  std::vector<std::pair<BeamElement, BeamState>> cases;
  Bent b;
  for (const auto& e : b.tree.elements()) cases.push_back({e, b.state});
  auto single = [](const Eigen::Vector3d& xb, const Eigen::Matrix3d& Rb, const Eigen::Matrix3d& Qa) {
    BeamElement e{0, 1, 0.1, 0.5};
    e.rest_offset_a = Qa;
    BeamState s;
    s.position = {Eigen::Vector3d(0.1, -0.2, 0.3), xb};
    s.rotation = {exp_map(Eigen::Vector3d(0.3, -1.2, 0.4)), Rb};
    return std::make_pair(e, s);
  };
  const Eigen::Matrix3d Ra = exp_map(Eigen::Vector3d(0.3, -1.2, 0.4));
  cases.push_back(single(Eigen::Vector3d(0.1, -0.2, 0.3) + 0.5 * Ra.col(0), Ra, Eigen::Matrix3d::Identity()));
  cases.push_back(single(Eigen::Vector3d(0.1, -0.2, 0.3) + 0.4 * Ra.col(0) + 0.1 * Ra.col(2),
                         exp_map(Eigen::Vector3d(2.5, 0.1, 0.0)) * Ra, Eigen::Matrix3d::Identity()));
  cases.push_back(single(Eigen::Vector3d(0.4, 0.1, 0.2), Ra * exp_map(Eigen::Vector3d(0, 0.2, 0.9)),
                         exp_map(Eigen::Vector3d(0, 0, 0.9))));
  for (std::size_t k = 0; k < cases.size(); ++k) {
    const auto& [e, s] = cases[k];
    Eigen::Matrix<double, 7, 1> d, dp, dm;
    Eigen::Matrix<double, 7, 12> G;
    element_kinematics(e, s, d, &G);
    for (int j = 0; j < 12; ++j) {
      BeamState p = s, m = s;
      const int node = j < 6 ? e.a : e.b, c = j % 6;
      Eigen::VectorXd dq = Eigen::VectorXd::Zero(6 * static_cast<Eigen::Index>(s.position.size()));
      dq(6 * node + c) = kStep;
      apply_increment(p, dq);
      apply_increment(m, -dq);
      element_kinematics(e, p, dp, nullptr);
      element_kinematics(e, m, dm, nullptr);
      const Eigen::Matrix<double, 7, 1> column = (dp - dm) / (2 * kStep);
      EXPECT_LT((column - G.col(j)).lpNorm<Eigen::Infinity>(), kJacobianTolerance) << "case " << k << ", DoF " << j;
    }
  }
}

TEST(Beam, ForcesAreTheGradientOfTheEnergy) {
  Bent b;
  Eigen::VectorXd g;
  b.tree.internal_forces(b.state, g);
  const double eps = 1e-6;
  for (int i = 0; i < b.tree.dof(); ++i) {
    double e[2];
    for (int s = 0; s < 2; ++s) {
      BeamState p = b.state;
      Eigen::VectorXd dq = Eigen::VectorXd::Zero(b.tree.dof());
      dq(i) = s ? -eps : eps;
      apply_increment(p, dq);
      e[s] = b.tree.energy(p);
    }
    EXPECT_NEAR((e[0] - e[1]) / (2 * eps), g(i), kFiniteDifferenceTolerance * g.lpNorm<Eigen::Infinity>()) << i;
  }
}

TEST(Beam, StiffnessIsTheDerivativeOfTheForces) {
  // Stress-free (a rigidly moved rest shape) and stretched-and-bent with every element Hessian
  // positive definite: the stiffness is the exact Hessian.
  Cantilever c(4, 2.0, 0.1, BeamMaterial{});
  const Eigen::Matrix3d R = exp_map(Eigen::Vector3d(0.7, -0.2, 1.3));
  for (auto& x : c.state.position) x = R * x;
  for (auto& Q : c.state.rotation) Q = R * Q;
  Eigen::VectorXd g;
  Eigen::SparseMatrix<double> K, Kx;
  c.tree.forces_and_stiffness(c.state, g, K);
  c.tree.exact_stiffness(c.state, Kx);
  EXPECT_LT((Eigen::MatrixXd(K) - Eigen::MatrixXd(Kx)).norm() / Eigen::MatrixXd(K).norm(), kFiniteDifferenceTolerance);
  // Under tension and a moderate bend.
  Cantilever t(4, 2.0, 0.1, BeamMaterial{});
  Eigen::VectorXd load = Eigen::VectorXd::Zero(t.tree.dof());
  load(6 * 4) = 20.0;      // axial pull
  load(6 * 4 + 1) = 0.01;  // a little shear
  solve_static(t.tree, t.state, t.clamped(), load, 2, 1e-9);
  t.tree.forces_and_stiffness(t.state, g, K);
  t.tree.exact_stiffness(t.state, Kx);
  EXPECT_LT((Eigen::MatrixXd(K) - Eigen::MatrixXd(Kx)).norm() / Eigen::MatrixXd(Kx).norm(), 1e-5);
}

TEST(Beam, StiffnessStaysPositiveSemiDefiniteWhenTheExactHessianIsNot) {
  Bent b;
  Eigen::VectorXd g;
  Eigen::SparseMatrix<double> K, Kx;
  b.tree.forces_and_stiffness(b.state, g, K);
  b.tree.exact_stiffness(b.state, Kx);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> ek{Eigen::MatrixXd(K)}, ex{Eigen::MatrixXd(Kx)};
  EXPECT_GT(ek.eigenvalues().minCoeff(), -1e-9 * ek.eigenvalues().maxCoeff());
  RecordProperty("exact_min_eigenvalue", std::to_string(ex.eigenvalues().minCoeff()));
  // The projection changes the tangent only where the exact one is indefinite.
  const double rel = (Eigen::MatrixXd(K) - Eigen::MatrixXd(Kx)).norm() / Eigen::MatrixXd(Kx).norm();
  RecordProperty("projection_share", std::to_string(rel));
  EXPECT_LT(rel, 0.5);
}

TEST(Beam, ElementTangentIsTheProjectedExactHessian) {
  // Each element's tangent against the central-difference Hessian of its own energy gradient
  // (BeamTree::exact_stiffness), with the negative eigenvalues made positive as the tangent
  // does: the closed-form geometric stiffness, indefinite or not, at relative rotations below
  // and above the series thresholds (0.01 and 0.1 rad) and at a branch point.
  constexpr double kHessianTolerance = 1e-6;  // relative, Frobenius
  Bent b;
  BeamState strong = b.state;  // relative node rotations of ~0.3–1 rad, compressed elements
  for (std::size_t i = 0; i < strong.rotation.size(); ++i)
    strong.rotation[i] = exp_map(Eigen::Vector3d(0.3 * static_cast<double>(i), -0.2, 0.25 * static_cast<double>(i % 2))) * strong.rotation[i];
  strong.position[1] -= 0.05 * (strong.position[1] - strong.position[0]);
  BeamState gentle = b.state;  // nearly straight: relative rotations below 0.01 rad
  for (std::size_t i = 0; i < gentle.rotation.size(); ++i) {
    gentle.position[i] = Eigen::Vector3d(0.5 * static_cast<double>(i), 0.001 * static_cast<double>(i * i), 0);
    gentle.rotation[i] = exp_map(Eigen::Vector3d(0.002 * static_cast<double>(i), 0, 0.004 * static_cast<double>(i)));
  }
  gentle.position[4] = gentle.position[2] + 0.45 * (exp_map(Eigen::Vector3d(0, 0, 1.0)) * Eigen::Vector3d::UnitX());
  int indefinite = 0;
  for (const BeamState* state : {&b.state, &strong, &gentle})
    for (std::size_t k = 0; k < b.tree.elements().size(); ++k) {
      const BeamElement& e = b.tree.elements()[k];
      BeamTree single(b.tree.node_count(), {e}, b.tree.material());
      Eigen::SparseMatrix<double> H;
      single.exact_stiffness(*state, H);
      const Eigen::MatrixXd Hd(H);
      Eigen::Matrix<double, 12, 12> He;
      for (int i = 0; i < 12; ++i)
        for (int j = 0; j < 12; ++j)
          He(i, j) = Hd(6 * (i < 6 ? e.a : e.b) + i % 6, 6 * (j < 6 ? e.a : e.b) + j % 6);
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 12, 12>> eig(He);
      if (eig.eigenvalues().minCoeff() < -1e-6 * eig.eigenvalues().cwiseAbs().maxCoeff()) ++indefinite;
      const Eigen::Matrix<double, 12, 12> projected =
          eig.eigenvectors() * eig.eigenvalues().cwiseAbs().asDiagonal() * eig.eigenvectors().transpose();
      BeamTree::ElementTangent t;
      b.tree.element_tangent(k, *state, t);
      EXPECT_LT((t.K - projected).norm(), kHessianTolerance * projected.norm()) << "element " << k;
    }
  EXPECT_GT(indefinite, 0);  // the case the projection is for was exercised
}

TEST(Beam, TangentProjectionMatchesTheFullEigenDecomposition) {
  // project_element_tangent_to_absolute_eigenvalues (the rigid rotations' Schur complement and
  // Newton on its 3×3 eigenvalues) against V|Λ|Vᵀ from a full 9×9 decomposition, on element-like
  // matrices: a material part with stiffnesses spread over 1e-3…1e3 whose null space is exactly
  // the element's rigid rotations, plus a symmetric geometric part from 1e-8 (tiny negative
  // eigenvalues, as for most filopodium elements) up to 1e2 (C indefinite: the full
  // decomposition itself), in random frames and chord lengths.
  constexpr double kProjectionTolerance = 1e-12;  // relative, Frobenius
  using Matrix9d = Eigen::Matrix<double, 9, 9>;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  int negative_counts[10] = {};
  int unchanged = 0;
  for (int trial = 0; trial < 400; ++trial) {
    const Eigen::Matrix3d E = exp_map(Eigen::Vector3d(3 * u(rng), 3 * u(rng), 3 * u(rng)));
    const double l = 0.05 + 2.0 * (u(rng) + 1.0);
    // Rigid rotations y(ω) = (ω × c/√2, ω, ω), c = l e1, and an orthonormal complement of them.
    Eigen::Matrix<double, 9, 3> Y;
    Y.topRows<3>() = -M_SQRT1_2 * l * hat(E.col(0));
    Y.middleRows<3>(3).setIdentity();
    Y.bottomRows<3>().setIdentity();
    const Matrix9d Q = Eigen::HouseholderQR<Eigen::Matrix<double, 9, 3>>(Y).householderQ();
    Eigen::Matrix<double, 6, 6> D = Eigen::Matrix<double, 6, 6>::Zero();
    for (int i = 0; i < 6; ++i) D(i, i) = std::pow(10.0, 3.0 * u(rng));
    const Eigen::Matrix<double, 9, 6> Nc = Q.rightCols<6>();
    Matrix9d G;
    for (int i = 0; i < 9; ++i)
      for (int j = 0; j <= i; ++j) G(i, j) = G(j, i) = u(rng);
    const double scale = std::pow(10.0, -8.0 + 10.0 * (trial % 20) / 19.0);
    const Matrix9d M = Nc * D * Nc.transpose() + scale * G;
    Eigen::SelfAdjointEigenSolver<Matrix9d> eig(M);
    const bool indefinite = eig.eigenvalues().minCoeff() < -kTangentDefinitenessTolerance * M.trace();
    const Matrix9d expected =
        indefinite ? Matrix9d(eig.eigenvectors() * eig.eigenvalues().cwiseAbs().asDiagonal() * eig.eigenvectors().transpose())
                   : M;
    int negatives = 0;
    for (int i = 0; i < 9; ++i) negatives += eig.eigenvalues()(i) < 0.0;
    ++negative_counts[negatives];
    Matrix9d projected = M;
    const bool changed = project_element_tangent_to_absolute_eigenvalues(projected, E, l);
    EXPECT_EQ(changed, indefinite) << "trial " << trial;
    EXPECT_LT((projected - expected).norm(), kProjectionTolerance * M.norm()) << "trial " << trial << ", scale " << scale;
    if (!changed) {
      ++unchanged;
      EXPECT_EQ(projected, M);
    }
  }
  EXPECT_GT(negative_counts[1], 0);
  EXPECT_GT(negative_counts[2], 0);
  EXPECT_GT(negative_counts[4] + negative_counts[5] + negative_counts[6], 0);  // beyond the rigid rotations
  EXPECT_GT(unchanged, 0);
}

TEST(Beam, ResultsAreTheSameInSIAndInMicronPiconewtonUnits) {
  // The same cantilever in µm/pN (E = 1 kPa = 1e3 pN/µm²) and in m/N (E = 1e3 Pa).
  BeamMaterial um, si;
  um.young_modulus_pn_per_um2 = 1e3;
  si.young_modulus_pn_per_um2 = 1e3;
  Cantilever a(10, 3.0, 0.25, um), b(10, 3e-6, 0.25e-6, si);
  Eigen::VectorXd la = Eigen::VectorXd::Zero(a.tree.dof()), lb = la;
  la(6 * 10 + 1) = 2.0;     // 2 pN
  lb(6 * 10 + 1) = 2e-12;   // 2 pN in N
  solve_static(a.tree, a.state, a.clamped(), la, 4, 1e-10);
  solve_static(b.tree, b.state, b.clamped(), lb, 4, 1e-22);
  for (int i = 0; i <= 10; ++i) EXPECT_NEAR(a.state.position[i].y(), b.state.position[i].y() * 1e6, 1e-9);
}

TEST(Beam, VerySlenderBeamStaysFinite) {
  // L/r = 1000 under a large end load.
  BeamMaterial m;
  const double L = 50.0, r = 0.05;
  const double EI = m.young_modulus_pn_per_um2 * M_PI * std::pow(r, 4) / 4.0;
  Cantilever c(40, L, r, m);
  Eigen::VectorXd load = Eigen::VectorXd::Zero(c.tree.dof());
  load(6 * 40 + 1) = 5.0 * EI / (L * L);
  solve_static(c.tree, c.state, c.clamped(), load, 10, 1e-7 * load(6 * 40 + 1));
  EXPECT_NEAR(c.state.position[40].y() / L, 0.71379, 0.01);
}
