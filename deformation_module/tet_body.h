// SPDX-License-Identifier: GPL-3.0-or-later
// The cell body as corotational linear tetrahedra (paper II-B2; Müller & Gross 2004, with the
// inversion handling of Irving, Teran & Fedkiw 2004).
//
// Units: µm, s, pN (1 kPa = 1000 pN/µm²); masses in the consistent unit pN·s²/µm (= 1 mg).
// Sign convention: `internal_forces` returns g = ∂E/∂x, the *elastic gradient*; the elastic
// force on the vertices is −g. `stiffness` returns K ≈ ∂g/∂x (positive semi-definite).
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
};

/// A tetrahedral body with a fixed topology and a rest configuration. Positions are stacked
/// vectors x of size 3n: (x0, y0, z0, x1, ...).
class TetBody {
 public:
  /// Throws InputError naming the tetrahedron (index, vertex indices, signed volume) when a rest
  /// tetrahedron is degenerate (|6V| below 1e-12 · ℓ³ of its longest edge) or negatively oriented,
  /// or when a vertex index is out of range.
  TetBody(std::vector<Eigen::Vector3d> rest_vertices, std::vector<std::array<std::int32_t, 4>> tetrahedra,
          const BodyMaterial& material);

  std::int32_t vertex_count() const;
  std::int32_t tetrahedron_count() const;
  const std::vector<Eigen::Vector3d>& rest_vertices() const;
  const std::vector<std::array<std::int32_t, 4>>& tetrahedra() const;
  Eigen::VectorXd rest_positions() const;  ///< stacked, 3n

  /// Corotated linear energy E(x) = Σ_τ V_τ [μ‖F − R‖² + λ/2 tr²(RᵀF − I)] with F = R S the polar
  /// decomposition (R a proper rotation; for an inverted element the smallest singular value is
  /// negated, so the element is pushed back through inversion).
  double energy(const Eigen::VectorXd& x) const;
  /// g = ∂E/∂x (exact gradient of `energy`), resized to 3n.
  void internal_forces(const Eigen::VectorXd& x, Eigen::VectorXd& g) const;
  /// K = Σ_τ R_τ K0_τ R_τᵀ (the corotational stiffness without the derivative of R: symmetric
  /// positive semi-definite, exact at any rigid motion of the rest shape). `K` keeps one fixed
  /// sparsity pattern (the same on every call, so a symbolic factorization can be reused).
  void stiffness(const Eigen::VectorXd& x, Eigen::SparseMatrix<double>& K) const;
  /// Lumped mass per vertex (density · ¼ of the volume of every incident tetrahedron).
  const std::vector<double>& lumped_volume_um3() const;
  /// Rotation R_τ of tetrahedron `t` at positions x (same polar decomposition as the forces).
  Eigen::Matrix3d rotation(const Eigen::VectorXd& x, std::int32_t t) const;
  /// Number of tetrahedra with det F ≤ 0 at x.
  std::int32_t inverted_count(const Eigen::VectorXd& x) const;
  /// Signed volume of tetrahedron t at x [µm³].
  double volume(const Eigen::VectorXd& x, std::int32_t t) const;

 private:
  struct Impl;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace filogen::deformation
