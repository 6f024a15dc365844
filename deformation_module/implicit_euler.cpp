// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/implicit_euler.h"

namespace filogen::deformation {

Eigen::VectorXd implicit_euler_rhs(const LinearizedObject& o, const Eigen::VectorXd& Kv, const Eigen::VectorXd& v,
                                   double h, const RayleighDamping& damping) {
  const double rK = damping.stiffness_s, rM = damping.mass_per_s;
  const Eigen::VectorXd diag_B = rM * o.mass + o.drag;  // B = rK K + diag_B
  return h * (o.f - o.g - rK * Kv - diag_B.cwiseProduct(v) - h * Kv);
}

void implicit_euler_system(const LinearizedObject& o, const Eigen::VectorXd& v, double h,
                           const RayleighDamping& damping, Eigen::SparseMatrix<double>* A_out, Eigen::VectorXd& b) {
  const double rK = damping.stiffness_s, rM = damping.mass_per_s;
  b = implicit_euler_rhs(o, o.K * v, v, h, damping);
  if (!A_out) return;
  const Eigen::VectorXd diag_B = rM * o.mass + o.drag;  // B = rK K + diag_B
  Eigen::SparseMatrix<double>& A = *A_out;
  if (A.nonZeros() != o.K.nonZeros() || A.rows() != o.K.rows()) A = o.K;
  else std::copy(o.K.valuePtr(), o.K.valuePtr() + o.K.nonZeros(), A.valuePtr());
  A *= (h * rK + h * h);
  const Eigen::VectorXd diag_A = o.mass + h * diag_B;
  for (Eigen::Index j = 0; j < A.outerSize(); ++j) {
    bool found = false;
    for (Eigen::SparseMatrix<double>::InnerIterator it(A, j); it; ++it)
      if (it.row() == j) {
        it.valueRef() += diag_A(j);
        found = true;
        break;
      }
    if (!found) throw std::logic_error("implicit_euler_system: K must store its diagonal");
  }
}

}  // namespace filogen::deformation
