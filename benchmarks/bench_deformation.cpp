// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-deformation: DM wall time per ΔT for both presets against the paper's Table II
// (8 s and 3 s per frame), and a convergence table of the body mesh size and the internal step
// h against a fine reference (issue #4, item 10). Not a test: it prints figures.
//
// Each preset runs the real pipeline in-process (filogen-geometry --init, filogen-deformation
// --init, then geometry + deformation steps, by default the 29 of the presets' 30-frame
// sequences) in a temporary folder; the deformation step's run() is timed (HDF5 reading and
// writing included, process start-up excluded).
//
// Convergence tables, per preset:
// * internal step h: step 6 of that pipeline (load_step_problem on its step-5 deformation.h5 and
//   step-6 geometry.h5) re-simulated with advance() at several h and both body factorization
//   policies, against h = 0.05 s with a fresh factorization every internal step; errors over
//   the filopodium tree nodes (tree_node_states) and the body vertices after ΔT.
// * beam element length: the same step with the filopodia discretized by beam elements of each
//   length, against 0.0625 µm (errors over every tree node, the tips, the body vertices).
// * body mesh size: the preset's star body (same shape stream as geometry --init) meshed at
//   several sizes, body only, with step 1's loads (pressure field — a function of the rest
//   position — and handle motion) at the preset's h; displacement compared at fixed material
//   points (vertices and tetrahedron centroids of the coarsest mesh inside every mesh, located
//   by barycentric coordinates in each rest mesh) against a 0.6 µm mesh, in total and with the
//   rigid motion removed.
// --quick: fewer rows and coarser references (a smoke run, not for the docs).
#include <fmt/format.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <vector>

#include "common/huge_pages.h"
#include "common/log.h"
#include "common/module_contract.h"
#include "common/parallel.h"
#include "common/params.h"
#include "common/rng.h"
#include "deformation_module/deformation.h"
#include "deformation_module/filopodium_model.h"
#include "deformation_module/rotation.h"
#include "geometry_module/body_mesh.h"
#include "geometry_module/geometry.h"
#include "benchmarks/timing.h"

namespace fs = std::filesystem;
using namespace filogen;
using namespace filogen::deformation;
using Clock = std::chrono::steady_clock;

namespace {

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// CPU time of the process so far, all threads, user + system [s] (less sensitive than wall time
/// to other programs sharing the cores).
double process_cpu_s() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

std::string load_average() {
  std::ifstream f("/proc/loadavg");
  std::string one, five, fifteen;
  f >> one >> five >> fifteen;
  return f ? one + " " + five + " " + fifteen : "unknown";
}

struct Pipeline {
  fs::path dir, params;
  /// Module `m` run in process with `args` and this pipeline's parameters; its wall time [s].
  double call(Module m, void (*run)(const ModuleInvocation&), std::vector<std::string> args) {
    args.insert(args.begin(), {"--params", params.string()});
    return bench::module_wall_s(m, run, std::move(args));
  }
  fs::path file(int step, const char* name) const { return dir / fmt::format("{:04d}", step) / name; }
  /// Step `step` of this pipeline (its geometry.h5 and the previous deformation.h5) as the module
  /// would simulate it with `params`, the rest-state factor cached in this pipeline's cache folder.
  StepProblem problem(const Params& params, int step) const {
    const h5::Reader geometry(file(step, "geometry.h5"), FileKind::geometry);
    const h5::Reader previous(file(step - 1, "deformation.h5"), FileKind::deformation);
    StepProblem p = load_step_problem(params, geometry, &previous, step);
    p.settings.coupling.factor_cache_dir = dir / "cache";
    return p;
  }
  void init() {
    fs::create_directories(file(0, "x").parent_path());
    call(Module::geometry, geometry::run, {"--step", "0", "--init", "--out", file(0, "geometry.h5").string()});
    call(Module::deformation, deformation::run,
         {"--step", "0", "--init", "--geometry", file(0, "geometry.h5").string(), "--out", file(0, "deformation.h5").string()});
  }
  /// Geometry then deformation of step n; returns the deformation wall time [s].
  double step(int n) {
    fs::create_directories(file(n, "x").parent_path());
    call(Module::geometry, geometry::run,
         {"--step", std::to_string(n), "--geometry", file(n - 1, "geometry.h5").string(), "--deformation",
          file(n - 1, "deformation.h5").string(), "--out", file(n, "geometry.h5").string()});
    return call(Module::deformation, deformation::run,
                {"--step", std::to_string(n), "--deformation", file(n - 1, "deformation.h5").string(), "--geometry",
                 file(n, "geometry.h5").string(), "--out", file(n, "deformation.h5").string(), "--cache-dir",
                 (dir / "cache").string()});
  }
};

fs::path resolved_params(const fs::path& preset, const fs::path& dir) {
  Params p = load_params(preset);
  resolve_run_draws(p);
  const fs::path out = dir / "params.toml";
  std::ofstream(out) << to_toml(p);
  return out;
}

double global_step_s(const StepSettings& s) { return s.coupling.step_s * static_cast<double>(s.internal_steps); }

/// `base` with the nominal internal step h (shortened to divide ΔT, as step_settings does) and
/// the body factorization policy.
StepSettings with_step(StepSettings s, double h_s, BodyFactorization factorization) {
  const double dt = global_step_s(s);
  s.internal_steps = std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(dt / h_s - 1e-9)));
  s.coupling.step_s = dt / static_cast<double>(s.internal_steps);
  s.coupling.body_factorization = factorization;
  return s;
}

const char* factorization_name(BodyFactorization f) {
  return f == BodyFactorization::per_run ? "per_run" : f == BodyFactorization::per_global_step ? "per_global_step" : "per_internal_step";
}

/// Positions of every filopodium tree node (all filopodia, file order) for the beam states `beams`.
std::vector<Eigen::Vector3d> tree_positions(const StepProblem& problem, const std::vector<FilopodiumBody>& beams,
                                            const Eigen::VectorXd& x) {
  std::vector<Eigen::Vector3d> all, p;
  std::vector<NodeState> s;
  for (std::size_t k = 0; k < problem.models.size(); ++k) {
    const BeamModel& m = problem.models[k];
    const std::size_t b = problem.beam_of_model[k];
    tree_node_states(m, b == SIZE_MAX ? m.body : beams[b], problem.body, x, p, s);
    all.insert(all.end(), p.begin(), p.end());
  }
  return all;
}

/// Per tree node (same order as tree_positions): whether it is a branch tip (no child).
std::vector<bool> tree_tips(const StepProblem& problem) {
  std::vector<bool> tip;
  for (const auto& m : problem.models) {
    std::vector<bool> t(m.nodes.id.size(), true);
    for (auto parent : m.nodes.parent)
      if (parent >= 0) t[static_cast<std::size_t>(parent)] = false;
    tip.insert(tip.end(), t.begin(), t.end());
  }
  return tip;
}

/// The largest distance between the tips' positions in `a` and in `b` (tree_positions order).
double tip_max_distance(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b,
                        const std::vector<bool>& tips) {
  double d = 0.0;
  for (std::size_t i = 0; i < tips.size(); ++i)
    if (tips[i]) d = std::max(d, (a[i] - b[i]).norm());
  return d;
}

struct Stats {
  double max = 0.0, rms = 0.0;
};
template <class F>
Stats stats(std::size_t n, F&& norm_of) {
  Stats s;
  for (std::size_t i = 0; i < n; ++i) {
    const double d = norm_of(i);
    s.max = std::max(s.max, d);
    s.rms += d * d;
  }
  s.rms = n > 0 ? std::sqrt(s.rms / static_cast<double>(n)) : 0.0;
  return s;
}
Stats point_stats(const std::vector<Eigen::Vector3d>& a, const std::vector<Eigen::Vector3d>& b) {
  return stats(a.size(), [&](std::size_t i) { return (a[i] - b[i]).norm(); });
}
Stats vertex_stats(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  return stats(static_cast<std::size_t>(a.size() / 3), [&](std::size_t i) {
    return (a.segment<3>(3 * static_cast<Eigen::Index>(i)) - b.segment<3>(3 * static_cast<Eigen::Index>(i))).norm();
  });
}

struct Run {
  double wall_s = 0.0, cpu_s = 0.0;
  StepResult result;
  std::vector<Eigen::Vector3d> nodes;
};

/// Times of a call: the best wall and cpu time of `repeats` runs (the cores are shared with
/// other programs; the best run is the least disturbed one).
template <class F>
void best_time(int repeats, double& wall_s, double& cpu_s, F&& work) {
  wall_s = cpu_s = 1e300;
  for (int i = 0; i < repeats; ++i) {
    const auto t0 = Clock::now();
    const double c0 = process_cpu_s();
    work();
    wall_s = std::min(wall_s, seconds_since(t0));
    cpu_s = std::min(cpu_s, process_cpu_s() - c0);
  }
}

Run simulate(const StepProblem& problem, const StepSettings& settings, int repeats) {
  Run r;
  best_time(repeats, r.wall_s, r.cpu_s, [&] {
    r.result = advance(problem.body, problem.x0, problem.v0, problem.beams, problem.loads, settings);
  });
  r.nodes = tree_positions(problem, r.result.filopodia, r.result.x);
  return r;
}

// ---- internal step h ------------------------------------------------------------------------

void internal_step_table(const StepProblem& problem, const std::vector<double>& steps_s, double reference_h_s,
                         int repeats) {
  const auto& base = problem.settings;
  const Run ref = simulate(problem, with_step(base, reference_h_s, BodyFactorization::per_internal_step), 1);
  const auto start_nodes = tree_positions(problem, problem.beams, problem.x0);
  const auto tips = tree_tips(problem);
  const double tip_max = tip_max_distance(ref.nodes, start_nodes, tips);
  const Stats body_motion = vertex_stats(ref.result.x, problem.x0);
  std::printf("  reference h = %g s, per_internal_step: %.2f s wall, %lld steps (%lld redone), %zu tree nodes of %zu "
              "filopodia, %d body vertices\n",
              reference_h_s, ref.wall_s, static_cast<long long>(ref.result.report.steps),
              static_cast<long long>(ref.result.report.rejected_steps), ref.nodes.size(), problem.models.size(),
              problem.body.vertex_count());
  std::printf("  motion over the step (reference): tips max |dx| %.3f um; body vertices RMS |dx| %.3f um, max %.3f um\n",
              tip_max, body_motion.rms, body_motion.max);
  std::printf("  %7s  %-17s  %8s  %7s  %6s  %6s  %11s  %11s  %11s  %11s  %8s\n", "h [s]", "factorization",
              "wall [s]", "cpu [s]", "steps", "redone", "node max um", "node RMS um", "body RMS um", "body max um",
              "inverted");
  std::optional<Run> preset_run;
  Stats finest;  // node error of the smallest h (for the reference's own error)
  for (double h : steps_s)
    for (const BodyFactorization reuse :
         {BodyFactorization::per_run, BodyFactorization::per_global_step, BodyFactorization::per_internal_step}) {
      // per_run: the rest-state factor is made by the first repeat and read from the cache folder
      // by the next, as in a run (the best of the repeats is kept).
      Run r = simulate(problem, with_step(base, h, reuse), reuse == BodyFactorization::per_run ? repeats + 1 : repeats);
      const Stats node = point_stats(r.nodes, ref.nodes);
      const Stats body = vertex_stats(r.result.x, ref.result.x);
      std::printf("  %7g  %-17s  %8.3f  %7.3f  %6lld  %6lld  %11.2e  %11.2e  %11.2e  %11.2e  %8d\n", h,
                  factorization_name(reuse), r.wall_s, r.cpu_s, static_cast<long long>(r.result.report.steps),
                  static_cast<long long>(r.result.report.rejected_steps), node.max, node.rms, body.rms, body.max,
                  r.result.inverted);
      if (h == *std::min_element(steps_s.begin(), steps_s.end()) && reuse == BodyFactorization::per_internal_step)
        finest = node;
      if (std::abs(h - base.coupling.step_s) < 1e-12 && reuse == base.coupling.body_factorization)
        preset_run = std::move(r);
    }
  const double h_min = *std::min_element(steps_s.begin(), steps_s.end());
  std::printf("  the reference's own error, if first order in h (err ~ C (h - h_ref)): node RMS ~ %.1e um, max ~ %.1e "
              "um\n",
              finest.rms * reference_h_s / (h_min - reference_h_s), finest.max * reference_h_s / (h_min - reference_h_s));
  if (preset_run) {
    const PhaseTimes& t = preset_run->result.report.times;
    std::printf("  wall time by phase at the preset setting: body assembly %.3f s, body factorization %.3f s, "
                "filopodia %.3f s, coupling %.3f s, update %.3f s\n",
                t.body_assembly, t.body_factorization, t.trees, t.coupling, t.update);
  }
}

// ---- the preset over several steps ---------------------------------------------------------

/// The preset setting on several steps of the pipeline, each against its own reference (h_ref,
/// per_internal_step): the error after ΔT depends on what the step does (on the presets the worst
/// of these steps had 5–10× the error of the calmest), so one step's table does not show it.
void preset_steps_table(const Params& params, const Pipeline& pl, const std::vector<int>& steps,
                        double reference_h_s) {
  std::printf("  %5s  %6s  %6s  %8s  %11s  %11s  %11s  %13s\n", "step", "steps", "redone", "wall [s]", "node max um",
              "node RMS um", "body max um", "ref. tips um");
  double worst_um = 0.0, rms_sum = 0.0, steps_sum = 0.0;
  for (int step : steps) {
    const StepProblem problem = pl.problem(params, step);
    const Run ref = simulate(problem, with_step(problem.settings, reference_h_s, BodyFactorization::per_internal_step), 1);
    const Run r = simulate(problem, problem.settings, 1);
    const Stats node = point_stats(r.nodes, ref.nodes);
    const Stats body = vertex_stats(r.result.x, ref.result.x);
    const double tips = tip_max_distance(ref.nodes, tree_positions(problem, problem.beams, problem.x0), tree_tips(problem));
    std::printf("  %5d  %6lld  %6lld  %8.3f  %11.2e  %11.2e  %11.2e  %13.3f\n", step,
                static_cast<long long>(r.result.report.steps), static_cast<long long>(r.result.report.rejected_steps),
                r.wall_s, node.max, node.rms, body.max, tips);
    worst_um = std::max(worst_um, node.max);
    rms_sum += node.rms;
    steps_sum += static_cast<double>(r.result.report.steps);
    std::fflush(stdout);
  }
  const auto n = static_cast<double>(steps.size());
  std::printf("  over these steps: %.1f internal steps per frame, worst node error %.2e um, mean node RMS %.2e um "
              "(reference h = %g s, per_internal_step; ref. tips: the reference's largest tip motion over the step)\n",
              steps_sum / n, worst_um, rms_sum / n, reference_h_s);
}

// ---- beam element length ------------------------------------------------------------------

/// The same step with the filopodia discretized by beam elements of each length (the preset's
/// internal step and factorization), against the finest: errors over every tree node (the
/// beam nodes and the nodes interpolated between them, filopodium_model.h), over the branch tips
/// alone, and over the body vertices.
void beam_length_table(const Params& params, const Pipeline& pl, int step, const std::vector<double>& lengths_um,
                       double reference_um, int repeats) {
  auto problem_for = [&](double length_um) {
    Params p = params;
    p.deformation.beam_element_length_um = length_um;
    return pl.problem(p, step);
  };
  auto elements = [](const StepProblem& problem) {
    std::size_t n = 0;
    for (const auto& b : problem.beams) n += b.tree.elements().size();
    return n;
  };
  const StepProblem ref_problem = problem_for(reference_um);
  const Run ref = simulate(ref_problem, ref_problem.settings, 1);
  const auto tips = tree_tips(ref_problem);
  std::printf("  reference %g um: %zu beam elements, %.2f s wall, %lld internal steps; %zu tree nodes, %zu of them tips\n",
              reference_um, elements(ref_problem), ref.wall_s, static_cast<long long>(ref.result.report.steps),
              ref.nodes.size(), static_cast<std::size_t>(std::count(tips.begin(), tips.end(), true)));
  std::printf("  %11s  %8s  %8s  %7s  %6s  %11s  %11s  %11s  %11s\n", "length [um]", "elements", "wall [s]", "cpu [s]",
              "steps", "node max um", "node RMS um", "tip max um", "body max um");
  for (double length : lengths_um) {
    const StepProblem problem = problem_for(length);
    const Run r = simulate(problem, problem.settings, repeats);
    const Stats node = point_stats(r.nodes, ref.nodes);
    const double tip_max = tip_max_distance(r.nodes, ref.nodes, tips);
    const Stats body = vertex_stats(r.result.x, ref.result.x);
    std::printf("  %11g  %8zu  %8.3f  %7.3f  %6lld  %11.2e  %11.2e  %11.2e  %11.2e\n", length, elements(problem), r.wall_s,
                r.cpu_s, static_cast<long long>(r.result.report.steps), node.max, node.rms, tip_max, body.max);
  }
}

// ---- body mesh size -------------------------------------------------------------------------

/// Finds the rest tetrahedron containing a point (uniform grid of tetrahedron bounding boxes).
class TetLocator {
 public:
  TetLocator(const TetBody& body, double cell_um) : body_(body), cell_um_(cell_um) {
    lo_ = hi_ = body.rest_vertices().front();
    for (const auto& v : body.rest_vertices()) {
      lo_ = lo_.cwiseMin(v);
      hi_ = hi_.cwiseMax(v);
    }
    for (int a = 0; a < 3; ++a) n_[a] = std::max(1, static_cast<int>(std::ceil((hi_(a) - lo_(a)) / cell_um_)));
    cells_.resize(static_cast<std::size_t>(n_[0]) * n_[1] * n_[2]);
    const auto& T = body.tetrahedra();
    for (std::size_t t = 0; t < T.size(); ++t) {
      Eigen::Vector3d a = body.rest_vertices()[static_cast<std::size_t>(T[t][0])], b = a;
      for (int k = 1; k < 4; ++k) {
        a = a.cwiseMin(body.rest_vertices()[static_cast<std::size_t>(T[t][k])]);
        b = b.cwiseMax(body.rest_vertices()[static_cast<std::size_t>(T[t][k])]);
      }
      const auto i0 = index(a), i1 = index(b);
      for (int i = i0[0]; i <= i1[0]; ++i)
        for (int j = i0[1]; j <= i1[1]; ++j)
          for (int k = i0[2]; k <= i1[2]; ++k) cells_[flat(i, j, k)].push_back(static_cast<std::int32_t>(t));
    }
  }
  /// The tetrahedron containing X (barycentric coordinates ≥ −1e-9) and the coordinates, or −1.
  std::int32_t locate(const Eigen::Vector3d& X, Eigen::Vector4d& beta) const {
    if ((X.array() < lo_.array()).any() || (X.array() > hi_.array()).any()) return -1;
    const auto c = index(X);
    std::int32_t best = -1;
    double best_min = -1e-9;
    for (auto t : cells_[flat(c[0], c[1], c[2])]) {
      const auto& v = body_.tetrahedra()[static_cast<std::size_t>(t)];
      const auto& P = body_.rest_vertices();
      Eigen::Matrix3d D;
      for (int k = 0; k < 3; ++k)
        D.col(k) = P[static_cast<std::size_t>(v[static_cast<std::size_t>(k + 1)])] - P[static_cast<std::size_t>(v[0])];
      const Eigen::Vector3d b = D.lu().solve(X - P[static_cast<std::size_t>(v[0])]);
      const Eigen::Vector4d w(1.0 - b.sum(), b(0), b(1), b(2));
      if (w.minCoeff() > best_min) {
        best_min = w.minCoeff();
        best = t;
        beta = w;
      }
    }
    return best;
  }

 private:
  std::array<int, 3> index(const Eigen::Vector3d& X) const {
    std::array<int, 3> i{};
    for (int a = 0; a < 3; ++a)
      i[static_cast<std::size_t>(a)] = std::clamp(static_cast<int>((X(a) - lo_(a)) / cell_um_), 0, n_[a] - 1);
    return i;
  }
  std::size_t flat(int i, int j, int k) const {
    return (static_cast<std::size_t>(k) * static_cast<std::size_t>(n_[1]) + static_cast<std::size_t>(j)) *
               static_cast<std::size_t>(n_[0]) +
           static_cast<std::size_t>(i);
  }
  const TetBody& body_;
  double cell_um_;
  Eigen::Vector3d lo_, hi_;
  std::array<int, 3> n_{};
  std::vector<std::vector<std::int32_t>> cells_;
};

struct MeshRun {
  double mesh_size_um = 0.0, mesh_s = 0.0, wall_s = 0.0, cpu_s = 0.0;
  geometry::MeshQuality quality;
  std::optional<TetBody> body;
  StepResult result;
};

/// Positions y of the sample points and their deformation d = y − (R X + t), (R, t) the
/// least-squares rigid motion of the samples X → y.
void sample(const MeshRun& m, const std::vector<Eigen::Vector3d>& X, std::vector<Eigen::Vector3d>& y,
            std::vector<Eigen::Vector3d>& d) {
  const TetLocator locator(*m.body, m.mesh_size_um);
  y.clear();
  for (const auto& p : X) {
    Eigen::Vector4d beta;
    const auto t = locator.locate(p, beta);
    if (t < 0) throw std::logic_error("sample point outside a mesh");
    Eigen::Vector3d q = Eigen::Vector3d::Zero();
    for (int k = 0; k < 4; ++k)
      q += beta(k) * m.result.x.segment<3>(3 * m.body->tetrahedra()[static_cast<std::size_t>(t)][static_cast<std::size_t>(k)]);
    y.push_back(q);
  }
  Eigen::Vector3d cX = Eigen::Vector3d::Zero(), cy = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < X.size(); ++i) {
    cX += X[i];
    cy += y[i];
  }
  cX /= static_cast<double>(X.size());
  cy /= static_cast<double>(X.size());
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < X.size(); ++i) M += (y[i] - cy) * (X[i] - cX).transpose();
  const Eigen::Matrix3d R = nearest_rotation(M);
  d.clear();
  for (std::size_t i = 0; i < X.size(); ++i) d.push_back(y[i] - (cy + R * (X[i] - cX)));
}

double rms_norm(const std::vector<Eigen::Vector3d>& a) {
  return stats(a.size(), [&](std::size_t i) { return a[i].norm(); }).rms;
}

void mesh_size_table(const Params& p, const StepProblem& problem, std::vector<double> sizes_um, double reference_um,
                     int repeats) {
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  Rng shape_rng(seed, "geometry-cell", 0, 0);  // the stream of geometry --init
  const geometry::StarBody star(p.cell, shape_rng);
  const StepSettings settings = problem.settings;  // the preset's h and factorization
  std::vector<MeshRun> runs;
  sizes_um.push_back(reference_um);
  for (double size : sizes_um) {
    MeshRun m;
    m.mesh_size_um = size;
    auto t0 = Clock::now();
    const geometry::TetMesh mesh = geometry::mesh_star_body(star, size, m.quality);
    m.mesh_s = seconds_since(t0);
    m.body.emplace(mesh.vertices, mesh.tetrahedra, body_material(p.deformation));
    const Eigen::VectorXd x0 = m.body->rest_positions();
    best_time(size == reference_um ? 1 : repeats, m.wall_s, m.cpu_s, [&] {
      m.result = advance(*m.body, x0, Eigen::VectorXd::Zero(x0.size()), {}, problem.loads, settings);
    });
    runs.push_back(std::move(m));
  }
  // Sample points: vertices and tetrahedron centroids of the coarsest mesh inside every rest mesh.
  std::vector<Eigen::Vector3d> X;
  {
    std::vector<TetLocator> locators;
    for (const auto& m : runs) locators.emplace_back(*m.body, m.mesh_size_um);
    std::vector<Eigen::Vector3d> candidates = runs.front().body->rest_vertices();
    for (const auto& t : runs.front().body->tetrahedra()) {
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      for (auto v : t) c += 0.25 * runs.front().body->rest_vertices()[static_cast<std::size_t>(v)];
      candidates.push_back(c);
    }
    for (const auto& v : candidates) {
      bool inside = true;
      Eigen::Vector4d beta;
      for (const auto& l : locators) inside = inside && l.locate(v, beta) >= 0;
      if (inside) X.push_back(v);
    }
  }
  std::vector<Eigen::Vector3d> y_ref, d_ref, y, d;
  sample(runs.back(), X, y_ref, d_ref);
  std::vector<Eigen::Vector3d> u_ref;
  for (std::size_t i = 0; i < X.size(); ++i) u_ref.push_back(y_ref[i] - X[i]);
  const double u_rms = rms_norm(u_ref), d_rms = rms_norm(d_ref);
  std::printf("  reference mesh %.2g um; %zu sample points (vertices and tet centroids of the %.2g um mesh inside every mesh); h = %g s, "
              "%s; reference RMS displacement %.3f um, RMS deformation %.4f um\n",
              reference_um, X.size(), runs.front().mesh_size_um, settings.coupling.step_s,
              factorization_name(settings.coupling.body_factorization), u_rms, d_rms);
  std::printf("  %9s  %8s  %8s  %8s  %8s  %8s  %6s  %6s  %21s  %21s  %8s\n", "size [um]", "vertices", "tets",
              "mesh [s]", "wall [s]", "cpu [s]", "steps", "redone", "displ. RMS/max um", "deform. RMS/max um", "rel. def");
  for (const auto& m : runs) {
    sample(m, X, y, d);
    const Stats u = point_stats(y, y_ref), e = point_stats(d, d_ref);
    const bool is_ref = &m == &runs.back();
    std::printf("  %9.2g  %8lld  %8lld  %8.2f  %8.2f  %8.2f  %6lld  %6lld  %10.2e/%-10.2e  %10.2e/%-10.2e  %8s\n",
                m.mesh_size_um, static_cast<long long>(m.quality.vertex_count),
                static_cast<long long>(m.quality.tetrahedron_count), m.mesh_s, m.wall_s, m.cpu_s,
                static_cast<long long>(m.result.report.steps), static_cast<long long>(m.result.report.rejected_steps), u.rms, u.max, e.rms, e.max,
                is_ref ? "(ref)" : fmt::format("{:.1f}%", 100.0 * e.rms / d_rms).c_str());
  }
}

}  // namespace

int main(int argc, char** argv) {
  filogen::enable_huge_pages(argv);  // as the modules run (common/huge_pages.h)
  // The presets' sequences have 30 frames (T_lim 580 s, ΔT 20 s): Table II's averages are over
  // such a sequence, so the one-off factorization of the first step is spread over 29 steps.
  int frames = 29;
  bool quick = false, keep = false;  // --keep: leave the pipeline's files in the temporary folder
  bool speed_only = false;           // --speed-only: the DM wall times, no convergence tables
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--frames" && i + 1 < argc) {
      frames = std::atoi(argv[++i]);
    } else if (a == "--quick") {
      quick = true;
    } else if (a == "--keep") {
      keep = true;
    } else if (a == "--speed-only") {
      speed_only = true;
    } else {
      std::fprintf(stderr, "usage: filogen-bench-deformation [--frames N] [--quick] [--speed-only] [--keep]\n");
      return 2;
    }
  }
  if (quick) frames = std::min(frames, 2);
  const int table_step = std::min(frames, 6);  // the convergence tables re-simulate this step
  std::printf("load average at start (1, 5, 15 min): %s; wall times include waiting for other programs, cpu times "
              "are this process's user + system time over all threads; table rows: best of %d runs\n",
              load_average().c_str(), quick ? 1 : 2);
  const std::vector<double> steps_s = quick ? std::vector<double>{5, 0.5} : std::vector<double>{10, 5, 2, 1, 0.5, 0.25};
  const double reference_h_s = quick ? 0.1 : 0.05;
  const std::vector<double> sizes_um = quick ? std::vector<double>{2.4, 1.2} : std::vector<double>{2.4, 1.8, 1.2, 0.9};
  const double reference_size_um = quick ? 0.9 : 0.6;
  const std::vector<double> beam_lengths_um = quick ? std::vector<double>{0.5} : std::vector<double>{0.125, 0.25, 0.5, 1.0};
  const double reference_beam_um = quick ? 0.25 : 0.0625;
  const int repeats = quick ? 1 : 2;  // timed runs per row (best kept); the references run once

  filogen::log::set_level(filogen::log::Level::warn);
  const fs::path root = fs::temp_directory_path() / fmt::format("filogen-bench-deformation-{}", getpid());
  struct Preset {
    const char* name;
    const char* file;
    double table_ii_s;
  };
  const Preset presets[] = {{"overexpressing", "examples/overexpressing.toml", 8.0},
                            {"phospho-defective", "examples/phospho_defective.toml", 3.0}};
  std::vector<Pipeline> pipelines;
  std::printf("DM wall time per ΔT (deformation module run(), %d steps after the initial one, %d threads)\n", frames,
              default_threads());
  for (const auto& preset : presets) {
    Pipeline p;
    p.dir = root / preset.name;
    fs::create_directories(p.dir);
    p.params = resolved_params(fs::path(FILOGEN_SOURCE_DIR) / preset.file, p.dir);
    p.init();
    std::vector<double> times;
    for (int n = 1; n <= frames; ++n) times.push_back(p.step(n));
    double total = 0.0;
    for (double t : times) total += t;
    const double mean = total / frames, first = times.front();
    std::sort(times.begin(), times.end());
    const double median = times[times.size() / 2], worst = times.back();
    // The first step also factorizes the body's rest-state matrix for the run (per_run), once.
    std::printf("  %-18s mean %.3f s/frame (median %.3f s, worst %.3f s, the first step %.3f s) = %.0fx faster than "
                "Table II's %.0f s\n",
                preset.name, mean, median, worst, first, preset.table_ii_s / mean, preset.table_ii_s);
    pipelines.push_back(p);
  }
  std::fflush(stdout);

  for (std::size_t k = 0; k < (speed_only ? 0 : pipelines.size()); ++k) {
    const Pipeline& pl = pipelines[k];
    const Params params = load_params(pl.params);
    // Step 6 of the pipeline: the body has turned and moved away from its rest state.
    const StepProblem problem = pl.problem(params, table_step);

    std::printf("\nInternal step h, %s, step %d of the pipeline (ΔT = %g s, preset h = %g s, %s): wall time of "
                "advance() and the error after ΔT against the reference, over filopodium tree nodes and body vertices\n",
                presets[k].name, table_step, global_step_s(problem.settings), params.deformation.internal_step_s,
                params.deformation.body_factorization.c_str());
    internal_step_table(problem, steps_s, reference_h_s, repeats);
    std::fflush(stdout);

    std::printf("\nBeam element length, %s, step %d of the pipeline (preset %g um, h = %g s, %s): wall time of "
                "advance() and the error after ΔT against the finest length\n",
                presets[k].name, table_step, params.deformation.beam_element_length_um,
                params.deformation.internal_step_s, params.deformation.body_factorization.c_str());
    beam_length_table(params, pl, table_step, beam_lengths_um, reference_beam_um, repeats);
    std::fflush(stdout);

    std::printf("\nBody mesh size, %s: the star body of geometry --init meshed at each size, body only (no "
                "filopodia), loads of step 1 (its pressure field, a function of rest position, and the handle motion); "
                "displacement x - X and deformation (rigid fit of the samples removed) against the finest mesh\n",
                presets[k].name);
    mesh_size_table(params, problem, sizes_um, reference_size_um, repeats);
    std::fflush(stdout);

    std::vector<int> steps;
    for (int step : {3, 6, 9, 12, 15, 18, 20, 24, 28})
      if (step <= frames) steps.push_back(step);
    std::printf("\nThe preset setting over several steps, %s (h = %g s, %s): internal steps and the error after ΔT, "
                "each step against its own reference\n",
                presets[k].name, params.deformation.internal_step_s, params.deformation.body_factorization.c_str());
    preset_steps_table(params, pl, steps.empty() ? std::vector<int>{frames} : steps, quick ? 0.2 : 0.1);
    std::fflush(stdout);
  }
  if (keep)
    std::printf("\npipeline files kept in %s\n", root.string().c_str());
  else
    fs::remove_all(root);
  return 0;
}
