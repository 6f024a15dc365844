// SPDX-License-Identifier: GPL-3.0-or-later
// The one reader/writer layer for filogen's HDF5 files. Every module reads and writes through
// it, so every file is checked against its layout in schemas/*.toml:
//   - h5::Writer writes "<file>.tmp", validates it against the schema on commit(), fsyncs it and
//     renames it into place; a writer destroyed without commit() removes its temporary file.
//     The value checks (finite floats, index ranges) run on the caller's buffers as they are
//     written; commit() re-opens the file for every other check without reading the values back.
//   - h5::Reader opens a file and validates it, values included, before handing out any data; the
//     uncompressed datasets it read to check them are kept and handed out by read<T>() once.
#pragma once
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/chunked_image.h"
#include "common/schema.h"
#include "common/solver_summary.h"

namespace filogen::h5 {

/// Root attributes every file carries (DESIGN.md, "Provenance").
struct Provenance {
  std::string module;          ///< e.g. "filogen-geometry"
  std::string module_version;  ///< e.g. "0.1.0"
  std::int64_t step = 0;       ///< global step (frame index)
  double time_s = 0.0;         ///< step · delta_t_s
  double delta_t_s = 0.0;      ///< ΔT
  std::string params_sha256;   ///< hash of the resolved parameter file
};

/// A dense row-major array with its shape (the HDF5 dataspace).
template <class T>
struct Array {
  std::vector<std::size_t> shape;
  std::vector<T> data;

  std::size_t size() const { return data.size(); }
  /// Extent of dimension `i`.
  std::size_t dim(std::size_t i) const { return shape.at(i); }
};

/// A read-only view of a dataset's values with what holds them alive: the file's own pages,
/// mapped, for a large uncompressed dataset (h5::detail::map_values), or a buffer read from the
/// file. Copies share the values.
template <class T>
struct View {
  std::vector<std::size_t> shape;
  std::span<const T> values;
  std::shared_ptr<const void> storage;

  std::size_t size() const { return values.size(); }
};

class Writer {
 public:
  /// Starts "<final_path>.tmp" for a file of `kind` with the given provenance.
  Writer(const std::filesystem::path& final_path, FileKind kind, const Provenance& provenance);
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  /// Writes one dataset of the layout. `shape` must have the rank of the schema entry and
  /// `data` its element type; intermediate groups are created. Throws std::logic_error for a
  /// path that is not in the layout or a wrong type (a programming error).
  template <class T>
  void write(const std::string& path, std::span<const T> data, const std::vector<std::size_t>& shape);
  template <class T>
  void write(const std::string& path, const std::vector<T>& data, const std::vector<std::size_t>& shape) {
    write(path, std::span<const T>(data), shape);
  }
  /// Writes a 3-D image dataset ([z][y][x]) from its stored chunks (common/chunked_image.h): they
  /// are compressed in place and its absent chunks are left unallocated, read as 0. The file is
  /// the one write(path, image.to_dense(), shape) would give. Same checks as above.
  template <class T>
  void write(const std::string& path, const ChunkedImage<T>& image);
  /// The same for an image held in a narrower unsigned type than the dataset's `FileT` (e.g.
  /// 16-bit counts written as the layout's uint32): each chunk is widened as it is compressed.
  template <class FileT, class T>
  void write_widened(const std::string& path, const ChunkedImage<T>& image);
  template <class T>
  void write(const std::string& path, const Array<T>& a) {
    write(path, a.data, a.shape);
  }
  /// Makes `path` an HDF5 external link to the dataset of the same path in `target_file`
  /// (relative to this file's folder, or absolute), for data that another file of the run already
  /// holds unchanged (texture.h5's body particle carriers). HDF5 and h5py follow it on reading;
  /// the validation of this file checks the target's structure, and a reader its values too.
  void link(const std::string& path, const std::filesystem::path& target_file);
  /// A float64 vector attribute on a dataset already written (e.g. voxel_size_um).
  void write_attribute(const std::string& dataset, const std::string& name, const std::vector<double>& values);
  /// A solver summary as the group /solver/<name>.
  void write_solver(const SolverSummary& summary);
  /// Closes the file, validates it against the schema (the values by the ranges write() computed
  /// from the buffers, everything else on the re-opened file), fsyncs and renames it into place.
  /// Throws IoError (disk) or Error(ExitCode::internal) (the module wrote something that does not
  /// match its schema: a bug); either way the final path is left untouched.
  void commit();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class Reader {
 public:
  /// Opens and validates `file` as a file of `kind`, reading every value once. Uncompressed
  /// datasets (particles, meshes, trees) are kept in memory until read<T>() hands them out, so
  /// they are not read twice; compressed images are scanned slab by slab and read again on
  /// demand (memory stays bounded). Throws InputError.
  Reader(const std::filesystem::path& file, FileKind kind);
  /// Opens `file` for a caller that reads only the datasets `used`: every dataset gets the
  /// structural checks, but only those in `used` have their values checked, so nothing is read
  /// that the caller does not need — e.g. the microscope reads /phantom, not the particles of a
  /// texture.h5. Uncompressed ones are read, checked and kept now; compressed ones (the images)
  /// are checked by read<T>() / read_as_float() as they are decoded (the same checks and
  /// messages), so an image is decoded once. read<T>() of a dataset not in `used` is a
  /// programming error (std::logic_error): its values were not checked. Throws InputError.
  Reader(const std::filesystem::path& file, FileKind kind, const std::vector<std::string>& used);
  /// As above, but the datasets `checked_by_caller` (among `used`, uncompressed, not index
  /// datasets) are kept without their values being scanned: the caller checks every value itself
  /// as it reads them, with a stricter rule than the schema's finiteness (the texture module's
  /// particle carriers against the mesh, texture_module/body.h valid_carrier), so a 26 MB scan is
  /// not made twice.
  Reader(const std::filesystem::path& file, FileKind kind, const std::vector<std::string>& used,
         const std::vector<std::string>& checked_by_caller);
  ~Reader();
  Reader(Reader&&) noexcept;

  const FileSummary& summary() const;
  /// Provenance read from the root attributes.
  const Provenance& provenance() const;
  /// Whether an optional dataset is present.
  bool has(const std::string& path) const;
  /// The file this reader opened.
  const std::filesystem::path& path() const;
  /// When dataset `path` is an external link (Writer::link): the file it points to, resolved
  /// against this file's folder as HDF5 resolves it.
  std::optional<std::filesystem::path> link_target(const std::string& path) const;
  /// Reads a dataset; T must match its schema dtype. The first read of an uncompressed dataset
  /// moves out the copy validation kept (no I/O); a later read of the same path reads the file.
  template <class T>
  Array<T> read(const std::string& path) const;
  /// The values of a dataset as read<T>() gives them, without a copy where validation mapped
  /// them from the file (a large uncompressed dataset: no fresh memory, no copy); else read<T>()'s
  /// array, held by the view. Same checks and errors; the first view or read hands the kept
  /// values out, as read<T>() does.
  template <class T>
  View<T> view(const std::string& path) const;
  /// Reads a numeric dataset converted to float as it is decoded, e.g. the uint32 counts of
  /// /phantom for the microscope: no copy in the file's type is made. Integers above 2^24 round
  /// to the nearest float. Checks and errors as read<T>().
  Array<float> read_as_float(const std::string& path) const;
  /// A float64 vector attribute of a dataset.
  std::vector<double> attribute(const std::string& dataset, const std::string& name) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace filogen::h5
