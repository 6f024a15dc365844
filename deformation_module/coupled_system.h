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
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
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

enum class BodyFactorization {
  /// At every internal step, at its start state: the linearized implicit Euler itself (the
  /// reference of the benchmark).
  per_internal_step,
  /// Once per `integrate` (one global step ΔT), at its start state.
  per_global_step,
  /// Once per run, at the rest state (rest positions, handle springs, the nominal h): the body of
  /// a cell deforms gently (a few % strain), so K(x) ≈ R K(X) Rᵀ with R the best-fit rotation,
  /// and the factor is computed once and read from `factor_cache_dir` by every later step.
  /// Falls back to per_global_step when the mass and drag terms are not negligible (the factor
  /// could not be scaled to other steps).
  per_run,
};

struct CouplingSettings {
  double step_s = 0.5;                   ///< h
  RayleighDamping damping;
  double viscosity_pn_s_per_um2 = 1e-3;  ///< η of the medium (water: 1e-3 Pa·s)
  double tolerance_um = 1e-4;            ///< Gauss–Seidel stops when every predicted violation is below this
  std::int64_t max_iterations = 200;
  /// When the body's implicit-Euler matrix A is factorized. Reusing a factor: the forces stay
  /// exact, only the Jacobian of the step is frozen (a Rosenbrock-W-like implicit Euler), in the
  /// body's best-fit rotated frame and scaled for a shorter step (see step()), so the quasi-static
  /// state reached is the same and the path to it slightly different (the convergence table in
  /// docs/benchmarks/deformation.txt). The compliance W uses the same factor, so the coupling
  /// stays exactly consistent with the step taken.
  BodyFactorization body_factorization = BodyFactorization::per_global_step;
  /// per_run: where the rest-state factor and the bases' rest-state compliance columns are kept
  /// between processes (OUT/cache; none: kept for this object's lifetime only). A file is used
  /// only by the same program (its build ID) for the same inputs it was made from.
  std::optional<std::filesystem::path> factor_cache_dir;
};

/// What one internal step did (worst case over the constraints).
struct CouplingReport {
  std::int64_t iterations = 0;    ///< Gauss–Seidel sweeps
  double residual_um = 0.0;       ///< predicted violation left by Gauss–Seidel
  double violation_um = 0.0;      ///< actual |r − q0| after the step
  double violation_rad = 0.0;     ///< actual angle between base and mapped orientation
  bool converged = true;
  /// Linearization error indicators of the step: the largest change of a beam element's
  /// deformational rotation [rad] and stretch [relative], and the largest body vertex
  /// displacement [µm] relative to the body's translation (its volume-weighted mean velocity · h).
  /// `integrate` shortens h when they are too large.
  double beam_rotation_change_rad = 0.0;
  double beam_stretch_change = 0.0;
  double body_displacement_um = 0.0;
};

/// Where an interval's wall time went [s] (for benchmarks; not written to files, which must be
/// deterministic). The body's factorization and solve run beside the filopodia's element
/// tangents (one loop): body_factorization is their own time, trees the rest of that loop's and
/// the tree factorizations' wall time, so the phases add up to the wall time.
struct PhaseTimes {
  double body_assembly = 0, body_factorization = 0, trees = 0, coupling = 0, update = 0;
  int factorizations = 0, compliance_updates = 0;  ///< of the body matrix; of A_c⁻¹ H_cᵀ
};

/// What `integrate` did over one interval.
struct IntegrationReport {
  PhaseTimes times;
  std::int64_t steps = 0;           ///< accepted internal steps
  std::int64_t rejected_steps = 0;  ///< steps redone shorter
  std::int64_t forced_steps = 0;    ///< steps taken at the smallest h (nominal/4096) beyond the limits
  double smallest_step_s = 1e300;
  double first_step_s = 0.0;        ///< the first accepted step (0 when none was taken)
  std::int64_t max_iterations = 0;  ///< Gauss–Seidel sweeps, worst step
  double max_residual_um = 0.0, max_violation_um = 0.0, max_violation_rad = 0.0;
  bool converged = true;
};

/// Loads at the end of an internal step: `fraction` of the interval is then done; `x` are the
/// body positions at the start of the step. Sets the body forces (3n) and the handle targets.
using LoadFunction =
    std::function<void(double fraction, const Eigen::VectorXd& x, Eigen::VectorXd& body_force, Handle& handle)>;

class CoupledSystem {
 public:
  CoupledSystem(const TetBody& body, Eigen::VectorXd x, Eigen::VectorXd v, std::vector<FilopodiumBody> filopodia,
                const CouplingSettings& settings);
  ~CoupledSystem();

  /// Advances by one step h with the body's external forces `body_force` (3n, pN) and the
  /// handle. Returns what the coupling did.
  CouplingReport step(const Eigen::VectorXd& body_force, const Handle& handle, double h);
  CouplingReport step(const Eigen::VectorXd& body_force, const Handle& handle) {
    return step(body_force, handle, settings().step_s);
  }
  const CouplingSettings& settings() const;

  /// Integrates over `duration_s` with internal steps of the nominal h (settings.step_s),
  /// shortened to end on the interval. Step-size control: a step is redone shorter when it
  /// changed a beam element's deformational rotation by more than 0.5 rad or its stretch by more
  /// than 5%, or moved a body vertex by more than 5% of the body's equivalent radius relative to the
  /// body's translation (which adds no linearization error) — the
  /// linearized implicit step is then far from the nonlinear one (a floppy filopodium swinging
  /// out in one step, a fast turn). The indicators are changes over the step, so they scale like
  /// h (while h is short against the motion; less once it relaxes within the step), and each
  /// next (or retried) step is sized for 0.8 of the limits, between ¼ and 4 times the last, never
  /// above the nominal h. (Sized as if they scaled like h², the steps after a change of the
  /// loads grew only ~2× per step: 14.8 against 12.8 internal steps per phospho-defective frame
  /// for a worst tree-node error after ΔT of 0.113 against 0.092 µm, docs/deformation.md.)
  /// At h = nominal/4096 a step is taken whatever the indicators (counted in forced_steps).
  /// `first_step_s` > 0: the first internal step tried (at most the nominal h), e.g. the first
  /// accepted step of the previous interval. After the tip forces change, filopodia relax within
  /// r_K (stiffness-proportional damping) and the first step must be short; starting at the
  /// nominal h, it was redone 4–6 times per frame on the presets.
  IntegrationReport integrate(double duration_s, const LoadFunction& loads, Handle handle, double first_step_s = 0.0);

  /// The dynamic state, to take a step back (step-size control).
  struct Snapshot {
    Eigen::VectorXd x, v;
    std::vector<BeamState> states;
    std::vector<Eigen::VectorXd> velocities;
  };
  Snapshot snapshot() const;
  void restore(const Snapshot& s);

  const Eigen::VectorXd& body_positions() const;
  const Eigen::VectorXd& body_velocities() const;
  const std::vector<FilopodiumBody>& filopodia() const;
  /// Elastic energy of body and filopodia [pN·µm] and kinetic energy.
  double elastic_energy() const;
  double kinetic_energy() const;
  int body_analyses() const;
  int body_factorizations() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// The 6×12 Jacobian H_c of a mapped base in its tetrahedron at positions x (see above).
Eigen::Matrix<double, 6, 12> base_jacobian(const TetBody& body, const Eigen::VectorXd& x, const MappedBase& base);

}  // namespace filogen::deformation
