// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/schema.h"

#include <fmt/format.h>

#include <cmath>
#include <fstream>
#include <mutex>
#include <toml++/toml.h>

#include "common/error.h"
#include "common/huge_pages.h"
#include "common/parallel.h"
#include "common/h5_detail.h"
#include "common/text.h"

namespace filogen {
namespace schema_text {
extern const std::string_view provenance, geometry, deformation, texture, image;
}

namespace {
using h5::detail::Handle;

const std::vector<std::string> kind_names = {"geometry", "deformation", "texture", "image"};

Dtype parse_dtype(const std::string& s, const std::string& where) {
  static const std::pair<const char*, Dtype> table[] = {
      {"float64", Dtype::float64}, {"float32", Dtype::float32}, {"int64", Dtype::int64}, {"int32", Dtype::int32},
      {"uint32", Dtype::uint32},   {"uint16", Dtype::uint16},   {"uint8", Dtype::uint8}, {"string", Dtype::string}};
  for (const auto& [name, d] : table)
    if (s == name) return d;
  throw std::logic_error("schema " + where + ": unknown dtype " + s);
}

std::vector<AttributeSpec> parse_attributes(const toml::array* arr, const std::string& where) {
  std::vector<AttributeSpec> out;
  if (!arr) return out;
  for (const auto& node : *arr) {
    const toml::table& t = *node.as_table();
    AttributeSpec a;
    a.name = t["name"].value_or(std::string());
    a.dtype = parse_dtype(t["dtype"].value_or(std::string("float64")), where + "/" + a.name);
    if (const toml::array* shape = t["shape"].as_array())
      for (const auto& d : *shape) a.shape.push_back(d.value_or<std::int64_t>(0));
    a.unit = t["unit"].value_or(std::string());
    a.meaning = t["meaning"].value_or(std::string());
    out.push_back(std::move(a));
  }
  return out;
}

FileSchema parse_schema(FileKind kind, std::string_view text) {
  const std::string name = to_string(kind);
  toml::table root = toml::parse(text, std::string("schemas/") + name + ".toml");
  FileSchema s;
  s.kind = kind;
  s.file_name = root["file"].value_or(std::string());
  s.version = root["version"].value_or<std::int64_t>(0);
  s.description = root["description"].value_or(std::string());
  if (root["schema"].value_or(std::string()) != name) throw std::logic_error("schemas/" + name + ".toml: wrong schema name");
  for (const auto& node : *root["dataset"].as_array()) {
    const toml::table& t = *node.as_table();
    DatasetSpec d;
    d.path = t["path"].value_or(std::string());
    d.dtype = parse_dtype(t["dtype"].value_or(std::string()), d.path);
    for (const auto& dim : *t["shape"].as_array()) {
      if (dim.is_integer()) d.shape.emplace_back(dim.value<std::int64_t>().value());
      else d.shape.emplace_back(dim.value<std::string>().value());
    }
    d.unit = t["unit"].value_or(std::string());
    d.meaning = t["meaning"].value_or(std::string());
    d.required = t["required"].value_or(true);
    d.compress = t["compress"].value_or(false);
    d.index_into = t["index_into"].value_or(std::string());
    d.index_min = t["index_min"].value_or<std::int64_t>(0);
    d.attributes = parse_attributes(t["attribute"].as_array(), d.path);
    s.datasets.push_back(std::move(d));
  }
  return s;
}

struct Registry {
  std::vector<FileSchema> files;
  std::vector<AttributeSpec> provenance, solver;
};

const Registry& registry() {
  static const Registry r = [] {
    Registry reg;
    const std::string_view texts[] = {schema_text::geometry, schema_text::deformation, schema_text::texture,
                                      schema_text::image};
    for (int i = 0; i < 4; ++i) reg.files.push_back(parse_schema(static_cast<FileKind>(i), texts[i]));
    toml::table prov = toml::parse(schema_text::provenance, std::string_view("schemas/provenance.toml"));
    reg.provenance = parse_attributes(prov["attribute"].as_array(), "provenance");
    reg.solver = parse_attributes(prov["solver_attribute"].as_array(), "solver");
    return reg;
  }();
  return r;
}

bool is_integer_dtype(Dtype d) {
  return d == Dtype::int64 || d == Dtype::int32 || d == Dtype::uint32 || d == Dtype::uint16 || d == Dtype::uint8;
}

std::string dims_to_string(const std::vector<std::uint64_t>& dims) {
  std::vector<std::string> parts;
  for (auto d : dims) parts.push_back(std::to_string(d));
  return fmt::format("[{}]", join(parts, ", "));  // ("[" + … raised GCC 12's false -Wrestrict)
}

/// Calls `f(T{})` with the C++ type of a numeric dtype.
template <class F>
decltype(auto) with_native_type(Dtype d, F&& f) {
  switch (d) {
    case Dtype::float64: return f(double{});
    case Dtype::float32: return f(float{});
    case Dtype::int64: return f(std::int64_t{});
    case Dtype::int32: return f(std::int32_t{});
    case Dtype::uint32: return f(std::uint32_t{});
    case Dtype::uint16: return f(std::uint16_t{});
    case Dtype::uint8: return f(std::uint8_t{});
    case Dtype::string: break;
  }
  throw std::logic_error("with_native_type(string)");
}

/// h5::detail::value_range of `n` values in blocks on default_threads() threads (a texture
/// step's 25 MB of barycentric coordinates took ~5 ms on one).
template <class T>
h5::detail::ValueRange value_range_on_all_threads(const T* v, std::size_t n) {
  constexpr std::size_t kBlock = std::size_t{1} << 20;
  const std::size_t blocks = (n + kBlock - 1) / kBlock;
  if (blocks <= 1) return h5::detail::value_range(v, n);
  std::vector<h5::detail::ValueRange> ranges(blocks);
  parallel_for(static_cast<std::int64_t>(blocks), default_threads(), [&](std::int64_t b) {
    const std::size_t first = static_cast<std::size_t>(b) * kBlock;
    ranges[static_cast<std::size_t>(b)] = h5::detail::value_range(v + first, std::min(kBlock, n - first));
  });
  h5::detail::ValueRange r;
  for (const auto& block : ranges) h5::detail::merge(r, block);
  return r;
}

/// Validates everything about one file; `fail` prefixes messages with the file name.
class Validator {
 public:
  Validator(const std::filesystem::path& file, const h5::detail::ValueSource& values) : file_(file), values_(values) {}

  [[noreturn]] void fail(const std::string& message) const {
    throw InputError(fmt::format("{}: {}", file_.string(), message));
  }

  FileSummary run(std::optional<FileKind> requested) {
    std::error_code ec;
    if (!std::filesystem::exists(file_, ec)) fail("file not found");
    if (std::filesystem::is_directory(file_, ec)) fail("is a folder, not an HDF5 file");
    Handle file = h5::detail::open_read_only(file_);
    if (!file.valid() && H5Fis_hdf5(file_.c_str()) <= 0) fail("not an HDF5 file (or its header is damaged)");
    if (!file.valid())
      fail("cannot be opened as HDF5: the file is truncated or corrupt (an interrupted write?)");
    const hid_t root = file.get();

    FileSummary summary;
    const auto schema_name = h5::detail::string_attribute(root, "schema");
    if (!schema_name) fail("root attribute 'schema' is missing: not a filogen file");
    const auto it = std::find(kind_names.begin(), kind_names.end(), *schema_name);
    if (it == kind_names.end())
      fail(fmt::format("root attribute schema = '{}' is not one of {}", *schema_name, join(kind_names, ", ")));
    summary.kind = static_cast<FileKind>(it - kind_names.begin());
    if (requested && *requested != summary.kind)
      fail(fmt::format("holds the {}.h5 layout, expected the {}.h5 layout", *schema_name, to_string(*requested)));
    const FileSchema& s = schema(summary.kind);

    for (const auto& a : provenance_attributes()) {
      const auto info = h5::detail::attribute_info(root, a.name.c_str());
      if (!info) fail(fmt::format("root attribute '{}' is missing ({})", a.name, a.meaning));
      if (info->first != a.dtype)
        fail(fmt::format("root attribute '{}' is {}, expected {}", a.name, to_string(info->first), to_string(a.dtype)));
      if (a.dtype == Dtype::string) summary.attributes[a.name] = h5::detail::string_attribute(root, a.name.c_str()).value_or("");
      else summary.attributes[a.name] = fmt::format("{}", h5::detail::double_attribute(root, a.name.c_str())->at(0));
    }
    summary.schema_version = h5::detail::int_attribute(root, "schema_version").value_or(-1);
    if (summary.schema_version != s.version)
      fail(fmt::format("schema version {} of the {} layout, but this build reads version {}; regenerate the file "
                       "with matching modules",
                       summary.schema_version, to_string(summary.kind), s.version));

    for (const DatasetSpec& spec : s.datasets) check_dataset(root, spec, summary);
    check_solvers(root, summary);
    summary.dims = dims_;
    if (values_.keep_open) *values_.keep_open = std::move(file);
    return summary;
  }

 private:
  void check_dataset(hid_t root, const DatasetSpec& spec, FileSummary& summary) {
    if (!h5::detail::exists(root, spec.path)) {
      if (spec.required) fail(fmt::format("dataset {} is missing ({})", spec.path, spec.meaning));
      return;
    }
    Handle ds(H5Dopen2(root, spec.path.c_str(), H5P_DEFAULT), H5Dclose);
    if (!ds.valid()) {
      if (const auto target = h5::detail::external_link_target(root, spec.path))
        fail(fmt::format("dataset {} is a link to {} in {} (relative to this file's folder), which cannot be opened: "
                         "that file of the run is missing, moved or damaged",
                         spec.path, target->second, target->first));
      fail(fmt::format("{} is not a dataset", spec.path));
    }
    Handle type(H5Dget_type(ds.get()), H5Tclose);
    const auto dtype = h5::detail::dtype_of(type.get());
    if (!dtype || *dtype != spec.dtype)
      fail(fmt::format("dataset {} has dtype {}, expected {}", spec.path, dtype ? to_string(*dtype) : "unsupported",
                       to_string(spec.dtype)));
    const std::vector<hsize_t> dims = h5::detail::dims_of(ds.get());
    DatasetSummary ds_summary;
    ds_summary.path = spec.path;
    ds_summary.dtype = spec.dtype;
    ds_summary.spec = &spec;
    ds_summary.shape.assign(dims.begin(), dims.end());
    if (dims.size() != spec.shape.size())
      fail(fmt::format("dataset {} has shape {}, expected {}", spec.path, dims_to_string(ds_summary.shape),
                       shape_to_string(spec.shape)));
    for (std::size_t i = 0; i < dims.size(); ++i) {
      const auto extent = static_cast<std::int64_t>(dims[i]);
      if (const auto* fixed = std::get_if<std::int64_t>(&spec.shape[i])) {
        if (*fixed != extent)
          fail(fmt::format("dataset {} has shape {}, expected {}", spec.path, dims_to_string(ds_summary.shape),
                           shape_to_string(spec.shape)));
      } else {
        const std::string& name = std::get<std::string>(spec.shape[i]);
        const auto [pos, inserted] = dims_.emplace(name, extent);
        if (!inserted && pos->second != extent)
          fail(fmt::format("dataset {} has {} = {} along axis {}, but an earlier dataset ({}) has {} = {}", spec.path,
                           name, extent, i, dim_origin_[name], name, pos->second));
        if (inserted) dim_origin_[name] = spec.path;
      }
    }
    for (const AttributeSpec& a : spec.attributes) {
      const auto info = h5::detail::attribute_info(ds.get(), a.name.c_str());
      if (!info) fail(fmt::format("dataset {} lacks its attribute '{}' ({})", spec.path, a.name, a.meaning));
      if (info->first != a.dtype)
        fail(fmt::format("attribute '{}' of {} is {}, expected {}", a.name, spec.path, to_string(info->first),
                         to_string(a.dtype)));
      std::size_t expected = 1;
      for (auto e : a.shape) expected *= static_cast<std::size_t>(e);
      if (info->second != expected)
        fail(fmt::format("attribute '{}' of {} has {} values, expected {}", a.name, spec.path, info->second, expected));
    }
    if (spec.dtype != Dtype::string && (!values_.values_of || values_.values_of->count(spec.path)))
      scan_values(ds.get(), spec, ds_summary);
    summary.datasets.push_back(std::move(ds_summary));
  }

  void scan_values(hid_t ds, const DatasetSpec& spec, DatasetSummary& out) {
    h5::detail::ValueRange r;
    const bool caller_checks = values_.retain && values_.checked_by_caller &&
                               values_.checked_by_caller->count(spec.path) && spec.index_into.empty();
    if (const h5::detail::ValueRange* known = known_range(spec.path)) r = *known;
    else if (!read_range(ds, spec, r, !caller_checks))
      fail(fmt::format("dataset {} cannot be read: the file is truncated or corrupt", spec.path));
    if (caller_checks) return;  // kept unscanned: no range to report or check
    if (!r.finite) fail(fmt::format("dataset {} holds NaN or infinite values", spec.path));
    out.min = r.min;
    out.max = r.max;
    if (!spec.index_into.empty() && out.min && is_integer_dtype(spec.dtype)) {
      const auto bound = dims_.find(spec.index_into);
      if (*out.min < static_cast<double>(spec.index_min))
        fail(fmt::format("dataset {} holds index {} below the allowed minimum {}", spec.path, *out.min,
                         spec.index_min));
      if (bound != dims_.end() && *out.max >= static_cast<double>(bound->second))
        fail(fmt::format("dataset {} holds index {} but {} = {} (allowed [{}, {}))", spec.path, *out.max,
                         spec.index_into, bound->second, spec.index_min, bound->second));
    }
  }

  /// The range the caller already knows for `path` (see ValueSource::known), if any.
  const h5::detail::ValueRange* known_range(const std::string& path) const {
    if (!values_.known) return nullptr;
    const auto it = values_.known->find(path);
    return it == values_.known->end() ? nullptr : &it->second;
  }

  /// Reads the values of `ds` in its native type and computes their range: whole (and kept in
  /// values_.retain) for an uncompressed dataset when the caller keeps them, else in slabs of
  /// about 4 MiB along the first dimension. False on a read error (a corrupt file).
  bool read_range(hid_t ds, const DatasetSpec& spec, h5::detail::ValueRange& r, bool scan = true) {
    return with_native_type(spec.dtype, [&](auto tag) {
      using T = decltype(tag);
      const hid_t mem = h5::detail::native_type(spec.dtype);
      const std::vector<hsize_t> dims = h5::detail::dims_of(ds);
      hsize_t count = 1;
      for (hsize_t d : dims) count *= d;
      if (count == 0) return true;
      const bool keep = values_.retain && (!spec.compress || values_.values_of);
      if (keep) {
        if (std::optional<h5::detail::Mapped> mapped = h5::detail::map_values<T>(ds)) {
          if (scan) r = value_range_on_all_threads(static_cast<const T*>(mapped->data), mapped->count);
          (*values_.retain)[spec.path] = std::move(*mapped);
          return true;
        }
      }
      if (keep || dims.empty()) {
        std::vector<T> all;
        all.reserve(count);
        touch_pages_in_parallel(all.data(), count * sizeof(T));  // e.g. 32 MB of particle carriers
        all.resize(count);
        if (!h5::detail::read_all(ds, all.data())) return false;
        if (scan) r = value_range_on_all_threads(all.data(), all.size());
        if (values_.retain) (*values_.retain)[spec.path] = std::move(all);
        return true;
      }
      // The images: their chunks decoded on all threads (libdeflate) and dropped one by one.
      if (const std::optional<bool> scanned = h5::detail::range_of_shuffled_deflate_chunks<T>(ds, r)) return *scanned;
      const hsize_t row = count / dims[0];
      // Any other layout: about 4 MiB per block, a whole number of the images' chunks along z so
      // that no chunk is decompressed twice.
      constexpr hsize_t slices = h5::detail::kImageChunk[0];
      hsize_t rows_per_block = std::max<hsize_t>(1, ((hsize_t(4) << 20) / sizeof(T)) / row);
      if (rows_per_block > slices) rows_per_block -= rows_per_block % slices;
      Handle file_space(H5Dget_space(ds), H5Sclose);
      std::vector<T> buffer;
      for (hsize_t start = 0; start < dims[0]; start += rows_per_block) {
        std::vector<hsize_t> offset(dims.size(), 0), block = dims;
        offset[0] = start;
        block[0] = std::min(rows_per_block, dims[0] - start);
        if (H5Sselect_hyperslab(file_space.get(), H5S_SELECT_SET, offset.data(), nullptr, block.data(), nullptr) < 0)
          return false;
        Handle mem_space(H5Screate_simple(static_cast<int>(block.size()), block.data(), nullptr), H5Sclose);
        buffer.resize(block[0] * row);
        if (H5Dread(ds, mem, mem_space.get(), file_space.get(), H5P_DEFAULT, buffer.data()) < 0) return false;
        h5::detail::merge(r, h5::detail::value_range(buffer.data(), buffer.size()));
      }
      return true;
    });
  }

  void check_solvers(hid_t root, FileSummary& summary) {
    if (H5Lexists(root, "/solver", H5P_DEFAULT) <= 0) return;
    Handle group(H5Gopen2(root, "/solver", H5P_DEFAULT), H5Gclose);
    H5G_info_t info;
    if (!group.valid() || H5Gget_info(group.get(), &info) < 0) fail("group /solver cannot be read");
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      char name[256] = {0};
      H5Lget_name_by_idx(group.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof(name), H5P_DEFAULT);
      Handle solver(H5Gopen2(group.get(), name, H5P_DEFAULT), H5Gclose);
      if (!solver.valid()) fail(fmt::format("/solver/{} is not a group", name));
      for (const auto& a : solver_attributes()) {
        const auto info = h5::detail::attribute_info(solver.get(), a.name.c_str());
        if (!info) fail(fmt::format("solver summary /solver/{} lacks attribute '{}'", name, a.name));
        if (info->first != a.dtype && !(a.dtype == Dtype::int64 && info->first == Dtype::int32))
          fail(fmt::format("solver summary /solver/{}: attribute '{}' is {}, expected {}", name, a.name, to_string(info->first),
                           to_string(a.dtype)));
      }
      const auto residual = h5::detail::double_attribute(solver.get(), "residual")->at(0);
      summary.solvers.push_back(fmt::format(
          "{}: {}, {} iterations, residual {} {}; {}", name,
          h5::detail::string_attribute(solver.get(), "status").value_or("?"),
          h5::detail::int_attribute(solver.get(), "iterations").value_or(0), residual,
          h5::detail::string_attribute(solver.get(), "residual_unit").value_or(""),
          h5::detail::string_attribute(solver.get(), "message").value_or("")));
    }
  }

  std::filesystem::path file_;
  h5::detail::ValueSource values_;
  std::map<std::string, std::int64_t> dims_;
  std::map<std::string, std::string> dim_origin_;
};

}  // namespace

std::string to_string(FileKind kind) { return kind_names.at(static_cast<std::size_t>(kind)); }

FileKind file_kind_from_name(const std::string& name) {
  for (std::size_t i = 0; i < kind_names.size(); ++i)
    if (kind_names[i] == name) return static_cast<FileKind>(i);
  throw UsageError(fmt::format("'{}' is not a file kind: allowed {}{}", name, join(kind_names, ", "),
                               did_you_mean(name, kind_names)));
}

std::optional<FileKind> file_kind_from_filename(const std::filesystem::path& file) {
  const std::string stem = file.filename().string();
  for (std::size_t i = 0; i < kind_names.size(); ++i)
    if (stem == kind_names[i] + ".h5") return static_cast<FileKind>(i);
  return std::nullopt;
}

std::string to_string(Dtype d) {
  switch (d) {
    case Dtype::float64: return "float64";
    case Dtype::float32: return "float32";
    case Dtype::int64: return "int64";
    case Dtype::int32: return "int32";
    case Dtype::uint32: return "uint32";
    case Dtype::uint16: return "uint16";
    case Dtype::uint8: return "uint8";
    case Dtype::string: return "string";
  }
  return "?";
}

const DatasetSpec* FileSchema::find(const std::string& path) const {
  for (const auto& d : datasets)
    if (d.path == path) return &d;
  return nullptr;
}

const FileSchema& schema(FileKind kind) { return registry().files.at(static_cast<std::size_t>(kind)); }
const std::vector<AttributeSpec>& provenance_attributes() { return registry().provenance; }
const std::vector<AttributeSpec>& solver_attributes() { return registry().solver; }

std::string shape_to_string(const std::vector<Dim>& shape) {
  std::vector<std::string> parts;
  for (const auto& d : shape)
    parts.push_back(std::holds_alternative<std::int64_t>(d) ? std::to_string(std::get<std::int64_t>(d))
                                                             : std::get<std::string>(d));
  return fmt::format("[{}]", join(parts, ", "));  // ("[" + … raised GCC 12's false -Wrestrict)
}

std::string FileSummary::to_text(const std::filesystem::path& file) const {
  const FileSchema& s = schema(kind);
  std::string out = fmt::format("{}: valid {} file (schema version {}): {}\n", file.string(), to_string(kind),
                                schema_version, s.description);
  auto attr = [&](const char* k) {
    const auto it = attributes.find(k);
    return it == attributes.end() ? std::string("?") : it->second;
  };
  out += fmt::format("  written by {} {}, step {}, t = {} s, ΔT = {} s, params sha256 {}\n", attr("module"),
                     attr("module_version"), attr("step"), attr("time_s"), attr("delta_t_s"),
                     attr("params_sha256").substr(0, 12));
  for (const auto& d : datasets) {
    std::string range;
    if (d.min) range = fmt::format("  range [{:.6g}, {:.6g}]", *d.min, *d.max);
    const std::string unit = d.spec && !d.spec->unit.empty() ? " " + d.spec->unit : "";
    out += fmt::format("  {:<40} {:<8} {:<18}{}{}\n", d.path, to_string(d.dtype), dims_to_string(d.shape), unit, range);
  }
  for (const auto& s : solvers) out += "  solver " + s + "\n";
  return out;
}

FileSummary validate_file(const std::filesystem::path& file, std::optional<FileKind> kind) {
  return h5::detail::validate_file(file, kind, {});
}

namespace h5::detail {
void merge(ValueRange& into, const ValueRange& block) {
  into.finite = into.finite && block.finite;
  if (!block.min) return;
  into.min = into.min ? std::min(*into.min, *block.min) : *block.min;
  into.max = into.max ? std::max(*into.max, *block.max) : *block.max;
}

FileSummary validate_file(const std::filesystem::path& file, std::optional<FileKind> kind, const ValueSource& values) {
  silence_library_errors();
  return Validator(file, values).run(kind);
}
}  // namespace h5::detail

}  // namespace filogen
