// SPDX-License-Identifier: GPL-3.0-or-later
// Internal: RAII handles and small helpers over the HDF5 C API, shared by h5.cpp and schema.cpp.
#pragma once
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <array>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <optional>
#include <utility>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "common/chunked_image.h"
#include "common/schema.h"

namespace filogen::h5::detail {

/// Owns one HDF5 identifier and closes it with the matching H5?close.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle() = default;
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  ~Handle() { reset(); }
  Handle(Handle&& o) noexcept : id_(o.id_), closer_(o.closer_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      closer_ = o.closer_;
      o.id_ = -1;
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  /// Closes now and reports whether closing succeeded (for files: whether data reached the OS).
  bool close() {
    if (id_ < 0) return true;
    const herr_t rc = closer_(id_);
    id_ = -1;
    return rc >= 0;
  }

 private:
  void reset() {
    if (id_ >= 0) closer_(id_);
    id_ = -1;
  }
  hid_t id_ = -1;
  Closer closer_ = nullptr;
};

/// Files up to this size (metadata-dominated: geometry.h5, deformation.h5) are read whole into
/// memory when opened for reading, by one read instead of one per metadata block (~190 reads for
/// the two inputs of a deformation step: 2.3 → 1.7 ms to open and validate them).
inline constexpr std::uintmax_t kWholeFileReadBytes = std::uintmax_t{1} << 20;
/// Opens `file` read-only (an invalid handle on failure).
Handle open_read_only(const std::filesystem::path& file);
/// Turns off HDF5's own error printing: failures are reported by our exceptions.
void silence_library_errors();
/// The native memory type of a dtype (strings: variable-length UTF-8).
hid_t native_type(Dtype d);
/// The dtype of a stored type, if it is one filogen uses.
std::optional<Dtype> dtype_of(hid_t type);
/// Whether every group along `path` and the object itself exist.
bool exists(hid_t file, const std::string& path);
/// The target (file name as stored, object path) of `path` when it is an HDF5 external link.
std::optional<std::pair<std::string, std::string>> external_link_target(hid_t file, const std::string& path);
std::vector<hsize_t> dims_of(hid_t dataset);

std::optional<std::string> string_attribute(hid_t object, const char* name);
std::optional<std::int64_t> int_attribute(hid_t object, const char* name);
/// Numeric attribute as doubles (scalar → one element).
std::optional<std::vector<double>> double_attribute(hid_t object, const char* name);
/// The stored attribute's dtype and number of elements, if present.
std::optional<std::pair<Dtype, std::size_t>> attribute_info(hid_t object, const char* name);

/// Reads a numeric dataset in slabs along its first dimension, converted to double, calling
/// `visit(values, count)` per slab; keeps memory bounded for large images. Returns false on a
/// read error (a corrupt file).
bool for_each_block(hid_t dataset, const std::function<void(const double*, std::size_t)>& visit);

/// What the value checks of validation need to know about a numeric dataset.
struct ValueRange {
  std::optional<double> min, max;  ///< over all values; empty for an empty dataset
  bool finite = true;              ///< false if any value is NaN or ±inf (floats only)
};

/// The range of `n` values in their native type: one tight pass, no conversion per element.
/// (When a value is not finite the dataset is refused, so min/max then need not exclude it.)
template <class T>
ValueRange value_range(const T* v, std::size_t n) {
  ValueRange r;
  if (n == 0) return r;
  T lo = v[0], hi = v[0];
  if constexpr (std::is_floating_point_v<T>) {
    bool bad = false;
    for (std::size_t i = 0; i < n; ++i) {
      const T x = v[i];
      bad |= !(std::abs(x) <= std::numeric_limits<T>::max());  // NaN or ±inf
      lo = x < lo ? x : lo;
      hi = x > hi ? x : hi;
    }
    r.finite = !bad;
  } else {
    // Selects, not std::min / std::max: GCC sees the references those return as control flow and
    // left this loop scalar (it was most of the label image's write).
    for (std::size_t i = 0; i < n; ++i) {
      const T x = v[i];
      lo = x < lo ? x : lo;
      hi = x > hi ? x : hi;
    }
  }
  r.min = static_cast<double>(lo);
  r.max = static_cast<double>(hi);
  return r;
}
/// Merges the range of one block of values into the range of the whole dataset.
void merge(ValueRange& into, const ValueRange& block);

/// The chunk of the compressed images (the compress = true datasets, [z][y][x]) that Writer
/// writes, clamped to the dataset's extent (common/chunked_image.h: ChunkLayout).
constexpr std::array<hsize_t, 3> kImageChunk = {hsize_t(kImageChunkZyx[0]), hsize_t(kImageChunkZyx[1]),
                                                hsize_t(kImageChunkZyx[2])};

/// HDF5's shuffle filter on `elements` values of `size` bytes: byte b of value i goes to
/// b · elements + i; unshuffle() undoes it.
void shuffle(const unsigned char* values, std::size_t elements, std::size_t size, unsigned char* out);
void unshuffle(const unsigned char* shuffled, std::size_t elements, std::size_t size, unsigned char* out);
/// Deflates one shuffled chunk into `out` as one zlib stream (deflate_rle_dynamic; h5.cpp has the
/// figures of the choice). (Declared here for filogen-bench-images.)
void deflate_chunk(const std::vector<unsigned char>& shuffled, std::vector<unsigned char>& out);

/// Reads the whole of a chunked 3-D dataset whose filters are exactly shuffle then deflate (the
/// images Writer writes, and the same pipeline written by HDF5's own filters, h5py or a user's
/// module) into `out` (row-major, the dataset's shape) by decoding its chunks itself: raw chunks
/// are read in order with H5Dread_chunk, then inflated (libdeflate, 3-4x faster than zlib's
/// inflate on our images) and unshuffled on default_threads() threads; unallocated chunks read
/// as 0. Returns std::nullopt when the dataset is of another form (layout, rank, filters, a
/// non-zero fill value, a non-native element type): the caller then reads it with H5Dread.
/// Returns false on a chunk that cannot be read or decoded (a corrupt file).
/// `Out` may differ from the file's type T: the values are converted as they are placed (no
/// copy in the file's type is made).
template <class T, class Out>
std::optional<bool> read_shuffled_deflate_chunks(hid_t ds, Out* out);
/// The range of the values of such a dataset, its chunks decoded (in parallel) and dropped one by
/// one, so memory stays bounded; nullopt and false as read_shuffled_deflate_chunks.
template <class T>
std::optional<bool> range_of_shuffled_deflate_chunks(hid_t ds, ValueRange& range);
/// Reads the whole of dataset `ds` into `out` (its native type T, row-major): images by
/// read_shuffled_deflate_chunks, any other dataset by H5Dread. False on a read error.
template <class T>
bool read_all(hid_t ds, T* out);
/// read_all() converted to float (file type `dtype`): images by the chunk decoder, which
/// converts as it places the values, anything else by HDF5's own conversion.
bool read_all_as_float(hid_t ds, Dtype dtype, float* out);

/// The values of a dataset mapped read-only from its file (map_values): `count` values of the
/// dataset's native type at `data`, valid while `mapping` lives.
struct Mapped {
  std::shared_ptr<const void> mapping;
  const void* data = nullptr;
  std::size_t count = 0;
  Dtype dtype = Dtype::float64;
};
/// Maps dataset `ds`'s values (native type T) from its file when that is possible and pays: at
/// least kMinMappedBytes, stored contiguous (no chunks, no filters, no external storage),
/// allocated, in the machine's byte order and type, aligned, in a file without a user block.
/// Pages of a file that is in the page cache are then shared, not copied: no fresh memory is
/// zeroed and no copy is made (32 MB of particle carriers per texture step). nullopt otherwise
/// (the caller reads the values). The file must not shrink while mapped: filogen's files are
/// written to a temporary name and renamed into place, never rewritten.
inline constexpr std::size_t kMinMappedBytes = std::size_t{1} << 22;
/// Where Writer places datasets of kMinMappedBytes or more in its files: on 4 KiB (page) boundaries.
inline constexpr std::size_t kMappedAlignment = 4096;
template <class T>
std::optional<Mapped> map_values(hid_t ds);

/// A whole numeric dataset in its native type, read or mapped.
using Buffer = std::variant<std::vector<double>, std::vector<float>, std::vector<std::int64_t>,
                            std::vector<std::int32_t>, std::vector<std::uint32_t>, std::vector<std::uint16_t>,
                            std::vector<std::uint8_t>, Mapped>;

/// How validate_file() obtains the values it checks (index ranges, finiteness, min/max).
struct ValueSource {
  /// Ranges already known, by dataset path: the writer computed them from its own buffers before
  /// writing, so commit() checks them without reading the values back. Datasets not listed are read.
  const std::map<std::string, ValueRange>* known = nullptr;
  /// When set, every uncompressed numeric dataset is read whole (in its native type) and kept here
  /// by path, so h5::Reader hands it out without reading it a second time. Compressed datasets
  /// (the images) are scanned slab by slab and not kept: memory stays bounded.
  std::map<std::string, Buffer>* retain = nullptr;
  /// When set, only the datasets listed have their values read and checked, and with `retain`
  /// they are kept whole, compressed ones too (the caller reads them next); the others get every
  /// structural check (dtype, shape, dimensions, attributes) but their values are not read.
  const std::set<std::string>* values_of = nullptr;
  /// With `retain`: datasets among those whose values are kept that the caller checks itself as it
  /// reads them (a stricter check than the schema's, e.g. the texture module's particle carriers
  /// against the mesh): kept without scanning them here. Index datasets are always scanned.
  const std::set<std::string>* checked_by_caller = nullptr;
  /// When set, receives the file validation opened, so the caller reads it without opening it again.
  Handle* keep_open = nullptr;
};
/// validate_file() with the values taken from `values` (same checks, same messages).
FileSummary validate_file(const std::filesystem::path& file, std::optional<FileKind> kind, const ValueSource& values);

}  // namespace filogen::h5::detail
