// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/module_contract.h"

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/error.h"
#include "common/huge_pages.h"
#include "common/log.h"
#include "common/sha256.h"
#include "common/text.h"
#include "common/version.h"

namespace filogen {
namespace {
const std::vector<std::string> module_names = {"geometry", "deformation", "texture", "microscope"};

std::string flag_list(const std::vector<InputSpec>& inputs) {
  std::vector<std::string> flags;
  for (const auto& in : inputs) flags.push_back("--" + in.flag);
  return flags.empty() ? "none" : join(flags, ", ");
}
}  // namespace

std::string to_string(Module m) { return module_names.at(static_cast<std::size_t>(m)); }
std::string executable_name(Module m) { return "filogen-" + to_string(m); }

Module module_from_name(const std::string& name) {
  for (std::size_t i = 0; i < module_names.size(); ++i)
    if (module_names[i] == name) return static_cast<Module>(i);
  throw UsageError(fmt::format("module '{}' does not exist: allowed {}{}", name, join(module_names, ", "),
                               did_you_mean(name, module_names)));
}

FileKind output_kind(Module m) {
  switch (m) {
    case Module::geometry: return FileKind::geometry;
    case Module::deformation: return FileKind::deformation;
    case Module::texture: return FileKind::texture;
    case Module::microscope: return FileKind::image;
  }
  return FileKind::image;
}

const std::vector<InputSpec>& module_inputs(Module m, bool init) {
  static const std::vector<InputSpec> none;
  static const std::vector<InputSpec> geometry_step = {
      {"geometry", FileKind::geometry, -1, "previous step's geometry.h5 (filopodium trees and filaments)"},
      {"deformation", FileKind::deformation, -1, "previous step's deformation.h5 (growth follows the deformed shape)"}};
  static const std::vector<InputSpec> deformation_init = {
      {"geometry", FileKind::geometry, 0, "step 0 geometry.h5 with the initial body mesh and filopodia"}};
  static const std::vector<InputSpec> deformation_step = {
      {"deformation", FileKind::deformation, -1, "previous step's deformation.h5 (state to continue from)"},
      {"geometry", FileKind::geometry, 0, "this step's geometry.h5 (grown trees, tip forces)"}};
  static const std::vector<InputSpec> texture_init = {
      {"deformation", FileKind::deformation, 0, "step 0 deformation.h5"}};
  static const std::vector<InputSpec> texture_step = {
      {"prev-deformation", FileKind::deformation, -1, "previous step's deformation.h5"},
      {"deformation", FileKind::deformation, 0, "this step's deformation.h5"},
      {"texture", FileKind::texture, -1, "previous step's texture.h5 (particles to advect)",
       {"/particles/body/tetrahedron", "/particles/body/barycentric"},
       {"/particles/body/tetrahedron", "/particles/body/barycentric"}}};  // checked as the phantom bins them
  static const std::vector<InputSpec> microscope_any = {
      {"texture", FileKind::texture, 0, "this step's texture.h5 (phantom to image)", {"/phantom"}}};
  switch (m) {
    case Module::geometry: return init ? none : geometry_step;
    case Module::deformation: return init ? deformation_init : deformation_step;
    case Module::texture: return init ? texture_init : texture_step;
    case Module::microscope: return microscope_any;
  }
  return none;
}

std::filesystem::path StepPaths::step_dir(const std::filesystem::path& run_dir, std::int64_t step) {
  return run_dir / "steps" / fmt::format("{:04}", step);
}
std::filesystem::path StepPaths::file(const std::filesystem::path& run_dir, std::int64_t step, FileKind kind) {
  return step_dir(run_dir, step) / schema(kind).file_name;
}
std::filesystem::path StepPaths::tiff(const std::filesystem::path& run_dir, std::int64_t step) {
  return run_dir / "images" / fmt::format("t{:03}.tif", step);
}

std::vector<std::string> module_arguments(Module m, std::int64_t step, const std::filesystem::path& run_dir) {
  const bool init = step == 0;
  std::vector<std::string> args = {"--params", (run_dir / "params.toml").string(), "--step", std::to_string(step)};
  if (init) args.push_back("--init");
  for (const InputSpec& in : module_inputs(m, init)) {
    args.push_back("--" + in.flag);
    args.push_back(StepPaths::file(run_dir, step + in.step_offset, in.kind).string());
  }
  args.push_back("--out");
  args.push_back(StepPaths::file(run_dir, step, output_kind(m)).string());
  if (m == Module::microscope) {
    args.push_back("--tiff");
    args.push_back(StepPaths::tiff(run_dir, step).string());
  }
  args.push_back("--cache-dir");
  args.push_back((run_dir / "cache").string());
  return args;
}

const h5::Reader& ModuleInvocation::open(const std::string& flag) const {
  const auto it = inputs.find(flag);
  if (it == inputs.end()) throw std::logic_error("no input --" + flag + " in this invocation");
  return it->second;
}

h5::Provenance ModuleInvocation::provenance() const {
  h5::Provenance p;
  p.module = executable_name(module);
  p.module_version = FILOGEN_VERSION;
  p.step = step;
  p.delta_t_s = params.run.delta_t_s;
  p.time_s = static_cast<double>(step) * params.run.delta_t_s;
  p.params_sha256 = params_sha256;
  return p;
}

std::optional<ModuleInvocation> parse_module_command_line(Module m, const std::string& summary, int argc,
                                                          char** argv) {
  CLI::App app(summary, executable_name(m));
  app.set_version_flag("--version", executable_name(m) + " " FILOGEN_VERSION);
  ModuleInvocation inv;
  inv.module = m;
  std::string params_file, out, tiff, cache_dir, log_level;
  std::map<std::string, std::string> given;
  app.add_option("--params", params_file, "resolved parameter file (OUT/params.toml)")->required();
  app.add_option("--step", inv.step, "global step to produce (0 with --init)")->required()->check(CLI::NonNegativeNumber);
  app.add_flag("--init", inv.init, "produce the initial state (step 0)");
  std::map<std::string, std::string> meanings;  // a flag used at step 0 and later gets both meanings
  for (bool init : {true, false})
    for (const InputSpec& in : module_inputs(m, init)) {
      std::string& text = meanings[in.flag];
      const std::string when = init ? "at step 0: " : "later: ";
      text += (text.empty() ? "" : "; ") + when + in.meaning;
    }
  for (const auto& [flag, text] : meanings) app.add_option("--" + flag, given[flag], text);
  app.add_option("--out", out, fmt::format("output file ({}.h5 layout), written atomically",
                                           to_string(output_kind(m))))->required();
  if (m == Module::microscope) app.add_option("--tiff", tiff, "also write the frame as an ImageJ TIFF here");
  app.add_option("--cache-dir", cache_dir, "folder for reusable state (e.g. FFTW wisdom)");
  app.add_option("--log-level", log_level, "error | warn | info | debug (default: FILOGEN_LOG_LEVEL or info)");
  app.footer(fmt::format(
      "Inputs at step 0 (--init): {}. Inputs at later steps: {}.\n"
      "Exit codes: 0 ok, 1 internal error, 2 bad argument or parameter, 3 bad input file, 4 output not\n"
      "writable, 5 numerical failure, 6 not implemented. See the README, \"Module contract\".",
      flag_list(module_inputs(m, true)), flag_list(module_inputs(m, false))));
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp&) {
    std::fputs(app.help().c_str(), stdout);
    return std::nullopt;
  } catch (const CLI::CallForVersion&) {
    std::puts((executable_name(m) + " " FILOGEN_VERSION).c_str());
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    throw UsageError(fmt::format("{} (see {} --help)", e.what(), executable_name(m)));
  }
  if (!log_level.empty()) log::set_level(log::parse_level(log_level));
  if (inv.init != (inv.step == 0))
    throw UsageError(inv.init ? fmt::format("--init produces step 0, but --step is {}", inv.step)
                              : "--step 0 is the initial state: add --init");

  inv.params_file = params_file;
  inv.params = load_params(params_file);
  inv.params_sha256 = sha256_file(params_file);
  inv.out = out;
  if (!tiff.empty()) inv.tiff = tiff;
  if (!cache_dir.empty()) inv.cache_dir = cache_dir;
  const auto out_dir = inv.out.has_parent_path() ? inv.out.parent_path() : std::filesystem::path(".");
  if (!std::filesystem::is_directory(out_dir))
    throw UsageError(fmt::format("--out {}: the folder {} does not exist", out, out_dir.string()));

  const auto& expected = module_inputs(m, inv.init);
  for (const auto& [flag, value] : given) {
    const bool wanted = std::any_of(expected.begin(), expected.end(), [&](const InputSpec& s) { return s.flag == flag; });
    if (!value.empty() && !wanted)
      throw UsageError(fmt::format("--{} is not an input {}; inputs: {}", flag,
                                   inv.init ? "at step 0 (--init)" : "after step 0", flag_list(expected)));
  }
  for (const InputSpec& in : expected) {
    const std::string& value = given[in.flag];
    if (value.empty()) throw UsageError(fmt::format("--{} is required: {}", in.flag, in.meaning));
    h5::Reader reader(value, in.kind, in.uses, in.checked_by_module);  // validates the file against its schema
    const FileSummary& s = reader.summary();
    const std::int64_t want_step = inv.step + in.step_offset;
    const auto file_step = std::stoll(s.attributes.at("step"));
    if (file_step != want_step)
      throw InputError(fmt::format("--{} {}: the file belongs to step {}, but step {} needs step {}", in.flag, value,
                                   file_step, inv.step, want_step));
    if (s.attributes.at("params_sha256") != inv.params_sha256)
      log::warn("--{} {} was written with different parameters (sha256 {} ≠ {})", in.flag, value,
                s.attributes.at("params_sha256").substr(0, 12), inv.params_sha256.substr(0, 12));
    inv.inputs.emplace(in.flag, std::move(reader));
  }
  return inv;
}

}  // namespace filogen

namespace filogen {
namespace {
struct ModuleMainState {
  Module module;
  const char* summary;
  void (*run)(const ModuleInvocation&);
};
ModuleMainState* current_module = nullptr;

int module_body(int argc, char** argv) {
  const auto inv = parse_module_command_line(current_module->module, current_module->summary, argc, argv);
  if (inv) current_module->run(*inv);
  return 0;
}
}  // namespace

int module_main(Module m, const char* summary, void (*run)(const ModuleInvocation&), int argc, char** argv) {
  enable_huge_pages(argv);
  ModuleMainState state{m, summary, run};
  current_module = &state;
  return run_main(executable_name(m).c_str(), module_body, argc, argv);
}
}  // namespace filogen
