// SPDX-License-Identifier: GPL-3.0-or-later
// Test fixtures: structured tetrahedral meshes of a box (consistently, positively oriented).
#pragma once
#include <Eigen/Core>
#include <Eigen/LU>

#include <array>
#include <cstdint>
#include <utility>
#include <vector>

namespace filogen::deformation::testing {

struct TetMesh {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<std::int32_t, 4>> tetrahedra;
};

/// How each cube of the grid is cut.
enum class CubeSplit {
  six,   ///< Kuhn/Freudenthal: 6 tets around the diagonal from the low to the high corner
  five,  ///< 5 tets (4 corners + a central one), mirrored on alternate cubes so faces conform
};

/// Vertex index of grid node (i, j, k) of a box mesh with nx × ny × nz cubes.
inline std::int32_t box_vertex(int nx, int ny, int i, int j, int k) {
  return static_cast<std::int32_t>(i + (nx + 1) * (j + (ny + 1) * k));
}

/// Box [origin, origin + size] cut into nx × ny × nz cubes, each split into tetrahedra; every
/// tetrahedron has positive volume. Vertices are ordered by box_vertex().
inline TetMesh make_box_mesh(int nx, int ny, int nz, const Eigen::Vector3d& size,
                             const Eigen::Vector3d& origin = Eigen::Vector3d::Zero(),
                             CubeSplit split = CubeSplit::six) {
  TetMesh mesh;
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i)
        mesh.vertices.push_back(origin + Eigen::Vector3d(size.x() * i / nx, size.y() * j / ny, size.z() * k / nz));
  auto add = [&](std::array<std::int32_t, 4> t) {
    const Eigen::Vector3d& p0 = mesh.vertices[t[0]];
    Eigen::Matrix3d d;
    for (int c = 0; c < 3; ++c) d.col(c) = mesh.vertices[t[c + 1]] - p0;
    if (d.determinant() < 0) std::swap(t[2], t[3]);
    mesh.tetrahedra.push_back(t);
  };
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        // corner b = b0 + 2 b1 + 4 b2 at (i + b0, j + b1, k + b2)
        std::array<std::int32_t, 8> c;
        for (int b = 0; b < 8; ++b) c[b] = box_vertex(nx, ny, i + (b & 1), j + ((b >> 1) & 1), k + ((b >> 2) & 1));
        if (split == CubeSplit::six) {
          const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
          for (const auto& p : perms) {
            const int b1 = 1 << p[0], b2 = b1 | (1 << p[1]);
            add({c[0], c[b1], c[b2], c[7]});
          }
        } else {
          const bool even = (i + j + k) % 2 == 0;
          // central tet on the corners of even (or odd) bit sum; one corner tet per remaining corner
          const std::array<int, 4> centre = even ? std::array<int, 4>{0, 3, 5, 6} : std::array<int, 4>{1, 2, 4, 7};
          const std::array<int, 4> corners = even ? std::array<int, 4>{1, 2, 4, 7} : std::array<int, 4>{0, 3, 5, 6};
          add({c[centre[0]], c[centre[1]], c[centre[2]], c[centre[3]]});
          for (int b : corners) add({c[b], c[b ^ 1], c[b ^ 2], c[b ^ 4]});
        }
      }
  return mesh;
}

/// True for the vertices of make_box_mesh(nx, ny, nz, ...) on the box surface.
inline std::vector<bool> box_boundary(int nx, int ny, int nz) {
  std::vector<bool> on((nx + 1) * (ny + 1) * (nz + 1));
  for (int k = 0; k <= nz; ++k)
    for (int j = 0; j <= ny; ++j)
      for (int i = 0; i <= nx; ++i)
        on[box_vertex(nx, ny, i, j, k)] = i == 0 || j == 0 || k == 0 || i == nx || j == ny || k == nz;
  return on;
}

}  // namespace filogen::deformation::testing
