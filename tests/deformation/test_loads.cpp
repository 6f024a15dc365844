// SPDX-License-Identifier: GPL-3.0-or-later
// Loads of the deformation module (pressures, trajectories, rotations, the motion handle), the
// fill-free factorization of beam trees, and unit independence of the body model.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/SparseCholesky>
#include <cmath>
#include <filesystem>
#include <functional>
#include <fstream>
#include <unistd.h>

#include "common/error.h"
#include "deformation_module/beam.h"
#include "deformation_module/implicit_euler.h"
#include "deformation_module/loads.h"
#include "common/atomic_file.h"
#include "deformation_module/sparse_cholesky.h"
#include "tests/deformation/tet_fixtures.h"
#include "tests/support/expect.h"

using namespace filogen::deformation;
namespace fs = std::filesystem;

namespace {

TetBody box(double E = 5e4) {
  const auto m = filogen::deformation::testing::make_box_mesh(4, 4, 2, Eigen::Vector3d(8, 8, 4), Eigen::Vector3d(-4, -4, -2));
  BodyMaterial mat;
  mat.young_modulus_pn_per_um2 = E;
  return TetBody(m.vertices, m.tetrahedra, mat);
}

fs::path temp_file(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / (name + "-" + std::to_string(getpid()) + ".csv");
  std::ofstream(p) << text;
  return p;
}

}  // namespace

TEST(Loads, SurfaceIsClosedAndOutward) {
  const TetBody b = box();
  const BodySurface s = body_surface(b);
  // A closed oriented surface: Σ n dA = 0 and the divergence theorem gives the volume.
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double volume = 0.0;
  const auto& X = b.rest_vertices();
  for (const auto& f : s.faces) {
    const Eigen::Vector3d an = 0.5 * (X[f[1]] - X[f[0]]).cross(X[f[2]] - X[f[0]]);
    sum += an;
    volume += an.dot(X[f[0]] + X[f[1]] + X[f[2]]) / 9.0;
  }
  EXPECT_LT(sum.norm(), 1e-12);
  EXPECT_NEAR(volume, 8.0 * 8.0 * 4.0, 1e-9);
}

TEST(Loads, PressurePeaksAtPcbAndAUniformPressureHasNoNetForce) {
  const TetBody b = box();
  const BodySurface s = body_surface(b);
  const PressureField f = draw_pressure_field(b, s, 500.0, 7, 3);
  double peak = 0.0;
  for (auto v : s.vertices) peak = std::max(peak, std::abs(f.at(b.rest_vertices()[v])));
  EXPECT_NEAR(peak, 500.0, 1e-9);
  // Deterministic per (seed, step), different between steps.
  EXPECT_EQ(draw_pressure_field(b, s, 500.0, 7, 3).amplitudes, f.amplitudes);
  EXPECT_NE(draw_pressure_field(b, s, 500.0, 7, 4).amplitudes, f.amplitudes);
  // A uniform pressure p on a closed surface: zero net force, and its virtual work on a
  // uniform expansion x → (1+ε)x is −p · 3V ε.
  PressureField uniform;
  uniform.centres = {Eigen::Vector3d::Zero()};
  uniform.amplitudes = {100.0};
  uniform.width_um = 1e6;  // flat over the body
  const Eigen::VectorXd x = b.rest_positions();
  const Eigen::VectorXd F = pressure_forces(s, face_pressures(b, s, uniform), x);
  Eigen::Vector3d net = Eigen::Vector3d::Zero();
  double work = 0.0;
  for (int i = 0; i < b.vertex_count(); ++i) {
    net += F.segment<3>(3 * i);
    work += F.segment<3>(3 * i).dot(x.segment<3>(3 * i));
  }
  EXPECT_LT(net.norm(), 1e-9);
  EXPECT_NEAR(work, -100.0 * 3.0 * 256.0, 1e-6);
}

TEST(Loads, RandomWalkHasThePrescribedMeanSpeedAndStaysInThePlane) {
  filogen::MotionParams m;
  m.speed_um_per_s = 0.02;
  m.persistence_s = 100.0;
  const double dt = 20.0, T = 20.0 * 20000;
  const Trajectory t(m, 11, dt, T);
  double sum = 0.0;
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d d = t.displacement_at((i + 1) * dt) - t.displacement_at(i * dt);
    EXPECT_EQ(d.z(), 0.0);
    sum += d.norm() / dt;
  }
  EXPECT_NEAR(sum / 20000, 0.02, 0.02 * 0.05);  // mean speed within 5%
  EXPECT_EQ(Trajectory(m, 11, dt, 200.0).displacement_at(100.0), t.displacement_at(100.0));  // no state
  EXPECT_EQ(t.displacement_at(0.0), Eigen::Vector3d::Zero());
}

TEST(Loads, CsvTrajectoryIsInterpolatedRelativeToItsFirstRow) {
  const fs::path p = temp_file("traj", "t_s,x_um,y_um,z_um\n0,10,20,30\n20,12,20,30\n40,12,26,31\n");
  filogen::MotionParams m;
  m.trajectory = "csv";
  m.trajectory_file.value = p.string();
  const Trajectory t(m, 1, 20.0, 40.0);
  EXPECT_LT((t.displacement_at(10.0) - Eigen::Vector3d(1, 0, 0)).norm(), 1e-12);
  EXPECT_LT((t.displacement_at(30.0) - Eigen::Vector3d(2, 3, 0.5)).norm(), 1e-12);
  fs::remove(p);
}

TEST(Loads, BadCsvTrajectoriesAreRejectedWithTheLine) {
  filogen::MotionParams m;
  m.trajectory = "csv";
  const struct {
    const char* text;
    const char* message;
  } cases[] = {{"t_s,x_um,y_um,z_um\n0,0,0,0\n20,1,2\n", ":3: expected t_s,x_um,y_um,z_um, got \"20,1,2\""},
               {"0,0,0,0\n20,1,1,1\n10,2,2,2\n", ":3: times must increase"},
               {"0,0,0,0\n10,1,1,1\n", "covers t = 0"}};
  for (const auto& c : cases) {
    const fs::path p = temp_file("bad", c.text);
    m.trajectory_file.value = p.string();
    try {
      Trajectory(m, 1, 20.0, 40.0);
      ADD_FAILURE() << c.text;
    } catch (const filogen::InputError& e) {
      EXPECT_CONTAINS(e.what(), c.message);
    }
    fs::remove(p);
  }
  m.trajectory_file.value = "/nonexistent/t.csv";
  EXPECT_THROW(Trajectory(m, 1, 20.0, 40.0), filogen::InputError);
}

TEST(Loads, StepRotationHasAngleGammaAndUniformAxes) {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (int s = 1; s <= 4000; ++s) {
    const Eigen::Vector3d r = step_rotation(0.1, 5, s);
    ASSERT_NEAR(r.norm(), 0.1, 1e-12);
    mean += r / 0.1;
  }
  EXPECT_LT((mean / 4000).norm(), 4.0 / std::sqrt(4000.0));  // isotropic: mean axis ≈ 0
}

TEST(Loads, HandleIsTheNearCentreVertices) {
  const TetBody b = box();
  const auto h = handle_vertices(b);
  ASSERT_GE(h.size(), 4u);
  const double r_eq = std::cbrt(3.0 * 256.0 / (4.0 * M_PI));
  for (auto v : h) EXPECT_LE(b.rest_vertices()[v].norm(), std::max(0.3 * r_eq, 2.0) + 1e-9);
  EXPECT_NEAR(handle_stiffness_pn_per_um(b), 10.0 * 5e4 * r_eq, 1e-6);
}

/// The implicit-Euler matrix of a small branched beam tree: base 9, chain 9-8-7-6-5 (tip 5), at
/// node 7 a side branch 7-4-3 (tip 3) and at node 8 a side branch 8-2-1-0; every parent has a
/// higher index than its children. `renumber` maps each node to its index in the matrix.
Eigen::SparseMatrix<double> branched_tree_matrix(const std::function<int(int)>& renumber = [](int i) { return i; }) {
  BeamMaterial m;
  const std::vector<std::pair<int, int>> links = {{9, 8}, {8, 7}, {7, 6}, {6, 5}, {7, 4}, {4, 3}, {8, 2}, {2, 1}, {1, 0}};
  std::vector<BeamElement> e;
  for (const auto& [a, b] : links) e.push_back({renumber(a), renumber(b), 0.1, 0.5});
  BeamTree tree(10, e, m);
  BeamState s;
  s.position.resize(10);
  s.rotation.assign(10, Eigen::Matrix3d::Identity());
  for (int i = 0; i < 10; ++i) s.position[static_cast<std::size_t>(renumber(i))] = Eigen::Vector3d(0.5 * (9 - i), 0.1 * i, 0);
  LinearizedObject o;
  tree.forces_and_stiffness(s, o.g, o.K);
  o.mass = tree.lumped_mass();
  o.drag = tree.lumped_drag(1e-3);
  o.f = Eigen::VectorXd::Zero(tree.dof());
  Eigen::SparseMatrix<double> A;
  Eigen::VectorXd b;
  implicit_euler_system(o, Eigen::VectorXd::Zero(tree.dof()), 1.0, {0.1, 0.1}, &A, b);
  return A;
}

TEST(SparseCholesky, ABeamTreeNumberedLeavesFirstFactorizesWithoutFill) {
  const Eigen::SparseMatrix<double> A = branched_tree_matrix();
  SparseCholesky chol(SparseCholesky::Kind::tree);
  chol.factorize(A, "tree");
  const Eigen::SparseMatrix<double> lower = A.triangularView<Eigen::Lower>();
  EXPECT_EQ(chol.factor_nonzeros(), lower.nonZeros());
  // The solves are those of a dense factorization, one right-hand side or six.
  const Eigen::MatrixXd dense = Eigen::MatrixXd(A);
  const Eigen::VectorXd rhs = Eigen::VectorXd::LinSpaced(A.rows(), -1, 1);
  const Eigen::VectorXd x = chol.solve(rhs);
  constexpr double kRoundOffRelative = 1e-12;
  EXPECT_LT((x - dense.llt().solve(rhs)).norm(), kRoundOffRelative * x.norm());
  EXPECT_LT((A * x - rhs).norm(), kRoundOffRelative * rhs.norm() * dense.norm());
  const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), 6);
  const Eigen::MatrixXd X = chol.solve(B);
  EXPECT_LT((X - dense.llt().solve(B)).norm(), kRoundOffRelative * X.norm());
}

TEST(SparseCholesky, ATreeNumberedRootFirstIsFactorizedWithFillAndSolvesTheSame) {
  // Numbered root first, a node's column holds its children below the diagonal: not the block
  // tree, so CHOLMOD factorizes it (with fill at the branch points).
  const auto reversed = [](int i) { return 9 - i; };
  const Eigen::SparseMatrix<double> A = branched_tree_matrix(reversed);
  SparseCholesky chol(SparseCholesky::Kind::tree);
  chol.factorize(A, "tree");
  const Eigen::SparseMatrix<double> lower = A.triangularView<Eigen::Lower>();
  EXPECT_GT(chol.factor_nonzeros(), lower.nonZeros());
  const Eigen::VectorXd rhs = Eigen::VectorXd::LinSpaced(A.rows(), -1, 1);
  const Eigen::VectorXd x = chol.solve(rhs);
  EXPECT_LT((x - Eigen::MatrixXd(A).llt().solve(rhs)).norm(), 1e-12 * x.norm());
}

TEST(SparseCholesky, ATreeMatrixThatIsNotPositiveDefiniteIsANumericalErrorNamingIt) {
  Eigen::SparseMatrix<double> A = branched_tree_matrix();
  A.coeffRef(6 * 4 + 2, 6 * 4 + 2) = -1.0;  // node 4's z row
  SparseCholesky chol(SparseCholesky::Kind::tree);
  try {
    chol.factorize(A, "filopodium 3");
    FAIL() << "no error";
  } catch (const filogen::Error& e) {
    EXPECT_EQ(e.code(), filogen::ExitCode::numerical);
    EXPECT_CONTAINS(std::string(e.what()), "filopodium 3: the implicit-Euler matrix is not positive definite");
  }
}

/// The implicit-Euler matrix of a body at rest (h = 5 s, r_K = 0.1 s, r_M = 0.1 /s, a tiny mass
/// and drag per DoF), as the per_run factorization makes it.
Eigen::SparseMatrix<double> rest_implicit_euler_matrix(const TetBody& b) {
  LinearizedObject o;
  b.internal_forces_and_stiffness(b.rest_positions(), o.g, o.K);
  o.mass = Eigen::VectorXd::Constant(o.g.size(), 1e-6);
  o.drag = Eigen::VectorXd::Constant(o.g.size(), 1e-3);
  o.f = Eigen::VectorXd::Zero(o.g.size());
  Eigen::SparseMatrix<double> A;
  Eigen::VectorXd rhs;
  implicit_euler_system(o, Eigen::VectorXd::Zero(o.g.size()), 5.0, {0.1, 0.1}, &A, rhs);
  return A;
}

TEST(SparseCholesky, ColumnsSolvedInAnyBatchOfBlocksOfSixAreBitIdentical) {
  // The coupling solves each base's 6 compliance columns either with other bases' or on their own
  // and caches them (coupled_system.cpp): a column's bits must not depend on its batch. A body
  // of the presets' size (12 × 12 × 6 cells, 5k DoFs), so the supernodes are large enough for the
  // dense kernels.
  const auto m = filogen::deformation::testing::make_box_mesh(12, 12, 6, Eigen::Vector3d(24, 24, 12),
                                                               Eigen::Vector3d(-12, -12, -6));
  const TetBody b(m.vertices, m.tetrahedra, BodyMaterial{});
  const Eigen::SparseMatrix<double> A = rest_implicit_euler_matrix(b);
  SparseCholesky chol(SparseCholesky::Kind::body);
  chol.factorize(A, "body");
  const Eigen::MatrixXd B = Eigen::MatrixXd::Random(A.rows(), 60);
  const Eigen::MatrixXd all = chol.solve(B);
  for (int width : {6, 12, 30, 54})
    for (int first = 0; first + width <= 60; first += 6)
      ASSERT_EQ(chol.solve(Eigen::MatrixXd(B.middleCols(first, width))), all.middleCols(first, width))
          << width << " columns from " << first;
}

TEST(SparseCholesky, ASavedBodyFactorLoadsBackAndSolvesBitForBit) {
  // The implicit-Euler matrix of a box body; its factor saved, loaded in another solver (as
  // another process would), and used for solves and for a refactorization of the same pattern.
  const TetBody b = box();
  const Eigen::SparseMatrix<double> A = rest_implicit_euler_matrix(b);
  SparseCholesky made(SparseCholesky::Kind::body);
  made.factorize(A, "body");
  const fs::path file = fs::temp_directory_path() / ("filogen-factor-" + std::to_string(getpid()) + ".bin");
  const std::string key(64, 'a'), other(64, 'b');
  filogen::write_file_atomically(file, made.saved_bytes(key));
  const Eigen::VectorXd x = Eigen::VectorXd::LinSpaced(A.rows(), -1, 1);
  Eigen::MatrixXd X(A.rows(), 3);
  X << x, x.reverse(), Eigen::VectorXd::Ones(A.rows());
  {
    SparseCholesky loaded(SparseCholesky::Kind::body);
    ASSERT_TRUE(loaded.load(file, key, A.rows()));
    EXPECT_EQ(loaded.solve(x), made.solve(x));  // bit for bit
    EXPECT_EQ(loaded.solve(X), made.solve(X));
    EXPECT_EQ(loaded.factorizations(), 0);
    // A refactorization analyzes the matrix (the loaded factor does not name its pattern).
    Eigen::SparseMatrix<double> A2 = A;
    A2 *= 2.0;
    loaded.factorize(A2, "body");
    made.factorize(A2, "body");
    EXPECT_EQ(loaded.analyses(), 1);
    EXPECT_LT((loaded.solve(x) - made.solve(x)).norm(), 1e-12 * made.solve(x).norm());
  }
  SparseCholesky fresh(SparseCholesky::Kind::body);
  EXPECT_FALSE(fresh.load(file, other, A.rows()));                         // another key
  EXPECT_FALSE(fresh.load(fs::path(file).concat(".none"), key, A.rows()));  // no file
  EXPECT_FALSE(fresh.load(file, key, A.rows() + 3));                        // another size
  fs::resize_file(file, fs::file_size(file) - 8);                     // damaged
  EXPECT_FALSE(fresh.load(file, key, A.rows()));
  fs::remove(file);
}

TEST(TetBodyUnits, StaticResponseIsTheSameInSIAndInMicronPiconewtonUnits) {
  // A box clamped at x = −4 with a shear load at x = +4, in µm/pN (E = 5e4 pN/µm²) and in m/N
  // (E = 5e4 Pa, lengths 1e-6, forces 1e-12): displacements agree after scaling.
  const auto mesh = filogen::deformation::testing::make_box_mesh(4, 2, 2, Eigen::Vector3d(8, 2, 2), Eigen::Vector3d(-4, -1, -1));
  auto solve = [&](double length_unit, double force_unit) {
    std::vector<Eigen::Vector3d> X;
    for (const auto& v : mesh.vertices) X.push_back(v * length_unit);
    BodyMaterial mat;
    mat.young_modulus_pn_per_um2 = 5e4 * force_unit / (length_unit * length_unit);
    const TetBody b(X, mesh.tetrahedra, mat);
    Eigen::VectorXd g;
    Eigen::SparseMatrix<double> K;
    b.internal_forces_and_stiffness(b.rest_positions(), g, K);
    std::vector<int> free;
    for (int i = 0; i < b.vertex_count(); ++i)
      if (mesh.vertices[i].x() > -4 + 1e-9)
        for (int c = 0; c < 3; ++c) free.push_back(3 * i + c);
    Eigen::SparseMatrix<double> Kf(free.size(), free.size());
    std::vector<Eigen::Triplet<double>> t;
    std::vector<int> index(3 * b.vertex_count(), -1);
    for (std::size_t k = 0; k < free.size(); ++k) index[free[k]] = static_cast<int>(k);
    for (int j = 0; j < K.outerSize(); ++j)
      for (Eigen::SparseMatrix<double>::InnerIterator it(K, j); it; ++it)
        if (index[it.row()] >= 0 && index[it.col()] >= 0) t.emplace_back(index[it.row()], index[it.col()], it.value());
    Kf.setFromTriplets(t.begin(), t.end());
    Eigen::VectorXd f = Eigen::VectorXd::Zero(free.size());
    for (int i = 0; i < b.vertex_count(); ++i)
      if (mesh.vertices[i].x() > 4 - 1e-9) f(index[3 * i + 1]) = 10.0 * force_unit;
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(Kf);
    return Eigen::VectorXd(ldlt.solve(f) / length_unit);
  };
  const Eigen::VectorXd um = solve(1.0, 1.0), si = solve(1e-6, 1e-12);
  EXPECT_LT((um - si).norm() / um.norm(), 1e-9);
}
