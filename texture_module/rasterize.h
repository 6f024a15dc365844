// SPDX-License-Identifier: GPL-3.0-or-later
// Rasterization of the body mesh and of closed triangle surfaces onto the phantom grid, and the
// Euclidean distance map of a mask (paper II-C: M_b, M_φ, EDM of Eq. 12).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "texture_module/mesh.h"
#include "texture_module/vec.h"

namespace filogen::texture {

/// The body mask M_b: a voxel is inside when its centre lies in a tetrahedron (all barycentric
/// coordinates ≥ −1e-12, so a centre on a shared face is never lost to rounding).
struct BodyRaster {
  /// [size of the grid], −1 outside M_b, otherwise the lowest-index tetrahedron containing the
  /// voxel centre (so the result does not depend on thread count or tetrahedron order of work).
  std::vector<std::int32_t> tet;
  std::int64_t inside = 0;   ///< number of voxels in M_b
  std::int64_t clipped = 0;  ///< tetrahedra reaching outside the grid (their outside part is lost)
};
/// Per tetrahedron over the voxel centres of its bounding box, in parallel over z-slabs.
/// Cost O(Σ bounding-box voxels). Degenerate tetrahedra (|V| < 1e-18 µm³) are skipped.
BodyRaster rasterize_tetrahedra(const TetMesh& mesh, const Grid& grid, int threads);

/// A closed, consistently outward-oriented triangle surface (vertices µm, triangles indices).
struct Surface {
  std::vector<Vec3> vertices;
  std::vector<std::array<std::int32_t, 3>> triangles;
};
/// Voxels whose centre has non-zero winding number with respect to `s` (inside), as sorted grid
/// indices. Rays along +x through the voxel centres of each (y, z) row; crossings on shared edges
/// and vertices are counted once by a top-left rule on exactly antisymmetric edge functions, so a
/// watertight surface gives an exact parity; self-overlapping surfaces (sharp bends) give their
/// union because the winding number, not the parity, is used. Parts outside the grid are dropped.
std::vector<std::int64_t> rasterize_surface(const Surface& s, const Grid& grid);

/// Euclidean distance from each voxel centre of `mask` (non-zero) to the nearest voxel centre
/// outside it, in µm (0 outside), by the exact separable transform of Felzenszwalb & Huttenlocher
/// (2012), O(voxels), in parallel over rows. Voxels beyond the grid edge count as outside.
std::vector<float> distance_map(const std::vector<std::uint8_t>& mask, const Grid& grid, int threads);

}  // namespace filogen::texture
