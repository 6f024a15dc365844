// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/huge_pages.h"

#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <string>

#include "common/parallel.h"

namespace filogen {

void enable_huge_pages(char** argv) {
  if (const char* opt = std::getenv("FILOGEN_HUGE_PAGES"); opt && std::strcmp(opt, "0") == 0) return;
  const char* tunables = std::getenv("GLIBC_TUNABLES");
  std::string value = tunables ? tunables : "";
  bool added = false;
  for (const char* tunable : kMallocTunables) {
    const std::string name(tunable, std::strchr(tunable, '=') - tunable);
    if (value.find(name) != std::string::npos) continue;  // set (by us or the user)
    if (!value.empty()) value.push_back(':');
    value.append(tunable);
    added = true;
  }
  if (!added || ::setenv("GLIBC_TUNABLES", value.c_str(), 1) != 0) return;
  ::execv("/proc/self/exe", argv);
  // Not re-executed (no /proc, say): carry on with glibc's defaults; the variable stays set so a
  // child process gets the tunables.
}

void touch_pages_in_parallel(void* data, std::size_t bytes) {
  constexpr std::size_t kMin = std::size_t{4} << 20, kSpan = std::size_t{2} << 20;  // a huge page per item
  if (bytes < kMin) return;
  const auto page = static_cast<std::size_t>(::sysconf(_SC_PAGESIZE));
  auto* p = static_cast<unsigned char*>(data);
  parallel_for(static_cast<std::int64_t>((bytes + kSpan - 1) / kSpan), default_threads(), [p, page, bytes](std::int64_t s) {
    const std::size_t begin = static_cast<std::size_t>(s) * kSpan, end = std::min(bytes, begin + kSpan);
    for (std::size_t i = begin; i < end; i += page) p[i] = 0;
  });
}

}  // namespace filogen
