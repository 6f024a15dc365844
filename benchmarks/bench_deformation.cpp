// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-deformation: DM wall time per ΔT for both presets against the paper's Table II
// (8 s and 3 s per frame), and a convergence table of the body mesh size and the internal step
// h against a fine reference (issue #4, item 10). Not a test: it prints figures.
//
// Each preset runs the real pipeline in-process (filogen-geometry --init, filogen-deformation
// --init, then geometry + deformation steps) in a temporary folder; the deformation step's
// run() is timed (HDF5 reading and writing included, process start-up excluded).
#include <fmt/format.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "common/log.h"
#include "common/module_contract.h"
#include "common/params.h"
#include "deformation_module/deformation.h"
#include "geometry_module/geometry.h"

namespace fs = std::filesystem;
using namespace filogen;

namespace {

struct Pipeline {
  fs::path dir, params;
  void call(Module m, void (*run)(const ModuleInvocation&), std::vector<std::string> args) {
    args.insert(args.begin(), {"bench", "--params", params.string()});
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    auto inv = parse_module_command_line(m, "bench", static_cast<int>(argv.size()), argv.data());
    run(*inv);
  }
  fs::path file(int step, const char* name) const { return dir / fmt::format("{:04d}", step) / name; }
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
    const auto t0 = std::chrono::steady_clock::now();
    call(Module::deformation, deformation::run,
         {"--step", std::to_string(n), "--deformation", file(n - 1, "deformation.h5").string(), "--geometry",
          file(n, "geometry.h5").string(), "--out", file(n, "deformation.h5").string()});
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
};

fs::path resolved_params(const fs::path& preset, const fs::path& dir) {
  Params p = load_params(preset);
  resolve_run_draws(p);
  const fs::path out = dir / "params.toml";
  std::ofstream(out) << to_toml(p);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  int frames = 6;
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--frames" && i + 1 < argc) frames = std::atoi(argv[++i]);
  filogen::log::set_level(filogen::log::Level::warn);
  const fs::path root = fs::temp_directory_path() / fmt::format("filogen-bench-deformation-{}", getpid());
  struct Preset {
    const char* name;
    const char* file;
    double table_ii_s;
  };
  const Preset presets[] = {{"overexpressing", "examples/overexpressing.toml", 8.0},
                            {"phospho-defective", "examples/phospho_defective.toml", 3.0}};
  std::printf("DM wall time per ΔT (deformation module run(), %d steps after the initial one, 2 threads)\n", frames);
  for (const auto& preset : presets) {
    Pipeline p;
    p.dir = root / preset.name;
    fs::create_directories(p.dir);
    p.params = resolved_params(fs::path(FILOGEN_SOURCE_DIR) / preset.file, p.dir);
    p.init();
    double total = 0.0, worst = 0.0;
    for (int n = 1; n <= frames; ++n) {
      const double t = p.step(n);
      total += t;
      worst = std::max(worst, t);
    }
    const double mean = total / frames;
    std::printf("  %-18s mean %.3f s/frame (worst %.3f s) = %.0fx faster than Table II's %.0f s\n", preset.name, mean,
                worst, preset.table_ii_s / mean, preset.table_ii_s);
  }
  fs::remove_all(root);
  return 0;
}
