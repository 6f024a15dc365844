// SPDX-License-Identifier: GPL-3.0-or-later
// The linearized implicit-Euler step of one elastic object (paper Eqs. 3 and 5).
//
// Sign conventions (the paper writes A = M − hB − h²K with K = ∂f/∂x, the derivative of the
// *force*; we use the elastic gradient g = ∂E/∂x and K = ∂g/∂x, positive semi-definite):
//   M (v¹ − v⁰) = h [ f − g(x⁰) − K (x¹ − x⁰) − B v¹ ],   x¹ = x⁰ + h v¹,
// so with dv = v¹ − v⁰
//   A dv = b,   A = M + h B + h² K,   b = h (f − g − B v⁰ − h K v⁰),
// and B = r_K K + r_M M + D: Rayleigh damping (r_K ≥ 0 [s], r_M ≥ 0 [1/s], both *reduce*
// motion) plus the viscous drag D of the medium (diagonal). Constraint forces enter b as
// + h Hᵀλ (coupling.h).
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <stdexcept>

namespace filogen::deformation {

struct RayleighDamping {
  double stiffness_s = 0.0;   ///< r_K
  double mass_per_s = 0.0;    ///< r_M
};

/// An object linearized at the start of an internal step.
struct LinearizedObject {
  Eigen::VectorXd mass;              ///< diagonal of M (lumped)
  Eigen::VectorXd drag;              ///< diagonal of D
  Eigen::SparseMatrix<double> K;     ///< stiffness ∂g/∂x (symmetric, compressed)
  Eigen::VectorXd g;                 ///< elastic gradient at x⁰
  Eigen::VectorXd f;                 ///< external forces
};

/// b of the step above from the product K·v (`Kv`) instead of o.K, which is not read: for a
/// step that reuses a factorization and computes K·v without assembling K.
Eigen::VectorXd implicit_euler_rhs(const LinearizedObject& o, const Eigen::VectorXd& Kv, const Eigen::VectorXd& v,
                                   double h, const RayleighDamping& damping);
/// Forms b and, unless A is null, A of the step above. A keeps K's sparsity pattern (K must
/// hold its diagonal).
void implicit_euler_system(const LinearizedObject& o, const Eigen::VectorXd& v, double h,
                           const RayleighDamping& damping, Eigen::SparseMatrix<double>* A, Eigen::VectorXd& b);

}  // namespace filogen::deformation
