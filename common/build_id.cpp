// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/build_id.h"

#include <elf.h>
#include <link.h>

#include <cstdint>
#include <cstring>

namespace filogen {
namespace {

struct Search {
  std::uintptr_t address = 0;
  std::optional<std::string> id;
};

std::optional<std::string> note_build_id(const dl_phdr_info& info, const ElfW(Phdr) & note) {
  const auto* p = reinterpret_cast<const unsigned char*>(info.dlpi_addr + note.p_vaddr);
  const unsigned char* const end = p + note.p_memsz;
  auto padded = [](std::size_t n) { return (n + 3) & ~std::size_t{3}; };
  while (p + sizeof(ElfW(Nhdr)) <= end) {
    ElfW(Nhdr) h;
    std::memcpy(&h, p, sizeof(h));
    const unsigned char* name = p + sizeof(h);
    const unsigned char* desc = name + padded(h.n_namesz);
    if (desc + h.n_descsz > end) break;
    if (h.n_type == NT_GNU_BUILD_ID && h.n_namesz == 4 && std::memcmp(name, "GNU", 4) == 0 && h.n_descsz > 0) {
      static constexpr char kHex[] = "0123456789abcdef";
      std::string hex;
      for (std::size_t i = 0; i < h.n_descsz; ++i) {
        hex += kHex[desc[i] >> 4];
        hex += kHex[desc[i] & 15];
      }
      return hex;
    }
    p = desc + padded(h.n_descsz);
  }
  return std::nullopt;
}

int visit(dl_phdr_info* info, std::size_t, void* data) {
  auto& search = *static_cast<Search*>(data);
  bool contains = false;
  for (int i = 0; i < info->dlpi_phnum; ++i) {
    const ElfW(Phdr)& ph = info->dlpi_phdr[i];
    const std::uintptr_t start = info->dlpi_addr + ph.p_vaddr;
    if (ph.p_type == PT_LOAD && search.address >= start && search.address < start + ph.p_memsz) contains = true;
  }
  if (!contains) return 0;
  for (int i = 0; i < info->dlpi_phnum && !search.id; ++i)
    if (info->dlpi_phdr[i].p_type == PT_NOTE) search.id = note_build_id(*info, info->dlpi_phdr[i]);
  return 1;  // found the object: stop
}

}  // namespace

std::optional<std::string> program_build_id() {
  static const std::optional<std::string> id = [] {
    Search search;
    search.address = reinterpret_cast<std::uintptr_t>(&program_build_id);
    dl_iterate_phdr(visit, &search);
    return search.id;
  }();
  return id;
}

}  // namespace filogen
