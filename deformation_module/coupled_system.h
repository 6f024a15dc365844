// SPDX-License-Identifier: GPL-3.0-or-later
// The cell body and its filopodia advanced together by one internal step h (paper II-B3):
// free motion of every object (Eqs. 3, 5 with λ = 0), the compliance of the base constraints
// W = H_φ A_φ⁻¹ H_φᵀ + H_c A_c⁻¹ H_cᵀ, Gauss–Seidel for λ (Eq. 6), corrective motion (Eqs. 8, 9).
//
// Choices where the paper is loose (documented here, tested in tests/deformation):
// * λ is a force [pN, pN·µm]; with x = x⁰ + h v the position change it causes is h² A⁻¹ Hᵀ λ, so
//   the violation obeys δ = δ_free − h² W λ (the paper's Eq. 6 writes h, i.e. λ as an impulse).
// * The free motion's rotations are applied only once, after the correction (the orientation
//   update exp([hω]ₓ) is nonlinear in ω). The corrected step is then exactly the solution of the
//   coupled linearized system, however far an almost free filopodium would drift in the free
//   motion alone (its rigid modes are resisted only by the medium's drag).
// * H_c (Eq. 7): the mapped base moves with the barycentric combination of its tetrahedron's
//   vertices and turns with the tetrahedron's least-squares rotation rate
//   ω = J⁻¹ Σ_I (p_I − c) × v_I, J = Σ_I (|p_I − c|² I − (p_I − c)(p_I − c)ᵀ), c the tetrahedron's
//   centroid. Its transpose spreads λ = (F, τ) as f_I = β_I F + (J⁻¹τ) × (p_I − c), which
//   applies exactly F and τ to the body. The paper's Eq. 7 (Δ_I = p_I − r, no J⁻¹) applies a
//   torque −J τ instead: wrong sign and units, so we do not offer it.
// * The mapped base's orientation is R_τ Ω with R_τ the polar rotation of the tetrahedron.
#pragma once
#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

#include "deformation_module/beam.h"
#include "deformation_module/implicit_euler.h"
#include "deformation_module/tet_body.h"

namespace filogen::deformation {

/// Where a filopodium is attached: a point of a body tetrahedron with a fixed relative rotation.
struct MappedBase {
  std::int32_t tetrahedron = 0;
  std::array<double, 4> barycentric{0.25, 0.25, 0.25, 0.25};  ///< β, Σβ = 1
  Eigen::Matrix3d rest_rotation = Eigen::Matrix3d::Identity();  ///< Ω: base frame in the tetrahedron's frame

  Eigen::Vector3d position(const TetBody& body, const Eigen::VectorXd& x) const;
  Eigen::Matrix3d rotation(const TetBody& body, const Eigen::VectorXd& x) const;
};

/// One filopodium as a beam tree, numbered leaves-first: every node's parent has a higher index,
/// so the last node is the base (coupled to the body by `base`) and the implicit-Euler matrix
/// factorizes in this natural order without fill.
struct FilopodiumBody {
  int base_node() const { return tree.node_count() - 1; }
  std::int32_t id = 1;
  BeamTree tree;
  BeamState state;
  Eigen::VectorXd velocity;   ///< 6n: linear [µm/s], angular [rad/s] (spatial)
  Eigen::VectorXd external;   ///< 6n: tip forces [pN] and moments [pN·µm]
  MappedBase base;
  double base_radius_um = 0.25;  ///< turns angular residuals into µm (arc at the surface)
};

/// The moving "handle" through which the trajectory drives the cell (paper II-B4): springs from
/// the vertices near the centroid to targets that move rigidly with the prescribed motion.
struct Handle {
  std::vector<std::int32_t> vertices;
  std::vector<Eigen::Vector3d> targets;  ///< target of each handle vertex at the end of the step [µm]
  double stiffness_pn_per_um = 0.0;      ///< per vertex
};

struct CouplingSettings {
  double step_s = 0.5;                   ///< h
  RayleighDamping damping;
  double viscosity_pn_s_per_um2 = 1e-3;  ///< η of the medium (water: 1e-3 Pa·s)
  double tolerance_um = 1e-4;            ///< Gauss–Seidel stops when every predicted violation is below this
  std::int64_t max_iterations = 200;
};

/// What one internal step did (worst case over the constraints).
struct CouplingReport {
  std::int64_t iterations = 0;    ///< Gauss–Seidel sweeps
  double residual_um = 0.0;       ///< predicted violation left by Gauss–Seidel
  double violation_um = 0.0;      ///< actual |r − q0| after the step
  double violation_rad = 0.0;     ///< actual angle between base and mapped orientation
  bool converged = true;
};

class CoupledSystem {
 public:
  CoupledSystem(const TetBody& body, Eigen::VectorXd x, Eigen::VectorXd v, std::vector<FilopodiumBody> filopodia,
                const CouplingSettings& settings);
  ~CoupledSystem();

  /// Advances by one step h with the body's external forces `body_force` (3n, pN) and the
  /// handle. Returns what the coupling did.
  CouplingReport step(const Eigen::VectorXd& body_force, const Handle& handle);

  const Eigen::VectorXd& body_positions() const;
  const Eigen::VectorXd& body_velocities() const;
  const std::vector<FilopodiumBody>& filopodia() const;
  /// Elastic energy of body and filopodia [pN·µm] and kinetic energy.
  double elastic_energy() const;
  double kinetic_energy() const;
  int body_analyses() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The 6×12 Jacobian H_c of a mapped base in its tetrahedron at positions x (see above).
Eigen::Matrix<double, 6, 12> base_jacobian(const TetBody& body, const Eigen::VectorXd& x, const MappedBase& base);

}  // namespace filogen::deformation
