// SPDX-License-Identifier: GPL-3.0-or-later
// The tetrahedral body mesh as the texture module reads it from deformation.h5 (/cell/vertices,
// /cell/tetrahedra), with the point location the particles need (paper II-C1).
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "common/h5.h"
#include "texture_module/vec.h"

namespace filogen::texture {

struct TetMesh {
  std::vector<Vec3> vertices;                      ///< [n_vertices] µm
  std::vector<std::array<std::int32_t, 4>> tets;   ///< [n_tetrahedra] vertex indices

  /// Signed volume of tetrahedron t [µm³]: positive for a positively oriented one.
  double signed_volume(std::size_t t) const;
  /// Σ |volume| [µm³].
  double volume() const;
  /// Volume-weighted centroid [µm].
  Vec3 centroid() const;
  /// Barycentric coordinates of p in tetrahedron t (Σ = 1; all ≥ 0 inside). A degenerate
  /// tetrahedron (|volume| < 1e-18 µm³) gives NaN.
  std::array<double, 4> barycentric(std::size_t t, Vec3 p) const;
  /// The point Σ λ_i v_i of tetrahedron t (λ normalised by its sum).
  /// (Inline: the texture module evaluates it for every body particle of every step.)
  Vec3 point(std::size_t t, const std::array<double, 4>& lambda) const {
    const auto& q = tets[t];
    const double s = lambda[0] + lambda[1] + lambda[2] + lambda[3];
    Vec3 p;
    for (std::size_t i = 0; i < 4; ++i) p = p + (lambda[i] / s) * vertices[static_cast<std::size_t>(q[i])];
    return p;
  }
};

/// Reads /cell/vertices and /cell/tetrahedra. `what` names the file in messages (e.g.
/// "--deformation deformation.h5"). Throws InputError for an empty mesh (no vertices or no
/// tetrahedra): the texture module cannot texture a cell without a body.
TetMesh read_body_mesh(const h5::Reader& r, const std::string& what);

/// Face neighbours: neighbour[t][i] is the tetrahedron across the face opposite vertex i, −1 on
/// the boundary. O(n log n) by sorting face keys.
std::vector<std::array<std::int32_t, 4>> face_neighbours(const TetMesh& mesh);

/// Locates p by walking from tetrahedron `start` across the face with the most negative barycentric
/// coordinate (at most `max_steps` steps). Returns the tetrahedron containing p (λ written to
/// `lambda`, all ≥ −tolerance), or −1 when the walk leaves the mesh through a boundary face (p is
/// outside the body, or behind a concavity of it) or runs out of steps.
std::int32_t locate(const TetMesh& mesh, const std::vector<std::array<std::int32_t, 4>>& neighbours,
                    std::int32_t start, Vec3 p, std::array<double, 4>& lambda, int max_steps = 64,
                    double tolerance = 1e-12);

/// Locates p by testing every tetrahedron (O(n); for tests and error reports). −1 when no
/// tetrahedron contains p.
std::int32_t locate_brute_force(const TetMesh& mesh, Vec3 p, std::array<double, 4>& lambda, double tolerance = 1e-12);

}  // namespace filogen::texture
