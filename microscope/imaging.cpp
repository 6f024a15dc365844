// SPDX-License-Identifier: GPL-3.0-or-later
#include "microscope/imaging.h"

#include <fftw3.h>
#include <fmt/format.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <complex>
#include <mutex>
#include <utility>

#include "microscope/cache.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "common/huge_pages.h"
#include "common/log.h"
#include "common/parallel.h"

namespace filogen::microscope {
namespace {

std::size_t idx(const std::array<std::int64_t, 3>& shape, std::int64_t z, std::int64_t y, std::int64_t x) {
  return static_cast<std::size_t>((z * shape[1] + y) * shape[2] + x);
}

/// The lateral offset (z unused, y, x) of `in` on `out`'s lattice in output voxels, when both have
/// one lateral voxel size and their origins differ by whole voxels; otherwise nullopt.
std::optional<std::array<std::int64_t, 3>> lateral_offset(const Volume& in, const Volume& out) {
  std::array<std::int64_t, 3> offset{};
  for (std::size_t a = 1; a < 3; ++a) {
    const double shift = (in.origin_um[a] - out.origin_um[a]) / out.voxel_size_um[a];
    offset[a] = std::llround(shift);
    if (std::abs(in.voxel_size_um[a] - out.voxel_size_um[a]) >= 1e-9 || std::abs(shift - static_cast<double>(offset[a])) >= 1e-6)
      return std::nullopt;
  }
  return offset;
}

std::mutex& fftw_planner_mutex() {
  static std::mutex m;  // FFTW's planner is not thread-safe
  return m;
}

}  // namespace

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

double Volume::sum() const {
  double s = 0.0;
  for (float v : data) s += v;
  return s;
}

// ---------------------------------------------------------------------------------------------
// The 3D transform is done as 2D transforms of the z-planes and 1D transforms along z over
// blocks of kBlock columns gathered into contiguous memory (see FftConvolver's documentation):
// each piece is a small single-threaded FFTW plan executed by every worker on its own data.
namespace {
constexpr std::int64_t kBlock = 16;  // spectrum columns per z-pass block (a 2 KB row of the grid)

/// Per-worker scratch: one real plane and one block of columns.
struct Scratch {
  float* plane = nullptr;
  fftwf_complex* block = nullptr;
  Scratch(std::size_t plane_floats, std::size_t block_complex)
      : plane(fftwf_alloc_real(plane_floats)), block(fftwf_alloc_complex(block_complex)) {
    if (!plane || !block) throw Error(ExitCode::internal, "out of memory for the FFT's work buffers");
  }
  ~Scratch() {
    fftwf_free(plane);
    fftwf_free(block);
  }
  Scratch(const Scratch&) = delete;
  Scratch& operator=(const Scratch&) = delete;
};

/// Gathers spectrum columns [c0, c0 + kBlock) of planes [0, planes) into `block` as [column][z]
/// (pz values per column), zeros for the planes beyond (those of the grid outside the box).
void gather_columns(const fftwf_complex* spectrum, std::int64_t stride, std::int64_t c0, std::int64_t planes,
                    std::int64_t pz, fftwf_complex* block) {
  for (std::int64_t z = 0; z < planes; ++z)
    for (std::int64_t j = 0; j < kBlock; ++j) {
      block[j * pz + z][0] = spectrum[z * stride + c0 + j][0];
      block[j * pz + z][1] = spectrum[z * stride + c0 + j][1];
    }
  for (std::int64_t j = 0; j < kBlock; ++j) std::fill_n(&block[j * pz + planes][0], 2 * (pz - planes), 0.0f);
}

/// Runs work(scratch, i) for i in [0, n) on up to `threads` workers, each with its own Scratch.
template <class F>
void for_each_with_scratch(std::int64_t n, int threads, std::size_t plane_floats, std::size_t block_complex, F&& work) {
  const std::int64_t workers = std::max<std::int64_t>(1, std::min<std::int64_t>(threads, n));
  std::atomic<std::int64_t> next{0};
  parallel_for(workers, static_cast<int>(workers), [&](std::int64_t) {
    Scratch scratch(plane_floats, block_complex);
    for (std::int64_t i; (i = next++) < n;) work(scratch, i);
  });
}
}  // namespace

struct FftConvolver::Plans {
  /// One z-plane: real (py × px) to its half spectrum (py × (px/2 + 1)) and back; single-threaded.
  fftwf_plan plane_forward = nullptr, plane_inverse = nullptr;
  /// kBlock contiguous columns of pz values, forward and backward; single-threaded.
  fftwf_plan z_forward = nullptr, z_backward = nullptr;
  /// The planes' spectra, [z][column], each plane `stride` complex values (py·(px/2+1) rounded up
  /// to kBlock: every plane starts aligned and the z pass works on whole blocks; the padding
  /// columns are kept at zero).
  fftwf_complex* spectrum = nullptr;
  /// The kernel's 3D spectrum, [column][kz] (as the z pass reads it), scaled by 1/N: computed
  /// here, or mapped from the cache folder.
  fftwf_complex* kernel = nullptr;
  std::unique_ptr<MappedKernel> cached_kernel;
  std::int64_t columns = 0, stride = 0;
  std::size_t plane_floats = 0, block_complex = 0, kernel_complex = 0;
  int threads = 1;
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
  Plans& P = *plans_;
  P.threads = std::max(1, threads);
  P.columns = py * (px / 2 + 1);
  P.stride = (P.columns + kBlock - 1) / kBlock * kBlock;
  P.plane_floats = static_cast<std::size_t>(py * px);
  P.block_complex = static_cast<std::size_t>(kBlock * pz);
  P.kernel_complex = static_cast<std::size_t>(P.stride * pz);
  P.spectrum = fftwf_alloc_complex(static_cast<std::size_t>(pz * P.stride));
  if (!P.spectrum)
    throw Error(ExitCode::internal, fmt::format("out of memory for an FFT grid of {} × {} × {}", pz, py, px));
  // The padding columns, never written by the plane transforms, are zeroed after the pages are
  // first touched on all threads (a fresh 28 MB on the overexpressing grid).
  touch_pages_in_parallel(P.spectrum, static_cast<std::size_t>(pz * P.stride) * sizeof(fftwf_complex));
  for (std::int64_t z = 0; z < pz; ++z)
    std::fill_n(&P.spectrum[z * P.stride + P.columns][0], 2 * (P.stride - P.columns), 0.0f);
  {
    std::lock_guard<std::mutex> lock(fftw_planner_mutex());
    const Scratch planning(P.plane_floats, P.block_complex);  // aligned as every worker's scratch
    fftwf_plan_with_nthreads(1);
    if (wisdom_file && std::filesystem::exists(*wisdom_file)) fftwf_import_wisdom_from_filename(wisdom_file->c_str());
    const int n_plane[2] = {static_cast<int>(py), static_cast<int>(px)};
    const int n_z[1] = {static_cast<int>(pz)};
    auto plan_all = [&](unsigned flags) {
      P.plane_forward = fftwf_plan_dft_r2c(2, n_plane, planning.plane, P.spectrum, flags);
      P.plane_inverse = fftwf_plan_dft_c2r(2, n_plane, P.spectrum, planning.plane, flags);
      P.z_forward = fftwf_plan_many_dft(1, n_z, static_cast<int>(kBlock), planning.block, nullptr, 1,
                                        static_cast<int>(pz), planning.block, nullptr, 1, static_cast<int>(pz),
                                        FFTW_FORWARD, flags);
      P.z_backward = fftwf_plan_many_dft(1, n_z, static_cast<int>(kBlock), planning.block, nullptr, 1,
                                         static_cast<int>(pz), planning.block, nullptr, 1, static_cast<int>(pz),
                                         FFTW_BACKWARD, flags);
      return P.plane_forward && P.plane_inverse && P.z_forward && P.z_backward;
    };
    auto destroy_all = [&] {
      for (fftwf_plan* plan : {&P.plane_forward, &P.plane_inverse, &P.z_forward, &P.z_backward})
        if (*plan) fftwf_destroy_plan(std::exchange(*plan, nullptr));
    };
    bool measured_now = false;
    // Planning with FFTW_MEASURE overwrites the planning arrays (the scratch and the spectrum's
    // first plane, outside its padding columns): done before they hold anything.
    if (!plan_all(FFTW_MEASURE | FFTW_WISDOM_ONLY)) {
      destroy_all();
      measured_now = measure && wisdom_file;
      measured_plans = measured_now;
      if (!plan_all(measured_now ? FFTW_MEASURE : FFTW_ESTIMATE)) {
        destroy_all();
        throw Error(ExitCode::internal, "FFTW could not make a plan");
      }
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
  if (cache_dir && (P.cached_kernel = map_kernel(*cache_dir, key, P.kernel_complex))) {
    kernel_from_cache_ = true;
    return;
  }
  P.kernel = fftwf_alloc_complex(P.kernel_complex);
  if (!P.kernel)
    throw Error(ExitCode::internal, fmt::format("out of memory for an FFT grid of {} × {} × {}", pz, py, px));
  const std::int64_t cz = psf.shape[0] / 2, cy = psf.shape[1] / 2, cx = psf.shape[2] / 2;
  const auto wrap = [](std::int64_t i, std::int64_t n) { return ((i % n) + n) % n; };
  for_each_with_scratch(pz, P.threads, P.plane_floats, P.block_complex, [&](Scratch& s, std::int64_t wz) {
    std::fill_n(s.plane, P.plane_floats, 0.0f);
    for (std::int64_t z = 0; z < psf.shape[0]; ++z)  // the PSF planes that wrap onto grid plane wz
      if (wrap(z - cz, pz) == wz)
        for (std::int64_t y = 0; y < psf.shape[1]; ++y)
          for (std::int64_t x = 0; x < psf.shape[2]; ++x)
            s.plane[wrap(y - cy, py) * px + wrap(x - cx, px)] += psf.at(z, y, x);
    fftwf_execute_dft_r2c(P.plane_forward, s.plane, P.spectrum + wz * P.stride);
  });
  // Fold the 1/N of the unnormalised inverse into the kernel.
  const float scale = 1.0f / static_cast<float>(pz * py * px);
  for_each_with_scratch(P.stride / kBlock, P.threads, 0, P.block_complex, [&](Scratch& s, std::int64_t b) {
    const std::int64_t c0 = b * kBlock;
    gather_columns(P.spectrum, P.stride, c0, pz, pz, s.block);
    fftwf_execute_dft(P.z_forward, s.block, s.block);
    for (std::int64_t i = 0; i < kBlock * pz; ++i) {
      P.kernel[c0 * pz + i][0] = scale * s.block[i][0];
      P.kernel[c0 * pz + i][1] = scale * s.block[i][1];
    }
  });
  if (cache_dir) write_kernel(*cache_dir, key, reinterpret_cast<const float*>(P.kernel), P.kernel_complex);
}

FftConvolver::~FftConvolver() {
  std::lock_guard<std::mutex> lock(fftw_planner_mutex());
  for (fftwf_plan plan : {plans_->plane_forward, plans_->plane_inverse, plans_->z_forward, plans_->z_backward})
    if (plan) fftwf_destroy_plan(plan);
  fftwf_free(plans_->spectrum);
  fftwf_free(plans_->kernel);
}

void FftConvolver::convolve(const float* in, float* out) { convolve_box(in, shape_, {0, 0, 0}, out); }

template <class ColumnOutput>
void FftConvolver::forward_and_multiply(const float* in, const std::array<std::int64_t, 3>& in_shape,
                                        const std::array<std::int64_t, 3>& begin, ColumnOutput&& output) {
  for (std::size_t a = 0; a < 3; ++a)
    if (begin[a] < 0 || begin[a] + shape_[a] > in_shape[a])
      throw std::logic_error("FftConvolver: the box does not fit in the input");
  Plans& P = *plans_;
  const auto [pz, py, px] = padded_;
  // 2D transforms of the box's planes (the grid's planes beyond the box are zero: not transformed).
  for_each_with_scratch(shape_[0], P.threads, P.plane_floats, 0, [&](Scratch& s, std::int64_t z) {
    for (std::int64_t y = 0; y < shape_[1]; ++y) {
      float* to = s.plane + y * px;
      std::copy_n(in + idx(in_shape, z + begin[0], y + begin[1], begin[2]), shape_[2], to);
      std::fill(to + shape_[2], to + px, 0.0f);
    }
    std::fill(s.plane + shape_[1] * px, s.plane + py * px, 0.0f);
    fftwf_execute_dft_r2c(P.plane_forward, s.plane, P.spectrum + z * P.stride);
  });
  // Along z, block by block: gather, transform, multiply by the kernel, transform back, hand out.
  const float* kernel = P.cached_kernel ? P.cached_kernel->spectrum() : reinterpret_cast<const float*>(P.kernel);
  for_each_with_scratch(P.stride / kBlock, P.threads, 0, P.block_complex, [&](Scratch& s, std::int64_t b) {
    const std::int64_t c0 = b * kBlock;
    gather_columns(P.spectrum, P.stride, c0, shape_[0], pz, s.block);
    fftwf_execute_dft(P.z_forward, s.block, s.block);
    const float* k = kernel + 2 * c0 * pz;
    for (std::int64_t i = 0; i < kBlock * pz; ++i) {
      const float re = s.block[i][0], im = s.block[i][1], kr = k[2 * i], ki = k[2 * i + 1];
      s.block[i][0] = re * kr - im * ki;
      s.block[i][1] = re * ki + im * kr;
    }
    fftwf_execute_dft(P.z_backward, s.block, s.block);
    output(s.block, c0);
  });
}

template <class Complex>
void FftConvolver::inverse_planes(std::int64_t planes, Complex* spectra, float* out) {
  Plans& P = *plans_;
  const std::int64_t px = padded_[2];
  for_each_with_scratch(planes, P.threads, P.plane_floats, 0, [&](Scratch& s, std::int64_t o) {
    // FFTW's c2r overwrites its input: every plane's spectrum is used once.
    fftwf_execute_dft_c2r(P.plane_inverse, spectra + o * P.stride, s.plane);
    for (std::int64_t y = 0; y < shape_[1]; ++y) {
      const float* from = s.plane + y * px;
      float* to = out + (o * shape_[1] + y) * shape_[2];
      // Round-off of the FFT leaves tiny negative values where the true result is ≥ 0.
      for (std::int64_t x = 0; x < shape_[2]; ++x) to[x] = std::max(0.0f, from[x]);
    }
  });
}

void FftConvolver::convolve_box(const float* in, const std::array<std::int64_t, 3>& in_shape,
                                const std::array<std::int64_t, 3>& begin, float* out) {
  Plans& P = *plans_;
  const std::int64_t pz = padded_[0];
  // The z transform's result goes back into the planes of the box (the input has been read whole).
  forward_and_multiply(in, in_shape, begin, [&](const fftwf_complex* block, std::int64_t c0) {
    for (std::int64_t z = 0; z < shape_[0]; ++z)
      for (std::int64_t j = 0; j < kBlock; ++j) {
        P.spectrum[z * P.stride + c0 + j][0] = block[j * pz + z][0];
        P.spectrum[z * P.stride + c0 + j][1] = block[j * pz + z][1];
      }
  });
  inverse_planes(shape_[0], P.spectrum, out);
}

void FftConvolver::convolve_box_integrated(const float* in, const std::array<std::int64_t, 3>& in_shape,
                                           const std::array<std::int64_t, 3>& begin, const AxisWeights& planes,
                                           float* out) {
  Plans& P = *plans_;
  const std::int64_t pz = padded_[0];
  const auto n_out = static_cast<std::int64_t>(planes.first.size());
  for (std::int64_t o = 0; o < n_out; ++o)
    if (!planes.weights[o].empty() &&
        (planes.first[o] < 0 || planes.first[o] + static_cast<std::int64_t>(planes.weights[o].size()) > shape_[0]))
      throw std::logic_error("convolve_box_integrated: an output plane reaches outside the box");
  fftwf_complex* sums = fftwf_alloc_complex(static_cast<std::size_t>(std::max<std::int64_t>(1, n_out) * P.stride));
  if (!sums) throw Error(ExitCode::internal, "out of memory for the integrated planes' spectra");
  const std::unique_ptr<fftwf_complex, void (*)(void*)> free_sums(sums, fftwf_free);
  // Integration along z commutes with the inverse transform in y and x: the weighted sums of
  // the planes are taken on their spectra, and only the output planes are transformed back.
  forward_and_multiply(in, in_shape, begin, [&](const fftwf_complex* block, std::int64_t c0) {
    for (std::int64_t o = 0; o < n_out; ++o) {
      const std::vector<double>& w = planes.weights[o];
      for (std::int64_t j = 0; j < kBlock; ++j) {
        const fftwf_complex* column = block + j * pz + planes.first[o];
        float re = 0.0f, im = 0.0f;
        for (std::size_t k = 0; k < w.size(); ++k) {
          re += static_cast<float>(w[k]) * column[k][0];
          im += static_cast<float>(w[k]) * column[k][1];
        }
        sums[o * P.stride + c0 + j][0] = re;
        sums[o * P.stride + c0 + j][1] = im;
      }
    }
  });
  inverse_planes(n_out, sums, out);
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

namespace {
void check_sampling(const Psf& psf, const Volume& phantom, const char* who) {
  for (std::size_t a = 0; a < 3; ++a)
    if (std::abs(psf.voxel_size_um[a] - phantom.voxel_size_um[a]) > 1e-6 * phantom.voxel_size_um[a])
      throw std::logic_error(fmt::format("{}: the PSF is not sampled on the phantom's voxel size", who));
}

/// The grid of `box` of `phantom` (shape, voxel size, origin; no data).
Volume box_grid(const Volume& phantom, const Box& box) {
  Volume g;
  g.shape = box.shape();
  g.voxel_size_um = phantom.voxel_size_um;
  for (std::size_t a = 0; a < 3; ++a)
    g.origin_um[a] = phantom.origin_um[a] + static_cast<double>(box.begin[a]) * phantom.voxel_size_um[a];
  return g;
}
}  // namespace

Volume blur(Volume phantom, const Psf& psf, int threads, const std::optional<std::filesystem::path>& cache_dir,
            bool measure) {
  check_sampling(psf, phantom, "blur");
  const BlurRegion region = blur_region(phantom, psf.shape);
  Volume out = box_grid(phantom, region.box);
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

void blur_onto(Volume phantom, const Psf& psf, Volume& image, int threads,
               const std::optional<std::filesystem::path>& cache_dir, bool measure) {
  const BlurRegion region = blur_region(phantom, psf.shape);
  const Volume box = box_grid(phantom, region.box);  // blur()'s result grid, never filled here
  if (region.signal.empty() || !lateral_offset(box, image)) {
    integrate_onto(blur(std::move(phantom), psf, threads, cache_dir, measure), image);
    return;
  }
  check_sampling(psf, phantom, "blur_onto");
  FftConvolver conv(psf, box.shape, threads, cache_dir, measure, region.period);
  log::debug("blur: signal + PSF reach {} × {} × {} of the phantom's {} × {} × {}, FFT grid {} × {} × {}, kernel "
             "spectrum {}, integrated onto {} planes",
             box.shape[0], box.shape[1], box.shape[2], phantom.shape[0], phantom.shape[1], phantom.shape[2],
             conv.padded_shape()[0], conv.padded_shape()[1], conv.padded_shape()[2],
             conv.kernel_from_cache() ? "from the cache" : "computed", image.shape[0]);
  const AxisWeights wz = axis_weights(box.shape[0], box.voxel_size_um[0], box.origin_um[0], image.shape[0],
                                      image.voxel_size_um[0], image.origin_um[0]);
  // The box's y × x extent on the image's z-planes; placed into the image by integrate_onto (its
  // z weights are then 1 for the plane itself).
  Volume planes = box;
  planes.shape[0] = image.shape[0];
  planes.voxel_size_um[0] = image.voxel_size_um[0];
  planes.origin_um[0] = image.origin_um[0];
  planes.data.resize(static_cast<std::size_t>(planes.size()));
  conv.convolve_box_integrated(phantom.data.data(), phantom.shape, region.box.begin, wz, planes.data.data());
  integrate_onto(planes, image);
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
  if (const auto lateral = lateral_offset(in, out)) {
    const std::array<std::int64_t, 3>& offset = *lateral;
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
  const std::int64_t plane = signal.shape[1] * signal.shape[2];
  parallel_for(signal.shape[0], threads, [&, camera = c](std::int64_t z) {
    // Everything the loop reads is copied to this worker: read through the caller's frame after
    // every (opaque) call into the Rng, the caller's stack lines bounced between the cores and
    // two threads ran slower than one.
    const double per_unit = camera.quantum_efficiency * camera.photons_per_unit;
    const double dark = camera.dark_current_e_per_s * camera.exposure_s;
    const double max_count = std::ldexp(1.0, static_cast<int>(camera.bit_depth)) - 1.0;
    const double full_well = camera.full_well_e, gain = camera.gain_adu_per_e, read_noise = camera.read_noise_e,
                 offset = camera.offset_adu;
    const float* in = signal.data.data() + z * plane;
    std::uint16_t* to = out.data() + z * plane;
    Rng rng(seed, "microscope", step, static_cast<std::uint64_t>(z));
    for (std::int64_t i = 0; i < plane; ++i) {
      const double mean = per_unit * std::max(0.0f, in[i]) + dark;
      const double electrons = std::min(static_cast<double>(rng.poisson(mean)), full_well);
      const double counts = gain * (electrons + read_noise * rng.normal()) + offset;
      // Rounded to the nearest count (+0.5 and truncation: the value is ≥ 0 after the clamp).
      to[i] = static_cast<std::uint16_t>(std::clamp(counts, 0.0, max_count) + 0.5);
    }
  });
  return out;
}

}  // namespace filogen::microscope
