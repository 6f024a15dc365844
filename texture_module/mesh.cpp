// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/mesh.h"

#include <fmt/format.h>

#include <algorithm>
#include <limits>

#include "common/error.h"

namespace filogen::texture {

double TetMesh::signed_volume(std::size_t t) const {
  const auto& q = tets[t];
  const Vec3 a = vertices[static_cast<std::size_t>(q[0])];
  return dot(vertices[static_cast<std::size_t>(q[1])] - a,
             cross(vertices[static_cast<std::size_t>(q[2])] - a, vertices[static_cast<std::size_t>(q[3])] - a)) /
         6.0;
}

double TetMesh::volume() const {
  double v = 0.0;
  for (std::size_t t = 0; t < tets.size(); ++t) v += std::abs(signed_volume(t));
  return v;
}

Vec3 TetMesh::centroid() const {
  Vec3 c;
  double total = 0.0;
  for (std::size_t t = 0; t < tets.size(); ++t) {
    const double v = std::abs(signed_volume(t));
    Vec3 m;
    for (int i = 0; i < 4; ++i) m = m + 0.25 * vertices[static_cast<std::size_t>(tets[t][static_cast<std::size_t>(i)])];
    c = c + v * m;
    total += v;
  }
  return total > 0.0 ? (1.0 / total) * c : c;
}

std::array<double, 4> TetMesh::barycentric(std::size_t t, Vec3 p) const {
  const auto& q = tets[t];
  const Vec3 a = vertices[static_cast<std::size_t>(q[0])], b = vertices[static_cast<std::size_t>(q[1])],
             c = vertices[static_cast<std::size_t>(q[2])], d = vertices[static_cast<std::size_t>(q[3])];
  const double v6 = dot(b - a, cross(c - a, d - a));
  if (std::abs(v6) < 6e-18) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {nan, nan, nan, nan};
  }
  // λ_i = volume of the tetrahedron with vertex i replaced by p, over the volume.
  const double l1 = dot(p - a, cross(c - a, d - a)) / v6;
  const double l2 = dot(b - a, cross(p - a, d - a)) / v6;
  const double l3 = dot(b - a, cross(c - a, p - a)) / v6;
  return {1.0 - l1 - l2 - l3, l1, l2, l3};
}

TetMesh read_body_mesh(const h5::Reader& r, const std::string& what) {
  const auto v = r.read<double>("/cell/vertices");
  const auto t = r.read<std::int32_t>("/cell/tetrahedra");
  if (v.dim(0) == 0 || t.dim(0) == 0)
    throw InputError(fmt::format("{}: the body mesh is empty (/cell/vertices has {} rows, /cell/tetrahedra {}); the "
                                 "texture module needs at least one tetrahedron",
                                 what, v.dim(0), t.dim(0)));
  TetMesh mesh;
  mesh.vertices.resize(v.dim(0));
  for (std::size_t i = 0; i < v.dim(0); ++i) mesh.vertices[i] = {v.data[3 * i], v.data[3 * i + 1], v.data[3 * i + 2]};
  mesh.tets.resize(t.dim(0));
  const auto nv = static_cast<std::int32_t>(v.dim(0));
  for (std::size_t i = 0; i < t.dim(0); ++i)
    for (std::size_t k = 0; k < 4; ++k) {
      const std::int32_t idx = t.data[4 * i + k];
      if (idx < 0 || idx >= nv)
        throw InputError(fmt::format("{}: /cell/tetrahedra[{}][{}] = {} is not a vertex index (0 ≤ i < {})", what, i, k,
                                     idx, nv));
      mesh.tets[i][k] = idx;
    }
  return mesh;
}

std::vector<std::array<std::int32_t, 4>> face_neighbours(const TetMesh& mesh) {
  struct Face {
    std::array<std::int32_t, 3> key;
    std::int32_t tet;
    std::int32_t local;
  };
  std::vector<Face> faces;
  faces.reserve(mesh.tets.size() * 4);
  for (std::size_t t = 0; t < mesh.tets.size(); ++t)
    for (std::int32_t i = 0; i < 4; ++i) {
      std::array<std::int32_t, 3> k;
      std::size_t n = 0;
      for (std::int32_t j = 0; j < 4; ++j)
        if (j != i) k[n++] = mesh.tets[t][static_cast<std::size_t>(j)];
      std::sort(k.begin(), k.end());
      faces.push_back({k, static_cast<std::int32_t>(t), i});
    }
  std::sort(faces.begin(), faces.end(), [](const Face& a, const Face& b) {
    return a.key != b.key ? a.key < b.key : a.tet < b.tet;
  });
  std::vector<std::array<std::int32_t, 4>> nb(mesh.tets.size(), {-1, -1, -1, -1});
  for (std::size_t i = 0; i + 1 < faces.size(); ++i)
    if (faces[i].key == faces[i + 1].key) {
      nb[static_cast<std::size_t>(faces[i].tet)][static_cast<std::size_t>(faces[i].local)] = faces[i + 1].tet;
      nb[static_cast<std::size_t>(faces[i + 1].tet)][static_cast<std::size_t>(faces[i + 1].local)] = faces[i].tet;
      ++i;
    }
  return nb;
}

std::int32_t locate(const TetMesh& mesh, const std::vector<std::array<std::int32_t, 4>>& neighbours,
                    std::int32_t start, Vec3 p, std::array<double, 4>& lambda, int max_steps, double tolerance) {
  std::int32_t t = start;
  for (int step = 0; step < max_steps && t >= 0; ++step) {
    lambda = mesh.barycentric(static_cast<std::size_t>(t), p);
    if (std::isnan(lambda[0])) return -1;
    std::size_t worst = 0;
    for (std::size_t i = 1; i < 4; ++i)
      if (lambda[i] < lambda[worst]) worst = i;
    if (lambda[worst] >= -tolerance) return t;
    t = neighbours[static_cast<std::size_t>(t)][worst];
  }
  return -1;
}

std::int32_t locate_brute_force(const TetMesh& mesh, Vec3 p, std::array<double, 4>& lambda, double tolerance) {
  for (std::size_t t = 0; t < mesh.tets.size(); ++t) {
    lambda = mesh.barycentric(t, p);
    if (std::isnan(lambda[0])) continue;
    if (*std::min_element(lambda.begin(), lambda.end()) >= -tolerance) return static_cast<std::int32_t>(t);
  }
  return -1;
}

}  // namespace filogen::texture
