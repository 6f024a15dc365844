// SPDX-License-Identifier: GPL-3.0-or-later
// boundary_faces (common/tet_boundary.h): the faces of one tetrahedron only, outward, in
// ascending order of their vertex sets, against a reference that counts every face in a map.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>

#include "common/rng.h"
#include "common/tet_boundary.h"

namespace filogen {
namespace {

using Tets = std::vector<std::array<std::int32_t, 4>>;
using Faces = std::vector<std::array<std::int32_t, 3>>;

constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};

/// Every face counted by its vertex set in a std::map; those counted once, in the map's order.
Faces reference_boundary(const Tets& tets) {
  std::map<std::array<std::int32_t, 3>, std::pair<int, std::array<std::int32_t, 3>>> count;
  for (const auto& t : tets)
    for (const auto& f : kFace) {
      const std::array<std::int32_t, 3> face = {t[static_cast<std::size_t>(f[0])], t[static_cast<std::size_t>(f[1])],
                                                t[static_cast<std::size_t>(f[2])]};
      auto key = face;
      std::sort(key.begin(), key.end());
      auto& entry = count[key];
      ++entry.first;
      entry.second = face;
    }
  Faces out;
  for (const auto& [key, entry] : count)
    if (entry.first == 1) out.push_back(entry.second);
  return out;
}

/// An nx × ny × nz block of cubes, each cut into six tetrahedra around its main diagonal, with
/// the vertices numbered in a shuffled order.
Tets cube_block(int nx, int ny, int nz, std::uint64_t seed) {
  std::vector<std::int32_t> number(static_cast<std::size_t>((nx + 1) * (ny + 1) * (nz + 1)));
  for (std::size_t i = 0; i < number.size(); ++i) number[i] = static_cast<std::int32_t>(i) + 7;  // not from 0
  Rng rng(seed, "test", 0, 0);
  for (std::size_t i = number.size(); i > 1; --i) std::swap(number[i - 1], number[rng.below(i)]);
  auto v = [&](int x, int y, int z) { return number[static_cast<std::size_t>((z * (ny + 1) + y) * (nx + 1) + x)]; };
  Tets tets;
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        const std::int32_t c[8] = {v(x, y, z),         v(x + 1, y, z),         v(x, y + 1, z),         v(x + 1, y + 1, z),
                                   v(x, y, z + 1),     v(x + 1, y, z + 1),     v(x, y + 1, z + 1),     v(x + 1, y + 1, z + 1)};
        // Paths from corner 0 to corner 7 through one edge neighbour and one face neighbour.
        const int path[6][2] = {{1, 3}, {2, 3}, {1, 5}, {4, 5}, {2, 6}, {4, 6}};
        for (const auto& p : path) tets.push_back({c[0], c[p[0]], c[p[1]], c[7]});
      }
  return tets;
}

TEST(BoundaryFaces, AreTheFacesOfOneTetrahedronInAscendingOrderAsTheReference) {
  for (const auto& [nx, ny, nz] : std::vector<std::array<int, 3>>{{1, 1, 1}, {3, 2, 4}, {9, 7, 5}}) {
    const Tets tets = cube_block(nx, ny, nz, 5);
    const Faces faces = boundary_faces(tets);
    EXPECT_EQ(faces, reference_boundary(tets)) << nx << " × " << ny << " × " << nz;
    EXPECT_EQ(faces.size(), static_cast<std::size_t>(4 * (nx * ny + ny * nz + nz * nx)));  // two triangles a square
  }
}

TEST(BoundaryFaces, EmptyDisjointAndNonManifoldMeshes) {
  EXPECT_TRUE(boundary_faces({}).empty());
  const Tets two = {{0, 1, 2, 3}, {10, 11, 12, 13}};
  EXPECT_EQ(boundary_faces(two), reference_boundary(two));
  EXPECT_EQ(boundary_faces(two).size(), 8u);
  // Three tetrahedra on one face: it is nobody's boundary; the other nine faces are.
  const Tets fan = {{0, 1, 2, 3}, {0, 2, 1, 4}, {0, 1, 2, 5}};
  EXPECT_EQ(boundary_faces(fan), reference_boundary(fan));
  EXPECT_EQ(boundary_faces(fan).size(), 9u);
}

}  // namespace
}  // namespace filogen
