// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-microscope end to end on a texture.h5 made by the test: image.h5 and the ImageJ TIFF
// with the right voxel size, determinism, and bad inputs.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "common/h5.h"
#include "common/sha256.h"
#include "common/tiff_io.h"
#include "tests/support/run_command.h"
#include "tests/support/temp_dir.h"

namespace fs = std::filesystem;
using namespace filogen;
using filogen::testing::run_command;
using filogen::testing::TempDir;

namespace {

const std::string kMicroscope = FILOGEN_BIN_DIR "/filogen-microscope";

/// A texture.h5 with a bright block of particles in a 20 × 40 × 40 phantom of 0.2 µm voxels.
void write_texture(const fs::path& file, std::int64_t step, const std::string& params_sha) {
  h5::Provenance p;
  p.module = "test";
  p.step = step;
  p.params_sha256 = params_sha;
  h5::Writer w(file, FileKind::texture, p);
  const std::size_t nz = 20, ny = 40, nx = 40;
  std::vector<std::uint32_t> counts(nz * ny * nx, 0);
  std::vector<std::uint16_t> labels(counts.size(), 0);
  for (std::size_t z = 8; z < 12; ++z)
    for (std::size_t y = 15; y < 25; ++y)
      for (std::size_t x = 10; x < 30; ++x) {
        counts[(z * ny + y) * nx + x] = 3;
        labels[(z * ny + y) * nx + x] = 50;
      }
  w.write("/phantom", counts, {nz, ny, nx});
  w.write_attribute("/phantom", "voxel_size_um", {0.2, 0.2, 0.2});
  w.write_attribute("/phantom", "origin_um", {-1.9, -3.9, -3.9});
  w.write_attribute("/phantom", "quantization", {64.0});
  w.write("/labels", labels, {nz, ny, nx});
  w.write_attribute("/labels", "voxel_size_um", {0.2, 0.2, 0.2});
  w.write_attribute("/labels", "origin_um", {-1.9, -3.9, -3.9});
  w.write("/particles/body/tetrahedron", std::vector<std::int32_t>{}, {0});
  w.write("/particles/body/barycentric", std::vector<float>{}, {0, 4});
  w.write("/particles/filopodia/position", std::vector<float>{}, {0, 3});
  w.write("/particles/filopodia/label", std::vector<std::uint16_t>{}, {0});
  w.commit();
}

class MicroscopeModule : public ::testing::Test {
 protected:
  fs::path params(const std::string& microscope = "psf = \"born_wolf\"\n") {
    const fs::path p = dir_ / "params.toml";
    std::ofstream(p) << "[run]\nseed = 5\n[microscope]\n" << microscope
                     << "voxel_size_xy_um = 0.2\nvoxel_size_z_um = 1.0\n[camera]\nphotons_per_unit = 0.5\n";
    return p;
  }
  std::string command(const fs::path& p, const fs::path& texture, bool init = false) const {
    return kMicroscope + " --params " + p.string() + (init ? " --step 0 --init" : " --step 2") + " --texture " +
           texture.string() + " --out " +
           (dir_ / "image.h5").string() + " --tiff " + (dir_ / "images/t002.tif").string() + " --cache-dir " +
           (dir_ / "cache").string();
  }
  TempDir dir_{"filogen-microscope"};
};

TEST_F(MicroscopeModule, WritesImageAndTiffWithTheVoxelSize) {
  fs::path p = params();
  write_texture(dir_ / "texture.h5", 2, sha256_file(p));
  const auto r = run_command(command(p, dir_ / "texture.h5"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const h5::Reader image(dir_ / "image.h5", FileKind::image);
  const auto data = image.read<std::uint16_t>("/image");
  EXPECT_EQ(data.shape, (std::vector<std::size_t>{4, 40, 40}));
  EXPECT_EQ(image.attribute("/image", "voxel_size_um"), (std::vector<double>{1.0, 0.2, 0.2}));
  const auto tiff = tiff::read_tiff_stack(dir_ / "images/t002.tif");
  EXPECT_EQ(tiff.shape, (std::array<std::int64_t, 3>{4, 40, 40}));
  EXPECT_NEAR(tiff.voxel_size_um[0], 1.0, 1e-9);
  EXPECT_NEAR(tiff.voxel_size_um[1], 0.2, 1e-9);
  EXPECT_EQ(tiff.data, data.data);
  // The block is bright against the offset background.
  const std::uint16_t centre = data.data[(2 * 40 + 20) * 40 + 20], corner = data.data[0];
  EXPECT_GT(centre, corner + 40);  // ~72 ADU of signal over the 100 ADU offset
  // Measured FFT plans are kept in the run's cache for later steps; estimated ones need none.
  EXPECT_FALSE(fs::exists(dir_ / "cache/fftw3f.wisdom"));
  const fs::path measured = params("psf = \"born_wolf\"\nfft_planning = \"measure\"\n");
  write_texture(dir_ / "texture0.h5", 0, sha256_file(measured));
  ASSERT_EQ(run_command(command(measured, dir_ / "texture0.h5", true)).exit_code, 0);
  EXPECT_TRUE(fs::exists(dir_ / "cache/fftw3f.wisdom"));
  write_texture(dir_ / "texture.h5", 2, sha256_file(p = params()));
  // Same inputs, same file.
  ASSERT_EQ(run_command(command(p, dir_ / "texture.h5")).exit_code, 0);
  const std::string first = sha256_file(dir_ / "image.h5");
  ASSERT_EQ(run_command(command(p, dir_ / "texture.h5")).exit_code, 0);
  EXPECT_EQ(sha256_file(dir_ / "image.h5"), first);
}

TEST_F(MicroscopeModule, ATiffPathWithoutAFolderIsWrittenInTheWorkingDirectory) {
  const fs::path p = params(), texture = dir_ / "texture.h5";
  write_texture(texture, 2, sha256_file(p));
  const auto r = run_command("cd " + dir_.path().string() + " && " + kMicroscope + " --params " + p.string() +
                             " --step 2 --texture " + texture.string() + " --out image.h5 --tiff t002.tif");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_TRUE(fs::exists(dir_ / "t002.tif"));
}

TEST_F(MicroscopeModule, BadInputsAreReportedAndNothingIsWritten) {
  const fs::path p = params();
  write_texture(dir_ / "texture.h5", 2, sha256_file(p));
  fs::copy_file(dir_ / "texture.h5", dir_ / "truncated.h5");
  fs::resize_file(dir_ / "truncated.h5", fs::file_size(dir_ / "truncated.h5") / 2);
  const auto truncated = run_command(command(p, dir_ / "truncated.h5"));
  EXPECT_EQ(truncated.exit_code, 3) << truncated.output;
  EXPECT_NE(truncated.output.find("truncated"), std::string::npos) << truncated.output;
  const fs::path bad_psf = params("psf = \"file\"\npsf_file = \"/nonexistent/psf.tif\"\n");
  write_texture(dir_ / "texture.h5", 2, sha256_file(bad_psf));
  const auto missing = run_command(command(bad_psf, dir_ / "texture.h5"));
  EXPECT_EQ(missing.exit_code, 3) << missing.output;
  EXPECT_NE(missing.output.find("/nonexistent/psf.tif"), std::string::npos) << missing.output;
  EXPECT_FALSE(fs::exists(dir_ / "image.h5"));
  EXPECT_FALSE(fs::exists(dir_ / "images/t002.tif"));
}

}  // namespace
