// SPDX-License-Identifier: GPL-3.0-or-later
// A minimal parallel loop. Work items must not share random streams (give each its own Rng keyed
// by the item), so results never depend on the number of threads.
#pragma once
#include <algorithm>
#include <atomic>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace filogen {

/// The number of threads every module uses: the environment variable FILOGEN_THREADS when set
/// (an integer in [1, 1024]; e.g. the Snakemake workflow sets it to the job's `threads`), otherwise
/// the CPUs this process may run on (its affinity mask, which Slurm and `taskset` restrict), at
/// least 1. Results do not depend on it. Throws UsageError for a malformed FILOGEN_THREADS.
int default_threads();

namespace detail {
/// Runs `body(context)` on the caller and on up to `helpers` threads of the process's persistent
/// pool at once, returning when all have returned. The pool's threads live for the whole
/// process, so what they keep per thread (thread_local coder state and scratch, e.g. a zlib
/// stream, a libdeflate compressor, 130 KB buffers) is made once, not once per loop: spawning
/// threads per loop made all of that fresh memory every time, and fresh memory is slow to fault
/// in on the VMs we run on. A loop started inside another (from a work item), or while another
/// thread of the process runs one, gets no helpers: its items run on the calling thread.
void run_on_pool(int helpers, void (*body)(void*), void* context);
}  // namespace detail

/// Runs work(i) for i in [0, n) on up to `threads` threads (the caller's included, the others
/// from a persistent pool, detail::run_on_pool). The first exception thrown by any item is
/// rethrown after all threads have stopped.
template <class F>
void parallel_for(std::int64_t n, int threads, F&& work) {
  struct Loop {
    Loop(std::int64_t count, F* f) : n(count), work(f) {}
    std::int64_t n;
    F* work;
    std::atomic<std::int64_t> next{0};
    std::exception_ptr failure;
    std::mutex failure_mutex;
  } loop(n, &work);
  auto body = [](void* context) {
    Loop& l = *static_cast<Loop*>(context);
    for (std::int64_t i; (i = l.next++) < l.n;) {
      try {
        (*l.work)(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(l.failure_mutex);
        if (!l.failure) l.failure = std::current_exception();
      }
    }
  };
  detail::run_on_pool(static_cast<int>(std::min<std::int64_t>(threads, n) - 1), body, &loop);
  if (loop.failure) std::rethrow_exception(loop.failure);
}

}  // namespace filogen
