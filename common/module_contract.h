// SPDX-License-Identifier: GPL-3.0-or-later
// The command-line contract between the supervisor and the four module executables
// (DESIGN.md, "Processes and data flow"). The supervisor builds command lines from it and every
// module parses its own with it, so the two cannot drift apart. A user's own module honours
// the same contract (README, "Swapping a module"):
//
//   filogen-geometry    --params P --step 0 --init --out S0/geometry.h5
//   filogen-geometry    --params P --step N --geometry S(N-1)/geometry.h5 --deformation S(N-1)/deformation.h5
//                       --out SN/geometry.h5
//   filogen-deformation --params P --step 0 --init --geometry S0/geometry.h5 --out S0/deformation.h5
//   filogen-deformation --params P --step N --deformation S(N-1)/deformation.h5 --geometry SN/geometry.h5
//                       --out SN/deformation.h5
//   filogen-texture     --params P --step 0 --init --deformation S0/deformation.h5 --out S0/texture.h5
//   filogen-texture     --params P --step N --prev-deformation S(N-1)/deformation.h5
//                       --deformation SN/deformation.h5 --texture S(N-1)/texture.h5 --out SN/texture.h5
//   filogen-microscope  --params P --step N [--init] --texture SN/texture.h5 --out SN/image.h5
//                       [--tiff OUT/images/tNNN.tif]
//
// Every module also accepts --cache-dir DIR (reusable state such as FFTW wisdom) and
// --log-level LEVEL. Outputs are written atomically; exit codes are those of common/error.h.
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "common/h5.h"
#include "common/params.h"
#include "common/schema.h"

namespace filogen {

enum class Module { geometry, deformation, texture, microscope };
constexpr std::array<Module, 4> all_modules = {Module::geometry, Module::deformation, Module::texture,
                                               Module::microscope};
std::string to_string(Module m);            ///< "geometry"
std::string executable_name(Module m);      ///< "filogen-geometry"
/// "texture" → Module::texture; throws UsageError naming the allowed names.
Module module_from_name(const std::string& name);
/// The file kind a module writes.
FileKind output_kind(Module m);

/// One input file of an invocation: its flag, its kind, and which step it belongs to
/// relative to the step being produced (0: the same step, −1: the previous one).
struct InputSpec {
  std::string flag;  ///< without dashes, e.g. "prev-deformation"
  FileKind kind;
  int step_offset;
  std::string meaning;
  /// The datasets the module reads from this input (their values are validated and kept); the
  /// others get the structural checks only. Empty: all of them.
  std::vector<std::string> uses = {};
  /// Among `uses`, the datasets the module checks value by value itself as it reads them
  /// (h5::Reader's checked_by_caller): validation keeps them without scanning them.
  std::vector<std::string> checked_by_module = {};
};
/// The inputs of `m` when producing step 0 (`init`) or a later step.
const std::vector<InputSpec>& module_inputs(Module m, bool init);

/// The paths of a run directory that the contract refers to.
struct StepPaths {
  /// OUT/steps/NNNN
  static std::filesystem::path step_dir(const std::filesystem::path& run_dir, std::int64_t step);
  /// OUT/steps/NNNN/<kind>.h5
  static std::filesystem::path file(const std::filesystem::path& run_dir, std::int64_t step, FileKind kind);
  /// OUT/images/tNNN.tif
  static std::filesystem::path tiff(const std::filesystem::path& run_dir, std::int64_t step);
};

/// The argument list (without the executable) the supervisor passes to `m` for `step`.
std::vector<std::string> module_arguments(Module m, std::int64_t step, const std::filesystem::path& run_dir);

/// A parsed and validated module invocation.
struct ModuleInvocation {
  Module module;
  std::filesystem::path params_file;
  std::string params_sha256;
  Params params;
  std::int64_t step = 0;
  bool init = false;
  std::filesystem::path out;
  std::optional<std::filesystem::path> tiff;
  std::optional<std::filesystem::path> cache_dir;
  /// The input files by flag ("geometry", "prev-deformation", ...), opened and validated once.
  std::map<std::string, h5::Reader> inputs;

  /// One input, for reading.
  const h5::Reader& open(const std::string& flag) const;
  /// The provenance the module's output carries.
  h5::Provenance provenance() const;
};

/// Parses a module's command line against the contract, prints --help, and validates the
/// parameter file and every input file (schema, and step attribute) before any work.
/// Returns nullopt when --help was printed. Throws UsageError / InputError.
std::optional<ModuleInvocation> parse_module_command_line(Module m, const std::string& summary, int argc,
                                                          char** argv);

}  // namespace filogen

namespace filogen {
/// The whole `main` of a module executable: parses and validates the invocation, calls `run`,
/// and turns exceptions into the documented exit codes.
int module_main(Module m, const char* summary, void (*run)(const ModuleInvocation&), int argc, char** argv);
}  // namespace filogen
