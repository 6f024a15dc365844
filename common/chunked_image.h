// SPDX-License-Identifier: GPL-3.0-or-later
// A 3-D image stored as the chunks h5::Writer writes images in, of which only those that can hold
// a non-zero value exist.
//
// Why: the texture module's field of view is sized for the filopodia's reach and the cell's
// travel, so the body fills about a tenth of it and the rest is background. Dense [z][y][x]
// arrays of the phantom (uint32) and labels (uint16) cost 56 MB of fresh memory per step on the
// overexpressing preset, to be zeroed, filled, then gathered chunk by chunk again by the writer,
// which skips the chunks that stayed zero. A ChunkedImage holds the stored chunks only, in the
// file's chunk layout, so the writer compresses them in place (no gather), and a chunk nothing
// falls into is never made. In a file, an absent chunk is an unallocated HDF5 chunk that every
// reader (h5py, Fiji, napari) sees as the fill value 0: the file is the same as from the dense
// image.
#pragma once
#include <algorithm>
#include <array>
#include <cstdint>
#include <stdexcept>
#include <vector>

#include "common/huge_pages.h"

namespace filogen {

/// The chunk of the compressed images ([z][y][x], h5::Writer), before clamping to the extent.
inline constexpr std::array<std::int64_t, 3> kImageChunkZyx = {8, 64, 64};

/// The chunk grid of a [z][y][x] image: chunks of kImageChunkZyx clamped to the extent, numbered
/// in row-major order (z slowest). Along every axis the chunk is a power of two or the whole
/// extent, so a voxel's chunk and its place in the chunk are shifts and masks.
struct ChunkLayout {
  using Index = std::int64_t;
  std::array<Index, 3> shape{};   ///< voxels (z, y, x)
  std::array<Index, 3> chunk{};   ///< voxels per chunk (z, y, x)
  std::array<Index, 3> chunks{};  ///< chunks per axis (z, y, x)
  std::array<int, 3> shift{};     ///< chunk index along an axis = coordinate >> shift

  ChunkLayout() = default;
  explicit ChunkLayout(const std::array<Index, 3>& shape_zyx) : shape(shape_zyx) {
    for (std::size_t a = 0; a < 3; ++a) {
      if (shape[a] < 0) throw std::invalid_argument("ChunkLayout: negative extent");
      chunk[a] = std::max<Index>(1, std::min(shape[a], kImageChunkZyx[a]));
      chunks[a] = (shape[a] + chunk[a] - 1) / chunk[a];
      int s = 0;
      while ((Index{1} << s) < chunk[a]) ++s;  // a power of two, or ≥ the extent (one chunk)
      shift[a] = s;
    }
  }
  Index chunk_count() const { return chunks[0] * chunks[1] * chunks[2]; }
  /// Values per chunk: HDF5 stores edge chunks whole (zeros beyond the extent).
  Index chunk_elements() const { return chunk[0] * chunk[1] * chunk[2]; }
  Index chunk_of(Index z, Index y, Index x) const {
    return ((z >> shift[0]) * chunks[1] + (y >> shift[1])) * chunks[2] + (x >> shift[2]);
  }
  Index offset_in_chunk(Index z, Index y, Index x) const {
    return ((z & ((Index{1} << shift[0]) - 1)) * chunk[1] + (y & ((Index{1} << shift[1]) - 1))) * chunk[2] +
           (x & ((Index{1} << shift[2]) - 1));
  }
  /// The first voxel (z, y, x) of chunk `c`.
  std::array<Index, 3> origin(Index c) const {
    return {c / (chunks[1] * chunks[2]) * chunk[0], (c / chunks[2]) % chunks[1] * chunk[1], c % chunks[2] * chunk[2]};
  }
  /// Marks in `marks` (chunk_count() flags) every chunk meeting the voxel box [lo, hi] (z, y, x,
  /// inclusive), clipped to the image.
  void mark_box(std::array<Index, 3> lo, std::array<Index, 3> hi, std::vector<std::uint8_t>& marks) const {
    for (std::size_t a = 0; a < 3; ++a) {
      lo[a] = std::max<Index>(lo[a], 0);
      hi[a] = std::min<Index>(hi[a], shape[a] - 1);
      if (lo[a] > hi[a]) return;
    }
    for (Index cz = lo[0] >> shift[0]; cz <= hi[0] >> shift[0]; ++cz)
      for (Index cy = lo[1] >> shift[1]; cy <= hi[1] >> shift[1]; ++cy)
        for (Index cx = lo[2] >> shift[2]; cx <= hi[2] >> shift[2]; ++cx)
          marks[static_cast<std::size_t>((cz * chunks[1] + cy) * chunks[2] + cx)] = 1;
  }
};

/// A [z][y][x] image of T over `layout()`, made of the chunks chosen at construction (all zero
/// then); every other chunk is zero and stays so. Values are read with value(), written through
/// find() or chunk(); writing a voxel of an absent chunk is a logic error (find() gives nullptr).
/// Distinct chunks may be written by distinct threads.
template <class T>
class ChunkedImage {
 public:
  using Index = ChunkLayout::Index;
  ChunkedImage() = default;
  /// `stored[c]` non-zero: chunk c exists (zeros). The chunks share one buffer, first touched on
  /// all threads (touch_pages_in_parallel): they are fresh memory every step.
  ChunkedImage(const std::array<Index, 3>& shape_zyx, const std::vector<std::uint8_t>& stored)
      : layout_(shape_zyx), slot_(static_cast<std::size_t>(layout_.chunk_count()), -1) {
    if (stored.size() != slot_.size()) throw std::invalid_argument("ChunkedImage: one flag per chunk is needed");
    std::int32_t n = 0;
    for (std::size_t c = 0; c < slot_.size(); ++c)
      if (stored[c]) slot_[c] = n++;
    const auto values = static_cast<std::size_t>(n) * static_cast<std::size_t>(layout_.chunk_elements());
    values_.reserve(values);
    touch_pages_in_parallel(values_.data(), values * sizeof(T));
    values_.resize(values);
  }

  const ChunkLayout& layout() const { return layout_; }
  const std::array<Index, 3>& shape() const { return layout_.shape; }
  Index size() const { return layout_.shape[0] * layout_.shape[1] * layout_.shape[2]; }
  Index stored_chunks() const { return static_cast<Index>(values_.size()) / std::max<Index>(1, layout_.chunk_elements()); }

  /// Chunk `c`'s values (chunk_elements(), row-major in the chunk), or nullptr when it is absent.
  T* chunk(Index c) { return slot_[static_cast<std::size_t>(c)] < 0 ? nullptr : values_.data() + offset(c); }
  const T* chunk(Index c) const {
    return slot_[static_cast<std::size_t>(c)] < 0 ? nullptr : values_.data() + offset(c);
  }
  /// The voxel (z, y, x) inside the image, or nullptr when its chunk is absent.
  T* find(Index z, Index y, Index x) {
    T* c = chunk(layout_.chunk_of(z, y, x));
    return c ? c + layout_.offset_in_chunk(z, y, x) : nullptr;
  }
  T value(Index z, Index y, Index x) const {
    const T* c = chunk(layout_.chunk_of(z, y, x));
    return c ? c[layout_.offset_in_chunk(z, y, x)] : T{};
  }
  /// The image as a dense row-major [z][y][x] array (for tests and small images).
  std::vector<T> to_dense() const {
    std::vector<T> out(static_cast<std::size_t>(size()));
    for (Index z = 0; z < shape()[0]; ++z)
      for (Index y = 0; y < shape()[1]; ++y)
        for (Index x = 0; x < shape()[2]; ++x)
          out[static_cast<std::size_t>((z * shape()[1] + y) * shape()[2] + x)] = value(z, y, x);
    return out;
  }
  /// Same shape and the same value at every voxel (whichever chunks are stored).
  friend bool operator==(const ChunkedImage& a, const ChunkedImage& b) {
    return a.shape() == b.shape() && a.to_dense() == b.to_dense();
  }

 private:
  std::size_t offset(Index c) const {
    return static_cast<std::size_t>(slot_[static_cast<std::size_t>(c)]) * static_cast<std::size_t>(layout_.chunk_elements());
  }
  ChunkLayout layout_;
  std::vector<std::int32_t> slot_;  ///< per chunk: its place in values_, −1 absent
  std::vector<T> values_;
};

}  // namespace filogen
