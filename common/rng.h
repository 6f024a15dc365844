// SPDX-License-Identifier: GPL-3.0-or-later
// Deterministic random streams keyed by (run seed, module, step, entity).
//
// Every random decision in filogen draws from a stream that is a pure function of its key,
// so a module rerun on the same inputs gives identical output, and the result never depends
// on the number of threads or on the order entities are processed in: give each entity
// (filopodium, filament, particle block, z-slab...) its own stream.
//
// Generator: xoshiro256** (Blackman & Vigna 2018), period 2^256 - 1, its 256-bit state filled
// by SplitMix64 from a 64-bit hash of the key. The distributions below are implemented here
// (not with <random>'s distributions, whose algorithms differ between standard libraries), so
// streams are identical on every platform.
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

namespace filogen {

/// 64-bit FNV-1a hash of a string (used to key streams by module or parameter name).
std::uint64_t hash_name(std::string_view name);

class Rng {
 public:
  /// The stream for one entity of one module at one global step.
  Rng(std::uint64_t run_seed, std::string_view module, std::uint64_t step, std::uint64_t entity);
  /// A stream from a raw 64-bit key (for derived sub-streams).
  explicit Rng(std::uint64_t key);

  std::uint64_t next_u64() {  // xoshiro256**
    const std::uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const std::uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return result;
  }
  /// Uniform on [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }
  /// Uniform on [a, b).
  double uniform(double a, double b) { return a + (b - a) * uniform(); }
  /// Uniform integer on [0, n), without modulo bias. Requires n > 0.
  std::uint64_t below(std::uint64_t n);
  /// Standard normal N(0, 1): Marsaglia & Tsang's ziggurat ("The ziggurat method for generating
  /// random variables", J. Stat. Softw. 5(8), 2000) with 256 layers and Marsaglia's exact tail;
  /// exact in distribution, one 64-bit draw for ~99 % of the values. It replaced the polar
  /// method (two uniforms, a log and a square root per pair), which was a fifth of the camera's
  /// time (microscope/imaging.cpp, expose).
  double normal();
  double normal(double mean, double sd) { return mean + sd * normal(); }
  /// Exponential with rate 1 (inverse transform on (0, 1]).
  double exponential();
  /// Poisson with the given mean ≥ 0: multiplication method below 10, Hörmann's transformed
  /// rejection (PTRS, 1993) above; exact in distribution for every mean.
  std::int64_t poisson(double mean);

 private:
  static std::uint64_t rotl(std::uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  /// normal() for a draw outside its layer's core rectangle: the magnitude of a tail sample
  /// (layer 0), `x` when it falls under the curve in the layer's wedge, else none (draw again).
  std::optional<double> outside_core(std::size_t layer, double x);
  std::array<std::uint64_t, 4> s_{};
  double small_mean_ = -1.0, small_limit_ = 0.0;  ///< poisson(): the last mean below 10 and e^−mean
};

}  // namespace filogen
