// SPDX-License-Identifier: GPL-3.0-or-later
// The imaging chain (microscope/imaging.h) against exact answers and statistical bounds.
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>

#include "common/rng.h"
#include "microscope/imaging.h"

namespace filogen::microscope {
namespace {

/// A normalised asymmetric positive kernel (asymmetry catches flipped indices).
Psf test_psf(std::array<std::int64_t, 3> shape, double voxel) {
  Psf p;
  p.shape = shape;
  p.voxel_size_um = {voxel, voxel, voxel};
  p.data.resize(static_cast<std::size_t>(p.size()));
  double sum = 0.0;
  for (std::int64_t z = 0; z < shape[0]; ++z)
    for (std::int64_t y = 0; y < shape[1]; ++y)
      for (std::int64_t x = 0; x < shape[2]; ++x) {
        const double dz = z - shape[0] / 2, dy = y - shape[1] / 2, dx = x - shape[2] / 2;
        const double v = std::exp(-0.3 * dz * dz - 0.5 * dy * dy - 0.4 * dx * dx) * (1.0 + 0.1 * dx + 0.05 * dz);
        p.data[static_cast<std::size_t>((z * shape[1] + y) * shape[2] + x)] = static_cast<float>(std::max(v, 0.0));
        sum += std::max(v, 0.0);
      }
  for (float& v : p.data) v = static_cast<float>(v / sum);
  return p;
}

Volume zero_volume(std::array<std::int64_t, 3> shape, double voxel) {
  Volume v;
  v.shape = shape;
  v.voxel_size_um = {voxel, voxel, voxel};
  v.data.assign(static_cast<std::size_t>(v.size()), 0.0f);
  return v;
}

float& at(Volume& v, std::int64_t z, std::int64_t y, std::int64_t x) {
  return v.data[static_cast<std::size_t>((z * v.shape[1] + y) * v.shape[2] + x)];
}

constexpr double kFftRelativeTolerance = 1e-5;  // single-precision FFT round-off

/// blur()'s box put back into a zero volume of `phantom`'s grid (the box must lie on that grid).
Volume blur_full(const Volume& phantom, const Psf& psf, int threads) {
  const Volume box = blur(phantom, psf, threads, std::nullopt);
  Volume full = zero_volume(phantom.shape, phantom.voxel_size_um[0]);
  full.origin_um = phantom.origin_um;
  std::array<std::int64_t, 3> begin{};
  for (std::size_t a = 0; a < 3; ++a) {
    begin[a] = std::llround((box.origin_um[a] - phantom.origin_um[a]) / phantom.voxel_size_um[a]);
    EXPECT_NEAR(box.origin_um[a], phantom.origin_um[a] + begin[a] * phantom.voxel_size_um[a], 1e-9);
    EXPECT_LE(begin[a] + box.shape[a], phantom.shape[a]);
  }
  for (std::int64_t z = 0; z < box.shape[0]; ++z)
    for (std::int64_t y = 0; y < box.shape[1]; ++y)
      for (std::int64_t x = 0; x < box.shape[2]; ++x)
        at(full, z + begin[0], y + begin[1], x + begin[2]) =
            box.data[static_cast<std::size_t>((z * box.shape[1] + y) * box.shape[2] + x)];
  return full;
}

TEST(Convolution, DeltaPhantomReproducesThePsf) {
  const Psf psf = test_psf({7, 5, 9}, 0.1);
  Volume phantom = zero_volume({20, 18, 22}, 0.1);
  at(phantom, 9, 8, 10) = 1.0f;
  const Volume out = blur_full(phantom, psf, 2);
  for (std::int64_t z = 0; z < 7; ++z)
    for (std::int64_t y = 0; y < 5; ++y)
      for (std::int64_t x = 0; x < 9; ++x) {
        const float expected = psf.at(z, y, x);
        const float got = out.data[static_cast<std::size_t>(((9 + z - 3) * 18 + (8 + y - 2)) * 22 + (10 + x - 4))];
        EXPECT_NEAR(got, expected, kFftRelativeTolerance * psf.at(3, 2, 4)) << z << " " << y << " " << x;
      }
  EXPECT_NEAR(out.sum(), 1.0, kFftRelativeTolerance);
}

TEST(Convolution, MatchesDirectSummationAndNeverWraps) {
  const Psf psf = test_psf({5, 7, 3}, 0.1);
  const std::array<std::int64_t, 3> shape = {9, 8, 11};
  Volume in = zero_volume(shape, 0.1);
  Rng rng(1, "test", 0, 0);
  for (float& v : in.data) v = static_cast<float>(rng.uniform());
  std::vector<float> fft(in.data.size());
  FftConvolver conv(psf, shape, 1, std::nullopt);
  conv.convolve(in.data.data(), fft.data());
  double max_abs = 0.0, max_err = 0.0;
  for (std::int64_t z = 0; z < shape[0]; ++z)
    for (std::int64_t y = 0; y < shape[1]; ++y)
      for (std::int64_t x = 0; x < shape[2]; ++x) {
        double direct = 0.0;  // zero outside the volume: linear convolution
        for (std::int64_t kz = 0; kz < 5; ++kz)
          for (std::int64_t ky = 0; ky < 7; ++ky)
            for (std::int64_t kx = 0; kx < 3; ++kx) {
              const std::int64_t sz = z - (kz - 2), sy = y - (ky - 3), sx = x - (kx - 1);
              if (sz < 0 || sy < 0 || sx < 0 || sz >= shape[0] || sy >= shape[1] || sx >= shape[2]) continue;
              direct += psf.at(kz, ky, kx) * at(in, sz, sy, sx);
            }
        const double got = fft[static_cast<std::size_t>((z * shape[1] + y) * shape[2] + x)];
        max_abs = std::max(max_abs, std::abs(direct));
        max_err = std::max(max_err, std::abs(got - direct));
      }
  EXPECT_LT(max_err, kFftRelativeTolerance * max_abs);
}

/// The linear convolution of `in` with `psf` by direct summation (zero outside the volume).
std::vector<double> direct_convolution(const Volume& in, const Psf& psf) {
  std::vector<double> out(in.data.size(), 0.0);
  const auto& s = in.shape;
  const std::int64_t cz = psf.shape[0] / 2, cy = psf.shape[1] / 2, cx = psf.shape[2] / 2;
  for (std::int64_t z = 0; z < s[0]; ++z)
    for (std::int64_t y = 0; y < s[1]; ++y)
      for (std::int64_t x = 0; x < s[2]; ++x) {
        const float v = in.data[static_cast<std::size_t>((z * s[1] + y) * s[2] + x)];
        if (v == 0.0f) continue;
        for (std::int64_t kz = 0; kz < psf.shape[0]; ++kz)
          for (std::int64_t ky = 0; ky < psf.shape[1]; ++ky)
            for (std::int64_t kx = 0; kx < psf.shape[2]; ++kx) {
              const std::int64_t oz = z + kz - cz, oy = y + ky - cy, ox = x + kx - cx;
              if (oz < 0 || oy < 0 || ox < 0 || oz >= s[0] || oy >= s[1] || ox >= s[2]) continue;
              out[static_cast<std::size_t>((oz * s[1] + oy) * s[2] + ox)] += v * psf.at(kz, ky, kx);
            }
      }
  return out;
}

TEST(Convolution, TheShortAliasingFreePeriodGivesTheLinearConvolutionInsideAndAtTheEdges) {
  // Signal in the interior (the period is the box itself) and touching the volume's faces
  // (the box is clamped and the period must be longer than the box).
  const Psf psf = test_psf({9, 7, 11}, 0.1);
  for (const bool at_edges : {false, true}) {
    Volume phantom = zero_volume({30, 26, 34}, 0.1);
    Rng rng(at_edges ? 8 : 7, "test", 0, 0);
    for (int i = 0; i < 300; ++i) {
      const std::int64_t z = at_edges ? rng.below(30) : 8 + rng.below(14), y = at_edges ? rng.below(26) : 6 + rng.below(14),
                         x = at_edges ? rng.below(34) : 9 + rng.below(16);
      at(phantom, z, y, x) += 16.0f;
    }
    const Volume out = blur_full(phantom, psf, 2);
    const std::vector<double> direct = direct_convolution(phantom, psf);
    double max_abs = 0.0, max_err = 0.0;
    for (std::size_t i = 0; i < direct.size(); ++i) {
      max_abs = std::max(max_abs, std::abs(direct[i]));
      max_err = std::max(max_err, std::abs(out.data[i] - direct[i]));
    }
    EXPECT_LT(max_err, kFftRelativeTolerance * max_abs) << "signal at the edges: " << at_edges;
  }
}

TEST(Convolution, TheFftLadderHasFewFastSizesAtMostAQuarterApart) {
  EXPECT_EQ(fft_ladder_size(1), 4);
  EXPECT_EQ(fft_ladder_size(97), 112);
  EXPECT_EQ(fft_ladder_size(112), 112);
  EXPECT_EQ(fft_ladder_size(113), 128);
  EXPECT_EQ(fft_ladder_size(300), 320);
  for (std::int64_t n = 4; n < 5000; ++n) {
    const std::int64_t m = fft_ladder_size(n);
    ASSERT_GE(m, n);
    ASSERT_LE(m, (n * 5 + 3) / 4) << n;  // at most 25 % above
    ASSERT_EQ(FftConvolver::fast_size(m), m);
  }
}

TEST(Convolution, AliasingFreePeriod) {
  // Kernel of 9 taps (reach 4 each way). Signal [4, 16) in a box [0, 20) grown by the reach: P = 20.
  EXPECT_EQ(aliasing_free_period(4, 16, 0, 20, 9), 20);
  // Signal at the box's start (clamped): the blur reaching below 0 wraps to the top unless P ≥ 24.
  EXPECT_EQ(aliasing_free_period(0, 16, 0, 20, 9), 24);
  // Both ends clamped: signal [0, 20) in [0, 20): P ≥ 20 + 4.
  EXPECT_EQ(aliasing_free_period(0, 20, 0, 20, 9), 24);
  // A kernel longer than the volume: a delta at 1 blurs over [−6, 9), whose images at ± P miss [0, 3) for P ≥ 9.
  EXPECT_EQ(aliasing_free_period(1, 2, 0, 3, 15), 9);
}

TEST(Convolution, TheSignalBoxIsTheTightBoundsOfTheNonZeroVoxelsGrownByTheMarginAndClamped) {
  Volume phantom = zero_volume({10, 12, 14}, 0.1);
  EXPECT_TRUE(signal_box(phantom, {1, 1, 1}).empty());
  at(phantom, 3, 7, 13) = -0.0f;  // a negative zero is no signal
  EXPECT_TRUE(signal_box(phantom, {1, 1, 1}).empty());
  at(phantom, 4, 5, 6) = 1.0f;
  at(phantom, 6, 2, 9) = 0.5f;
  at(phantom, 5, 8, 1) = 2.0f;
  const Box box = signal_box(phantom, {1, 2, 3});
  EXPECT_EQ(box.begin, (std::array<std::int64_t, 3>{3, 0, 0}));
  EXPECT_EQ(box.end, (std::array<std::int64_t, 3>{8, 11, 13}));
  at(phantom, 9, 11, 13) = 1.0f;  // the last voxel: the box reaches the volume's end
  EXPECT_EQ(signal_box(phantom, {0, 0, 0}).end, (std::array<std::int64_t, 3>{10, 12, 14}));
}

TEST(Convolution, ConservesTotalIntensityAndCropsToTheSignal) {
  const Psf psf = test_psf({9, 9, 9}, 0.1);
  Volume phantom = zero_volume({40, 40, 40}, 0.1);
  Rng rng(2, "test", 0, 0);
  for (int i = 0; i < 50; ++i) at(phantom, 15 + rng.below(10), 12 + rng.below(10), 18 + rng.below(5)) += 64.0f;
  const Box box = signal_box(phantom, {4, 4, 4});
  EXPECT_EQ(box.begin[0] >= 11, true);
  EXPECT_LT(box.shape()[0], 40);
  const Volume out = blur(phantom, psf, 2, std::nullopt);
  EXPECT_NEAR(out.sum(), phantom.sum(), kFftRelativeTolerance * phantom.sum());
  // Only the signal box grown by the PSF half-width is returned (outside it the blur is zero).
  EXPECT_EQ(out.shape, box.shape());
  for (std::size_t a = 0; a < 3; ++a) EXPECT_NEAR(out.origin_um[a], box.begin[a] * 0.1, 1e-12);
  const Volume none = blur(zero_volume({8, 8, 8}, 0.1), psf, 1, std::nullopt);  // nothing to image
  EXPECT_EQ(none.size(), 0);
  Volume camera = output_grid(phantom, {0.4, 0.1, 0.1});
  integrate_onto(none, camera);
  EXPECT_EQ(camera.sum(), 0.0);
}

TEST(Convolution, APsfLargerThanTheImageStillGivesTheLinearConvolution) {
  const Psf psf = test_psf({15, 15, 15}, 0.1);
  Volume phantom = zero_volume({3, 4, 5}, 0.1);
  at(phantom, 1, 2, 2) = 1.0f;
  const Volume out = blur_full(phantom, psf, 1);
  EXPECT_NEAR(out.data[static_cast<std::size_t>((1 * 4 + 2) * 5 + 2)], psf.at(7, 7, 7), 1e-6);
}

TEST(Convolution, SeparablePsfTakesTheDirectPathWithTheSameResult) {
  Psf psf;
  psf.shape = {9, 5, 7};
  psf.voxel_size_um = {0.1, 0.1, 0.1};
  double sum = 0.0;
  for (std::int64_t z = 0; z < 9; ++z)
    for (std::int64_t y = 0; y < 5; ++y)
      for (std::int64_t x = 0; x < 7; ++x) {
        const double v = std::exp(-0.2 * (z - 4) * (z - 4)) * std::exp(-0.6 * (y - 2) * (y - 2)) * std::exp(-0.4 * (x - 3) * (x - 3));
        psf.data.push_back(static_cast<float>(v));
        sum += v;
      }
  for (float& v : psf.data) v = static_cast<float>(v / sum);
  ASSERT_TRUE(separable_factors(psf).has_value());
  EXPECT_FALSE(separable_factors(test_psf({7, 5, 9}, 0.1)).has_value());
  Volume phantom = zero_volume({24, 20, 26}, 0.1);
  Rng rng(6, "test", 0, 0);
  for (int i = 0; i < 200; ++i) at(phantom, 4 + rng.below(16), 3 + rng.below(14), 5 + rng.below(16)) += 64.0f;
  const Volume direct = blur_full(phantom, psf, 2);
  std::vector<float> fft(phantom.data.size());
  FftConvolver(psf, phantom.shape, 1, std::nullopt).convolve(phantom.data.data(), fft.data());
  double max_abs = 0.0, max_err = 0.0;
  for (std::size_t i = 0; i < fft.size(); ++i) {
    max_abs = std::max(max_abs, static_cast<double>(std::abs(fft[i])));
    max_err = std::max(max_err, static_cast<double>(std::abs(fft[i] - direct.data[i])));
  }
  EXPECT_LT(max_err, kFftRelativeTolerance * max_abs);
  EXPECT_NEAR(direct.sum(), phantom.sum(), kFftRelativeTolerance * phantom.sum());
}

TEST(Convolution, TheFusedZIntegrationEqualsBlurThenIntegrate) {
  // blur_onto integrates along z on the planes' spectra and transforms back only the camera's
  // planes; it must give integrate_onto(blur()) up to FFT round-off, on the camera's lateral
  // lattice (the fused path) and off it (the fallback), and the same bits for 1 and 2 threads.
  const Psf psf = test_psf({9, 7, 5}, 0.125);
  Volume phantom = zero_volume({48, 30, 34}, 0.125);
  Rng rng(12, "test", 0, 0);
  for (int i = 0; i < 300; ++i) at(phantom, 10 + rng.below(26), 6 + rng.below(18), 8 + rng.below(20)) += 64.0f;
  for (const std::array<double, 3> camera_voxel : {std::array<double, 3>{1.0, 0.125, 0.125}, {0.7, 0.25, 0.25}}) {
    Volume reference = output_grid(phantom, camera_voxel), fused = reference, fused_one_thread = reference;
    integrate_onto(blur(phantom, psf, 2, std::nullopt), reference);
    blur_onto(phantom, psf, fused, 2, std::nullopt);
    blur_onto(phantom, psf, fused_one_thread, 1, std::nullopt);
    EXPECT_EQ(fused.data, fused_one_thread.data);
    double peak = 0.0, max_err = 0.0;
    for (std::size_t i = 0; i < reference.data.size(); ++i) {
      peak = std::max(peak, static_cast<double>(reference.data[i]));
      max_err = std::max(max_err, static_cast<double>(std::abs(fused.data[i] - reference.data[i])));
    }
    EXPECT_LT(max_err, kFftRelativeTolerance * peak) << camera_voxel[0];
    EXPECT_NEAR(fused.sum(), phantom.sum(), kFftRelativeTolerance * phantom.sum());
  }
  // A phantom without signal images to zero.
  Volume empty = output_grid(phantom, {1.0, 0.125, 0.125});
  blur_onto(zero_volume(phantom.shape, 0.125), psf, empty, 2, std::nullopt);
  EXPECT_EQ(empty.sum(), 0.0);
}

TEST(Convolution, TheResultDoesNotDependOnTheThreadCount) {
  const Psf psf = test_psf({7, 5, 9}, 0.1);
  Volume phantom = zero_volume({21, 37, 26}, 0.1);  // odd plane sizes: padded spectrum columns
  Rng rng(13, "test", 0, 0);
  for (float& v : phantom.data) v = static_cast<float>(rng.uniform());
  std::vector<float> one(phantom.data.size()), two(phantom.data.size());
  FftConvolver(psf, phantom.shape, 1, std::nullopt).convolve(phantom.data.data(), one.data());
  FftConvolver(psf, phantom.shape, 2, std::nullopt).convolve(phantom.data.data(), two.data());
  EXPECT_EQ(one, two);
}

TEST(FastSize, OnlySmallPrimeFactors) {
  EXPECT_EQ(FftConvolver::fast_size(1), 1);
  EXPECT_EQ(FftConvolver::fast_size(11), 12);
  EXPECT_EQ(FftConvolver::fast_size(97), 98);
  EXPECT_EQ(FftConvolver::fast_size(128), 128);
}

TEST(Resampling, IntegratesOverOutputSlicesAndConservesIntensity) {
  Volume in = zero_volume({32, 8, 8}, 0.125);  // 4 µm deep
  Rng rng(3, "test", 0, 0);
  for (float& v : in.data) v = static_cast<float>(rng.uniform());
  Volume out = output_grid(in, {1.0, 0.25, 0.25});
  ASSERT_EQ(out.shape, (std::array<std::int64_t, 3>{4, 4, 4}));
  integrate_onto(in, out);
  EXPECT_NEAR(out.sum(), in.sum(), 1e-5 * in.sum());
  // Output slice k is the sum of input slices 8k .. 8k+7 (not a picked plane).
  double slab = 0.0;
  for (std::int64_t z = 8; z < 16; ++z)
    for (std::int64_t y = 0; y < 2; ++y)
      for (std::int64_t x = 0; x < 2; ++x) slab += at(in, z, y, x);
  EXPECT_NEAR(at(out, 1, 0, 0), slab, 1e-5 * slab);
  // A non-integer ratio splits input voxels between outputs: a constant input integrates to
  // exactly the covered volume (in input voxels).
  std::fill(in.data.begin(), in.data.end(), 1.0f);
  Volume odd = output_grid(in, {0.3, 0.3, 0.3});
  ASSERT_EQ(odd.shape, (std::array<std::int64_t, 3>{13, 3, 3}));
  integrate_onto(in, odd);
  const double covered_voxels = (13 * 0.3) * (3 * 0.3) * (3 * 0.3) / (0.125 * 0.125 * 0.125);
  EXPECT_NEAR(odd.sum(), covered_voxels, 1e-5 * covered_voxels);
  for (float v : odd.data) EXPECT_NEAR(v, 0.3 * 0.3 * 0.3 / (0.125 * 0.125 * 0.125), 1e-4);
}

TEST(Resampling, APartOfTheFieldIntegratesAsTheWholeFieldWithZerosAround) {
  // blur() returns only the box that holds signal: integrating it must equal integrating the
  // whole field, on the camera's lateral lattice (the fast path) and off it (the general one).
  Volume whole = zero_volume({40, 20, 24}, 0.125);
  const std::array<std::int64_t, 3> begin = {5, 3, 7}, shape = {22, 11, 9};
  Volume part = zero_volume(shape, 0.125);
  for (std::size_t a = 0; a < 3; ++a) part.origin_um[a] = begin[a] * 0.125;
  Rng rng(9, "test", 0, 0);
  for (std::int64_t z = 0; z < shape[0]; ++z)
    for (std::int64_t y = 0; y < shape[1]; ++y)
      for (std::int64_t x = 0; x < shape[2]; ++x)
        at(whole, z + begin[0], y + begin[1], x + begin[2]) = at(part, z, y, x) = static_cast<float>(rng.uniform());
  for (const std::array<double, 3> camera_voxel : {std::array<double, 3>{1.0, 0.125, 0.125}, {0.7, 0.3, 0.25}}) {
    Volume from_whole = output_grid(whole, camera_voxel), from_part = from_whole;
    integrate_onto(whole, from_whole);
    integrate_onto(part, from_part);
    ASSERT_EQ(from_part.data.size(), from_whole.data.size());
    for (std::size_t i = 0; i < from_whole.data.size(); ++i)
      EXPECT_NEAR(from_part.data[i], from_whole.data[i], 1e-5 * (1.0 + from_whole.data[i])) << i;
  }
}

TEST(Illumination, OneAtTheCentreAndOneMinusFalloffAtTheCorner) {
  Volume v = zero_volume({1, 5, 5}, 1.0);
  std::fill(v.data.begin(), v.data.end(), 1.0f);
  apply_illumination(v, 0.3);
  EXPECT_FLOAT_EQ(at(v, 0, 2, 2), 1.0f);
  EXPECT_FLOAT_EQ(at(v, 0, 0, 0), 0.7f);
  EXPECT_FLOAT_EQ(at(v, 0, 4, 4), 0.7f);
}

/// Counts of a uniform signal s: mean gain·(QE·p·s + dark) + offset, variance gain²·(mean e + σ_r²) + 1/12.
void check_camera_statistics(double s, const CameraParams& c) {
  Volume v = zero_volume({4, 100, 100}, 1.0);
  std::fill(v.data.begin(), v.data.end(), static_cast<float>(s));
  const auto counts = expose(v, c, 5, 1, 2);
  const double n = static_cast<double>(counts.size());
  double mean = 0.0, var = 0.0;
  for (auto x : counts) mean += x / n;
  for (auto x : counts) var += (x - mean) * (x - mean) / (n - 1);
  const double e = c.quantum_efficiency * c.photons_per_unit * s + c.dark_current_e_per_s * c.exposure_s;
  const double expected_mean = c.gain_adu_per_e * e + c.offset_adu;
  const double expected_var = c.gain_adu_per_e * c.gain_adu_per_e * (e + c.read_noise_e * c.read_noise_e) + 1.0 / 12.0;
  constexpr double kStandardErrors = 5.0;
  EXPECT_NEAR(mean, expected_mean, kStandardErrors * std::sqrt(expected_var / n) + 0.02) << "signal " << s;
  // The variance of a sample variance is ≈ 2σ⁴/(n − 1) for near-Gaussian counts.
  EXPECT_NEAR(var, expected_var, kStandardErrors * std::sqrt(2.0 / (n - 1)) * expected_var + 0.02) << "signal " << s;
}

TEST(Camera, MeanAndVarianceFollowPoissonPlusReadNoise) {
  CameraParams c;
  c.gain_adu_per_e = 2.0;  // makes the Poisson variance visible above the rounding
  c.read_noise_e = 1.5;
  for (double s : {1.0, 10.0, 200.0, 5000.0}) check_camera_statistics(s, c);
}

TEST(Camera, ZeroPhantomGivesOffsetAndDarkCurrent) {
  CameraParams c;
  c.dark_current_e_per_s = 20.0;
  c.exposure_s = 0.5;  // 10 dark electrons
  c.gain_adu_per_e = 2.0;
  check_camera_statistics(0.0, c);
}

TEST(Camera, SaturatesAtTheFullWellAndTheBitDepth) {
  CameraParams c;
  c.gain_adu_per_e = 4.0;
  c.read_noise_e = 0.0;
  Volume v = zero_volume({1, 4, 4}, 1.0);
  std::fill(v.data.begin(), v.data.end(), 1e9f);
  for (auto x : expose(v, c, 1, 1, 1)) EXPECT_EQ(x, 65535);  // 4 · 30000 + 100 exceeds 16 bits
  c.gain_adu_per_e = 1.0;
  for (auto x : expose(v, c, 1, 1, 1)) EXPECT_EQ(x, 30100);  // full well · gain + offset
  c.bit_depth = 12;
  for (auto x : expose(v, c, 1, 1, 1)) EXPECT_EQ(x, 4095);
}

TEST(Camera, NoiseIsDeterministicAndIndependentOfThreads) {
  CameraParams c;
  Volume v = zero_volume({6, 20, 20}, 1.0);
  std::fill(v.data.begin(), v.data.end(), 50.0f);
  EXPECT_EQ(expose(v, c, 9, 3, 1), expose(v, c, 9, 3, 4));
  EXPECT_NE(expose(v, c, 9, 3, 1), expose(v, c, 9, 4, 1));  // another step, other noise
}

TEST(RngPoisson, MeanAndVarianceAtSmallAndLargeMeans) {
  for (double mu : {0.3, 4.0, 9.99, 10.0, 37.5, 1e4}) {
    Rng rng(4, "test", 0, static_cast<std::uint64_t>(mu * 100));
    constexpr int n = 200000;
    double mean = 0.0, m2 = 0.0;
    for (int i = 0; i < n; ++i) {
      const double k = static_cast<double>(rng.poisson(mu));
      mean += k / n;
      m2 += k * k / n;
    }
    const double var = m2 - mean * mean;
    EXPECT_NEAR(mean, mu, 5.0 * std::sqrt(mu / n)) << mu;
    EXPECT_NEAR(var, mu, 5.0 * mu * std::sqrt(2.0 / n) + 5.0 * std::sqrt(mu / n)) << mu;
  }
}

}  // namespace
}  // namespace filogen::microscope

// ---- caches across invocations (microscope/cache.h) -------------------------------------------
#include <filesystem>
#include <fstream>

#include "microscope/cache.h"
#include "tests/support/temp_dir.h"

namespace filogen::microscope {
namespace {

TEST(Cache, TheKernelSpectrumIsReadBackAndGivesTheSameImageBitForBit) {
  filogen::testing::TempDir dir("filogen-kernel-cache");
  const Psf psf = test_psf({7, 5, 9}, 0.1);
  Volume phantom = zero_volume({20, 18, 22}, 0.1);
  at(phantom, 9, 8, 10) = 1.0f;
  at(phantom, 4, 3, 15) = 2.5f;
  const Volume reference = blur(phantom, psf, 2, std::nullopt);
  {
    FftConvolver first(psf, phantom.shape, 2, dir.path());
    EXPECT_FALSE(first.kernel_from_cache());
  }
  const auto kernel_files = [&] {
    std::vector<std::filesystem::path> files;
    for (const auto& e : std::filesystem::directory_iterator(dir.path()))
      if (e.path().filename().string().rfind("kernel-", 0) == 0) files.push_back(e.path());
    return files;
  };
  ASSERT_EQ(kernel_files().size(), 1u);
  const std::filesystem::path first_file = kernel_files()[0];
  FftConvolver second(psf, phantom.shape, 2, dir.path());
  EXPECT_TRUE(second.kernel_from_cache());
  EXPECT_EQ(blur(phantom, psf, 2, dir.path()).data, reference.data);
  // Another PSF (or grid) is another key: computed anew and kept beside the first.
  Psf other = psf;
  other.data[0] += 1e-3f;
  EXPECT_FALSE(FftConvolver(other, phantom.shape, 2, dir.path()).kernel_from_cache());
  EXPECT_TRUE(FftConvolver(other, phantom.shape, 2, dir.path()).kernel_from_cache());
  EXPECT_TRUE(FftConvolver(psf, phantom.shape, 2, dir.path()).kernel_from_cache());
  // Many grids: only the kKernelCacheEntries most recently used are kept; the one just read stays.
  for (std::int64_t extra = 1; extra <= static_cast<std::int64_t>(kKernelCacheEntries) + 2; ++extra) {
    FftConvolver(psf, {phantom.shape[0] + extra, phantom.shape[1], phantom.shape[2]}, 2, dir.path());
    EXPECT_TRUE(FftConvolver(psf, phantom.shape, 2, dir.path()).kernel_from_cache());
  }
  EXPECT_EQ(kernel_files().size(), kKernelCacheEntries);
  // A truncated file is ignored.
  std::filesystem::resize_file(first_file, 100);
  FftConvolver again(psf, phantom.shape, 2, dir.path());
  EXPECT_FALSE(again.kernel_from_cache());
  EXPECT_EQ(blur(phantom, psf, 2, dir.path()).data, reference.data);
}

TEST(Cache, ThePsfIsReadBackBitForBitAndCorruptFilesAreIgnored) {
  filogen::testing::TempDir dir("filogen-psf-cache");
  Optics optics;
  optics.model = "gaussian";  // fast; the cache does not depend on the model
  const std::array<double, 3> voxel = {0.2, 0.1, 0.1};
  const Psf direct = compute_psf(optics, voxel);
  const Psf first = cached_psf(optics, voxel, dir.path());
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir.path())) files.push_back(e.path());
  ASSERT_EQ(files.size(), 1u);
  const Psf second = cached_psf(optics, voxel, dir.path());
  for (const Psf* p : {&first, &second}) {
    EXPECT_EQ(p->shape, direct.shape);
    EXPECT_EQ(p->voxel_size_um, direct.voxel_size_um);
    EXPECT_EQ(p->data, direct.data);
  }
  // Another optical parameter: another file.
  optics.numerical_aperture = 1.0;
  const Psf other = cached_psf(optics, voxel, dir.path());
  EXPECT_NE(other.data, direct.data);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir.path()), std::filesystem::directory_iterator()), 2);
  // A damaged file is recomputed (and rewritten).
  std::ofstream(files[0], std::ios::binary | std::ios::trunc) << "FGPSF001 not a psf";
  optics.numerical_aperture = 1.2;
  EXPECT_EQ(cached_psf(optics, voxel, dir.path()).data, direct.data);
  EXPECT_EQ(cached_psf(optics, voxel, dir.path()).data, direct.data);
}

}  // namespace
}  // namespace filogen::microscope
