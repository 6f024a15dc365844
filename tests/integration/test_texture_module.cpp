// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-texture end to end on deformation.h5 files made by the test: init, a step, the
// byte-identical rerun, the schema of texture.h5, and bad inputs (exit 3, nothing written).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>

#include "common/h5.h"
#include "common/sha256.h"
#include "tests/support/run_command.h"
#include "tests/support/temp_dir.h"
#include "texture_module/synthetic.h"

namespace fs = std::filesystem;
using namespace filogen;
using namespace filogen::texture;
using filogen::testing::run_command;
using filogen::testing::TempDir;

namespace {

const std::string kTexture = FILOGEN_BIN_DIR "/filogen-texture";

/// deformation.h5 of `step`: an ellipsoid body translated by `shift` and one filopodium (k = 1)
/// leaving it along +x, `length` µm long, with 50 nm nodes.
void write_deformation(const fs::path& file, std::int64_t step, const std::string& sha, Vec3 shift, double length,
                       bool empty_body = false) {
  h5::Provenance p;
  p.module = "test";
  p.step = step;
  p.params_sha256 = sha;
  std::vector<SyntheticNode> nodes;
  const auto last = static_cast<int>(std::lround(length / 0.05));
  for (int i = 0; i <= last; ++i)
    nodes.push_back({(std::int64_t{1} << 32) | i, shift + Vec3{2.9 + 0.05 * i, 0.0, 0.0},
                     0.4 - 0.2 * i / std::max(1, last), 1, 0, i - 1});
  write_rest_deformation(file, p, empty_body ? TetMesh{} : ellipsoid_mesh(3.0, 2.0, 1.2, 6, shift), shift, nodes);
}

class TextureModule : public ::testing::Test {
 protected:
  fs::path params(std::int64_t seed = 5) {
    const fs::path p = dir_ / ("params" + std::to_string(seed) + ".toml");
    std::ofstream(p) << "[run]\nseed = " << seed
                     << "\n[texture]\nvoxel_size_um = 0.2\nboundary_width_um = 0.2\ntransition_width_um = 0.1\n"
                        "margin_um = 0.5\nreach_xy_um = 1.5\nreach_z_um = 0.5\n";
    return p;
  }
  std::string init(const fs::path& p, const fs::path& def, const fs::path& out) const {
    return kTexture + " --params " + p.string() + " --step 0 --init --deformation " + def.string() + " --out " + out.string();
  }
  std::string step(const fs::path& p, const fs::path& prev, const fs::path& def, const fs::path& tex,
                   const fs::path& out, int step = 1) const {
    return kTexture + " --params " + p.string() + " --step " + std::to_string(step) + " --prev-deformation " +
           prev.string() + " --deformation " + def.string() + " --texture " + tex.string() + " --out " + out.string();
  }
  std::string step2(const fs::path& p, const fs::path& prev, const fs::path& def, const fs::path& tex,
                    const fs::path& out) const {
    return step(p, prev, def, tex, out, 2);
  }
  TempDir dir_{"filogen-texture-module"};
};

TEST_F(TextureModule, InitThenStepWritesTheSchemaAndFollowsTheCell) {
  const fs::path p = params();
  const std::string sha = sha256_file(p);
  write_deformation(dir_ / "d0.h5", 0, sha, {0, 0, 0}, 1.0);
  write_deformation(dir_ / "d1.h5", 1, sha, {0.45, 0.0, 0.06}, 1.4);
  auto r = run_command(init(p, dir_ / "d0.h5", dir_ / "t0.h5"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_command(step(p, dir_ / "d0.h5", dir_ / "d1.h5", dir_ / "t0.h5", dir_ / "t1.h5"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const h5::Reader t0(dir_ / "t0.h5", FileKind::texture), t1(dir_ / "t1.h5", FileKind::texture);
  const auto ph0 = t0.read<std::uint32_t>("/phantom"), ph1 = t1.read<std::uint32_t>("/phantom");
  EXPECT_EQ(ph0.shape, ph1.shape);  // one grid shape for the run
  EXPECT_EQ(t0.attribute("/phantom", "voxel_size_um"), (std::vector<double>{0.2, 0.2, 0.2}));
  EXPECT_EQ(t0.attribute("/phantom", "quantization"), (std::vector<double>{64.0}));
  const auto o0 = t0.attribute("/phantom", "origin_um"), o1 = t1.attribute("/phantom", "origin_um");
  EXPECT_NEAR(o1[2] - o0[2], 0.4, 1e-9);  // x: the 0.45 µm travel, to whole voxels
  EXPECT_NEAR(o1[0] - o0[0], 0.0, 1e-9);  // z: 0.06 µm rounds to no move
  // Body particles: step 0's file holds the carriers, step 1's links to them (same values).
  EXPECT_FALSE(t0.link_target("/particles/body/tetrahedron"));
  EXPECT_EQ(t1.link_target("/particles/body/tetrahedron"), dir_ / "t0.h5");
  EXPECT_EQ(t1.link_target("/particles/body/barycentric"), dir_ / "t0.h5");
  const auto b0 = t0.read<std::int32_t>("/particles/body/tetrahedron"), b1 = t1.read<std::int32_t>("/particles/body/tetrahedron");
  EXPECT_GT(b0.dim(0), 1000u);
  EXPECT_EQ(b0.data, b1.data);
  EXPECT_EQ(t0.read<float>("/particles/body/barycentric").data, t1.read<float>("/particles/body/barycentric").data);
  EXPECT_LT(fs::file_size(dir_ / "t1.h5"), fs::file_size(dir_ / "t0.h5") / 4);
  // Labels 0, 50, 100; the filopodium grew, so it has more particles.
  const auto l1 = t1.read<std::uint16_t>("/labels");
  EXPECT_EQ(std::set<std::uint16_t>(l1.data.begin(), l1.data.end()), (std::set<std::uint16_t>{0, 50, 100}));
  EXPECT_GT(t1.read<std::uint16_t>("/particles/filopodia/label").dim(0), t0.read<std::uint16_t>("/particles/filopodia/label").dim(0));
  std::uint64_t total = 0;
  for (auto c : ph1.data) total += c;
  EXPECT_EQ(total, b1.dim(0) + t1.read<std::uint16_t>("/particles/filopodia/label").dim(0));
}

TEST_F(TextureModule, RerunIsByteIdentical) {
  const fs::path p = params();
  const std::string sha = sha256_file(p);
  write_deformation(dir_ / "d0.h5", 0, sha, {0, 0, 0}, 1.0);
  write_deformation(dir_ / "d1.h5", 1, sha, {0.1, 0.0, 0.0}, 1.2);
  ASSERT_EQ(run_command(init(p, dir_ / "d0.h5", dir_ / "t0.h5")).exit_code, 0);
  const std::string first0 = sha256_file(dir_ / "t0.h5");
  ASSERT_EQ(run_command(init(p, dir_ / "d0.h5", dir_ / "t0.h5")).exit_code, 0);
  EXPECT_EQ(sha256_file(dir_ / "t0.h5"), first0);
  ASSERT_EQ(run_command(step(p, dir_ / "d0.h5", dir_ / "d1.h5", dir_ / "t0.h5", dir_ / "t1.h5")).exit_code, 0);
  const std::string first1 = sha256_file(dir_ / "t1.h5");
  ASSERT_EQ(run_command(step(p, dir_ / "d0.h5", dir_ / "d1.h5", dir_ / "t0.h5", dir_ / "t1.h5")).exit_code, 0);
  EXPECT_EQ(sha256_file(dir_ / "t1.h5"), first1);
}

TEST_F(TextureModule, BadInputsExitThreeWithAClearMessageAndWriteNothing) {
  const fs::path p = params();
  const std::string sha = sha256_file(p);
  write_deformation(dir_ / "d0.h5", 0, sha, {0, 0, 0}, 1.0);
  write_deformation(dir_ / "d1.h5", 1, sha, {0.1, 0.0, 0.0}, 1.2);
  ASSERT_EQ(run_command(init(p, dir_ / "d0.h5", dir_ / "t0.h5")).exit_code, 0);
  // Truncated deformation.h5.
  fs::copy_file(dir_ / "d1.h5", dir_ / "trunc.h5");
  fs::resize_file(dir_ / "trunc.h5", fs::file_size(dir_ / "trunc.h5") / 2);
  auto r = run_command(step(p, dir_ / "d0.h5", dir_ / "trunc.h5", dir_ / "t0.h5", dir_ / "out.h5"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("truncated"), std::string::npos) << r.output;
  // Missing deformation.h5.
  r = run_command(step(p, dir_ / "d0.h5", dir_ / "missing.h5", dir_ / "t0.h5", dir_ / "out.h5"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("missing.h5"), std::string::npos) << r.output;
  // An empty body mesh.
  write_deformation(dir_ / "empty.h5", 0, sha, {0, 0, 0}, 1.0, true);
  r = run_command(init(p, dir_ / "empty.h5", dir_ / "out.h5"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("body mesh is empty"), std::string::npos) << r.output;
  // A later step's links lead to step 0's file, whichever step it continues from; without that
  // file the carriers are gone, and the error says where they were.
  ASSERT_EQ(run_command(step(p, dir_ / "d0.h5", dir_ / "d1.h5", dir_ / "t0.h5", dir_ / "t1.h5")).exit_code, 0);
  write_deformation(dir_ / "d2.h5", 2, sha, {0.2, 0.0, 0.0}, 1.3);
  ASSERT_EQ(run_command(step2(p, dir_ / "d1.h5", dir_ / "d2.h5", dir_ / "t1.h5", dir_ / "t2.h5")).exit_code, 0);
  EXPECT_EQ(h5::Reader(dir_ / "t2.h5", FileKind::texture).link_target("/particles/body/tetrahedron"), dir_ / "t0.h5");
  fs::rename(dir_ / "t0.h5", dir_ / "t0-moved.h5");
  r = run_command(step2(p, dir_ / "d1.h5", dir_ / "d2.h5", dir_ / "t1.h5", dir_ / "out.h5"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("/particles/body/tetrahedron is a link to /particles/body/tetrahedron in t0.h5"),
            std::string::npos)
      << r.output;
  EXPECT_FALSE(fs::exists(dir_ / "out.h5"));
  fs::rename(dir_ / "t0-moved.h5", dir_ / "t0.h5");
  // Another voxel size than the run's previous texture.
  const fs::path other = dir_ / "other.toml";
  std::ofstream(other) << "[run]\nseed = 5\n[texture]\nvoxel_size_um = 0.25\n";
  r = run_command(step(other, dir_ / "d0.h5", dir_ / "d1.h5", dir_ / "t0.h5", dir_ / "out.h5"));
  EXPECT_EQ(r.exit_code, 3) << r.output;
  EXPECT_NE(r.output.find("voxel_size_um"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir_ / "out.h5"));
  EXPECT_FALSE(fs::exists(dir_ / "out.h5.tmp"));
}

}  // namespace
