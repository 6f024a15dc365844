// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/parallel.h"

#include <fmt/format.h>
#include <sched.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdlib>

#include "common/error.h"

namespace filogen {

int default_threads() {
  if (const char* env = std::getenv("FILOGEN_THREADS"); env && *env) {
    char* end = nullptr;
    errno = 0;
    const long n = std::strtol(env, &end, 10);
    if (errno != 0 || *end != '\0' || n < 1 || n > 1024)
      throw UsageError(fmt::format("FILOGEN_THREADS = '{}' is not allowed: expected an integer in [1, 1024]", env));
    return static_cast<int>(n);
  }
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof set, &set) == 0) {
    const int n = CPU_COUNT(&set);
    if (n > 0) return n;
  }
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

namespace detail {
namespace {

/// How long an idle helper checks for the next loop before it sleeps.
constexpr std::chrono::microseconds kSpinBeforeSleeping{200};

inline void cpu_relax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#endif
}

/// The process's worker threads. One loop runs at a time (`busy`); its helpers are the first
/// `wanted` workers to wake for its generation, each taking one slot.
class Pool {
 public:
  void run(int helpers, void (*body)(void*), void* context) {
    if (helpers <= 0 || inside_) return run_here(body, context);
    std::unique_lock<std::mutex> lock(mutex_);
    if (busy_) {  // another thread's loop is running: this one runs on its own thread
      lock.unlock();
      return run_here(body, context);
    }
    busy_ = true;
    while (static_cast<int>(workers_.size()) < helpers) workers_.emplace_back([this] { work(); });
    body_ = body;
    context_ = context;
    wanted_ = helpers;
    taken_ = finished_ = 0;
    ++generation_;
    published_.store(generation_, std::memory_order_release);
    lock.unlock();
    wake_.notify_all();
    run_here(body, context);
    lock.lock();
    wanted_ = 0;  // no helper joins once the caller has finished the items
    done_.wait(lock, [this] { return finished_ == taken_; });
    busy_ = false;
  }

 private:
  static void run_here(void (*body)(void*), void* context) {
    const bool outer = !inside_;
    inside_ = true;
    body(context);
    if (outer) inside_ = false;
  }

  void work() {
    std::uint64_t seen = 0;
    std::unique_lock<std::mutex> lock(mutex_);
    for (;;) {
      if (generation_ == seen) {
        // Spin a little before sleeping: loops often follow each other within a fraction of a
        // millisecond (an internal step of the deformation module runs four), and on a VM a
        // sleeping helper's wake-up costs tens of µs (futex, inter-processor interrupt) before
        // it takes any item. The spinning yields now and then, so that with more threads than
        // cores (FILOGEN_THREADS above the CPUs) it does not keep the caller from its core.
        lock.unlock();
        const auto until = std::chrono::steady_clock::now() + kSpinBeforeSleeping;
        for (unsigned spins = 1;
             published_.load(std::memory_order_acquire) == seen && std::chrono::steady_clock::now() < until; ++spins) {
          cpu_relax();
          if (spins % 64 == 0) std::this_thread::yield();
        }
        lock.lock();
      }
      wake_.wait(lock, [&] { return generation_ != seen && taken_ < wanted_; });
      seen = generation_;
      ++taken_;
      void (*body)(void*) = body_;
      void* context = context_;
      lock.unlock();
      run_here(body, context);
      lock.lock();
      if (++finished_ == taken_) done_.notify_all();
    }
  }

  static thread_local bool inside_;  ///< this thread is running a loop's items
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::vector<std::thread> workers_;
  bool busy_ = false;
  std::uint64_t generation_ = 0;
  std::atomic<std::uint64_t> published_{0};  ///< generation_, for the helpers' spinning
  void (*body_)(void*) = nullptr;
  void* context_ = nullptr;
  int wanted_ = 0, taken_ = 0, finished_ = 0;
};
thread_local bool Pool::inside_ = false;

}  // namespace

void run_on_pool(int helpers, void (*body)(void*), void* context) {
  // Never destroyed: its threads wait until the process exits (joining them from a static
  // destructor would race with other statics' destruction).
  static Pool* const pool = new Pool;
  pool->run(helpers, body, context);
}

}  // namespace detail

}  // namespace filogen
