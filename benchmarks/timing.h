// SPDX-License-Identifier: GPL-3.0-or-later
// Timing helpers shared by the benchmark programs.
#pragma once
#include <chrono>
#include <string>
#include <vector>

#include "common/module_contract.h"

namespace filogen::bench {

/// Seconds on the steady clock (differences are wall times).
inline double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// Runs module `m` in process as its executable would with the command-line arguments `args`
/// (argv[0] excluded): parse_module_command_line, which validates the parameters and every input
/// file, then `run`. Returns the wall time of both [s]; `parse_s`, when given, gets the first's.
inline double module_wall_s(Module m, void (*run)(const ModuleInvocation&), std::vector<std::string> args,
                            double* parse_s = nullptr) {
  args.insert(args.begin(), "filogen-bench");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  const double t0 = now_s();
  const auto inv = parse_module_command_line(m, "in-process benchmark run", static_cast<int>(argv.size()), argv.data());
  if (parse_s) *parse_s = now_s() - t0;
  run(*inv);
  return now_s() - t0;
}

}  // namespace filogen::bench
