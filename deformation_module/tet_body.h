// SPDX-License-Identifier: GPL-3.0-or-later
// The cell body as corotational linear tetrahedra (paper II-B2; Müller & Gross 2004, with the
// inversion handling of Irving, Teran & Fedkiw 2004).
//
// Units: µm, s, pN (1 kPa = 1000 pN/µm²); masses in the consistent unit pN·s²/µm (= 1 mg).
// Sign convention: `internal_forces` returns g = ∂E/∂x, the *elastic gradient*; the elastic
// force on the vertices is −g. `stiffness` returns K ≈ ∂g/∂x (positive semi-definite).
//
// Per tetrahedron τ with rest vertices X0..X3 and current x0..x3:
//   D_m = [X1−X0, X2−X0, X3−X0] (rest, V_τ = det D_m / 6 > 0),  D_s = [x1−x0, x2−x0, x3−x0],
//   F = D_s D_m⁻¹ = U Σ̂ Vᵀ (SVD; if det U det V < 0 the smallest singular value and its column of U
//   are negated, Irving–Teran–Fedkiw 2004), R = U Vᵀ (det R = +1), S = Rᵀ F = V Σ̂ Vᵀ,
//   θ = tr(S − I) = Σ σ̂_i − 3 (linearised volume change),
//   Ψ = μ‖F − R‖²_F + (λ/2) θ²  [pN/µm²],  P = ∂Ψ/∂F = 2μ(F − R) + λ θ R,
//   gradients [g1 g2 g3] = V_τ P D_m⁻ᵀ, g0 = −(g1 + g2 + g3),
// with the Lamé constants μ = E/(2(1+ν)), λ = Eν/((1+ν)(1−2ν)). For det F > 0 (where the polar
// rotation is unique) R is computed by Higham's determinant-scaled Newton iteration
// X ← ½(γX + X⁻ᵀ/γ), converged to rounding; the SVD is used only for det F ≤ 0. Energy and
// gradient use the invariants ‖F − R‖² = Σ(σ̂_i − 1)² and θ, so an inverted element has finite
// energy, and its forces push it back through inversion.
// Rest shape-function gradients n_a = ∇N_a (rows of D_m⁻¹; n0 = −n1 − n2 − n3) give the linear
// stiffness blocks K0_ab = V_τ [μ (n_a·n_b) I + μ n_b n_aᵀ + λ n_a n_bᵀ] (= V Bᵀ C B), and the
// corotated blocks R K0_ab Rᵀ use m_a = R n_a in place of n_a.
//
// Optional nodal-averaged volumetric strain (BodyMaterial::average_nodal_pressure; the linear-tet
// "average nodal pressure" element of Bonet & Burton 1998): the energy is split into a deviatoric
// part per tetrahedron and a volumetric part per vertex,
//   E = Σ_τ V_τ μ (‖F − R‖² − θ_τ²/3) + Σ_n V_n (κ/2) θ̄_n²,  κ = λ + 2μ/3 (bulk modulus),
//   V_n = Σ_{τ∋n} V_τ/4 (lumped volume),  θ̄_n = Σ_{τ∋n} (V_τ/4) θ_τ / V_n,
// whose exact gradient is the one above with λθ_τ replaced by p_τ − (2μ/3)θ_τ, p_τ = κ·mean_{n∈τ} θ̄_n.
// Its stiffness: per tet the blocks with λ replaced by −2μ/3 (deviatoric), plus Σ_n κ V_n w_n w_nᵀ
// with w_n = ∂θ̄_n/∂x ≈ Σ_{τ∋n} (V_τ/4V_n) [R_τ n_a at vertex a of τ] (exact at rest and rigid motions).
// It removes most of the volumetric locking of linear tetrahedra as ν → 0.5 (test
// TetBody.CantileverLockingReport) at the price of a denser stiffness (vertex pairs two rings apart).
#pragma once
#include <Eigen/Core>
#include <Eigen/SparseCore>
#include <array>
#include <cstdint>
#include <memory>
#include <vector>

namespace filogen::deformation {

/// Material of the body (Table I: E_c, ν_c).
struct BodyMaterial {
  double young_modulus_pn_per_um2 = 50e3;  ///< E_c
  double poisson = 0.4;                    ///< ν_c, in (−1, 0.5)
  double density = 1e-9;                   ///< mass density [pN·s²/µm⁴] (water: 1 pg/µm³ = 1e-9)
  /// Volumetric energy on nodal-averaged strain (see the file comment) instead of per tetrahedron:
  /// far less locking for ν near 0.5; the stiffness then couples vertices up to two rings apart.
  bool average_nodal_pressure = false;

  /// Throws UsageError unless E > 0, −1 < ν < 0.5 and density ≥ 0 (all finite).
  void validate() const;
  double lame_mu() const;      ///< μ = E/(2(1+ν)) [pN/µm²]
  double lame_lambda() const;  ///< λ = Eν/((1+ν)(1−2ν)) [pN/µm²]
};

/// A tetrahedral body with a fixed topology and a rest configuration. Positions are stacked
/// vectors x of size 3n: (x0, y0, z0, x1, ...).
class TetBody {
 public:
  /// Throws InputError naming the tetrahedron (index, vertex indices, signed volume) when a rest
  /// tetrahedron is degenerate (|6V| below 1e-12 · ℓ³ of its longest edge) or negatively oriented,
  /// or when a vertex index is out of range; InputError for a non-finite vertex coordinate;
  /// UsageError from material.validate(). The stiffness pattern (O(m) memory) is built on the
  /// first assembly.
  /// Vertices in no tetrahedron are allowed (zero gradient, zero lumped volume, a zero diagonal block).
  TetBody(std::vector<Eigen::Vector3d> rest_vertices, std::vector<std::array<std::int32_t, 4>> tetrahedra,
          const BodyMaterial& material);

  std::int32_t vertex_count() const;
  std::int32_t tetrahedron_count() const;
  const std::vector<Eigen::Vector3d>& rest_vertices() const;
  const std::vector<std::array<std::int32_t, 4>>& tetrahedra() const;
  /// The boundary triangles (common/tet_boundary.h boundary_faces), found on the first call and
  /// kept: every copy of this body shares them.
  const std::vector<std::array<std::int32_t, 3>>& boundary_faces() const;
  Eigen::VectorXd rest_positions() const;  ///< stacked, 3n

  /// Corotated linear energy E(x) = Σ_τ V_τ [μ‖F − R‖² + λ/2 tr²(RᵀF − I)] with F = R S the polar
  /// decomposition (R a proper rotation; for an inverted element the smallest singular value is
  /// negated, so the element is pushed back through inversion).
  double energy(const Eigen::VectorXd& x) const;
  /// g = ∂E/∂x (exact gradient of `energy`) [pN], resized to 3n. x must have size 3n
  /// (std::invalid_argument otherwise, as in every function taking x).
  void internal_forces(const Eigen::VectorXd& x, Eigen::VectorXd& g) const;
  /// K = Σ_τ R_τ K0_τ R_τᵀ (the corotational stiffness without the derivative of R: symmetric
  /// positive semi-definite, exact at any rigid motion of the rest shape). `K` keeps one fixed
  /// sparsity pattern (the same on every call, so a symbolic factorization can be reused):
  /// 3n × 3n, compressed column storage, both triangles stored, every 3×3 block of a vertex pair
  /// sharing a tetrahedron (two rings with average_nodal_pressure) plus all diagonal blocks.
  /// If K already has exactly this pattern only its values are overwritten, otherwise it is
  /// replaced by a copy of the pattern. The relative error against ∂g/∂x is O(strain).
  void stiffness(const Eigen::VectorXd& x, Eigen::SparseMatrix<double>& K) const;
  /// Lumped rest volume per vertex [µm³]: ¼ of the rest volume of every incident tetrahedron
  /// (the lumped mass is material().density times this). Sums to the mesh volume.
  const std::vector<double>& lumped_volume_um3() const;
  /// Rotation R_τ of tetrahedron `t` at positions x (same polar decomposition as the forces).
  Eigen::Matrix3d rotation(const Eigen::VectorXd& x, std::int32_t t) const;
  /// Number of tetrahedra with det F ≤ 0 at x.
  std::int32_t inverted_count(const Eigen::VectorXd& x) const;
  /// Signed volume of tetrahedron t at x [µm³].
  double volume(const Eigen::VectorXd& x, std::int32_t t) const;

  /// g and K of one configuration with one polar decomposition per tetrahedron (the same values
  /// as `internal_forces` and `stiffness`, cheaper than calling both).
  void internal_forces_and_stiffness(const Eigen::VectorXd& x, Eigen::VectorXd& g,
                                     Eigen::SparseMatrix<double>& K) const;
  /// g and the product K·v at x without assembling K (the same values as
  /// `internal_forces_and_stiffness` followed by K·v, up to round-off): per tetrahedron, with
  /// m_a = R_τ ∇N_a and G = Σ_b v_b m_bᵀ, (K v)_a = V_τ [μ (G + Gᵀ) m_a + c tr(G) m_a] (c = λ;
  /// −2μ/3 plus the nodal-pressure term with average_nodal_pressure, which is assembled). What
  /// an internal step needs when it reuses a factorization: ~5x cheaper than the assembly.
  void internal_forces_and_stiffness_product(const Eigen::VectorXd& x, const Eigen::VectorXd& v, Eigen::VectorXd& g,
                                             Eigen::VectorXd& Kv) const;
  /// A lower bound of every diagonal entry of K at any positions (3n): K's diagonal block of
  /// vertex a in tetrahedron τ is V_τ [μ |m_a|² I + (μ + c) m_a m_aᵀ] with m_a = R_τ ∇N_a and
  /// μ + c > 0, whose smallest eigenvalue V_τ μ |∇N_a|² no rotation changes; the blocks add up.
  const Eigen::VectorXd& stiffness_diagonal_lower_bound() const;
  /// Rest volume V_τ of tetrahedron t [µm³] (> 0).
  double rest_volume(std::int32_t t) const;
  const BodyMaterial& material() const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace filogen::deformation
