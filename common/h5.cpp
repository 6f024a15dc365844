// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/h5.h"

#include <fmt/format.h>

#include <libdeflate.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstring>
#include <map>
#include <memory>
#include <set>
#include <mutex>
#include <stdexcept>

#include "common/atomic_file.h"
#include "common/deflate_rle.h"
#include "common/error.h"
#include "common/huge_pages.h"
#include "common/h5_detail.h"
#include "common/mapped_file.h"
#include "common/parallel.h"
#include "common/text.h"

namespace filogen::h5 {
namespace detail {

Handle open_read_only(const std::filesystem::path& file) {
  std::error_code ec;
  const auto bytes = std::filesystem::file_size(file, ec);
  if (!ec && bytes <= kWholeFileReadBytes) {
    Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    if (fapl.valid() && H5Pset_fapl_core(fapl.get(), 1 << 20, 0) >= 0) {
      Handle f(H5Fopen(file.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
      // HDF5 opens the target of an external link with the driver of the file that holds the
      // link: a small texture.h5 would read the 32 MB particle file it links to whole. Such a
      // file is opened again as the others are.
      bool has_external_link = false;
      auto visit = [](hid_t, const char*, const H5L_info_t* info, void* found) -> herr_t {
        if (info->type != H5L_TYPE_EXTERNAL) return 0;
        *static_cast<bool*>(found) = true;
        return 1;  // stop
      };
      if (f.valid() && H5Lvisit(f.get(), H5_INDEX_NAME, H5_ITER_NATIVE, visit, &has_external_link) >= 0 &&
          !has_external_link)
        return f;
    }
  }
  return Handle(H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
}

void silence_library_errors() {
  static std::once_flag once;
  std::call_once(once, [] {
    // No library clean-up at exit: a file whose close failed (disk full) would be flushed again
    // there and crash the process. Every file is closed or abandoned (its .tmp removed) by us.
    H5dont_atexit();
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  });
}

hid_t native_type(Dtype d) {
  switch (d) {
    case Dtype::float64: return H5T_NATIVE_DOUBLE;
    case Dtype::float32: return H5T_NATIVE_FLOAT;
    case Dtype::int64: return H5T_NATIVE_INT64;
    case Dtype::int32: return H5T_NATIVE_INT32;
    case Dtype::uint32: return H5T_NATIVE_UINT32;
    case Dtype::uint16: return H5T_NATIVE_UINT16;
    case Dtype::uint8: return H5T_NATIVE_UINT8;
    case Dtype::string: break;
  }
  throw std::logic_error("native_type(string)");
}

std::optional<Dtype> dtype_of(hid_t type) {
  const H5T_class_t cls = H5Tget_class(type);
  const std::size_t size = H5Tget_size(type);
  if (cls == H5T_FLOAT) {
    if (size == 8) return Dtype::float64;
    if (size == 4) return Dtype::float32;
  } else if (cls == H5T_INTEGER) {
    const bool is_signed = H5Tget_sign(type) == H5T_SGN_2;
    if (is_signed && size == 8) return Dtype::int64;
    if (is_signed && size == 4) return Dtype::int32;
    if (!is_signed && size == 4) return Dtype::uint32;
    if (!is_signed && size == 2) return Dtype::uint16;
    if (!is_signed && size == 1) return Dtype::uint8;
  } else if (cls == H5T_STRING) {
    return Dtype::string;
  }
  return std::nullopt;
}

bool exists(hid_t file, const std::string& path) {
  std::size_t pos = 1;
  while (pos <= path.size()) {
    const std::size_t next = path.find('/', pos);
    const std::string prefix = path.substr(0, next);
    if (H5Lexists(file, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    if (next == std::string::npos) break;
    pos = next + 1;
  }
  return true;
}

std::optional<std::pair<std::string, std::string>> external_link_target(hid_t file, const std::string& path) {
  H5L_info_t info;
  if (H5Lget_info(file, path.c_str(), &info, H5P_DEFAULT) < 0 || info.type != H5L_TYPE_EXTERNAL) return std::nullopt;
  std::vector<char> value(info.u.val_size);
  unsigned flags = 0;
  const char* target_file = nullptr;
  const char* target_path = nullptr;
  if (H5Lget_val(file, path.c_str(), value.data(), value.size(), H5P_DEFAULT) < 0 ||
      H5Lunpack_elink_val(value.data(), value.size(), &flags, &target_file, &target_path) < 0)
    return std::nullopt;
  return std::pair<std::string, std::string>{target_file, target_path};
}

std::vector<hsize_t> dims_of(hid_t dataset) {
  Handle space(H5Dget_space(dataset), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
  if (rank > 0) H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

std::optional<std::pair<Dtype, std::size_t>> attribute_info(hid_t object, const char* name) {
  if (H5Aexists(object, name) <= 0) return std::nullopt;
  Handle attr(H5Aopen(object, name, H5P_DEFAULT), H5Aclose);
  if (!attr.valid()) return std::nullopt;
  Handle type(H5Aget_type(attr.get()), H5Tclose);
  Handle space(H5Aget_space(attr.get()), H5Sclose);
  const auto dtype = dtype_of(type.get());
  if (!dtype) return std::nullopt;
  const hssize_t n = H5Sget_simple_extent_npoints(space.get());
  return std::make_pair(*dtype, static_cast<std::size_t>(std::max<hssize_t>(n, 0)));
}

std::optional<std::string> string_attribute(hid_t object, const char* name) {
  const auto info = attribute_info(object, name);
  if (!info || info->first != Dtype::string) return std::nullopt;
  Handle attr(H5Aopen(object, name, H5P_DEFAULT), H5Aclose);
  Handle type(H5Aget_type(attr.get()), H5Tclose);
  if (H5Tis_variable_str(type.get()) > 0) {
    char* value = nullptr;
    Handle mem(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mem.get(), H5T_VARIABLE);
    H5Tset_cset(mem.get(), H5Tget_cset(type.get()));
    if (H5Aread(attr.get(), mem.get(), &value) < 0 || !value) return std::nullopt;
    std::string out(value);
    H5free_memory(value);
    return out;
  }
  const std::size_t size = H5Tget_size(type.get());
  std::string out(size, '\0');
  if (H5Aread(attr.get(), type.get(), out.data()) < 0) return std::nullopt;
  out.resize(std::strlen(out.c_str()));
  return out;
}

std::optional<std::vector<double>> double_attribute(hid_t object, const char* name) {
  const auto info = attribute_info(object, name);
  if (!info || info->first == Dtype::string) return std::nullopt;
  Handle attr(H5Aopen(object, name, H5P_DEFAULT), H5Aclose);
  std::vector<double> values(info->second);
  if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, values.data()) < 0) return std::nullopt;
  return values;
}

std::optional<std::int64_t> int_attribute(hid_t object, const char* name) {
  const auto info = attribute_info(object, name);
  if (!info || info->second != 1) return std::nullopt;
  if (info->first != Dtype::int64 && info->first != Dtype::int32) return std::nullopt;
  Handle attr(H5Aopen(object, name, H5P_DEFAULT), H5Aclose);
  std::int64_t v = 0;
  if (H5Aread(attr.get(), H5T_NATIVE_INT64, &v) < 0) return std::nullopt;
  return v;
}

bool for_each_block(hid_t dataset, const std::function<void(const double*, std::size_t)>& visit) {
  const std::vector<hsize_t> dims = dims_of(dataset);
  if (dims.empty()) {
    double v = 0;
    if (H5Dread(dataset, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, &v) < 0) return false;
    visit(&v, 1);
    return true;
  }
  hsize_t row = 1;
  for (std::size_t i = 1; i < dims.size(); ++i) row *= dims[i];
  if (dims[0] == 0 || row == 0) return true;
  const hsize_t rows_per_block = std::max<hsize_t>(1, (hsize_t(1) << 20) / row);
  Handle file_space(H5Dget_space(dataset), H5Sclose);
  std::vector<double> buffer;
  for (hsize_t start = 0; start < dims[0]; start += rows_per_block) {
    std::vector<hsize_t> offset(dims.size(), 0), count = dims;
    offset[0] = start;
    count[0] = std::min(rows_per_block, dims[0] - start);
    if (H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, offset.data(), nullptr, count.data(), nullptr) < 0)
      return false;
    Handle mem_space(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose);
    buffer.resize(count[0] * row);
    if (H5Dread(dataset, H5T_NATIVE_DOUBLE, mem_space.get(), file_space.get(), H5P_DEFAULT, buffer.data()) < 0)
      return false;
    visit(buffer.data(), buffer.size());
  }
  return true;
}

}  // namespace detail

using detail::Handle;

namespace {
template <class T>
constexpr Dtype dtype_for();
template <> constexpr Dtype dtype_for<double>() { return Dtype::float64; }
template <> constexpr Dtype dtype_for<float>() { return Dtype::float32; }
template <> constexpr Dtype dtype_for<std::int64_t>() { return Dtype::int64; }
template <> constexpr Dtype dtype_for<std::int32_t>() { return Dtype::int32; }
template <> constexpr Dtype dtype_for<std::uint32_t>() { return Dtype::uint32; }
template <> constexpr Dtype dtype_for<std::uint16_t>() { return Dtype::uint16; }
template <> constexpr Dtype dtype_for<std::uint8_t>() { return Dtype::uint8; }

void write_string_attribute(hid_t object, const char* name, const std::string& value) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle attr(H5Acreate2(object, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  const char* p = value.c_str();
  if (!attr.valid() || H5Awrite(attr.get(), type.get(), &p) < 0)
    throw IoError(fmt::format("cannot write attribute '{}'", name));
}

template <class T>
void write_scalar_attribute(hid_t object, const char* name, T value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  const hid_t type = detail::native_type(dtype_for<T>());
  Handle attr(H5Acreate2(object, name, type, space.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!attr.valid() || H5Awrite(attr.get(), type, &value) < 0)
    throw IoError(fmt::format("cannot write attribute '{}'", name));
}
/// Object-creation properties that keep files byte-identical between reruns: HDF5 otherwise
/// stores creation and modification times in every object header.
Handle untimed(hid_t property_class) {
  Handle p(H5Pcreate(property_class), H5Pclose);
  H5Pset_obj_track_times(p.get(), 0);
  return p;
}

// Compressed images (the compress = true datasets of the schemas, all [z][y][x]): chunks of
// detail::kImageChunk voxels, shuffle + deflate level 1, compressed on all threads and written with
// H5Dwrite_chunk; a chunk of zeros only is not written at all (HDF5 leaves it unallocated and any
// reader gets the fill value 0 for it). The images are mostly background: a 9.4 M-voxel
// phantom (uint32) and its labels (uint16) compress ~60-140:1. Measured on that texture.h5:
// deflate level 6 took 2.5x longer than level 1 for a file 30% smaller, and without shuffle
// the phantom was 50% larger. Readers (h5py, Fiji, napari) see an ordinary chunked dataset.
constexpr int kDeflateLevel = 1;

/// The chunks of a 3-D dataset of `dims` stored in chunks of `chunk`, numbered in row-major order.
struct ChunkGrid {
  std::array<hsize_t, 3> dims, chunk, n;
  ChunkGrid(const std::array<hsize_t, 3>& dims_, const std::array<hsize_t, 3>& chunk_) : dims(dims_), chunk(chunk_) {
    for (std::size_t a = 0; a < 3; ++a) n[a] = (dims[a] + chunk[a] - 1) / chunk[a];
  }
  std::int64_t count() const { return static_cast<std::int64_t>(n[0] * n[1] * n[2]); }
  /// Values per chunk: HDF5 stores edge chunks whole.
  std::size_t elements() const { return chunk[0] * chunk[1] * chunk[2]; }
  /// The first voxel (z, y, x) of chunk number c.
  std::array<hsize_t, 3> origin(std::int64_t c) const {
    const auto u = static_cast<hsize_t>(c);
    return {u / (n[1] * n[2]) * chunk[0], (u / n[2]) % n[1] * chunk[1], u % n[2] * chunk[2]};
  }
  /// Calls row(offset in the dataset, offset in the chunk, width) for each row of the chunk at
  /// `origin` that lies inside the dataset.
  template <class F>
  void for_each_row(const std::array<hsize_t, 3>& origin, F&& row) const {
    const auto [z0, y0, x0] = origin;
    const hsize_t width = std::min(chunk[2], dims[2] - x0);
    for (hsize_t z = 0; z < chunk[0] && z0 + z < dims[0]; ++z)
      for (hsize_t y = 0; y < chunk[1] && y0 + y < dims[1]; ++y)
        row(((z0 + z) * dims[1] + y0 + y) * dims[2] + x0, (z * chunk[1] + y) * chunk[2], width);
  }
};

/// The range of chunk c's values inside the dataset's extent (`values` at full chunk size), or
/// of the fill value 0 for an unallocated chunk (nullptr).
template <class T>
detail::ValueRange range_in_extent(const ChunkGrid& grid, std::int64_t c, const T* values) {
  if (!values) {
    const T zero{};
    return detail::value_range(&zero, 1);
  }
  detail::ValueRange range;
  grid.for_each_row(grid.origin(c), [&](hsize_t, hsize_t from, hsize_t width) {
    detail::merge(range, detail::value_range(values + from, width));
  });
  return range;
}

}  // namespace

namespace detail {

namespace {
// Byte b of a value is its b-th byte in memory (HDF5's filter), i.e. bits 8b.. on this
// little-endian machine (static_assert in deflate_rle.cpp). The word-wise loops vectorize: on
// 2- and 4-byte images they are several times faster than the byte-wise ones, which were a
// third of the label image's write.
template <class U>
void shuffle_words(const unsigned char* values, std::size_t elements, unsigned char* out) {
  for (std::size_t i = 0; i < elements; ++i) {
    U v;
    std::memcpy(&v, values + i * sizeof(U), sizeof(U));
    for (std::size_t b = 0; b < sizeof(U); ++b) out[b * elements + i] = static_cast<unsigned char>(v >> (8 * b));
  }
}
template <class U>
void unshuffle_words(const unsigned char* shuffled, std::size_t elements, unsigned char* out) {
  for (std::size_t i = 0; i < elements; ++i) {
    U v = 0;
    for (std::size_t b = 0; b < sizeof(U); ++b) v |= static_cast<U>(U{shuffled[b * elements + i]} << (8 * b));
    std::memcpy(out + i * sizeof(U), &v, sizeof(U));
  }
}
}  // namespace

void shuffle(const unsigned char* values, std::size_t elements, std::size_t size, unsigned char* out) {
  if (size == 2) return shuffle_words<std::uint16_t>(values, elements, out);
  if (size == 4) return shuffle_words<std::uint32_t>(values, elements, out);
  if (size == 8) return shuffle_words<std::uint64_t>(values, elements, out);
  for (std::size_t i = 0; i < elements; ++i)
    for (std::size_t b = 0; b < size; ++b) out[b * elements + i] = values[i * size + b];
}
void unshuffle(const unsigned char* shuffled, std::size_t elements, std::size_t size, unsigned char* out) {
  if (size == 2) return unshuffle_words<std::uint16_t>(shuffled, elements, out);
  if (size == 4) return unshuffle_words<std::uint32_t>(shuffled, elements, out);
  if (size == 8) return unshuffle_words<std::uint64_t>(shuffled, elements, out);
  for (std::size_t b = 0; b < size; ++b)
    for (std::size_t i = 0; i < elements; ++i) out[i * size + b] = shuffled[b * elements + i];
}

// (h5_detail.h) Every chunk is coded by deflate_rle_dynamic (common/deflate_rle.h): literals
// and runs of the previous byte under Huffman codes of the chunk's own symbol counts, one block.
// The images are a few byte planes of long runs (background, zero high bytes, a label along a
// row) and at most one of small noisy values (the phantom's counts, the camera's noise), which is
// what it codes well; longer-distance matches would find next to nothing in them. Figures:
// filogen-bench-images (one thread) on frame 20 of an overexpressing run,
// docs/benchmarks/images.txt: a phantom in 6.4 ms and 0.367 MB, against 29.5 ms and 0.365 MB for
// zlib's run-length strategy, 31.5 ms and 0.533 MB for zlib's default (HDF5's own filter) and
// 42 ms and 0.452 MB for libdeflate level 1; the labels in 1.4 ms and 0.053 MB (zlib's
// run-length strategy 9.1 ms, same size); the camera's image in 5.4 ms and 0.573 MB (libdeflate
// 13.1 ms, 0.583 MB). The coding we used before (zlib's run-length strategy on the planes with
// content, fixed-Huffman runs for the rest, libdeflate for noisy images) took 13 ms for 0.41 MB
// on a phantom and 2.8 ms for 0.087 MB on the labels (frame 4).
void deflate_chunk(const std::vector<unsigned char>& shuffled, std::vector<unsigned char>& out) {
  // Coded into per-thread scratch of the coder's bound, then copied out at its real size (a few
  // KB): sizing `out` to the bound zeroed that much per chunk, and its fresh pages each batch.
  thread_local std::vector<unsigned char> scratch;
  const std::size_t bound = deflate_rle_dynamic_bound(shuffled.size());
  if (scratch.size() < bound) scratch.resize(bound);
  out.assign(scratch.data(), scratch.data() + deflate_rle_dynamic(shuffled.data(), shuffled.size(), scratch.data()));
}

}  // namespace detail

namespace {

using detail::deflate_chunk;
using detail::shuffle;
using detail::unshuffle;

/// Writes the chunks of a 3-D image into the chunked shuffle + deflate dataset `ds` of `grid`:
/// the chunks are shuffled and deflated (zlib streams, detail::deflate_chunk) on
/// default_threads() threads, as HDF5's own filters would (so readers decode them with the
/// standard pipeline), and chunks of zeros only are not written (HDF5
/// leaves them unallocated). `chunk_values(c, range, non_zero)` gives chunk c's values at full
/// chunk size (zeros beyond the extent) as Stored, the file's type T or a narrower unsigned type
/// (widened as it is shuffled: its byte planes, then zero planes), or nullptr for a chunk of
/// zeros, and sets the range of its values inside the extent and its count of non-zero values.
/// The range of all the values written, or nullopt on a write error.
template <class T, class Stored = T, class ChunkValues>
std::optional<detail::ValueRange> write_compressed_chunks(hid_t ds, const ChunkGrid& grid, ChunkValues&& chunk_values) {
  const std::int64_t total = grid.count();
  const std::size_t elements = grid.elements();
  // Compressed in batches so that memory stays bounded; written in chunk order (deterministic file).
  constexpr std::int64_t kBatch = 256;
  std::vector<std::vector<unsigned char>> compressed(static_cast<std::size_t>(std::min(total, kBatch)));
  std::vector<detail::ValueRange> ranges(compressed.size());
  detail::ValueRange range;
  for (std::int64_t first = 0; first < total; first += kBatch) {
    const std::int64_t count = std::min(kBatch, total - first);
    parallel_for(count, default_threads(), [&](std::int64_t k) {
      std::vector<unsigned char>& out = compressed[static_cast<std::size_t>(k)];
      out.clear();
      std::size_t non_zero = 0;
      const Stored* values = chunk_values(first + k, ranges[static_cast<std::size_t>(k)], non_zero);
      if (!values || non_zero == 0) return;  // left unallocated: read back as the fill value 0
      thread_local std::vector<unsigned char> shuffled;  // per thread, not per chunk
      shuffled.resize(elements * sizeof(T));
      shuffle(reinterpret_cast<const unsigned char*>(values), elements, sizeof(Stored), shuffled.data());
      std::fill(shuffled.begin() + static_cast<std::ptrdiff_t>(elements * sizeof(Stored)), shuffled.end(), 0);
      deflate_chunk(shuffled, out);
    });
    for (std::int64_t k = 0; k < count; ++k) {
      detail::merge(range, ranges[static_cast<std::size_t>(k)]);
      const std::vector<unsigned char>& out = compressed[static_cast<std::size_t>(k)];
      if (out.empty()) continue;
      const std::array<hsize_t, 3> offset = grid.origin(first + k);
      if (H5Dwrite_chunk(ds, H5P_DEFAULT, 0, offset.data(), out.size(), out.data()) < 0) return std::nullopt;
    }
  }
  return range;
}

/// write_compressed_chunks of a dense row-major image: each chunk gathered into per-thread
/// scratch (its range and non-zero count taken as it is copied).
template <class T>
std::optional<detail::ValueRange> write_compressed_chunks(hid_t ds, const T* data, const ChunkGrid& grid) {
  return write_compressed_chunks<T>(ds, grid, [&](std::int64_t c, detail::ValueRange& range, std::size_t& non_zero) {
    // A fresh 128 KiB buffer per chunk was a fresh mapping from malloc each time.
    thread_local std::vector<T> values;
    values.assign(grid.elements(), T{});
    range = {};
    grid.for_each_row(grid.origin(c), [&](hsize_t from, hsize_t to, hsize_t width) {
      for (hsize_t x = 0; x < width; ++x) non_zero += (values[to + x] = data[from + x]) != T{};
      detail::merge(range, detail::value_range(data + from, width));
    });
    return static_cast<const T*>(values.data());
  });
}

/// write_compressed_chunks of a ChunkedImage of T into a dataset of FileT: T itself or a wider
/// unsigned type (the stored chunks are widened as they are shuffled). Absent chunks are zeros.
template <class FileT, class T>
std::optional<detail::ValueRange> write_compressed_chunks(hid_t ds, const ChunkedImage<T>& image, const ChunkGrid& grid) {
  static_assert(std::is_same_v<FileT, T> || (std::is_unsigned_v<T> && std::is_unsigned_v<FileT> && sizeof(T) < sizeof(FileT)));
  return write_compressed_chunks<FileT, T>(ds, grid, [&](std::int64_t c, detail::ValueRange& range, std::size_t& non_zero) {
    const T* stored = image.chunk(c);
    if (!stored) {
      range = range_in_extent<FileT>(grid, c, nullptr);
      return static_cast<const T*>(nullptr);
    }
    // Range and non-zero count row by row, each row while it is in L1 (two passes over the
    // chunk cost 2 ms a step on the phantom and labels). Beyond the extent an edge chunk holds
    // zeros (never written): not in the range, nothing to count.
    range = {};
    grid.for_each_row(grid.origin(c), [&](hsize_t, hsize_t from, hsize_t width) {
      detail::merge(range, detail::value_range(stored + from, width));
      for (hsize_t x = 0; x < width; ++x) non_zero += stored[from + x] != T{};
    });
    return stored;
  });
}

}  // namespace

namespace detail {
namespace {
/// Decodes every chunk of `ds` (3-D, chunked, exactly shuffle then deflate, fill value 0, file
/// type T) on default_threads() threads and hands each to visit(grid, chunk, values): the
/// chunk's index and its values at full chunk size (row-major), or nullptr for an unallocated
/// chunk (all the fill value 0). nullopt when the dataset is of another form; false when a chunk
/// cannot be read or decoded (a corrupt file).
template <class T, class Visit>
std::optional<bool> for_each_decoded_chunk(hid_t ds, Visit&& visit) {
  Handle dcpl(H5Dget_create_plist(ds), H5Pclose);
  Handle type(H5Dget_type(ds), H5Tclose);
  if (!dcpl.valid() || !type.valid() || H5Pget_layout(dcpl.get()) != H5D_CHUNKED ||
      H5Tequal(type.get(), native_type(dtype_for<T>())) <= 0)
    return std::nullopt;
  const std::vector<hsize_t> dims = dims_of(ds);
  std::array<hsize_t, 3> chunk{};
  if (dims.size() != 3 || H5Pget_chunk(dcpl.get(), 3, chunk.data()) != 3 || H5Pget_nfilters(dcpl.get()) != 2)
    return std::nullopt;
  const H5Z_filter_t pipeline[2] = {H5Z_FILTER_SHUFFLE, H5Z_FILTER_DEFLATE};
  for (unsigned f = 0; f < 2; ++f) {
    unsigned flags = 0, config = 0;
    std::size_t n_values = 8;
    unsigned values[8];
    if (H5Pget_filter2(dcpl.get(), f, &flags, &n_values, values, 0, nullptr, &config) != pipeline[f])
      return std::nullopt;
  }
  H5D_fill_value_t fill_status;
  if (H5Pfill_value_defined(dcpl.get(), &fill_status) < 0) return std::nullopt;
  if (fill_status == H5D_FILL_VALUE_USER_DEFINED) {
    T fill{};
    if (H5Pget_fill_value(dcpl.get(), native_type(dtype_for<T>()), &fill) < 0 || fill != T{}) return std::nullopt;
  }
  const ChunkGrid grid({dims[0], dims[1], dims[2]}, chunk);
  const std::size_t elements = grid.elements(), bytes = elements * sizeof(T);
  // The raw (compressed) chunks, read in file order on this thread (the HDF5 library is serial);
  // an unallocated chunk has no data and reads as the fill value 0.
  struct Raw {
    unsigned mask = 0;  // the filters HDF5 skipped for this chunk (bit f: filter f)
    std::vector<unsigned char> data;
  };
  std::vector<Raw> raw(static_cast<std::size_t>(grid.count()));
  for (std::int64_t c = 0; c < grid.count(); ++c) {
    Raw& r = raw[static_cast<std::size_t>(c)];
    const std::array<hsize_t, 3> origin = grid.origin(c);
    haddr_t address = HADDR_UNDEF;
    hsize_t size = 0;
    if (H5Dget_chunk_info_by_coord(ds, origin.data(), &r.mask, &address, &size) < 0) return false;
    if (address == HADDR_UNDEF || size == 0) continue;
    r.data.resize(size);
    if (H5Dread_chunk(ds, H5P_DEFAULT, origin.data(), &r.mask, r.data.data()) < 0) return false;
  }
  std::atomic<bool> corrupt{false};
  parallel_for(grid.count(), default_threads(), [&](std::int64_t c) {
    const Raw& r = raw[static_cast<std::size_t>(c)];
    if (r.data.empty()) return visit(grid, c, static_cast<const T*>(nullptr));
    thread_local std::vector<unsigned char> shuffled, values;  // per thread, not per chunk
    shuffled.resize(bytes);
    values.resize(bytes);
    if (r.mask & 2u) {  // deflate skipped
      if (r.data.size() != bytes) return void(corrupt = true);
      std::memcpy(shuffled.data(), r.data.data(), bytes);
    } else {
      thread_local const std::unique_ptr<libdeflate_decompressor, void (*)(libdeflate_decompressor*)> d(
          libdeflate_alloc_decompressor(), libdeflate_free_decompressor);  // per thread, not per chunk
      std::size_t got = 0;
      const auto status = d ? libdeflate_zlib_decompress(d.get(), r.data.data(), r.data.size(), shuffled.data(), bytes, &got)
                            : LIBDEFLATE_BAD_DATA;
      if (status != LIBDEFLATE_SUCCESS || got != bytes) return void(corrupt = true);
    }
    if (r.mask & 1u) values.swap(shuffled);  // shuffle skipped
    else unshuffle(shuffled.data(), elements, sizeof(T), values.data());
    visit(grid, c, reinterpret_cast<const T*>(values.data()));
  });
  return !corrupt;
}
}  // namespace

template <class T, class Out>
std::optional<bool> read_shuffled_deflate_chunks(hid_t ds, Out* out) {
  // Every value of `out` is written once: decoded chunks and the zeros of unallocated ones.
  return for_each_decoded_chunk<T>(ds, [out](const ChunkGrid& grid, std::int64_t c, const T* values) {
    grid.for_each_row(grid.origin(c), [&](hsize_t to, hsize_t from, hsize_t width) {
      if (!values) std::fill_n(out + to, width, Out{});
      else if constexpr (std::is_same_v<T, Out>) std::memcpy(out + to, values + from, width * sizeof(T));
      else std::copy_n(values + from, width, out + to);  // converted as it is placed
    });
  });
}

template <class T>
std::optional<bool> range_of_shuffled_deflate_chunks(hid_t ds, ValueRange& range) {
  std::mutex merging;
  return for_each_decoded_chunk<T>(ds, [&](const ChunkGrid& grid, std::int64_t c, const T* values) {
    const ValueRange chunk_range = range_in_extent(grid, c, values);
    const std::lock_guard<std::mutex> lock(merging);
    merge(range, chunk_range);
  });
}

template <class T>
bool read_all(hid_t ds, T* out) {
  if (const std::optional<bool> decoded = read_shuffled_deflate_chunks<T, T>(ds, out)) return *decoded;
  return H5Dread(ds, native_type(dtype_for<T>()), H5S_ALL, H5S_ALL, H5P_DEFAULT, out) >= 0;
}

bool read_all_as_float(hid_t ds, Dtype dtype, float* out) {
  std::optional<bool> decoded;
  switch (dtype) {
    case Dtype::float32: decoded = read_shuffled_deflate_chunks<float, float>(ds, out); break;
    case Dtype::uint32: decoded = read_shuffled_deflate_chunks<std::uint32_t, float>(ds, out); break;
    case Dtype::uint16: decoded = read_shuffled_deflate_chunks<std::uint16_t, float>(ds, out); break;
    case Dtype::uint8: decoded = read_shuffled_deflate_chunks<std::uint8_t, float>(ds, out); break;
    default: break;  // read by HDF5's own conversion
  }
  if (decoded) return *decoded;
  return H5Dread(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, out) >= 0;
}

template <class T>
std::optional<Mapped> map_values(hid_t ds) {
  const std::vector<hsize_t> dims = dims_of(ds);
  std::size_t count = 1;
  for (hsize_t d : dims) count *= static_cast<std::size_t>(d);
  const std::size_t bytes = count * sizeof(T);
  if (bytes < kMinMappedBytes) return std::nullopt;
  Handle plist(H5Dget_create_plist(ds), H5Pclose);
  if (!plist.valid() || H5Pget_layout(plist.get()) != H5D_CONTIGUOUS || H5Pget_nfilters(plist.get()) != 0 ||
      H5Pget_external_count(plist.get()) != 0)
    return std::nullopt;
  Handle type(H5Dget_type(ds), H5Tclose);
  if (!type.valid() || H5Tequal(type.get(), native_type(dtype_for<T>())) <= 0) return std::nullopt;
  const haddr_t offset = H5Dget_offset(ds);
  if (offset == HADDR_UNDEF || offset % alignof(T) != 0 || H5Dget_storage_size(ds) != bytes) return std::nullopt;
  // The file that holds the dataset (an external link's target), and no user block: then the
  // offset is from the start of the file.
  Handle file(H5Iget_file_id(ds), H5Fclose);
  Handle fcpl(file.valid() ? H5Fget_create_plist(file.get()) : -1, H5Pclose);
  hsize_t user_block = 1;
  if (!fcpl.valid() || H5Pget_userblock(fcpl.get(), &user_block) < 0 || user_block != 0) return std::nullopt;
  const ssize_t name_length = H5Fget_name(ds, nullptr, 0);
  if (name_length <= 0) return std::nullopt;
  std::string name(static_cast<std::size_t>(name_length), '\0');
  if (H5Fget_name(ds, name.data(), name.size() + 1) != name_length) return std::nullopt;
  auto region = map_file_region(name, offset, bytes);
  if (!region) return std::nullopt;
  Mapped m;
  m.mapping = std::move(region->mapping);
  m.data = region->data;
  m.count = count;
  m.dtype = dtype_for<T>();
  return m;
}

#define FILOGEN_READ_ALL(T)                                                     \
  template std::optional<bool> read_shuffled_deflate_chunks<T, T>(hid_t, T*);  \
  template std::optional<bool> range_of_shuffled_deflate_chunks<T>(hid_t, ValueRange&); \
  template bool read_all(hid_t, T*);                                           \
  template std::optional<Mapped> map_values<T>(hid_t);
FILOGEN_READ_ALL(double)
FILOGEN_READ_ALL(float)
FILOGEN_READ_ALL(std::int64_t)
FILOGEN_READ_ALL(std::int32_t)
FILOGEN_READ_ALL(std::uint32_t)
FILOGEN_READ_ALL(std::uint16_t)
FILOGEN_READ_ALL(std::uint8_t)
#undef FILOGEN_READ_ALL
template std::optional<bool> read_shuffled_deflate_chunks<std::uint32_t, float>(hid_t, float*);
template std::optional<bool> read_shuffled_deflate_chunks<std::uint16_t, float>(hid_t, float*);
template std::optional<bool> read_shuffled_deflate_chunks<std::uint8_t, float>(hid_t, float*);
}  // namespace detail

namespace {
/// Creates the groups along `path` (all but its last component) that do not exist yet.
bool create_parent_groups(hid_t file, const std::string& path) {
  std::size_t pos = path.find('/', 1);
  while (pos != std::string::npos) {
    const std::string group = path.substr(0, pos);
    if (H5Lexists(file, group.c_str(), H5P_DEFAULT) <= 0) {
      Handle gcpl = untimed(H5P_GROUP_CREATE);
      Handle g(H5Gcreate2(file, group.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
      if (!g.valid()) return false;
    }
    pos = path.find('/', pos + 1);
  }
  return true;
}
}  // namespace

// ---------------------------------------------------------------------------------------------
struct Writer::Impl {
  std::filesystem::path final_path, tmp_path;
  FileKind kind;
  const FileSchema* schema = nullptr;
  Handle file;
  bool committed = false;
  /// Value ranges of the datasets written, computed from the caller's buffers (commit() checks
  /// them instead of reading the values back).
  std::map<std::string, detail::ValueRange> ranges;
  /// Datasets written as external links (link()): commit() checks their structure through the
  /// link, not their values (their own file was checked when it was committed).
  std::set<std::string> linked;

  [[noreturn]] void io_fail(const std::string& what) const {
    throw IoError(fmt::format("{}: {}", tmp_path.string(), what));
  }

  /// Writes a 3-D image of T as dataset `path` of type FileT (T, or a wider unsigned type):
  /// Writer::write(path, ChunkedImage) and write_widened.
  template <class FileT, class T>
  void write_image(const std::string& path, const ChunkedImage<T>& image) {
    const auto& n = image.shape();
    const std::vector<std::size_t> shape = {static_cast<std::size_t>(n[0]), static_cast<std::size_t>(n[1]),
                                            static_cast<std::size_t>(n[2])};
    std::array<hsize_t, 3> chunk{};
    Handle ds = create_dataset<FileT>(path, shape, chunk);
    if (chunk[0] == 0) {  // not a compressed image in the layout (or empty): written dense
      const std::vector<T> narrow = image.to_dense();
      const std::vector<FileT> dense(narrow.begin(), narrow.end());
      if (!dense.empty() && H5Dwrite(ds.get(), detail::native_type(dtype_for<FileT>()), H5S_ALL, H5S_ALL, H5P_DEFAULT, dense.data()) < 0)
        io_fail(fmt::format("cannot write dataset {} (disk full?)", path));
      ranges[path] = detail::value_range(dense.data(), dense.size());
      return;
    }
    const auto range = write_compressed_chunks<FileT>(ds.get(), image, ChunkGrid({hsize_t(n[0]), hsize_t(n[1]), hsize_t(n[2])}, chunk));
    if (!range) io_fail(fmt::format("cannot write dataset {} (disk full?)", path));
    ranges[path] = *range;
  }

  /// Creates dataset `path` of the layout for values of T and `shape` (with its groups), chunked
  /// with shuffle + deflate when the layout compresses it (a non-empty 3-D image); `chunk`
  /// receives the chunk shape (zeros: not chunked). Throws std::logic_error for a path that is
  /// not in the layout, a wrong type or rank (a programming error), IoError when HDF5 fails.
  template <class T>
  Handle create_dataset(const std::string& path, const std::vector<std::size_t>& shape, std::array<hsize_t, 3>& chunk) {
    const DatasetSpec* spec = schema->find(path);
    if (!spec) throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(kind)));
    if (spec->dtype != dtype_for<T>())
      throw std::logic_error(fmt::format("{} must be written as {}, not {}", path, to_string(spec->dtype),
                                         to_string(dtype_for<T>())));
    if (shape.size() != spec->shape.size())
      throw std::logic_error(fmt::format("{} has rank {}, not {}", path, spec->shape.size(), shape.size()));
    std::size_t count = 1;
    for (std::size_t s : shape) count *= s;
    const std::vector<hsize_t> dims(shape.begin(), shape.end());
    Handle space(dims.empty() ? H5Screate(H5S_SCALAR)
                              : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                 H5Sclose);
    if (!create_parent_groups(file.get(), path)) io_fail("cannot create the groups of " + path);
    Handle dcpl = untimed(H5P_DATASET_CREATE);
    chunk = {0, 0, 0};
    if (spec->compress && dims.size() == 3 && count > 0) {
      const ChunkLayout layout({static_cast<std::int64_t>(dims[0]), static_cast<std::int64_t>(dims[1]),
                                static_cast<std::int64_t>(dims[2])});
      for (std::size_t a = 0; a < 3; ++a) chunk[a] = static_cast<hsize_t>(layout.chunk[a]);
      H5Pset_chunk(dcpl.get(), 3, chunk.data());
      H5Pset_shuffle(dcpl.get());
      H5Pset_deflate(dcpl.get(), kDeflateLevel);
    }
    Handle ds(H5Dcreate2(file.get(), path.c_str(), detail::native_type(spec->dtype), space.get(), H5P_DEFAULT,
                         dcpl.get(), H5P_DEFAULT),
              H5Dclose);
    if (!ds.valid()) io_fail(fmt::format("cannot create dataset {} (disk full?)", path));
    return ds;
  }
};

Writer::Writer(const std::filesystem::path& final_path, FileKind kind, const Provenance& p)
    : impl_(std::make_unique<Impl>()) {
  detail::silence_library_errors();
  impl_->final_path = final_path;
  impl_->tmp_path = temporary_path(final_path);
  impl_->kind = kind;
  impl_->schema = &schema(kind);
  // Datasets of kMinMappedBytes or more start on a page boundary, so that readers can map them
  // (detail::map_values needs their values aligned; unaligned, the 32 MB of particle carriers
  // were read into fresh memory by every texture step instead).
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (!fapl.valid() || H5Pset_alignment(fapl.get(), detail::kMinMappedBytes, detail::kMappedAlignment) < 0)
    throw IoError(fmt::format("cannot set up the HDF5 file access properties for '{}'", impl_->tmp_path.string()));
  impl_->file = Handle(H5Fcreate(impl_->tmp_path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose);
  if (!impl_->file.valid())
    throw IoError(fmt::format("cannot create '{}' (does the folder exist and is it writable?)",
                              impl_->tmp_path.string()));
  const hid_t root = impl_->file.get();
  write_scalar_attribute<std::int64_t>(root, "schema_version", impl_->schema->version);
  write_string_attribute(root, "schema", to_string(kind));
  write_string_attribute(root, "module", p.module);
  write_string_attribute(root, "module_version", p.module_version);
  write_scalar_attribute<std::int64_t>(root, "step", p.step);
  write_scalar_attribute<double>(root, "time_s", p.time_s);
  write_scalar_attribute<double>(root, "delta_t_s", p.delta_t_s);
  write_string_attribute(root, "params_sha256", p.params_sha256);
}

Writer::~Writer() {
  if (!impl_->committed) {
    impl_->file.close();
    std::error_code ec;
    std::filesystem::remove(impl_->tmp_path, ec);
  }
}


template <class T>
void Writer::write(const std::string& path, std::span<const T> data, const std::vector<std::size_t>& shape) {
  std::size_t count = 1;
  for (std::size_t s : shape) count *= s;
  if (count != data.size())
    throw std::logic_error(fmt::format("{}: {} values for a shape of {} elements", path, data.size(), count));
  std::array<hsize_t, 3> chunk{};
  Handle ds = impl_->create_dataset<T>(path, shape, chunk);
  // The file holds exactly these values (memory and file type are the same native type): their
  // range is what commit() checks.
  if (chunk[0] > 0) {
    const auto range = write_compressed_chunks(ds.get(), data.data(),
                                               ChunkGrid({hsize_t(shape[0]), hsize_t(shape[1]), hsize_t(shape[2])}, chunk));
    if (!range) impl_->io_fail(fmt::format("cannot write dataset {} (disk full?)", path));
    impl_->ranges[path] = *range;
    return;
  }
  if (count > 0 && H5Dwrite(ds.get(), detail::native_type(dtype_for<T>()), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) < 0)
    impl_->io_fail(fmt::format("cannot write dataset {} (disk full?)", path));
  impl_->ranges[path] = detail::value_range(data.data(), data.size());
}

template <class T>
void Writer::write(const std::string& path, const ChunkedImage<T>& image) {
  impl_->write_image<T>(path, image);
}

template <class FileT, class T>
void Writer::write_widened(const std::string& path, const ChunkedImage<T>& image) {
  impl_->write_image<FileT>(path, image);
}

template void Writer::write_widened<std::uint32_t>(const std::string&, const ChunkedImage<std::uint16_t>&);
template void Writer::write(const std::string&, const ChunkedImage<std::uint32_t>&);
template void Writer::write(const std::string&, const ChunkedImage<std::uint16_t>&);
template void Writer::write(const std::string&, const ChunkedImage<std::uint8_t>&);
template void Writer::write(const std::string&, const ChunkedImage<float>&);

template void Writer::write(const std::string&, std::span<const double>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const float>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const std::int64_t>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const std::int32_t>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const std::uint32_t>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const std::uint16_t>, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, std::span<const std::uint8_t>, const std::vector<std::size_t>&);

void Writer::link(const std::string& path, const std::filesystem::path& target_file) {
  if (!impl_->schema->find(path))
    throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(impl_->kind)));
  if (!create_parent_groups(impl_->file.get(), path)) impl_->io_fail("cannot create the groups of " + path);
  if (H5Lcreate_external(target_file.c_str(), path.c_str(), impl_->file.get(), path.c_str(), H5P_DEFAULT,
                         H5P_DEFAULT) < 0)
    impl_->io_fail(fmt::format("cannot create the link {} to {}", path, target_file.string()));
  impl_->linked.insert(path);
}

void Writer::write_attribute(const std::string& dataset, const std::string& name, const std::vector<double>& values) {
  Handle ds(H5Dopen2(impl_->file.get(), dataset.c_str(), H5P_DEFAULT), H5Dclose);
  if (!ds.valid()) throw std::logic_error("write_attribute: dataset " + dataset + " not written yet");
  const hsize_t n = values.size();
  Handle space(n == 1 ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &n, nullptr), H5Sclose);
  Handle attr(H5Acreate2(ds.get(), name.c_str(), H5T_NATIVE_DOUBLE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose);
  if (!attr.valid() || H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, values.data()) < 0)
    impl_->io_fail(fmt::format("cannot write attribute {} of {}", name, dataset));
}

void Writer::write_solver(const SolverSummary& s) {
  const std::string path = "/solver/" + s.name;
  Handle gcpl = untimed(H5P_GROUP_CREATE);
  const bool parents = create_parent_groups(impl_->file.get(), path);
  Handle group(parents ? H5Gcreate2(impl_->file.get(), path.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT) : -1,
               H5Gclose);
  if (!group.valid()) impl_->io_fail("cannot create group " + path);
  write_scalar_attribute<std::int64_t>(group.get(), "iterations", s.iterations);
  write_scalar_attribute<double>(group.get(), "residual", s.residual);
  write_string_attribute(group.get(), "residual_unit", s.residual_unit);
  write_string_attribute(group.get(), "status", SolverSummary::to_string(s.status));
  write_string_attribute(group.get(), "message", s.message);
}

void Writer::commit() {
  if (impl_->committed) throw std::logic_error("Writer::commit called twice");
  if (H5Fflush(impl_->file.get(), H5F_SCOPE_GLOBAL) < 0 || !impl_->file.close())
    impl_->io_fail("cannot finish writing the file (disk full?)");
  // The closed file is re-opened and validated as any input is (structure, dtypes, shapes,
  // dimension names, attributes, provenance, solver groups), except that the value checks
  // (finiteness, index ranges) use the ranges computed from the buffers as they were written:
  // the values are not read back (H5Dwrite and the close have reported success). Meanwhile
  // another thread syncs it to disk, which is mostly waiting (each took ~1.2 ms per deformation
  // step); it is renamed only when both succeeded.
  auto validate = [&] {
    try {
      detail::ValueSource values;
      values.known = &impl_->ranges;
      std::set<std::string> checked;  // every dataset but the linked ones
      for (const DatasetSpec& spec : impl_->schema->datasets)
        if (!impl_->linked.count(spec.path)) checked.insert(spec.path);
      if (!impl_->linked.empty()) values.values_of = &checked;
      detail::validate_file(impl_->tmp_path, impl_->kind, values);
    } catch (const Error& e) {
      throw Error(ExitCode::internal,
                  fmt::format("refusing to commit {}: the output does not match its schema: {}",
                              impl_->final_path.string(), e.what()));
    }
  };
  parallel_for(2, default_threads(), [&](std::int64_t item) {
    if (item == 0) validate();
    else fsync_file(impl_->tmp_path);
  });
  // Renamed without syncing the folder (0.3–0.5 ms a file here): the rename is atomic, and a
  // crash that undoes it leaves the output missing, which the supervisor's manifest (synced,
  // with the output's SHA-256) notices on `filogen resume`, which runs the module again.
  rename_file(impl_->tmp_path, impl_->final_path);
  impl_->committed = true;
}

namespace {
/// Calls f(values, count) with the mapped values in their type.
template <class F>
auto with_values_of(const detail::Mapped& m, F&& f) {
  switch (m.dtype) {
    case Dtype::float64: return f(static_cast<const double*>(m.data), m.count);
    case Dtype::float32: return f(static_cast<const float*>(m.data), m.count);
    case Dtype::int64: return f(static_cast<const std::int64_t*>(m.data), m.count);
    case Dtype::int32: return f(static_cast<const std::int32_t*>(m.data), m.count);
    case Dtype::uint32: return f(static_cast<const std::uint32_t*>(m.data), m.count);
    case Dtype::uint16: return f(static_cast<const std::uint16_t*>(m.data), m.count);
    case Dtype::uint8: return f(static_cast<const std::uint8_t*>(m.data), m.count);
    default: throw std::logic_error("with_values_of: not a numeric dtype");
  }
}
}  // namespace

// ---------------------------------------------------------------------------------------------
struct Reader::Impl {
  std::filesystem::path path;
  FileKind kind;
  FileSummary summary;
  Provenance provenance;
  Handle file;
  /// Uncompressed datasets read whole during validation, handed out (moved) by the first read<T>().
  std::map<std::string, detail::Buffer> retained;
  /// The datasets the caller said it reads (empty: all); read<T>() refuses the others, whose
  /// values were not checked.
  std::set<std::string> used;
  /// The compressed ones among them (the images): validation checks their structure only, and
  /// read<T>() / read_as_float() check their values as they decode them, so an image is decoded
  /// once, straight into the type the caller wants.
  std::set<std::string> checked_on_read;

  /// The layout's entry for `path` (std::logic_error when there is none: a programming error).
  const DatasetSpec& spec(const std::string& path) const {
    const DatasetSpec* s = schema(kind).find(path);
    if (!s) throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(kind)));
    return *s;
  }
  /// The same, which must be of type T (std::logic_error otherwise).
  template <class T>
  const DatasetSpec& typed_spec(const std::string& path) const {
    const DatasetSpec& s = spec(path);
    if (s.dtype != dtype_for<T>())
      throw std::logic_error(fmt::format("{} is {}, not {}", path, to_string(s.dtype), to_string(dtype_for<T>())));
    return s;
  }
  /// The shape validation found for dataset `path`.
  std::vector<std::size_t> validated_shape(const std::string& path) const {
    for (const DatasetSummary& d : summary.datasets)
      if (d.path == path) return {d.shape.begin(), d.shape.end()};
    return {};
  }

  /// read<T>() and read_as_float() after their type checks: the `used` check, then the copy
  /// validation kept (handed over by from_kept), else the dataset decoded by decode(ds, out) into
  /// a fresh array whose pages are first touched on all threads, and its values checked.
  template <class Out, class FromKept, class Decode>
  Array<Out> read_dataset(const DatasetSpec& spec, FromKept&& from_kept, Decode&& decode) {
    const std::string& dataset = spec.path;
    if (!used.empty() && !used.count(dataset))
      throw std::logic_error(fmt::format("{} was opened for {} only: its values were not checked", path.string(),
                                         join({used.begin(), used.end()}, ", ")));
    Array<Out> out;
    if (const auto kept = retained.find(dataset); kept != retained.end()) {
      out.data = from_kept(kept->second);
      retained.erase(kept);
      out.shape = validated_shape(dataset);
      return out;
    }
    if (!detail::exists(file.get(), dataset))
      throw InputError(fmt::format("{}: dataset {} is missing", path.string(), dataset));
    Handle ds(H5Dopen2(file.get(), dataset.c_str(), H5P_DEFAULT), H5Dclose);
    for (hsize_t d : detail::dims_of(ds.get())) out.shape.push_back(static_cast<std::size_t>(d));
    std::size_t count = 1;
    for (std::size_t n : out.shape) count *= n;
    out.data.reserve(count);
    touch_pages_in_parallel(out.data.data(), count * sizeof(Out));  // e.g. a fresh 35 MB for a phantom
    out.data.resize(count);
    if (count > 0 && !decode(ds.get(), out.data.data()))
      throw InputError(fmt::format("{}: dataset {} cannot be read: the file is truncated or corrupt", path.string(), dataset));
    // The check validation would have made of an image's values: finiteness, which only a
    // floating-point file type can lack (a phantom's counts read as floats need no scan).
    const bool floating = spec.dtype == Dtype::float32 || spec.dtype == Dtype::float64;
    if (count > 0 && floating && checked_on_read.count(dataset) && !detail::value_range(out.data.data(), count).finite)
      throw InputError(fmt::format("{}: dataset {} holds NaN or infinite values", path.string(), dataset));
    return out;
  }
};

Reader::Reader(const std::filesystem::path& file, FileKind kind) : Reader(file, kind, std::vector<std::string>{}) {}

Reader::Reader(const std::filesystem::path& file, FileKind kind, const std::vector<std::string>& used)
    : Reader(file, kind, used, {}) {}

Reader::Reader(const std::filesystem::path& file, FileKind kind, const std::vector<std::string>& used,
               const std::vector<std::string>& checked_by_caller)
    : impl_(std::make_unique<Impl>()) {
  detail::silence_library_errors();
  impl_->path = file;
  impl_->kind = kind;
  for (const std::string& path : used)
    if (!schema(kind).find(path))
      throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(kind)));
  impl_->used.insert(used.begin(), used.end());
  std::set<std::string> checked_now;  // values read, checked and kept by validation
  for (const std::string& path : used) {
    const DatasetSpec& spec = *schema(kind).find(path);
    (spec.compress && spec.index_into.empty() ? impl_->checked_on_read : checked_now).insert(path);
  }
  detail::ValueSource values;
  values.retain = &impl_->retained;
  if (!used.empty()) values.values_of = &checked_now;
  for (const std::string& path : checked_by_caller)
    if (!impl_->used.count(path)) throw std::logic_error(fmt::format("{} is checked by the caller but not used", path));
  const std::set<std::string> unscanned(checked_by_caller.begin(), checked_by_caller.end());
  values.checked_by_caller = &unscanned;
  values.keep_open = &impl_->file;
  impl_->summary = detail::validate_file(file, kind, values);
  const hid_t root = impl_->file.get();
  Provenance& p = impl_->provenance;
  p.module = detail::string_attribute(root, "module").value_or("");
  p.module_version = detail::string_attribute(root, "module_version").value_or("");
  p.step = detail::int_attribute(root, "step").value_or(0);
  p.time_s = detail::double_attribute(root, "time_s").value_or(std::vector<double>{0}).at(0);
  p.delta_t_s = detail::double_attribute(root, "delta_t_s").value_or(std::vector<double>{0}).at(0);
  p.params_sha256 = detail::string_attribute(root, "params_sha256").value_or("");
}

Reader::~Reader() = default;
Reader::Reader(Reader&&) noexcept = default;

const FileSummary& Reader::summary() const { return impl_->summary; }
const Provenance& Reader::provenance() const { return impl_->provenance; }

bool Reader::has(const std::string& path) const { return detail::exists(impl_->file.get(), path); }

const std::filesystem::path& Reader::path() const { return impl_->path; }

std::optional<std::filesystem::path> Reader::link_target(const std::string& path) const {
  const auto target = detail::external_link_target(impl_->file.get(), path);
  if (!target) return std::nullopt;
  const std::filesystem::path file(target->first);
  return file.is_absolute() ? file : impl_->path.parent_path() / file;
}

template <class T>
Array<T> Reader::read(const std::string& path) const {
  return impl_->read_dataset<T>(
      impl_->typed_spec<T>(path),
      [](detail::Buffer& kept) {
        if (const auto* mapped = std::get_if<detail::Mapped>(&kept)) {
          const T* values = static_cast<const T*>(mapped->data);
          return std::vector<T>(values, values + mapped->count);
        }
        return std::move(std::get<std::vector<T>>(kept));
      },
      [](hid_t ds, T* out) { return detail::read_all(ds, out); });
}

template <class T>
View<T> Reader::view(const std::string& path) const {
  impl_->typed_spec<T>(path);
  View<T> v;
  if (const auto kept = impl_->retained.find(path); kept != impl_->retained.end()) {
    if (auto* mapped = std::get_if<detail::Mapped>(&kept->second)) {
      v.values = std::span<const T>(static_cast<const T*>(mapped->data), mapped->count);
      v.storage = std::move(mapped->mapping);
      impl_->retained.erase(kept);
      v.shape = impl_->validated_shape(path);
      return v;
    }
  }
  auto owned = std::make_shared<Array<T>>(read<T>(path));
  v.shape = owned->shape;
  v.values = std::span<const T>(owned->data);
  v.storage = std::move(owned);
  return v;
}

Array<float> Reader::read_as_float(const std::string& path) const {
  const DatasetSpec& spec = impl_->spec(path);
  if (spec.dtype == Dtype::string) throw std::logic_error(fmt::format("{} is a string dataset", path));
  return impl_->read_dataset<float>(
      spec,
      [](detail::Buffer& kept) {
        return std::visit(
            [](const auto& values) {
              if constexpr (std::is_same_v<std::decay_t<decltype(values)>, detail::Mapped>) {
                return with_values_of(values, [](const auto* v, std::size_t n) { return std::vector<float>(v, v + n); });
              } else {
                return std::vector<float>(values.begin(), values.end());
              }
            },
            kept);
      },
      [dtype = spec.dtype](hid_t ds, float* out) { return detail::read_all_as_float(ds, dtype, out); });
}

#define FILOGEN_READER_TYPE(T)                             \
  template Array<T> Reader::read(const std::string&) const; \
  template View<T> Reader::view(const std::string&) const;
FILOGEN_READER_TYPE(double)
FILOGEN_READER_TYPE(float)
FILOGEN_READER_TYPE(std::int64_t)
FILOGEN_READER_TYPE(std::int32_t)
FILOGEN_READER_TYPE(std::uint32_t)
FILOGEN_READER_TYPE(std::uint16_t)
FILOGEN_READER_TYPE(std::uint8_t)
#undef FILOGEN_READER_TYPE

std::vector<double> Reader::attribute(const std::string& dataset, const std::string& name) const {
  Handle ds(H5Oopen(impl_->file.get(), dataset.c_str(), H5P_DEFAULT), H5Oclose);
  auto v = ds.valid() ? detail::double_attribute(ds.get(), name.c_str()) : std::nullopt;
  if (!v) throw InputError(fmt::format("{}: attribute {} of {} is missing", impl_->path.string(), name, dataset));
  return *v;
}

}  // namespace filogen::h5
