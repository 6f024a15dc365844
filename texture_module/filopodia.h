// SPDX-License-Identifier: GPL-3.0-or-later
// Filopodial branches in the texture module (paper II-C2): the branch polylines read from the
// deformation.h5 node trees, their surface mesh of 10-point circles (rasterized into M_φ), and
// their particles on discs along the axis, rebuilt every step.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "common/h5.h"
#include "texture_module/rasterize.h"
#include "texture_module/vec.h"

namespace filogen::texture {

/// One filopodial branch as a polyline from where it starts (the filopodium base for a primary
/// branch, the mother's node for a side branch) to its tip, with the radius at every point (at
/// the start point: the radius of the branch's own first node).
struct Branch {
  std::int32_t filopodium = 0;  ///< k
  std::int32_t branch = 0;      ///< j (0: primary)
  std::uint16_t label = 0;      ///< 100·k + j (DESIGN.md label coding)
  std::vector<Vec3> points;     ///< q_0 (start) … q_m (tip), µm
  std::vector<double> radii;    ///< r_0 … r_m, µm
  double length() const;        ///< Σ |q_{k+1} − q_k|, µm
};

/// Reads /filopodia/nodes/{position, radius, filopodium, branch, parent} (`what` names the file)
/// and returns the branches sorted by label. Every non-root node continues the chain of its
/// parent when the parent is on the same branch, or starts its branch at its parent otherwise.
/// Throws InputError for a branch with two heads or a fork inside one branch, a label that does
/// not fit the coding (k ≥ 1, 0 ≤ j < 100, 100·k + j ≤ 65535) or a non-positive radius.
std::vector<Branch> read_branches(const h5::Reader& r, const std::string& what);

/// The closed surface of a branch (paper II-C2): a circle of 10 points around every kept point
/// q_k, of radius r_k, in the plane with normal q_{k+1} − q_{k−1} (the first and last circles
/// along the first and last segments), consecutive circles joined by two triangles per side, flat
/// caps at both ends. The circles' in-plane frames are parallel-transported along the axis so
/// that the tube does not twist. The deformation module's nodes are dense (one per 50 nm
/// compartment); the circles are placed only at points at least `min_spacing_um` apart along the
/// arc (the tip is always kept); the chord error of this subsampling is s²/(8R) for a bend radius
/// R (1.9 nm for s = 0.126 µm, R = 1 µm). The decagon is inscribed in the circle (its area is
/// 93.5 % of the disc's), as the paper's 10-point sampling implies.
Surface branch_surface(const Branch& b, double min_spacing_um);

/// Particles of a branch (paper II-C2): discs perpendicular to the axis every 1/M_axial µm of
/// arc length (our reading of M_axial, docs/presets.md), centred at s_i = (i + ½)/M_axial, with the
/// radius interpolated linearly along the segment, each holding M_radial · r(s_i)² particles in
/// expectation. Because the nodes are dense compartments rather than the paper's beams, sampling
/// per segment (⌈|q_k − q_{k+1}| · M_axial⌉ discs per segment) would put a disc in every 50 nm
/// segment whatever M_axial is; we sample by arc length of the whole branch instead, so the disc
/// spacing is exactly 1/M_axial. Fractional counts: disc i gets ⌊c_i⌋ − ⌊c_{i−1}⌋ particles where
/// c_i is the running sum of M_radial · r² from the base, so any stretch of the branch carries its
/// expected number of particles within one, and the density per µm stays M_axial·M_radial·r²
/// while the branch grows or retracts. Particles are uniform over the disc area and jittered
/// uniformly along the axis over the disc spacing (so they fill the volume uniformly). Each disc
/// draws from its own stream (seed, "texture-filopodia", 0, label·2^32 + i), independent of the
/// step: a disc that stays where it was keeps its particle pattern, so the branch texture is
/// coherent between frames although it is rebuilt from scratch every step.
void branch_particles(const Branch& b, double m_axial_per_um, double m_radial_per_um2, std::uint64_t seed,
                      std::vector<float>& positions, std::vector<std::uint16_t>& labels);

}  // namespace filogen::texture
