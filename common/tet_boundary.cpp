// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/tet_boundary.h"

#include <algorithm>

namespace filogen {

std::vector<std::array<std::int32_t, 3>> boundary_faces(const std::vector<std::array<std::int32_t, 4>>& tetrahedra) {
  // A sorted vector of (vertex set, face), not a map: 4× faster on the presets' 66 K faces.
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward for positive tets
  struct Face {
    std::array<std::int32_t, 3> key;  ///< the vertices, ascending
    std::uint32_t face;               ///< 4 · tetrahedron + local face
    bool operator<(const Face& o) const { return key != o.key ? key < o.key : face < o.face; }
  };
  std::vector<Face> faces;
  faces.reserve(4 * tetrahedra.size());
  for (std::size_t t = 0; t < tetrahedra.size(); ++t)
    for (std::uint32_t f = 0; f < 4; ++f) {
      Face face{{tetrahedra[t][kFace[f][0]], tetrahedra[t][kFace[f][1]], tetrahedra[t][kFace[f][2]]},
                static_cast<std::uint32_t>(4 * t + f)};
      std::sort(face.key.begin(), face.key.end());
      faces.push_back(face);
    }
  std::sort(faces.begin(), faces.end());
  std::vector<std::array<std::int32_t, 3>> out;
  for (std::size_t i = 0; i < faces.size();) {
    std::size_t j = i + 1;
    while (j < faces.size() && faces[j].key == faces[i].key) ++j;
    if (j - i == 1) {
      const auto& q = tetrahedra[faces[i].face / 4];
      const int* f = kFace[faces[i].face % 4];
      out.push_back({q[static_cast<std::size_t>(f[0])], q[static_cast<std::size_t>(f[1])], q[static_cast<std::size_t>(f[2])]});
    }
    i = j;
  }
  return out;
}

}  // namespace filogen
