// SPDX-License-Identifier: GPL-3.0-or-later
// Perlin noise for the cell-body texture (paper II-C1, Eqs. 10 and 11).
//
// The paper names four parameters — coarseness C, smoothness S, flickering Fl, fineness Fi — and
// defers three of them to Perlin (1985). Our implementation (gradient noise on the integer
// lattice, quintic fade, 12 edge gradients, a permutation of 256 drawn from the run's stream, as
// in Perlin 1985/2002; written from the published algorithm) gives them this meaning:
//   C  (coarseness, µm): the lattice spacing of the first octave, i.e. the size of the largest
//      blobs. Doubling C magnifies the whole texture twice ("controls the magnification of the
//      blobs", II-C1). In µm, so the texture does not change with the phantom voxel size.
//   Fi (fineness): the number of octaves (rounded to the nearest integer ≥ 1). Octave o has the
//      lattice spacing C / 2^o: Fi = 6 with C = 1 µm reaches 31 nm, below the 0.126 µm voxel.
//   S  (smoothness): Perlin's persistence — octave o has amplitude S^o. S = 0.3 (Table I) lets
//      the coarse octaves dominate; S → 1 gives an ever rougher, "less smooth" texture.
//   Fl (flickering): the contrast gain of the fluctuations around the mean: the normalised noise
//      n̂ = Σ S^o noise_o / Σ S^o (|n̂| ≤ 1) becomes ρ = clamp(½ + Fl · n̂, 0, 1). Fl = 0 is a flat
//      grey, Fl = 1 (Table I) keeps the natural contrast, Fl > 1 saturates into dark and bright
//      patches that flicker on and off between neighbouring blobs.
// The random shift S[·] of Eqs. 10–11 is a uniform offset of the sample point in [0, 256)³
// lattice units of the first octave, drawn per noise, so every cell gets a distinct texture.
#pragma once
#include <array>
#include <cstdint>

#include "common/rng.h"
#include "texture_module/vec.h"

namespace filogen::texture {

struct PerlinParams {
  double coarseness_um = 1.0;  ///< C
  double smoothness = 0.3;     ///< S (persistence)
  double flicker = 1.0;        ///< Fl (contrast gain)
  double fineness = 6.0;       ///< Fi (octaves)
};

class PerlinNoise {
 public:
  /// Draws the permutation and the random shift from `rng`.
  PerlinNoise(const PerlinParams& params, Rng& rng);
  /// One octave of gradient noise at lattice coordinates p, in about [−1, 1]; 0 on lattice points.
  double gradient_noise(Vec3 p) const;
  /// The texture value ρ(x) ∈ [0, 1] at a point x in µm (see the file comment).
  double operator()(Vec3 x_um) const;

 private:
  PerlinParams params_;
  int octaves_;
  double amplitude_sum_;
  Vec3 shift_;
  std::array<std::uint8_t, 512> perm_{};
};

}  // namespace filogen::texture
