// SPDX-License-Identifier: GPL-3.0-or-later
// deflate_rle_dynamic (common/deflate_rle.h): its streams decode, with zlib and with libdeflate, to
// exactly the input, for runs of every length around deflate's limits, for content without runs,
// and for symbol counts that need length-limited codes; small counts cost their entropy.
#include <gtest/gtest.h>
#include <libdeflate.h>
#include <zlib.h>

#include <cstdint>
#include <tuple>
#include <utility>
#include <vector>

#include "common/deflate_rle.h"
#include "common/rng.h"

namespace filogen {
namespace {

std::vector<std::uint8_t> encode(const std::vector<std::uint8_t>& in) {
  std::vector<std::uint8_t> out(deflate_rle_dynamic_bound(in.size()));
  out.resize(deflate_rle_dynamic(in.data(), in.size(), out.data()));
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
  EXPECT_LE(z.size(), deflate_rle_dynamic_bound(in.size())) << what;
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
  // The three zero planes (96 KiB) cost under 1 KiB; the counts' plane (30 % of 1-30, entropy
  // ~2.4 bits a byte) well under 4 bits a byte.
  EXPECT_LT(encode(chunk).size(), elements * 4 / 8 + 1024);
}

// A plane of small counts (0-4 with probabilities 1, 3, 4, 3, 1 twelfths: entropy 2.13 bits, its
// Huffman code 2.17 bits a byte) comes out as small as zlib's own run-length strategy makes it,
// not at the 8-9 bits a byte of deflate's fixed codes.
TEST(DeflateRle, DynamicCodesSpendTheEntropyOfSmallCounts) {
  Rng rng(3, "test", 0, 0);
  const std::size_t elements = 8 * 64 * 64;
  std::vector<std::uint8_t> chunk(4 * elements, 0);
  for (std::size_t i = 0; i < elements; ++i) chunk[i] = static_cast<std::uint8_t>(rng.below(2) + rng.below(2) + rng.below(3));
  expect_round_trip(chunk, "counts 0-4");
  std::vector<std::uint8_t> z(compressBound(static_cast<uLong>(chunk.size())));
  z_stream stream{};
  ASSERT_EQ(deflateInit2(&stream, 1, Z_DEFLATED, 15, 8, Z_RLE), Z_OK);
  stream.next_in = chunk.data();
  stream.avail_in = static_cast<uInt>(chunk.size());
  stream.next_out = z.data();
  stream.avail_out = static_cast<uInt>(z.size());
  ASSERT_EQ(deflate(&stream, Z_FINISH), Z_STREAM_END);
  const std::size_t by_zlib = stream.total_out;
  deflateEnd(&stream);
  constexpr double kSizeTolerance = 1.05;  // zlib splits blocks and codes them apart; we code one
  EXPECT_LT(static_cast<double>(encode(chunk).size()), kSizeTolerance * static_cast<double>(by_zlib));
  EXPECT_LT(static_cast<double>(encode(chunk).size()), elements * 2.17 / 8 + 1024);  // + the zero planes, header
}

// Skewed symbol counts whose Huffman tree is deeper than deflate's 15 bits (Fibonacci counts of
// 30 symbols) and the code-length code's 7, a flat distribution of all 256 bytes, and inputs with
// a single symbol: the lengths are limited and the codes stay complete, as inflate requires.
TEST(DeflateRle, DynamicCodesAreLengthLimitedAndComplete) {
  std::vector<std::uint8_t> skewed;
  std::uint64_t a = 1, b = 1;
  for (std::uint8_t symbol = 0; symbol < 30; ++symbol) {
    for (std::uint64_t k = 0; k < a; ++k) skewed.push_back(symbol % 2 == 0 ? symbol : static_cast<std::uint8_t>(200 + symbol));
    std::tie(a, b) = std::pair{b, a + b};
  }
  Rng rng(4, "test", 0, 0);
  for (std::size_t i = skewed.size(); i > 1; --i) std::swap(skewed[i - 1], skewed[rng.below(i)]);  // no runs
  expect_round_trip(skewed, "Fibonacci counts");
  std::vector<std::uint8_t> flat(256 * 64);
  for (std::size_t i = 0; i < flat.size(); ++i) flat[i] = static_cast<std::uint8_t>((i * 97) % 256);
  expect_round_trip(flat, "all 256 bytes alike");
  expect_round_trip(std::vector<std::uint8_t>(131072, 0), "one long run");
  expect_round_trip(std::vector<std::uint8_t>(2, 9), "one symbol, no match");
}

// Random mixtures of runs (of random bytes and lengths, across deflate's 258-byte limit) and
// stretches of noise with a random alphabet size, of random total lengths.
TEST(DeflateRle, RandomMixturesOfRunsAndNoise) {
  Rng rng(5, "test", 0, 0);
  for (int trial = 0; trial < 300; ++trial) {
    std::vector<std::uint8_t> in;
    const std::size_t target = rng.below(trial < 100 ? 64 : 20000);
    const std::uint64_t alphabet = 1 + rng.below(trial % 3 == 0 ? 256 : 8);
    while (in.size() < target) {
      if (rng.below(2) == 0) in.insert(in.end(), 1 + rng.below(600), static_cast<std::uint8_t>(rng.below(256)));
      else
        for (std::uint64_t k = 1 + rng.below(300); k > 0; --k) in.push_back(static_cast<std::uint8_t>(rng.below(alphabet)));
    }
    in.resize(target);
    expect_round_trip(in, "trial " + std::to_string(trial));
    if (HasFailure()) return;
  }
}

}  // namespace
}  // namespace filogen
