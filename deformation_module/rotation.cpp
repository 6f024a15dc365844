// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/rotation.h"

#include <Eigen/SVD>
#include <algorithm>
#include <cmath>

namespace filogen::deformation {

Eigen::Matrix3d exp_map(const Eigen::Vector3d& theta) {
  const double t2 = theta.squaredNorm();
  double a, b;  // sin t / t and (1 − cos t) / t²
  if (t2 < 1e-8) {
    a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
    b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
  } else {
    const double t = std::sqrt(t2);
    a = std::sin(t) / t;
    b = (1.0 - std::cos(t)) / t2;
  }
  const Eigen::Matrix3d K = hat(theta);
  return Eigen::Matrix3d::Identity() + a * K + b * K * K;
}

Eigen::Vector3d log_map(const Eigen::Matrix3d& R) {
  const Eigen::Vector3d w(0.5 * (R(2, 1) - R(1, 2)), 0.5 * (R(0, 2) - R(2, 0)), 0.5 * (R(1, 0) - R(0, 1)));
  const double c = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
  const double s = w.norm();
  if (c > 0.0 && s < 1e-4) {
    const double s2 = s * s;
    return w * (1.0 + s2 / 6.0 + 3.0 * s2 * s2 / 40.0);
  }
  const double t = std::atan2(s, c);
  if (s > 1e-6) return w * (t / s);
  // Near π: the axis from the symmetric part, R + I = 2 a aᵀ (for t = π).
  const Eigen::Matrix3d S = 0.5 * (R + Eigen::Matrix3d::Identity());
  int k = 0;
  S.diagonal().maxCoeff(&k);
  Eigen::Vector3d axis = S.col(k) / std::sqrt(std::max(S(k, k), 1e-300));
  axis.normalize();
  if (axis.dot(w) < 0) axis = -axis;
  return t * axis;
}

Eigen::Matrix3d rotation_between(const Eigen::Vector3d& from, const Eigen::Vector3d& to) {
  const Eigen::Vector3d c = from.cross(to);
  const double d = from.dot(to);
  if (d < -1.0 + 1e-12) {
    Eigen::Vector3d axis = from.unitOrthogonal();
    return exp_map(M_PI * axis);
  }
  const Eigen::Matrix3d K = hat(c);
  return Eigen::Matrix3d::Identity() + K + K * K / (1.0 + d);
}

Eigen::Matrix3d frame_from_direction(const Eigen::Vector3d& e1_in, const Eigen::Vector3d& hint) {
  const Eigen::Vector3d e1 = e1_in.normalized();
  Eigen::Vector3d e2 = hint - hint.dot(e1) * e1;
  if (e2.norm() < 1e-6) e2 = e1.unitOrthogonal();
  e2.normalize();
  Eigen::Matrix3d F;
  F.col(0) = e1;
  F.col(1) = e2;
  F.col(2) = e1.cross(e2);
  return F;
}

Eigen::Matrix3d nearest_rotation(const Eigen::Matrix3d& M) {
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d U = svd.matrixU();
  const Eigen::Matrix3d V = svd.matrixV();
  if ((U * V.transpose()).determinant() < 0) U.col(2) *= -1.0;
  return U * V.transpose();
}

Eigen::Matrix3d best_fit_rotation(const Eigen::VectorXd& x, const Eigen::VectorXd& x_ref, const std::vector<double>& w) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero(), c_ref = Eigen::Vector3d::Zero();
  double total = 0.0;
  for (std::size_t i = 0; i < w.size(); ++i) {
    const auto k = 3 * static_cast<Eigen::Index>(i);
    c += w[i] * x.segment<3>(k);
    c_ref += w[i] * x_ref.segment<3>(k);
    total += w[i];
  }
  c /= total;
  c_ref /= total;
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < w.size(); ++i) {
    const auto k = 3 * static_cast<Eigen::Index>(i);
    if (w[i] != 0.0) M += w[i] * (x.segment<3>(k) - c) * (x_ref.segment<3>(k) - c_ref).transpose();
  }
  return nearest_rotation(M);
}

}  // namespace filogen::deformation
