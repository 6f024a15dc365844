// SPDX-License-Identifier: GPL-3.0-or-later
// deflate_rle_fixed (common/deflate_rle.h): its streams decode, with zlib and with libdeflate, to
// exactly the input, for runs of every length around deflate's limits and for content without runs.
#include <gtest/gtest.h>
#include <libdeflate.h>
#include <zlib.h>

#include <cstdint>
#include <vector>

#include "common/deflate_rle.h"
#include "common/rng.h"

namespace filogen {
namespace {

std::vector<std::uint8_t> encode(const std::vector<std::uint8_t>& in) {
  std::vector<std::uint8_t> out(deflate_rle_fixed_bound(in.size()));
  out.resize(deflate_rle_fixed(in.data(), in.size(), out.data()));
  return out;
}

/// Decodes with zlib and with libdeflate and checks both give `in` back.
void expect_round_trip(const std::vector<std::uint8_t>& in, const std::string& what) {
  const std::vector<std::uint8_t> z = encode(in);
  std::vector<std::uint8_t> by_zlib(in.size() + 1);
  uLongf got = static_cast<uLongf>(by_zlib.size());
  ASSERT_EQ(uncompress(by_zlib.data(), &got, z.data(), static_cast<uLong>(z.size())), Z_OK) << what;
  by_zlib.resize(got);
  EXPECT_EQ(by_zlib, in) << what;
  std::vector<std::uint8_t> by_libdeflate(in.size());
  std::size_t n = 0;
  libdeflate_decompressor* d = libdeflate_alloc_decompressor();
  ASSERT_EQ(libdeflate_zlib_decompress(d, z.data(), z.size(), by_libdeflate.data(), by_libdeflate.size(), &n),
            LIBDEFLATE_SUCCESS)
      << what;
  libdeflate_free_decompressor(d);
  EXPECT_EQ(n, in.size()) << what;
  EXPECT_EQ(by_libdeflate, in) << what;
  EXPECT_LE(z.size(), deflate_rle_fixed_bound(in.size())) << what;
}

TEST(DeflateRle, EmptyAndTinyInputs) {
  expect_round_trip({}, "empty");
  expect_round_trip({0}, "one zero");
  expect_round_trip({255}, "one 255 (a 9-bit literal)");
  expect_round_trip({7, 7}, "a run too short for a match");
  expect_round_trip({7, 7, 7, 7}, "the shortest match");
}

TEST(DeflateRle, RunsOfEveryLengthAroundTheLengthCodesLimits) {
  // Every length code's ends (3 … 258), the longest match and one past it, for a zero and a
  // non-zero byte, after a different byte and at the end of the input.
  for (std::size_t length : {3u, 4u, 10u, 11u, 12u, 18u, 19u, 34u, 35u, 66u, 67u, 130u, 131u, 257u, 258u, 259u, 260u,
                             516u, 517u, 4096u, 32768u})
    for (std::uint8_t value : {std::uint8_t{0}, std::uint8_t{50}, std::uint8_t{200}}) {
      std::vector<std::uint8_t> in(1, static_cast<std::uint8_t>(value + 1));
      in.insert(in.end(), length, value);
      expect_round_trip(in, "run " + std::to_string(length) + " of " + std::to_string(value));
      in.push_back(9);
      expect_round_trip(in, "run " + std::to_string(length) + " then a literal");
    }
}

TEST(DeflateRle, ContentWithoutRunsAndAShuffledImageChunk) {
  Rng rng(1, "test", 0, 0);
  std::vector<std::uint8_t> noise(100003);
  for (auto& b : noise) b = static_cast<std::uint8_t>(rng.below(256));
  expect_round_trip(noise, "noise");
  // A shuffled uint32 chunk of a sparse phantom: three zero byte planes and one of small counts.
  const std::size_t elements = 8 * 64 * 64;
  std::vector<std::uint8_t> chunk(4 * elements, 0);
  for (std::size_t i = 0; i < elements; ++i)
    if (rng.uniform() < 0.3) chunk[i] = static_cast<std::uint8_t>(1 + rng.below(30));
  expect_round_trip(chunk, "phantom chunk");
  // The three zero planes (96 KiB) cost under 1 KiB; the counts' plane at most 9 bits a byte.
  EXPECT_LT(encode(chunk).size(), elements * 9 / 8 + 1024);
}

TEST(DeflateRle, AFinalBlockAfterZlibsSyncFlushEndsAValidStream) {
  // How common/h5.cpp codes a phantom chunk: its counts' byte plane by zlib, flushed to a byte
  // boundary, then the zero planes as deflate_rle_fixed_final_block, then the Adler-32.
  Rng rng(2, "test", 0, 0);
  const std::size_t plane = 8 * 64 * 64;
  std::vector<std::uint8_t> chunk(4 * plane, 0);
  for (std::size_t i = 0; i < plane; ++i)
    if (rng.uniform() < 0.3) chunk[i] = static_cast<std::uint8_t>(1 + rng.below(30));
  std::vector<std::uint8_t> z(compressBound(static_cast<uLong>(chunk.size())) + deflate_rle_fixed_bound(3 * plane));
  z_stream stream{};
  ASSERT_EQ(deflateInit2(&stream, 1, Z_DEFLATED, 15, 8, Z_RLE), Z_OK);
  stream.next_in = chunk.data();
  stream.avail_in = static_cast<uInt>(plane);
  stream.next_out = z.data();
  stream.avail_out = static_cast<uInt>(z.size());
  ASSERT_EQ(deflate(&stream, Z_SYNC_FLUSH), Z_OK);
  std::size_t size = stream.total_out;
  deflateEnd(&stream);
  size += deflate_rle_fixed_final_block(chunk.data() + plane, 3 * plane, z.data() + size);
  const std::uint32_t adler = libdeflate_adler32(1, chunk.data(), chunk.size());
  for (int shift = 24; shift >= 0; shift -= 8) z[size++] = static_cast<std::uint8_t>(adler >> shift);
  z.resize(size);
  std::vector<std::uint8_t> back(chunk.size() + 1);
  uLongf got = static_cast<uLongf>(back.size());
  ASSERT_EQ(uncompress(back.data(), &got, z.data(), static_cast<uLong>(z.size())), Z_OK);
  back.resize(got);
  EXPECT_EQ(back, chunk);
}

}  // namespace
}  // namespace filogen
