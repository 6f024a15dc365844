// SPDX-License-Identifier: GPL-3.0-or-later
// common/huge_pages.h: the program re-executes itself once with glibc.malloc.hugetlb=1 added to
// GLIBC_TUNABLES, keeps the user's tunables, and leaves everything alone with FILOGEN_HUGE_PAGES=0.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <string>

namespace {

const std::string kProgram = std::string(FILOGEN_TESTS_DIR) + "/filogen-print-tunables";

std::string run(const std::string& env) {
  const std::string cmd = "env -u GLIBC_TUNABLES -u FILOGEN_HUGE_PAGES " + env + " " + kProgram;
  std::string out;
  if (FILE* p = ::popen(cmd.c_str(), "r")) {
    std::array<char, 256> buf{};
    while (std::fgets(buf.data(), buf.size(), p)) out += buf.data();
    ::pclose(p);
  }
  return out;
}

TEST(HugePages, TheTunablesAreAddedOnceAndTheUsersAreKept) {
  const std::string ours = "glibc.malloc.hugetlb=1:glibc.malloc.mmap_threshold=268435456:glibc.malloc.trim_threshold=536870912";
  EXPECT_EQ(run(""), ours + "\n");
  EXPECT_EQ(run("GLIBC_TUNABLES=glibc.malloc.check=0"), "glibc.malloc.check=0:" + ours + "\n");
  // The user's choices stay; only the missing ones are added.
  EXPECT_EQ(run("GLIBC_TUNABLES=glibc.malloc.hugetlb=0"),
            "glibc.malloc.hugetlb=0:glibc.malloc.mmap_threshold=268435456:glibc.malloc.trim_threshold=536870912\n");
  EXPECT_EQ(run("GLIBC_TUNABLES=" + ours), ours + "\n");  // nothing to add: no re-execution
  EXPECT_EQ(run("FILOGEN_HUGE_PAGES=0"), "-\n");
}

}  // namespace
