// SPDX-License-Identifier: GPL-3.0-or-later
// Large zero-filled arrays backed by transparent huge pages where the kernel allows it.
//
// The phantom and label grids are tens of MB per step and every module run is a fresh process,
// so their first touch is page faults: measured here 0.2–0.3 s to zero 83 MB with 4 KiB pages
// (a virtualized host, ~14 µs per fault) against 0.01 s once the range is advised as huge pages.
// zeroed_vector reserves the storage (untouched pages from mmap), advises it with
// MADV_HUGEPAGE, then value-initializes it: an ordinary std::vector, so writers and tests see no
// difference. Without THP support the advice is ignored and the cost is the ordinary one.
#pragma once
#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <vector>

#include "common/huge_pages.h"

namespace filogen::texture {

inline void advise_huge_pages(void* data, std::size_t bytes) {
  constexpr std::size_t kMin = std::size_t{4} << 20;  // below a few MB there is nothing to gain
  if (bytes < kMin) return;
  const auto page = static_cast<std::uintptr_t>(::sysconf(_SC_PAGESIZE));
  const auto begin = (reinterpret_cast<std::uintptr_t>(data) + page - 1) / page * page;
  const auto end = (reinterpret_cast<std::uintptr_t>(data) + bytes) / page * page;
  if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
}

/// std::vector<T>(n) (zeros), its storage advised as huge pages and its pages first touched on
/// all threads before it is filled. On the overexpressing preset the labels and phantom
/// (56 MB, fresh every step) took 33–51 ms to make with the fill's page faults on one thread,
/// 19–23 ms with them on two (touch_pages_in_parallel).
template <class T>
std::vector<T> zeroed_vector(std::size_t n, T value = T{}) {
  std::vector<T> v;
  v.reserve(n);
  advise_huge_pages(v.data(), n * sizeof(T));
  touch_pages_in_parallel(v.data(), n * sizeof(T));
  v.resize(n, value);
  return v;
}

/// Reserves `n` elements of an empty vector, advised as huge pages (for arrays filled by insert).
template <class T>
void reserve_huge(std::vector<T>& v, std::size_t n) {
  v.reserve(n);
  advise_huge_pages(v.data(), n * sizeof(T));
}

}  // namespace filogen::texture
