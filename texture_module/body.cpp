// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/buffers.h"
#include "texture_module/body.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>

#include "common/error.h"
#include "common/parallel.h"
#include "common/rng.h"
#include "texture_module/perlin.h"

namespace filogen::texture {

std::vector<float> body_texture_image(const BodyRaster& raster, const TextureParams& p, double inner_coarseness_um,
                                      std::uint64_t seed, int threads) {
  std::vector<std::uint8_t> mask(raster.tet.size());
  for (std::size_t i = 0; i < mask.size(); ++i) mask[i] = raster.tet[i] >= 0;
  const Grid& box = raster.box;
  const std::vector<float> edm = distance_map(mask, box, threads);
  Rng inner_rng(seed, "texture-perlin", 0, 0), boundary_rng(seed, "texture-perlin", 0, 1);
  const PerlinNoise inner({inner_coarseness_um, p.inner_smoothness, p.inner_flicker, p.inner_fineness}, inner_rng);
  const PerlinNoise boundary({p.boundary_coarseness, p.boundary_smoothness, p.boundary_flicker, p.boundary_fineness},
                             boundary_rng);
  std::vector<float> image = zeroed_vector<float>(mask.size());
  const double w = p.boundary_width_um, s = p.transition_width_um, half = 0.5 * box.voxel_um;
  parallel_for(box.n[2], threads, [&](std::int64_t iz) {
    for (std::int64_t iy = 0; iy < box.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < box.n[0]; ++ix) {
        const auto i = static_cast<std::size_t>(box.index(ix, iy, iz));
        if (!mask[i]) continue;
        const Vec3 x = box.centre(ix, iy, iz);
        const double depth = std::max(0.0, static_cast<double>(edm[i]) - half);
        const double alpha = std::min(s, std::max(0.0, depth - w)) / s;
        double v = 0.0;
        if (alpha > 0.0) v += alpha * p.inner_intensity * inner(x);
        if (alpha < 1.0) v += (1.0 - alpha) * p.boundary_intensity * boundary(x);
        image[i] = static_cast<float>(v);
      }
  });
  return image;
}

BodyParticles seed_body_particles(const TetMesh& mesh, const std::vector<std::array<std::int32_t, 4>>& neighbours,
                                  const BodyRaster& raster, const std::vector<float>& image, double quantization,
                                  std::uint64_t seed, int threads, SeedingStats& stats) {
  const Grid& box = raster.box;
  struct Carriers {
    std::vector<std::int32_t> tet;
    std::vector<float> barycentric;
  };
  std::vector<Carriers> slices(static_cast<std::size_t>(box.n[2]));
  std::vector<std::int64_t> at_centre(slices.size(), 0);
  parallel_for(box.n[2], threads, [&](std::int64_t iz) {
    Carriers& out = slices[static_cast<std::size_t>(iz)];
    Rng rng(seed, "texture-body", 0, static_cast<std::uint64_t>(iz + raster.offset[2]));
    auto push = [&](std::int32_t t, const std::array<double, 4>& l) {
      out.tet.push_back(t);
      // Clamp rounding noise (|λ| < 1e-12 below 0) and renormalise.
      std::array<double, 4> c;
      double sum = 0.0;
      for (std::size_t k = 0; k < 4; ++k) sum += (c[k] = std::max(0.0, l[k]));
      for (std::size_t k = 0; k < 4; ++k) out.barycentric.push_back(static_cast<float>(c[k] / sum));
    };
    for (std::int64_t iy = 0; iy < box.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < box.n[0]; ++ix) {
        const auto i = static_cast<std::size_t>(box.index(ix, iy, iz));
        const std::int32_t home = raster.tet[i];
        if (home < 0 || !(image[i] > 0.0f)) continue;
        const auto count = static_cast<std::int64_t>(std::ceil(static_cast<double>(image[i]) / quantization));
        const Vec3 c = box.centre(ix, iy, iz);
        for (std::int64_t k = 0; k < count; ++k) {
          bool placed = false;
          for (int attempt = 0; attempt < 8 && !placed; ++attempt) {
            const Vec3 p = c + box.voxel_um * Vec3{rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5};
            std::array<double, 4> l;
            const std::int32_t t = locate(mesh, neighbours, home, p, l);
            if (t >= 0) {
              push(t, l);
              placed = true;
            }
          }
          if (!placed) {
            push(home, mesh.barycentric(static_cast<std::size_t>(home), c));
            ++at_centre[static_cast<std::size_t>(iz)];
          }
        }
      }
  });
  Carriers all;
  std::size_t n = 0;
  for (const auto& s : slices) n += s.tet.size();
  reserve_huge(all.tet, n);
  reserve_huge(all.barycentric, 4 * n);
  for (auto& s : slices) {
    all.tet.insert(all.tet.end(), s.tet.begin(), s.tet.end());
    all.barycentric.insert(all.barycentric.end(), s.barycentric.begin(), s.barycentric.end());
  }
  stats.particles = static_cast<std::int64_t>(n);
  stats.at_centre = 0;
  for (auto a : at_centre) stats.at_centre += a;
  return BodyParticles::owning(std::move(all.tet), std::move(all.barycentric));
}

std::vector<float> particle_positions(const BodyParticles& particles, const TetMesh& mesh, int threads) {
  std::vector<float> out(3 * particles.size());
  parallel_for(static_cast<std::int64_t>(particles.size()), threads, [&](std::int64_t i) {
    const auto u = static_cast<std::size_t>(i);
    const auto p = particle_position(particles, u, mesh);
    std::copy(p.begin(), p.end(), out.begin() + static_cast<std::ptrdiff_t>(3 * u));
  });
  return out;
}

AdvectionStats advection_stats(const BodyParticles& particles, const TetMesh& next, int threads) {
  AdvectionStats stats;
  std::vector<std::uint8_t> inverted(next.tets.size());
  for (std::size_t t = 0; t < next.tets.size(); ++t) {
    inverted[t] = next.signed_volume(t) <= 0.0;
    stats.inverted_tetrahedra += inverted[t];
  }
  if (stats.inverted_tetrahedra == 0) return stats;  // no particle to count
  const auto n = static_cast<std::int64_t>(particles.size());
  constexpr std::int64_t kBlock = 65536;
  const std::int64_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::int64_t> in_inverted(static_cast<std::size_t>(blocks), 0);
  parallel_for(blocks, threads, [&](std::int64_t b) {
    // Counted in a local: neighbouring blocks' entries of in_inverted share a cache line.
    std::int64_t count = 0;
    for (std::int64_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i)
    {
      // An index out of range (a bad carrier, reported by phantom_counts) counts as not inverted.
      const auto t = static_cast<std::uint32_t>(particles.tet[static_cast<std::size_t>(i)]);
      count += t < inverted.size() && inverted[t];
    }
    in_inverted[static_cast<std::size_t>(b)] = count;
  });
  for (std::int64_t c : in_inverted) stats.particles_in_inverted += c;
  return stats;
}

double max_vertex_displacement_um(const TetMesh& previous, const TetMesh& next) {
  double worst = 0.0;
  for (std::size_t v = 0; v < std::min(previous.vertices.size(), next.vertices.size()); ++v)
    worst = std::max(worst, norm(next.vertices[v] - previous.vertices[v]));
  return worst;
}

void check_body_particles(const BodyParticles& particles, const TetMesh& mesh, const std::string& what) {
  const auto nt = static_cast<std::int32_t>(mesh.tets.size());
  // Blocks on all threads (1.6 M particles per step); the message names the first bad particle.
  const auto n = static_cast<std::int64_t>(particles.size());
  constexpr std::int64_t kBlock = 1 << 16;
  const std::int64_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<std::int64_t> first_bad(static_cast<std::size_t>(blocks), -1);
  parallel_for(blocks, default_threads(), [&](std::int64_t b) {
    double sum = 0.0;
    for (std::int64_t i = b * kBlock; i < std::min(n, (b + 1) * kBlock); ++i)
      if (!valid_carrier(particles, static_cast<std::size_t>(i), nt, sum)) {
        first_bad[static_cast<std::size_t>(b)] = i;
        return;
      }
  });
  for (const std::int64_t bad : first_bad)
    if (bad >= 0) throw_invalid_carrier(particles, static_cast<std::size_t>(bad), mesh, what);
}

void throw_invalid_carrier(const BodyParticles& particles, std::size_t i, const TetMesh& mesh, const std::string& what) {
  const auto nt = static_cast<std::int32_t>(mesh.tets.size());
  const std::int32_t t = particles.tet[i];
  if (t < 0 || t >= nt)
    throw InputError(fmt::format("{}: /particles/body/tetrahedron[{}] = {} is not a tetrahedron of the body mesh "
                                 "(allowed 0 ≤ t < {}); the particle lies outside every tetrahedron",
                                 what, i, t, nt));
  double sum = 0.0;
  for (std::size_t k = 0; k < 4; ++k) {
    const double l = particles.barycentric[4 * i + k];
    if (!(l >= -kBarycentricSlack && l <= 1.0 + kBarycentricSlack))
      throw InputError(fmt::format("{}: /particles/body/barycentric[{}][{}] = {} is outside [0, 1] (tolerance 1e-4): "
                                   "the particle is outside its tetrahedron {}",
                                   what, i, k, l, t));
    sum += l;
  }
  throw InputError(fmt::format("{}: /particles/body/barycentric[{}] sums to {}, expected 1 (tolerance 1e-3)", what, i,
                               sum));
}

}  // namespace filogen::texture
