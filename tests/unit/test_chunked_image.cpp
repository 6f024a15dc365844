// SPDX-License-Identifier: GPL-3.0-or-later
// ChunkedImage and ChunkLayout (common/chunked_image.h): a voxel's chunk and place in it by shifts
// agree with plain division for chunked and clamped axes, box marking covers exactly the chunks a
// box meets, and absent chunks read as zero.
#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <vector>

#include "common/chunked_image.h"

namespace filogen {
namespace {

using Shape = std::array<std::int64_t, 3>;

TEST(ChunkLayout, ShiftsAgreeWithDivisionOnChunkedAndClampedAxes) {
  // 103 z-planes (13 chunks of 8, the last partial), 50 rows (clamped: one chunk of 50), 130
  // columns (3 chunks of 64).
  const ChunkLayout l(Shape{103, 50, 130});
  EXPECT_EQ(l.chunk, (Shape{8, 50, 64}));
  EXPECT_EQ(l.chunks, (Shape{13, 1, 3}));
  for (std::int64_t z = 0; z < 103; z += 3)
    for (std::int64_t y = 0; y < 50; y += 7)
      for (std::int64_t x = 0; x < 130; x += 5) {
        const std::int64_t c = ((z / 8) * 1 + y / 50) * 3 + x / 64;
        ASSERT_EQ(l.chunk_of(z, y, x), c) << z << " " << y << " " << x;
        ASSERT_EQ(l.offset_in_chunk(z, y, x), ((z % 8) * 50 + y % 50) * 64 + x % 64);
        const auto o = l.origin(c);
        ASSERT_EQ(o, (Shape{z / 8 * 8, 0, x / 64 * 64}));
      }
}

TEST(ChunkLayout, MarkBoxMarksTheChunksTheBoxMeetsClippedToTheImage) {
  const ChunkLayout l(Shape{20, 130, 130});
  std::vector<std::uint8_t> marks(static_cast<std::size_t>(l.chunk_count()), 0);
  l.mark_box({7, -5, 63}, {8, 64, 500}, marks);  // z chunks 0-1, y chunks 0-1, x chunks 0-2
  for (std::int64_t c = 0; c < l.chunk_count(); ++c) {
    const auto o = l.origin(c);
    const bool expected = o[0] <= 8 && o[1] <= 64 && o[2] + 64 > 63;
    EXPECT_EQ(marks[static_cast<std::size_t>(c)] != 0, expected) << c;
  }
  std::vector<std::uint8_t> none(marks.size(), 0);
  l.mark_box({0, 200, 0}, {5, 300, 5}, none);  // entirely outside
  EXPECT_EQ(none, std::vector<std::uint8_t>(marks.size(), 0));
}

TEST(ChunkedImage, AbsentChunksReadAsZeroAndCannotBeWritten) {
  const ChunkLayout l(Shape{16, 70, 70});
  std::vector<std::uint8_t> stored(static_cast<std::size_t>(l.chunk_count()), 0);
  stored[static_cast<std::size_t>(l.chunk_of(9, 65, 3))] = 1;
  ChunkedImage<std::uint16_t> image(l.shape, stored);
  EXPECT_EQ(image.stored_chunks(), 1);
  ASSERT_NE(image.find(9, 65, 3), nullptr);
  *image.find(9, 65, 3) = 7;
  EXPECT_EQ(image.find(0, 0, 0), nullptr);
  EXPECT_EQ(image.value(9, 65, 3), 7);
  EXPECT_EQ(image.value(0, 0, 0), 0);
  const std::vector<std::uint16_t> dense = image.to_dense();
  std::vector<std::uint16_t> expected(16 * 70 * 70, 0);
  expected[(9 * 70 + 65) * 70 + 3] = 7;
  EXPECT_EQ(dense, expected);
  // Equality is by value, whichever chunks are stored.
  ChunkedImage<std::uint16_t> full(l.shape, std::vector<std::uint8_t>(stored.size(), 1));  // every chunk stored
  *full.find(9, 65, 3) = 7;
  EXPECT_TRUE(full == image);
  *full.find(0, 0, 0) = 1;
  EXPECT_FALSE(full == image);
}

}  // namespace
}  // namespace filogen
