// SPDX-License-Identifier: GPL-3.0-or-later
// The boundary of a tetrahedral mesh, shared by the deformation module (pressure loads on the
// body's surface) and the texture module (M_b by rays through that surface).
#pragma once
#include <array>
#include <cstdint>
#include <vector>

namespace filogen {

/// The faces that belong to one tetrahedron only, as vertex triples oriented outward for a
/// positively oriented tetrahedron (the face opposite vertex i of (v0, v1, v2, v3) is {1,2,3},
/// {0,3,2}, {0,1,3}, {0,2,1}), in ascending order of their sorted vertex triples (so the order
/// does not depend on the tetrahedra's). O(n + vertices): the 4n faces bucketed by their smallest
/// vertex, each bucket sorted.
std::vector<std::array<std::int32_t, 3>> boundary_faces(const std::vector<std::array<std::int32_t, 4>>& tetrahedra);

}  // namespace filogen
