// SPDX-License-Identifier: GPL-3.0-or-later
// Rasterization of the body mesh (M_b) and of branch surfaces (M_φ), point location, and the
// Euclidean distance map, against analytic volumes and brute force.
#include <gtest/gtest.h>

#include <cmath>

#include "common/error.h"
#include "common/h5.h"
#include "common/rng.h"
#include "tests/support/expect.h"
#include "tests/support/temp_dir.h"
#include "texture_module/filopodia.h"
#include "texture_module/rasterize.h"
#include "texture_module/synthetic.h"

using namespace filogen;
using namespace filogen::texture;

namespace {

/// A grid of voxel `h` holding [lo, hi] (x, y, z), its origin shifted off the mesh lattice.
Grid box_grid(Vec3 lo, Vec3 hi, double h) {
  Grid g;
  g.voxel_um = h;
  for (int a = 0; a < 3; ++a) {
    g.origin_um[a] = lo[a] + 0.37 * h;
    g.n[static_cast<std::size_t>(a)] = static_cast<std::int64_t>(std::ceil((hi[a] - lo[a]) / h)) + 1;
  }
  return g;
}

}  // namespace

// The ellipsoid's voxel count times the voxel volume against the mesh volume: the error of a
// centre-sampled rasterization is O(surface · h) with cancelling signs, well below 1 % here.
TEST(RasterizeTetrahedra, EllipsoidVolumeWithinOnePercentAtFineVoxel) {
  constexpr double kTolerance = 0.01;
  const TetMesh mesh = ellipsoid_mesh(3.0, 2.0, 1.5, 14, {0.3, -0.2, 0.1});
  const Grid g = box_grid({-3.0, -2.5, -1.6}, {3.5, 2.0, 1.8}, 0.04);
  const BodyRaster r = rasterize_tetrahedra(mesh, g, 2);
  const double raster_volume = static_cast<double>(r.inside) * std::pow(g.voxel_um, 3);
  EXPECT_NEAR(raster_volume / mesh.volume(), 1.0, kTolerance);
  std::printf("rasterized / mesh volume = %.5f at h = %.2f µm; mesh / analytic = %.4f\n", raster_volume / mesh.volume(),
              g.voxel_um, mesh.volume() / (4.0 / 3.0 * M_PI * 3.0 * 2.0 * 1.5));
  EXPECT_EQ(r.clipped, 0);
  // The polyhedral mesh itself is close to the analytic ellipsoid (inscribed, from below).
  const double analytic = 4.0 / 3.0 * M_PI * 3.0 * 2.0 * 1.5;
  EXPECT_LT(mesh.volume(), analytic);
  EXPECT_GT(mesh.volume(), 0.97 * analytic);
}

TEST(RasterizeTetrahedra, EachInsideVoxelCentreIsInItsTetrahedronAndResultIsThreadIndependent) {
  const TetMesh mesh = ellipsoid_mesh(2.0, 1.5, 1.0, 6);
  const Grid g = box_grid({-2.1, -1.6, -1.1}, {2.1, 1.6, 1.1}, 0.1);
  const BodyRaster one = rasterize_tetrahedra(mesh, g, 1), two = rasterize_tetrahedra(mesh, g, 2);
  EXPECT_EQ(one.tet, two.tet);
  std::int64_t checked = 0;
  for (std::int64_t iz = 0; iz < g.n[2]; ++iz)
    for (std::int64_t iy = 0; iy < g.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < g.n[0]; ++ix) {
        const std::int32_t t = one.tet_of(g.index(ix, iy, iz), g);
        std::array<double, 4> l;
        const std::int32_t brute = locate_brute_force(mesh, g.centre(ix, iy, iz), l);
        EXPECT_EQ(t, brute) << ix << " " << iy << " " << iz;  // lowest index containing the centre
        ++checked;
      }
  EXPECT_GT(checked, 1000);
}

// The later steps' M_b, by rays through the boundary surface, against the definition (voxel
// centres inside a tetrahedron) on a rough, deformed ellipsoid whose vertices are off the grid's
// lattice, so no centre lies on a face and the two must agree voxel for voxel.
TEST(RasterizeSurface, BodyBoundaryGivesTheVoxelsOfTheTetrahedra) {
  TetMesh mesh = ellipsoid_mesh(3.0, 2.0, 1.5, 10, {0.3, -0.2, 0.1}, [](Vec3 d) {
    return 1.0 + 0.1 * std::sin(3.0 * std::atan2(d.y, d.x)) * (1.0 - d.z * d.z);
  });
  for (Vec3& v : mesh.vertices) v = v + 0.15 * Vec3{std::sin(0.7 * v.y), std::cos(0.5 * v.x), std::sin(0.4 * v.x * v.y)};
  const Grid g = box_grid({-3.6, -2.8, -1.9}, {3.8, 2.5, 2.1}, 0.07);
  const BodyRaster tets = rasterize_tetrahedra(mesh, g, 2);
  const Surface surface = boundary_surface(mesh);
  const std::vector<std::int64_t> rays = rasterize_surface(surface, g);
  std::vector<std::int64_t> expected;
  for (std::int64_t v = 0; v < g.size(); ++v)
    if (tets.tet_of(v, g) >= 0) expected.push_back(v);
  EXPECT_EQ(rays, expected);
  EXPECT_GT(expected.size(), 10000u);
  // Closed and outward: the divergence theorem gives the mesh volume from the triangles.
  double enclosed = 0.0;
  for (const auto& t : surface.triangles)
    enclosed += dot(surface.vertices[static_cast<std::size_t>(t[0])],
                    cross(surface.vertices[static_cast<std::size_t>(t[1])], surface.vertices[static_cast<std::size_t>(t[2])])) / 6.0;
  EXPECT_NEAR(enclosed / mesh.volume(), 1.0, 1e-12);
  // The image form writes the same voxels.
  std::vector<std::uint8_t> all(static_cast<std::size_t>(ChunkLayout({g.n[2], g.n[1], g.n[0]}).chunk_count()), 1);
  ChunkedImage<std::uint16_t> image({g.n[2], g.n[1], g.n[0]}, all);
  EXPECT_EQ(rasterize_surface(surface, g, image, 50), static_cast<std::int64_t>(expected.size()));
  const std::vector<std::uint16_t> dense = image.to_dense();
  std::vector<std::int64_t> written;
  for (std::size_t v = 0; v < dense.size(); ++v)
    if (dense[v] == 50) written.push_back(static_cast<std::int64_t>(v));
  EXPECT_EQ(written, expected);
}

TEST(Locate, WalkFindsTheTetrahedronAndAPointOutsideEveryTetrahedronGivesMinusOne) {
  const TetMesh mesh = ellipsoid_mesh(2.0, 1.5, 1.0, 5);
  const auto nb = face_neighbours(mesh);
  Rng rng(1, "test", 0, 0);
  for (int i = 0; i < 200; ++i) {
    const Vec3 p{rng.uniform(-2.0, 2.0), rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.0)};
    if (p.x * p.x / 4.0 + p.y * p.y / 2.25 + p.z * p.z > 0.8) continue;  // inside the inscribed polyhedron
    std::array<double, 4> l, lb;
    const std::int32_t brute = locate_brute_force(mesh, p, lb);
    ASSERT_GE(brute, 0);
    const std::int32_t walked = locate(mesh, nb, 0, p, l, 1000);
    ASSERT_GE(walked, 0);
    const Vec3 back = mesh.point(static_cast<std::size_t>(walked), l);
    EXPECT_NEAR(norm(back - p), 0.0, 1e-12);
  }
  std::array<double, 4> l;
  EXPECT_EQ(locate_brute_force(mesh, {5.0, 0.0, 0.0}, l), -1);
  EXPECT_EQ(locate(mesh, nb, 0, {5.0, 0.0, 0.0}, l, 1000), -1);
}

TEST(ReadBodyMesh, AnEmptyMeshIsAClearError) {
  filogen::testing::TempDir dir("filogen-texture");
  h5::Provenance p;
  p.module = "test";
  write_rest_deformation(dir / "deformation.h5", p, TetMesh{}, Vec3{}, {});
  const h5::Reader r(dir / "deformation.h5", FileKind::deformation);
  try {
    read_body_mesh(r, "--deformation x.h5");
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "--deformation x.h5");
    EXPECT_CONTAINS(e.what(), "body mesh is empty");
  }
  EXPECT_TRUE(read_branches(r, "x").empty());
}

TEST(DistanceMap, EqualsBruteForceEuclideanDistanceToTheNearestOutsideCentre) {
  Grid g;
  g.voxel_um = 0.2;
  g.n = {13, 9, 7};
  std::vector<std::uint8_t> mask(static_cast<std::size_t>(g.size()));
  Rng rng(3, "test", 0, 0);
  for (auto& m : mask) m = rng.uniform() < 0.8;
  const auto d = distance_map(mask, g, 2);
  for (std::int64_t iz = 0; iz < g.n[2]; ++iz)
    for (std::int64_t iy = 0; iy < g.n[1]; ++iy)
      for (std::int64_t ix = 0; ix < g.n[0]; ++ix) {
        const auto i = static_cast<std::size_t>(g.index(ix, iy, iz));
        double best = 1e30;
        // The grid's outside counts as background: the nearest border position.
        for (std::int64_t z = -1; z <= g.n[2]; ++z)
          for (std::int64_t y = -1; y <= g.n[1]; ++y)
            for (std::int64_t x = -1; x <= g.n[0]; ++x) {
              const bool in_grid = x >= 0 && y >= 0 && z >= 0 && x < g.n[0] && y < g.n[1] && z < g.n[2];
              if (in_grid && mask[static_cast<std::size_t>(g.index(x, y, z))]) continue;
              best = std::min(best, std::sqrt(double((x - ix) * (x - ix) + (y - iy) * (y - iy) + (z - iz) * (z - iz))));
            }
        const double expected = mask[i] ? best * g.voxel_um : 0.0;
        ASSERT_NEAR(d[i], expected, 1e-5) << ix << " " << iy << " " << iz;
      }
}

// A straight tilted branch of constant radius: its decagonal prism of volume
// ½·10·r²·sin 36° · L against the voxel count, at a fine voxel.
TEST(RasterizeSurface, StraightBranchVolumeMatchesTheDecagonalPrism) {
  constexpr double kTolerance = 0.02;
  const double r = 0.4, L = 3.0;
  const Branch b = straight_branch(1, 0, {0.1, 0.2, 0.3}, {1.0, 0.6, 0.3}, L, r, r);
  const Surface s = branch_surface(b, 0.1);
  const Grid g = box_grid({-0.6, -0.6, -0.6}, {3.4, 2.6, 1.6}, 0.03);
  const auto voxels = rasterize_surface(s, g);
  const double volume = static_cast<double>(voxels.size()) * std::pow(g.voxel_um, 3);
  const double prism = 0.5 * 10.0 * r * r * std::sin(2.0 * M_PI / 10.0) * L;
  EXPECT_NEAR(volume / prism, 1.0, kTolerance);
  std::printf("rasterized / decagonal prism volume = %.4f at h = %.2f µm\n", volume / prism, g.voxel_um);
  // Every voxel is within r of the axis and between the caps.
  const Vec3 d = normalized({1.0, 0.6, 0.3});
  for (std::int64_t v : voxels) {
    const std::int64_t ix = v % g.n[0], iy = (v / g.n[0]) % g.n[1], iz = v / (g.n[0] * g.n[1]);
    const Vec3 q = g.centre(ix, iy, iz) - Vec3{0.1, 0.2, 0.3};
    const double along = dot(q, d);
    EXPECT_GE(along, -1e-9);
    EXPECT_LE(along, L + 1e-9);
    EXPECT_LE(norm(q - along * d), r + 1e-9);
  }
}

// An axis-aligned branch whose vertices fall exactly on voxel-centre rays: the top-left rule
// counts shared edges once, so the surface stays watertight for the rays (no streaks).
TEST(RasterizeSurface, RaysThroughVerticesAndEdgesAreCountedOnce) {
  const Branch b = straight_branch(1, 0, {0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}, 2.0, 0.5, 0.5, 0.5);
  const Surface s = branch_surface(b, 0.5);
  Grid g;
  g.voxel_um = 0.25;
  g.origin_um = {-1.0, -1.0, -1.0};
  g.n = {17, 9, 9};
  const auto voxels = rasterize_surface(s, g);
  // Inside voxels form, in every row, one run between the caps: no voxel beyond the caps.
  for (std::int64_t v : voxels) {
    const double x = g.centre(v % g.n[0], 0, 0).x;
    EXPECT_GE(x, -1e-12);
    EXPECT_LE(x, 2.0 + 1e-12);
  }
  // The centre row (through the axis) is inside from x = 0 to 2 inclusive-or-exclusive, at least 7 voxels.
  std::int64_t centre_row = 0;
  for (std::int64_t v : voxels)
    if ((v / g.n[0]) == 4 * g.n[1] + 4) ++centre_row;
  EXPECT_GE(centre_row, 7);
  EXPECT_LE(centre_row, 9);
}

// The synthetic meshes of the tests and the benchmark: every tetrahedron positively oriented,
// conforming (interior faces shared by exactly two), and the volume the sum of the parts.
TEST(SyntheticMesh, EllipsoidIsPositivelyOrientedAndConforming) {
  for (const auto& radial : {std::function<double(Vec3)>(nullptr), std::function<double(Vec3)>([](Vec3 d) {
         return 1.0 + 0.08 * (0.6 * std::sin(3.0 * std::atan2(d.y, d.x)) * (1.0 - d.z * d.z) + 0.4 * d.x * d.y);
       })}) {
    const TetMesh m = ellipsoid_mesh(13.6, 10.5, 3.4, 14, {}, radial);
    double vmin = 1e30, vsum = 0;
    for (std::size_t t = 0; t < m.tets.size(); ++t) {
      const double v = m.signed_volume(t);
      vmin = std::min(vmin, v);
      vsum += v;
    }
    EXPECT_GT(vmin, 0.0);
    std::printf("smallest / mean tetrahedron volume = %.3g\n", vmin / (vsum / m.tets.size()));
    const auto nb = face_neighbours(m);
    std::int64_t boundary = 0;
    for (const auto& n : nb)
      for (auto x : n) boundary += x < 0;
    EXPECT_EQ(boundary, 6 * 2 * 14 * 14);  // two triangles per boundary cube face
  }
}
