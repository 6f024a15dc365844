// SPDX-License-Identifier: GPL-3.0-or-later
// Cell-body texture particles (paper II-C1): the texture image Ĩ of Eq. 12 at initialization, the
// ⌈Ĩ(x)/Q⌉ particles per voxel, and their advection with the deformed body mesh.
#pragma once
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/params.h"
#include "texture_module/mesh.h"
#include "texture_module/rasterize.h"
#include "texture_module/vec.h"

namespace filogen::texture {

/// Body particles, each carried by one tetrahedron at fixed barycentric coordinates. The position
/// is always Σ λ_i v_i of the current mesh (particle_position), so an advection step costs
/// O(particles) and follows the piecewise-affine interpolation of the deformation exactly. The
/// carriers (tet, barycentric) never change after seeding, so only step 0's texture.h5 stores them
/// (schemas/texture.toml); positions are not stored, in files or in memory: the phantom bins each
/// particle at its position in the step's mesh as it computes it (frame.h, phantom_counts).
/// The carriers are read-only: later steps view step 0's file's pages (h5::Reader::view maps
/// them), so a step makes no copy of its 32 MB; copies of a BodyParticles share them.
struct BodyParticles {
  std::span<const std::int32_t> tet;   ///< [n] carrying tetrahedron
  std::span<const float> barycentric;  ///< [n][4] λ, Σ = 1, all in [0, 1]
  /// What `tet` and `barycentric` view: vectors made at seeding, or a file's mapped pages.
  std::shared_ptr<const void> tet_storage, barycentric_storage;

  std::size_t size() const { return tet.size(); }
  /// Particles owning their carriers (seeding, tests).
  static BodyParticles owning(std::vector<std::int32_t> tet, std::vector<float> barycentric) {
    BodyParticles b;
    auto t = std::make_shared<const std::vector<std::int32_t>>(std::move(tet));
    auto l = std::make_shared<const std::vector<float>>(std::move(barycentric));
    b.tet = *t;
    b.barycentric = *l;
    b.tet_storage = std::move(t);
    b.barycentric_storage = std::move(l);
    return b;
  }
};

/// The carrier rule's tolerances: each λ in [−kBarycentricSlack, 1 + kBarycentricSlack], Σλ within
/// kBarycentricSumSlack of 1 (float carriers of points on a face or a vertex, a little rounding).
inline constexpr double kBarycentricSlack = 1e-4, kBarycentricSumSlack = 1e-3;

/// Whether particle i's carrier is one of a mesh of `tetrahedra` tetrahedra: tetrahedron index in
/// [0, tetrahedra), barycentric coordinates within the slack of [0, 1] (NaN fails) summing to 1
/// within kBarycentricSumSlack (check_body_particles' rule). `sum` gets Σλ.
inline bool valid_carrier(const BodyParticles& particles, std::size_t i, std::int32_t tetrahedra, double& sum) {
  // Bitwise, not short-circuit, so that the test is one well-predicted branch per particle.
  const float* b = particles.barycentric.data() + 4 * i;
  const double l0 = b[0], l1 = b[1], l2 = b[2], l3 = b[3];
  constexpr double lo = -kBarycentricSlack, hi = 1.0 + kBarycentricSlack;
  sum = l0 + l1 + l2 + l3;
  return (static_cast<std::uint32_t>(particles.tet[i]) < static_cast<std::uint32_t>(tetrahedra)) &
         (l0 >= lo) & (l0 <= hi) & (l1 >= lo) & (l1 <= hi) & (l2 >= lo) & (l2 <= hi) & (l3 >= lo) & (l3 <= hi) &
         (std::abs(sum - 1.0) <= kBarycentricSumSlack);
}

/// Particle i's position in `mesh` [µm]: Σ λ_k v_k of its tetrahedron (λ normalised by their sum,
/// by one reciprocal), rounded to float. The phantom bins the same combination in the grid's
/// voxel units, in float (frame.h, phantom_counts).
inline std::array<float, 3> particle_position(const BodyParticles& particles, std::size_t i, const TetMesh& mesh) {
  const float* b = particles.barycentric.data() + 4 * i;
  const auto& tet = mesh.tets[static_cast<std::size_t>(particles.tet[i])];
  const double inverse_sum = 1.0 / (double{b[0]} + double{b[1]} + double{b[2]} + double{b[3]});
  Vec3 p;
  for (std::size_t k = 0; k < 4; ++k) p = p + (double{b[k]} * inverse_sum) * mesh.vertices[static_cast<std::size_t>(tet[k])];
  return {static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z)};
}
/// Every particle's position in `mesh`, [n][3] µm (x, y, z) (for tests and inspection).
std::vector<float> particle_positions(const BodyParticles& particles, const TetMesh& mesh, int threads);

/// The cell-body texture image Ĩ(x) of Eq. 12 on the raster's box (raster.box, 0 outside M_b):
///   Ĩ = (α Ĩ_ci + (1 − α) Ĩ_cb) · M_b,  α = min(s, max(0, EDM − w)) / s,
/// with Ĩ_ci = inner_intensity · ρ_ci(x) and Ĩ_cb = boundary_intensity · ρ_cb(x) (Eqs. 10, 11;
/// perlin.h for ρ). EDM is the distance from the voxel centre to the body surface, estimated as
/// the distance to the nearest outside voxel centre minus half a voxel (the surface lies between
/// the last inside and the first outside centre): with the paper's w = 0.1 µm at 0.126 µm voxels
/// the outermost voxel layer (EDM ≈ 0.063 µm) is pure cortex and the next (0.189 µm) pure inner
/// texture. (Read literally, the raw centre-to-centre distance would leave no voxel with α = 0 at
/// that voxel size, i.e. no cortex at all.) The noises come from the streams (seed,
/// "texture-perlin", 0, 0) and (…, 1). `inner_coarseness_um` is C_ci already drawn for the cell.
std::vector<float> body_texture_image(const BodyRaster& raster, const TextureParams& params, double inner_coarseness_um,
                                      std::uint64_t seed, int threads);

struct SeedingStats {
  std::int64_t particles = 0;        ///< Σ_x ⌈Ĩ(x)/Q⌉
  std::int64_t at_centre = 0;        ///< particles placed at their voxel centre (see seed_body_particles)
};
/// ⌈Ĩ(x)/Q⌉ particles for every voxel of M_b (`image` on raster.box), each uniform in its voxel cube, then located in
/// the mesh by a walk from the tetrahedron of the voxel centre. A jittered point that falls
/// outside the body (a boundary voxel is partly outside) is redrawn up to 8 times, then placed at
/// the voxel centre, which is inside by the definition of M_b; so the count is exactly Σ⌈Ĩ/Q⌉ and
/// every particle has a tetrahedron. Random streams (seed, "texture-body", 0, z-slice): the result
/// does not depend on `threads`.
BodyParticles seed_body_particles(const TetMesh& mesh, const std::vector<std::array<std::int32_t, 4>>& neighbours,
                                  const BodyRaster& raster, const std::vector<float>& image, double quantization,
                                  std::uint64_t seed, int threads, SeedingStats& stats);

struct AdvectionStats {
  std::int64_t inverted_tetrahedra = 0;  ///< tetrahedra with volume ≤ 0 in the new mesh
  std::int64_t particles_in_inverted = 0;
};
/// Advection of the particles to `next` (same topology as the mesh the particles were seeded in):
/// each is at particle_position(…, next), and this counts the inverted tetrahedra of `next` and
/// the particles they carry. Rule for degenerate motion: a particle never changes tetrahedron nor barycentric
/// coordinates. A particle therefore cannot leave the body while its tetrahedron keeps a positive
/// volume (it stays a convex combination of the tetrahedron's vertices, which are body vertices,
/// inside the tetrahedron); if the tetrahedron inverts, the particle follows the same convex
/// combination of the inverted vertices (continuous in time, possibly outside the body's surface
/// where the inverted tetrahedron pokes out) and is counted in `particles_in_inverted`; when the
/// mesh untangles later, the particle is back where it belongs. Nothing is ever lost or created.
AdvectionStats advection_stats(const BodyParticles& particles, const TetMesh& next, int threads);

/// The largest vertex displacement between two meshes of one topology [µm]: a bound on every
/// particle's displacement (each is a convex combination of its tetrahedron's vertices).
double max_vertex_displacement_um(const TetMesh& previous, const TetMesh& next);

/// Checks particle carriers read from a texture.h5 (`what` names the file): tetrahedron indices
/// in [0, n_tetrahedra of `mesh`), barycentric coordinates in [−1e-4, 1 + 1e-4] summing to 1
/// within 1e-3 (valid_carrier). Throws InputError naming the dataset, the particle, the value and the allowed
/// range.
void check_body_particles(const BodyParticles& particles, const TetMesh& mesh, const std::string& what);
/// The InputError check_body_particles throws for particle i, whose carrier is not valid_carrier.
[[noreturn]] void throw_invalid_carrier(const BodyParticles& particles, std::size_t i, const TetMesh& mesh,
                                        const std::string& what);

}  // namespace filogen::texture
