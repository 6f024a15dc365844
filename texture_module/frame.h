// SPDX-License-Identifier: GPL-3.0-or-later
// The field of view and the per-step images of the texture module (paper II-C3, Eq. 13).
//
// Field of view (our design): the phantom/label grid is isotropic with the voxel [texture]
// voxel_size_um and keeps one shape for the whole run (the microscope's images of a run must
// have one shape). It is sized at step 0 around the body centroid c_0: along each axis the half
// extent is the farthest body vertex or filopodium point from c_0, plus margin_um, plus
// reach_xy_um (x, y) or reach_z_um (z) of room for the filopodia to grow (paper: up to ~8 µm);
// the grid is symmetric about c_0 with an odd number of voxels. Every later step the grid follows
// the cell: its origin moves to the lattice position nearest to c_N − (n − 1)/2 · voxel, in whole
// voxels of the step-0 lattice, so the cell's travel (5–10 µm over a run) never walks it out of
// the frame, while the voxel lattice stays the same (a static structure is never resampled).
// Ground truth and images follow the same crop (origin_um is written to texture.h5 and carried
// into image.h5). Whatever still falls outside (a filopodium longer than the reach) is clipped
// and counted in the file's /solver/field_of_view summary and a warning.
#pragma once
#include <cstdint>
#include <variant>
#include <vector>

#include "common/chunked_image.h"
#include "common/params.h"
#include "texture_module/body.h"
#include "texture_module/filopodia.h"
#include "texture_module/mesh.h"
#include "texture_module/rasterize.h"
#include "texture_module/vec.h"

namespace filogen::texture {

/// The step-0 grid (see the file comment). Throws UsageError above 2^31 voxels.
Grid initial_field_of_view(const TetMesh& mesh, const std::vector<Branch>& branches, const TextureParams& params);
/// The grid of a later step: `previous`'s shape and lattice, centred on `centroid` to the voxel.
Grid follow_field_of_view(const Grid& previous, Vec3 centroid);

/// Label values (DESIGN.md, BBBC046 coding).
inline constexpr std::uint16_t kBodyLabel = 50;

struct FrameStats {
  std::int64_t body_voxels = 0;
  std::int64_t filopodium_voxels = 0;     ///< voxels labelled with a branch
  std::int64_t overlap_voxels = 0;        ///< branch voxels already claimed (overlap rule)
  std::int64_t clipped_particles = 0;     ///< particles outside the grid (not in the phantom)
  std::int64_t body_particles_outside_mask = 0;  ///< body particles in a voxel not in M_b
  /// The first body particle whose carrier is not valid for the mesh (valid_carrier; it is not
  /// binned), −1 when all are: carriers read from a file are checked as they are binned, in the
  /// pass that reads them anyway (check_body_particles, a pass of its own, cost 6.6 ms a step).
  std::int64_t invalid_carrier = -1;
};

/// The images of a step on the grid's voxels, [z][y][x] in the chunks texture.h5 stores them in
/// (common/chunked_image.h): only chunks where the body or a filopodium can put a value exist.
using LabelImage = ChunkedImage<std::uint16_t>;
/// The phantom's particle counts: 16-bit while no voxel holds 65 536 particles or more (every
/// preset: a few per voxel), else 32-bit; texture.h5 stores them as uint32 either way
/// (h5::Writer::write_widened). Half the memory of 32-bit counts: the 13–19 MB of phantom chunks
/// are fresh memory in every module process, and fresh memory is slow on the VMs we run on.
class PhantomImage {
 public:
  PhantomImage() = default;
  explicit PhantomImage(ChunkedImage<std::uint16_t> counts) : counts_(std::move(counts)) {}
  explicit PhantomImage(ChunkedImage<std::uint32_t> counts) : counts_(std::move(counts)) {}
  /// The 16-bit counts, or nullptr when a voxel needed 32 bits.
  const ChunkedImage<std::uint16_t>* narrow() const { return std::get_if<ChunkedImage<std::uint16_t>>(&counts_); }
  const ChunkedImage<std::uint32_t>* wide() const { return std::get_if<ChunkedImage<std::uint32_t>>(&counts_); }
  std::uint32_t value(std::int64_t z, std::int64_t y, std::int64_t x) const {
    return std::visit([&](const auto& c) { return static_cast<std::uint32_t>(c.value(z, y, x)); }, counts_);
  }
  /// Dense [z][y][x] counts (tests, small images).
  std::vector<std::uint32_t> to_dense() const {
    return std::visit(
        [](const auto& c) {
          const auto d = c.to_dense();
          return std::vector<std::uint32_t>(d.begin(), d.end());
        },
        counts_);
  }
  friend bool operator==(const PhantomImage& a, const PhantomImage& b) { return a.to_dense() == b.to_dense(); }

 private:
  std::variant<ChunkedImage<std::uint16_t>, ChunkedImage<std::uint32_t>> counts_;
};
/// The chunk layout of `grid`'s images (shape n_z × n_y × n_x).
inline ChunkLayout image_layout(const Grid& grid) { return ChunkLayout({grid.n[2], grid.n[1], grid.n[0]}); }

/// The label image: the weighted sum of the mutually disjoint masks M_b and M_φ with their labels
/// (II-C3). The masks overlap where a branch starts inside the body or inside its mother branch,
/// or where two filopodia cross; they are made disjoint by priority: the body first, then the
/// branches in increasing label (so a mother branch keeps the voxels a side branch shares with
/// it, because a side branch's id j is larger than its mother's, and of two crossing filopodia
/// the one with the smaller k). `branch_voxels[b]` are the sorted voxels of branches[b]'s M_φ.
/// M_b is rasterized straight into the image from the body's boundary (boundary_surface,
/// rasterize_surface): the voxel centres with non-zero winding number, which for a conforming
/// mesh are the centres inside a tetrahedron (the definition of M_b, rasterize_tetrahedra) except
/// a centre lying exactly on a boundary face, which the rays' half-open rule puts inside on a face
/// where they leave the body and outside on one where they enter. Where boundary tetrahedra are
/// inverted the surface folds, and the folded part counts once (winding 2 is inside, a fold back
/// through the body is not a hole). This costs O(rows + voxels), against O(Σ tetrahedron rows)
/// for the tetrahedra (5 against 16 ms a step in filogen-bench-texture, overexpressing). Chunks are stored
/// where the body's box (body_box) or a branch voxel is.
LabelImage label_image(const TetMesh& body, const std::vector<Branch>& branches,
                       const std::vector<std::vector<std::int64_t>>& branch_voxels, const Grid& grid, FrameStats& stats);

/// The phantom of Eq. 13 as particle counts per voxel (I(x) = Q · count): body and filopodium
/// particles binned by the voxel containing them (in parallel; counts are exact integers, so the
/// result does not depend on `threads`); each body particle at its particle_position in `mesh`
/// (computed here in the grid's voxel units, in float, so a particle within a few 1e-5 voxel of
/// a voxel face may count in the neighbour; never stored). Also counts particles outside the
/// grid and body particles whose voxel is not in M_b (not labelled kBodyLabel), and checks every body particle's carrier
/// (valid_carrier): one that is not valid is not binned, and the first such is reported in
/// stats.invalid_carrier for the caller to raise (throw_invalid_carrier, naming the file). Chunks
/// are stored where a tetrahedron of `mesh` (each body particle is a convex combination of its
/// tetrahedron's vertices) or a filopodium particle reaches.
PhantomImage phantom_counts(const BodyParticles& body, const TetMesh& mesh,
                            const std::vector<float>& filopodium_positions, const Grid& grid, const LabelImage& labels,
                            FrameStats& stats, int threads);

}  // namespace filogen::texture
