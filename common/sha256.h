// SPDX-License-Identifier: GPL-3.0-or-later
// SHA-256 (FIPS 180-4) of byte strings and files, as lowercase hex (for provenance and the manifest).
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

namespace filogen {

class Sha256 {
 public:
  Sha256();
  void update(const void* data, std::size_t size);
  void update(std::string_view s) { update(s.data(), s.size()); }
  /// Finishes and returns the 64-character hex digest; the object must not be updated afterwards.
  std::string hex_digest();

 private:
  /// Hashes `n` whole 64-byte blocks at `p`: with the CPU's SHA extensions where it has them
  /// (~5x faster here), otherwise portably; the same digest either way.
  void blocks(const std::uint8_t* p, std::size_t n);
  std::uint32_t h_[8];
  std::uint8_t buf_[64];
  std::size_t buf_len_ = 0;
  std::uint64_t total_ = 0;
};

std::string sha256_hex(std::string_view data);

namespace detail {
/// The compression function over `blocks` 64-byte blocks, updating the state h[8]: portable, and
/// with the x86 SHA extensions (false, and h unchanged, where the CPU lacks them).
void sha256_blocks_portable(std::uint32_t* h, const std::uint8_t* p, std::size_t blocks);
bool sha256_blocks_sha_extensions(std::uint32_t* h, const std::uint8_t* p, std::size_t blocks);
}  // namespace detail
/// Hash of a file's bytes. Throws InputError when it cannot be read.
std::string sha256_file(const std::filesystem::path& file);

}  // namespace filogen
