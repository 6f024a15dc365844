// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/mapped_file.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

namespace filogen {

std::optional<MappedRegion> map_file_region(const std::filesystem::path& file, std::uint64_t offset,
                                            std::optional<std::uint64_t> bytes) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return std::nullopt;
  struct stat st {};
  void* base = MAP_FAILED;
  const auto page = static_cast<std::uint64_t>(::sysconf(_SC_PAGESIZE));
  const std::uint64_t start = offset - offset % page;
  std::uint64_t length = 0, wanted = 0;
  if (::fstat(fd, &st) == 0 && static_cast<std::uint64_t>(st.st_size) >= offset) {
    wanted = bytes.value_or(static_cast<std::uint64_t>(st.st_size) - offset);
    length = offset + wanted - start;
    if (wanted > 0 && static_cast<std::uint64_t>(st.st_size) >= offset + wanted)
      base = ::mmap(nullptr, length, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, static_cast<off_t>(start));
  }
  ::close(fd);
  if (base == MAP_FAILED) return std::nullopt;
  MappedRegion r;
  r.mapping = std::shared_ptr<const void>(base, [length](const void* p) { ::munmap(const_cast<void*>(p), length); });
  r.data = static_cast<const unsigned char*>(base) + (offset - start);
  r.bytes = wanted;
  return r;
}

}  // namespace filogen
