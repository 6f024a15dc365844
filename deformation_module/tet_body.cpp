// SPDX-License-Identifier: GPL-3.0-or-later
// Corotational linear tetrahedra (equations in tet_body.h).
#include "deformation_module/tet_body.h"

#include <fmt/format.h>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>

#include "common/error.h"
#include "common/parallel.h"
#include "common/tet_boundary.h"

namespace filogen::deformation {

namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;
using StorageIndex = Eigen::SparseMatrix<double>::StorageIndex;

/// Polar decomposition F = R S of one deformation gradient with inversion handling, and the two
/// invariants the energy needs.
struct Polar {
  Matrix3d R;          ///< proper rotation
  double theta = 0;    ///< tr(RᵀF − I) = Σ σ̂ − 3
  double dev2 = 0;     ///< ‖F − R‖²_F = Σ (σ̂ − 1)²
};

/// Through the SVD (any F; the inverted case of Irving–Teran–Fedkiw).
// GCC 12 reports a false -Wmaybe-uninitialized inside Eigen 3.4's 3×3 JacobiSVD.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
Polar polar_svd(const Matrix3d& F) {
  Eigen::JacobiSVD<Matrix3d, Eigen::NoQRPreconditioner> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Matrix3d U = svd.matrixU();
  const Matrix3d& V = svd.matrixV();
  Vector3d sigma = svd.singularValues();  // descending, ≥ 0
  if (U.determinant() * V.determinant() < 0) {
    U.col(2) = -U.col(2);
    sigma(2) = -sigma(2);
  }
  return {U * V.transpose(), sigma.sum() - 3, (sigma - Vector3d::Ones()).squaredNorm()};
}
#pragma GCC diagnostic pop

/// Cofactor matrix: X⁻ᵀ = cof(X) / det X.
[[gnu::always_inline]] inline Matrix3d cofactor(const Matrix3d& X) {
  Matrix3d C;
  C.col(0) = X.col(1).cross(X.col(2));
  C.col(1) = X.col(2).cross(X.col(0));
  C.col(2) = X.col(0).cross(X.col(1));
  // Column i of det·X⁻ᵀ is row i of det·X⁻¹: the cross product of the other two columns.
  return C;
}

/// For det F > 0 the polar rotation is unique; Higham's Newton iteration X ← ½(γX + X⁻ᵀ/γ) with
/// determinant scaling γ = |det X|^(−1/3) converges quadratically and is ~5× cheaper than the SVD.
/// The scaling only speeds up the iterations far from a rotation: it is used while det X differs
/// from 1 by 1e-2 or more at the start and while an iteration changes X by 1e-2 or more
/// (Higham 1986 §3; a cube root less per iteration, for the ~86 K decompositions of a frame).
/// Falls back to the SVD for det F ≤ 0 or if it has not converged in 30 iterations.
///
/// N decompositions at once, F[0..N) into out[0..N), each lane the same operations as alone
/// (so the results do not depend on N): the lanes' independent dependency chains interleave, and
/// the exit of one Newton loop no longer stalls the next decomposition (4 lanes: 25–30 % less
/// time per tetrahedron than one at a time on the presets' small strains).
template <int N>
void polar_decompositions(const Matrix3d* F, Polar* out) {
  Matrix3d X[N], C[N];
  double det[N];
  bool scaled[N], done[N];
  int active = N;
  for (int l = 0; l < N; ++l) {
    C[l] = cofactor(F[l]);
    det[l] = F[l].col(0).dot(C[l].col(0));
    X[l] = F[l];
    scaled[l] = std::abs(det[l] - 1) >= 1e-2;
    done[l] = !(det[l] > 0);
    if (done[l]) {
      out[l] = polar_svd(F[l]);
      --active;
    }
  }
  for (int it = 0; it < 30 && active > 0; ++it)
    for (int l = 0; l < N; ++l) {
      if (done[l]) continue;
      const double gamma = scaled[l] ? 1 / std::cbrt(det[l]) : 1.0;
      const double inverse = 1.0 / (gamma * det[l]);
      const Matrix3d Xn = 0.5 * (gamma * X[l] + inverse * C[l]);
      const double change = (Xn - X[l]).template lpNorm<Eigen::Infinity>();
      X[l] = Xn;
      scaled[l] = change >= 1e-2;
      if (change < 1e-9) {
        const Matrix3d S = X[l].transpose() * F[l];
        out[l] = {X[l], S.trace() - 3, (F[l] - X[l]).squaredNorm()};
        done[l] = true;
        --active;
        continue;
      }
      C[l] = cofactor(X[l]);
      det[l] = X[l].col(0).dot(C[l].col(0));
    }
  for (int l = 0; l < N; ++l)
    if (!done[l]) out[l] = polar_svd(F[l]);
}

/// One decomposition (polar_decompositions above).
Polar polar_decomposition(const Matrix3d& F) {
  Polar p;
  polar_decompositions<1>(&F, &p);
  return p;
}

}  // namespace

void BodyMaterial::validate() const {
  if (!std::isfinite(young_modulus_pn_per_um2) || young_modulus_pn_per_um2 <= 0)
    throw UsageError(fmt::format("body material: young_modulus = {} pN/µm² (must be > 0)", young_modulus_pn_per_um2));
  if (!std::isfinite(poisson) || poisson <= -1 || poisson >= 0.5)
    throw UsageError(fmt::format("body material: poisson = {} (must be in (-1, 0.5))", poisson));
  if (!std::isfinite(density) || density < 0)
    throw UsageError(fmt::format("body material: density = {} pN·s²/µm⁴ (must be >= 0)", density));
}

double BodyMaterial::lame_mu() const { return young_modulus_pn_per_um2 / (2 * (1 + poisson)); }
double BodyMaterial::lame_lambda() const {
  return young_modulus_pn_per_um2 * poisson / ((1 + poisson) * (1 - 2 * poisson));
}

struct TetBody::Impl {
  std::vector<Vector3d> rest;
  std::vector<std::array<std::int32_t, 4>> tets;
  BodyMaterial material;
  double mu = 0, lambda = 0, kappa = 0;
  bool nodal = false;
  int threads = default_threads();  ///< decompose_all's threads

  std::vector<Matrix3d> dm_inv;                 // D_m⁻¹ per tet
  std::vector<double> rest_volume;              // V_τ
  std::vector<std::array<Vector3d, 4>> grad_n;  // n_a = ∇N_a per tet
  std::vector<double> lumped;                   // V_n

  /// The stiffness's fixed sparsity pattern and where each tetrahedron's blocks go in it: built
  /// on the first assembly (stiffness_pattern()), so a body whose steps only need K·v
  /// (internal_forces_and_stiffness_product with a reused factor) never spends the memory.
  struct Pattern {
    Eigen::SparseMatrix<double> pattern;  // fixed pattern, zero values
    // Offset in the value array of entry (row 3·v_a, column 3·v_b + c): index ((t·4 + a)·4 + b)·3 + c.
    std::vector<StorageIndex> tet_offsets;
    // Nodal averaging only: star of every vertex n (sorted vertices of its incident tets, CSR), the
    // incident tets of n (CSR) with the local star index of each of their 4 vertices, and the value
    // offsets of the 3×3 blocks of all star pairs (|s|² · 3 per vertex, (i·|s| + j)·3 + c).
    std::vector<std::int32_t> star_ptr, star;
    std::vector<std::int32_t> inc_ptr, inc_tet;
    std::vector<std::array<std::int32_t, 4>> inc_local;
    std::vector<std::int64_t> node_off_ptr;
    std::vector<StorageIndex> node_offsets;
  };
  mutable std::once_flag diagonal_bound_once;
  mutable Eigen::VectorXd diagonal_bound;  ///< stiffness_diagonal_lower_bound()
  mutable std::once_flag boundary_once;
  mutable std::vector<std::array<std::int32_t, 3>> boundary;
  mutable std::once_flag pattern_once;
  mutable Pattern lazy_pattern;
  const Pattern& stiffness_pattern() const {
    std::call_once(pattern_once, [this] { lazy_pattern = build_pattern(); });
    return lazy_pattern;
  }
  Pattern build_pattern() const;

  std::int32_t n() const { return static_cast<std::int32_t>(rest.size()); }
  std::int32_t m() const { return static_cast<std::int32_t>(tets.size()); }

  void check_x(const Eigen::VectorXd& x) const {
    if (x.size() != 3 * static_cast<Eigen::Index>(rest.size()))
      throw std::invalid_argument(
          fmt::format("TetBody: positions have size {}, expected 3·{} = {}", x.size(), rest.size(), 3 * rest.size()));
  }

  Matrix3d deformation_gradient(const Eigen::VectorXd& x, std::int32_t t) const {
    const auto& v = tets[t];
    const Vector3d x0 = x.segment<3>(3 * v[0]);
    Matrix3d ds;
    for (int i = 0; i < 3; ++i) ds.col(i) = x.segment<3>(3 * v[i + 1]) - x0;
    return ds * dm_inv[t];
  }

  static constexpr std::int32_t kBlock = 1024;  ///< tets per work item of the loops over tets
  /// then(first, last) for the blocks [first, last) of tets, on all threads.
  template <class F>
  void for_tet_blocks(F&& then) const {
    parallel_for((m() + kBlock - 1) / kBlock, threads, [&](std::int64_t b) {
      const auto first = static_cast<std::int32_t>(b * kBlock);
      then(first, std::min(m(), first + kBlock));
    });
  }

  /// F_τ and its polar decomposition for every tet, then `then(first, last)` on each block of
  /// tets decomposed. On all threads, in blocks of tets (each tet's result depends on it alone).
  template <class Then>
  void decompose_all(const Eigen::VectorXd& x, std::vector<Matrix3d>& Fs, std::vector<Polar>& pol, Then&& then) const {
    Fs.resize(tets.size());
    pol.resize(tets.size());
    for_tet_blocks([&](std::int32_t first, std::int32_t last) {
      for (std::int32_t t = first; t < last; ++t) Fs[t] = deformation_gradient(x, t);
      for (std::int32_t t = first; t < last; t += 4) decompose_group(&Fs[t], &pol[t], std::min<std::int32_t>(4, last - t));
      then(first, last);
    });
  }
  /// The polar decompositions of `lanes` (≤ 4) consecutive tets: four at once, fewer one by one.
  /// Every loop over tets groups them from its block's start, so a tet gets the same bits in all.
  static void decompose_group(const Matrix3d* F, Polar* p, int lanes) {
    if (lanes == 4) polar_decompositions<4>(F, p);
    else
      for (int l = 0; l < lanes; ++l) p[l] = polar_decomposition(F[l]);
  }
  void decompose_all(const Eigen::VectorXd& x, std::vector<Matrix3d>& Fs, std::vector<Polar>& pol) const {
    decompose_all(x, Fs, pol, [](std::int32_t, std::int32_t) {});
  }

  /// θ̄_n from θ_τ.
  std::vector<double> nodal_theta(const std::vector<Polar>& pol) const {
    std::vector<double> th(rest.size(), 0.0);
    for (std::int32_t t = 0; t < m(); ++t) {
      const double w = rest_volume[t] / 4 * pol[t].theta;
      for (int a = 0; a < 4; ++a) th[tets[t][a]] += w;
    }
    for (std::int32_t v = 0; v < n(); ++v)
      if (lumped[v] > 0) th[v] /= lumped[v];
    return th;
  }

  /// Tet t's stress term H = V_τ P D_m⁻ᵀ: its columns are the elastic gradient on vertices 1..3,
  /// vertex 0 gets minus their sum. `th` is the nodal θ̄ (nodal only, else empty).
  Matrix3d force_columns(std::int32_t t, const Matrix3d& F, const Polar& pol, const std::vector<double>& th) const {
    const auto& v = tets[t];
    const double theta = pol.theta;
    const Matrix3d& R = pol.R;
    double c;  // coefficient of R in P
    if (nodal) {
      const double p = kappa * 0.25 * (th[v[0]] + th[v[1]] + th[v[2]] + th[v[3]]);
      c = p - 2 * mu / 3 * theta;
    } else {
      c = lambda * theta;
    }
    const Matrix3d P = 2 * mu * (F - R) + c * R;
    return rest_volume[t] * P * dm_inv[t].transpose();
  }
  /// Tet t's force columns H added into g: column i on vertex i + 1, minus their sum on vertex 0.
  void add_force_columns(std::int32_t t, const Matrix3d& H, Eigen::VectorXd& g) const {
    const auto& v = tets[t];
    g.segment<3>(3 * v[0]) -= H.col(0) + H.col(1) + H.col(2);
    for (int i = 0; i < 3; ++i) g.segment<3>(3 * v[i + 1]) += H.col(i);
  }
  /// g = Σ_τ of the tets' force columns, added in tet order (the same sums on any thread count).
  void scatter_forces(const std::vector<Matrix3d>& H, Eigen::VectorXd& g) const {
    g.setZero(3 * static_cast<Eigen::Index>(rest.size()));
    for (std::int32_t t = 0; t < m(); ++t) add_force_columns(t, H[t], g);
  }
  void forces(const std::vector<Matrix3d>& Fs, const std::vector<Polar>& pol, Eigen::VectorXd& g) const {
    std::vector<double> th;
    if (nodal) th = nodal_theta(pol);
    std::vector<Matrix3d> H(tets.size());
    for_tet_blocks([&](std::int32_t first, std::int32_t last) {
      for (std::int32_t t = first; t < last; ++t) H[t] = force_columns(t, Fs[t], pol[t], th);
    });
    scatter_forces(H, g);
  }

  /// Tet t's terms of K·v at its rotation R_τ (no nodal term): for each of its vertices a,
  /// (K_τ v)_a in kv[a].
  void stiffness_product_terms(std::int32_t t, const Polar& pol, const Eigen::VectorXd& v, std::array<Vector3d, 4>& kv) const {
    const auto& vt = tets[t];
    std::array<Vector3d, 4> mr;
    Matrix3d G = Matrix3d::Zero();
    for (int a = 0; a < 4; ++a) {
      mr[a] = pol.R * grad_n[t][a];
      G.noalias() += v.segment<3>(3 * vt[a]) * mr[a].transpose();
    }
    const double V = rest_volume[t];
    const Matrix3d S = V * (mu * (G + G.transpose()) + lambda * G.trace() * Matrix3d::Identity());
    for (int a = 0; a < 4; ++a) kv[a] = S * mr[a];
  }

  void assemble(const std::vector<Polar>& pol, Eigen::SparseMatrix<double>& K) const {
    const Pattern& P = stiffness_pattern();
    const Eigen::SparseMatrix<double>& pattern = P.pattern;
    bool same = K.rows() == pattern.rows() && K.cols() == pattern.cols() && K.isCompressed() &&
                K.nonZeros() == pattern.nonZeros();
    if (same) {
      same = std::equal(K.outerIndexPtr(), K.outerIndexPtr() + K.outerSize() + 1, pattern.outerIndexPtr()) &&
             std::equal(K.innerIndexPtr(), K.innerIndexPtr() + K.nonZeros(), pattern.innerIndexPtr());
    }
    if (same) {
      std::fill(K.valuePtr(), K.valuePtr() + K.nonZeros(), 0.0);
    } else {
      K = pattern;
    }
    double* val = K.valuePtr();
    const double cvol = nodal ? -2 * mu / 3 : lambda;
    for (std::int32_t t = 0; t < m(); ++t) {
      std::array<Vector3d, 4> mr;
      for (int a = 0; a < 4; ++a) mr[a] = pol[t].R * grad_n[t][a];
      const double V = rest_volume[t];
      const StorageIndex* off = &P.tet_offsets[static_cast<std::size_t>(t) * 48];
      for (int a = 0; a < 4; ++a) {
        for (int b = 0; b < 4; ++b) {
          // block(r, c) = V [μ (m_a·m_b) δ_rc + μ m_b[r] m_a[c] + cvol m_a[r] m_b[c]]
          const double d = V * mu * mr[a].dot(mr[b]);
          for (int c = 0; c < 3; ++c) {
            double* col = val + off[(a * 4 + b) * 3 + c];
            const double sb = V * mu * mr[a][c], sa = V * cvol * mr[b][c];
            for (int r = 0; r < 3; ++r) col[r] += sb * mr[b][r] + sa * mr[a][r];
            col[c] += d;
          }
        }
      }
    }
    if (!nodal) return;
    // Σ_n κ V_n w_n w_nᵀ, w_n[v] = Σ_{τ∋n} (V_τ/4) R_τ n_a / V_n over the star of n.
    std::vector<Vector3d> w;
    for (std::int32_t nd = 0; nd < n(); ++nd) {
      if (lumped[nd] <= 0) continue;
      const std::int32_t s0 = P.star_ptr[nd], ns = P.star_ptr[nd + 1] - s0;
      w.assign(static_cast<std::size_t>(ns), Vector3d::Zero());
      for (std::int32_t k = P.inc_ptr[nd]; k < P.inc_ptr[nd + 1]; ++k) {
        const std::int32_t t = P.inc_tet[k];
        const double s = rest_volume[t] / (4 * lumped[nd]);
        for (int a = 0; a < 4; ++a) w[P.inc_local[k][a]] += s * (pol[t].R * grad_n[t][a]);
      }
      const double cn = kappa * lumped[nd];
      const StorageIndex* off = &P.node_offsets[P.node_off_ptr[nd]];
      for (std::int32_t i = 0; i < ns; ++i) {
        for (std::int32_t j = 0; j < ns; ++j) {
          for (int c = 0; c < 3; ++c) {
            double* col = val + off[(i * ns + j) * 3 + c];
            const double s = cn * w[j][c];
            for (int r = 0; r < 3; ++r) col[r] += s * w[i][r];
          }
        }
      }
    }
  }
};

TetBody::Impl::Pattern TetBody::Impl::build_pattern() const {
  Pattern R;
  const std::int32_t n = this->n(), m = this->m();
  // 1-ring (vertices sharing a tet, plus the vertex itself), sorted.
  std::vector<std::vector<std::int32_t>> ring(n);
  for (std::int32_t v = 0; v < n; ++v) ring[v].push_back(v);
  for (const auto& tv : tets)
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) ring[tv[a]].push_back(tv[b]);
  for (auto& r : ring) {
    std::sort(r.begin(), r.end());
    r.erase(std::unique(r.begin(), r.end()), r.end());
  }
  // Column neighbours of the pattern: the 1-ring, or the union of the 1-rings of the 1-ring.
  std::vector<std::vector<std::int32_t>> cols;
  if (nodal) {
    cols.resize(n);
    for (std::int32_t v = 0; v < n; ++v) {
      for (std::int32_t u : ring[v]) cols[v].insert(cols[v].end(), ring[u].begin(), ring[u].end());
      std::sort(cols[v].begin(), cols[v].end());
      cols[v].erase(std::unique(cols[v].begin(), cols[v].end()), cols[v].end());
    }
  }
  const auto& nb = nodal ? cols : ring;
  std::size_t nnz = 0;
  for (const auto& r : nb) nnz += 9 * r.size();
  if (nnz > static_cast<std::size_t>(std::numeric_limits<StorageIndex>::max()))
    throw InputError(fmt::format("body mesh: stiffness would have {} entries, too many", nnz));
  {
    Eigen::SparseMatrix<double> P(3 * n, 3 * n);
    P.resizeNonZeros(static_cast<Eigen::Index>(nnz));
    StorageIndex* outer = P.outerIndexPtr();
    StorageIndex* inner = P.innerIndexPtr();
    StorageIndex pos = 0;
    for (std::int32_t v = 0; v < n; ++v)
      for (int c = 0; c < 3; ++c) {
        outer[3 * v + c] = pos;
        for (std::int32_t u : nb[v])
          for (int r = 0; r < 3; ++r) inner[pos++] = 3 * u + r;
      }
    outer[3 * n] = pos;
    std::fill(P.valuePtr(), P.valuePtr() + nnz, 0.0);
    R.pattern = std::move(P);
  }
  // Offset of entry (row 3u, column 3v + c).
  auto offset = [&](std::int32_t u, std::int32_t v, int c) {
    const auto& r = nb[v];
    const auto it = std::lower_bound(r.begin(), r.end(), u);
    return static_cast<StorageIndex>(R.pattern.outerIndexPtr()[3 * v + c] + 3 * (it - r.begin()));
  };
  R.tet_offsets.resize(static_cast<std::size_t>(m) * 48);
  for (std::int32_t t = 0; t < m; ++t)
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b)
        for (int c = 0; c < 3; ++c)
          R.tet_offsets[((static_cast<std::size_t>(t) * 4 + a) * 4 + b) * 3 + c] = offset(tets[t][a], tets[t][b], c);

  if (nodal) {
    R.star_ptr.assign(1, 0);
    for (std::int32_t v = 0; v < n; ++v) {
      R.star.insert(R.star.end(), ring[v].begin(), ring[v].end());
      R.star_ptr.push_back(static_cast<std::int32_t>(R.star.size()));
    }
    std::vector<std::int32_t> count(n + 1, 0);
    for (const auto& tv : tets)
      for (int a = 0; a < 4; ++a) ++count[tv[a] + 1];
    for (std::int32_t v = 0; v < n; ++v) count[v + 1] += count[v];
    R.inc_ptr = count;
    R.inc_tet.resize(static_cast<std::size_t>(m) * 4);
    R.inc_local.resize(static_cast<std::size_t>(m) * 4);
    std::vector<std::int32_t> fill(count.begin(), count.end() - 1);
    for (std::int32_t t = 0; t < m; ++t)
      for (int b = 0; b < 4; ++b) {
        const std::int32_t nd = tets[t][b];
        const std::int32_t k = fill[nd]++;
        R.inc_tet[k] = t;
        for (int a = 0; a < 4; ++a) {
          const auto first = R.star.begin() + R.star_ptr[nd], last = R.star.begin() + R.star_ptr[nd + 1];
          R.inc_local[k][a] = static_cast<std::int32_t>(std::lower_bound(first, last, tets[t][a]) - first);
        }
      }
    R.node_off_ptr.assign(1, 0);
    for (std::int32_t nd = 0; nd < n; ++nd) {
      const std::int32_t s0 = R.star_ptr[nd], ns = R.star_ptr[nd + 1] - s0;
      for (std::int32_t i = 0; i < ns; ++i)
        for (std::int32_t j = 0; j < ns; ++j)
          for (int c = 0; c < 3; ++c) R.node_offsets.push_back(offset(R.star[s0 + i], R.star[s0 + j], c));
      R.node_off_ptr.push_back(static_cast<std::int64_t>(R.node_offsets.size()));
    }
  }
  return R;
}

TetBody::TetBody(std::vector<Eigen::Vector3d> rest_vertices, std::vector<std::array<std::int32_t, 4>> tetrahedra,
                 const BodyMaterial& material) {
  material.validate();
  auto impl = std::make_shared<Impl>();
  Impl& I = *impl;
  I.rest = std::move(rest_vertices);
  I.tets = std::move(tetrahedra);
  I.material = material;
  I.mu = material.lame_mu();
  I.lambda = material.lame_lambda();
  I.kappa = I.lambda + 2 * I.mu / 3;
  I.nodal = material.average_nodal_pressure;
  const std::int32_t n = I.n(), m = I.m();
  if (I.rest.size() > static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max() / 3))
    throw InputError(fmt::format("body mesh: {} vertices is too many", I.rest.size()));
  for (std::int32_t v = 0; v < n; ++v)
    if (!I.rest[v].allFinite())
      throw InputError(fmt::format("body mesh: vertex {} has a non-finite coordinate ({}, {}, {})", v, I.rest[v].x(),
                                   I.rest[v].y(), I.rest[v].z()));

  I.dm_inv.resize(m);
  I.rest_volume.resize(m);
  I.grad_n.resize(m);
  I.lumped.assign(n, 0.0);
  for (std::int32_t t = 0; t < m; ++t) {
    const auto& v = I.tets[t];
    for (int a = 0; a < 4; ++a)
      if (v[a] < 0 || v[a] >= n)
        throw InputError(fmt::format("body mesh: tetrahedron {} (vertices {} {} {} {}) refers to vertex {}, "
                                     "outside [0, {})",
                                     t, v[0], v[1], v[2], v[3], v[a], n));
    Matrix3d dm;
    for (int i = 0; i < 3; ++i) dm.col(i) = I.rest[v[i + 1]] - I.rest[v[0]];
    double longest = 0;
    for (int a = 0; a < 4; ++a)
      for (int b = a + 1; b < 4; ++b) longest = std::max(longest, (I.rest[v[a]] - I.rest[v[b]]).norm());
    const double det = dm.determinant();
    const double limit = 1e-12 * longest * longest * longest;
    if (!(std::abs(det) > limit))
      throw InputError(fmt::format("body mesh: tetrahedron {} (vertices {} {} {} {}) is degenerate: volume {:.3g} µm³ "
                                   "(|6V| must be > 1e-12·ℓ³ = {:.3g} µm³, ℓ = {:.3g} µm its longest edge)",
                                   t, v[0], v[1], v[2], v[3], det / 6, limit, longest));
    if (det < 0)
      throw InputError(fmt::format("body mesh: tetrahedron {} (vertices {} {} {} {}) is negatively oriented: "
                                   "volume {:.3g} µm³ (must be > 0; swap two vertices)",
                                   t, v[0], v[1], v[2], v[3], det / 6));
    I.dm_inv[t] = dm.inverse();
    I.rest_volume[t] = det / 6;
    for (int a = 0; a < 3; ++a) I.grad_n[t][a + 1] = I.dm_inv[t].row(a).transpose();
    I.grad_n[t][0] = -(I.grad_n[t][1] + I.grad_n[t][2] + I.grad_n[t][3]);
    for (int a = 0; a < 4; ++a) I.lumped[v[a]] += I.rest_volume[t] / 4;
  }

  impl_ = std::move(impl);
}

std::int32_t TetBody::vertex_count() const { return impl_->n(); }
std::int32_t TetBody::tetrahedron_count() const { return impl_->m(); }
const std::vector<Eigen::Vector3d>& TetBody::rest_vertices() const { return impl_->rest; }
const std::vector<std::array<std::int32_t, 4>>& TetBody::tetrahedra() const { return impl_->tets; }
const std::vector<double>& TetBody::lumped_volume_um3() const { return impl_->lumped; }
const std::vector<std::array<std::int32_t, 3>>& TetBody::boundary_faces() const {
  const Impl& I = *impl_;
  std::call_once(I.boundary_once, [&I] { I.boundary = filogen::boundary_faces(I.tets); });
  return I.boundary;
}
const BodyMaterial& TetBody::material() const { return impl_->material; }

Eigen::VectorXd TetBody::rest_positions() const {
  Eigen::VectorXd x(3 * static_cast<Eigen::Index>(impl_->rest.size()));
  for (std::size_t v = 0; v < impl_->rest.size(); ++v) x.segment<3>(3 * static_cast<Eigen::Index>(v)) = impl_->rest[v];
  return x;
}

double TetBody::rest_volume(std::int32_t t) const {
  if (t < 0 || t >= impl_->m()) throw std::out_of_range(fmt::format("TetBody: tetrahedron {} out of range", t));
  return impl_->rest_volume[t];
}

double TetBody::energy(const Eigen::VectorXd& x) const {
  const Impl& I = *impl_;
  I.check_x(x);
  const double mu = I.mu;
  std::vector<Matrix3d> Fs;
  std::vector<Polar> pol;
  std::vector<double> tet_energy(I.tets.size());
  I.decompose_all(x, Fs, pol, [&](std::int32_t first, std::int32_t last) {
    for (std::int32_t t = first; t < last; ++t) {
      const double theta = pol[t].theta;
      const double dev2 = pol[t].dev2;
      tet_energy[t] = I.nodal ? I.rest_volume[t] * mu * (dev2 - theta * theta / 3)
                              : I.rest_volume[t] * (mu * dev2 + 0.5 * I.lambda * theta * theta);
    }
  });
  double e = 0;
  for (const double et : tet_energy) e += et;  // in tet order, on any thread count
  if (I.nodal) {
    const std::vector<double> th = I.nodal_theta(pol);
    for (std::int32_t v = 0; v < I.n(); ++v) e += I.lumped[v] * 0.5 * I.kappa * th[v] * th[v];
  }
  return e;
}

void TetBody::internal_forces(const Eigen::VectorXd& x, Eigen::VectorXd& g) const {
  const Impl& I = *impl_;
  I.check_x(x);
  std::vector<Matrix3d> Fs;
  std::vector<Polar> pol;
  I.decompose_all(x, Fs, pol);
  I.forces(Fs, pol, g);
}

void TetBody::stiffness(const Eigen::VectorXd& x, Eigen::SparseMatrix<double>& K) const {
  const Impl& I = *impl_;
  I.check_x(x);
  std::vector<Matrix3d> Fs;
  std::vector<Polar> pol;
  I.decompose_all(x, Fs, pol);
  I.assemble(pol, K);
}

void TetBody::internal_forces_and_stiffness(const Eigen::VectorXd& x, Eigen::VectorXd& g,
                                            Eigen::SparseMatrix<double>& K) const {
  const Impl& I = *impl_;
  I.check_x(x);
  std::vector<Matrix3d> Fs;
  std::vector<Polar> pol;
  I.decompose_all(x, Fs, pol);
  I.forces(Fs, pol, g);
  I.assemble(pol, K);
}

void TetBody::internal_forces_and_stiffness_product(const Eigen::VectorXd& x, const Eigen::VectorXd& v,
                                                    Eigen::VectorXd& g, Eigen::VectorXd& Kv) const {
  const Impl& I = *impl_;
  I.check_x(x);
  I.check_x(v);
  if (I.nodal) {  // the nodal-pressure term couples two rings of vertices: assembled
    std::vector<Matrix3d> Fs;
    std::vector<Polar> pol;
    I.decompose_all(x, Fs, pol);
    I.forces(Fs, pol, g);
    Eigen::SparseMatrix<double> K;
    I.assemble(pol, K);
    Kv = K * v;
    return;
  }
  // Each block of tets (for_tet_blocks) adds its tets' terms, in tet order, into sums of its own,
  // four tets at a time with their decompositions (decompose_group); the blocks' sums are then added in block
  // order. The sums depend on the fixed block size only, not on the threads; no per-tet terms are
  // stored (they were ~2 MB written and read again per call).
  const Eigen::Index n3 = 3 * static_cast<Eigen::Index>(I.rest.size());
  const std::int32_t blocks = (I.m() + Impl::kBlock - 1) / Impl::kBlock;
  std::vector<Eigen::VectorXd> g_block(static_cast<std::size_t>(blocks)), Kv_block(static_cast<std::size_t>(blocks));
  const std::vector<double> no_nodal_theta;
  I.for_tet_blocks([&](std::int32_t first, std::int32_t last) {
    Eigen::VectorXd& gb = g_block[static_cast<std::size_t>(first / Impl::kBlock)];
    Eigen::VectorXd& kvb = Kv_block[static_cast<std::size_t>(first / Impl::kBlock)];
    gb.setZero(n3);
    kvb.setZero(n3);
    Matrix3d F[4];
    Polar p[4];
    std::array<Vector3d, 4> kv;
    for (std::int32_t t = first; t < last; t += 4) {
      const int lanes = std::min<std::int32_t>(4, last - t);
      for (int l = 0; l < lanes; ++l) F[l] = I.deformation_gradient(x, t + l);
      Impl::decompose_group(F, p, lanes);
      for (int l = 0; l < lanes; ++l) {
        I.add_force_columns(t + l, I.force_columns(t + l, F[l], p[l], no_nodal_theta), gb);
        I.stiffness_product_terms(t + l, p[l], v, kv);
        for (int a = 0; a < 4; ++a) kvb.segment<3>(3 * I.tets[t + l][a]) += kv[a];
      }
    }
  });
  g.setZero(n3);
  Kv.setZero(n3);
  for (std::int32_t b = 0; b < blocks; ++b) {
    g += g_block[static_cast<std::size_t>(b)];
    Kv += Kv_block[static_cast<std::size_t>(b)];
  }
}

const Eigen::VectorXd& TetBody::stiffness_diagonal_lower_bound() const {
  const Impl& I = *impl_;
  std::call_once(I.diagonal_bound_once, [&I] {
    I.diagonal_bound.setZero(3 * static_cast<Eigen::Index>(I.rest.size()));
    for (std::int32_t t = 0; t < I.m(); ++t)
      for (int a = 0; a < 4; ++a)
        I.diagonal_bound.segment<3>(3 * I.tets[t][a]).array() += I.rest_volume[t] * I.mu * I.grad_n[t][a].squaredNorm();
  });
  return I.diagonal_bound;
}

Eigen::Matrix3d TetBody::rotation(const Eigen::VectorXd& x, std::int32_t t) const {
  const Impl& I = *impl_;
  I.check_x(x);
  if (t < 0 || t >= I.m()) throw std::out_of_range(fmt::format("TetBody: tetrahedron {} out of range", t));
  return polar_decomposition(I.deformation_gradient(x, t)).R;
}

std::int32_t TetBody::inverted_count(const Eigen::VectorXd& x) const {
  const Impl& I = *impl_;
  I.check_x(x);
  std::int32_t count = 0;
  for (std::int32_t t = 0; t < I.m(); ++t)
    if (I.deformation_gradient(x, t).determinant() <= 0) ++count;
  return count;
}

double TetBody::volume(const Eigen::VectorXd& x, std::int32_t t) const {
  const Impl& I = *impl_;
  I.check_x(x);
  if (t < 0 || t >= I.m()) throw std::out_of_range(fmt::format("TetBody: tetrahedron {} out of range", t));
  const auto& v = I.tets[t];
  const Vector3d x0 = x.segment<3>(3 * v[0]);
  Matrix3d ds;
  for (int i = 0; i < 3; ++i) ds.col(i) = x.segment<3>(3 * v[i + 1]) - x0;
  return ds.determinant() / 6;
}

}  // namespace filogen::deformation
