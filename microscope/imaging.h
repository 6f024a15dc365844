// SPDX-License-Identifier: GPL-3.0-or-later
// The imaging chain of the virtual microscope (paper II-D) after the PSF: FFT convolution,
// resampling to the camera grid by integration, uneven illumination and the camera.
//
//   phantom I (Eq. 13, isotropic grid) ──⊛ PSF──▶ blurred ──∫ over output voxels──▶ B
//   ──× illumination L(x, y)──▶ expected photons ──camera──▶ uint16 counts
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <vector>

#include "common/params.h"
#include "common/rng.h"
#include "microscope/psf.h"

namespace filogen::microscope {

/// A 3D float volume [z][y][x] on a regular grid; voxel (0,0,0) is centred at origin_um.
struct Volume {
  std::array<std::int64_t, 3> shape{};     ///< (nz, ny, nx)
  std::array<double, 3> voxel_size_um{};   ///< (z, y, x)
  std::array<double, 3> origin_um{};       ///< (z, y, x)
  std::vector<float> data;

  std::int64_t size() const { return shape[0] * shape[1] * shape[2]; }
  double sum() const;
};

/// The integration of a 1D input grid onto a 1D output grid: output i receives input
/// first[i] + k with weight weights[i][k], the fraction of that input cell's extent inside
/// output cell i (empty when the output cell misses the input grid).
struct AxisWeights {
  std::vector<std::int64_t> first;           ///< per output: its first input index
  std::vector<std::vector<double>> weights;  ///< per output: the weights of inputs first, first + 1, ...
};
/// The weights for an input grid of `n_in` cells of `d_in` centred from `o_in` onto an output grid
/// of `n_out` cells of `d_out` centred from `o_out` (same units).
AxisWeights axis_weights(std::int64_t n_in, double d_in, double o_in, std::int64_t n_out, double d_out, double o_out);

/// Linear (zero-padded, never wrapping) convolution of volumes of one shape with one PSF by
/// real-to-complex FFTs (FFTW, single precision, multi-threaded). The PSF spectrum and the
/// plans are made once and reused for every volume; with a cache folder the PSF spectrum is read
/// from it when an earlier invocation left it there (microscope/cache.h) and saved to it
/// otherwise. Planning: a measured plan from the wisdom file (cache folder/fftw3f.wisdom) if it
/// holds one for this size; otherwise, with `measure`, FFTW_MEASURE — ~0.7 s on the
/// overexpressing preset's 96 × 224 × 320 grid, for a blur ~20 % faster (0.030 against
/// 0.036–0.040 s) — saved to the wisdom file for later steps and runs; otherwise FFTW_ESTIMATE
/// (no planning time). The result does not depend on the thread count (each plan is
/// single-threaded; test Convolution.TheResultDoesNotDependOnTheThreadCount); measured plans are
/// chosen by timing, so a rerun elsewhere may differ in the last bits.
///
/// How the 3D transform is done: 2D transforms of the z-planes (each by one worker, the grid's
/// planes beyond the box being zero are not transformed), then along z on blocks of 16 spectrum
/// columns gathered into contiguous memory, where the kernel is multiplied in and the block
/// transformed back at once; then 2D inverse transforms of only the planes the caller needs.
/// Every piece is a small single-threaded FFTW plan that each worker executes on its own data,
/// so the result does not depend on the thread count. On the overexpressing grid (96 × 224 × 320,
/// 2 threads, estimated plans) this took 35 ms per convolution where FFTW's own estimated 3D
/// plans took 46 ms (FFTW_ESTIMATE picks poor 3D plans: measured 3D plans took 20 ms), and for the
/// z-integrated image (13 output planes) 27 ms.
class FftConvolver {
 public:
  /// `period`: the FFT grid per axis (each at least `shape`, raised to fast_size). By default
  /// shape + k − 1, for which the circular convolution is the linear one for any input of
  /// `shape`; a shorter one is exact when the input's non-zero voxels keep away from the box's
  /// ends (aliasing_free_period).
  FftConvolver(const Psf& psf, const std::array<std::int64_t, 3>& shape, int threads,
               const std::optional<std::filesystem::path>& cache_dir, bool measure = false,
               const std::optional<std::array<std::int64_t, 3>>& period = std::nullopt);
  /// Whether the kernel spectrum came from the cache folder.
  bool kernel_from_cache() const { return kernel_from_cache_; }
  ~FftConvolver();
  FftConvolver(const FftConvolver&) = delete;
  FftConvolver& operator=(const FftConvolver&) = delete;

  /// out = in ⊛ psf, both of the constructor's shape (negative round-off clipped to 0).
  void convolve(const float* in, float* out);
  /// The same for the sub-box of the constructor's shape at `begin` of `in` (row-major,
  /// `in_shape`), written into `out` (row-major, the constructor's shape). `out` may be `in`:
  /// the input is read whole into the FFT grid before anything is written.
  void convolve_box(const float* in, const std::array<std::int64_t, 3>& in_shape,
                    const std::array<std::int64_t, 3>& begin, float* out);
  /// The same sub-box convolved and integrated along z onto output planes: plane o of `out`
  /// (row-major, planes.first.size() × shape[1] × shape[2]) = Σ_k planes.weights[o][k] ·
  /// (in ⊛ psf)(planes.first[o] + k), z indices of the box, clipped at 0 after the sum. The
  /// integration is done on the planes' 2D spectra (it commutes with the inverse transform in y
  /// and x), so only the output planes are transformed back and the blurred box is never stored.
  void convolve_box_integrated(const float* in, const std::array<std::int64_t, 3>& in_shape,
                               const std::array<std::int64_t, 3>& begin, const AxisWeights& planes, float* out);
  /// The padded FFT grid: per axis the period asked for (default n + k − 1) raised to the next
  /// size of the form 2^a 3^b 5^c 7^d.
  const std::array<std::int64_t, 3>& padded_shape() const { return padded_; }

  /// The smallest size ≥ n whose only prime factors are 2, 3, 5 and 7.
  static std::int64_t fast_size(std::int64_t n);

 private:
  /// The forward transform of the box, the product with the kernel's spectrum and the inverse
  /// transform along z; output(block, c0) receives each block of columns c0, c0 + 1, ... as
  /// [column][z] (16 columns of padded_[0] complex values).
  template <class ColumnOutput>
  void forward_and_multiply(const float* in, const std::array<std::int64_t, 3>& in_shape,
                            const std::array<std::int64_t, 3>& begin, ColumnOutput&& output);
  /// The 2D inverse transforms of `planes` plane spectra (laid out as the spectrum's planes; FFTW
  /// overwrites them), written as planes of the box's y × x extent into `out` (row-major), clipped
  /// at 0.
  template <class Complex>  // fftwf_complex: this header does not include FFTW's
  void inverse_planes(std::int64_t planes, Complex* spectra, float* out);

  struct Plans;
  std::unique_ptr<Plans> plans_;
  std::array<std::int64_t, 3> shape_{}, padded_{};
  bool kernel_from_cache_ = false;
};

/// A PSF that is the outer product of three 1D kernels (z, y, x), e.g. the sampled Gaussian.
struct SeparablePsf {
  std::array<std::vector<float>, 3> factors;  ///< (z, y, x), odd lengths, product sums to one
};
/// The 1D factors of `psf` if it is separable (every value within 1e-5 of the peak of the
/// outer product of its central lines), otherwise nullopt.
std::optional<SeparablePsf> separable_factors(const Psf& psf);

/// The sub-box [begin, end) per axis of the non-zero voxels of `v`, grown by `margin` voxels per
/// axis and clamped to the volume; empty (begin == end) when the volume is zero.
struct Box {
  std::array<std::int64_t, 3> begin{}, end{};
  bool empty() const { return begin[0] >= end[0] || begin[1] >= end[1] || begin[2] >= end[2]; }
  std::array<std::int64_t, 3> shape() const { return {end[0] - begin[0], end[1] - begin[1], end[2] - begin[2]}; }
};
Box signal_box(const Volume& v, const std::array<std::int64_t, 3>& margin);

/// The shortest FFT period along one axis for which the circular convolution equals the linear
/// one on the output range [out_begin, out_end) when the input is non-zero only in
/// [signal_begin, signal_end) (indices along the axis, the box placed at the grid's start) and
/// the kernel has `kernel_size` taps centred at kernel_size / 2: the images of the signal's
/// blur shifted by ± the period must miss the output range. For a signal at least half a kernel
/// inside the box this is the box itself: no padding beyond the margin the box already has.
std::int64_t aliasing_free_period(std::int64_t signal_begin, std::int64_t signal_end, std::int64_t out_begin,
                                  std::int64_t out_end, std::int64_t kernel_size);

/// Where blur() convolves: `box`, the signal grown by the kernel's reach on each side and clamped
/// to the phantom (outside it the blur is zero), and the FFT `period` per axis it asks for.
struct BlurRegion {
  Box signal, box;
  std::array<std::int64_t, 3> period{};
};
/// blur()'s region for `phantom` and a kernel of `kernel_shape`; an empty `signal` when the
/// phantom is zero.
BlurRegion blur_region(const Volume& phantom, const std::array<std::int64_t, 3>& kernel_shape);

/// The smallest size ≥ n of the form {4, 5, 6, 7} · 2^a (steps of at most 25 %): blur()'s FFT
/// period per axis. Why a ladder: the signal box changes every frame as filopodia grow and
/// vanish; with the shortest fast size per axis a 30-frame preset run used 16–19 different
/// grids, and each new one costs a kernel spectrum (an FFT of the grid and a 30–40 MB cache file, ~50 ms). Measured
/// per frame over the 29 later frames of 30-frame runs (microscope invocations, fresh cache):
/// shortest fast size 0.35 / 0.44 s (overexpressing / phospho-defective; 16 and 19 grids),
/// multiples of 16 0.32 / 0.40 s, of 32 0.28 / 0.36 s, of 64 0.27 / 0.33 s, this ladder
/// 0.26 / 0.32 s (5 grids each, 24 of 29 kernels read from the cache).
std::int64_t fft_ladder_size(std::int64_t n);

/// Blurs `phantom` with `psf`, convolving only the box that holds signal plus the PSF support
/// (outside it the result is exactly zero) and returning that box only: a Volume on the
/// phantom's grid with its own shape and origin (0 × 0 × 0 for a phantom without signal).
/// The FFT uses the aliasing-free period of that box (aliasing_free_period) raised to
/// fft_ladder_size, so that consecutive frames of a moving cell reuse a few FFT sizes (and their
/// cached kernel spectra and wisdom).
/// A separable PSF (the Gaussian approximation) is applied as three direct 1D convolutions,
/// O(N · (k_z + k_y + k_x)) instead of FFTs; any other PSF by FftConvolver.
/// `psf` must be sampled on the phantom's voxel size. `measure`: see FftConvolver.
/// `cache_dir` (OUT/cache): FFTW wisdom and the kernel spectrum (microscope/cache.h), or none.
/// The phantom is taken by value: the FFT path writes its result into the phantom's memory
/// (move it in when it is not needed afterwards; a fresh process pays for every new page).
Volume blur(Volume phantom, const Psf& psf, int threads, const std::optional<std::filesystem::path>& cache_dir,
            bool measure = false);

/// integrate_onto(blur(phantom, psf, …), image), computed without storing the blurred box when
/// the camera pixel is the phantom voxel laterally on one lattice (the usual case):
/// FftConvolver::convolve_box_integrated, which transforms back only the image's z-planes, for
/// any PSF — a separable one too, for which this is faster than blur()'s direct 1D passes (on
/// the overexpressing preset's Gaussian approximation ~0.03 s against 0.11 s per frame).
/// Otherwise, and for a phantom without signal, exactly blur() then integrate_onto().
/// The fused path clips FFT round-off below 0 after the z-integration instead of before: the
/// images differ by round-off (relative 1e-6 of the peak in the tests).
void blur_onto(Volume phantom, const Psf& psf, Volume& image, int threads,
               const std::optional<std::filesystem::path>& cache_dir, bool measure = false);

/// The camera grid covering the same field as `v`: `voxel_size_um` (z, y, x), as many voxels as
/// fit the field (at least one), centred on it.
Volume output_grid(const Volume& v, const std::array<double, 3>& voxel_size_um);
/// Resamples `in` onto the grid of `out` (its shape, voxel size and origin are used, its data
/// replaced) by integrating: each output voxel receives, from every input voxel, the input value
/// times the fraction of the input voxel's extent that falls inside it, axis by axis. The total
/// over the overlapping field is conserved (not picking planes: paper II-D's subsampling, done as
/// a camera integrates); outside `in`'s field the input counts as zero, so `in` may be a part of
/// the field (blur()'s box). When the camera pixel is the input voxel laterally, on the same
/// lattice, only z is integrated.
void integrate_onto(const Volume& in, Volume& out);

/// The illumination field L(x, y) = 1 − falloff · r² / r_max², r the lateral distance from the
/// field's centre and r_max half its diagonal (FiloGen's own microscope used falloff = 1).
/// Multiplies every z-plane of `v` by it.
void apply_illumination(Volume& v, double falloff);

/// The camera: for an expected signal s (blurred intensity after illumination), electrons
/// e = Poisson(QE · photons_per_unit · s + dark_current · exposure) — true Poisson statistics
/// (variance = mean; FiloGen's published microscope used a shortcut with variance √s) —
/// clipped at the full well, then counts = round(gain · (e + N(0, read_noise)) + offset), clipped
/// to [0, 2^bit_depth − 1]. One random stream per z-plane, keyed (seed, "microscope", step, z).
std::vector<std::uint16_t> expose(const Volume& signal, const CameraParams& camera, std::uint64_t seed,
                                  std::uint64_t step, int threads);

}  // namespace filogen::microscope
