// SPDX-License-Identifier: GPL-3.0-or-later
// Filopodia as trees of corotational 3D Timoshenko beam elements (paper II-B1).
//
// Units: µm, s, pN; masses in pN·s²/µm (= mg), so water's 1 pg/µm³ is 1e-9.
// Degrees of freedom: 6 per node, (x, y, z, θx, θy, θz): a position and a spatial rotation
// increment, R ← exp([θ]ₓ) R. Generalized forces are ordered the same way (force, moment).
// Sign convention: `BeamTree::internal_forces` returns g = ∂E/∂q (the elastic gradient); the
// elastic force on the nodes is −g. `stiffness` returns K ≈ ∂g/∂q.
//
// Formulation ("natural-mode" corotational beam, after Argyris and Crisfield): each element has
// a frame E whose first axis is the chord x_b − x_a and whose second axis follows the mean of the
// two nodes' second axes. The element's deformational coordinates are the stretch
// u = |x_b − x_a| − L0 and the rotations θ_a = log(Eᵀ R_a Q_a), θ_b = log(Eᵀ R_b Q_b) of the nodes
// relative to that frame (Q_a, Q_b are the constant rest offsets of the element frame in each
// node's frame: identity along a straight branch, the branching rotation at a branch point). The
// energy is ½ dᵀ K_n d with the natural Timoshenko stiffness K_n (7×7, below), so every rigid
// motion costs exactly nothing and the response to small loads is the linear Timoshenko element's
// (nodally exact for end loads, any element count). Large rotations are exact in the kinematics.
//
// The internal force is the exact gradient Gᵀ K_n d, G = ∂d/∂q in closed form (the frame's
// rotation rate and the inverse left Jacobian of SO(3), element_kinematics). The stiffness for
// the implicit step is the exact Hessian, material part Gᵀ K_n G plus geometric part
// Σ_i (K_n d)_i ∂²d_i/∂q², also in closed form (both checked against central differences in
// tests/deformation/test_beam.cpp), made positive semi-definite per element by taking the
// absolute value of its negative eigenvalues (from compression or large end moments). Clamping
// them to zero instead leaves directions held only by the medium's drag, along which a step can
// fling the filopodium (363 internal steps at the smallest h in one phospho-defective frame,
// against 36 with absolute values). Without the
// geometric part a floppy filopodium (P L²/EI ≫ 1, the presets' regime) makes the linearized
// implicit step oscillate: 219 internal steps instead of 14 to settle one ΔT in
// CoupledSystemHardCases.HugeStepsAreStable.
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <cstdint>
#include <vector>

namespace filogen::deformation {

/// Table I: E_φ, ν_φ, plus density and the drag of the surrounding medium.
struct BeamMaterial {
  double young_modulus_pn_per_um2 = 1e3;  ///< E_φ (1 kPa = 1000 pN/µm²)
  double poisson = 0.45;                  ///< ν_φ
  double density = 1e-9;                  ///< [pN·s²/µm⁴] (1 pg/µm³)
  double shear_modulus() const { return young_modulus_pn_per_um2 / (2.0 * (1.0 + poisson)); }
  /// Shear correction factor of a circular section, κ = 6(1+ν)/(7+6ν) (Cowper 1966).
  double shear_correction() const { return 6.0 * (1.0 + poisson) / (7.0 + 6.0 * poisson); }
};

/// One beam element between nodes a and b (indices into the tree's nodes).
struct BeamElement {
  std::int32_t a = 0, b = 1;
  double radius_um = 0.1;       ///< circular section: A = πr², I = πr⁴/4, J = 2I
  double rest_length_um = 1.0;  ///< L0
  Eigen::Matrix3d rest_offset_a = Eigen::Matrix3d::Identity();  ///< Q_a: element rest frame in node a's frame
  Eigen::Matrix3d rest_offset_b = Eigen::Matrix3d::Identity();  ///< Q_b
};

/// Natural stiffness K_n (7×7) of an element, coordinates (u, θa_x, θa_y, θa_z, θb_x, θb_y, θb_z):
/// axial EA/L, torsion GJ/L on θb_x − θa_x, and per bending plane the Timoshenko block
/// EI/(L(1+Φ)) [[4+Φ, 2−Φ], [2−Φ, 4+Φ]] with Φ = 12 EI / (κ G A L²).
Eigen::Matrix<double, 7, 7> natural_stiffness(const BeamElement& e, const BeamMaterial& m);

/// The state of a tree: node positions [µm] and rotations (node frame → world).
struct BeamState {
  std::vector<Eigen::Vector3d> position;
  std::vector<Eigen::Matrix3d> rotation;
};

/// Deformational coordinates d (7) of element `e` and their Jacobian G = ∂d/∂q (7×12, columns
/// (x_a, θ_a, x_b, θ_b)). Throws Error(numerical) when the element is folded back on itself
/// (a relative rotation of π or a zero-length chord).
void element_kinematics(const BeamElement& e, const BeamState& s, Eigen::Matrix<double, 7, 1>& d,
                        Eigen::Matrix<double, 7, 12>* G);

/// A tree of beam elements; elements may be in any order. The stiffness pattern is fixed at
/// construction.
/// The |λ| projection of an element's reduced tangent M (9×9, symmetric: the element stiffness on
/// the coordinates (x_b − x_a)/√2, θ_a, θ_b left after removing its exact translation null space,
/// see BeamTree::element_tangent): M becomes V|Λ|Vᵀ when its smallest eigenvalue is below
/// −kTangentDefinitenessTolerance · tr M, and is left as it is otherwise. Returns whether it changed.
///
/// M's three rigid rotations y(ω) = (ω × c/√2, ω, ω), c = x_b − x_a the chord [µm], are exactly in
/// the null space of its material part, so its negative eigenvalues (1–2 for nearly every element
/// of a filopodium under the tip force, most below 1e-4 of the trace) come from the geometric
/// part acting on them. In an orthonormal basis [N, N⊥] with N spanning the rigid rotations,
/// M = [[A, B], [Bᵀ, C]] with C the positive definite rest; by Haynsworth's inertia theorem M has
/// as many negative eigenvalues as A − B C⁻¹ Bᵀ, and each, λ < 0 < spec C, is a fixed point of
/// λ = μ_j(A − B (C − λI)⁻¹ Bᵀ) (a 3×3 eigenvalue; the iteration contracts by ~‖B‖²/λ_min(C)²,
/// 2–3 iterations), with eigenvector [y; −(C − λI)⁻¹ Bᵀ y]. M then gains 2|λ| v vᵀ for each.
/// This takes ~1 µs against ~4 µs for the full 9×9 eigen-decomposition, which remains the
/// fallback when C is not positive definite or the iteration does not settle.
bool project_element_tangent_to_absolute_eigenvalues(Eigen::Matrix<double, 9, 9>& M, const Eigen::Matrix3d& frame,
                                                     double chord_um);
/// Relative to tr M: eigenvalues above −this · tr M are left as they are (rounding).
inline constexpr double kTangentDefinitenessTolerance = 1e-10;

class BeamTree {
 public:
  BeamTree() = default;
  BeamTree(std::int32_t node_count, std::vector<BeamElement> elements, const BeamMaterial& material);

  std::int32_t node_count() const { return node_count_; }
  std::int32_t dof() const { return 6 * node_count_; }
  const std::vector<BeamElement>& elements() const { return elements_; }
  const BeamMaterial& material() const { return material_; }

  double energy(const BeamState& s) const;
  /// g = ∂E/∂q (size 6n).
  void internal_forces(const BeamState& s, Eigen::VectorXd& g) const;
  /// g and the element-wise PSD-projected exact stiffness (6n × 6n, full symmetric, fixed
  /// pattern), see the file comment: element_tangent for every element, then assemble.
  void forces_and_stiffness(const BeamState& s, Eigen::VectorXd& g, Eigen::SparseMatrix<double>& K) const;
  /// One element's share of forces_and_stiffness: its gradient and its PSD-projected stiffness
  /// in the element's DoFs (x_a, θ_a, x_b, θ_b).
  struct ElementTangent {
    Eigen::Matrix<double, 12, 1> g;
    Eigen::Matrix<double, 12, 12> K;
  };
  /// The tangent of element `k` at state s. Elements are independent: they may be computed on
  /// any threads, in any order.
  void element_tangent(std::size_t k, const BeamState& s, ElementTangent& out) const;
  /// g and K (as forces_and_stiffness) from the tangents of all elements, added in element order.
  void assemble(const std::vector<ElementTangent>& tangents, Eigen::VectorXd& g, Eigen::SparseMatrix<double>& K) const;
  /// The exact Hessian of the energy by central differences of the exact gradient (12 gradient
  /// evaluations per element; for tests and static reference solutions, not for time stepping).
  void exact_stiffness(const BeamState& s, Eigen::SparseMatrix<double>& K) const;
  /// Lumped translational mass and rotational inertia (isotropic ρ·I_p per unit length) per
  /// node, as a diagonal of size 6n.
  Eigen::VectorXd lumped_mass() const;
  /// Lumped viscous drag of a cylinder in a medium of viscosity η [pN·s/µm²]: 4πη per unit
  /// length for translation (slender-body order of magnitude) and 4πη r² per unit length for
  /// rotation (rotating cylinder), as a diagonal of size 6n [pN·s/µm, pN·µm·s].
  Eigen::VectorXd lumped_drag(double viscosity_pn_s_per_um2) const;

 private:
  std::int32_t node_count_ = 0;
  std::vector<BeamElement> elements_;
  BeamMaterial material_;
  Eigen::SparseMatrix<double> pattern_;
  std::vector<std::array<std::int32_t, 144>> slots_;  ///< per element, value index of each 12×12 entry
};

/// Static equilibrium g(q) = load by Newton's method with the exact stiffness, the load applied
/// in `load_steps` equal increments; DoFs with fixed[i] keep their value. Loads are constant
/// spatial forces and moments (6n). For tests and reference solutions. Returns the Newton
/// iterations used in total; throws Error(numerical) when a load step does not converge.
int solve_static(const BeamTree& tree, BeamState& s, const std::vector<bool>& fixed, const Eigen::VectorXd& load,
                 int load_steps, double force_tolerance_pn);

/// Applies the increment dq (6n: translations, spatial rotation vectors) to a state.
void apply_increment(BeamState& s, const Eigen::VectorXd& dq);

}  // namespace filogen::deformation
