// SPDX-License-Identifier: GPL-3.0-or-later
// A fast zlib-stream encoder for image chunks of byte planes (phantoms, label images, camera
// images after HDF5's shuffle filter), common/h5.cpp's coder for every compressed image.
//
// Why: after the shuffle, a chunk of a phantom or a label image is mostly long runs of one byte
// (the zero high bytes of the counts, the background, a label repeated along a row) and at most
// a plane of small noisy values (the counts' low byte, the camera's noise). zlib's run-length
// strategy (Z_RLE) codes exactly that well but scans the runs a byte at a time and was the
// texture module's largest write cost; libdeflate searches for longer matches that these
// images do not have. This encoder makes the same kind of stream as Z_RLE — literals and matches
// at distance 1 only, i.e. runs of the previous byte — finds the runs eight to 32 bytes at a
// time, and codes them in one dynamic-Huffman block (RFC 1951, block type 2) with codes built
// from the chunk's own symbol counts, so noisy small values cost about their entropy.
//
// The output is an ordinary zlib stream (RFC 1950: header 0x78 0x01, one final block, Adler-32):
// zlib, libdeflate, HDF5's deflate filter, h5py and Fiji decode it.
#pragma once
#include <cstddef>
#include <cstdint>

namespace filogen {

/// An upper bound of deflate_rle_dynamic's output size for `n` input bytes.
std::size_t deflate_rle_dynamic_bound(std::size_t n);

/// Encodes the `n` bytes at `in` as a zlib stream into `out` (at least
/// deflate_rle_dynamic_bound(n) bytes) and returns its size. The literal/length code is limited
/// to deflate's 15 bits and the code-length code to 7 (frequencies halved until the Huffman tree
/// fits), both complete; the one distance code (distance 1) has one bit.
std::size_t deflate_rle_dynamic(const std::uint8_t* in, std::size_t n, std::uint8_t* out);

}  // namespace filogen
