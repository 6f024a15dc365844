// SPDX-License-Identifier: GPL-3.0-or-later
// OUT/previews/mip_tNNN.png (issue #7 part 4): size, image MIP contrast stretch, mask colours,
// byte-identical rewrites, image-only previews without masks/.
#include <gtest/gtest.h>
#include <png.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <vector>

#include "common/tiff_io.h"
#include "supervisor/previews.h"
#include "tests/support/temp_dir.h"

namespace {
using namespace filogen;
using namespace filogen::supervisor;
namespace fs = std::filesystem;

struct Rgb {
  png_uint_32 width = 0, height = 0;
  int color_type = -1, bit_depth = 0;
  std::vector<std::uint8_t> data;
  std::array<std::uint8_t, 3> at(png_uint_32 x, png_uint_32 y) const {
    const std::size_t i = (static_cast<std::size_t>(y) * width + x) * 3;
    return {data[i], data[i + 1], data[i + 2]};
  }
};

Rgb read_png(const fs::path& file) {
  Rgb r;
  std::FILE* f = std::fopen(file.c_str(), "rb");
  if (!f) throw std::runtime_error("cannot open " + file.string());
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    std::fclose(f);
    throw std::runtime_error("bad PNG " + file.string());
  }
  png_init_io(png, f);
  png_read_info(png, info);
  r.width = png_get_image_width(png, info);
  r.height = png_get_image_height(png, info);
  r.color_type = png_get_color_type(png, info);
  r.bit_depth = png_get_bit_depth(png, info);
  r.data.resize(static_cast<std::size_t>(r.width) * r.height * 3);
  std::vector<png_bytep> rows(r.height);
  for (png_uint_32 y = 0; y < r.height; ++y) rows[y] = r.data.data() + static_cast<std::size_t>(y) * r.width * 3;
  png_read_image(png, rows.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  std::fclose(f);
  return r;
}

std::string bytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

constexpr std::int64_t nz = 3, ny = 4, nx = 5;

/// images/t000.tif: zero except a ramp along x at z = 1 (MIP = 100·x), so the stretch maps
/// x = 0 → 0 and x = 4 → 255. masks/mask_t000.tif: body at (y 1, x 1..3) on z = 0, branch 101 at
/// (y 1, x 2) on z = 2 (topmost wins), branch 203 at (y 3, x 4) on z = 1.
void write_run(const fs::path& out, bool masks) {
  fs::create_directories(out / "images");
  std::vector<std::uint16_t> img(nz * ny * nx, 0);
  for (std::int64_t y = 0; y < ny; ++y)
    for (std::int64_t x = 0; x < nx; ++x) img[(1 * ny + y) * nx + x] = static_cast<std::uint16_t>(100 * x);
  tiff::write_imagej_tiff(out / "images" / "t000.tif", img.data(), {nz, ny, nx}, {0.3, 0.1, 0.1});
  if (!masks) return;
  fs::create_directories(out / "masks");
  std::vector<std::uint16_t> m(nz * ny * nx, 0);
  for (std::int64_t x = 1; x <= 3; ++x) m[(0 * ny + 1) * nx + x] = 50;
  m[(2 * ny + 1) * nx + 2] = 101;
  m[(1 * ny + 3) * nx + 4] = 203;
  tiff::write_imagej_tiff(out / "masks" / "mask_t000.tif", m.data(), {nz, ny, nx}, {0.3, 0.1, 0.1});
}

using C = std::array<std::uint8_t, 3>;

TEST(Previews, PaletteIsFixed) {
  EXPECT_EQ(palette_colour(0), (C{0, 0, 0}));
  EXPECT_EQ(palette_colour(50), (C{128, 128, 128}));
  // 101 · 137.507764° mod 360° = 208.28°: saturation 0.8, value 1.
  EXPECT_EQ(palette_colour(101), (C{51, 159, 255}));
  EXPECT_NE(palette_colour(101), palette_colour(102));
  EXPECT_NE(palette_colour(101), palette_colour(201));
}

TEST(Previews, ImageAndMaskSideBySide) {
  filogen::testing::TempDir dir;
  write_run(dir.path(), true);
  EXPECT_EQ(write_previews(dir.path()), 1);
  const fs::path file = dir.path() / "previews" / "mip_t000.png";
  const Rgb r = read_png(file);
  EXPECT_EQ(r.width, static_cast<png_uint_32>(2 * nx));
  EXPECT_EQ(r.height, static_cast<png_uint_32>(ny));
  EXPECT_EQ(r.color_type, PNG_COLOR_TYPE_RGB);
  EXPECT_EQ(r.bit_depth, 8);
  // Left: MIP stretched between the percentiles (0 and 400 here).
  EXPECT_EQ(r.at(0, 0), (C{0, 0, 0}));
  EXPECT_EQ(r.at(2, 2), (C{128, 128, 128}));
  EXPECT_EQ(r.at(4, 3), (C{255, 255, 255}));
  // Right: labels.
  EXPECT_EQ(r.at(nx + 0, 0), (C{0, 0, 0}));
  EXPECT_EQ(r.at(nx + 1, 1), palette_colour(50));
  EXPECT_EQ(r.at(nx + 3, 1), (C{128, 128, 128}));
  EXPECT_EQ(r.at(nx + 2, 1), palette_colour(101));
  EXPECT_EQ(r.at(nx + 4, 3), palette_colour(203));
  EXPECT_FALSE(fs::exists(dir.path() / "previews" / "mip_t000.png.tmp"));

  const std::string first = bytes(file);
  fs::remove(file);
  EXPECT_EQ(write_previews(dir.path()), 1);
  EXPECT_EQ(bytes(file), first);
}

TEST(Previews, ImageOnlyWithoutMasks) {
  filogen::testing::TempDir dir;
  write_run(dir.path(), false);
  EXPECT_EQ(write_previews(dir.path()), 1);
  const Rgb r = read_png(dir.path() / "previews" / "mip_t000.png");
  EXPECT_EQ(r.width, static_cast<png_uint_32>(nx));
  EXPECT_EQ(r.height, static_cast<png_uint_32>(ny));
  EXPECT_EQ(r.at(4, 0), (C{255, 255, 255}));
}

TEST(Previews, UnreadableFrameIsSkippedWithoutThrowing) {
  filogen::testing::TempDir dir;
  write_run(dir.path(), true);
  { std::ofstream(dir.path() / "masks" / "mask_t000.tif") << "not a tiff"; }
  EXPECT_EQ(write_previews(dir.path()), 0);
  EXPECT_FALSE(fs::exists(dir.path() / "previews" / "mip_t000.png"));
}

}  // namespace
