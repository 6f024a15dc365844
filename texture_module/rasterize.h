// SPDX-License-Identifier: GPL-3.0-or-later
// Rasterization of the body mesh and of closed triangle surfaces onto the phantom grid, and the
// Euclidean distance map of a mask (paper II-C: M_b, M_φ, EDM of Eq. 12).
#pragma once
#include <algorithm>
#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include "common/chunked_image.h"
#include "texture_module/mesh.h"
#include "texture_module/vec.h"

namespace filogen::texture {

/// The range {lo, hi} of the continuous voxel coordinate (Grid::coord) of tetrahedron t's
/// vertices along axis a: its bounding box on `grid`.
inline std::array<double, 2> coordinate_range(const TetMesh& mesh, std::size_t t, const Grid& grid, int a) {
  std::array<double, 2> r = {std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()};
  for (std::int32_t v : mesh.tets[t]) {
    const double c = grid.coord(mesh.vertices[static_cast<std::size_t>(v)], a);
    r[0] = std::min(r[0], c);
    r[1] = std::max(r[1], c);
  }
  return r;
}

/// The bounding box of a mesh's voxel centres on a grid, clipped to the grid: all a body needs
/// (the full field of view is ~10× larger, being sized for filopodia and travel).
struct BodyBox {
  Grid box;                              ///< the sub-grid: same lattice, voxel (0,0,0) = full voxel `offset`
  std::array<std::int64_t, 3> offset{};  ///< full-grid index (x, y, z) of the box's first voxel
};
BodyBox body_box(const TetMesh& mesh, const Grid& grid);

/// The body mask M_b: a voxel is inside when its centre lies in a tetrahedron (all barycentric
/// coordinates ≥ −1e-12, so a centre on a shared face is never lost to rounding). Stored over the
/// body's box (BodyBox).
struct BodyRaster : BodyBox {
  /// [box.size()], −1 outside M_b, otherwise the lowest-index tetrahedron containing the voxel
  /// centre (so the result does not depend on thread count or order of work).
  std::vector<std::int32_t> tet;
  std::int64_t inside = 0;   ///< number of voxels in M_b
  std::int64_t clipped = 0;  ///< tetrahedra reaching outside the grid (their outside part is lost)

  /// The tetrahedron at full-grid voxel index `full` of `grid` (−1 outside M_b).
  std::int32_t tet_of(std::int64_t full, const Grid& grid) const {
    const auto [x, y, z] = grid.coordinates(full);
    const std::int64_t ix = x - offset[0], iy = y - offset[1], iz = z - offset[2];
    if (ix < 0 || iy < 0 || iz < 0 || ix >= box.n[0] || iy >= box.n[1] || iz >= box.n[2]) return -1;
    return tet[static_cast<std::size_t>(box.index(ix, iy, iz))];
  }
};
/// Per tetrahedron and voxel row of its bounding box: the x-interval where the four barycentric
/// coordinates (affine in x) are ≥ 0 is solved in closed form; voxels within 1e-9 of a face are
/// decided by the exact barycentric test. In parallel over z-slabs; cost O(Σ rows + inside voxels).
/// Degenerate tetrahedra (|V| < 1e-18 µm³) are skipped.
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
/// The same voxels written into a [z][y][x] image of the grid: `value` at each (their chunks
/// must be stored). Returns their number. O(rows crossed + inside voxels).
std::int64_t rasterize_surface(const Surface& s, const Grid& grid, ChunkedImage<std::uint16_t>& image,
                               std::uint16_t value);

/// The boundary of a tetrahedral mesh (common/tet_boundary.h, boundary_faces) on the mesh's
/// vertices. For a conforming mesh without inverted tetrahedra, the voxel centres inside it are
/// those inside a tetrahedron, up to centres lying exactly on the boundary (see label_image).
Surface boundary_surface(const TetMesh& mesh);

/// Euclidean distance from each voxel centre of `mask` (non-zero) to the nearest voxel centre
/// outside it, in µm (0 outside), by the exact separable transform of Felzenszwalb & Huttenlocher
/// (2012), O(voxels), in parallel over rows. Voxels beyond the grid edge count as outside.
std::vector<float> distance_map(const std::vector<std::uint8_t>& mask, const Grid& grid, int threads);

}  // namespace filogen::texture
