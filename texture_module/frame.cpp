// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/buffers.h"
#include "texture_module/frame.h"

#include <algorithm>
#include <fmt/format.h>

#include <atomic>
#include <cmath>
#include <limits>
#include <optional>

#include "common/error.h"
#include "common/parallel.h"

namespace filogen::texture {

Grid initial_field_of_view(const TetMesh& mesh, const std::vector<Branch>& branches, const TextureParams& p) {
  const Vec3 c = mesh.centroid();
  Vec3 reach;
  auto extend = [&](Vec3 q) {
    for (int a = 0; a < 3; ++a) reach[a] = std::max(reach[a], std::abs(q[a] - c[a]));
  };
  for (const Vec3& v : mesh.vertices) extend(v);
  for (const Branch& b : branches)
    for (std::size_t i = 0; i < b.points.size(); ++i) {
      extend(b.points[i] + Vec3{b.radii[i], b.radii[i], b.radii[i]});
      extend(b.points[i] - Vec3{b.radii[i], b.radii[i], b.radii[i]});
    }
  Grid g;
  g.voxel_um = p.voxel_size_um;
  for (int a = 0; a < 3; ++a) {
    const double half = reach[a] + p.margin_um + (a == 2 ? p.reach_z_um : p.reach_xy_um);
    const auto h = static_cast<std::int64_t>(std::ceil(half / g.voxel_um));
    g.n[static_cast<std::size_t>(a)] = 2 * h + 1;
    g.origin_um[a] = c[a] - static_cast<double>(h) * g.voxel_um;
  }
  constexpr std::int64_t kMaxVoxels = std::int64_t{1} << 31;  // 8 GiB of phantom: certainly a wrong voxel size
  if (g.size() > kMaxVoxels)
    throw UsageError(fmt::format("[texture] voxel_size_um = {} gives a field of view of {} × {} × {} voxels (more than "
                                 "2^31): use a larger voxel or smaller margin_um / reach_xy_um / reach_z_um",
                                 g.voxel_um, g.n[0], g.n[1], g.n[2]));
  return g;
}

Grid follow_field_of_view(const Grid& previous, Vec3 centroid) {
  Grid g = previous;
  for (int a = 0; a < 3; ++a) {
    const double target = centroid[a] - 0.5 * static_cast<double>(g.n[static_cast<std::size_t>(a)] - 1) * g.voxel_um;
    g.origin_um[a] = previous.origin_um[a] + g.voxel_um * std::round((target - previous.origin_um[a]) / g.voxel_um);
  }
  return g;
}

LabelImage label_image(const TetMesh& body, const std::vector<Branch>& branches,
                       const std::vector<std::vector<std::int64_t>>& branch_voxels, const Grid& grid, FrameStats& stats) {
  const ChunkLayout layout = image_layout(grid);
  std::vector<std::uint8_t> stored(static_cast<std::size_t>(layout.chunk_count()), 0);
  const BodyBox box = body_box(body, grid);
  const auto& o = box.offset;
  if (box.box.size() > 0)
    layout.mark_box({o[2], o[1], o[0]}, {o[2] + box.box.n[2] - 1, o[1] + box.box.n[1] - 1, o[0] + box.box.n[0] - 1},
                    stored);
  for (const auto& voxels : branch_voxels)
    for (std::int64_t v : voxels) {
      const auto [ix, iy, iz] = grid.coordinates(v);
      stored[static_cast<std::size_t>(layout.chunk_of(iz, iy, ix))] = 1;
    }
  LabelImage labels(layout.shape, stored);
  // M_b straight into the labels, by rays through the body's boundary surface (no per-voxel
  // tetrahedron is needed here).
  stats.body_voxels = rasterize_surface(boundary_surface(body), grid, labels, kBodyLabel);

  std::vector<std::size_t> order(branches.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return branches[a].label < branches[b].label; });
  stats.filopodium_voxels = stats.overlap_voxels = 0;
  for (std::size_t b : order)
    for (std::int64_t v : branch_voxels[b]) {
      const auto [ix, iy, iz] = grid.coordinates(v);
      std::uint16_t& l = *labels.find(iz, iy, ix);
      if (l == 0) {
        l = branches[b].label;
        ++stats.filopodium_voxels;
      } else {
        ++stats.overlap_voxels;
      }
    }
  return labels;
}

namespace {

/// Four floats or ints in one SSE register (GCC's vector extensions): the x, y, z of a vertex.
using F4 = float __attribute__((vector_size(16)));
using I4 = std::int32_t __attribute__((vector_size(16)));

/// The mesh's vertices in the grid's voxel units, (v − origin) / voxel + 0.5 per axis (x, y, z,
/// 0), and the grid's extent: a body particle's voxel is then the truncation of Σ λ_k u_k / Σ λ
/// over its tetrahedron's vertices, when every axis is in [0, extent). This is the voxel of its
/// particle_position up to float rounding (a few 1e-5 voxel at the grid's far side, as for the
/// float positions binned before): ~35 of 1.6 M particles per step of an overexpressing run
/// count in the neighbouring voxel of the double-precision reading. With the three axes in one
/// register the binning is 15-20 % faster than forming the position in double first.
struct VoxelUnits {
  std::vector<F4> vertex;
  F4 extent;
  VoxelUnits(const TetMesh& mesh, const Grid& grid) : vertex(mesh.vertices.size()) {
    const double per_voxel = 1.0 / grid.voxel_um;
    auto unit = [&](double q, double origin) { return static_cast<float>((q - origin) * per_voxel + 0.5); };
    for (std::size_t k = 0; k < vertex.size(); ++k) {
      const Vec3& q = mesh.vertices[k];
      vertex[k] = F4{unit(q.x, grid.origin_um.x), unit(q.y, grid.origin_um.y), unit(q.z, grid.origin_um.z), 0.0f};
    }
    extent = F4{static_cast<float>(grid.n[0]), static_cast<float>(grid.n[1]), static_cast<float>(grid.n[2]), 1.0f};
  }
};

/// The particles binned into counts of type Count on the chunks `stored` (phantom_counts), or
/// nullopt when a voxel's count would not fit in Count.
template <class Count, class VoxelOf>
std::optional<ChunkedImage<Count>> bin_particles(const Grid& grid, const BodyParticles& body, const TetMesh& mesh,
                                                 const std::vector<float>& filopodium_positions,
                                                 const ChunkLayout& layout, const std::vector<std::uint8_t>& stored,
                                                 const VoxelOf& voxel_of, const LabelImage& labels, FrameStats& stats,
                                                 int threads) {
  ChunkedImage<Count> counts(layout.shape, stored);
  stats.clipped_particles = stats.body_particles_outside_mask = 0;
  std::atomic<bool> overflow{false};
  // Blocks of particles in parallel, counted with atomic increments: integer increments commute,
  // so the counts do not depend on the thread count or schedule. (Counting without atomics, each
  // thread in its own z-slab with the particles that crossed into another deferred, was 1-2 ms
  // faster in filogen-bench-texture but no faster in a real run, where the cell turns and most
  // particles were deferred: docs/texture.md.)
  const auto n = static_cast<std::int64_t>(body.size());
  constexpr std::int64_t kBlock = 1 << 16;
  const std::int64_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::int64_t> clipped(static_cast<std::size_t>(blocks), 0), invalid(static_cast<std::size_t>(blocks), -1);
  const auto tetrahedra = static_cast<std::int32_t>(mesh.tets.size());
  std::atomic<bool> unstored{false};
  const VoxelUnits units(mesh, grid);
  parallel_for(blocks, threads, [&](std::int64_t b) {
    // Counted in locals: neighbouring blocks' entries share a cache line.
    std::int64_t block_clipped = 0, block_invalid = -1;
    for (std::int64_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i) {
      double sum = 0.0;
      if (!valid_carrier(body, static_cast<std::size_t>(i), tetrahedra, sum)) {
        if (block_invalid < 0) block_invalid = i;
        continue;
      }
      const auto& tet = mesh.tets[static_cast<std::size_t>(body.tet[static_cast<std::size_t>(i)])];
      const float* l = body.barycentric.data() + 4 * i;
      const float inverse_sum = static_cast<float>(1.0 / sum);
      F4 u = F4{0, 0, 0, 0};
      for (std::size_t k = 0; k < 4; ++k) u += (l[k] * inverse_sum) * units.vertex[static_cast<std::size_t>(tet[k])];
      const I4 inside = (u >= F4{0, 0, 0, 0}) & (u < units.extent);
      if (!(inside[0] & inside[1] & inside[2])) {
        ++block_clipped;
        continue;
      }
      const I4 v = __builtin_convertvector(u, I4);  // truncation: the floor of the non-negative
      Count* c = counts.find(v[2], v[1], v[0]);
      if (!c) {
        unstored = true;
        continue;
      }
      if (std::atomic_ref<Count>(*c).fetch_add(1, std::memory_order_relaxed) == std::numeric_limits<Count>::max())
        overflow.store(true, std::memory_order_relaxed);
    }
    clipped[static_cast<std::size_t>(b)] = block_clipped;
    invalid[static_cast<std::size_t>(b)] = block_invalid;
  });
  for (std::size_t b = 0; b < clipped.size(); ++b) stats.clipped_particles += clipped[b];
  stats.invalid_carrier = -1;
  for (std::int64_t i : invalid)
    if (i >= 0) {
      stats.invalid_carrier = i;  // the first
      break;
    }
  if (overflow) return std::nullopt;
  if (unstored)
    throw std::logic_error("phantom_counts: a body particle lies outside the bounding box of every tetrahedron of the "
                           "mesh it was moved with");
  // The body particles in voxels outside M_b, from the counts (only body particles are binned
  // yet) against the labels, chunk by chunk of the same layout: looking each particle's label up
  // as it was binned cost a third of the binning (a second random access per particle).
  std::vector<std::int64_t> stray(static_cast<std::size_t>(layout.chunk_count()), 0);
  parallel_for(layout.chunk_count(), threads, [&](std::int64_t c) {
    const Count* n = counts.chunk(c);
    if (!n) return;
    const std::uint16_t* l = labels.chunk(c);
    std::int64_t outside = 0;
    for (std::int64_t i = 0; i < layout.chunk_elements(); ++i) outside += (l && l[i] == kBodyLabel) ? 0 : n[i];
    stray[static_cast<std::size_t>(c)] = outside;
  });
  for (std::int64_t s : stray) stats.body_particles_outside_mask += s;
  // Filopodium particles (thousands): on this thread.
  for (std::size_t i = 0; i + 2 < filopodium_positions.size(); i += 3) {
    std::array<std::int64_t, 3> v{};
    if (!voxel_of({filopodium_positions[i], filopodium_positions[i + 1], filopodium_positions[i + 2]}, v)) {
      ++stats.clipped_particles;
      continue;
    }
    Count& c = *counts.find(v[0], v[1], v[2]);  // its chunk was stored for it above
    if (c == std::numeric_limits<Count>::max()) return std::nullopt;
    ++c;
  }
  return counts;
}

}  // namespace

PhantomImage phantom_counts(const BodyParticles& body, const TetMesh& mesh,
                            const std::vector<float>& filopodium_positions, const Grid& grid, const LabelImage& labels,
                            FrameStats& stats, int threads) {
  const ChunkLayout layout = image_layout(grid);
  // The chunks: those meeting a tetrahedron's bounding box, one voxel wider (the carriers'
  // barycentric tolerance of 1e-4 and the positions' float rounding), and those of the
  // filopodium particles.
  std::vector<std::uint8_t> stored(static_cast<std::size_t>(layout.chunk_count()), 0);
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    std::array<std::int64_t, 3> lo{}, hi{};  // (z, y, x)
    for (int a = 0; a < 3; ++a) {
      const auto [low, high] = coordinate_range(mesh, t, grid, a);
      const auto axis = static_cast<std::size_t>(2 - a);
      lo[axis] = static_cast<std::int64_t>(std::floor(std::max(low, -2.0) + 0.5)) - 1;
      hi[axis] = static_cast<std::int64_t>(std::floor(std::min(high, static_cast<double>(grid.n[static_cast<std::size_t>(a)]) + 1.0) + 0.5)) + 1;
    }
    layout.mark_box(lo, hi, stored);
  }
  // The voxel (z, y, x) of a position, or false outside the grid: floor((p − origin) / voxel +
  // 0.5), with the reciprocal of the voxel (one multiplication per axis, not a division) and a
  // cast, which truncates: the floor for the non-negative values inside the grid (std::floor is a
  // call into libm on x86-64). The filopodium chunks are marked with the same function as their
  // particles are binned with.
  const double per_um = 1.0 / grid.voxel_um;
  const std::array<double, 3> origin = {grid.origin_um.x, grid.origin_um.y, grid.origin_um.z};
  const std::array<double, 3> extent = {static_cast<double>(grid.n[0]), static_cast<double>(grid.n[1]),
                                        static_cast<double>(grid.n[2])};
  auto voxel_of = [per_um, origin, extent](const std::array<float, 3>& p, std::array<std::int64_t, 3>& zyx) {
    bool inside = true;
    for (std::size_t a = 0; a < 3; ++a) {
      const double u = (static_cast<double>(p[a]) - origin[a]) * per_um + 0.5;
      inside &= u >= 0.0 && u < extent[a];
      zyx[2 - a] = inside ? static_cast<std::int64_t>(u) : 0;
    }
    return inside;
  };
  for (std::size_t i = 0; i + 2 < filopodium_positions.size(); i += 3) {
    std::array<std::int64_t, 3> v{};
    if (voxel_of({filopodium_positions[i], filopodium_positions[i + 1], filopodium_positions[i + 2]}, v))
      stored[static_cast<std::size_t>(layout.chunk_of(v[0], v[1], v[2]))] = 1;
  }
  // 16-bit counts first; 32-bit only when a voxel overflows (then everything is binned again).
  if (std::optional<ChunkedImage<std::uint16_t>> narrow =
          bin_particles<std::uint16_t>(grid, body, mesh, filopodium_positions, layout, stored, voxel_of, labels, stats, threads))
    return PhantomImage(std::move(*narrow));
  return PhantomImage(
      *bin_particles<std::uint32_t>(grid, body, mesh, filopodium_positions, layout, stored, voxel_of, labels, stats, threads));
}

}  // namespace filogen::texture
