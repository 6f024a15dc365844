// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/h5.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstring>
#include <map>
#include <set>
#include <mutex>
#include <stdexcept>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/h5_detail.h"
#include "common/text.h"

namespace filogen::h5 {
namespace detail {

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

  [[noreturn]] void io_fail(const std::string& what) const {
    throw IoError(fmt::format("{}: {}", tmp_path.string(), what));
  }
};

Writer::Writer(const std::filesystem::path& final_path, FileKind kind, const Provenance& p)
    : impl_(std::make_unique<Impl>()) {
  detail::silence_library_errors();
  impl_->final_path = final_path;
  impl_->tmp_path = temporary_path(final_path);
  impl_->kind = kind;
  impl_->schema = &schema(kind);
  impl_->file = Handle(H5Fcreate(impl_->tmp_path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose);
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
void Writer::write(const std::string& path, const std::vector<T>& data, const std::vector<std::size_t>& shape) {
  const DatasetSpec* spec = impl_->schema->find(path);
  if (!spec) throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(impl_->kind)));
  if (spec->dtype != dtype_for<T>())
    throw std::logic_error(fmt::format("{} must be written as {}, not {}", path, to_string(spec->dtype),
                                       to_string(dtype_for<T>())));
  if (shape.size() != spec->shape.size())
    throw std::logic_error(fmt::format("{} has rank {}, not {}", path, spec->shape.size(), shape.size()));
  std::size_t count = 1;
  for (std::size_t s : shape) count *= s;
  if (count != data.size())
    throw std::logic_error(fmt::format("{}: {} values for a shape of {} elements", path, data.size(), count));

  std::vector<hsize_t> dims(shape.begin(), shape.end());
  Handle space(dims.empty() ? H5Screate(H5S_SCALAR)
                            : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
               H5Sclose);
  if (!create_parent_groups(impl_->file.get(), path)) impl_->io_fail("cannot create the groups of " + path);
  Handle dcpl = untimed(H5P_DATASET_CREATE);
  const bool nonempty = count > 0;
  if (spec->compress && dims.size() == 3 && nonempty) {
    // One chunk per z-slice; shuffle + deflate level 1. The images are mostly background and
    // compress 60-140:1 already at level 1. Measured on a 9.4 M-voxel texture.h5 (phantom uint32,
    // labels uint16): level 1 writes the phantom in ~0.1 s (0.60 MB), level 6 in ~0.25 s (0.43 MB)
    // and reads back 2-3x slower; next to the 51 MB of uncompressed particles the saving is
    // nothing. Without shuffle the times were within the noise and the phantom 50% larger.
    const hsize_t chunk[3] = {1, dims[1], dims[2]};
    H5Pset_chunk(dcpl.get(), 3, chunk);
    H5Pset_shuffle(dcpl.get());
    H5Pset_deflate(dcpl.get(), 1);
  }
  const hid_t type = detail::native_type(spec->dtype);
  Handle ds(H5Dcreate2(impl_->file.get(), path.c_str(), type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
            H5Dclose);
  if (!ds.valid()) impl_->io_fail(fmt::format("cannot create dataset {} (disk full?)", path));
  if (nonempty && H5Dwrite(ds.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) < 0)
    impl_->io_fail(fmt::format("cannot write dataset {} (disk full?)", path));
  // The file holds exactly these values (memory and file type are the same native type).
  impl_->ranges[path] = detail::value_range(data.data(), data.size());
}

template void Writer::write(const std::string&, const std::vector<double>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<float>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<std::int64_t>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<std::int32_t>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<std::uint32_t>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<std::uint16_t>&, const std::vector<std::size_t>&);
template void Writer::write(const std::string&, const std::vector<std::uint8_t>&, const std::vector<std::size_t>&);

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
  // the values are not read back (H5Dwrite and the close have reported success).
  try {
    detail::ValueSource values;
    values.known = &impl_->ranges;
    detail::validate_file(impl_->tmp_path, impl_->kind, values);
  } catch (const Error& e) {
    throw Error(ExitCode::internal,
                fmt::format("refusing to commit {}: the output does not match its schema: {}",
                            impl_->final_path.string(), e.what()));
  }
  fsync_file(impl_->tmp_path);
  commit_file(impl_->tmp_path, impl_->final_path);
  impl_->committed = true;
}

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
};

Reader::Reader(const std::filesystem::path& file, FileKind kind) : Reader(file, kind, std::vector<std::string>{}) {}

Reader::Reader(const std::filesystem::path& file, FileKind kind, const std::vector<std::string>& used)
    : impl_(std::make_unique<Impl>()) {
  detail::silence_library_errors();
  impl_->path = file;
  impl_->kind = kind;
  for (const std::string& path : used)
    if (!schema(kind).find(path))
      throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(kind)));
  impl_->used.insert(used.begin(), used.end());
  detail::ValueSource values;
  values.retain = &impl_->retained;
  if (!used.empty()) values.values_of = &impl_->used;
  impl_->summary = detail::validate_file(file, kind, values);
  impl_->file = Handle(H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!impl_->file.valid()) throw InputError(fmt::format("{}: cannot open the HDF5 file", file.string()));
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

template <class T>
Array<T> Reader::read(const std::string& path) const {
  const DatasetSpec* spec = schema(impl_->kind).find(path);
  if (!spec) throw std::logic_error(fmt::format("{} is not a dataset of the {} layout", path, to_string(impl_->kind)));
  if (spec->dtype != dtype_for<T>())
    throw std::logic_error(fmt::format("{} is {}, not {}", path, to_string(spec->dtype), to_string(dtype_for<T>())));
  if (!impl_->used.empty() && !impl_->used.count(path))
    throw std::logic_error(fmt::format("{} was opened for {} only: its values were not checked", impl_->path.string(),
                                       join({impl_->used.begin(), impl_->used.end()}, ", ")));
  if (const auto kept = impl_->retained.find(path); kept != impl_->retained.end()) {
    Array<T> out;
    out.data = std::move(std::get<std::vector<T>>(kept->second));
    impl_->retained.erase(kept);
    for (const DatasetSummary& d : impl_->summary.datasets)
      if (d.path == path) out.shape.assign(d.shape.begin(), d.shape.end());
    return out;
  }
  if (!has(path)) throw InputError(fmt::format("{}: dataset {} is missing", impl_->path.string(), path));
  Handle ds(H5Dopen2(impl_->file.get(), path.c_str(), H5P_DEFAULT), H5Dclose);
  Array<T> out;
  for (hsize_t d : detail::dims_of(ds.get())) out.shape.push_back(static_cast<std::size_t>(d));
  std::size_t count = 1;
  for (std::size_t s : out.shape) count *= s;
  out.data.resize(count);
  if (count > 0 &&
      H5Dread(ds.get(), detail::native_type(spec->dtype), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data.data()) < 0)
    throw InputError(fmt::format("{}: dataset {} cannot be read (corrupt file?)", impl_->path.string(), path));
  return out;
}

template Array<double> Reader::read(const std::string&) const;
template Array<float> Reader::read(const std::string&) const;
template Array<std::int64_t> Reader::read(const std::string&) const;
template Array<std::int32_t> Reader::read(const std::string&) const;
template Array<std::uint32_t> Reader::read(const std::string&) const;
template Array<std::uint16_t> Reader::read(const std::string&) const;
template Array<std::uint8_t> Reader::read(const std::string&) const;


std::vector<double> Reader::attribute(const std::string& dataset, const std::string& name) const {
  Handle ds(H5Oopen(impl_->file.get(), dataset.c_str(), H5P_DEFAULT), H5Oclose);
  auto v = ds.valid() ? detail::double_attribute(ds.get(), name.c_str()) : std::nullopt;
  if (!v) throw InputError(fmt::format("{}: attribute {} of {} is missing", impl_->path.string(), name, dataset));
  return *v;
}

}  // namespace filogen::h5
