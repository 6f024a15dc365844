// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-growth: speed and accuracy of the filament-growth methods (issue #3).
//
// For each preset (examples/overexpressing.toml, examples/phospho_defective.toml) it prints
//   - the geometry module's growth wall time per ΔT for the whole initial scene (N_φ filopodia)
//     with every method, against the paper's Table II GM time per frame;
//   - for one typical filopodium, over R replicas (different streams, per-filopodium draws
//     redrawn per replica), the distribution of its length after ΔT with every method: mean and
//     standard deviation, events per second, and the error of each approximation against the exact
//     method as the Kolmogorov–Smirnov statistic and the Wasserstein-1 distance.
// Usage: filogen-bench-growth [--replicas R] [--threads T] [--preset NAME]
#include <fmt/format.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstring>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "common/huge_pages.h"
#include "common/parallel.h"
#include "common/params.h"
#include "common/rng.h"
#include "geometry_module/filament_growth.h"
#include "benchmarks/timing.h"

using namespace filogen;
using namespace filogen::geometry;

namespace {

using bench::now_s;

/// A straight filopodium as the geometry module starts it: n_f filaments at l_0, a_0 per compartment.
GrowthState initial_filopodium(const Params& p, std::uint64_t entity, bool whole_counts) {
  const GrowthConstants c = GrowthConstants::from(p.growth);
  GrowthState s;
  s.branches.push_back(GrowthBranch{});
  const double l0 = entity_value(p.filopodia.initial_length_um, p.run.seed, "filopodia.initial_length_um", entity);
  for (std::int64_t n = 0; n < p.growth.filaments; ++n) s.filaments.push_back({l0, 0});
  s.retrograde_um_per_s =
      1e-3 * entity_value(p.growth.retrograde_flow_nm_per_s, p.run.seed, "growth.retrograde_flow_nm_per_s", entity);
  s.membrane_force_pn = entity_value(p.growth.membrane_force_pn, p.run.seed, "growth.membrane_force_pn", entity);
  s.fit_compartments(c.compartment_um);
  for (double& a : s.branches[0].monomers) a = whole_counts ? std::round(c.bulk_monomers) : c.bulk_monomers;
  return s;
}

struct Sample {
  std::vector<double> lengths;
  double wall_s = 0.0;      // summed over replicas (CPU time of the simulations)
  std::int64_t events = 0;
};

/// A method with its hybrid step (ignored by the others).
struct Variant {
  std::string name;
  GrowthMethod method;
  double hybrid_step_s;
};

Sample replicate(const Params& p, const Variant& v, int replicas, unsigned threads) {
  GrowthConstants c = GrowthConstants::from(p.growth);
  c.hybrid_step_s = v.hybrid_step_s;
  const GrowthMethod m = v.method;
  Sample out;
  out.lengths.resize(static_cast<std::size_t>(replicas));
  std::vector<double> wall(out.lengths.size());
  std::vector<std::int64_t> events(out.lengths.size());
  parallel_for(static_cast<std::int64_t>(out.lengths.size()), static_cast<int>(threads), [&](std::int64_t i) {
    const auto r = static_cast<std::size_t>(i);
    GrowthState s = initial_filopodium(p, 1 + r, m != GrowthMethod::hybrid);
    Rng rng(static_cast<std::uint64_t>(p.run.seed), "bench-growth", 1, r);
    GrowthStats stats;
    const double t0 = now_s();
    evolve(s, c, m, p.run.delta_t_s, rng, stats);
    wall[r] = now_s() - t0;
    events[r] = stats.events;
    out.lengths[r] = s.length();
  });
  for (std::size_t r = 0; r < wall.size(); ++r) {
    out.wall_s += wall[r];
    out.events += events[r];
  }
  std::sort(out.lengths.begin(), out.lengths.end());
  return out;
}

double ks_statistic(const std::vector<double>& a, const std::vector<double>& b) {
  std::size_t i = 0, j = 0;
  double d = 0.0;
  while (i < a.size() && j < b.size()) {
    const double x = std::min(a[i], b[j]);
    while (i < a.size() && a[i] <= x) ++i;
    while (j < b.size() && b[j] <= x) ++j;
    d = std::max(d, std::abs(static_cast<double>(i) / a.size() - static_cast<double>(j) / b.size()));
  }
  return d;
}

/// W1 between two empirical distributions of equal size: mean |a_(i) − b_(i)| of sorted samples.
double wasserstein1(const std::vector<double>& a, const std::vector<double>& b) {
  double sum = 0.0;
  for (std::size_t i = 0; i < a.size(); ++i) sum += std::abs(a[i] - b[i]);
  return sum / static_cast<double>(a.size());
}

double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}
double sd(const std::vector<double>& v) {
  const double m = mean(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

}  // namespace

int main(int argc, char** argv) {
  filogen::enable_huge_pages(argv);  // as the modules run (common/huge_pages.h)
  int replicas = 200;
  unsigned threads = std::max(1u, std::thread::hardware_concurrency());
  std::string only;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--replicas")) replicas = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--threads")) threads = static_cast<unsigned>(std::atoi(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--preset")) only = argv[i + 1];
  }
  struct Preset {
    const char* name;
    double paper_gm_s;  // Table II, GM time per frame
  };
  const Preset presets[] = {{"overexpressing", 20.0}, {"phospho_defective", 173.0}};
  const std::vector<Variant> variants = {{"exact", GrowthMethod::exact, 0.0},
                                         {"hybrid h=0.5ms", GrowthMethod::hybrid, 0.0005},
                                         {"hybrid h=2ms", GrowthMethod::hybrid, 0.002},
                                         {"hybrid h=10ms", GrowthMethod::hybrid, 0.01},
                                         {"reaction_limited", GrowthMethod::reaction_limited, 0.0}};
  fmt::print("filogen-bench-growth: {} replicas, {} threads\n", replicas, threads);
  for (const Preset& preset : presets) {
    if (!only.empty() && only != preset.name) continue;
    Params p = load_params(std::string(FILOGEN_SOURCE_DIR) + "/examples/" + preset.name + ".toml");
    resolve_run_draws(p);
    fmt::print("\n== {} (ΔT = {} s, N_φ = {}, n_f = {}, preset method: {}, hybrid_step_s = {})\n", preset.name,
               p.run.delta_t_s, p.filopodia.count, p.growth.filaments, p.growth.method, p.growth.hybrid_step_s);
    // Whole scene, one ΔT, on `threads` threads (as the module runs it).
    fmt::print("{:<18} {:>14} {:>16}\n", "method", "GM s / frame", "vs Table II");
    for (const Variant& v : variants) {
      const GrowthMethod m = v.method;
      GrowthConstants c = GrowthConstants::from(p.growth);
      c.hybrid_step_s = v.hybrid_step_s;
      std::vector<GrowthState> scene;
      for (std::int64_t k = 0; k < p.filopodia.count; ++k) scene.push_back(initial_filopodium(p, 1 + k, m != GrowthMethod::hybrid));
      const double t0 = now_s();
      parallel_for(static_cast<std::int64_t>(scene.size()), static_cast<int>(threads), [&](std::int64_t i) {
        const auto k = static_cast<std::size_t>(i);
        Rng rng(static_cast<std::uint64_t>(p.run.seed), "geometry", 1, 1 + k);
        GrowthStats stats;
        evolve(scene[k], c, m, p.run.delta_t_s, rng, stats);
      });
      const double wall = now_s() - t0;
      fmt::print("{:<18} {:>14.4f} {:>15.0f}x\n", v.name, wall, preset.paper_gm_s / wall);
    }
    // One filopodium, R replicas: distribution of the length after ΔT.
    const Sample exact = replicate(p, variants[0], replicas, threads);
    fmt::print("\nlength after ΔT over {} replicas of one filopodium (CPU s per replica; error against exact)\n", replicas);
    fmt::print("{:<18} {:>10} {:>10} {:>12} {:>14} {:>9} {:>8} {:>10}\n", "method", "mean µm", "sd µm", "s/replica",
               "events|steps/s", "speedup", "KS", "W1 µm");
    for (const Variant& v : variants) {
      const Sample s = v.method == GrowthMethod::exact ? exact : replicate(p, v, replicas, threads);
      const double per = s.wall_s / replicas;
      fmt::print("{:<18} {:>10.4f} {:>10.4f} {:>12.5f} {:>14.3g} {:>8.0f}x {:>8.3f} {:>10.4f}\n", v.name, mean(s.lengths),
                 sd(s.lengths), per, s.events / s.wall_s, exact.wall_s / s.wall_s, ks_statistic(s.lengths, exact.lengths),
                 wasserstein1(s.lengths, exact.lengths));
    }
    fmt::print("(KS critical value at α = 0.05 for two samples of {}: {:.3f})\n", replicas,
               1.358 * std::sqrt(2.0 / replicas));
  }
  return 0;
}
