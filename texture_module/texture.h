// SPDX-License-Identifier: GPL-3.0-or-later
// Texture module (paper II-C): time-coherent particle texture, filopodium particles, labelled masks and phantom.
//
//   filogen-texture --params P --step 0 --init --deformation S0/deformation.h5 --out S0/texture.h5
//   filogen-texture --params P --step N --prev-deformation S(N-1)/deformation.h5
//                   --deformation SN/deformation.h5 --texture S(N-1)/texture.h5 --out SN/texture.h5
//
// Step 0 rasterizes the body mesh into M_b, fills it with the Perlin mosaic of Eq. 12 and seeds
// ⌈Ĩ/Q⌉ particles per voxel (body.h); every later step moves those particles with the mesh at
// fixed barycentric coordinates (their number never changes), rebuilds the filopodium particles
// (filopodia.h), rasterizes M_b and every M_φ, and writes the label image and the phantom
// (frame.h, Eq. 13) on a field of view that follows the cell (frame.h). docs/texture.md has the
// design and the measured figures.
#pragma once
#include <filesystem>
#include <optional>
#include <vector>

#include "common/module_contract.h"
#include "texture_module/body.h"
#include "texture_module/filopodia.h"
#include "texture_module/frame.h"
#include "texture_module/mesh.h"

namespace filogen::texture {

/// One-line description shown by `filogen-texture --help`.
inline constexpr const char* summary =
    "Texture module (paper II-C): time-coherent particle texture, filopodium particles, labelled masks and "
    "phantom.";

/// Wall times of the phases of one step [s] (for the log and the benchmark; not written to files).
/// rasterize_body: step 0's M_b with the tetrahedron of every voxel (for the texture and the
/// seeding); labels: the label image, M_b rasterized into it; phantom: the binning, with every
/// body particle's position.
struct PhaseTimes {
  double rasterize_body = 0, body_texture = 0, body_particles = 0, filopodia = 0, labels = 0, phantom = 0;
  double total() const { return rasterize_body + body_texture + body_particles + filopodia + labels + phantom; }
};

/// Everything a step produces (what texture.h5 holds).
struct TextureFrame {
  Grid grid;
  BodyParticles body;
  std::vector<float> filopodium_positions;     ///< [n][3] µm
  std::vector<std::uint16_t> filopodium_labels;  ///< [n]
  PhantomImage phantom;  ///< [nz][ny][nx] particle counts
  LabelImage labels;     ///< [nz][ny][nx]
  FrameStats stats;
  SeedingStats seeding;      ///< step 0
  AdvectionStats advection;  ///< later steps
  PhaseTimes times;
};

/// Step 0 from the initial mesh and filopodia. Throws InputError when the body covers no voxel
/// centre of the grid.
TextureFrame initialize_texture(const TetMesh& mesh, const std::vector<Branch>& branches, const Params& params,
                                int threads);
/// A later step: moves `previous.body` with `next` (same topology), rebuilds the filopodia.
/// Only previous.grid and previous.body are used.
TextureFrame advance_texture(TextureFrame previous, const TetMesh& next, const std::vector<Branch>& branches,
                             const Params& params, int threads);

/// Writes `f` as texture.h5 (schemas/texture.toml) atomically, with `summaries` and the
/// /solver/field_of_view summary (grid, voxel counts, clipped particles, overlap voxels). The
/// body particle carriers are written, or, with `carriers_in` (the texture.h5 that already holds
/// the same carriers: step 0's), linked to that file by a path relative to `out`'s folder.
void write_texture(const std::filesystem::path& out, const h5::Provenance& provenance, const TextureFrame& f,
                   double quantization, const std::vector<SolverSummary>& summaries,
                   const std::optional<std::filesystem::path>& carriers_in);

/// Produces the step's texture output from a validated invocation (common/module_contract.h).
void run(const ModuleInvocation& invocation);

}  // namespace filogen::texture
