// SPDX-License-Identifier: GPL-3.0-or-later
// The identity of the running program's code, for caches of results that depend on it.
#pragma once
#include <optional>
#include <string>

namespace filogen {

/// The GNU build ID (the linker's hash of the linked code and data, ELF note NT_GNU_BUILD_ID)
/// of the executable or shared object that contains filogen's common library, as lowercase hex;
/// empty when that object has none (linked with --build-id=none). Any rebuild that changes the
/// code changes it, so a cache entry keyed by it and by the inputs can only be used by a program
/// that computes the same result from them. Read once per process.
std::optional<std::string> program_build_id();

}  // namespace filogen
