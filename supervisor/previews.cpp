// SPDX-License-Identifier: GPL-3.0-or-later
#include "supervisor/previews.h"

#include <png.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/log.h"
#include "common/tiff_io.h"
#include "supervisor/ground_truth.h"

namespace filogen::supervisor {
namespace fs = std::filesystem;

std::array<std::uint8_t, 3> palette_colour(std::uint16_t label) {
  if (label == 0) return {0, 0, 0};
  if (label == 50) return {128, 128, 128};
  const double h = std::fmod(static_cast<double>(label) * 137.507764, 360.0) / 60.0;
  const double s = 0.8, v = 1.0;
  const int i = static_cast<int>(std::floor(h)) % 6;
  const double f = h - std::floor(h);
  const double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
  double r = 0, g = 0, b = 0;
  switch (i) {
    case 0: r = v, g = t, b = p; break;
    case 1: r = q, g = v, b = p; break;
    case 2: r = p, g = v, b = t; break;
    case 3: r = p, g = q, b = v; break;
    case 4: r = t, g = p, b = v; break;
    default: r = v, g = p, b = q; break;
  }
  auto byte = [](double c) { return static_cast<std::uint8_t>(std::lround(std::clamp(c, 0.0, 1.0) * 255.0)); };
  return {byte(r), byte(g), byte(b)};
}

namespace {

double sample(const tiff::Stack& s, std::size_t i) {
  return s.bits_per_sample == 32 ? static_cast<double>(s.float_data[i]) : static_cast<double>(s.data[i]);
}

/// Nearest-rank percentile p ∈ [0, 1] of `v` (reordered).
double percentile(std::vector<double>& v, double p) {
  const auto k = static_cast<std::size_t>(std::floor(p * static_cast<double>(v.size() - 1) + 0.5));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

/// Writes an 8-bit RGB PNG (rows of 3·width bytes) to `file` atomically. Throws IoError.
void write_png(const fs::path& file, const std::vector<std::uint8_t>& rgb, std::int64_t width, std::int64_t height) {
  const fs::path tmp = temporary_path(file);
  {
    std::unique_ptr<std::FILE, FileCloser> f(std::fopen(tmp.c_str(), "wb"));
    if (!f) throw IoError("cannot create " + tmp.string());
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
    png_infop info = png ? png_create_info_struct(png) : nullptr;
    if (!png || !info) {
      png_destroy_write_struct(&png, &info);
      throw IoError("libpng: out of memory writing " + tmp.string());
    }
    std::vector<png_bytep> rows(static_cast<std::size_t>(height));
    for (std::int64_t y = 0; y < height; ++y)
      rows[static_cast<std::size_t>(y)] = const_cast<png_bytep>(rgb.data() + static_cast<std::size_t>(y * width * 3));
    volatile bool failed = false;  // set after setjmp returns from a longjmp
    if (setjmp(png_jmpbuf(png))) {
      failed = true;
    } else {
      png_init_io(png, f.get());
      png_set_compression_level(png, 6);
      png_set_IHDR(png, info, static_cast<png_uint_32>(width), static_cast<png_uint_32>(height), 8, PNG_COLOR_TYPE_RGB,
                   PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
      png_write_info(png, info);
      png_write_image(png, rows.data());
      png_write_end(png, nullptr);
    }
    png_destroy_write_struct(&png, &info);
    if (failed || std::fflush(f.get()) != 0 || std::ferror(f.get())) {
      f.reset();
      std::error_code ec;
      fs::remove(tmp, ec);
      throw IoError("cannot write " + tmp.string() + " (disk full?)");
    }
  }
  fsync_file(tmp);
  commit_file(tmp, file);
}

void write_preview(const fs::path& out, std::int64_t frame) {
  const tiff::Stack img = tiff::read_tiff_stack(out / "images" / numbered_tif("t", frame));
  const auto [nz, ny, nx] = img.shape;
  const std::size_t plane = static_cast<std::size_t>(ny * nx);
  std::vector<double> mip(plane, 0.0);
  for (std::size_t i = 0; i < plane; ++i) {
    double m = nz > 0 ? sample(img, i) : 0.0;
    for (std::int64_t z = 1; z < nz; ++z) m = std::max(m, sample(img, static_cast<std::size_t>(z) * plane + i));
    mip[i] = m;
  }
  std::vector<double> sorted = mip;
  const double lo = sorted.empty() ? 0.0 : percentile(sorted, 0.001);
  const double hi = sorted.empty() ? 0.0 : percentile(sorted, 0.999);

  bool with_mask = false;
  tiff::Stack mask;
  const fs::path mask_file = out / "masks" / numbered_tif("mask_t", frame);
  if (fs::is_directory(out / "masks")) {
    mask = tiff::read_tiff_stack(mask_file);
    if (mask.shape[1] == ny && mask.shape[2] == nx && mask.bits_per_sample != 32)
      with_mask = true;
    else
      log::warn("preview of frame {}: {} does not match the image's {}×{} pixels; image only", frame,
                mask_file.string(), nx, ny);
  }
  const std::int64_t width = with_mask ? 2 * nx : nx;
  std::vector<std::uint8_t> rgb(static_cast<std::size_t>(width * ny * 3), 0);
  for (std::int64_t y = 0; y < ny; ++y)
    for (std::int64_t x = 0; x < nx; ++x) {
      const std::size_t i = static_cast<std::size_t>(y * nx + x);
      const double c = hi > lo ? std::clamp((mip[i] - lo) / (hi - lo), 0.0, 1.0) : (mip[i] > lo ? 1.0 : 0.0);
      const auto g = static_cast<std::uint8_t>(std::lround(c * 255.0));
      std::uint8_t* p = rgb.data() + static_cast<std::size_t>((y * width + x) * 3);
      p[0] = p[1] = p[2] = g;
      if (!with_mask) continue;
      std::uint16_t label = 0;
      for (std::int64_t z = mask.shape[0] - 1; z >= 0 && label == 0; --z)
        label = mask.data[static_cast<std::size_t>(z) * plane + i];
      const auto col = palette_colour(label);
      std::uint8_t* q = rgb.data() + static_cast<std::size_t>((y * width + nx + x) * 3);
      q[0] = col[0], q[1] = col[1], q[2] = col[2];
    }
  write_png(out / "previews" / ("mip_t" + frame_digits(frame) + ".png"), rgb, width, ny);
}

}  // namespace

std::int64_t write_previews(const fs::path& out) {
  std::error_code ec;
  fs::remove_all(out / "previews", ec);  // no stale previews of frames a shorter rerun no longer has
  fs::create_directories(out / "previews", ec);
  if (ec) {
    log::warn("previews skipped: cannot create {}: {}", (out / "previews").string(), ec.message());
    return 0;
  }
  std::int64_t written = 0, frame = 0;
  for (; fs::exists(out / "images" / numbered_tif("t", frame)); ++frame) {
    const fs::path png = out / "previews" / ("mip_t" + frame_digits(frame) + ".png");
    try {
      write_preview(out, frame);
      ++written;
    } catch (const IoError& e) {
      log::warn("preview {} not written (the run's data is complete): {}", png.string(), e.what());
    } catch (const std::exception& e) {
      log::warn("preview {} not written: {}", png.string(), e.what());
    }
  }
  log::info("previews: {} of {} frames in {}", written, frame, (out / "previews").string());
  return written;
}

}  // namespace filogen::supervisor
