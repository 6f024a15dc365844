// SPDX-License-Identifier: GPL-3.0-or-later
// Deterministic random streams keyed by (seed, module, step, entity): reproducibility,
// independence of keys, distribution moments and thread-count independence.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <cstdint>
#include <limits>
#include <thread>
#include <vector>

#include "common/rng.h"

using filogen::hash_name;
using filogen::Rng;

namespace {

constexpr std::size_t kDraws = 1000000;  // draws for the moment tests
constexpr double kSigmas = 5.0;          // allowed deviation in standard errors (p ≈ 6e-7 per check)

std::vector<std::uint64_t> first_outputs(Rng rng, std::size_t n) {
  std::vector<std::uint64_t> out(n);
  for (auto& v : out) v = rng.next_u64();
  return out;
}

struct Moments {
  double mean = 0, variance = 0;
};
template <class Draw>
Moments moments(Draw draw, std::size_t n) {
  // Welford's algorithm: numerically stable running mean and variance.
  double mean = 0, m2 = 0;
  for (std::size_t i = 1; i <= n; ++i) {
    const double x = draw();
    const double d = x - mean;
    mean += d / static_cast<double>(i);
    m2 += d * (x - mean);
  }
  return {mean, m2 / static_cast<double>(n - 1)};
}

}  // namespace

// ---- golden values --------------------------------------------------------------------------

TEST(Rng, GoldenFirstOutputs) {
  // Recorded once from this implementation (xoshiro256** seeded by SplitMix64 from the key
  // mix of rng.cpp) and cross-checked with an independent Python transcription of the same
  // algorithm. A change here means every stored run stops being reproducible: change the
  // values only together with a deliberate, documented change of the generator.
  Rng rng(1, "geometry", 0, 0);
  EXPECT_EQ(rng.next_u64(), 0x71ff3f3f9a93599fULL);
  EXPECT_EQ(rng.next_u64(), 0x69ade8a62a70003bULL);
  EXPECT_EQ(rng.next_u64(), 0x4d8503c2e10ac6e9ULL);
}

TEST(HashName, Fnv1a64ReferenceValues) {
  // FNV-1a 64-bit: the offset basis for "", and the published value for "a".
  EXPECT_EQ(hash_name(""), 0xcbf29ce484222325ULL);
  EXPECT_EQ(hash_name("a"), 0xaf63dc4c8601ec8cULL);
  EXPECT_NE(hash_name("geometry"), hash_name("texture"));
}

// ---- keys -----------------------------------------------------------------------------------

TEST(Rng, SameKeyGivesSameSequence) {
  EXPECT_EQ(first_outputs(Rng(42, "texture", 7, 123), 1000), first_outputs(Rng(42, "texture", 7, 123), 1000));
  EXPECT_EQ(first_outputs(Rng(0xdeadbeefULL), 100), first_outputs(Rng(0xdeadbeefULL), 100));
}

TEST(Rng, EveryKeyComponentChangesTheSequence) {
  const auto base = first_outputs(Rng(42, "texture", 7, 123), 16);
  EXPECT_NE(first_outputs(Rng(43, "texture", 7, 123), 16), base) << "seed";
  EXPECT_NE(first_outputs(Rng(42, "geometry", 7, 123), 16), base) << "module";
  EXPECT_NE(first_outputs(Rng(42, "texture", 8, 123), 16), base) << "step";
  EXPECT_NE(first_outputs(Rng(42, "texture", 7, 124), 16), base) << "entity";
}

TEST(Rng, KeyComponentsAreNotInterchangeable) {
  // (step, entity) = (1, 2) and (2, 1) must be different streams; so must seed/step swaps.
  EXPECT_NE(first_outputs(Rng(5, "m", 1, 2), 8), first_outputs(Rng(5, "m", 2, 1), 8));
  EXPECT_NE(first_outputs(Rng(1, "m", 5, 0), 8), first_outputs(Rng(5, "m", 1, 0), 8));
  EXPECT_NE(first_outputs(Rng(0, "m", 0, 1), 8), first_outputs(Rng(0, "m", 1, 0), 8));
}

TEST(Rng, NeighbouringEntitiesGiveDistinctFirstOutputs) {
  // 10000 consecutive entity ids: a collision of 64-bit first outputs would be a key-mixing bug
  // (the chance of an accidental one is about 3e-12).
  std::vector<std::uint64_t> firsts;
  for (std::uint64_t e = 0; e < 10000; ++e) firsts.push_back(Rng(1, "texture", 0, e).next_u64());
  std::sort(firsts.begin(), firsts.end());
  EXPECT_EQ(std::adjacent_find(firsts.begin(), firsts.end()), firsts.end());
}

// ---- distributions --------------------------------------------------------------------------

TEST(Rng, UniformIsInUnitInterval) {
  Rng rng(3, "test", 0, 0);
  for (std::size_t i = 0; i < kDraws; ++i) {
    const double u = rng.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
  }
}

TEST(Rng, UniformWithBoundsIsInsideThem) {
  Rng rng(3, "test", 0, 1);
  for (int i = 0; i < 100000; ++i) {
    const double x = rng.uniform(-2.5, 4.0);
    ASSERT_GE(x, -2.5);
    ASSERT_LT(x, 4.0);
  }
}

TEST(Rng, UniformMomentsWithinFiveStandardErrors) {
  Rng rng(11, "test", 0, 0);
  const Moments m = moments([&] { return rng.uniform(); }, kDraws);
  const double n = static_cast<double>(kDraws);
  // U(0,1): mean 1/2, variance 1/12; the sample variance has variance (μ4 − σ⁴)/n with μ4 = 1/80.
  const double se_mean = std::sqrt(1.0 / 12.0 / n);
  const double se_var = std::sqrt((1.0 / 80.0 - 1.0 / 144.0) / n);
  EXPECT_NEAR(m.mean, 0.5, kSigmas * se_mean);
  EXPECT_NEAR(m.variance, 1.0 / 12.0, kSigmas * se_var);
}

TEST(Rng, NormalMomentsWithinFiveStandardErrors) {
  Rng rng(12, "test", 0, 0);
  const Moments m = moments([&] { return rng.normal(); }, kDraws);
  const double n = static_cast<double>(kDraws);
  // N(0,1): SE of the mean 1/√n; SE of the sample variance √(2/n) (μ4 = 3).
  EXPECT_NEAR(m.mean, 0.0, kSigmas / std::sqrt(n));
  EXPECT_NEAR(m.variance, 1.0, kSigmas * std::sqrt(2.0 / n));
}

TEST(Rng, NormalWithMeanAndSd) {
  Rng rng(13, "test", 0, 0);
  constexpr double mean = 3.0, sd = 0.25;
  const Moments m = moments([&] { return rng.normal(mean, sd); }, kDraws);
  const double n = static_cast<double>(kDraws);
  EXPECT_NEAR(m.mean, mean, kSigmas * sd / std::sqrt(n));
  EXPECT_NEAR(m.variance, sd * sd, kSigmas * sd * sd * std::sqrt(2.0 / n));
}

TEST(Rng, NormalTailFractionMatchesGaussian) {
  // P(|Z| > 2) = erfc(√2) ≈ 0.0455; a binomial count over 1e6 draws has SE √(p(1−p)/n).
  Rng rng(14, "test", 0, 0);
  std::size_t outside = 0;
  for (std::size_t i = 0; i < kDraws; ++i) outside += std::abs(rng.normal()) > 2.0;
  const double p = std::erfc(std::sqrt(2.0));
  const double frac = static_cast<double>(outside) / static_cast<double>(kDraws);
  EXPECT_NEAR(frac, p, kSigmas * std::sqrt(p * (1 - p) / static_cast<double>(kDraws)));
}

TEST(Rng, NormalFollowsTheGaussianCdfInTheCoreTheWedgesAndTheTail) {
  // The ziggurat's three paths: its core rectangles (|z| < x[i+1]), its wedges, and the tail
  // beyond r = 3.654. Binned counts against Φ, each within five binomial standard errors, over
  // bins that cut through many layers, plus the tail mass itself (P(|Z| > r) ≈ 2.6e-4) and the
  // far tail (P(|Z| > 4.5) ≈ 6.8e-6) that only the tail algorithm reaches.
  constexpr std::size_t kMany = 4000000;
  Rng rng(16, "test", 0, 0);
  const std::vector<double> edges = {-4.5, -3.6541528853610088, -3, -2.2, -1.5, -1, -0.6, -0.3, -0.1, 0,
                                     0.05, 0.2, 0.45, 0.8, 1.3, 2, 2.7, 3.6541528853610088, 4.5};
  std::vector<std::size_t> counts(edges.size() + 1, 0);
  for (std::size_t i = 0; i < kMany; ++i) {
    const double z = rng.normal();
    counts[static_cast<std::size_t>(std::upper_bound(edges.begin(), edges.end(), z) - edges.begin())]++;
  }
  const auto cdf = [](double z) { return 0.5 * std::erfc(-z / std::sqrt(2.0)); };
  for (std::size_t b = 0; b <= edges.size(); ++b) {
    const double lo = b == 0 ? 0.0 : cdf(edges[b - 1]), hi = b == edges.size() ? 1.0 : cdf(edges[b]);
    const double p = hi - lo, n = static_cast<double>(kMany);
    EXPECT_NEAR(static_cast<double>(counts[b]) / n, p, kSigmas * std::sqrt(p * (1 - p) / n)) << "bin " << b;
  }
}

TEST(Rng, ExponentialMeanOneAndPositive) {
  Rng rng(15, "test", 0, 0);
  double min = std::numeric_limits<double>::infinity();
  const Moments m = moments(
      [&] {
        const double x = rng.exponential();
        min = std::min(min, x);
        return x;
      },
      kDraws);
  const double n = static_cast<double>(kDraws);
  // Exp(1): mean 1, variance 1 (SE of the mean 1/√n; of the variance √(8/n), since μ4 = 9).
  EXPECT_NEAR(m.mean, 1.0, kSigmas / std::sqrt(n));
  EXPECT_NEAR(m.variance, 1.0, kSigmas * std::sqrt(8.0 / n));
  EXPECT_GE(min, 0.0);
  EXPECT_TRUE(std::isfinite(m.mean));
}

TEST(Rng, BelowIsAlwaysLessThanN) {
  Rng rng(16, "test", 0, 0);
  for (std::uint64_t n : {1ULL, 2ULL, 3ULL, 7ULL, 1000ULL, (1ULL << 63) + 1, ~0ULL}) {
    for (int i = 0; i < 10000; ++i) ASSERT_LT(rng.below(n), n) << "n = " << n;
  }
  for (int i = 0; i < 100; ++i) EXPECT_EQ(rng.below(1), 0u);
}

TEST(Rng, BelowIsRoughlyUnbiased) {
  // Every bin count within 5 binomial standard errors of n/k, and a chi-square check.
  Rng rng(17, "test", 0, 0);
  constexpr std::uint64_t k = 10;
  std::vector<std::size_t> count(k, 0);
  for (std::size_t i = 0; i < kDraws; ++i) ++count[rng.below(k)];
  const double expected = static_cast<double>(kDraws) / k;
  const double se = std::sqrt(expected * (1.0 - 1.0 / k));
  double chi2 = 0;
  for (std::uint64_t b = 0; b < k; ++b) {
    EXPECT_NEAR(static_cast<double>(count[b]), expected, kSigmas * se) << "bin " << b;
    chi2 += std::pow(static_cast<double>(count[b]) - expected, 2) / expected;
  }
  // 9 degrees of freedom: P(chi² > 33.7) ≈ 1e-4.
  EXPECT_LT(chi2, 33.7);
}

TEST(Rng, BelowWithRejectionHeavyBoundIsUnbiased) {
  // n = 2^63 + 1 makes the rejection step reject almost half the raw outputs; the upper half
  // [2^62, n) of the range must still be hit with probability ≈ 1/2.
  Rng rng(18, "test", 0, 0);
  const std::uint64_t n = (1ULL << 63) + 1;
  constexpr std::size_t draws = 100000;
  std::size_t upper = 0;
  for (std::size_t i = 0; i < draws; ++i) upper += rng.below(n) >= (1ULL << 62);
  const double frac = static_cast<double>(upper) / draws;
  EXPECT_NEAR(frac, 0.5, kSigmas * std::sqrt(0.25 / draws));
}

TEST(Rng, NormalSequenceIsReproducible) {
  // Two streams with the same key give the same normals, those from the ziggurat's wedges and
  // tail (which draw extra uniforms) included.
  Rng a(19, "test", 0, 0), b(19, "test", 0, 0);
  for (int i = 0; i < 1001; ++i) ASSERT_EQ(a.normal(), b.normal());
}

// ---- threads --------------------------------------------------------------------------------

namespace {
constexpr std::uint64_t kEntities = 64;
constexpr std::size_t kPerEntity = 2000;

void entity_stream(std::uint64_t entity, std::vector<double>& out) {
  // A mixture of calls, as a module would make.
  Rng rng(2024, "texture", 5, entity);
  out.resize(kPerEntity);
  for (std::size_t i = 0; i < kPerEntity; ++i) {
    switch (i % 4) {
      case 0: out[i] = rng.uniform(); break;
      case 1: out[i] = rng.normal(); break;
      case 2: out[i] = rng.exponential(); break;
      default: out[i] = static_cast<double>(rng.below(1000)); break;
    }
  }
}
}  // namespace

TEST(Rng, ResultsIndependentOfThreadCount) {
  std::vector<std::vector<double>> serial(kEntities), threaded(kEntities);
  for (std::uint64_t e = 0; e < kEntities; ++e) entity_stream(e, serial[e]);

  // Four threads, entities interleaved and processed in reverse order within each thread.
  constexpr std::uint64_t kThreads = 4;
  std::vector<std::thread> pool;
  for (std::uint64_t t = 0; t < kThreads; ++t)
    pool.emplace_back([t, &threaded] {
      for (std::uint64_t e = kEntities - 1 - t;; e -= kThreads) {
        entity_stream(e, threaded[e]);
        if (e < kThreads) break;
      }
    });
  for (auto& th : pool) th.join();

  for (std::uint64_t e = 0; e < kEntities; ++e) {
    ASSERT_EQ(threaded[e].size(), kPerEntity);
    // Bit-exact comparison of the doubles.
    EXPECT_EQ(std::memcmp(serial[e].data(), threaded[e].data(), kPerEntity * sizeof(double)), 0) << "entity " << e;
  }
}
