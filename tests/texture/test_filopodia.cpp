// SPDX-License-Identifier: GPL-3.0-or-later
// Filopodial branches (paper II-C2): reading the node trees, particle density while the length
// changes, coherence of the rebuilt particles, and the label image (II-C3).
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "common/error.h"
#include "common/h5.h"
#include "tests/support/expect.h"
#include "tests/support/temp_dir.h"
#include "texture_module/filopodia.h"
#include "texture_module/frame.h"
#include "texture_module/synthetic.h"
#include "texture_module/texture.h"

using namespace filogen;
using namespace filogen::texture;

namespace {

/// Writes a deformation.h5 with `mesh` and the given nodes.
struct Node {
  Vec3 x;
  double r;
  std::int32_t k, j, parent;
};
void write_deformation(const std::filesystem::path& file, const TetMesh& mesh, const std::vector<Node>& nodes) {
  h5::Provenance p;
  p.module = "test";
  std::vector<SyntheticNode> out;
  for (std::size_t i = 0; i < nodes.size(); ++i)
    out.push_back({static_cast<std::int64_t>(i), nodes[i].x, nodes[i].r, nodes[i].k, nodes[i].j, nodes[i].parent});
  write_rest_deformation(file, p, mesh, Vec3{}, out);
}

/// A filopodium k = 3 with a primary branch along +x from (2, 0, 0) and a side branch leaving its
/// 10th node along +y, nodes 50 nm apart.
std::vector<Node> tree() {
  std::vector<Node> n;
  n.push_back({{2.0, 0, 0}, 0.3, 3, 0, -1});  // root: the base
  for (int i = 1; i <= 40; ++i) n.push_back({{2.0 + 0.05 * i, 0, 0}, 0.3 - 0.003 * i, 3, 0, static_cast<std::int32_t>(n.size() - 1)});
  const std::int32_t fork = 10;
  for (int i = 1; i <= 20; ++i)
    n.push_back({{2.5, 0.05 * i, 0}, 0.2, 3, 1, i == 1 ? fork : static_cast<std::int32_t>(n.size() - 1)});
  return n;
}

}  // namespace

TEST(ReadBranches, TreesBecomeBranchPolylinesStartingAtTheBaseOrTheMotherNode) {
  filogen::testing::TempDir dir("filogen-texture");
  write_deformation(dir / "d.h5", ellipsoid_mesh(2, 2, 1, 3), tree());
  const auto branches = read_branches(h5::Reader(dir / "d.h5", FileKind::deformation), "d.h5");
  ASSERT_EQ(branches.size(), 2u);
  EXPECT_EQ(branches[0].label, 300);
  EXPECT_EQ(branches[1].label, 301);
  EXPECT_EQ(branches[0].points.size(), 41u);  // base + 40 nodes
  EXPECT_NEAR(branches[0].length(), 2.0, 1e-12);
  EXPECT_EQ(branches[1].points.size(), 21u);  // mother's node + 20 nodes
  EXPECT_NEAR(branches[1].points[0].x, 2.5, 1e-12);
  EXPECT_NEAR(branches[1].length(), 1.0, 1e-12);
}

TEST(ReadBranches, LabelsOutsideTheCodingAndForksAreClearErrors) {
  filogen::testing::TempDir dir("filogen-texture");
  auto n = tree();
  for (auto& q : n) q.k = 0;  // k = 0 would collide with the background and body labels
  write_deformation(dir / "d.h5", ellipsoid_mesh(2, 2, 1, 3), n);
  try {
    read_branches(h5::Reader(dir / "d.h5", FileKind::deformation), "--deformation d.h5");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "--deformation d.h5: filopodium 0 branch 0 has no label");
  }
  n = tree();
  n[5].parent = 3;  // nodes 4 and 5 both continue node 3 on branch 0
  write_deformation(dir / "d.h5", ellipsoid_mesh(2, 2, 1, 3), n);
  EXPECT_THROW(read_branches(h5::Reader(dir / "d.h5", FileKind::deformation), "d"), InputError);
}

// The number of particles per µm of a branch of constant radius is M_axial · M_radial · r²
// whatever its length: within one particle over the whole branch (running-sum rounding) plus
// up to half a disc at the tip (the last disc centre is at most ½ spacing before the tip). Also
// checked with the sparse µm reading of Table I (0.75 particles per disc), where the rounding matters.
TEST(BranchParticles, DensityStaysConstantWhileTheLengthChanges) {
  const double m_axial = 10.0, m_radial = 755.9, r = 0.25;  // overexpressing preset: 47 per disc
  for (double mr : {m_radial, 12.0})
  for (double length : {0.5, 1.0, 2.0, 3.7, 8.0}) {
    const double density = m_axial * mr * r * r;
    const Branch b = straight_branch(1, 0, {0, 0, 0}, {0.3, 1.0, 0.1}, length, r, r);
    std::vector<float> pos;
    std::vector<std::uint16_t> lab;
    branch_particles(b, m_axial, mr, 5, pos, lab);
    const double n = static_cast<double>(lab.size());
    EXPECT_NEAR(n, density * length, 1.0 + 0.5 * mr * r * r) << length;
    for (auto l : lab) EXPECT_EQ(l, 100);
    // Every particle is inside the cylinder of radius r between base and tip.
    const Vec3 d = normalized({0.3, 1.0, 0.1});
    for (std::size_t i = 0; i < lab.size(); ++i) {
      const Vec3 q{pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]};
      const double along = dot(q, d);
      EXPECT_GE(along, -1e-5);
      EXPECT_LE(along, length + 1e-5);
      EXPECT_LE(norm(q - along * d), r + 1e-5);
    }
  }
}

TEST(BranchParticles, ATaperedBranchCarriesTheIntegralOfTheDensity) {
  const double m_axial = 5.0, m_radial = 252.0, L = 6.0, r0 = 1.0, r1 = 0.3;  // phospho-defective
  const Branch b = straight_branch(2, 1, {1, 2, 3}, {0, 0, 1}, L, r0, r1);
  std::vector<float> pos;
  std::vector<std::uint16_t> lab;
  branch_particles(b, m_axial, m_radial, 5, pos, lab);
  // ∫ M_axial M_radial r(s)² ds for linear r: M_a M_r L (r0² + r0 r1 + r1²) / 3.
  const double expected = m_axial * m_radial * L * (r0 * r0 + r0 * r1 + r1 * r1) / 3.0;
  EXPECT_NEAR(static_cast<double>(lab.size()), expected, 0.01 * expected + 1.0);
  EXPECT_EQ(lab.front(), 201);
}

// Rebuilt from scratch each step but coherent: when a branch grows, the particles of the part
// that existed before are the same (same discs, same streams).
TEST(BranchParticles, GrowingBranchKeepsTheParticlesOfItsOldPart) {
  const Branch short_b = straight_branch(1, 0, {0, 0, 0}, {1, 0, 0}, 2.0, 0.5, 0.5);
  const Branch long_b = straight_branch(1, 0, {0, 0, 0}, {1, 0, 0}, 3.0, 0.5, 0.5);
  std::vector<float> a, b;
  std::vector<std::uint16_t> la, lb;
  branch_particles(short_b, 5, 4, 9, a, la);
  branch_particles(long_b, 5, 4, 9, b, lb);
  // All discs but the last (whose axial jitter is clamped at the old tip) are identical.
  std::size_t same = 0;
  for (std::size_t i = 0; i < la.size(); ++i)
    if (a[3 * i] == b[3 * i] && a[3 * i + 1] == b[3 * i + 1] && a[3 * i + 2] == b[3 * i + 2]) ++same;
  EXPECT_GE(same + 2, la.size());
}

// Labels: disjoint (one value per voxel), consistent with the geometry (M_b voxels are 50; a
// branch voxel outside the body carries its branch label; the side branch's voxels inside its
// mother stay the mother's), and the label values are exactly {0, 50, 300, 301}.
TEST(Labels, DisjointAndConsistentWithTheGeometry) {
  Params p;
  p.run.seed = 4;
  p.texture.voxel_size_um = 0.1;
  p.texture.margin_um = 0.3;
  p.texture.reach_xy_um = 0.2;
  p.texture.reach_z_um = 0.2;
  // Vertices off the grid's lattice (the grid is centred on the body's centroid, on which the
  // symmetric ellipsoid's poles fall): no voxel centre on the body's surface, where M_b by rays
  // (label_image) and by tetrahedra may differ, as for a ray grazing a pole.
  TetMesh body = ellipsoid_mesh(2.0, 1.5, 1.0, 6);
  for (Vec3& v : body.vertices) v = v + 0.01 * Vec3{std::sin(3.1 * v.y), std::cos(2.3 * v.z), std::sin(1.7 * v.x)};
  filogen::testing::TempDir dir("filogen-texture");
  // The base at x = 1.8 lies inside the body (the polyhedron reaches x ≈ 2).
  auto nodes = tree();
  for (auto& n : nodes) n.x.x -= 0.2;
  write_deformation(dir / "d.h5", body, nodes);
  const auto branches = read_branches(h5::Reader(dir / "d.h5", FileKind::deformation), "d.h5");
  const TextureFrame f = initialize_texture(body, branches, p, 2);
  const BodyRaster raster = rasterize_tetrahedra(body, f.grid, 1);
  const std::vector<std::uint16_t> labels = f.labels.to_dense();
  std::set<std::uint16_t> values(labels.begin(), labels.end());
  EXPECT_EQ(values, (std::set<std::uint16_t>{0, 50, 300, 301}));
  std::vector<std::vector<std::int64_t>> vox;
  for (const auto& b : branches) vox.push_back(rasterize_surface(branch_surface(b, f.grid.voxel_um), f.grid));
  std::map<std::uint16_t, std::int64_t> count;
  for (auto l : labels) ++count[l];
  EXPECT_EQ(count[50], raster.inside);
  std::int64_t overlap = 0;
  for (std::size_t i = 0; i < labels.size(); ++i) {
    const bool in_body = raster.tet_of(static_cast<std::int64_t>(i), f.grid) >= 0;
    const bool in_mother = std::binary_search(vox[0].begin(), vox[0].end(), static_cast<std::int64_t>(i));
    const bool in_side = std::binary_search(vox[1].begin(), vox[1].end(), static_cast<std::int64_t>(i));
    const std::uint16_t expected = in_body ? 50 : in_mother ? 300 : in_side ? 301 : 0;
    ASSERT_EQ(labels[i], expected) << i;
    overlap += (in_body + in_mother + in_side) > 1 ? (in_body + in_mother + in_side) - 1 : 0;
  }
  EXPECT_GT(overlap, 0);  // the scene does exercise the overlap rule
  EXPECT_EQ(f.stats.overlap_voxels, overlap);
  EXPECT_GT(count[300], 0);
  EXPECT_GT(count[301], 0);
  // Thread count does not change the images or the particles.
  const TextureFrame one = initialize_texture(body, branches, p, 1);
  EXPECT_EQ(one.labels, f.labels);
  EXPECT_EQ(one.phantom, f.phantom);
  EXPECT_EQ(one.filopodium_positions, f.filopodium_positions);
  // The phantom holds the filopodium particles too, each in a voxel labelled by a branch or body.
  std::int64_t in_phantom = 0;
  for (auto c : f.phantom.to_dense()) in_phantom += c;
  EXPECT_EQ(in_phantom, static_cast<std::int64_t>(f.body.size() + f.filopodium_labels.size()));
}
