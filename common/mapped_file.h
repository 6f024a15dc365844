// SPDX-License-Identifier: GPL-3.0-or-later
// Read-only mappings of files, shared by the HDF5 reader (contiguous datasets) and the cached
// body factor (common/h5.cpp, deformation_module/sparse_cholesky.cpp).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>

namespace filogen {

/// `bytes` bytes of a file from some offset, mapped read-only and private with their pages
/// populated; unmapped when the last copy of `mapping` goes.
struct MappedRegion {
  std::shared_ptr<const void> mapping;
  const unsigned char* data = nullptr;
  std::size_t bytes = 0;
};

/// Maps `bytes` bytes of `file` from `offset` (any offset: the mapping starts at its page), or to
/// the end of the file when `bytes` is empty. Nothing when the file cannot be opened or mapped,
/// is shorter than the region, or the region is empty.
std::optional<MappedRegion> map_file_region(const std::filesystem::path& file, std::uint64_t offset = 0,
                                            std::optional<std::uint64_t> bytes = std::nullopt);

}  // namespace filogen
