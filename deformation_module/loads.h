// SPDX-License-Identifier: GPL-3.0-or-later
// Loads of the deformation module: random pressures on the body surface (paper II-B2, P_cb) and
// the motion of the whole cell along a trajectory with a random rotation γ per step (II-B4).
#pragma once
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "common/params.h"
#include "deformation_module/tet_body.h"

namespace filogen::deformation {

/// The body's rest volume [µm³], the radius R_eq of the sphere of that volume [µm], and the
/// volume-weighted centroid of positions x (stacked, 3n) with the lumped vertex volumes.
double body_volume_um3(const TetBody& body);
double equivalent_radius_um(const TetBody& body);
Eigen::Vector3d volume_centroid(const TetBody& body, const Eigen::VectorXd& x);

/// Boundary triangles of the body, oriented outwards (each face belongs to one tetrahedron).
struct BodySurface {
  std::vector<std::array<std::int32_t, 3>> faces;
  std::vector<std::int32_t> vertices;  ///< surface vertices, ascending
};
BodySurface body_surface(const TetBody& body);

/// A smooth random pressure field for one global step: p(X) = s · Σ_k a_k exp(−|X − c_k|²/(2w²))
/// over `bump_count` bumps centred on random surface vertices (rest coordinates X), amplitudes
/// a_k ~ U(−1, 1), width w = 0.35 · the body's equivalent radius, scaled so that the largest
/// |p| over the surface vertices is P_cb. Positive p pushes inwards (a pressure). The field is
/// attached to the material (rest) points and follows the surface as it deforms.
struct PressureField {
  std::vector<Eigen::Vector3d> centres;
  std::vector<double> amplitudes;  ///< [pN/µm²] after scaling
  double width_um = 1.0;
  double at(const Eigen::Vector3d& rest_point) const;
};
PressureField draw_pressure_field(const TetBody& body, const BodySurface& surface, double magnitude_pn_per_um2,
                                  std::uint64_t seed, std::int64_t step, int bump_count = 6);

/// p(X_face) of every face of `surface` [pN/µm²], X_face its rest centroid. A function of the rest
/// shape only: made once per field, not at every internal step (it was ~2 % of a frame's time).
std::vector<double> face_pressures(const TetBody& body, const BodySurface& surface, const PressureField& field);

/// Nodal forces (3n, pN) of the pressure on the current surface at positions x: each face gets
/// −p_face · n · area (current normal and area), a third to each of its vertices; p_face from
/// face_pressures.
Eigen::VectorXd pressure_forces(const BodySurface& surface, const std::vector<double>& face_pressure_pn_per_um2,
                                const Eigen::VectorXd& x);

/// The prescribed displacement of the cell centroid from its initial position, per global step.
/// `random_walk`: a persistent random walk in the substrate (x, y) plane, the velocity an
/// Ornstein–Uhlenbeck process with correlation time `persistence_s` and mean speed
/// `speed_um_per_s`, drawn from one stream of the run seed (so step N needs no state from earlier
/// steps). `csv`: rows t_s,x_um,y_um,z_um (a header line is allowed), linearly interpolated,
/// displacements relative to the first row.
class Trajectory {
 public:
  /// Throws InputError for a missing/unreadable CSV, a malformed row (naming line and text),
  /// times not increasing, or a CSV that does not cover `t_end_s`.
  Trajectory(const MotionParams& motion, std::uint64_t seed, double delta_t_s, double t_end_s);
  Eigen::Vector3d displacement_at(double t_s) const;

 private:
  std::vector<double> t_;
  std::vector<Eigen::Vector3d> p_;
};

/// The rotation of the cell during global step `step`: angle γ about an axis uniform on the
/// sphere (the paper rotates "by a random angle in 3D").
Eigen::Vector3d step_rotation(double gamma_rad, std::uint64_t seed, std::int64_t step);

/// The body vertices that carry the motion: those within 0.3 · R_eq of the rest centroid (R_eq
/// the radius of the sphere of the body's volume), at least the 4 nearest.
std::vector<std::int32_t> handle_vertices(const TetBody& body);
/// Total stiffness of the handle springs: 10 · E_c · R_eq, so that the net surface load moves
/// the handle by well under 1% of R_eq from its prescribed path.
double handle_stiffness_pn_per_um(const TetBody& body);

}  // namespace filogen::deformation
