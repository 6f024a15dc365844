// SPDX-License-Identifier: GPL-3.0-or-later
// Body texture (paper II-C1): Eq. 12 image, ⌈Ĩ/Q⌉ particles, exact advection with the mesh,
// inverted tetrahedra, and frame-to-frame coherence.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "common/error.h"
#include "tests/support/expect.h"
#include "texture_module/body.h"
#include "texture_module/frame.h"
#include "texture_module/perlin.h"
#include "texture_module/synthetic.h"
#include "texture_module/texture.h"

using namespace filogen;
using namespace filogen::texture;

namespace {

Params test_params(std::int64_t seed = 11) {
  Params p;
  p.run.seed = seed;
  p.texture.voxel_size_um = 0.15;
  p.texture.margin_um = 0.5;
  p.texture.reach_xy_um = 0.5;
  p.texture.reach_z_um = 0.5;
  p.texture.boundary_width_um = 0.15;
  p.texture.transition_width_um = 0.1;
  return p;
}

const TetMesh& ellipsoid() {
  static const TetMesh m = ellipsoid_mesh(4.0, 3.0, 2.0, 10, {1.0, 2.0, 0.5});
  return m;
}

/// Normalized cross-correlation of two images over the voxels where `where` is set.
double ncc(const std::vector<std::uint32_t>& a, const std::vector<std::uint32_t>& b, const std::vector<std::uint8_t>& where) {
  double ma = 0, mb = 0, n = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (where[i]) ma += a[i], mb += b[i], ++n;
  ma /= n, mb /= n;
  double sab = 0, saa = 0, sbb = 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (where[i]) {
      const double da = a[i] - ma, db = b[i] - mb;
      sab += da * db, saa += da * da, sbb += db * db;
    }
  return sab / std::sqrt(saa * sbb);
}

/// The image seen at the microscope's resolution: a separable Gaussian blur (σ in voxels, 3σ support).
std::vector<std::uint32_t> blurred(const std::vector<std::uint32_t>& in, const Grid& g, double sigma) {
  const int r = static_cast<int>(std::ceil(3 * sigma));
  std::vector<double> w(static_cast<std::size_t>(2 * r + 1));
  for (int i = -r; i <= r; ++i) w[static_cast<std::size_t>(i + r)] = std::exp(-0.5 * i * i / (sigma * sigma));
  std::vector<double> a(in.begin(), in.end()), b(a.size());
  const std::int64_t stride[3] = {1, g.n[0], g.n[0] * g.n[1]};
  for (int axis = 0; axis < 3; ++axis) {
    for (std::int64_t iz = 0; iz < g.n[2]; ++iz)
      for (std::int64_t iy = 0; iy < g.n[1]; ++iy)
        for (std::int64_t ix = 0; ix < g.n[0]; ++ix) {
          const std::int64_t c[3] = {ix, iy, iz};
          double s = 0;
          for (int k = -r; k <= r; ++k) {
            const std::int64_t q = c[axis] + k;
            if (q < 0 || q >= g.n[static_cast<std::size_t>(axis)]) continue;
            s += w[static_cast<std::size_t>(k + r)] * a[static_cast<std::size_t>(g.index(ix, iy, iz) + k * stride[axis])];
          }
          b[static_cast<std::size_t>(g.index(ix, iy, iz))] = s;
        }
    std::swap(a, b);
  }
  std::vector<std::uint32_t> out(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) out[i] = static_cast<std::uint32_t>(std::lround(1000.0 * a[i]));
  return out;
}

TetMesh transformed(const TetMesh& m, const std::function<Vec3(Vec3)>& f) {
  TetMesh out = m;
  for (auto& v : out.vertices) v = f(v);
  return out;
}

}  // namespace

TEST(Perlin, ValuesInUnitRangeDeterministicAndShiftedPerStream) {
  Rng a(1, "texture-perlin", 0, 0), b(1, "texture-perlin", 0, 0), c(2, "texture-perlin", 0, 0);
  const PerlinNoise na({1.0, 0.3, 1.0, 6.0}, a), nb({1.0, 0.3, 1.0, 6.0}, b), nc({1.0, 0.3, 1.0, 6.0}, c);
  double sum = 0, sum2 = 0, diff = 0;
  const int n = 4000;
  Rng pts(5, "test", 0, 0);
  for (int i = 0; i < n; ++i) {
    const Vec3 x{pts.uniform(-10, 10), pts.uniform(-10, 10), pts.uniform(-3, 3)};
    const double v = na(x);
    ASSERT_GE(v, 0.0);
    ASSERT_LE(v, 1.0);
    EXPECT_EQ(v, nb(x));
    diff += std::abs(v - nc(x));
    sum += v, sum2 += v * v;
  }
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  EXPECT_NEAR(mean, 0.5, 0.05);  // gradient noise has zero mean
  EXPECT_GT(sd, 0.05);           // and a visible contrast at Fl = 1
  EXPECT_GT(diff / n, 0.05);     // another seed, another texture (the random shift S[·])
  // Flicker 0 is flat grey; coarseness magnifies: ρ_C(C·x) is the same field as ρ_1(x).
  Rng d(1, "texture-perlin", 0, 0), e(1, "texture-perlin", 0, 0);
  const PerlinNoise flat({1.0, 0.3, 0.0, 6.0}, d), coarse({2.5, 0.3, 1.0, 6.0}, e);
  EXPECT_EQ(flat({1.3, 2.7, 0.2}), 0.5);
  EXPECT_NEAR(coarse({2.5 * 1.3, 2.5 * 2.7, 2.5 * 0.2}), na({1.3, 2.7, 0.2}), 1e-12);
}

TEST(BodyTexture, ParticleCountIsTheSumOfCeilingsAndEveryParticleIsInItsTetrahedron) {
  const Params p = test_params();
  const TextureFrame f = initialize_texture(ellipsoid(), {}, p, 2);
  const BodyRaster raster = rasterize_tetrahedra(ellipsoid(), f.grid, 2);
  const auto image = body_texture_image(raster, p.texture, 1.0, static_cast<std::uint64_t>(p.run.seed), 1);
  std::int64_t expected = 0;
  for (float v : image) expected += static_cast<std::int64_t>(std::ceil(v / p.texture.quantization));
  EXPECT_EQ(static_cast<std::int64_t>(f.body.size()), expected);
  EXPECT_EQ(f.seeding.particles, expected);
  EXPECT_GT(expected, raster.inside);  // the cortex carries several per voxel
  // Every particle has a tetrahedron and λ ∈ [0, 1] (its position Σλv is then inside it).
  EXPECT_NO_THROW(check_body_particles(f.body, ellipsoid(), "test"));
  for (std::size_t i = 0; i < f.body.size(); ++i)
    for (std::size_t k = 0; k < 4; ++k) {
      ASSERT_GE(f.body.barycentric[4 * i + k], 0.0f);
      ASSERT_LE(f.body.barycentric[4 * i + k], 1.0f);
    }
  // The phantom holds every particle: Σ counts = n.
  std::int64_t total = 0;
  for (auto c : f.phantom.to_dense()) total += c;
  EXPECT_EQ(total, expected);
  EXPECT_EQ(f.stats.clipped_particles, 0);
  // Cortex brighter than the inside (Eq. 12 with boundary_intensity > inner_intensity).
  std::vector<std::uint8_t> mask(raster.tet.size());
  for (std::size_t i = 0; i < mask.size(); ++i) mask[i] = raster.tet[i] >= 0;
  const auto edm = distance_map(mask, raster.box, 1);
  double outer = 0, inner = 0, n_outer = 0, n_inner = 0;
  for (std::size_t i = 0; i < mask.size(); ++i) {
    if (!mask[i]) continue;
    if (edm[i] < 1.01 * f.grid.voxel_um) outer += image[i], ++n_outer;
    else if (edm[i] > 3 * f.grid.voxel_um) inner += image[i], ++n_inner;
  }
  EXPECT_GT(outer / n_outer, 1.5 * inner / n_inner);
}

TEST(BodyTexture, ThreadCountDoesNotChangeTheParticles) {
  const Params p = test_params();
  TextureFrame a = initialize_texture(ellipsoid(), {}, p, 1), b = initialize_texture(ellipsoid(), {}, p, 2);
  EXPECT_TRUE(std::ranges::equal(a.body.tet, b.body.tet));
  EXPECT_TRUE(std::ranges::equal(a.body.barycentric, b.body.barycentric));
  EXPECT_EQ(a.phantom, b.phantom);
  EXPECT_EQ(a.labels, b.labels);
  // And a later step.
  const TetMesh moved = transformed(ellipsoid(), [](Vec3 v) { return v + Vec3{0.3 + 0.02 * std::sin(v.y), 0.1, 0.0}; });
  const TextureFrame a1 = advance_texture(std::move(a), moved, {}, p, 1), b1 = advance_texture(std::move(b), moved, {}, p, 2);
  EXPECT_EQ(a1.phantom, b1.phantom);
  EXPECT_EQ(a1.labels, b1.labels);
}

// p' = A p + b for every vertex moves every particle to A p + b: barycentric interpolation is
// exact for affine maps (float32 storage: ~1e-6 µm at these coordinates).
TEST(Advection, ParticlesMoveExactlyWithAnAffineMotionOfTheMesh) {
  constexpr double kTolerance = 2e-5;  // µm
  const Params p = test_params();
  TextureFrame f = initialize_texture(ellipsoid(), {}, p, 2);
  auto affine = [](Vec3 v) {
    return Vec3{1.05 * v.x + 0.1 * v.y - 0.02 * v.z + 0.7, -0.08 * v.x + 0.97 * v.y + 0.03 * v.z - 0.4,
                0.01 * v.x + 0.02 * v.y + 1.02 * v.z + 0.25};
  };
  const std::vector<float> before = particle_positions(f.body, ellipsoid(), 2);
  const TetMesh moved = transformed(ellipsoid(), affine);
  TextureFrame g = advance_texture(std::move(f), moved, {}, p, 2);
  ASSERT_EQ(g.body.size() * 3, before.size());
  const std::vector<float> after = particle_positions(g.body, moved, 2);
  double worst = 0;
  for (std::size_t i = 0; i < g.body.size(); ++i) {
    const Vec3 e = affine({before[3 * i], before[3 * i + 1], before[3 * i + 2]});
    worst = std::max(worst, norm(e - Vec3{after[3 * i], after[3 * i + 1], after[3 * i + 2]}));
  }
  EXPECT_LT(worst, kTolerance);
  EXPECT_EQ(g.advection.inverted_tetrahedra, 0);
  EXPECT_EQ(g.stats.clipped_particles, 0);  // the field of view followed the translation
}

// Carriers read from a file are checked as the phantom bins them: the first bad one (a NaN, an
// index past the mesh) is reported, not binned, and named by throw_invalid_carrier.
TEST(Advection, TheFirstInvalidCarrierIsReportedByThePhantomAndNotBinned) {
  const Params p = test_params();
  TextureFrame f = initialize_texture(ellipsoid(), {}, p, 2);
  std::vector<std::int32_t> tet(f.body.tet.begin(), f.body.tet.end());
  std::vector<float> barycentric(f.body.barycentric.begin(), f.body.barycentric.end());
  const std::size_t nan_at = tet.size() / 3, past_at = 2 * tet.size() / 3;
  barycentric[4 * nan_at + 2] = std::numeric_limits<float>::quiet_NaN();
  tet[past_at] = static_cast<std::int32_t>(ellipsoid().tets.size());
  f.body = BodyParticles::owning(tet, barycentric);
  const TextureFrame g = advance_texture(std::move(f), ellipsoid(), {}, p, 2);
  EXPECT_EQ(g.stats.invalid_carrier, static_cast<std::int64_t>(nan_at));
  std::uint64_t binned = 0;
  for (std::uint32_t c : g.phantom.to_dense()) binned += c;
  EXPECT_EQ(binned, tet.size() - 2);
  try {
    throw_invalid_carrier(g.body, nan_at, ellipsoid(), "--texture t.h5");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "--texture t.h5: /particles/body/barycentric[" + std::to_string(nan_at) + "][2] = nan");
  }
}

// The phantom counts in 16 bits while they fit; a voxel of 65 536 particles or more makes the
// counts 32-bit, with the same values (here 70 000 particles at one point of a tetrahedron).
TEST(Phantom, CountsAre16BitUntilAVoxelOverflowsThen32Bit) {
  TetMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.tets = {{0, 1, 2, 3}};
  Grid g;
  g.voxel_um = 0.5;
  g.origin_um = {0.0, 0.0, 0.0};
  g.n = {3, 3, 3};
  const LabelImage labels(image_layout(g).shape, std::vector<std::uint8_t>(static_cast<std::size_t>(image_layout(g).chunk_count()), 1));
  for (const std::size_t particles : {std::size_t{65535}, std::size_t{70000}}) {
    const BodyParticles body = BodyParticles::owning(std::vector<std::int32_t>(particles, 0),
                                                     [&] {
                                                       std::vector<float> l;
                                                       for (std::size_t i = 0; i < particles; ++i) l.insert(l.end(), {0.7f, 0.1f, 0.1f, 0.1f});
                                                       return l;
                                                     }());
    FrameStats stats;
    const PhantomImage phantom = phantom_counts(body, m, {}, g, labels, stats, 2);
    EXPECT_EQ(phantom.narrow() != nullptr, particles < 65536) << particles;
    EXPECT_EQ(phantom.value(0, 0, 0), particles);  // (0.1, 0.1, 0.1) µm is in voxel 0 (centre at the origin)
    EXPECT_EQ(stats.body_particles_outside_mask, static_cast<std::int64_t>(particles));  // no voxel is labelled body
  }
}

// The phantom is counted without atomics, each thread in its own z-slab, the particles that
// crossed into another slab deferred: the counts do not depend on the thread count or on the
// particles' order (z-major as seeded, reversed, or interleaved so that nearly all are deferred).
TEST(Phantom, CountsDoNotDependOnTheThreadCountOrTheParticleOrder) {
  const Params p = test_params();
  const TextureFrame f = initialize_texture(ellipsoid(), {}, p, 1);
  const std::vector<std::uint32_t> expected = f.phantom.to_dense();
  const std::size_t n = f.body.size();
  auto reordered = [&](auto index_of) {
    std::vector<std::int32_t> tet(n);
    std::vector<float> barycentric(4 * n);
    for (std::size_t i = 0; i < n; ++i) {
      const std::size_t from = index_of(i);
      tet[i] = f.body.tet[from];
      for (std::size_t k = 0; k < 4; ++k) barycentric[4 * i + k] = f.body.barycentric[4 * from + k];
    }
    return BodyParticles::owning(tet, barycentric);
  };
  const std::vector<BodyParticles> orders = {
      reordered([](std::size_t i) { return i; }), reordered([&](std::size_t i) { return n - 1 - i; }),
      reordered([&](std::size_t i) { return i % 2 == 0 ? i / 2 : n - 1 - i / 2; })};
  for (std::size_t o = 0; o < orders.size(); ++o)
    for (const int threads : {1, 2, 3, 7}) {
      FrameStats stats;
      const PhantomImage phantom = phantom_counts(orders[o], ellipsoid(), {}, f.grid, f.labels, stats, threads);
      EXPECT_TRUE(phantom.to_dense() == expected) << "order " << o << ", " << threads << " threads";
      EXPECT_EQ(stats.body_particles_outside_mask, f.stats.body_particles_outside_mask);
    }
}

// The documented rule: a particle keeps its tetrahedron and barycentric coordinates; when the
// tetrahedron inverts it follows the same convex combination of the inverted vertices, and it is
// counted; when the mesh untangles it is back where it belongs.
TEST(Advection, AParticleOfAnInvertedTetrahedronKeepsItsBarycentricCoordinates) {
  TetMesh m;
  m.vertices = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.tets = {{0, 1, 2, 3}};
  const BodyParticles particles = BodyParticles::owning({0}, {0.1f, 0.2f, 0.3f, 0.4f});
  ASSERT_NO_THROW(check_body_particles(particles, m, "test"));
  TetMesh inverted = m;
  inverted.vertices[3] = {0.1, 0.1, -1.0};  // vertex 3 pushed through the opposite face
  ASSERT_LT(inverted.signed_volume(0), 0.0);
  AdvectionStats stats = advection_stats(particles, inverted, 1);
  EXPECT_EQ(stats.inverted_tetrahedra, 1);
  EXPECT_EQ(stats.particles_in_inverted, 1);
  const Vec3 expected = inverted.point(0, {0.1, 0.2, 0.3, 0.4});
  EXPECT_NEAR(particle_position(particles, 0, inverted)[2], expected.z, 1e-6);
  EXPECT_LT(particle_position(particles, 0, inverted)[2], 0.0f);  // it left the original body, as its tetrahedron did
  EXPECT_EQ(particles.tet[0], 0);
  stats = advection_stats(particles, m, 1);  // untangled: back in place
  EXPECT_EQ(stats.inverted_tetrahedra, 0);
  const std::array<float, 3> back = particle_position(particles, 0, m);
  EXPECT_NEAR(back[0], 0.2f, 1e-6);
  EXPECT_NEAR(back[1], 0.3f, 1e-6);
  EXPECT_NEAR(back[2], 0.4f, 1e-6);
}

TEST(Advection, ParticlesOutsideEveryTetrahedronOrOffItAreClearErrors) {
  const TetMesh& m = ellipsoid();
  BodyParticles bad = BodyParticles::owning({static_cast<std::int32_t>(m.tets.size())}, {0.25f, 0.25f, 0.25f, 0.25f});
  try {
    check_body_particles(bad, m, "--texture t.h5");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "--texture t.h5: /particles/body/tetrahedron[0]");
    EXPECT_CONTAINS(e.what(), "outside every tetrahedron");
  }
  bad = BodyParticles::owning({0}, {1.5f, -0.5f, 0.0f, 0.0f});
  try {
    check_body_particles(bad, m, "t");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "/particles/body/barycentric[0][0] = 1.5");
  }
  bad = BodyParticles::owning({0}, {0.25f, 0.25f, 0.25f, 0.2f});
  try {
    check_body_particles(bad, m, "t");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "/particles/body/barycentric[0] sums to 0.95");
  }
}

// Coherence: a smooth deformation with at most 0.05 µm (a third of a voxel) of displacement, seen
// at the microscope's resolution (Gaussian σ = 1 voxel = 0.15 µm, between the lateral and axial
// PSF widths), over the body's interior (deeper than 0.45 µm, where only the Perlin texture
// varies — the bright cortex would correlate any two textures on the same body). A texture
// redrawn with another seed on the same body and grid is the no-coherence baseline: it scores
// 0.05 there, and the advected texture 0.96 (measured; the loss is particles crossing voxel
// faces). Threshold 0.8 sits well between the two; raw voxel counts are not used because with
// 1–2 particles per inner voxel their NCC is dominated by which voxel a jittered particle lands
// in (measured raw NCC ≈ 0.47 coherent vs 0.31 redrawn, over all body voxels).
TEST(Coherence, BodyTextureStaysCorrelatedUnderASmallDeformation) {
  constexpr double kCoherent = 0.8, kRedrawn = 0.3;
  const Params p = test_params();
  TextureFrame f0 = initialize_texture(ellipsoid(), {}, p, 2);
  const auto phantom0 = f0.phantom;
  const Grid grid0 = f0.grid;
  const BodyRaster raster = rasterize_tetrahedra(ellipsoid(), grid0, 2);
  std::vector<std::uint8_t> mask(static_cast<std::size_t>(grid0.size()));
  for (std::size_t i = 0; i < mask.size(); ++i) mask[i] = raster.tet_of(static_cast<std::int64_t>(i), grid0) >= 0;
  const auto edm = distance_map(mask, grid0, 2);
  std::vector<std::uint8_t> interior(mask.size());
  for (std::size_t i = 0; i < mask.size(); ++i) interior[i] = edm[i] > 0.45;
  const TetMesh deformed = transformed(ellipsoid(), [](Vec3 v) {
    return v + 0.05 * Vec3{std::sin(0.5 * v.y), std::cos(0.4 * v.x), 0.5 * std::sin(0.3 * (v.x + v.y))};
  });
  TextureFrame f1 = advance_texture(std::move(f0), deformed, {}, p, 2);
  ASSERT_EQ(f1.grid.n, grid0.n);
  ASSERT_LT(norm(f1.grid.origin_um - grid0.origin_um), 1e-9);
  const TextureFrame other = initialize_texture(ellipsoid(), {}, test_params(99), 2);
  ASSERT_EQ(other.grid.n, grid0.n);
  const auto b0 = blurred(phantom0.to_dense(), grid0, 1.0);
  const double coherent = ncc(b0, blurred(f1.phantom.to_dense(), grid0, 1.0), interior);
  const double redrawn = ncc(b0, blurred(other.phantom.to_dense(), grid0, 1.0), interior);
  std::printf("interior NCC at sigma = 1 voxel: advected %.3f, redrawn %.3f\n", coherent, redrawn);
  EXPECT_GT(coherent, kCoherent);
  EXPECT_LT(std::abs(redrawn), kRedrawn);
}
