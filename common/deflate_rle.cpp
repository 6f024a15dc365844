// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/deflate_rle.h"

#include <libdeflate.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>

namespace filogen {
namespace {

/// A bit pattern to append LSB-first: `bits` holds `count` bits.
struct Code {
  std::uint32_t bits = 0;
  std::uint32_t count = 0;
};

std::uint32_t reversed(std::uint32_t code, std::uint32_t length) {
  std::uint32_t r = 0;
  for (std::uint32_t i = 0; i < length; ++i) r |= ((code >> i) & 1u) << (length - 1 - i);
  return r;
}

/// Deflate's fixed literal/length code of symbol s (RFC 1951, 3.2.6), ready to append: Huffman
/// codes are sent most significant bit first.
Code fixed_symbol(std::uint32_t s) {
  if (s < 144) return {reversed(0x30 + s, 8), 8};
  if (s < 256) return {reversed(0x190 + (s - 144), 9), 9};
  if (s < 280) return {reversed(s - 256, 7), 7};
  return {reversed(0xC0 + (s - 280), 8), 8};
}

struct Tables {
  std::array<Code, 256> literal;
  /// A whole match of length L (3 ≤ L ≤ 258) at distance 1: length symbol, its extra bits, and
  /// distance symbol 0 (5 bits, all zero, no extra bits).
  std::array<Code, 259> match;
  Code end_of_block;
  Tables() {
    for (std::uint32_t v = 0; v < 256; ++v) literal[v] = fixed_symbol(v);
    end_of_block = fixed_symbol(256);
    constexpr std::uint32_t base[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                        31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
    constexpr std::uint32_t extra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
    for (std::uint32_t k = 0; k < 29; ++k) {
      const std::uint32_t last = k == 28 ? 258 : base[k + 1] - 1;
      for (std::uint32_t length = base[k]; length <= last; ++length) {
        const Code symbol = fixed_symbol(257 + k);
        match[length] = {symbol.bits | ((length - base[k]) << symbol.count), symbol.count + extra[k] + 5};
      }
    }
  }
};
const Tables kTables;

/// Appends bit patterns LSB-first, four bytes at a time.
class BitWriter {
 public:
  explicit BitWriter(std::uint8_t* out) : out_(out) {}
  void put(Code c) {
    acc_ |= static_cast<std::uint64_t>(c.bits) << count_;
    count_ += c.count;
    if (count_ >= 32) {  // the low four bytes, least significant first (a little-endian store)
      const auto low = static_cast<std::uint32_t>(acc_);
      std::memcpy(out_, &low, 4);
      out_ += 4;
      acc_ >>= 32;
      count_ -= 32;
    }
  }
  /// Pads to a byte boundary; returns one past the last byte written.
  std::uint8_t* finish() {
    while (count_ > 0) {
      *out_++ = static_cast<std::uint8_t>(acc_);
      acc_ >>= 8;
      count_ = count_ > 8 ? count_ - 8 : 0;
    }
    return out_;
  }

 private:
  std::uint8_t* out_;
  std::uint64_t acc_ = 0;
  std::uint32_t count_ = 0;
};

/// How many bytes from `p` (at most `max`) equal `value`, compared eight at a time.
std::size_t run_length(const std::uint8_t* p, std::size_t max, std::uint8_t value) {
  const std::uint64_t pattern = 0x0101010101010101ull * value;
  std::size_t run = 0;
  for (; run + 8 <= max; run += 8) {
    std::uint64_t word;
    std::memcpy(&word, p + run, 8);
    if (const std::uint64_t differ = word ^ pattern)  // little-endian: the first byte is the lowest
      return run + static_cast<std::size_t>(std::countr_zero(differ)) / 8;
  }
  while (run < max && p[run] == value) ++run;
  return run;
}

}  // namespace

std::size_t deflate_rle_fixed_bound(std::size_t n) { return n + n / 8 + 32; }

std::size_t deflate_rle_fixed_final_block(const std::uint8_t* in, std::size_t n, std::uint8_t* out) {
  static_assert(std::endian::native == std::endian::little, "run_length and BitWriter assume a little-endian machine");
  BitWriter w(out);
  w.put({0b011, 3});  // BFINAL = 1, BTYPE = 01 (fixed Huffman codes)
  constexpr std::size_t kLongestMatch = 258;
  std::size_t i = 0;
  if (n > 0) w.put(kTables.literal[in[i++]]);
  while (i < n) {
    const std::size_t run = run_length(in + i, std::min(kLongestMatch, n - i), in[i - 1]);
    if (run >= 3) {  // a copy of the previous byte, `run` times (distance 1)
      w.put(kTables.match[run]);
      i += run;
    } else {
      w.put(kTables.literal[in[i++]]);
    }
  }
  w.put(kTables.end_of_block);
  return static_cast<std::size_t>(w.finish() - out);
}

std::size_t deflate_rle_fixed(const std::uint8_t* in, std::size_t n, std::uint8_t* out) {
  out[0] = 0x78;  // deflate, 32 KiB window
  out[1] = 0x01;  // no dictionary, fastest level; (0x78 · 256 + 0x01) is a multiple of 31
  std::uint8_t* end = out + 2 + deflate_rle_fixed_final_block(in, n, out + 2);
  const std::uint32_t adler = libdeflate_adler32(1, in, n);
  for (int shift = 24; shift >= 0; shift -= 8) *end++ = static_cast<std::uint8_t>(adler >> shift);
  return static_cast<std::size_t>(end - out);
}

}  // namespace filogen
