// SPDX-License-Identifier: GPL-3.0-or-later
// Rotations for the deformation module: the exponential and logarithm of SO(3), quaternions
// (w, x, y, z) as stored in deformation.h5, and frames built from a direction.
// Rotation vectors are spatial (they act on the left: R_new = exp([θ]ₓ) R).
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <vector>

namespace filogen::deformation {

/// [v]ₓ, the cross-product matrix: [v]ₓ a = v × a.
inline Eigen::Matrix3d hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

/// exp([θ]ₓ) by Rodrigues' formula (series near θ = 0).
Eigen::Matrix3d exp_map(const Eigen::Vector3d& theta);
/// The rotation vector θ with exp([θ]ₓ) = R, |θ| ≤ π.
Eigen::Vector3d log_map(const Eigen::Matrix3d& R);
/// The smallest rotation taking unit vector `from` to unit vector `to` (any rotation by π about
/// an axis orthogonal to `from` when they are opposite).
Eigen::Matrix3d rotation_between(const Eigen::Vector3d& from, const Eigen::Vector3d& to);
/// A right-handed frame whose first column is the unit vector `e1`; the second column is the
/// component of `hint` orthogonal to e1 (or a fixed perpendicular when hint ∥ e1).
Eigen::Matrix3d frame_from_direction(const Eigen::Vector3d& e1, const Eigen::Vector3d& hint = Eigen::Vector3d::UnitZ());
/// Nearest rotation to M (polar factor; M must have det > 0).
Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& M);
/// The rotation that best maps the points x_ref onto x (both stacked, 3n) about their centroids
/// weighted by w (n weights, zeros allowed): the polar factor of Σ w (x − c)(x_ref − c_ref)ᵀ.
Eigen::Matrix3d best_fit_rotation(const Eigen::VectorXd& x, const Eigen::VectorXd& x_ref, const std::vector<double>& w);

inline std::array<double, 4> to_wxyz(const Eigen::Matrix3d& R) {
  Eigen::Quaterniond q(R);
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1.0;  // one canonical sign, so files are deterministic
  return {q.w(), q.x(), q.y(), q.z()};
}
inline Eigen::Matrix3d from_wxyz(const double* wxyz) {
  Eigen::Quaterniond q(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
  return q.normalized().toRotationMatrix();
}

}  // namespace filogen::deformation
