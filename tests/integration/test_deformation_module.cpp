// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-deformation end to end, on files made by the real filogen-geometry: --init writes the
// rest state, a step moves the body and bends the filopodia, deterministically; bad inputs stop
// with a clear message and nothing written.
#include <gtest/gtest.h>
#include <unistd.h>

#include <Eigen/Core>
#include <fmt/format.h>
#include <filesystem>
#include <fstream>
#include <string>

#include "common/h5.h"
#include "common/sha256.h"
#include "tests/support/expect.h"
#include "tests/support/run_command.h"

namespace fs = std::filesystem;
using namespace filogen;

namespace {

const std::string kGeometry = FILOGEN_BIN_DIR "/filogen-geometry";
const std::string kDeformation = FILOGEN_BIN_DIR "/filogen-deformation";

filogen::testing::CommandResult sh(const std::string& c) { return filogen::testing::run_command(c); }

class DeformationModule : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("filogen-deformation-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
            "-" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    for (const char* s : {"s0", "s1", "s2"}) fs::create_directories(dir_ / s);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  fs::path params(const std::string& extra = "") {
    const fs::path p = dir_ / "params.toml";
    std::ofstream(p) << "[run]\nseed = 5\n"
                     << "[cell]\nradius_um = 4.0\nmesh_size_um = 1.6\n"
                     << "[filopodia]\ncount = 4\np_branch = 0.5\np_appear = 0.0\np_disappear = 0.0\ntip_force_pn = 2.0\n"
                     << "r_m_um = 0.25\nr_epsilon_um = 0.05\ninitial_length_um = { uniform = [1.5, 2.5], per = \"filopodium\" }\n"
                     << "[growth]\nmethod = \"hybrid\"\n"
                     << extra;
    return p;
  }
  std::string geometry_init(const fs::path& p) {
    return kGeometry + " --params " + p.string() + " --step 0 --init --out " + (dir_ / "s0/geometry.h5").string();
  }
  std::string deformation_init(const fs::path& p) {
    return kDeformation + " --params " + p.string() + " --step 0 --init --geometry " + (dir_ / "s0/geometry.h5").string() +
           " --out " + (dir_ / "s0/deformation.h5").string();
  }
  std::string geometry_step(const fs::path& p, int n) {
    // (fmt, not "s" + std::to_string(…): that raised GCC 12's false -Wrestrict.)
    const fs::path prev = dir_ / fmt::format("s{}", n - 1), cur = dir_ / fmt::format("s{}", n);
    return kGeometry + " --params " + p.string() + " --step " + std::to_string(n) + " --geometry " +
           (prev / "geometry.h5").string() + " --deformation " + (prev / "deformation.h5").string() + " --out " +
           (cur / "geometry.h5").string();
  }
  std::string deformation_step(const fs::path& p, int n, const fs::path& out) {
    // (fmt, not "s" + std::to_string(…): that raised GCC 12's false -Wrestrict.)
    const fs::path prev = dir_ / fmt::format("s{}", n - 1), cur = dir_ / fmt::format("s{}", n);
    return kDeformation + " --params " + p.string() + " --step " + std::to_string(n) + " --deformation " +
           (prev / "deformation.h5").string() + " --geometry " + (cur / "geometry.h5").string() + " --out " +
           out.string();
  }
  /// Runs init and step 1 of geometry and deformation.
  void run_two_steps(const fs::path& p) {
    for (const auto& c : {geometry_init(p), deformation_init(p), geometry_step(p, 1),
                          deformation_step(p, 1, dir_ / "s1/deformation.h5")}) {
      const auto r = sh(c);
      ASSERT_EQ(r.exit_code, 0) << c << "\n" << r.output;
    }
  }
  fs::path dir_;
};

Eigen::MatrixXd rows(const h5::Array<double>& a) {
  Eigen::MatrixXd m(a.shape[0], a.shape[1]);
  for (std::size_t i = 0; i < a.shape[0]; ++i)
    for (std::size_t j = 0; j < a.shape[1]; ++j) m(i, j) = a.data[i * a.shape[1] + j];
  return m;
}

}  // namespace

TEST_F(DeformationModule, InitThenAStepMovesTheCellAndKeepsTheBasesOnTheBody) {
  const auto p = params();
  run_two_steps(p);
  const h5::Reader d0(dir_ / "s0/deformation.h5", FileKind::deformation);
  const h5::Reader d1(dir_ / "s1/deformation.h5", FileKind::deformation);
  // At init the body is at rest.
  EXPECT_EQ(d0.read<double>("/cell/vertices").data, d0.read<double>("/cell/rest_vertices").data);
  // After a step it moved (trajectory, rotation, pressures) but stayed gently deformed and has
  // the same topology.
  const Eigen::MatrixXd x0 = rows(d0.read<double>("/cell/vertices")), x1 = rows(d1.read<double>("/cell/vertices"));
  EXPECT_EQ(d0.read<std::int32_t>("/cell/tetrahedra").data, d1.read<std::int32_t>("/cell/tetrahedra").data);
  EXPECT_GT((x1 - x0).rowwise().norm().maxCoeff(), 1e-3);
  EXPECT_LT((x1 - x0).rowwise().norm().maxCoeff(), 2.0);
  // Every filopodium's base node sits on its mapped point in its tetrahedron (within 1e-3 µm).
  const h5::Reader g1(dir_ / "s1/geometry.h5", FileKind::geometry);
  const auto parent = d1.read<std::int32_t>("/filopodia/nodes/parent");
  const auto filo = d1.read<std::int32_t>("/filopodia/nodes/filopodium");
  const Eigen::MatrixXd pos = rows(d1.read<double>("/filopodia/nodes/position"));
  const auto f_id = g1.read<std::int32_t>("/filopodia/filopodium/id");
  const auto f_tet = g1.read<std::int32_t>("/filopodia/filopodium/base_tetrahedron");
  const auto f_bary = g1.read<double>("/filopodia/filopodium/base_barycentric");
  const auto tets = d1.read<std::int32_t>("/cell/tetrahedra");
  int bases = 0;
  for (std::size_t i = 0; i < parent.size(); ++i) {
    if (parent.data[i] != -1) continue;
    std::size_t k = 0;
    while (f_id.data[k] != filo.data[i]) ++k;
    Eigen::Vector3d r = Eigen::Vector3d::Zero();
    for (int c = 0; c < 4; ++c) r += f_bary.data[4 * k + c] * x1.row(tets.data[4 * f_tet.data[k] + c]).transpose();
    EXPECT_LT((pos.row(i).transpose() - r).norm(), 1e-3) << "filopodium " << filo.data[i];
    ++bases;
  }
  EXPECT_EQ(bases, 4);
  // The tips bent under their forces: some node moved laterally by at least 10 nm.
  const h5::Reader g0(dir_ / "s1/geometry.h5", FileKind::geometry);
  const Eigen::MatrixXd before = rows(g0.read<double>("/filopodia/nodes/position"));
  EXPECT_GT((pos - before).rowwise().norm().maxCoeff(), 0.01);
}

TEST_F(DeformationModule, RerunIsByteIdenticalAndTheNextStepContinues) {
  const auto p = params();
  run_two_steps(p);
  const auto again = sh(deformation_step(p, 1, dir_ / "s1/again.h5"));
  ASSERT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(sha256_file(dir_ / "s1/deformation.h5"), sha256_file(dir_ / "s1/again.h5"));
  for (const auto& c : {geometry_step(p, 2), deformation_step(p, 2, dir_ / "s2/deformation.h5")}) {
    const auto r = sh(c);
    ASSERT_EQ(r.exit_code, 0) << c << "\n" << r.output;
  }
  const h5::Reader d2(dir_ / "s2/deformation.h5", FileKind::deformation);
  EXPECT_TRUE(d2.has("/filopodia/bases/rest_rotation"));
}

TEST_F(DeformationModule, BadInputsStopWithAClearMessageAndWriteNothing) {
  const auto p = params();
  run_two_steps(p);
  const fs::path out = dir_ / "s1/bad.h5";
  // An internal step longer than ΔT.
  const auto long_step = params("[deformation]\ninternal_step_s = 30.0\n");
  auto r = sh(deformation_step(long_step, 1, out));
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_CONTAINS(r.output, "internal_step_s");
  EXPECT_FALSE(fs::exists(out));
  // A negative Young's modulus is refused before any work.
  const auto bad_e = params("[deformation]\nyoung_modulus_cell_kpa = -5.0\n");
  r = sh(deformation_step(bad_e, 1, out));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_CONTAINS(r.output, "young_modulus_cell_kpa");
  EXPECT_FALSE(fs::exists(out));
  // A trajectory file that does not exist.
  const auto csv = params("[motion]\ntrajectory = \"csv\"\ntrajectory_file = \"" + (dir_ / "nope.csv").string() + "\"\n");
  r = sh(deformation_step(csv, 1, out));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_CONTAINS(r.output, "nope.csv");
  EXPECT_FALSE(fs::exists(out));
  // A truncated previous deformation.h5.
  fs::copy_file(dir_ / "s0/deformation.h5", dir_ / "s0/full.h5");
  fs::resize_file(dir_ / "s0/deformation.h5", fs::file_size(dir_ / "s0/deformation.h5") / 2);
  r = sh(deformation_step(p, 1, out));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_CONTAINS(r.output, "deformation.h5");
  EXPECT_FALSE(fs::exists(out));
  fs::rename(dir_ / "s0/full.h5", dir_ / "s0/deformation.h5");
}

TEST_F(DeformationModule, ADegenerateBodyTetrahedronIsRejectedByName) {
  const auto p = params();
  ASSERT_EQ(sh(geometry_init(p)).exit_code, 0);
  // Rewrite the step-0 geometry with tetrahedron 7 collapsed (two equal vertices).
  const fs::path src = dir_ / "s0/geometry.h5", bad = dir_ / "s0/bad-geometry.h5";
  {
    const h5::Reader g(src, FileKind::geometry);
    h5::Writer w(bad, FileKind::geometry, g.provenance());
    for (const auto& d : g.summary().datasets) {
      switch (d.dtype) {
        case Dtype::float64: w.write(d.path, g.read<double>(d.path)); break;
        case Dtype::int64: w.write(d.path, g.read<std::int64_t>(d.path)); break;
        case Dtype::uint16: w.write(d.path, g.read<std::uint16_t>(d.path)); break;
        default: {
          auto a = g.read<std::int32_t>(d.path);
          if (d.path == "/cell/tetrahedra") a.data[4 * 7 + 1] = a.data[4 * 7];
          w.write(d.path, a);
        }
      }
    }
    w.commit();
  }
  const auto r = sh(kDeformation + " --params " + p.string() + " --step 0 --init --geometry " + bad.string() +
                    " --out " + (dir_ / "s0/deformation.h5").string());
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_CONTAINS(r.output, "tetrahedron 7");
  EXPECT_FALSE(fs::exists(dir_ / "s0/deformation.h5"));
}
