// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/coupled_system.h"

#include <Eigen/Cholesky>
#include <fmt/format.h>
#include <suitesparse/cholmod.h>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <future>
#include <memory>
#include <set>
#include <system_error>

#include "common/build_id.h"
#include "common/atomic_file.h"
#include "common/error.h"
#include "common/sha256.h"
#include "common/log.h"
#include "common/parallel.h"
#include "deformation_module/loads.h"
#include "deformation_module/rotation.h"
#include "deformation_module/sparse_cholesky.h"

namespace filogen::deformation {

Eigen::Vector3d MappedBase::position(const TetBody& body, const Eigen::VectorXd& x) const {
  const auto& t = body.tetrahedra()[tetrahedron];
  Eigen::Vector3d r = Eigen::Vector3d::Zero();
  for (int i = 0; i < 4; ++i) r += barycentric[i] * x.segment<3>(3 * t[i]);
  return r;
}

Eigen::Matrix3d MappedBase::rotation(const TetBody& body, const Eigen::VectorXd& x) const {
  return body.rotation(x, tetrahedron) * rest_rotation;
}

Eigen::Matrix<double, 6, 12> base_jacobian(const TetBody& body, const Eigen::VectorXd& x, const MappedBase& base) {
  const auto& t = body.tetrahedra()[base.tetrahedron];
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (int i = 0; i < 4; ++i) c += 0.25 * x.segment<3>(3 * t[i]);
  Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
  std::array<Eigen::Vector3d, 4> d;
  for (int i = 0; i < 4; ++i) {
    d[i] = x.segment<3>(3 * t[i]) - c;
    J += d[i].squaredNorm() * Eigen::Matrix3d::Identity() - d[i] * d[i].transpose();
  }
  const Eigen::Matrix3d Jinv = J.inverse();
  Eigen::Matrix<double, 6, 12> H;
  for (int i = 0; i < 4; ++i) {
    H.block<3, 3>(0, 3 * i) = base.barycentric[i] * Eigen::Matrix3d::Identity();
    H.block<3, 3>(3, 3 * i) = Jinv * hat(d[i]);
  }
  return H;
}

namespace {

constexpr double kComplianceRefreshRad = 0.05;
/// Largest ratio of the mass and drag terms to the stiffness terms on the diagonal of the body's
/// implicit-Euler matrix for which a factor is reused for another h by scaling.
constexpr double kNegligibleInertia = 1e-6;

/// v_i ← R v_i for every 3-block of v.
Eigen::VectorXd rotate_blocks(const Eigen::Matrix3d& R, Eigen::VectorXd v) {
  for (Eigen::Index i = 0; i < v.size(); i += 3) v.segment<3>(i) = R * v.segment<3>(i).eval();
  return v;
}

/// 6-vector violation δ = (r − q0, log(R_r R_q0ᵀ)).
Eigen::Matrix<double, 6, 1> violation(const Eigen::Vector3d& r, const Eigen::Matrix3d& Rr, const Eigen::Vector3d& q0,
                                      const Eigen::Matrix3d& R0) {
  Eigen::Matrix<double, 6, 1> d;
  d.head<3>() = r - q0;
  d.tail<3>() = log_map(Rr * R0.transpose());
  return d;
}

/// The handle's springs to their targets at the end of the step, on the body at `x`: their
/// gradient g += k (x − T) on every handle vertex, and their stiffness k I given to
/// add_stiffness(dof, k) for each of the vertex's three DoFs.
template <class AddStiffness>
void add_handle_springs(const Handle& handle, const Eigen::VectorXd& x, Eigen::VectorXd& g, AddStiffness&& add_stiffness) {
  for (std::size_t i = 0; i < handle.vertices.size(); ++i) {
    const int vtx = handle.vertices[i];
    g.segment<3>(3 * vtx) += handle.stiffness_pn_per_um * (x.segment<3>(3 * vtx) - handle.targets[i]);
    for (int c = 0; c < 3; ++c) add_stiffness(3 * vtx + c, handle.stiffness_pn_per_um);
  }
}
/// The same into an assembled object: K += k I.
void add_handle_springs(const Handle& handle, const Eigen::VectorXd& x, LinearizedObject& o) {
  add_handle_springs(handle, x, o.g, [&](int dof, double k) { o.K.coeffRef(dof, dof) += k; });
}

}  // namespace

struct CoupledSystem::Impl {
  const TetBody& body;
  Eigen::VectorXd x, v;
  std::vector<FilopodiumBody> filopodia;
  CouplingSettings settings;
  Eigen::VectorXd body_mass, body_drag;
  PhaseTimes times;
  Eigen::SparseMatrix<double> body_A;
  LinearizedObject body_lo;
  /// The body factorization (and the compliance columns A_c⁻¹ H_cᵀ made with it). With
  /// per_global_step it is kept for the whole `integrate` interval, with per_run for the run (see step()).
  struct BodyFactor {
    SparseCholesky solver{SparseCholesky::Kind::body};
    bool factorized = false;
    double h = 0.0;          // the step it was made for
    Eigen::VectorXd x_ref;   // body positions when factorized: the factor's frame
    Eigen::MatrixXd HcT, C;  // H_cᵀ and A_c⁻¹ H_cᵀ in the factor's frame, 3n × 6m
    Eigen::MatrixXd Wc;      // H_c A_c⁻¹ H_cᵀ in the factor's frame, 6m × 6m (made with C)
    bool has_compliance = false;
    // Per base: the rotation (factor's frame) of its tetrahedron that its 6 columns of H_cᵀ and C
    // were made at (the identity for the rest state's, see load_rest_compliance).
    std::vector<Eigen::Matrix3d> base_rotation;
    bool rest_state = false;  // per_run: made at the rest state, kept across integrate() calls
    std::string key;          // per_run with a cache folder: the factor's cache key ("": no files)
  };
  /// per_run: where the columns A_ref⁻¹ H_cᵀ of a base at the rest state (where the factor was
  /// made) are kept for this factor and this mapped point (none without a cache key).
  std::optional<std::filesystem::path> rest_compliance_file(const MappedBase& base, std::string& key) const;
  /// Reads them into C (3n × 6); false when the file is absent, damaged or of another key.
  bool load_rest_compliance(const MappedBase& base, Eigen::MatrixXd& C) const;
  /// Writes them (write_cache_file; nothing without a cache key).
  void save_rest_compliance(const MappedBase& base, const Eigen::MatrixXd& C);
  /// per_run: makes `factor` the rest-state factor, read from the cache folder when it holds the
  /// one of this exact matrix, else factorized (and saved there).
  void use_rest_factor(const Handle& handle);
  BodyFactor factor;
  /// Cache files (the rest-state factor, compliance columns) being written on threads of their
  /// own: their fsyncs are waiting, ~11 ms in the presets' first step, which the internal steps
  /// now overlap. Joined by the destructor; a failure is a warning (the cache only saves time).
  /// (Each file once: two bases at the same mapped point share theirs.)
  std::vector<std::future<std::string>> cache_writes;
  std::set<std::filesystem::path> cache_files_written;
  void write_cache_file(std::filesystem::path file, std::string bytes, std::string what) {
    if (!cache_files_written.insert(file).second) return;
    auto write = [file = std::move(file), bytes = std::move(bytes), what = std::move(what)]() -> std::string {
      try {
        std::filesystem::create_directories(file.parent_path());
        write_file_atomically(file, bytes);
        return {};
      } catch (const std::exception& e) {
        return fmt::format("{} is not cached: {}", what, e.what());
      }
    };
    const auto job = std::make_shared<decltype(write)>(std::move(write));
    try {
      cache_writes.push_back(std::async(std::launch::async, [job] { return (*job)(); }));
    } catch (const std::system_error&) {  // no thread to be had: written here
      std::promise<std::string> done;
      done.set_value((*job)());
      cache_writes.push_back(done.get_future());
    }
  }
  ~Impl() {
    std::size_t failed = 0;
    std::string first_error;
    for (auto& w : cache_writes)
      if (std::string error = w.get(); !error.empty() && failed++ == 0) first_error = std::move(error);
    if (failed > 0) log::warn("{} of {} cache files were not written: {}", failed, cache_writes.size(), first_error);
  }
  int analyses = 0, factorizations = 0;
  std::vector<SparseCholesky> tree_solvers;
  std::vector<Eigen::VectorXd> tree_mass, tree_drag;
  /// The filopodia's free motions and compliance columns are computed on this many threads (each
  /// filopodium alone, so the results do not depend on it).
  int threads = default_threads();

  Impl(const TetBody& b) : body(b) {}
};

CoupledSystem::CoupledSystem(const TetBody& body, Eigen::VectorXd x, Eigen::VectorXd v,
                             std::vector<FilopodiumBody> filopodia, const CouplingSettings& settings)
    : impl_(std::make_unique<Impl>(body)) {
  Impl& s = *impl_;
  s.x = std::move(x);
  s.v = std::move(v);
  s.filopodia = std::move(filopodia);
  s.settings = settings;
  const auto& vol = body.lumped_volume_um3();
  const double total = body_volume_um3(body);
  // Stokes drag of the sphere of the body's volume, spread over the vertices by volume.
  const double stokes = 6.0 * M_PI * settings.viscosity_pn_s_per_um2 * equivalent_radius_um(body);
  const double density = body.material().density;
  s.body_mass.resize(3 * body.vertex_count());
  s.body_drag.resize(3 * body.vertex_count());
  for (int i = 0; i < body.vertex_count(); ++i) {
    s.body_mass.segment<3>(3 * i).setConstant(density * vol[i]);
    s.body_drag.segment<3>(3 * i).setConstant(stokes * vol[i] / total);
  }
  for (const auto& f : s.filopodia) {
    s.tree_solvers.emplace_back(SparseCholesky::Kind::tree);
    s.tree_mass.push_back(f.tree.lumped_mass());
    s.tree_drag.push_back(f.tree.lumped_drag(settings.viscosity_pn_s_per_um2));
  }
}

void CoupledSystem::Impl::use_rest_factor(const Handle& handle) {
  const Eigen::VectorXd X = body.rest_positions();
  // The cache key names everything the rest-state matrix is made of (the rest mesh, the
  // material, the vertices' mass and drag, the handle springs, h and the damping), the factor's
  // format and CHOLMOD's version, and the program's build ID, which stands for the code that
  // assembles and factorizes it (a rebuild that changes that code changes the ID). So a cached
  // factor is read without assembling the matrix; without a build ID nothing is cached.
  std::optional<std::filesystem::path> file;
  std::string key;
  if (settings.factor_cache_dir) {
    if (const auto build = program_build_id()) {
      const BodyMaterial& mat = body.material();
      Sha256 h;
      h.update(fmt::format("body factor v2 | CHOLMOD {}.{}.{} | build {} | n {} m {} | E {:a} nu {:a} rho {:a} nodal {} | "
                           "h {:a} rK {:a} rM {:a} | handle {} x {:a} |",
                           CHOLMOD_MAIN_VERSION, CHOLMOD_SUB_VERSION, CHOLMOD_SUBSUB_VERSION, *build, body.vertex_count(),
                           body.tetrahedron_count(), mat.young_modulus_pn_per_um2, mat.poisson, mat.density,
                           mat.average_nodal_pressure, settings.step_s, settings.damping.stiffness_s,
                           settings.damping.mass_per_s, handle.vertices.size(), handle.stiffness_pn_per_um));
      auto bytes = [&](const auto& v) { h.update(v.data(), sizeof(v[0]) * static_cast<std::size_t>(v.size())); };
      bytes(X);
      bytes(body.tetrahedra());
      bytes(body_mass);
      bytes(body_drag);
      bytes(handle.vertices);
      key = h.hex_digest();
      file = *settings.factor_cache_dir / fmt::format("body-factor-{}.bin", key.substr(0, 16));
      factor.key = key;
    } else {
      log::warn("this program has no build ID (linked with --build-id=none): the body's rest-state factor is not cached");
    }
  }
  if (!(file && factor.solver.load(*file, key, X.size()))) {
    LinearizedObject rest;
    rest.mass = body_mass;
    rest.drag = body_drag;
    body.internal_forces_and_stiffness(X, rest.g, rest.K);
    add_handle_springs(handle, X, rest);
    rest.f = Eigen::VectorXd::Zero(X.size());
    Eigen::SparseMatrix<double> A;
    Eigen::VectorXd b;
    implicit_euler_system(rest, Eigen::VectorXd::Zero(X.size()), settings.step_s, settings.damping, &A, b);
    factor.solver.factorize(A, "cell body (rest state)");
    ++factorizations;
    ++times.factorizations;
    if (file) write_cache_file(*file, factor.solver.saved_bytes(key), "the body's rest-state factor");
  }
  analyses = factor.solver.analyses();
  factor.factorized = true;
  factor.rest_state = true;
  factor.h = settings.step_s;
  factor.x_ref = X;
  factor.has_compliance = false;
}

namespace {
constexpr char kComplianceMagic[8] = {'F', 'G', 'C', 'O', 'M', 'P', '0', '1'};
}  // namespace

std::optional<std::filesystem::path> CoupledSystem::Impl::rest_compliance_file(const MappedBase& base,
                                                                             std::string& key) const {
  if (factor.key.empty() || !settings.factor_cache_dir) return std::nullopt;
  Sha256 h;
  h.update(fmt::format("rest compliance v1 | factor {} | tetrahedron {} | rows {} |", factor.key, base.tetrahedron,
                       x.size()));
  h.update(base.barycentric.data(), sizeof(base.barycentric));
  key = h.hex_digest();
  return *settings.factor_cache_dir / fmt::format("compliance-{}.bin", key.substr(0, 16));
}

bool CoupledSystem::Impl::load_rest_compliance(const MappedBase& base, Eigen::MatrixXd& C) const {
  std::string key;
  const auto file = rest_compliance_file(base, key);
  if (!file) return false;
  std::ifstream in(*file, std::ios::binary);
  std::string head(sizeof(kComplianceMagic) + key.size(), '\0');
  C.resize(x.size(), 6);
  const auto bytes = static_cast<std::streamsize>(sizeof(double) * static_cast<std::size_t>(C.size()));
  return in && in.read(head.data(), static_cast<std::streamsize>(head.size())) &&
         head == std::string(kComplianceMagic, sizeof(kComplianceMagic)) + key &&
         in.read(reinterpret_cast<char*>(C.data()), bytes) && in.peek() == std::char_traits<char>::eof();
}

void CoupledSystem::Impl::save_rest_compliance(const MappedBase& base, const Eigen::MatrixXd& C) {
  std::string key;
  const auto file = rest_compliance_file(base, key);
  if (!file) return;
  std::string out(kComplianceMagic, sizeof(kComplianceMagic));
  out += key;
  out.append(reinterpret_cast<const char*>(C.data()), sizeof(double) * static_cast<std::size_t>(C.size()));
  write_cache_file(*file, std::move(out), fmt::format("the rest-state compliance of the base in tetrahedron {}", base.tetrahedron));
}

CoupledSystem::~CoupledSystem() = default;

const Eigen::VectorXd& CoupledSystem::body_positions() const { return impl_->x; }
const Eigen::VectorXd& CoupledSystem::body_velocities() const { return impl_->v; }
const std::vector<FilopodiumBody>& CoupledSystem::filopodia() const { return impl_->filopodia; }
int CoupledSystem::body_analyses() const { return impl_->analyses; }
int CoupledSystem::body_factorizations() const { return impl_->factorizations; }

double CoupledSystem::elastic_energy() const {
  double e = impl_->body.energy(impl_->x);
  for (const auto& f : impl_->filopodia) e += f.tree.energy(f.state);
  return e;
}

double CoupledSystem::kinetic_energy() const {
  const Impl& s = *impl_;
  double e = 0.5 * s.v.dot(s.body_mass.cwiseProduct(s.v));
  for (std::size_t k = 0; k < s.filopodia.size(); ++k)
    e += 0.5 * s.filopodia[k].velocity.dot(s.tree_mass[k].cwiseProduct(s.filopodia[k].velocity));
  return e;
}

const CouplingSettings& CoupledSystem::settings() const { return impl_->settings; }

CoupledSystem::Snapshot CoupledSystem::snapshot() const {
  Snapshot snap{impl_->x, impl_->v, {}, {}};
  for (const auto& f : impl_->filopodia) {
    snap.states.push_back(f.state);
    snap.velocities.push_back(f.velocity);
  }
  return snap;
}

void CoupledSystem::restore(const Snapshot& snap) {
  impl_->x = snap.x;
  impl_->v = snap.v;
  for (std::size_t k = 0; k < impl_->filopodia.size(); ++k) {
    impl_->filopodia[k].state = snap.states[k];
    impl_->filopodia[k].velocity = snap.velocities[k];
  }
}

namespace {

/// Deformational coordinates of every element of a tree.
std::vector<Eigen::Matrix<double, 7, 1>> element_coordinates(const FilopodiumBody& f) {
  std::vector<Eigen::Matrix<double, 7, 1>> d(f.tree.elements().size());
  for (std::size_t e = 0; e < d.size(); ++e) element_kinematics(f.tree.elements()[e], f.state, d[e], nullptr);
  return d;
}

}  // namespace

CouplingReport CoupledSystem::step(const Eigen::VectorXd& body_force, const Handle& handle, double h) {
  Impl& s = *impl_;
  const TetBody& body = s.body;
  std::vector<std::vector<Eigen::Matrix<double, 7, 1>>> before;
  for (const auto& f : s.filopodia) before.push_back(element_coordinates(f));

  // ---- free motion of the body (Eq. 5 with λ = 0) -------------------------------------------
  LinearizedObject& lo = s.body_lo;  // kept: its stiffness storage is reused
  if (lo.mass.size() == 0) {
    lo.mass = s.body_mass;
    lo.drag = s.body_drag;
  }
  using Clock = std::chrono::steady_clock;
  auto mark = Clock::now();
  auto lap = [&](double& into) {
    const auto now = Clock::now();
    into += std::chrono::duration<double>(now - mark).count();
    mark = now;
  };
  // Reusing the rest-state factor (per_run), the step needs K only through K·v and its
  // diagonal, computed without assembling K (TetBody::internal_forces_and_stiffness_product);
  // otherwise, or when the reuse turns out not to apply below, K is assembled.
  Impl::BodyFactor& factor = s.factor;
  const bool may_reuse_rest_factor =
      s.settings.body_factorization == BodyFactorization::per_run && (!factor.factorized || factor.rest_state);
  Eigen::VectorXd Kv;
  bool assembled = false;
  auto assemble = [&] {
    body.internal_forces_and_stiffness(s.x, lo.g, lo.K);
    add_handle_springs(handle, s.x, lo);
    Kv = lo.K * s.v;
    assembled = true;
  };
  if (may_reuse_rest_factor) {
    body.internal_forces_and_stiffness_product(s.x, s.v, lo.g, Kv);
    add_handle_springs(handle, s.x, lo.g, [&](int dof, double k) { Kv(dof) += k * s.v(dof); });
  } else {
    assemble();
  }
  lo.f = body_force;
  Eigen::VectorXd b;
  // A factor made for another step h_f serves h as A(h) ≈ c A(h_f), c = (h r_K + h²)/(h_f r_K + h_f²),
  // when the mass and drag terms of A are negligible against the stiffness terms (a cell in
  // water: ≈ 1e-9 of them); otherwise, or without reuse, the matrix is factorized again.
  const double rK = s.settings.damping.stiffness_s, rM = s.settings.damping.mass_per_s;
  auto stiffness_weight = [&](double step) { return step * rK + step * step; };
  // The stiffness side of the comparison is a lower bound of K's diagonal at any rotation of the
  // tetrahedra (TetBody::stiffness_diagonal_lower_bound) plus the handle springs, the same for the
  // rest state's factor and the current matrix.
  Eigen::VectorXd K_diagonal = body.stiffness_diagonal_lower_bound();
  for (const int vtx : handle.vertices) K_diagonal.segment<3>(3 * vtx).array() += handle.stiffness_pn_per_um;
  auto scalable = [&](double step) {
    double worst = 0.0;
    for (Eigen::Index i = 0; i < lo.mass.size(); ++i)
      worst = std::max(worst, (lo.mass(i) * (1.0 + step * rM) + step * lo.drag(i)) /
                                  (stiffness_weight(step) * std::max(K_diagonal(i), 1e-300)));
    return worst < kNegligibleInertia;
  };
  // What the body's solve needs: the rest-state factor (read or made once per interval), or a
  // factorization of the current matrix.
  bool use_rest_factor = false, refactor;
  if (may_reuse_rest_factor && scalable(h) && scalable(s.settings.step_s)) {
    use_rest_factor = !factor.factorized;
    refactor = false;
  } else {
    if (!assembled) assemble();
    refactor = s.settings.body_factorization == BodyFactorization::per_internal_step || !factor.factorized ||
               (h != factor.h && !(scalable(h) && scalable(factor.h)));
  }
  if (refactor) implicit_euler_system(lo, s.v, h, s.settings.damping, &s.body_A, b);
  else b = implicit_euler_rhs(lo, Kv, s.v, h, s.settings.damping);
  lap(s.times.body_assembly);

  // ---- the body's solve beside the filopodia's element tangents -----------------------------
  // The body's factorization (or the read of the rest-state factor) and solve are one work item
  // of the loop that computes the element tangents of all filopodia (one item per element,
  // independent; a filopodium per item left a thread idle behind the longest one): the solve
  // (~0.6 ms per internal step for the presets' bodies, on one thread) no longer leaves the other
  // core idle. Each item's result depends on it alone, so nothing depends on the threads.
  Eigen::VectorXd dv;
  Eigen::Matrix3d Rg;
  double scale = 1.0, body_solve_s = 0.0;
  auto solve_body = [&] {
    const auto start = Clock::now();
    if (use_rest_factor) s.use_rest_factor(handle);
    if (refactor) {
      factor.rest_state = false;
      factor.solver.factorize(s.body_A, "cell body");
      factor.factorized = true;
      factor.h = h;
      factor.x_ref = s.x;
      factor.has_compliance = false;
      s.analyses = factor.solver.analyses();
      ++s.factorizations;
      ++s.times.factorizations;
    }
    scale = stiffness_weight(factor.h) / stiffness_weight(h);  // A(h)⁻¹ ≈ scale · A(h_f)⁻¹
    // A reused factor was made in another orientation of the body: A(R x) = R A(x) Rᵀ for a
    // rigid rotation R (mass, drag and handle springs are isotropic per vertex), so solve in the
    // factor's frame, A⁻¹ ≈ R_g A_ref⁻¹ R_gᵀ with R_g the body's best-fit rotation since then.
    // Without this the frozen matrix misses the turn of the weakly held rigid modes and the step
    // becomes unstable.
    Rg = best_fit_rotation(s.x, factor.x_ref, body.lumped_volume_um3());
    dv = scale * rotate_blocks(Rg, factor.solver.solve(rotate_blocks(Rg.transpose(), b)));
    body_solve_s = std::chrono::duration<double>(Clock::now() - start).count();
  };

  // ---- free motion of every filopodium (Eq. 3 with λ = 0) -----------------------------------
  const std::size_t m = s.filopodia.size();
  std::vector<Eigen::VectorXd> dq(m);
  std::vector<Eigen::MatrixXd> Cf(m);
  std::vector<std::vector<BeamTree::ElementTangent>> tangents(m);
  std::vector<std::pair<std::uint32_t, std::uint32_t>> elements;  // (filopodium, element)
  for (std::size_t k = 0; k < m; ++k) {
    tangents[k].resize(s.filopodia[k].tree.elements().size());
    for (std::size_t e = 0; e < tangents[k].size(); ++e)
      elements.emplace_back(static_cast<std::uint32_t>(k), static_cast<std::uint32_t>(e));
  }
  // Each filopodium, a system of its own with its own factorization, is assembled and solved by
  // the thread that computed its last element tangent (no second loop to wait for).
  auto solve_filopodium = [&](std::size_t k) {
    FilopodiumBody& f = s.filopodia[k];
    LinearizedObject t;
    t.mass = s.tree_mass[k];
    t.drag = s.tree_drag[k];
    f.tree.assemble(tangents[k], t.g, t.K);
    t.f = f.external;
    Eigen::SparseMatrix<double> At;
    Eigen::VectorXd bt;
    implicit_euler_system(t, f.velocity, h, s.settings.damping, &At, bt);
    s.tree_solvers[k].factorize(At, "filopodium " + std::to_string(f.id));
    dq[k] = s.tree_solvers[k].solve(bt);
    // Its compliance columns A_φ⁻¹ H_φᵀ (H_φ picks the base node's 6 DoFs), for W and the
    // corrective motion.
    Eigen::MatrixXd HfT = Eigen::MatrixXd::Zero(f.tree.dof(), 6);
    HfT.middleRows<6>(6 * f.base_node()).setIdentity();
    Cf[k] = s.tree_solvers[k].solve(HfT);
  };
  std::vector<std::atomic<std::size_t>> tangents_left(m);
  for (std::size_t k = 0; k < m; ++k) tangents_left[k] = tangents[k].size();
  parallel_for(static_cast<std::int64_t>(elements.size()) + 1, s.threads, [&](std::int64_t i) {
    if (i == 0) return solve_body();
    const auto [k, e] = elements[static_cast<std::size_t>(i - 1)];
    s.filopodia[k].tree.element_tangent(e, s.filopodia[k].state, tangents[k][e]);
    if (--tangents_left[k] == 0) solve_filopodium(k);
  });
  for (std::size_t k = 0; k < m; ++k)
    if (tangents[k].empty()) solve_filopodium(k);  // a tree without elements (not made by the models)
  // The body's time is its item's own; the filopodia get the rest of the loop's wall time.
  double loops_s = 0.0;
  lap(loops_s);
  s.times.body_factorization += body_solve_s;
  s.times.trees += std::max(0.0, loops_s - body_solve_s);
  CouplingReport report;
  if (m > 0) {
    // ---- constraint violations after the free motion ----------------------------------------
    const Eigen::VectorXd x_free = s.x + h * (s.v + dv);
    Eigen::VectorXd delta(6 * m);
    // A base's columns of H_cᵀ and C are made anew when its tetrahedron has turned by more than
    // kComplianceRefreshRad (factor's frame) since they were made (H_c turns with its
    // tetrahedron). Reusing the rest-state factor (per_run), a base whose tetrahedron is within
    // that angle of its rest orientation takes the rest state's columns, which stay the same for
    // the whole run and are kept in the cache folder (load_rest_compliance).
    if (!factor.has_compliance || factor.HcT.cols() != static_cast<Eigen::Index>(6 * m)) {
      factor.HcT = Eigen::MatrixXd::Zero(static_cast<Eigen::Index>(s.x.size()), static_cast<Eigen::Index>(6 * m));
      factor.C.resize(factor.HcT.rows(), factor.HcT.cols());
      factor.base_rotation.assign(m, Eigen::Matrix3d::Identity());
    }
    std::vector<std::size_t> stale_rest, stale_current;
    std::vector<Eigen::Matrix3d> base_rotation(m);
    for (std::size_t k = 0; k < m; ++k) {
      base_rotation[k] = Rg.transpose() * body.rotation(x_free, s.filopodia[k].base.tetrahedron);
      if (factor.has_compliance &&
          log_map(base_rotation[k] * factor.base_rotation[k].transpose()).norm() <= kComplianceRefreshRad)
        continue;
      if (factor.rest_state && log_map(base_rotation[k]).norm() <= kComplianceRefreshRad)
        stale_rest.push_back(k);
      else
        stale_current.push_back(k);
    }
    for (std::size_t k = 0; k < m; ++k) {
      const FilopodiumBody& f = s.filopodia[k];
      const int b0 = f.base_node();
      const Eigen::Matrix<double, 6, 1> v0 = f.velocity.segment<6>(6 * b0) + dq[k].segment<6>(6 * b0);
      const Eigen::Vector3d q0 = f.state.position[b0] + h * v0.head<3>();
      // The rotation is linearized about the current base frame, not about the free motion's
      // (which may have turned a nearly free filopodium by many radians): the final update
      // exp([hω]ₓ) R0 then lands on the mapped frame when hω = log(R_r R0ᵀ).
      delta.segment<6>(6 * k) = violation(f.base.position(body, x_free), f.base.rotation(body, x_free), q0,
                                          f.state.rotation[b0]);
      delta.segment<3>(6 * k + 3) -= h * v0.tail<3>();
    }
    // ---- compliance W = h² (H_c A_c⁻¹ H_cᵀ + H_φ A_φ⁻¹ H_φᵀ) --------------------------------------
    // With a reused factorization the kept columns stay consistent with the step taken; what the
    // mapping changed meanwhile shows as violation at the next step, which removes it (a
    // contraction by ≈ the angle).
    if (!stale_rest.empty() || !stale_current.empty()) {
      // Base k's columns of H_cᵀ in the factor's frame from its H_c in a frame turned by R from
      // it: rows (body DoFs) by Rᵀ, the 6 constraint components by R (R = R_g for H_c at the
      // current state, the identity at the rest state).
      auto set_columns = [&](std::size_t k, const Eigen::Matrix<double, 6, 12>& H, const Eigen::Matrix3d& R) {
        factor.HcT.middleCols<6>(static_cast<Eigen::Index>(6 * k)).setZero();
        const auto& t = body.tetrahedra()[s.filopodia[k].base.tetrahedron];
        for (int i = 0; i < 4; ++i)
          for (int half = 0; half < 2; ++half)
            factor.HcT.block<3, 3>(3 * t[i], static_cast<Eigen::Index>(6 * k) + 3 * half) =
                R.transpose() * H.block<3, 3>(3 * half, 3 * i).transpose() * R;
      };
      // The columns not read from the cache folder are solved in one batch. A multi-column
      // solve gives each column the same bits whatever the other columns (6 per base, so always
      // an even count: OpenBLAS's kernels pair columns; test SparseCholesky.ColumnsSolvedInAnyBatch-
      // OfBlocksOfSixAreBitIdentical), so a cached base and a solved one agree to the bit.
      const Eigen::VectorXd X = stale_rest.empty() ? Eigen::VectorXd() : body.rest_positions();
      std::vector<std::size_t> solve, to_save;
      for (std::size_t k : stale_rest) {  // at the rest state, which is the factor's frame
        set_columns(k, base_jacobian(body, X, s.filopodia[k].base), Eigen::Matrix3d::Identity());
        factor.base_rotation[k] = Eigen::Matrix3d::Identity();
        Eigen::MatrixXd C;
        if (s.load_rest_compliance(s.filopodia[k].base, C)) {
          factor.C.middleCols<6>(static_cast<Eigen::Index>(6 * k)) = C;
        } else {
          solve.push_back(k);
          to_save.push_back(k);
        }
      }
      for (std::size_t k : stale_current) {
        set_columns(k, base_jacobian(body, x_free, s.filopodia[k].base), Rg);
        factor.base_rotation[k] = base_rotation[k];
        solve.push_back(k);
      }
      if (!solve.empty()) {
        Eigen::MatrixXd HcT(factor.HcT.rows(), static_cast<Eigen::Index>(6 * solve.size()));
        for (std::size_t j = 0; j < solve.size(); ++j)
          HcT.middleCols<6>(static_cast<Eigen::Index>(6 * j)) = factor.HcT.middleCols<6>(static_cast<Eigen::Index>(6 * solve[j]));
        const Eigen::MatrixXd C = factor.solver.solve(HcT);  // A_ref⁻¹ H_cᵀ
        for (std::size_t j = 0; j < solve.size(); ++j)
          factor.C.middleCols<6>(static_cast<Eigen::Index>(6 * solve[j])) = C.middleCols<6>(static_cast<Eigen::Index>(6 * j));
      }
      for (std::size_t k : to_save)
        s.save_rest_compliance(s.filopodia[k].base, factor.C.middleCols<6>(static_cast<Eigen::Index>(6 * k)));
      // With H_cᵀ sparse (12 non-zero rows per column): as a dense 6m × 3n × 6m product (28 M
      // flops for 14 filopodia on the 4k-DoF body) it was most of the coupling time.
      const Eigen::SparseMatrix<double> HcT_sparse = factor.HcT.sparseView();
      factor.Wc = HcT_sparse.transpose() * factor.C;
      factor.has_compliance = true;
      ++s.times.compliance_updates;
    }
    // Back in the world frame: W_c = R6 (H_refᵀ-frame W) R6ᵀ with R6 = diag(R_g, R_g) per base.
    Eigen::MatrixXd W = (h * h * scale) * factor.Wc;
    for (Eigen::Index i = 0; i < W.rows(); i += 3)
      for (Eigen::Index j = 0; j < W.cols(); j += 3) W.block<3, 3>(i, j) = Rg * W.block<3, 3>(i, j) * Rg.transpose();
    for (std::size_t k = 0; k < m; ++k)
      W.block<6, 6>(6 * k, 6 * k) += h * h * Cf[k].middleRows<6>(6 * s.filopodia[k].base_node());
    // ---- Gauss–Seidel on W λ = δ_free (block 6×6 per base) ------------------------------------
    std::vector<Eigen::LDLT<Eigen::Matrix<double, 6, 6>>> diag(m);
    for (std::size_t k = 0; k < m; ++k) diag[k].compute(W.block<6, 6>(6 * k, 6 * k));
    Eigen::VectorXd lambda = Eigen::VectorXd::Zero(6 * m);
    Eigen::VectorXd residual = delta;  // δ_free − W λ
    auto worst = [&](const Eigen::VectorXd& r) {
      double w = 0.0;
      for (std::size_t k = 0; k < m; ++k)
        w = std::max({w, r.segment<3>(6 * k).norm(), r.segment<3>(6 * k + 3).norm() * s.filopodia[k].base_radius_um});
      return w;
    };
    report.residual_um = worst(residual);
    while (report.residual_um > s.settings.tolerance_um && report.iterations < s.settings.max_iterations) {
      for (std::size_t k = 0; k < m; ++k) {
        const Eigen::Matrix<double, 6, 1> dl = diag[k].solve(residual.segment<6>(6 * k));
        lambda.segment<6>(6 * k) += dl;
        residual -= W.middleCols<6>(6 * k) * dl;
      }
      ++report.iterations;
      report.residual_um = worst(residual);
    }
    report.converged = report.residual_um <= s.settings.tolerance_um;
    // ---- corrective motion (Eqs. 8, 9) ----------------------------------------------------------
    Eigen::VectorXd lambda_ref = lambda;
    for (Eigen::Index i = 0; i < lambda.size(); i += 3) lambda_ref.segment<3>(i) = Rg.transpose() * lambda.segment<3>(i);
    dv -= h * scale * rotate_blocks(Rg, factor.C * lambda_ref);
    for (std::size_t k = 0; k < m; ++k) dq[k] += h * (Cf[k] * lambda.segment<6>(6 * k));
  }

  lap(s.times.coupling);
  // ---- update the states --------------------------------------------------------------------
  s.v += dv;
  // The body's indicator leaves out its translation (the volume-weighted mean velocity): a
  // translation changes neither its forces nor its tangent, so it adds no linearization error.
  // Its turn and its deformation stay in.
  const Eigen::Vector3d mean_v = volume_centroid(body, s.v);
  for (int i = 0; i < body.vertex_count(); ++i)
    report.body_displacement_um = std::max(report.body_displacement_um, h * (s.v.segment<3>(3 * i) - mean_v).norm());
  s.x += h * s.v;
  for (std::size_t k = 0; k < m; ++k) {
    FilopodiumBody& f = s.filopodia[k];
    f.velocity += dq[k];
    apply_increment(f.state, h * f.velocity);
    try {
      const auto after = element_coordinates(f);
      for (std::size_t e = 0; e < after.size(); ++e) {
        const Eigen::Matrix<double, 7, 1> change = after[e] - before[k][e];
        report.beam_stretch_change =
            std::max(report.beam_stretch_change, std::abs(change(0)) / f.tree.elements()[e].rest_length_um);
        report.beam_rotation_change_rad = std::max(report.beam_rotation_change_rad, change.tail<6>().lpNorm<Eigen::Infinity>());
      }
    } catch (const Error&) {
      report.beam_rotation_change_rad = M_PI;  // an element folded: certainly too large a step
    }
    const Eigen::Matrix<double, 6, 1> d =
        violation(f.base.position(body, s.x), f.base.rotation(body, s.x), f.state.position[f.base_node()],
                  f.state.rotation[f.base_node()]);
    report.violation_um = std::max(report.violation_um, d.head<3>().norm());
    report.violation_rad = std::max(report.violation_rad, d.tail<3>().norm());
  }
  if (!s.x.allFinite()) throw Error(ExitCode::numerical, "cell body: non-finite positions after an internal step");
  lap(s.times.update);
  return report;
}

IntegrationReport CoupledSystem::integrate(double duration, const LoadFunction& loads, Handle handle,
                                            double first_step_s) {
  constexpr double kBeamRotationLimitRad = 0.5, kBeamStretchLimit = 0.05, kBodyDisplacementLimit = 0.05;
  constexpr double kSmallestStepFraction = 1.0 / 4096.0;
  Impl& s = *impl_;
  const double body_limit_um = kBodyDisplacementLimit * equivalent_radius_um(s.body);
  const double h_nominal = s.settings.step_s;
  IntegrationReport out;
  s.times = PhaseTimes{};
  // One factorization per interval at most (unless h cannot be scaled); per_run keeps the rest
  // state's. The bases may differ from the last interval's: the compliance is made anew.
  if (!s.factor.rest_state) s.factor.factorized = false;
  s.factor.has_compliance = false;
  Eigen::VectorXd f;
  double t = 0.0, h = first_step_s > 0.0 ? std::clamp(first_step_s, h_nominal * kSmallestStepFraction, h_nominal) : h_nominal;
  while (t < duration * (1.0 - 1e-12)) {
    const double h_try = std::min(h, duration - t);
    loads((t + h_try) / duration, s.x, f, handle);
    const Snapshot before = snapshot();
    CouplingReport r;
    try {
      r = step(f, handle, h_try);
    } catch (const Error& e) {
      // A step that breaks the linearization (an element folded, a matrix not positive
      // definite) is retried shorter; at the smallest step the error stands.
      if (e.code() != ExitCode::numerical || h_try <= h_nominal * kSmallestStepFraction) throw;
      restore(before);
      h = 0.25 * h_try;
      ++out.rejected_steps;
      continue;
    }
    const double badness = std::max({r.beam_rotation_change_rad / kBeamRotationLimitRad,
                                      r.beam_stretch_change / kBeamStretchLimit, r.body_displacement_um / body_limit_um});
    // The indicators are changes over the step (a rotation rate, a stretch rate, a velocity
    // times h), so they grow like h, and the next step is sized for badness ≈ 0.8, within
    // [¼, 4]× the last one.
    const double resize = std::clamp(0.8 / std::max(badness, 1e-12), 0.25, 4.0);
    log::debug("internal step t = {:.3f} s, h = {:.3f} s: beam rotation {:.3f} rad, stretch {:.4f}, body {:.3f} um -> badness {:.2f}",
               t, h_try, r.beam_rotation_change_rad, r.beam_stretch_change, r.body_displacement_um, badness);
    if (!(badness <= 1.0) && h_try > h_nominal * kSmallestStepFraction) {
      restore(before);
      h = std::max(std::isfinite(badness) ? resize * h_try : 0.25 * h_try, h_nominal * kSmallestStepFraction);
      ++out.rejected_steps;
      continue;
    }
    t += h_try;
    if (out.steps == 0) out.first_step_s = h_try;
    ++out.steps;
    if (!(badness <= 1.0)) ++out.forced_steps;
    out.smallest_step_s = std::min(out.smallest_step_s, h_try);
    h = std::min(h_nominal, std::max(h_try, resize * h_try));
    out.max_iterations = std::max(out.max_iterations, r.iterations);
    out.max_residual_um = std::max(out.max_residual_um, r.residual_um);
    out.max_violation_um = std::max(out.max_violation_um, r.violation_um);
    out.max_violation_rad = std::max(out.max_violation_rad, r.violation_rad);
    out.converged = out.converged && r.converged;
  }
  out.times = s.times;
  return out;
}

}  // namespace filogen::deformation
