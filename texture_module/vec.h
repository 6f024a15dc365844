// SPDX-License-Identifier: GPL-3.0-or-later
// A small 3-vector and the phantom grid of the texture module (paper II-C).
#pragma once
#include <array>
#include <cmath>
#include <cstdint>

namespace filogen::texture {

/// A point or vector (x, y, z) in µm.
struct Vec3 {
  double x = 0.0, y = 0.0, z = 0.0;
  double operator[](int a) const { return a == 0 ? x : (a == 1 ? y : z); }
  double& operator[](int a) { return a == 0 ? x : (a == 1 ? y : z); }
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalized(Vec3 a) {
  const double n = norm(a);
  return n > 0.0 ? (1.0 / n) * a : Vec3{0.0, 0.0, 1.0};
}
/// A unit vector perpendicular to the unit vector `n` (a fixed, continuous-enough choice).
inline Vec3 any_perpendicular(Vec3 n) {
  const Vec3 helper = std::abs(n.x) < 0.9 ? Vec3{1.0, 0.0, 0.0} : Vec3{0.0, 1.0, 0.0};
  return normalized(cross(n, helper));
}

/// The isotropic phantom/label grid. Voxel (ix, iy, iz) has its centre at origin + voxel·(ix, iy, iz);
/// arrays are stored [z][y][x] (schemas/texture.toml), origin here is (x, y, z).
struct Grid {
  Vec3 origin_um;                   ///< centre of voxel (0, 0, 0), (x, y, z)
  double voxel_um = 0.0;            ///< edge of the cubic voxel
  std::array<std::int64_t, 3> n{};  ///< voxels along x, y, z

  std::int64_t size() const { return n[0] * n[1] * n[2]; }
  std::int64_t index(std::int64_t ix, std::int64_t iy, std::int64_t iz) const { return (iz * n[1] + iy) * n[0] + ix; }
  Vec3 centre(std::int64_t ix, std::int64_t iy, std::int64_t iz) const {
    return {origin_um.x + voxel_um * static_cast<double>(ix), origin_um.y + voxel_um * static_cast<double>(iy),
            origin_um.z + voxel_um * static_cast<double>(iz)};
  }
  /// Continuous voxel coordinate of p along axis a (voxel centres are integers).
  double coord(Vec3 p, int a) const { return (p[a] - origin_um[a]) / voxel_um; }
  /// The voxel (ix, iy, iz) of linear index `i` (the inverse of index()).
  std::array<std::int64_t, 3> coordinates(std::int64_t i) const { return {i % n[0], (i / n[0]) % n[1], i / (n[0] * n[1])}; }
};

}  // namespace filogen::texture
