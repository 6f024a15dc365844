// SPDX-License-Identifier: GPL-3.0-or-later
#include "microscope/imaging.h"

#include <fftw3.h>
#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <complex>
#include <mutex>

#include "microscope/cache.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "common/log.h"
#include "common/parallel.h"

namespace filogen::microscope {
namespace {

std::size_t idx(const std::array<std::int64_t, 3>& shape, std::int64_t z, std::int64_t y, std::int64_t x) {
  return static_cast<std::size_t>((z * shape[1] + y) * shape[2] + x);
}

std::mutex& fftw_planner_mutex() {
  static std::mutex m;  // FFTW's planner is not thread-safe
  return m;
}

/// Weights of the integration of a 1D input grid onto a 1D output grid.
struct AxisWeights {
  std::vector<std::int64_t> first;               // per output: first input index
  std::vector<std::vector<double>> weights;      // per output: weights of inputs first, first+1, ...
};

AxisWeights axis_weights(std::int64_t n_in, double d_in, double o_in, std::int64_t n_out, double d_out, double o_out) {
  AxisWeights w;
  w.first.resize(static_cast<std::size_t>(n_out));
  w.weights.resize(static_cast<std::size_t>(n_out));
  for (std::int64_t i = 0; i < n_out; ++i) {
    const double lo = o_out + (static_cast<double>(i) - 0.5) * d_out;
    const double hi = lo + d_out;
    // Input cell j spans [o_in + (j − 0.5) d_in, o_in + (j + 0.5) d_in).
    const auto j0 = std::max<std::int64_t>(0, static_cast<std::int64_t>(std::floor((lo - o_in) / d_in + 0.5)));
    const auto j1 = std::min<std::int64_t>(n_in - 1, static_cast<std::int64_t>(std::floor((hi - o_in) / d_in + 0.5)));
    w.first[static_cast<std::size_t>(i)] = j0;
    for (std::int64_t j = j0; j <= j1; ++j) {
      const double a = o_in + (static_cast<double>(j) - 0.5) * d_in;
      const double overlap = std::max(0.0, std::min(hi, a + d_in) - std::max(lo, a));
      w.weights[static_cast<std::size_t>(i)].push_back(overlap / d_in);
    }
  }
  return w;
}

}  // namespace

double Volume::sum() const {
  double s = 0.0;
  for (float v : data) s += v;
  return s;
}

// ---------------------------------------------------------------------------------------------
struct FftConvolver::Plans {
  fftwf_plan forward = nullptr, inverse = nullptr;
  /// Out-of-place transforms: in place (one buffer, rows of 2·(px/2 + 1) floats) saves a 26 MB
  /// grid but made FFTW's transforms 8–10 % slower on the overexpressing grid (96 × 224 × 320,
  /// 2 threads, estimated plans), more than the fresh memory costs.
  float* real = nullptr;
  fftwf_complex* spectrum = nullptr;
  fftwf_complex* kernel = nullptr;            // computed here, or
  std::unique_ptr<MappedKernel> cached_kernel;  // mapped from the cache folder
  std::size_t real_size = 0, complex_size = 0;
};

std::int64_t FftConvolver::fast_size(std::int64_t n) {
  for (std::int64_t m = std::max<std::int64_t>(n, 1);; ++m) {
    std::int64_t r = m;
    for (std::int64_t p : {2, 3, 5, 7})
      while (r % p == 0) r /= p;
    if (r == 1) return m;
  }
}

FftConvolver::FftConvolver(const Psf& psf, const std::array<std::int64_t, 3>& shape, int threads,
                           const std::optional<std::filesystem::path>& cache_dir, bool measure,
                           const std::optional<std::array<std::int64_t, 3>>& period)
    : plans_(std::make_unique<Plans>()), shape_(shape) {
  const std::optional<std::filesystem::path> wisdom_file =
      cache_dir ? std::optional(*cache_dir / "fftw3f.wisdom") : std::nullopt;
  bool measured_plans = true;  // from wisdom or measured now; false: estimated
  for (std::size_t a = 0; a < 3; ++a)
    padded_[a] = fast_size(std::max(shape[a], period ? (*period)[a] : shape[a] + psf.shape[a] - 1));
  const auto [pz, py, px] = padded_;
  const std::int64_t pxc = px / 2 + 1;
  plans_->real_size = static_cast<std::size_t>(pz * py * px);
  plans_->complex_size = static_cast<std::size_t>(pz * py * pxc);
  plans_->real = fftwf_alloc_real(plans_->real_size);
  plans_->spectrum = fftwf_alloc_complex(plans_->complex_size);
  if (!plans_->real || !plans_->spectrum)
    throw Error(ExitCode::internal, fmt::format("out of memory for an FFT grid of {} × {} × {}", pz, py, px));
  {
    std::lock_guard<std::mutex> lock(fftw_planner_mutex());
    static std::once_flag init;
    std::call_once(init, [] { fftwf_init_threads(); });
    fftwf_plan_with_nthreads(std::max(1, threads));
    if (wisdom_file && std::filesystem::exists(*wisdom_file)) fftwf_import_wisdom_from_filename(wisdom_file->c_str());
    const int n[3] = {static_cast<int>(pz), static_cast<int>(py), static_cast<int>(px)};
    auto plan_both = [&](unsigned flags) {
      plans_->forward = fftwf_plan_dft_r2c(3, n, plans_->real, plans_->spectrum, flags);
      plans_->inverse = fftwf_plan_dft_c2r(3, n, plans_->spectrum, plans_->real, flags);
      return plans_->forward && plans_->inverse;
    };
    bool measured_now = false;
    if (!plan_both(FFTW_MEASURE | FFTW_WISDOM_ONLY)) {
      if (plans_->forward) fftwf_destroy_plan(plans_->forward);
      if (plans_->inverse) fftwf_destroy_plan(plans_->inverse);
      measured_now = measure && wisdom_file;
      measured_plans = measured_now;
      if (!plan_both(measured_now ? FFTW_MEASURE : FFTW_ESTIMATE))
        throw Error(ExitCode::internal, "FFTW could not make a plan");
    }
    if (measured_now) {
      // Atomic: a crash never leaves a half-written wisdom file.
      const auto tmp = temporary_path(*wisdom_file);
      if (fftwf_export_wisdom_to_filename(tmp.c_str()) != 0) {
        try {
          commit_file(tmp, *wisdom_file);
        } catch (const Error& e) {
          log::warn("FFTW wisdom not saved: {}", e.what());
        }
      }
    }
  }
  // Kernel spectrum: the PSF centred at index 0 (wrapped), transformed once per run when a
  // cache folder keeps it.
  const std::string key =
      cache_dir ? kernel_key(psf, padded_, threads, measured_plans ? "measure" : "estimate") : std::string();
  if (cache_dir && (plans_->cached_kernel = map_kernel(*cache_dir, key, plans_->complex_size))) {
    kernel_from_cache_ = true;
    return;
  }
  plans_->kernel = fftwf_alloc_complex(plans_->complex_size);
  if (!plans_->kernel)
    throw Error(ExitCode::internal, fmt::format("out of memory for an FFT grid of {} × {} × {}", pz, py, px));
  auto* kernel = reinterpret_cast<float*>(plans_->kernel);
  std::fill(plans_->real, plans_->real + plans_->real_size, 0.0f);
  const std::int64_t cz = psf.shape[0] / 2, cy = psf.shape[1] / 2, cx = psf.shape[2] / 2;
  for (std::int64_t z = 0; z < psf.shape[0]; ++z)
    for (std::int64_t y = 0; y < psf.shape[1]; ++y)
      for (std::int64_t x = 0; x < psf.shape[2]; ++x) {
        const std::int64_t wz = (z - cz + pz) % pz, wy = (y - cy + py) % py, wx = (x - cx + px) % px;
        plans_->real[idx(padded_, wz, wy, wx)] = psf.at(z, y, x);
      }
  fftwf_execute_dft_r2c(plans_->forward, plans_->real, plans_->kernel);
  // Fold the 1/N of the unnormalised inverse into the kernel.
  const float scale = 1.0f / static_cast<float>(plans_->real_size);
  for (std::size_t i = 0; i < plans_->complex_size; ++i) {
    plans_->kernel[i][0] *= scale;
    plans_->kernel[i][1] *= scale;
  }
  if (cache_dir) write_kernel(*cache_dir, key, kernel, plans_->complex_size);
}

FftConvolver::~FftConvolver() {
  std::lock_guard<std::mutex> lock(fftw_planner_mutex());
  if (plans_->forward) fftwf_destroy_plan(plans_->forward);
  if (plans_->inverse) fftwf_destroy_plan(plans_->inverse);
  fftwf_free(plans_->real);
  fftwf_free(plans_->spectrum);
  fftwf_free(plans_->kernel);
}

void FftConvolver::convolve(const float* in, float* out) { convolve_box(in, shape_, {0, 0, 0}, out); }

void FftConvolver::convolve_box(const float* in, const std::array<std::int64_t, 3>& in_shape,
                                const std::array<std::int64_t, 3>& begin, float* out) {
  for (std::size_t a = 0; a < 3; ++a)
    if (begin[a] < 0 || begin[a] + shape_[a] > in_shape[a])
      throw std::logic_error("convolve_box: the box does not fit in the input");
  float* r = plans_->real;
  // The box, and zeros in the padding only: every float of the grid is written once.
  const std::int64_t pz = padded_[0], px = padded_[2];
  for (std::int64_t z = 0; z < shape_[0]; ++z) {
    for (std::int64_t y = 0; y < shape_[1]; ++y) {
      float* to = r + idx(padded_, z, y, 0);
      std::copy_n(in + idx(in_shape, z + begin[0], y + begin[1], begin[2]), shape_[2], to);
      std::fill(to + shape_[2], to + px, 0.0f);
    }
    std::fill(r + idx(padded_, z, shape_[1], 0), r + idx(padded_, z + 1, 0, 0), 0.0f);
  }
  std::fill(r + idx(padded_, shape_[0], 0, 0), r + idx(padded_, pz, 0, 0), 0.0f);
  fftwf_execute(plans_->forward);
  const float* kernel = plans_->cached_kernel ? plans_->cached_kernel->spectrum()
                                             : reinterpret_cast<const float*>(plans_->kernel);
  for (std::size_t i = 0; i < plans_->complex_size; ++i) {
    const float a = plans_->spectrum[i][0], b = plans_->spectrum[i][1];
    const float c = kernel[2 * i], d = kernel[2 * i + 1];
    plans_->spectrum[i][0] = a * c - b * d;
    plans_->spectrum[i][1] = a * d + b * c;
  }
  fftwf_execute(plans_->inverse);
  for (std::int64_t z = 0; z < shape_[0]; ++z)
    for (std::int64_t y = 0; y < shape_[1]; ++y) {
      const float* from = r + idx(padded_, z, y, 0);
      float* to = out + idx(shape_, z, y, 0);
      // Round-off of the FFT leaves tiny negative values where the true result is ≥ 0.
      for (std::int64_t x = 0; x < shape_[2]; ++x) to[x] = std::max(0.0f, from[x]);
    }
}

// ---------------------------------------------------------------------------------------------
Box signal_box(const Volume& v, const std::array<std::int64_t, 3>& margin) {
  Box b;
  b.begin = {v.shape[0], v.shape[1], v.shape[2]};
  b.end = {0, 0, 0};
  const std::int64_t nx = v.shape[2];
  for (std::int64_t z = 0; z < v.shape[0]; ++z)
    for (std::int64_t y = 0; y < v.shape[1]; ++y) {
      const float* row = &v.data[idx(v.shape, z, y, 0)];
      // Most rows are empty: a vectorizable OR over the magnitude bits (±0 count as empty)
      // tells them apart before any search.
      std::uint32_t any = 0;
      for (std::int64_t x = 0; x < nx; ++x) any |= std::bit_cast<std::uint32_t>(row[x]) & 0x7fffffffu;
      if (any == 0) continue;
      std::int64_t first = 0, last = nx - 1;
      while (row[first] == 0.0f) ++first;
      while (row[last] == 0.0f) --last;
      b.begin = {std::min(b.begin[0], z), std::min(b.begin[1], y), std::min(b.begin[2], first)};
      b.end = {std::max(b.end[0], z + 1), std::max(b.end[1], y + 1), std::max(b.end[2], last + 1)};
    }
  if (b.empty()) return Box{};
  for (std::size_t a = 0; a < 3; ++a) {
    b.begin[a] = std::max<std::int64_t>(0, b.begin[a] - margin[a]);
    b.end[a] = std::min(v.shape[a], b.end[a] + margin[a]);
  }
  return b;
}

std::optional<SeparablePsf> separable_factors(const Psf& psf) {
  const std::int64_t cz = psf.shape[0] / 2, cy = psf.shape[1] / 2, cx = psf.shape[2] / 2;
  const double peak = psf.at(cz, cy, cx);
  if (!(peak > 0.0)) return std::nullopt;
  SeparablePsf s;
  for (std::int64_t z = 0; z < psf.shape[0]; ++z) s.factors[0].push_back(static_cast<float>(psf.at(z, cy, cx) / peak));
  for (std::int64_t y = 0; y < psf.shape[1]; ++y) s.factors[1].push_back(static_cast<float>(psf.at(cz, y, cx) / peak));
  for (std::int64_t x = 0; x < psf.shape[2]; ++x) s.factors[2].push_back(static_cast<float>(psf.at(cz, cy, x)));
  constexpr double kSeparableTolerance = 1e-5;
  for (std::int64_t z = 0; z < psf.shape[0]; ++z)
    for (std::int64_t y = 0; y < psf.shape[1]; ++y)
      for (std::int64_t x = 0; x < psf.shape[2]; ++x) {
        const double product = static_cast<double>(s.factors[0][static_cast<std::size_t>(z)]) *
                               s.factors[1][static_cast<std::size_t>(y)] * s.factors[2][static_cast<std::size_t>(x)];
        if (std::abs(product - psf.at(z, y, x)) > kSeparableTolerance * peak) return std::nullopt;
      }
  return s;
}

namespace {
/// out = in ⊛ (f_z ⊗ f_y ⊗ f_x) over the sub-box `box` of `in`, zero outside the box ("same"
/// linear convolution, like FftConvolver); `out` has the box's shape.
void convolve_separable(const Volume& in, const Box& box, const SeparablePsf& k, int threads, Volume& out) {
  const auto s = box.shape();
  const std::size_t n = static_cast<std::size_t>(s[0] * s[1] * s[2]);
  std::vector<float> a(n), b(n);
  for (std::int64_t z = 0; z < s[0]; ++z)
    for (std::int64_t y = 0; y < s[1]; ++y)
      std::copy_n(&in.data[idx(in.shape, z + box.begin[0], y + box.begin[1], box.begin[2])], s[2], &a[idx(s, z, y, 0)]);
  // One pass along `axis` from `src` to `dst`, as sums of shifted lines (contiguous, vectorizable):
  // dst[..., i, ...] = Σ_t f[t] src[..., i + t − h, ...]. Each z-plane is written by one thread.
  auto pass = [&](int axis, const std::vector<float>& src, std::vector<float>& dst) {
    const auto& f = k.factors[static_cast<std::size_t>(axis)];
    const auto h = static_cast<std::int64_t>(f.size() / 2);
    const std::int64_t ny = s[1], nx = s[2], plane = ny * nx;
    std::fill(dst.begin(), dst.end(), 0.0f);
    parallel_for(s[0], threads, [&](std::int64_t z) {
      float* out_plane = &dst[static_cast<std::size_t>(z * plane)];
      if (axis == 0) {
        for (std::size_t t = 0; t < f.size(); ++t) {
          const std::int64_t from = z + static_cast<std::int64_t>(t) - h;
          if (from < 0 || from >= s[0]) continue;
          const float* in_plane = &src[static_cast<std::size_t>(from * plane)];
          const float w = f[f.size() - 1 - t];
          for (std::int64_t i = 0; i < plane; ++i) out_plane[i] += w * in_plane[i];
        }
      } else if (axis == 1) {
        for (std::int64_t y = 0; y < ny; ++y)
          for (std::size_t t = 0; t < f.size(); ++t) {
            const std::int64_t from = y + static_cast<std::int64_t>(t) - h;
            if (from < 0 || from >= ny) continue;
            const float* in_row = &src[static_cast<std::size_t>(z * plane + from * nx)];
            float* out_row = out_plane + y * nx;
            const float w = f[f.size() - 1 - t];
            for (std::int64_t x = 0; x < nx; ++x) out_row[x] += w * in_row[x];
          }
      } else {
        for (std::int64_t y = 0; y < ny; ++y) {
          const float* in_row = &src[static_cast<std::size_t>(z * plane + y * nx)];
          float* out_row = out_plane + y * nx;
          for (std::size_t t = 0; t < f.size(); ++t) {
            const std::int64_t shift = static_cast<std::int64_t>(t) - h;
            const float w = f[f.size() - 1 - t];
            const std::int64_t lo = std::max<std::int64_t>(0, -shift), hi = std::min(nx, nx - shift);
            for (std::int64_t x = lo; x < hi; ++x) out_row[x] += w * in_row[x + shift];
          }
        }
      }
    });
  };
  pass(2, a, b);
  pass(1, b, a);
  pass(0, a, b);
  out.data = std::move(b);
}
}  // namespace

std::int64_t aliasing_free_period(std::int64_t signal_begin, std::int64_t signal_end, std::int64_t out_begin,
                                  std::int64_t out_end, std::int64_t kernel_size) {
  // out[i] = Σ_j in[j] k[i − j + c]: the signal's blur covers [signal_begin − c, signal_end + k − 1 − c).
  const std::int64_t c = kernel_size / 2;
  const std::int64_t blur_begin = signal_begin - c, blur_end = signal_end + kernel_size - 1 - c;
  // Shifted by +P it must start at or after out_end; shifted by −P it must end at or before out_begin.
  return std::max({out_end - out_begin, out_end - blur_begin, blur_end - out_begin});
}

std::int64_t fft_ladder_size(std::int64_t n) {
  // {4, 5, 6, 7} · 2^a: steps of at most 25 %, all of them sizes FFTW transforms fast.
  for (std::int64_t scale = 1;; scale *= 2)
    for (std::int64_t c : {4, 5, 6, 7})
      if (c * scale >= n) return c * scale;
}

BlurRegion blur_region(const Volume& phantom, const std::array<std::int64_t, 3>& kernel_shape) {
  BlurRegion r;
  r.signal = signal_box(phantom, {0, 0, 0});
  if (r.signal.empty()) return r;
  for (std::size_t a = 0; a < 3; ++a) {
    const std::int64_t k = kernel_shape[a];
    r.box.begin[a] = std::max<std::int64_t>(0, r.signal.begin[a] - k / 2);
    r.box.end[a] = std::min(phantom.shape[a], r.signal.end[a] + k - 1 - k / 2);
    const std::int64_t shortest = aliasing_free_period(r.signal.begin[a] - r.box.begin[a], r.signal.end[a] - r.box.begin[a],
                                                       0, r.box.shape()[a], k);
    r.period[a] = fft_ladder_size(shortest);
  }
  return r;
}

Volume blur(Volume phantom, const Psf& psf, int threads, const std::optional<std::filesystem::path>& cache_dir,
            bool measure) {
  for (std::size_t a = 0; a < 3; ++a)
    if (std::abs(psf.voxel_size_um[a] - phantom.voxel_size_um[a]) > 1e-6 * phantom.voxel_size_um[a])
      throw std::logic_error("blur: the PSF is not sampled on the phantom's voxel size");
  const BlurRegion region = blur_region(phantom, psf.shape);
  Volume out;
  out.shape = region.box.shape();
  out.voxel_size_um = phantom.voxel_size_um;
  for (std::size_t a = 0; a < 3; ++a)
    out.origin_um[a] = phantom.origin_um[a] + static_cast<double>(region.box.begin[a]) * phantom.voxel_size_um[a];
  if (region.signal.empty()) return out;
  if (const auto separable = separable_factors(psf)) {
    convolve_separable(phantom, region.box, *separable, threads, out);
    return out;
  }
  FftConvolver conv(psf, region.box.shape(), threads, cache_dir, measure, region.period);
  log::debug("blur: signal + PSF reach {} × {} × {} of the phantom's {} × {} × {}, FFT grid {} × {} × {}, kernel "
             "spectrum {}",
             region.box.shape()[0], region.box.shape()[1], region.box.shape()[2], phantom.shape[0], phantom.shape[1],
             phantom.shape[2], conv.padded_shape()[0], conv.padded_shape()[1], conv.padded_shape()[2],
             conv.kernel_from_cache() ? "from the cache" : "computed");
  out.data = std::move(phantom.data);  // read whole before the result is written over it
  conv.convolve_box(out.data.data(), phantom.shape, region.box.begin, out.data.data());
  out.data.resize(static_cast<std::size_t>(out.size()));
  return out;
}

Volume output_grid(const Volume& v, const std::array<double, 3>& voxel) {
  Volume out;
  out.voxel_size_um = voxel;
  for (std::size_t a = 0; a < 3; ++a) {
    const double extent = static_cast<double>(v.shape[a]) * v.voxel_size_um[a];
    out.shape[a] = std::max<std::int64_t>(1, static_cast<std::int64_t>(std::floor(extent / voxel[a] + 1e-9)));
    const double centre = v.origin_um[a] + 0.5 * (static_cast<double>(v.shape[a]) - 1.0) * v.voxel_size_um[a];
    out.origin_um[a] = centre - 0.5 * (static_cast<double>(out.shape[a]) - 1.0) * voxel[a];
  }
  out.data.assign(static_cast<std::size_t>(out.size()), 0.0f);
  return out;
}

void integrate_onto(const Volume& in, Volume& out) {
  std::fill(out.data.begin(), out.data.end(), 0.0f);
  if (in.size() == 0) return;
  // The lateral offset of `in` on `out`'s lattice, when both have one lateral voxel size and
  // their origins differ by whole voxels.
  std::array<std::int64_t, 3> offset{};
  bool same_lateral_lattice = true;
  for (std::size_t a = 1; a < 3; ++a) {
    const double shift = (in.origin_um[a] - out.origin_um[a]) / out.voxel_size_um[a];
    offset[a] = std::llround(shift);
    same_lateral_lattice = same_lateral_lattice && std::abs(in.voxel_size_um[a] - out.voxel_size_um[a]) < 1e-9 &&
                           std::abs(shift - static_cast<double>(offset[a])) < 1e-6;
  }
  if (same_lateral_lattice) {
    // The usual case (camera pixel = phantom voxel laterally): integrate along z only, over the
    // rows of `in` that fall on `out`.
    const AxisWeights wz = axis_weights(in.shape[0], in.voxel_size_um[0], in.origin_um[0], out.shape[0],
                                        out.voxel_size_um[0], out.origin_um[0]);
    const std::int64_t y0 = std::max<std::int64_t>(0, -offset[1]), y1 = std::min(in.shape[1], out.shape[1] - offset[1]);
    const std::int64_t x0 = std::max<std::int64_t>(0, -offset[2]), x1 = std::min(in.shape[2], out.shape[2] - offset[2]);
    for (std::int64_t i = 0; i < out.shape[0]; ++i) {
      const auto& ws = wz.weights[static_cast<std::size_t>(i)];
      for (std::size_t k = 0; k < ws.size(); ++k) {
        const std::int64_t z = wz.first[static_cast<std::size_t>(i)] + static_cast<std::int64_t>(k);
        const auto weight = static_cast<float>(ws[k]);
        for (std::int64_t y = y0; y < y1; ++y) {
          const float* from = &in.data[idx(in.shape, z, y, 0)];
          float* to = &out.data[idx(out.shape, i, y + offset[1], offset[2])];
          for (std::int64_t x = x0; x < x1; ++x) to[x] += weight * from[x];
        }
      }
    }
    return;
  }
  AxisWeights w[3];
  for (std::size_t a = 0; a < 3; ++a)
    w[a] = axis_weights(in.shape[a], in.voxel_size_um[a], in.origin_um[a], out.shape[a], out.voxel_size_um[a],
                        out.origin_um[a]);
  // Separable: x, then y, then z.
  const std::array<std::int64_t, 3> sx = {in.shape[0], in.shape[1], out.shape[2]};
  std::vector<double> tx(static_cast<std::size_t>(sx[0] * sx[1] * sx[2]), 0.0);
  for (std::int64_t z = 0; z < in.shape[0]; ++z)
    for (std::int64_t y = 0; y < in.shape[1]; ++y)
      for (std::int64_t i = 0; i < out.shape[2]; ++i) {
        double s = 0.0;
        const auto& ws = w[2].weights[static_cast<std::size_t>(i)];
        for (std::size_t k = 0; k < ws.size(); ++k) s += ws[k] * in.data[idx(in.shape, z, y, w[2].first[static_cast<std::size_t>(i)] + static_cast<std::int64_t>(k))];
        tx[idx(sx, z, y, i)] = s;
      }
  const std::array<std::int64_t, 3> sy = {in.shape[0], out.shape[1], out.shape[2]};
  std::vector<double> ty(static_cast<std::size_t>(sy[0] * sy[1] * sy[2]), 0.0);
  for (std::int64_t z = 0; z < in.shape[0]; ++z)
    for (std::int64_t i = 0; i < out.shape[1]; ++i) {
      const auto& ws = w[1].weights[static_cast<std::size_t>(i)];
      for (std::size_t k = 0; k < ws.size(); ++k) {
        const std::int64_t y = w[1].first[static_cast<std::size_t>(i)] + static_cast<std::int64_t>(k);
        for (std::int64_t x = 0; x < out.shape[2]; ++x) ty[idx(sy, z, i, x)] += ws[k] * tx[idx(sx, z, y, x)];
      }
    }
  for (std::int64_t i = 0; i < out.shape[0]; ++i) {
    const auto& ws = w[0].weights[static_cast<std::size_t>(i)];
    for (std::size_t k = 0; k < ws.size(); ++k) {
      const std::int64_t z = w[0].first[static_cast<std::size_t>(i)] + static_cast<std::int64_t>(k);
      for (std::int64_t y = 0; y < out.shape[1]; ++y)
        for (std::int64_t x = 0; x < out.shape[2]; ++x)
          out.data[idx(out.shape, i, y, x)] += static_cast<float>(ws[k] * ty[idx(sy, z, y, x)]);
    }
  }
}

void apply_illumination(Volume& v, double falloff) {
  if (falloff == 0.0) return;
  const double cy = 0.5 * (static_cast<double>(v.shape[1]) - 1.0), cx = 0.5 * (static_cast<double>(v.shape[2]) - 1.0);
  const double dy = v.voxel_size_um[1], dx = v.voxel_size_um[2];
  const double r_max2 = (cy * dy) * (cy * dy) + (cx * dx) * (cx * dx);
  for (std::int64_t y = 0; y < v.shape[1]; ++y)
    for (std::int64_t x = 0; x < v.shape[2]; ++x) {
      const double ry = (static_cast<double>(y) - cy) * dy, rx = (static_cast<double>(x) - cx) * dx;
      const auto l = static_cast<float>(r_max2 > 0 ? 1.0 - falloff * (ry * ry + rx * rx) / r_max2 : 1.0);
      for (std::int64_t z = 0; z < v.shape[0]; ++z) v.data[idx(v.shape, z, y, x)] *= l;
    }
}

std::vector<std::uint16_t> expose(const Volume& signal, const CameraParams& c, std::uint64_t seed, std::uint64_t step,
                                  int threads) {
  std::vector<std::uint16_t> out(signal.data.size());
  const double per_unit = c.quantum_efficiency * c.photons_per_unit;
  const double dark = c.dark_current_e_per_s * c.exposure_s;
  const double max_count = std::ldexp(1.0, static_cast<int>(c.bit_depth)) - 1.0;
  const std::int64_t plane = signal.shape[1] * signal.shape[2];
  parallel_for(signal.shape[0], threads, [&](std::int64_t z) {
    Rng rng(seed, "microscope", step, static_cast<std::uint64_t>(z));
    for (std::int64_t i = z * plane; i < (z + 1) * plane; ++i) {
      const double mean = per_unit * std::max(0.0f, signal.data[static_cast<std::size_t>(i)]) + dark;
      const double electrons = std::min(static_cast<double>(rng.poisson(mean)), c.full_well_e);
      const double counts = c.gain_adu_per_e * (electrons + c.read_noise_e * rng.normal()) + c.offset_adu;
      // Rounded to the nearest count (+0.5 and truncation: the value is ≥ 0 after the clamp).
      out[static_cast<std::size_t>(i)] = static_cast<std::uint16_t>(std::clamp(counts, 0.0, max_count) + 0.5);
    }
  });
  return out;
}

}  // namespace filogen::microscope
