// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/tet_boundary.h"

#include <algorithm>

namespace filogen {

std::vector<std::array<std::int32_t, 3>> boundary_faces(const std::vector<std::array<std::int32_t, 4>>& tetrahedra) {
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // outward for positive tets
  if (tetrahedra.empty()) return {};
  // The faces bucketed by their smallest vertex (a counting sort), each bucket (a few dozen faces)
  // then sorted by its other two vertices: the faces come out in ascending order of their vertex
  // sets, and those that occur once are the boundary. (One sort of all 4n faces took 2-5 ms a
  // step on the presets' 66 K faces; this takes a fraction of a millisecond.)
  std::int32_t lowest = tetrahedra[0][0], highest = lowest;
  for (const auto& t : tetrahedra)
    for (const std::int32_t v : t) lowest = std::min(lowest, v), highest = std::max(highest, v);
  auto key_of = [&](std::size_t t, int f) {
    std::array<std::int32_t, 3> k = {tetrahedra[t][static_cast<std::size_t>(kFace[f][0])],
                                     tetrahedra[t][static_cast<std::size_t>(kFace[f][1])],
                                     tetrahedra[t][static_cast<std::size_t>(kFace[f][2])]};
    if (k[0] > k[1]) std::swap(k[0], k[1]);
    if (k[1] > k[2]) std::swap(k[1], k[2]);
    if (k[0] > k[1]) std::swap(k[0], k[1]);
    return k;
  };
  const auto buckets = static_cast<std::size_t>(static_cast<std::int64_t>(highest) - lowest + 1);
  std::vector<std::uint32_t> begin(buckets + 1, 0);
  for (std::size_t t = 0; t < tetrahedra.size(); ++t)
    for (int f = 0; f < 4; ++f) ++begin[static_cast<std::size_t>(key_of(t, f)[0] - lowest) + 1];
  for (std::size_t b = 0; b < buckets; ++b) begin[b + 1] += begin[b];
  struct Face {
    std::uint64_t rest;  ///< the face's other two vertices, ascending, as (second << 32) | third
    std::uint32_t face;  ///< 4 · tetrahedron + local face
  };
  std::vector<Face> faces(4 * tetrahedra.size());
  {
    std::vector<std::uint32_t> next(begin.begin(), begin.end() - 1);
    for (std::size_t t = 0; t < tetrahedra.size(); ++t)
      for (int f = 0; f < 4; ++f) {
        const auto k = key_of(t, f);
        faces[next[static_cast<std::size_t>(k[0] - lowest)]++] = {
            static_cast<std::uint64_t>(static_cast<std::uint32_t>(k[1])) << 32 | static_cast<std::uint32_t>(k[2]),
            static_cast<std::uint32_t>(4 * t + static_cast<std::size_t>(f))};
      }
  }
  std::vector<std::array<std::int32_t, 3>> out;
  for (std::size_t b = 0; b < buckets; ++b) {
    const auto first = faces.begin() + begin[b], last = faces.begin() + begin[b + 1];
    // Insertion sort by the other two vertices (a bucket holds a few dozen faces); faces with
    // the same vertices are adjacent after it, in any order.
    for (auto i = first + (first != last); i < last; ++i) {
      const Face moving = *i;
      auto j = i;
      for (; j != first && (j - 1)->rest > moving.rest; --j) *j = *(j - 1);
      *j = moving;
    }
    for (auto i = first; i != last;) {
      auto j = i + 1;
      while (j != last && j->rest == i->rest) ++j;
      if (j - i == 1) {
        const auto& q = tetrahedra[i->face / 4];
        const int* f = kFace[i->face % 4];
        out.push_back({q[static_cast<std::size_t>(f[0])], q[static_cast<std::size_t>(f[1])], q[static_cast<std::size_t>(f[2])]});
      }
      i = j;
    }
  }
  return out;
}

}  // namespace filogen
