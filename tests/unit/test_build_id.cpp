// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/build_id.h"

#include <gtest/gtest.h>

#include <cctype>

using namespace filogen;

TEST(BuildId, IsTheLinkersHexNoteAndStable) {
  const auto id = program_build_id();
  // Debian's toolchain links every program with a build ID (a SHA-1 note by default).
  ASSERT_TRUE(id.has_value()) << "this test binary has no NT_GNU_BUILD_ID note";
  EXPECT_GE(id->size(), 16u);
  EXPECT_EQ(id->size() % 2, 0u);
  for (char c : *id) EXPECT_TRUE(std::isxdigit(static_cast<unsigned char>(c)) && !std::isupper(static_cast<unsigned char>(c))) << *id;
  EXPECT_EQ(program_build_id(), id);
}
