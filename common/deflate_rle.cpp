// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/deflate_rle.h"

#include <libdeflate.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cstring>
#include <vector>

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

/// How many bytes from `p` (at most `max`) equal `value`: 32 at a time while they all do, then
/// eight at a time.
std::size_t run_length(const std::uint8_t* p, std::size_t max, std::uint8_t value) {
  const std::uint64_t pattern = 0x0101010101010101ull * value;
  std::size_t run = 0;
  for (; run + 32 <= max; run += 32) {
    std::uint64_t w[4];
    std::memcpy(w, p + run, 32);
    if (((w[0] ^ pattern) | (w[1] ^ pattern) | (w[2] ^ pattern) | (w[3] ^ pattern)) != 0) break;
  }
  for (; run + 8 <= max; run += 8) {
    std::uint64_t word;
    std::memcpy(&word, p + run, 8);
    if (const std::uint64_t differ = word ^ pattern)  // little-endian: the first byte is the lowest
      return run + static_cast<std::size_t>(std::countr_zero(differ)) / 8;
  }
  while (run < max && p[run] == value) ++run;
  return run;
}

/// Deflate's length codes (RFC 1951, 3.2.5): the symbol (257 …), its extra bits and their value
/// of every match length 3 … 258.
struct LengthCode {
  std::uint16_t symbol = 0;
  std::uint8_t extra_bits = 0;
  std::uint16_t extra_value = 0;
};
struct LengthCodes {
  std::array<LengthCode, 259> of_length{};
  LengthCodes() {
    constexpr std::uint32_t base[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                        31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
    constexpr std::uint32_t extra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
    for (std::uint32_t k = 0; k < 29; ++k)
      for (std::uint32_t length = base[k]; length <= (k == 28 ? 258 : base[k + 1] - 1); ++length)
        of_length[length] = {static_cast<std::uint16_t>(257 + k), static_cast<std::uint8_t>(extra[k]),
                             static_cast<std::uint16_t>(length - base[k])};
  }
};
const LengthCodes kLengthCodes;

constexpr std::size_t kLitLenSymbols = 286;  // 0-255 literals, 256 end of block, 257-285 lengths
constexpr std::size_t kCodeLengthSymbols = 19;

/// Huffman code lengths of at most `limit` bits for the symbols of frequencies `freq[0, n)` (0:
/// unused, length 0), by the two-queue construction on the sorted frequencies; when the tree is
/// deeper than `limit`, the frequencies are halved (kept ≥ 1) and the tree built again, which
/// keeps the code complete and near-optimal. With fewer than two symbols used, the first unused
/// ones join with weight 1, as inflate requires a complete code (n ≥ 2).
void huffman_lengths(const std::uint32_t* freq, std::size_t n, std::uint32_t limit, std::uint8_t* lengths) {
  std::array<std::uint32_t, kLitLenSymbols> weight{};
  std::array<std::uint16_t, kLitLenSymbols> symbol{};
  const auto present = static_cast<std::size_t>(std::count_if(freq, freq + n, [](std::uint32_t f) { return f > 0; }));
  std::size_t joining = present < 2 ? 2 - present : 0, used = 0;
  for (std::size_t s = 0; s < n; ++s) {
    lengths[s] = 0;
    if (freq[s] == 0 && joining == 0) continue;
    if (freq[s] == 0) --joining;
    weight[used] = std::max<std::uint32_t>(freq[s], 1);
    symbol[used++] = static_cast<std::uint16_t>(s);
  }
  for (;;) {
    // Leaves 0 … used-1 sorted by weight, internal nodes used … 2·used-2 in order of creation
    // (non-decreasing weight), parent[] of every node but the root.
    std::array<std::uint16_t, kLitLenSymbols> order{};
    for (std::size_t s = 0; s < used; ++s) order[s] = static_cast<std::uint16_t>(s);
    std::sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(used),
              [&](std::uint16_t a, std::uint16_t b) { return weight[a] != weight[b] ? weight[a] < weight[b] : a < b; });
    std::array<std::uint64_t, 2 * kLitLenSymbols> node_weight{};
    std::array<std::uint16_t, 2 * kLitLenSymbols> parent{};
    for (std::size_t k = 0; k < used; ++k) node_weight[k] = weight[order[k]];
    std::size_t leaf = 0, internal = used, next = used;
    auto smallest = [&]() -> std::size_t {
      if (leaf < used && (internal == next || node_weight[leaf] <= node_weight[internal])) return leaf++;
      return internal++;
    };
    while (next < 2 * used - 1) {
      const std::size_t a = smallest(), b = smallest();
      node_weight[next] = node_weight[a] + node_weight[b];
      parent[a] = parent[b] = static_cast<std::uint16_t>(next);
      ++next;
    }
    std::array<std::uint8_t, 2 * kLitLenSymbols> depth{};  // ≤ 46 for counts that fit in 32 bits
    std::uint32_t deepest = 0;
    for (std::size_t k = 2 * used - 2; k-- > 0;) {  // the root (2·used − 2) has depth 0
      depth[k] = static_cast<std::uint8_t>(depth[parent[k]] + 1);
      if (k < used) deepest = std::max<std::uint32_t>(deepest, depth[k]);
    }
    if (deepest <= limit) {
      for (std::size_t k = 0; k < used; ++k) lengths[symbol[order[k]]] = depth[k];
      return;
    }
    for (std::size_t s = 0; s < used; ++s) weight[s] = (weight[s] >> 1) | 1u;
  }
}

/// The canonical Huffman codes of `lengths[0, n)` (RFC 1951, 3.2.2), bit-reversed to be appended
/// LSB-first.
void canonical_codes(const std::uint8_t* lengths, std::size_t n, Code* codes) {
  std::array<std::uint32_t, 16> count{}, next{};
  for (std::size_t s = 0; s < n; ++s) ++count[lengths[s]];
  count[0] = 0;
  for (std::uint32_t bits = 1, code = 0; bits < 16; ++bits) {
    code = (code + count[bits - 1]) << 1;
    next[bits] = code;
  }
  for (std::size_t s = 0; s < n; ++s)
    codes[s] = lengths[s] == 0 ? Code{} : Code{reversed(next[lengths[s]]++, lengths[s]), lengths[s]};
}

}  // namespace

std::size_t deflate_rle_dynamic_bound(std::size_t n) { return 2 * n + 1024; }

std::size_t deflate_rle_dynamic(const std::uint8_t* in, std::size_t n, std::uint8_t* out) {
  static_assert(std::endian::native == std::endian::little, "run_length and BitWriter assume a little-endian machine");
  // 1. Tokens (a literal byte, or 256 + the length of a run of the previous byte) and their
  //    symbol counts.
  thread_local std::vector<std::uint16_t> tokens;
  tokens.resize(n + 1);
  std::array<std::uint32_t, kLitLenSymbols> freq{};
  std::size_t t = 0, matches = 0;
  constexpr std::size_t kLongestMatch = 258;
  if (n > 0) {
    tokens[t++] = in[0];
    ++freq[in[0]];
  }
  // Literal counts in four tables by position, so that a byte repeated (a skewed plane) does not
  // wait on the increment of its own count.
  std::array<std::array<std::uint32_t, 256>, 4> literal_freq{};
  for (std::size_t i = 1; i < n;) {
    // A match needs three bytes equal to the previous one: rare in noise, so this branch is
    // predicted, where testing each byte against its predecessor was not.
    std::uint32_t word = 0;
    if (i + 3 <= n) std::memcpy(&word, in + i - 1, 4);
    if (i + 3 <= n && word == (word & 0xffu) * 0x01010101u) {
      const std::size_t run = run_length(in + i, std::min(kLongestMatch, n - i), in[i - 1]);
      tokens[t++] = static_cast<std::uint16_t>(256 + run);
      ++freq[kLengthCodes.of_length[run].symbol];
      ++matches;
      i += run;
    } else {
      tokens[t++] = in[i];
      ++literal_freq[i & 3][in[i]];
      ++i;
    }
  }
  for (std::size_t v = 0; v < 256; ++v)
    freq[v] += literal_freq[0][v] + literal_freq[1][v] + literal_freq[2][v] + literal_freq[3][v];
  freq[256] = 1;  // end of block
  // 2. The codes: literal/length lengths (≤ 15 bits), one distance code (distance 1, symbol 0)
  //    of one bit.
  std::array<std::uint8_t, kLitLenSymbols> litlen_lengths{};
  huffman_lengths(freq.data(), kLitLenSymbols, 15, litlen_lengths.data());
  std::array<Code, kLitLenSymbols> litlen{};
  canonical_codes(litlen_lengths.data(), kLitLenSymbols, litlen.data());
  std::size_t hlit = kLitLenSymbols;
  while (hlit > 257 && litlen_lengths[hlit - 1] == 0) --hlit;
  constexpr std::size_t hdist = 1;
  // 3. The code lengths, run-length coded (symbols 16: repeat the previous 3-6 times, 17: 3-10
  //    zeros, 18: 11-138 zeros), and the code-length code (≤ 7 bits).
  std::array<std::uint8_t, kLitLenSymbols + hdist> all_lengths{};
  std::copy(litlen_lengths.begin(), litlen_lengths.begin() + static_cast<std::ptrdiff_t>(hlit), all_lengths.begin());
  all_lengths[hlit] = 1;  // the one distance code
  struct Item {
    std::uint8_t symbol, extra_bits, extra_value;
  };
  std::array<Item, kLitLenSymbols + hdist> items{};
  std::size_t item_count = 0;
  std::array<std::uint32_t, kCodeLengthSymbols> cl_freq{};
  auto item = [&](std::uint8_t symbol, std::uint8_t extra_bits = 0, std::size_t extra_value = 0) {
    items[item_count++] = {symbol, extra_bits, static_cast<std::uint8_t>(extra_value)};
    ++cl_freq[symbol];
  };
  const std::size_t total_lengths = hlit + hdist;
  for (std::size_t i = 0; i < total_lengths;) {
    const std::uint8_t v = all_lengths[i];
    std::size_t run = 1;
    while (i + run < total_lengths && all_lengths[i + run] == v) ++run;
    i += run;
    if (v == 0) {
      for (; run >= 11; run -= std::min<std::size_t>(run, 138)) item(18, 7, std::min<std::size_t>(run, 138) - 11);
      if (run >= 3) item(17, 3, run - 3);
      else for (; run > 0; --run) item(0);
    } else {
      item(v);
      for (--run; run >= 3; run -= std::min<std::size_t>(run, 6)) item(16, 2, std::min<std::size_t>(run, 6) - 3);
      for (; run > 0; --run) item(v);
    }
  }
  std::array<std::uint8_t, kCodeLengthSymbols> cl_lengths{};
  huffman_lengths(cl_freq.data(), kCodeLengthSymbols, 7, cl_lengths.data());
  std::array<Code, kCodeLengthSymbols> cl_codes{};
  canonical_codes(cl_lengths.data(), kCodeLengthSymbols, cl_codes.data());
  constexpr std::array<std::uint8_t, kCodeLengthSymbols> kOrder = {16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15};
  std::size_t hclen = kCodeLengthSymbols;
  while (hclen > 4 && cl_lengths[kOrder[hclen - 1]] == 0) --hclen;
  // 4. The stream: zlib header, the block's header, the tokens, end of block, Adler-32.
  out[0] = 0x78;
  out[1] = 0x01;
  BitWriter w(out + 2);
  w.put({0b101, 3});  // BFINAL = 1, BTYPE = 10 (dynamic Huffman codes)
  w.put({static_cast<std::uint32_t>(hlit - 257), 5});
  w.put({static_cast<std::uint32_t>(hdist - 1), 5});
  w.put({static_cast<std::uint32_t>(hclen - 4), 4});
  for (std::size_t k = 0; k < hclen; ++k) w.put({cl_lengths[kOrder[k]], 3});
  for (std::size_t k = 0; k < item_count; ++k) {
    const Item& it = items[k];
    const Code c = cl_codes[it.symbol];
    w.put({c.bits | (static_cast<std::uint32_t>(it.extra_value) << c.count), c.count + it.extra_bits});
  }
  // A whole match: length code, its extra bits, the one-bit distance code 0.
  std::array<Code, kLongestMatch + 1> match{};
  if (matches > 0)
    for (std::size_t length = 3; length <= kLongestMatch; ++length) {
      const LengthCode& l = kLengthCodes.of_length[length];
      const Code c = litlen[l.symbol];
      match[length] = {c.bits | (static_cast<std::uint32_t>(l.extra_value) << c.count), c.count + l.extra_bits + 1};
    }
  for (std::size_t k = 0; k < t; ++k) {
    const std::uint16_t token = tokens[k];
    w.put(token < 256 ? litlen[token] : match[token - 256]);
  }
  w.put(litlen[256]);
  std::uint8_t* end = w.finish();
  const std::uint32_t adler = libdeflate_adler32(1, in, n);
  for (int shift = 24; shift >= 0; shift -= 8) *end++ = static_cast<std::uint8_t>(adler >> shift);
  return static_cast<std::size_t>(end - out);
}

}  // namespace filogen
