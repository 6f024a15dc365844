// SPDX-License-Identifier: GPL-3.0-or-later
// A fast zlib-stream encoder for mostly-background image chunks (phantoms and label images).
//
// Why: after HDF5's shuffle filter, a chunk of a phantom or a label image is mostly long runs of
// one byte (the zero high bytes of the counts, the background, a label repeated along a row).
// zlib's run-length strategy (Z_RLE) codes those runs well but scans them a byte at a time
// (~0.6 GB/s here, the texture module's largest write cost). This encoder makes the same kind of
// stream — matches at distance 1 only, i.e. runs of the previous byte — but finds the runs eight
// bytes at a time and codes them with deflate's fixed Huffman codes (RFC 1951, block type 1), so
// it needs no statistics pass. What it gives up: literals cost 8 or 9 bits, where zlib's dynamic
// codes spend fewer on a skewed byte distribution, so chunks with much non-run content come out
// larger (see deflate_rle_fixed's caller in common/h5.cpp for the figures and the choice).
//
// The output is an ordinary zlib stream (RFC 1950: header 0x78 0x01, one final fixed-Huffman
// block, Adler-32): zlib, libdeflate, HDF5's deflate filter, h5py and Fiji decode it.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace filogen {

/// An upper bound of deflate_rle_fixed's output size for `n` input bytes.
std::size_t deflate_rle_fixed_bound(std::size_t n);

/// Encodes the `n` bytes at `in` as a zlib stream into `out` (at least deflate_rle_fixed_bound(n)
/// bytes) and returns its size.
std::size_t deflate_rle_fixed(const std::uint8_t* in, std::size_t n, std::uint8_t* out);

/// The same coding as one final deflate block only (no zlib header, no Adler-32), starting at a
/// byte boundary and padded to one: the end of a stream whose earlier part another encoder made
/// and flushed to a byte boundary (zlib's Z_SYNC_FLUSH). Its first byte is coded as a literal.
/// Returns the bytes written (at most deflate_rle_fixed_bound(n)).
std::size_t deflate_rle_fixed_final_block(const std::uint8_t* in, std::size_t n, std::uint8_t* out);

}  // namespace filogen
