// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/buffers.h"
#include "texture_module/frame.h"

#include <algorithm>
#include <fmt/format.h>

#include <atomic>
#include <cmath>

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

std::vector<std::uint16_t> label_image(const BodyRaster& body, const std::vector<Branch>& branches,
                                       const std::vector<std::vector<std::int64_t>>& branch_voxels, const Grid& grid,
                                       FrameStats& stats, int threads) {
  std::vector<std::uint16_t> labels = zeroed_vector<std::uint16_t>(static_cast<std::size_t>(grid.size()));
  stats.body_voxels = 0;
  const Grid& box = body.box;
  parallel_for(box.n[2], threads, [&](std::int64_t iz) {
    for (std::int64_t iy = 0; iy < box.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < box.n[0]; ++ix)
        if (body.tet[static_cast<std::size_t>(box.index(ix, iy, iz))] >= 0)
          labels[static_cast<std::size_t>(grid.index(ix + body.offset[0], iy + body.offset[1], iz + body.offset[2]))] = kBodyLabel;
  });
  stats.body_voxels = body.inside;
  std::vector<std::size_t> order(branches.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return branches[a].label < branches[b].label; });
  stats.filopodium_voxels = stats.overlap_voxels = 0;
  for (std::size_t b : order)
    for (std::int64_t v : branch_voxels[b]) {
      auto& l = labels[static_cast<std::size_t>(v)];
      if (l == 0) {
        l = branches[b].label;
        ++stats.filopodium_voxels;
      } else {
        ++stats.overlap_voxels;
      }
    }
  return labels;
}

std::vector<std::uint32_t> phantom_counts(const std::vector<float>& body_positions,
                                          const std::vector<float>& filopodium_positions, const Grid& grid,
                                          const std::vector<std::uint16_t>& labels, FrameStats& stats, int threads) {
  std::vector<std::uint32_t> counts = zeroed_vector<std::uint32_t>(static_cast<std::size_t>(grid.size()));
  stats.clipped_particles = stats.body_particles_outside_mask = 0;
  // Blocks of particles in parallel; integer increments commute, so the counts do not depend on
  // the thread count or schedule.
  constexpr std::int64_t kBlock = 1 << 16;
  auto bin = [&](const std::vector<float>& pos, bool body) {
    const auto n = static_cast<std::int64_t>(pos.size() / 3);
    const std::int64_t blocks = (n + kBlock - 1) / kBlock;
    std::vector<std::int64_t> clipped(static_cast<std::size_t>(blocks), 0), stray(static_cast<std::size_t>(blocks), 0);
    parallel_for(blocks, threads, [&, grid = grid](std::int64_t b) {
      // Counted in locals (neighbouring blocks' entries share a cache line) and with the grid
      // copied to this worker (read through the caller's frame it bounced between the cores).
      std::int64_t block_clipped = 0, block_stray = 0;
      const float* p = pos.data();
      std::uint32_t* count = counts.data();
      const std::uint16_t* label = labels.data();
      for (std::int64_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i) {
        const auto u = static_cast<std::size_t>(3 * i);
        const std::int64_t v = grid.voxel_of({p[u], p[u + 1], p[u + 2]});
        if (v < 0) {
          ++block_clipped;
          continue;
        }
        std::atomic_ref<std::uint32_t>(count[static_cast<std::size_t>(v)]).fetch_add(1, std::memory_order_relaxed);
        if (body && label[static_cast<std::size_t>(v)] != kBodyLabel) ++block_stray;
      }
      clipped[static_cast<std::size_t>(b)] = block_clipped;
      stray[static_cast<std::size_t>(b)] = block_stray;
    });
    for (std::size_t b = 0; b < clipped.size(); ++b) {
      stats.clipped_particles += clipped[b];
      stats.body_particles_outside_mask += stray[b];
    }
  };
  bin(body_positions, true);
  bin(filopodium_positions, false);
  return counts;
}

}  // namespace filogen::texture
