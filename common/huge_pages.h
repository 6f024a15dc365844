// SPDX-License-Identifier: GPL-3.0-or-later
// Transparent huge pages for the large buffers of the modules (phantoms, FFT grids, particles).
//
// Why: on the virtual machines we run on, a first touch of fresh memory costs one page fault per
// 4 KiB page, and the modules allocate and fill 50–300 MB per invocation (a new process every
// frame). Measured on the overexpressing preset, one microscope invocation took 1.66 s with 4 KiB
// pages and 0.74 s with glibc's huge pages (sys time 0.53 → 0.07 s); the texture module 0.77–1.20 s
// → 0.52–0.74 s. Results are bit-identical: only the page size changes.
//
// How: glibc (≥ 2.35) makes malloc ask the kernel for transparent huge pages (madvise) when the
// tunable glibc.malloc.hugetlb=1 is set, and tunables are read only at program start. So
// `enable_huge_pages` re-executes the program once with GLIBC_TUNABLES extended by the
// kMallocTunables that are not there yet, unless FILOGEN_HUGE_PAGES=0 is set. Where the kernel's
// THP mode is "never", or glibc is older, a tunable is ignored and nothing changes; if the
// re-execution fails the program simply continues with glibc's defaults.
//
// The same re-execution raises malloc's mmap and trim thresholds: by default a block above
// 128 KiB (or the dynamic threshold glibc raises it to) is a fresh mapping, returned to the
// kernel when freed, so a module that allocates and frees the same large temporaries every
// internal step (the deformation module's Eigen vectors and matrices, the coders' buffers) takes
// its page faults and the kernel's zeroing again each time. From the heap they are reused. Measured
// on step 4 of an overexpressing run, alternating runs of the standalone executables:
// filogen-deformation 0.13-0.20 → 0.09-0.16 s, filogen-texture 0.12-0.13 → 0.11 s. Peak memory is
// unchanged; freed memory stays with the process until it exits (a module runs one step).
#pragma once
#include <cstddef>

namespace filogen {

/// The glibc tunables enable_huge_pages adds (each unless GLIBC_TUNABLES names it already).
inline constexpr const char* kMallocTunables[] = {"glibc.malloc.hugetlb=1",
                                                  "glibc.malloc.mmap_threshold=268435456",   // 256 MiB
                                                  "glibc.malloc.trim_threshold=536870912"};  // 512 MiB

/// Call first thing in main(); returns only in the process that should run (see above).
void enable_huge_pages(char** argv);

/// Touches every page of the `bytes` at `data` once, on default_threads() threads, so that the
/// page faults of fresh memory (the kernel zeroing it) are taken in parallel rather than by the
/// one thread that fills it next. `data` is storage a vector has reserved (implicit-lifetime
/// bytes, written as zeros). Below 4 MB nothing is done. On the overexpressing preset the texture
/// module's labels and phantom (56 MB, fresh every step) took 33–51 ms to make with the faults on
/// one thread, 19–23 ms with them on two.
void touch_pages_in_parallel(void* data, std::size_t bytes);

}  // namespace filogen
