// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/beam.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SparseLU>
#include <cmath>

#include "common/error.h"
#include "deformation_module/rotation.h"

namespace filogen::deformation {
namespace {

/// Below this rotation angle [rad] the inverse left Jacobian's coefficient of [θ]ₓ² is taken from
/// its series (the closed form cancels: 1/θ² − (1 + cos θ)/(2θ sin θ) → 1/12).
constexpr double kJacobianSeriesAngle = 1e-2;

/// log(Eᵀ F) for rotation matrices E, F: the deformational rotation of a node in the element frame.
Eigen::Vector3d log_relative(const Eigen::Matrix3d& E, const Eigen::Matrix3d& F) {
  const Eigen::Matrix3d M = E.transpose() * F;
  const Eigen::Vector3d w(0.5 * (M(2, 1) - M(1, 2)), 0.5 * (M(0, 2) - M(2, 0)), 0.5 * (M(1, 0) - M(0, 1)));
  const double s2 = w.squaredNorm();
  const double c = 0.5 * (M.trace() - 1.0);
  if (c > 0.0 && s2 < 1e-4) {
    // θ/sin θ as a series in sin²θ: asin(s)/s = 1 + s²/6 + 3s⁴/40 + 5s⁶/112 + 35s⁸/1152.
    return w * (1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * (35.0 / 1152.0)))));
  }
  if (s2 < 1e-20) throw Error(ExitCode::numerical, "beam element folded back on itself (relative node rotation of π)");
  const double s = std::sqrt(s2);
  return w * (std::atan2(s, c) / s);
}

/// β(t) = 1/t² − (1 + cos t)/(2t sin t), J_l⁻¹'s coefficient of [θ]ₓ² (below).
double inverse_left_jacobian_coefficient(double t) {
  const double t2 = t * t;
  return t < kJacobianSeriesAngle ? 1.0 / 12.0 + t2 * (1.0 / 720.0 + t2 / 30240.0)
                                  : 1.0 / t2 - (1.0 + std::cos(t)) / (2.0 * t * std::sin(t));
}

/// J_l⁻¹(θ) = I − ½[θ]ₓ + β(|θ|) [θ]ₓ²: the derivative of log(exp([φ]ₓ) exp([θ]ₓ)) in φ at
/// φ = 0 (the inverse left Jacobian of SO(3)).
Eigen::Matrix3d inverse_left_jacobian(const Eigen::Vector3d& theta) {
  const double beta = inverse_left_jacobian_coefficient(theta.norm());
  const Eigen::Matrix3d T = hat(theta);
  return Eigen::Matrix3d::Identity() - 0.5 * T + beta * (T * T);
}

}  // namespace

Eigen::Matrix<double, 7, 7> natural_stiffness(const BeamElement& e, const BeamMaterial& m) {
  const double r = e.radius_um, L = e.rest_length_um;
  const double A = M_PI * r * r, I = M_PI * r * r * r * r / 4.0, J = 2.0 * I;
  const double E = m.young_modulus_pn_per_um2, G = m.shear_modulus();
  const double phi = 12.0 * E * I / (m.shear_correction() * G * A * L * L);
  const double k1 = E * I * (4.0 + phi) / (L * (1.0 + phi)), k2 = E * I * (2.0 - phi) / (L * (1.0 + phi));
  Eigen::Matrix<double, 7, 7> K = Eigen::Matrix<double, 7, 7>::Zero();
  K(0, 0) = E * A / L;
  K(1, 1) = K(4, 4) = G * J / L;
  K(1, 4) = K(4, 1) = -G * J / L;
  for (int axis : {2, 3}) {
    K(axis, axis) = K(axis + 3, axis + 3) = k1;
    K(axis, axis + 3) = K(axis + 3, axis) = k2;
  }
  return K;
}

namespace {

using Matrix12d = Eigen::Matrix<double, 12, 12>;
using Matrix3x12d = Eigen::Matrix<double, 3, 12>;

/// β'(t)/t for J_l⁻¹'s coefficient β (inverse_left_jacobian_coefficient; series below 0.1 rad,
/// where the closed form cancels to ~1e-9 relative).
double inverse_left_jacobian_slope(double t) {
  const double t2 = t * t;
  if (t < 0.1) return 1.0 / 360.0 + t2 * (1.0 / 7560.0 + t2 / 201600.0);
  const double s = std::sin(0.5 * t);
  return -2.0 / (t2 * t2) + 1.0 / (4.0 * t2 * s * s) + (1.0 + std::cos(t)) / (2.0 * std::sin(t) * t2 * t);
}

/// An element's frame and deformational coordinates at a state, with what their derivatives need.
/// The element frame E = (e1, e2, e3): e1 along the chord, e2 towards the mean q of the nodes'
/// second axes, e3 = e1 × q / |e1 × q|.
struct ElementFrame {
  Eigen::Matrix3d Fa, Fb;  ///< node frames times their rest offsets
  double l = 0, n3 = 0;    ///< chord length, |e1 × q|
  Eigen::Vector3d e1, e2, e3, q;
  Eigen::Matrix3d E;
  Eigen::Vector3d ta, tb;  ///< log(Eᵀ F_a), log(Eᵀ F_b)

  ElementFrame(const BeamElement& e, const BeamState& s)
      : Fa(s.rotation[e.a] * e.rest_offset_a), Fb(s.rotation[e.b] * e.rest_offset_b) {
    const Eigen::Vector3d chord = s.position[e.b] - s.position[e.a];
    l = chord.norm();
    if (l < 1e-12) throw Error(ExitCode::numerical, "beam element collapsed to zero length");
    e1 = chord / l;
    q = 0.5 * (Fa.col(1) + Fb.col(1));
    e3 = e1.cross(q);
    n3 = e3.norm();
    if (n3 < 1e-9) throw Error(ExitCode::numerical, "beam element twisted or bent by 90° within itself");
    e3 /= n3;
    e2 = e3.cross(e1);
    E << e1, e2, e3;
    ta = log_relative(E, Fa);
    tb = log_relative(E, Fb);
  }

  /// W = Eᵀ ∂ω/∂q (3×12, columns x_a, θ_a, x_b, θ_b): the frame's rotation δω in its own axes.
  /// With c the chord, δe_i = δω × e_i, δe1 = (I − e1e1ᵀ)δc/l and e2 = q⊥/|q⊥|:
  ///   δω·e1 = [δq·e3 − (q·e1)(e3·δc)/l] / n3,  δq·e3 = ½[(f_a2 × e3)·δθ_a + (f_b2 × e3)·δθ_b],
  ///   δω·e2 = −e3·δc/l,  δω·e3 = e2·δc/l,
  /// with f_a2, f_b2 the nodes' second axes.
  Matrix3x12d frame_rate() const {
    Matrix3x12d W = Matrix3x12d::Zero();
    Eigen::Matrix3d Wc;  // Eᵀ ∂ω/∂c
    Wc.row(0) = (-q.dot(e1) / (n3 * l)) * e3.transpose();
    Wc.row(1) = (-1.0 / l) * e3.transpose();
    Wc.row(2) = (1.0 / l) * e2.transpose();
    W.block<3, 3>(0, 0) = -Wc;
    W.block<3, 3>(0, 6) = Wc;
    W.block<1, 3>(0, 3) = (0.5 / n3) * Fa.col(1).cross(e3).transpose();
    W.block<1, 3>(0, 9) = (0.5 / n3) * Fb.col(1).cross(e3).transpose();
    return W;
  }

  /// Φ_n = Eᵀ S_n − W: node n's relative rotation Eᵀ F_n is perturbed on the left by Φ_n δq
  /// (S_n selects δθ_n), so ∂θ_n/∂q = J_l⁻¹(θ_n) Φ_n.
  static Matrix3x12d left_perturbation(const Eigen::Matrix3d& E, const Matrix3x12d& W, int node) {
    Matrix3x12d phi = -W;
    phi.block<3, 3>(0, node == 0 ? 3 : 9) += E.transpose();
    return phi;
  }

  /// G = ∂d/∂q (7×12).
  void jacobian(const Matrix3x12d& W, Eigen::Matrix<double, 7, 12>& G) const {
    G.setZero();
    G.block<1, 3>(0, 0) = -e1.transpose();
    G.block<1, 3>(0, 6) = e1.transpose();
    G.middleRows<3>(1) = inverse_left_jacobian(ta) * left_perturbation(E, W, 0);
    G.middleRows<3>(4) = inverse_left_jacobian(tb) * left_perturbation(E, W, 1);
  }

  /// The geometric stiffness ∂(Gᵀ f)/∂q at fixed f (7): the derivative of the gradient of fᵀd
  /// along each DoF's increment (for rotations the left increment, so it is not symmetric; the
  /// caller symmetrizes). With y_n = J_l⁻¹(θ_n)ᵀ f_n the gradient is
  ///   Gᵀ f = f_0 ∇l + Σ_n Φ_nᵀ y_n,  Φ_nᵀ y = S_nᵀ E y − Wᵀ y,
  /// so its derivative is f_0 ∇²l + Σ_n [Φ_nᵀ (∂y_n/∂θ_n) G_n + S_nᵀ ∂(E y_n) − ∂(Wᵀ y_n)] with
  /// ∂(E y) = −[E y]ₓ E W δq and ∂W from the derivatives of e_i, l, n3, q (frame_rate()).
  Matrix12d geometric_stiffness(const Matrix3x12d& W, const Eigen::Matrix<double, 7, 12>& G,
                                const Eigen::Matrix<double, 7, 1>& f) const {
    Matrix12d K = Matrix12d::Zero();
    // f_0 ∇²l: ∇l = (−e1, 0, e1, 0), ∂e1/∂c = (I − e1e1ᵀ)/l.
    const Eigen::Matrix3d P = (Eigen::Matrix3d::Identity() - e1 * e1.transpose()) * (f(0) / l);
    K.block<3, 3>(0, 0) = P;
    K.block<3, 3>(6, 6) = P;
    K.block<3, 3>(0, 6) = -P;
    K.block<3, 3>(6, 0) = -P;
    // Derivatives of the frame's pieces as linear maps of δq (3×12 or 1×12).
    const Matrix3x12d Domega = E * W;  // δω
    const Matrix3x12d De1 = -hat(e1) * Domega, De2 = -hat(e2) * Domega, De3 = -hat(e3) * Domega;
    Matrix3x12d Dc = Matrix3x12d::Zero();
    Dc.block<3, 3>(0, 0) = -Eigen::Matrix3d::Identity();
    Dc.block<3, 3>(0, 6) = Eigen::Matrix3d::Identity();
    const Eigen::Matrix<double, 1, 12> Dl = e1.transpose() * Dc;
    Matrix3x12d Dq = Matrix3x12d::Zero();  // δq = ½(δθ_a × f_a2 + δθ_b × f_b2)
    Dq.block<3, 3>(0, 3) = -0.5 * hat(Fa.col(1));
    Dq.block<3, 3>(0, 9) = -0.5 * hat(Fb.col(1));
    const double qe1 = q.dot(e1), kappa = qe1 / (n3 * l);
    // n3 = |q⊥|, q⊥ = q − (q·e1)e1 = n3 e2: δn3 = e2·δq − (q·e1) e2·δe1, e2·δe1 = e2·δc/l.
    const Eigen::Matrix<double, 1, 12> Dn3 = e2.transpose() * Dq - (qe1 / l) * (e2.transpose() * Dc);
    const Eigen::Matrix<double, 1, 12> Dqe1 = e1.transpose() * Dq + q.transpose() * De1;
    const Eigen::Matrix<double, 1, 12> Dkappa = Dqe1 / (n3 * l) - (kappa / n3) * Dn3 - (kappa / l) * Dl;
    const Eigen::Vector3d fa_e3 = Fa.col(1).cross(e3), fb_e3 = Fb.col(1).cross(e3);
    for (int node = 0; node < 2; ++node) {
      const Eigen::Vector3d& theta = node == 0 ? ta : tb;
      const Eigen::Vector3d fn = f.segment<3>(1 + 3 * node);
      // y = J_l⁻¹(θ)ᵀ f = f + ½ θ × f + β (θ(θ·f) − t² f) and its derivative in θ.
      const double t2 = theta.squaredNorm(), t = std::sqrt(t2);
      const double beta = inverse_left_jacobian_coefficient(t);
      const double tf = theta.dot(fn);
      const Eigen::Vector3d y = fn + 0.5 * theta.cross(fn) + beta * (theta * tf - t2 * fn);
      const Eigen::Matrix3d dy = -0.5 * hat(fn) +
                                 beta * (theta * fn.transpose() + tf * Eigen::Matrix3d::Identity() - 2.0 * fn * theta.transpose()) +
                                 inverse_left_jacobian_slope(t) * (theta * tf - t2 * fn) * theta.transpose();
      const Matrix3x12d phi = left_perturbation(E, W, node);
      // (Small fixed-size products are written lazyProduct: Eigen would run them through its
      // blocked GEMM kernel, whose packing costs more than the product.)
      const Matrix3x12d dyG = dy.lazyProduct(G.middleRows<3>(1 + 3 * node));
      K.noalias() += phi.transpose().lazyProduct(dyG);
      // S_nᵀ ∂(E y): rows of θ_n.
      K.middleRows<3>(node == 0 ? 3 : 9).noalias() -= hat(E * y) * Domega;
      // −∂(Wᵀ y): Wᵀ y has x_b part v = −y0 κ e3 − (y1/l) e3 + (y2/l) e2 (x_a part −v) and θ_a,
      // θ_b parts y0 (f_a2 × e3)/(2 n3), y0 (f_b2 × e3)/(2 n3).
      const Matrix3x12d Dv = -y(0) * (e3 * Dkappa + kappa * De3) - (y(1) / l) * De3 + (y(1) / (l * l)) * e3 * Dl +
                             (y(2) / l) * De2 - (y(2) / (l * l)) * e2 * Dl;
      K.middleRows<3>(0) += Dv;
      K.middleRows<3>(6) -= Dv;
      const double c = y(0) / (2.0 * n3);
      // δ(f_n2 × e3) = (δθ_n × f_n2) × e3 + f_n2 × δe3, the first [e3]ₓ[f_n2]ₓ δθ_n.
      K.middleRows<3>(3) -= c * hat(Fa.col(1)) * De3 - (c / n3) * fa_e3 * Dn3;
      K.middleRows<3>(9) -= c * hat(Fb.col(1)) * De3 - (c / n3) * fb_e3 * Dn3;
      K.block<3, 3>(3, 3) -= c * hat(e3) * hat(Fa.col(1));
      K.block<3, 3>(9, 9) -= c * hat(e3) * hat(Fb.col(1));
    }
    return K;
  }
};

}  // namespace

void element_kinematics(const BeamElement& e, const BeamState& s, Eigen::Matrix<double, 7, 1>& d,
                        Eigen::Matrix<double, 7, 12>* G) {
  const ElementFrame frame(e, s);
  d << frame.l - e.rest_length_um, frame.ta, frame.tb;
  if (G) frame.jacobian(frame.frame_rate(), *G);
}

BeamTree::BeamTree(std::int32_t node_count, std::vector<BeamElement> elements, const BeamMaterial& material)
    : node_count_(node_count), elements_(std::move(elements)), material_(material) {
  std::vector<Eigen::Triplet<double>> t;
  for (const auto& e : elements_) {
    if (e.a < 0 || e.b < 0 || e.a >= node_count || e.b >= node_count || e.a == e.b)
      throw Error(ExitCode::internal, "beam element with invalid nodes");
    if (!(e.rest_length_um > 0.0) || !(e.radius_um > 0.0))
      throw InputError("beam element with rest length " + std::to_string(e.rest_length_um) + " µm and radius " +
                       std::to_string(e.radius_um) + " µm (both must be > 0)");
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) {
        const int ni = i < 6 ? e.a : e.b, nj = j < 6 ? e.a : e.b;
        t.emplace_back(6 * ni + i % 6, 6 * nj + j % 6, 0.0);
      }
  }
  for (int i = 0; i < 6 * node_count; ++i) t.emplace_back(i, i, 0.0);  // keep the diagonal even for lone nodes
  pattern_.resize(6 * node_count, 6 * node_count);
  pattern_.setFromTriplets(t.begin(), t.end());
  pattern_.makeCompressed();
  slots_.resize(elements_.size());
  for (std::size_t k = 0; k < elements_.size(); ++k) {
    const auto& e = elements_[k];
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) {
        const int row = 6 * (i < 6 ? e.a : e.b) + i % 6, column = 6 * (j < 6 ? e.a : e.b) + j % 6;
        const auto* begin = pattern_.innerIndexPtr() + pattern_.outerIndexPtr()[column];
        const auto* end = pattern_.innerIndexPtr() + pattern_.outerIndexPtr()[column + 1];
        const auto* it = std::lower_bound(begin, end, row);
        slots_[k][12 * i + j] = static_cast<std::int32_t>(it - pattern_.innerIndexPtr());
      }
  }
}

double BeamTree::energy(const BeamState& s) const {
  double E = 0.0;
  Eigen::Matrix<double, 7, 1> d;
  for (const auto& e : elements_) {
    element_kinematics(e, s, d, nullptr);
    E += 0.5 * d.dot(natural_stiffness(e, material_) * d);
  }
  return E;
}

void BeamTree::internal_forces(const BeamState& s, Eigen::VectorXd& g) const {
  g.setZero(dof());
  Eigen::Matrix<double, 7, 1> d;
  Eigen::Matrix<double, 7, 12> G;
  for (const auto& e : elements_) {
    element_kinematics(e, s, d, &G);
    const Eigen::Matrix<double, 12, 1> ge = G.transpose() * (natural_stiffness(e, material_) * d);
    g.segment<6>(6 * e.a) += ge.head<6>();
    g.segment<6>(6 * e.b) += ge.tail<6>();
  }
}

void BeamTree::forces_and_stiffness(const BeamState& s, Eigen::VectorXd& g, Eigen::SparseMatrix<double>& K) const {
  std::vector<ElementTangent> tangents(elements_.size());
  for (std::size_t k = 0; k < elements_.size(); ++k) element_tangent(k, s, tangents[k]);
  assemble(tangents, g, K);
}

void BeamTree::element_tangent(std::size_t k, const BeamState& s, ElementTangent& out) const {
  const auto& e = elements_[k];
  const ElementFrame frame(e, s);
  const Matrix3x12d W = frame.frame_rate();
  Eigen::Matrix<double, 7, 12> G;
  frame.jacobian(W, G);
  Eigen::Matrix<double, 7, 1> d;
  d << frame.l - e.rest_length_um, frame.ta, frame.tb;
  const Eigen::Matrix<double, 7, 7> Kn = natural_stiffness(e, material_);
  const Eigen::Matrix<double, 7, 1> fl = Kn * d;
  out.g = G.transpose() * fl;
  Eigen::Matrix<double, 12, 12>& Ke = out.K;
  Ke = G.transpose().lazyProduct(Kn.lazyProduct(G));
  // Geometric part Σ_i (K_n d)_i ∂²d_i/∂q², in closed form (ElementFrame::geometric_stiffness),
  // symmetrized: the derivative along left rotation increments is not symmetric, the Hessian is.
  const Matrix12d Kg = frame.geometric_stiffness(W, G, fl);
  Ke += 0.5 * (Kg + Kg.transpose());
  // Keep the element's tangent positive semi-definite (projected Newton): negative eigenvalues,
  // which the geometric part brings in under compression and large moments, are replaced by
  // their absolute values. Translating the whole element changes no d (the x_a rows and columns
  // of Ke are exactly the negated x_b ones), so Ke = Eᵀ M E with E the orthonormal rows
  // ((x_b − x_a)/√2, θ_a, θ_b) and M its 9×9 block on (x_b, θ_a, θ_b), the x_b rows and columns
  // scaled by √2: Ke and M have the same non-zero eigenvalues, and the projection works on M
  // (project_element_tangent_to_absolute_eigenvalues).
  static constexpr int kFull[9] = {6, 7, 8, 3, 4, 5, 9, 10, 11};
  const double w[9] = {M_SQRT2, M_SQRT2, M_SQRT2, 1, 1, 1, 1, 1, 1};
  Eigen::Matrix<double, 9, 9> M;
  for (int r = 0; r < 9; ++r)
    for (int c = 0; c < 9; ++c) M(r, c) = w[r] * w[c] * Ke(kFull[r], kFull[c]);
  if (project_element_tangent_to_absolute_eigenvalues(M, frame.E, frame.l)) {
    // Ke(i, j) = e_i e_j M(ρ_i, ρ_j): DoF i is row ρ_i of E with the coefficient e_i.
    static constexpr int kReduced[12] = {0, 1, 2, 3, 4, 5, 0, 1, 2, 6, 7, 8};
    const double e[12] = {-M_SQRT1_2, -M_SQRT1_2, -M_SQRT1_2, 1, 1, 1, M_SQRT1_2, M_SQRT1_2, M_SQRT1_2, 1, 1, 1};
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) Ke(i, j) = e[i] * e[j] * M(kReduced[i], kReduced[j]);
  }
}

namespace {
using Matrix9d = Eigen::Matrix<double, 9, 9>;

/// L Lᵀ = S for the symmetric S (its lower triangle; L overwrites it), then X ← S⁻¹ X. False, and
/// X undefined, when S is not positive definite. (Eigen's LLT takes ~3× longer at this size.)
template <int N, int R>
bool cholesky_solve_in_place(Eigen::Matrix<double, N, N>& L, Eigen::Matrix<double, N, R>& X) {
  for (int j = 0; j < N; ++j) {
    double d = L(j, j);
    for (int k = 0; k < j; ++k) d -= L(j, k) * L(j, k);
    if (!(d > 0.0)) return false;
    L(j, j) = std::sqrt(d);
    for (int i = j + 1; i < N; ++i) {
      double v = L(i, j);
      for (int k = 0; k < j; ++k) v -= L(i, k) * L(j, k);
      L(i, j) = v / L(j, j);
    }
  }
  for (int i = 0; i < N; ++i) {  // L Y = X
    for (int k = 0; k < i; ++k) X.row(i) -= L(i, k) * X.row(k);
    X.row(i) /= L(i, i);
  }
  for (int i = N - 1; i >= 0; --i) {  // Lᵀ X = Y
    for (int k = i + 1; k < N; ++k) X.row(i) -= L(k, i) * X.row(k);
    X.row(i) /= L(i, i);
  }
  return true;
}

/// The projection by a full eigen-decomposition (the fallback).
bool project_by_full_eigendecomposition(Matrix9d& M, double threshold) {
  Eigen::SelfAdjointEigenSolver<Matrix9d> eig(M);
  if (!(eig.eigenvalues().minCoeff() < threshold)) return false;
  const Matrix9d scaled_vectors = eig.eigenvectors() * eig.eigenvalues().cwiseAbs().asDiagonal();
  M = scaled_vectors.lazyProduct(eig.eigenvectors().transpose());
  return true;
}
}  // namespace

bool project_element_tangent_to_absolute_eigenvalues(Matrix9d& M, const Eigen::Matrix3d& frame, double chord_um) {
  using Matrix6d = Eigen::Matrix<double, 6, 6>;
  using Matrix3x6d = Eigen::Matrix<double, 3, 6>;
  using Matrix6x3d = Eigen::Matrix<double, 6, 3>;
  const double trace = M.trace();
  const double threshold = -kTangentDefinitenessTolerance * std::abs(trace);
  // Q = [N, N⊥], orthonormal, in closed form from the frame (e1 along the chord c = l e1): N the
  // rigid rotations y(ω) for ω = e1, e2, e3 (mutually orthogonal); N⊥ the vectors (u, p, p) with
  // p = −c × u/(2√2) for u = e1, e2, e3 (orthogonal to every y(ω)) and (0, ω, −ω)/√2.
  const Eigen::Vector3d e1 = frame.col(0), e2 = frame.col(1), e3 = frame.col(2);
  const double l = chord_um, a = chord_um / (2.0 * M_SQRT2);
  const double ny = 1.0 / std::sqrt(0.5 * l * l + 2.0), nu = 1.0 / std::sqrt(1.0 + 2.0 * a * a);
  Matrix9d Q = Matrix9d::Zero();
  auto column = [&Q](int k, double scale, const Eigen::Vector3d& x, const Eigen::Vector3d& ta,
                     const Eigen::Vector3d& tb) {
    Q.col(k) << scale * x, scale * ta, scale * tb;
  };
  const Eigen::Vector3d zero = Eigen::Vector3d::Zero();
  column(0, M_SQRT1_2, zero, e1, e1);
  column(1, ny, -M_SQRT1_2 * l * e3, e2, e2);
  column(2, ny, M_SQRT1_2 * l * e2, e3, e3);
  column(3, 1.0, e1, zero, zero);
  column(4, nu, e2, -a * e3, -a * e3);
  column(5, nu, e3, a * e2, a * e2);
  column(6, M_SQRT1_2, zero, e1, -e1);
  column(7, M_SQRT1_2, zero, e2, -e2);
  column(8, M_SQRT1_2, zero, e3, -e3);
  Matrix9d P = Q.transpose().lazyProduct(M.lazyProduct(Q));
  P = (0.5 * (P + P.transpose())).eval();
  const Eigen::Matrix3d A = P.topLeftCorner<3, 3>();
  const Matrix3x6d B = P.topRightCorner<3, 6>();
  const Matrix6d C = P.bottomRightCorner<6, 6>();
  // T(λ) = A − B (C − λI)⁻¹ Bᵀ and its eigen-decomposition; Z = (C − λI)⁻¹ Bᵀ. `definite`:
  // C − λI is positive definite. (Eigen's closed-form 3×3 decomposition made the Newton
  // iterations below take longer to settle.)
  Matrix6x3d Z;
  auto reduced = [&](double lambda, bool& definite) {
    Matrix6d L = C;
    L.diagonal().array() -= lambda;
    Z = B.transpose();
    definite = cholesky_solve_in_place(L, Z);
    const Eigen::Matrix3d T = A - B.lazyProduct(Z);
    return Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(0.5 * (T + T.transpose()));
  };
  bool definite = false;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> schur = reduced(0.0, definite);
  if (!definite) return project_by_full_eigendecomposition(M, threshold);
  if (!(schur.eigenvalues()(0) < threshold)) return false;  // λ_min(M) ≥ μ_min(A − B C⁻¹Bᵀ)
  const Matrix6x3d Z0 = Z;
  // Each negative eigenvalue by Newton's method on μ_j(T(λ)) − λ, dμ_j/dλ = −|Z y_j|², from
  // λ = 0; converged when an iteration moves λ by this little (its rounding is ~1e-16 · tr M).
  const double settled = 1e-14 * std::abs(trace);
  constexpr int kMaxIterations = 8;
  double lambdas[3];
  Eigen::Matrix<double, 9, 1> vectors[3];
  int found = 0;
  for (int j = 0; j < 3 && schur.eigenvalues()(j) < 0.0; ++j) {
    const Eigen::Vector3d y0 = schur.eigenvectors().col(j);
    double lambda = schur.eigenvalues()(j) / (1.0 + (Z0 * y0).squaredNorm());
    bool converged = false;
    Eigen::Vector3d y;
    for (int it = 0; it < kMaxIterations && !converged; ++it) {
      const auto t = reduced(lambda, definite);
      const double mu = t.eigenvalues()(j);
      y = t.eigenvectors().col(j);
      converged = std::abs(mu - lambda) <= settled;
      lambda = converged ? mu : lambda + (mu - lambda) / (1.0 + (Z * y).squaredNorm());
    }
    if (!converged || !definite || !std::isfinite(lambda)) return project_by_full_eigendecomposition(M, threshold);
    if (!(lambda < 0.0)) continue;
    Eigen::Matrix<double, 9, 1> v;
    v << y, -Z * y;
    vectors[found] = (Q * v).normalized();
    lambdas[found] = lambda;
    ++found;
  }
  if (found == 0 || !(*std::min_element(lambdas, lambdas + found) < threshold)) return false;
  for (int k = 0; k < found; ++k) M.noalias() -= (2.0 * lambdas[k]) * vectors[k] * vectors[k].transpose();
  return true;
}

void BeamTree::assemble(const std::vector<ElementTangent>& tangents, Eigen::VectorXd& g,
                        Eigen::SparseMatrix<double>& K) const {
  g.setZero(dof());
  K = pattern_;
  double* values = K.valuePtr();
  for (std::size_t k = 0; k < elements_.size(); ++k) {
    const auto& e = elements_[k];
    g.segment<6>(6 * e.a) += tangents[k].g.head<6>();
    g.segment<6>(6 * e.b) += tangents[k].g.tail<6>();
    for (int i = 0; i < 12; ++i)
      for (int j = 0; j < 12; ++j) values[slots_[k][12 * i + j]] += tangents[k].K(i, j);
  }
}

void BeamTree::exact_stiffness(const BeamState& s, Eigen::SparseMatrix<double>& K) const {
  K = pattern_;
  double* values = K.valuePtr();
  for (std::size_t k = 0; k < elements_.size(); ++k) {
    const auto& e = elements_[k];
    BeamTree single(node_count_, {e}, material_);
    for (int j = 0; j < 12; ++j) {
      const int node = j < 6 ? e.a : e.b, c = j % 6;
      const double eps = 1e-6 * (c < 3 ? e.rest_length_um : 1.0);  // steps relative to the element
      Eigen::VectorXd gp, gm;
      for (int sign : {+1, -1}) {
        BeamState p = s;
        Eigen::VectorXd dq = Eigen::VectorXd::Zero(dof());
        dq(6 * node + c) = sign * eps;
        apply_increment(p, dq);
        single.internal_forces(p, sign > 0 ? gp : gm);
      }
      const Eigen::VectorXd column = (gp - gm) / (2 * eps);
      for (int i = 0; i < 12; ++i) {
        const int row_node = i < 6 ? e.a : e.b;
        values[slots_[k][12 * i + j]] += column(6 * row_node + i % 6);
      }
    }
  }
  // Symmetrize the difference quotients (the exact Hessian is symmetric).
  const Eigen::SparseMatrix<double> T = K.transpose();
  K = 0.5 * (K + T);
}

Eigen::VectorXd BeamTree::lumped_mass() const {
  Eigen::VectorXd m = Eigen::VectorXd::Zero(dof());
  for (const auto& e : elements_) {
    const double r = e.radius_um, half = 0.5 * e.rest_length_um;
    const double A = M_PI * r * r, Ip = M_PI * r * r * r * r / 2.0;
    for (const int n : {e.a, e.b}) {
      m.segment<3>(6 * n).array() += material_.density * A * half;
      m.segment<3>(6 * n + 3).array() += material_.density * Ip * half;
    }
  }
  return m;
}

Eigen::VectorXd BeamTree::lumped_drag(double eta) const {
  Eigen::VectorXd c = Eigen::VectorXd::Zero(dof());
  for (const auto& e : elements_) {
    const double r = e.radius_um, half = 0.5 * e.rest_length_um;
    for (const int n : {e.a, e.b}) {
      c.segment<3>(6 * n).array() += 4.0 * M_PI * eta * half;
      c.segment<3>(6 * n + 3).array() += 4.0 * M_PI * eta * r * r * half;
    }
  }
  return c;
}

int solve_static(const BeamTree& tree, BeamState& s, const std::vector<bool>& fixed, const Eigen::VectorXd& load,
                 int load_steps, double tolerance) {
  const int n = tree.dof();
  std::vector<int> free_index(n, -1);
  int nf = 0;
  for (int i = 0; i < n; ++i)
    if (!fixed[i]) free_index[i] = nf++;
  int total = 0;
  Eigen::VectorXd g;
  Eigen::SparseMatrix<double> K;
  for (int step = 1; step <= load_steps; ++step) {
    const Eigen::VectorXd f = load * (static_cast<double>(step) / load_steps);
    for (int it = 0;; ++it) {
      tree.internal_forces(s, g);
      Eigen::VectorXd r(nf);
      for (int i = 0; i < n; ++i)
        if (free_index[i] >= 0) r(free_index[i]) = f(i) - g(i);
      if (r.lpNorm<Eigen::Infinity>() < tolerance) break;
      if (it == 50)
        throw Error(ExitCode::numerical, "beam static solve: no convergence in load step " + std::to_string(step) +
                                             " (residual " + std::to_string(r.lpNorm<Eigen::Infinity>()) + " pN)");
      tree.exact_stiffness(s, K);
      std::vector<Eigen::Triplet<double>> t;
      for (int j = 0; j < K.outerSize(); ++j)
        for (Eigen::SparseMatrix<double>::InnerIterator e(K, j); e; ++e)
          if (free_index[e.row()] >= 0 && free_index[e.col()] >= 0)
            t.emplace_back(free_index[e.row()], free_index[e.col()], e.value());
      Eigen::SparseMatrix<double> Kf(nf, nf);
      Kf.setFromTriplets(t.begin(), t.end());
      Eigen::SparseLU<Eigen::SparseMatrix<double>> lu(Kf);
      if (lu.info() != Eigen::Success) throw Error(ExitCode::numerical, "beam static solve: singular stiffness");
      const Eigen::VectorXd dx = lu.solve(r);
      Eigen::VectorXd dq = Eigen::VectorXd::Zero(n);
      for (int i = 0; i < n; ++i)
        if (free_index[i] >= 0) dq(i) = dx(free_index[i]);
      apply_increment(s, dq);
      ++total;
    }
  }
  return total;
}

void apply_increment(BeamState& s, const Eigen::VectorXd& dq) {
  for (std::size_t n = 0; n < s.position.size(); ++n) {
    s.position[n] += dq.segment<3>(6 * n);
    s.rotation[n] = exp_map(dq.segment<3>(6 * n + 3)) * s.rotation[n];
  }
}

}  // namespace filogen::deformation
