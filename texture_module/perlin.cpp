// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/perlin.h"

#include <algorithm>
#include <cmath>

namespace filogen::texture {
namespace {

double fade(double t) { return t * t * t * (t * (t * 6.0 - 15.0) + 10.0); }
double lerp(double t, double a, double b) { return a + t * (b - a); }
/// Dot product of one of the 12 cube-edge gradients (selected by h) with (x, y, z).
double grad(int h, double x, double y, double z) {
  switch (h % 12) {
    case 0: return x + y;
    case 1: return -x + y;
    case 2: return x - y;
    case 3: return -x - y;
    case 4: return x + z;
    case 5: return -x + z;
    case 6: return x - z;
    case 7: return -x - z;
    case 8: return y + z;
    case 9: return -y + z;
    case 10: return y - z;
    default: return -y - z;
  }
}

}  // namespace

PerlinNoise::PerlinNoise(const PerlinParams& params, Rng& rng) : params_(params) {
  octaves_ = std::max(1, static_cast<int>(std::lround(params.fineness)));
  amplitude_sum_ = 0.0;
  for (int o = 0; o < octaves_; ++o) amplitude_sum_ += std::pow(params.smoothness, o);
  std::array<std::uint8_t, 256> p{};
  for (int i = 0; i < 256; ++i) p[static_cast<std::size_t>(i)] = static_cast<std::uint8_t>(i);
  for (int i = 255; i > 0; --i) std::swap(p[static_cast<std::size_t>(i)], p[rng.below(static_cast<std::uint64_t>(i) + 1)]);
  for (int i = 0; i < 512; ++i) perm_[static_cast<std::size_t>(i)] = p[static_cast<std::size_t>(i & 255)];
  shift_ = {rng.uniform(0.0, 256.0), rng.uniform(0.0, 256.0), rng.uniform(0.0, 256.0)};
}

double PerlinNoise::gradient_noise(Vec3 q) const {
  const double fx = std::floor(q.x), fy = std::floor(q.y), fz = std::floor(q.z);
  const int X = static_cast<int>(static_cast<std::int64_t>(fx) & 255), Y = static_cast<int>(static_cast<std::int64_t>(fy) & 255),
            Z = static_cast<int>(static_cast<std::int64_t>(fz) & 255);
  const double x = q.x - fx, y = q.y - fy, z = q.z - fz;
  const double u = fade(x), v = fade(y), w = fade(z);
  auto P = [&](int i) { return static_cast<int>(perm_[static_cast<std::size_t>(i)]); };
  const int A = P(X) + Y, AA = P(A) + Z, AB = P(A + 1) + Z, B = P(X + 1) + Y, BA = P(B) + Z, BB = P(B + 1) + Z;
  return lerp(w,
              lerp(v, lerp(u, grad(P(AA), x, y, z), grad(P(BA), x - 1, y, z)),
                   lerp(u, grad(P(AB), x, y - 1, z), grad(P(BB), x - 1, y - 1, z))),
              lerp(v, lerp(u, grad(P(AA + 1), x, y, z - 1), grad(P(BA + 1), x - 1, y, z - 1)),
                   lerp(u, grad(P(AB + 1), x, y - 1, z - 1), grad(P(BB + 1), x - 1, y - 1, z - 1))));
}

double PerlinNoise::operator()(Vec3 x_um) const {
  const double f0 = 1.0 / params_.coarseness_um;
  double sum = 0.0, amplitude = 1.0, frequency = f0;
  for (int o = 0; o < octaves_; ++o) {
    sum += amplitude * gradient_noise(frequency * x_um + shift_);
    amplitude *= params_.smoothness;
    frequency *= 2.0;
  }
  const double n = std::clamp(sum / amplitude_sum_, -1.0, 1.0);
  return std::clamp(0.5 + params_.flicker * n, 0.0, 1.0);
}

}  // namespace filogen::texture
