// SPDX-License-Identifier: GPL-3.0-or-later
// The thread count of the modules (common/parallel.h): FILOGEN_THREADS, the affinity mask, and a
// parallel loop that visits every index once.
#include <gtest/gtest.h>
#include <sched.h>

#include <atomic>
#include <stdexcept>
#include <thread>
#include <cstdlib>
#include <optional>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/parallel.h"
#include "tests/support/expect.h"

using namespace filogen;

namespace {

/// Sets FILOGEN_THREADS for one scope and restores the previous value.
class ThreadsEnv {
 public:
  explicit ThreadsEnv(const char* value) {
    if (const char* old = std::getenv("FILOGEN_THREADS")) old_ = old;
    if (value) ::setenv("FILOGEN_THREADS", value, 1);
    else ::unsetenv("FILOGEN_THREADS");
  }
  ~ThreadsEnv() {
    if (old_) ::setenv("FILOGEN_THREADS", old_->c_str(), 1);
    else ::unsetenv("FILOGEN_THREADS");
  }

 private:
  std::optional<std::string> old_;
};

}  // namespace

TEST(DefaultThreads, FollowsFilogenThreads) {
  ThreadsEnv env("3");
  EXPECT_EQ(default_threads(), 3);
}

TEST(DefaultThreads, WithoutTheVariableIsTheAffinityMask) {
  ThreadsEnv env(nullptr);
  cpu_set_t set;
  CPU_ZERO(&set);
  ASSERT_EQ(sched_getaffinity(0, sizeof set, &set), 0);
  EXPECT_EQ(default_threads(), CPU_COUNT(&set));
  ThreadsEnv empty("");  // empty counts as unset
  EXPECT_EQ(default_threads(), CPU_COUNT(&set));
}

TEST(DefaultThreads, MalformedValuesAreUsageErrorsNamingTheRange) {
  for (const char* bad : {"0", "-2", "two", "2x", "1025", "99999999999999999999"}) {
    ThreadsEnv env(bad);
    try {
      default_threads();
      ADD_FAILURE() << "accepted FILOGEN_THREADS=" << bad;
    } catch (const UsageError& e) {
      EXPECT_CONTAINS(e.what(), std::string("FILOGEN_THREADS = '") + bad + "' is not allowed: expected an integer in [1, 1024]");
    }
  }
}

TEST(ParallelFor, VisitsEveryIndexOnceForAnyThreadCount) {
  for (int threads : {1, 2, 7}) {
    std::vector<std::atomic<int>> hits(100);
    parallel_for(100, threads, [&](std::int64_t i) { ++hits[static_cast<std::size_t>(i)]; });
    for (const auto& h : hits) EXPECT_EQ(h.load(), 1) << threads << " threads";
  }
}

// The pool's threads persist between loops; a loop inside a work item, loops started from two
// threads at once and an item that throws all still visit every index once and return.
TEST(ParallelFor, NestedAndConcurrentLoopsAndExceptionsOnThePersistentPool) {
  constexpr std::int64_t kOuter = 37, kInner = 101;
  std::vector<std::atomic<int>> hits(static_cast<std::size_t>(kOuter * kInner));
  parallel_for(kOuter, 4, [&](std::int64_t i) {
    parallel_for(kInner, 4, [&](std::int64_t j) { ++hits[static_cast<std::size_t>(i * kInner + j)]; });
  });
  for (const auto& h : hits) ASSERT_EQ(h.load(), 1);

  std::vector<std::atomic<int>> a(5000), b(5000);
  std::thread other([&] {
    for (int r = 0; r < 20; ++r) parallel_for(5000, 3, [&](std::int64_t i) { ++a[static_cast<std::size_t>(i)]; });
  });
  for (int r = 0; r < 20; ++r) parallel_for(5000, 3, [&](std::int64_t i) { ++b[static_cast<std::size_t>(i)]; });
  other.join();
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].load(), 20);
    ASSERT_EQ(b[i].load(), 20);
  }

  std::atomic<int> visited{0};
  EXPECT_THROW(parallel_for(1000, 4,
                            [&](std::int64_t i) {
                              ++visited;
                              if (i == 500) throw std::runtime_error("item 500");
                            }),
               std::runtime_error);
  EXPECT_EQ(visited.load(), 1000);  // the other items still ran; the loop returned after all
}
