// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/rng.h"

#include <cmath>

namespace filogen {
namespace {
std::uint64_t splitmix64(std::uint64_t& x) {
  std::uint64_t z = (x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
/// Mixes one more word into a key (SplitMix64 finaliser of key ^ word).
std::uint64_t mix(std::uint64_t key, std::uint64_t word) {
  std::uint64_t x = key ^ (word + 0x632be59bd9b4e019ULL + (key << 6) + (key >> 2));
  return splitmix64(x);
}
}  // namespace

std::uint64_t hash_name(std::string_view name) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : name) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  return h;
}

Rng::Rng(std::uint64_t run_seed, std::string_view module, std::uint64_t step, std::uint64_t entity)
    : Rng(mix(mix(mix(mix(0x66696c6f67656e00ULL, run_seed), hash_name(module)), step), entity)) {}

Rng::Rng(std::uint64_t key) {
  std::uint64_t x = key;
  for (auto& w : s_) w = splitmix64(x);
}

std::uint64_t Rng::below(std::uint64_t n) {
  // Lemire's nearly-divisionless method with rejection.
  __uint128_t m = static_cast<__uint128_t>(next_u64()) * n;
  auto low = static_cast<std::uint64_t>(m);
  if (low < n) {
    const std::uint64_t threshold = (0 - n) % n;
    while (low < threshold) {
      m = static_cast<__uint128_t>(next_u64()) * n;
      low = static_cast<std::uint64_t>(m);
    }
  }
  return static_cast<std::uint64_t>(m >> 64);
}

namespace {
/// The ziggurat of N(0, 1) with 256 layers of equal area v (Marsaglia & Tsang 2000, §2, with
/// r and v for 256 layers of f(x) = exp(−x²/2)): x[0] = v / f(r) is the width of the base
/// layer (rectangle plus tail), x[1] = r, x[i+1] = f⁻¹(v / x[i] + f(x[i])), x[256] = 0;
/// f_at[i] = f(x[i]).
struct Ziggurat {
  static constexpr double r = 3.6541528853610088;
  static constexpr double v = 0.00492867323399;
  std::array<double, 257> x{}, f_at{};
  Ziggurat() {
    const auto f = [](double t) { return std::exp(-0.5 * t * t); };
    x[0] = v / f(r);
    x[1] = r;
    for (std::size_t i = 1; i < 255; ++i) x[i + 1] = std::sqrt(-2.0 * std::log(v / x[i] + f(x[i])));
    x[256] = 0.0;
    for (std::size_t i = 0; i < 257; ++i) f_at[i] = f(x[i]);
  }
};
const Ziggurat kZiggurat;
}  // namespace

double Rng::normal() {
  for (;;) {
    const std::uint64_t bits = next_u64();
    const std::size_t layer = bits & 0xff;
    const bool negative = (bits >> 8) & 1;
    const double x = static_cast<double>(bits >> 11) * 0x1.0p-53 * kZiggurat.x[layer];
    if (x < kZiggurat.x[layer + 1]) return negative ? -x : x;  // inside the layer's core rectangle
    if (const std::optional<double> z = outside_core(layer, x)) return negative ? -*z : *z;
  }
}

std::optional<double> Rng::outside_core(std::size_t layer, double x) {
  if (layer == 0) {  // the tail beyond r (Marsaglia 1964)
    double a, b;
    do {
      a = -std::log(1.0 - uniform()) / Ziggurat::r;
      b = -std::log(1.0 - uniform());
    } while (2.0 * b < a * a);
    return Ziggurat::r + a;
  }
  // The wedge between the core rectangle and the curve.
  const double y = kZiggurat.f_at[layer] + uniform() * (kZiggurat.f_at[layer + 1] - kZiggurat.f_at[layer]);
  if (y < std::exp(-0.5 * x * x)) return x;
  return std::nullopt;
}

double Rng::exponential() { return -std::log(1.0 - uniform()); }

std::int64_t Rng::poisson(double mean) {
  if (!(mean > 0.0)) return 0;
  if (mean < 10.0) {
    if (mean != small_mean_) {  // repeated means (e.g. a camera's dark background) reuse e^−mean
      small_mean_ = mean;
      small_limit_ = std::exp(-mean);
    }
    const double limit = small_limit_;
    std::int64_t k = 0;
    double product = uniform();
    while (product > limit) {
      ++k;
      product *= uniform();
    }
    return k;
  }
  // PTRS: W. Hörmann, "The transformed rejection method for generating Poisson random variables",
  // Insurance: Mathematics and Economics 12 (1993).
  const double smu = std::sqrt(mean);
  const double b = 0.931 + 2.53 * smu;
  const double a = -0.059 + 0.02483 * b;
  const double inv_alpha = 1.1239 + 1.1328 / (b - 3.4);
  const double v_r = 0.9277 - 3.6224 / (b - 2.0);
  const double log_mean = std::log(mean);
  for (;;) {
    const double u = uniform() - 0.5;
    const double v = uniform();
    const double us = 0.5 - std::fabs(u);
    const auto k = static_cast<std::int64_t>(std::floor((2.0 * a / us + b) * u + mean + 0.43));
    if (us >= 0.07 && v <= v_r) return k;
    if (k < 0 || (us < 0.013 && v > us)) continue;
    if (std::log(v) + std::log(inv_alpha) - std::log(a / (us * us) + b) <=
        -mean + static_cast<double>(k) * log_mean - std::lgamma(static_cast<double>(k) + 1.0))
      return k;
  }
}

}  // namespace filogen
