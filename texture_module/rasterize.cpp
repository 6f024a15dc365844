// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/buffers.h"
#include "texture_module/rasterize.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "common/parallel.h"
#include "common/tet_boundary.h"

namespace filogen::texture {
namespace {

constexpr std::int64_t kSlab = 4;  // z-slices per parallel work item

std::int64_t first_at_or_above(double c) { return static_cast<std::int64_t>(std::ceil(c)); }
std::int64_t last_at_or_below(double c) { return static_cast<std::int64_t>(std::floor(c)); }

}  // namespace

BodyBox body_box(const TetMesh& mesh, const Grid& grid) {
  BodyBox out;
  // The mesh's voxel-centre bounding box clipped to the grid.
  std::int64_t blo[3], bhi[3];
  for (int a = 0; a < 3; ++a) {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const Vec3& v : mesh.vertices) {
      lo = std::min(lo, grid.coord(v, a));
      hi = std::max(hi, grid.coord(v, a));
    }
    const std::int64_t n = grid.n[static_cast<std::size_t>(a)];
    blo[a] = std::clamp<std::int64_t>(first_at_or_above(lo), 0, n);
    bhi[a] = std::clamp<std::int64_t>(last_at_or_below(hi), -1, n - 1);
    if (mesh.vertices.empty() || bhi[a] < blo[a]) blo[a] = 0, bhi[a] = -1;
  }
  out.box.voxel_um = grid.voxel_um;
  for (int a = 0; a < 3; ++a) {
    out.offset[static_cast<std::size_t>(a)] = blo[a];
    out.box.n[static_cast<std::size_t>(a)] = std::max<std::int64_t>(0, bhi[a] - blo[a] + 1);
  }
  if (out.box.size() == 0) out.box.n = {0, 0, 0};
  out.box.origin_um = grid.centre(blo[0], blo[1], blo[2]);
  return out;
}

namespace {

/// The voxels of `box` (a BodyBox of `grid`) whose centre lies in a tetrahedron of `mesh` (see
/// rasterize_tetrahedra): per tetrahedron and voxel row the x-interval where the four barycentric
/// coordinates are ≥ 0, in parallel over z-slabs of kSlab planes, the tetrahedra of a slab in
/// ascending order. For each voxel (box indices) not yet `claimed(ix, iy, iz)`, a tetrahedron
/// containing its centre calls claim(ix, iy, iz, t): the lowest-index one, since a claimed voxel
/// is skipped. Returns the number of claimed voxels and counts in `clipped` the tetrahedra
/// reaching outside the grid.
template <class Claimed, class Claim>
std::int64_t for_each_inside_voxel(const TetMesh& mesh, const Grid& grid, const BodyBox& body, int threads,
                                   std::int64_t& clipped, Claimed&& claimed, Claim&& claim) {
  const Grid& g = body.box;
  const std::int64_t* blo = body.offset.data();
  const std::int64_t nslabs = (g.n[2] + kSlab - 1) / kSlab;
  struct Tet {
    std::int64_t lo[3], hi[3];
    double c[4], gx[4], gy[4], gz[4];  // λ_i(ix, iy, iz) = c + gx·ix + gy·iy + gz·iz (box indices)
    double inverse_gx[4];              // 1 / gx (0 where gx = 0): the row bounds by multiplication
  };
  std::vector<Tet> info(mesh.tets.size());
  std::vector<std::vector<std::int32_t>> bucket(static_cast<std::size_t>(nslabs));
  clipped = 0;
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    Tet& b = info[t];
    bool outside = false, empty = false;
    for (int a = 0; a < 3; ++a) {
      const auto [lo, hi] = coordinate_range(mesh, t, g, a);
      b.lo[a] = first_at_or_above(lo);
      b.hi[a] = last_at_or_below(hi);
      const std::int64_t n = g.n[static_cast<std::size_t>(a)];
      const std::int64_t full_lo = b.lo[a] + blo[a], full_hi = b.hi[a] + blo[a];
      if (full_lo < 0 || full_hi >= grid.n[static_cast<std::size_t>(a)]) outside = true;
      b.lo[a] = std::max<std::int64_t>(b.lo[a], 0);
      b.hi[a] = std::min<std::int64_t>(b.hi[a], n - 1);
      if (b.lo[a] > b.hi[a]) empty = true;
    }
    if (outside) ++clipped;
    if (empty || std::abs(mesh.signed_volume(t)) < 1e-18) continue;
    const auto l0 = mesh.barycentric(t, g.centre(0, 0, 0)), lx = mesh.barycentric(t, g.centre(1, 0, 0)),
               ly = mesh.barycentric(t, g.centre(0, 1, 0)), lz = mesh.barycentric(t, g.centre(0, 0, 1));
    for (std::size_t i = 0; i < 4; ++i) {
      b.c[i] = l0[i];
      b.gx[i] = lx[i] - l0[i];
      b.gy[i] = ly[i] - l0[i];
      b.gz[i] = lz[i] - l0[i];
      b.inverse_gx[i] = b.gx[i] != 0.0 ? 1.0 / b.gx[i] : 0.0;
    }
    for (std::int64_t s = b.lo[2] / kSlab; s <= b.hi[2] / kSlab; ++s) bucket[static_cast<std::size_t>(s)].push_back(static_cast<std::int32_t>(t));
  }
  constexpr double kSure = 1e-9;  // affine evaluation error ≪ this for grids below 10^5 voxels a side
  std::vector<std::int64_t> inside(bucket.size(), 0);
  parallel_for(nslabs, threads, [&](std::int64_t s) {
    const std::int64_t z0 = s * kSlab, z1 = std::min(g.n[2], z0 + kSlab) - 1;
    std::int64_t count = 0;
    for (std::int32_t t : bucket[static_cast<std::size_t>(s)]) {  // ascending: the lowest index wins
      const Tet& b = info[static_cast<std::size_t>(t)];
      for (std::int64_t iz = std::max(z0, b.lo[2]); iz <= std::min(z1, b.hi[2]); ++iz)
        for (std::int64_t iy = b.lo[1]; iy <= b.hi[1]; ++iy) {
          // x-intervals where all λ ≥ +kSure (sure) and ≥ −kSure (maybe). (The bounds' rounding,
          // by a reciprocal or not, is ≪ kSure: the sure interval stays inside and the maybe
          // interval outside the exact one, and the band between is decided exactly.)
          double sure_lo = static_cast<double>(b.lo[0]), sure_hi = static_cast<double>(b.hi[0]);
          double maybe_lo = sure_lo, maybe_hi = sure_hi;
          for (std::size_t i = 0; i < 4; ++i) {
            const double r = b.c[i] + b.gy[i] * static_cast<double>(iy) + b.gz[i] * static_cast<double>(iz);
            const double gx = b.gx[i];
            if (gx > 0.0) {
              sure_lo = std::max(sure_lo, (kSure - r) * b.inverse_gx[i]);
              maybe_lo = std::max(maybe_lo, (-kSure - r) * b.inverse_gx[i]);
            } else if (gx < 0.0) {
              sure_hi = std::min(sure_hi, (kSure - r) * b.inverse_gx[i]);
              maybe_hi = std::min(maybe_hi, (-kSure - r) * b.inverse_gx[i]);
            } else {
              if (r < -kSure) maybe_hi = -1.0, maybe_lo = 1.0;
              if (r < kSure) sure_hi = -1.0, sure_lo = 1.0;
            }
          }
          if (maybe_lo > maybe_hi) continue;
          const std::int64_t m0 = first_at_or_above(maybe_lo), m1 = last_at_or_below(maybe_hi);
          const std::int64_t s0 = first_at_or_above(sure_lo), s1 = last_at_or_below(sure_hi);
          for (std::int64_t ix = m0; ix <= m1; ++ix) {
            if (claimed(ix, iy, iz)) continue;
            bool in = ix >= s0 && ix <= s1;
            if (!in) {
              const auto l = mesh.barycentric(static_cast<std::size_t>(t), g.centre(ix, iy, iz));
              in = l[0] >= -1e-12 && l[1] >= -1e-12 && l[2] >= -1e-12 && l[3] >= -1e-12;
            }
            if (in) {
              claim(ix, iy, iz, t);
              ++count;
            }
          }
        }
    }
    inside[static_cast<std::size_t>(s)] = count;
  });
  std::int64_t total = 0;
  for (auto c : inside) total += c;
  return total;
}

}  // namespace

BodyRaster rasterize_tetrahedra(const TetMesh& mesh, const Grid& grid, int threads) {
  BodyRaster out;
  static_cast<BodyBox&>(out) = body_box(mesh, grid);
  const Grid& g = out.box;
  out.tet = zeroed_vector<std::int32_t>(static_cast<std::size_t>(g.size()), -1);
  std::int32_t* tet = out.tet.data();
  out.inside = for_each_inside_voxel(
      mesh, grid, out, threads, out.clipped,
      [&](std::int64_t ix, std::int64_t iy, std::int64_t iz) { return tet[g.index(ix, iy, iz)] >= 0; },
      [&](std::int64_t ix, std::int64_t iy, std::int64_t iz, std::int32_t t) { tet[g.index(ix, iy, iz)] = t; });
  return out;
}

namespace {

/// Edge function of the (y, z)-projected edge p→q at s, exactly antisymmetric in p and q
/// (computed in a canonical vertex order and negated when swapped).
double edge_function(Vec3 p, Vec3 q, double sy, double sz) {
  const bool swap = (q.y < p.y) || (q.y == p.y && q.z < p.z);
  const Vec3 a = swap ? q : p, b = swap ? p : q;
  const double e = (b.y - a.y) * (sz - a.z) - (b.z - a.z) * (sy - a.y);
  return swap ? -e : e;
}

/// Top-left rule for an edge p→q of a counter-clockwise (in (y, z)) triangle: points exactly on
/// it are inside for exactly one of the two triangles sharing it.
bool owns_edge(Vec3 p, Vec3 q) {
  const double dy = q.y - p.y, dz = q.z - p.z;
  return dz < 0.0 || (dz == 0.0 && dy < 0.0);
}

struct Crossing {
  std::int64_t row;  // iz * ny + iy
  double x;          // voxel coordinate along x
  int sign;          // +1 entering (normal x < 0), −1 leaving
  bool operator<(const Crossing& o) const { return row != o.row ? row < o.row : x < o.x; }
};

/// Calls run(iz, iy, x0, x1) for every run [x0, x1] of voxel centres of `grid` in row (iy, iz)
/// with non-zero winding number with respect to `s` (see rasterize_surface), rows in ascending
/// (iz, iy) order, the runs of a row disjoint and in ascending x.
template <class Run>
void for_each_inside_run(const Surface& s, const Grid& grid, Run&& run) {
  std::vector<Crossing> crossings;
  for (const auto& tri : s.triangles) {
    Vec3 v[3];
    for (int i = 0; i < 3; ++i) {
      const Vec3 p = s.vertices[static_cast<std::size_t>(tri[static_cast<std::size_t>(i)])];
      v[i] = {grid.coord(p, 0), grid.coord(p, 1), grid.coord(p, 2)};  // voxel coordinates
    }
    const double area = (v[1].y - v[0].y) * (v[2].z - v[0].z) - (v[1].z - v[0].z) * (v[2].y - v[0].y);
    if (area == 0.0) continue;  // parallel to the rays: no crossing
    const int sign = area > 0.0 ? -1 : +1;  // area > 0 ⇔ normal x > 0 ⇔ the ray leaves
    if (area < 0.0) std::swap(v[1], v[2]);  // counter-clockwise in (y, z)
    const std::int64_t y0 = std::max<std::int64_t>(0, first_at_or_above(std::min({v[0].y, v[1].y, v[2].y})));
    const std::int64_t y1 = std::min<std::int64_t>(grid.n[1] - 1, last_at_or_below(std::max({v[0].y, v[1].y, v[2].y})));
    const std::int64_t z0 = std::max<std::int64_t>(0, first_at_or_above(std::min({v[0].z, v[1].z, v[2].z})));
    const std::int64_t z1 = std::min<std::int64_t>(grid.n[2] - 1, last_at_or_below(std::max({v[0].z, v[1].z, v[2].z})));
    for (std::int64_t iz = z0; iz <= z1; ++iz)
      for (std::int64_t iy = y0; iy <= y1; ++iy) {
        const double sy = static_cast<double>(iy), sz = static_cast<double>(iz);
        double e[3];
        bool in = true;
        for (int i = 0; i < 3 && in; ++i) {
          const Vec3 p = v[(i + 1) % 3], q = v[(i + 2) % 3];  // edge opposite vertex i
          e[i] = edge_function(p, q, sy, sz);
          in = e[i] > 0.0 || (e[i] == 0.0 && owns_edge(p, q));
        }
        if (!in) continue;
        const double sum = e[0] + e[1] + e[2];
        const double x = sum != 0.0 ? (e[0] * v[0].x + e[1] * v[1].x + e[2] * v[2].x) / sum : v[0].x;
        crossings.push_back({iz * grid.n[1] + iy, x, sign});
      }
  }
  std::sort(crossings.begin(), crossings.end());
  for (std::size_t i = 0; i < crossings.size();) {
    std::size_t j = i;
    while (j < crossings.size() && crossings[j].row == crossings[i].row) ++j;
    int winding = 0;
    std::int64_t next = 0;  // the first voxel of the row not yet in a run
    for (std::size_t k = i; k + 1 < j; ++k) {
      const bool entering = winding == 0;
      winding += crossings[k].sign;
      if (winding == 0) continue;
      // Voxel centres between crossings k and k+1, a centre on the surface counted inside (as
      // a centre on a tetrahedron's face is in M_b), each once.
      const std::int64_t a = std::max(next, entering ? first_at_or_above(crossings[k].x) : last_at_or_below(crossings[k].x) + 1);
      const std::int64_t b = std::min<std::int64_t>(grid.n[0] - 1, last_at_or_below(crossings[k + 1].x));
      if (a <= b) {
        run(crossings[i].row / grid.n[1], crossings[i].row % grid.n[1], a, b);
        next = b + 1;
      }
    }
    i = j;
  }
}

}  // namespace

std::vector<std::int64_t> rasterize_surface(const Surface& s, const Grid& grid) {
  std::vector<std::int64_t> out;  // ascending: rows ascend, and a row's runs are disjoint and ascend
  for_each_inside_run(s, grid, [&](std::int64_t iz, std::int64_t iy, std::int64_t x0, std::int64_t x1) {
    const std::int64_t base = (iz * grid.n[1] + iy) * grid.n[0];
    for (std::int64_t ix = x0; ix <= x1; ++ix) out.push_back(base + ix);
  });
  return out;
}

std::int64_t rasterize_surface(const Surface& s, const Grid& grid, ChunkedImage<std::uint16_t>& image,
                               std::uint16_t value) {
  const std::int64_t chunk_x = image.layout().chunk[2];
  std::int64_t inside = 0;
  for_each_inside_run(s, grid, [&](std::int64_t iz, std::int64_t iy, std::int64_t x0, std::int64_t x1) {
    inside += x1 - x0 + 1;
    for (std::int64_t x = x0; x <= x1;) {  // one fill per chunk the run crosses
      const std::int64_t end = std::min(x1 + 1, (x / chunk_x + 1) * chunk_x);
      std::uint16_t* p = image.find(iz, iy, x);
      if (!p) throw std::logic_error("rasterize_surface: a voxel inside the surface is in an absent chunk");
      std::fill(p, p + (end - x), value);
      x = end;
    }
  });
  return inside;
}

Surface boundary_surface(const TetMesh& mesh) { return {mesh.vertices, boundary_faces(mesh.tets)}; }

namespace {

/// 1D squared distance transform of f (0 inside the background, +inf elsewhere) along a line
/// of n samples with spacing 1, in place (Felzenszwalb & Huttenlocher 2012, Alg. 1).
void dt_1d(float* f, std::int64_t n, std::int64_t stride, std::vector<double>& g, std::vector<double>& d,
           std::vector<std::int64_t>& v, std::vector<double>& z) {
  constexpr double inf = std::numeric_limits<double>::infinity();
  for (std::int64_t i = 0; i < n; ++i) g[static_cast<std::size_t>(i)] = f[i * stride];
  std::int64_t k = -1;
  for (std::int64_t q = 0; q < n; ++q) {
    const double fq = g[static_cast<std::size_t>(q)];
    if (fq == inf) continue;
    while (k >= 0) {
      const std::int64_t p = v[static_cast<std::size_t>(k)];
      const double s = ((fq + double(q) * q) - (g[static_cast<std::size_t>(p)] + double(p) * p)) / (2.0 * (q - p));
      if (s <= z[static_cast<std::size_t>(k)]) --k;
      else break;
    }
    ++k;
    v[static_cast<std::size_t>(k)] = q;
    z[static_cast<std::size_t>(k)] = k == 0 ? -inf : ((fq + double(q) * q) - (g[static_cast<std::size_t>(v[static_cast<std::size_t>(k - 1)])] +
                                                                             double(v[static_cast<std::size_t>(k - 1)]) * v[static_cast<std::size_t>(k - 1)])) /
                                                        (2.0 * (q - v[static_cast<std::size_t>(k - 1)]));
  }
  if (k < 0) {
    for (std::int64_t i = 0; i < n; ++i) d[static_cast<std::size_t>(i)] = inf;
  } else {
    std::int64_t j = 0;
    for (std::int64_t q = 0; q < n; ++q) {
      while (j < k && z[static_cast<std::size_t>(j + 1)] < double(q)) ++j;
      const double dq = double(q - v[static_cast<std::size_t>(j)]);
      d[static_cast<std::size_t>(q)] = dq * dq + g[static_cast<std::size_t>(v[static_cast<std::size_t>(j)])];
    }
  }
  for (std::int64_t i = 0; i < n; ++i) f[i * stride] = static_cast<float>(d[static_cast<std::size_t>(i)]);
}

}  // namespace

std::vector<float> distance_map(const std::vector<std::uint8_t>& mask, const Grid& grid, int threads) {
  const std::int64_t nx = grid.n[0] + 2, ny = grid.n[1] + 2, nz = grid.n[2] + 2;  // a background border
  constexpr float inf = std::numeric_limits<float>::infinity();
  std::vector<float> f = zeroed_vector<float>(static_cast<std::size_t>(nx * ny * nz));
  for (std::int64_t iz = 0; iz < grid.n[2]; ++iz)
    for (std::int64_t iy = 0; iy < grid.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < grid.n[0]; ++ix)
        if (mask[static_cast<std::size_t>(grid.index(ix, iy, iz))])
          f[static_cast<std::size_t>(((iz + 1) * ny + iy + 1) * nx + ix + 1)] = inf;
  auto pass = [&](std::int64_t lines, std::int64_t n, std::int64_t stride, auto start_of) {
    parallel_for((lines + 63) / 64, threads, [&](std::int64_t block) {
      std::vector<double> g(static_cast<std::size_t>(n)), d(static_cast<std::size_t>(n)), z(static_cast<std::size_t>(n) + 1);
      std::vector<std::int64_t> v(static_cast<std::size_t>(n));
      for (std::int64_t l = block * 64; l < std::min(lines, (block + 1) * 64); ++l) dt_1d(&f[static_cast<std::size_t>(start_of(l))], n, stride, g, d, v, z);
    });
  };
  pass(ny * nz, nx, 1, [&](std::int64_t l) { return l * nx; });
  pass(nx * nz, ny, nx, [&](std::int64_t l) { return (l / nx) * nx * ny + (l % nx); });
  pass(nx * ny, nz, nx * ny, [&](std::int64_t l) { return l; });
  std::vector<float> out = zeroed_vector<float>(static_cast<std::size_t>(grid.size()));
  for (std::int64_t iz = 0; iz < grid.n[2]; ++iz)
    for (std::int64_t iy = 0; iy < grid.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < grid.n[0]; ++ix)
        out[static_cast<std::size_t>(grid.index(ix, iy, iz))] =
            static_cast<float>(std::sqrt(static_cast<double>(f[static_cast<std::size_t>(((iz + 1) * ny + iy + 1) * nx + ix + 1)])) * grid.voxel_um);
  return out;
}

}  // namespace filogen::texture
