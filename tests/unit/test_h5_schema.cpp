// SPDX-License-Identifier: GPL-3.0-or-later
// The HDF5 layer: Writer/Reader round trips for every schema, validation of damaged or
// mismatching files (each rejection an InputError naming the file and the dataset or
// attribute), and the atomic-commit behaviour of the Writer.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <optional>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/h5.h"
#include "common/h5_detail.h"
#include "common/schema.h"
#include "common/sha256.h"
#include "tests/support/expect.h"
#include "tests/support/temp_dir.h"

namespace fs = std::filesystem;
using namespace filogen;

namespace {

constexpr std::size_t kDim = 2;  // extent given to every symbolic dimension (n_nodes, nz, ...)

using filogen::testing::TempDir;


/// Calls f(T{}) with the C++ type of a dtype.
template <class F>
void with_type(Dtype d, F&& f) {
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
  throw std::logic_error("no string datasets in the layouts");
}

std::vector<std::size_t> shape_of(const DatasetSpec& spec, std::size_t dim) {
  std::vector<std::size_t> shape;
  for (const Dim& d : spec.shape)
    shape.push_back(std::holds_alternative<std::int64_t>(d) ? static_cast<std::size_t>(std::get<std::int64_t>(d))
                                                             : dim);
  return shape;
}

std::size_t count_of(const std::vector<std::size_t>& shape) {
  std::size_t n = 1;
  for (auto s : shape) n *= s;
  return n;
}

/// Small, distinct, consistent contents: index datasets cycle through valid indices
/// 0 .. dim−1; other datasets hold 1, 2, 3, ... (or 0.25, 0.75, ... for floats).
template <class T>
std::vector<T> contents(const DatasetSpec& spec, std::size_t dim) {
  std::vector<T> v(count_of(shape_of(spec, dim)));
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (!spec.index_into.empty()) v[i] = static_cast<T>(i % dim);
    else if constexpr (std::is_floating_point_v<T>) v[i] = static_cast<T>(0.25 + 0.5 * static_cast<double>(i));
    else v[i] = static_cast<T>(i + 1);
  }
  return v;
}

std::vector<double> attribute_contents(const AttributeSpec& a) {
  std::size_t n = 1;
  for (auto e : a.shape) n *= static_cast<std::size_t>(e);
  std::vector<double> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = 0.125 * static_cast<double>(i + 1);
  return v;
}

h5::Provenance test_provenance(std::int64_t step = 3) {
  h5::Provenance p;
  p.module = "filogen-test";
  p.module_version = "0.1.0-test";
  p.step = step;
  p.time_s = 20.0 * static_cast<double>(step);
  p.delta_t_s = 20.0;
  p.params_sha256 = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";
  return p;
}

/// Writes every dataset of the layout (the optional ones too unless `required_only`), with the
/// attributes listed under [[dataset.attribute]]; `skip` names one dataset to leave out.
void write_layout(h5::Writer& w, FileKind kind, std::size_t dim = kDim, bool required_only = false,
                  const std::string& skip = "") {
  for (const DatasetSpec& spec : schema(kind).datasets) {
    if ((required_only && !spec.required) || spec.path == skip) continue;
    with_type(spec.dtype, [&](auto tag) {
      using T = decltype(tag);
      w.write<T>(spec.path, contents<T>(spec, dim), shape_of(spec, dim));
    });
    for (const AttributeSpec& a : spec.attributes) w.write_attribute(spec.path, a.name, attribute_contents(a));
  }
}

/// A valid, committed file of `kind` at dir/<kind>.h5.
fs::path make_valid_file(const fs::path& dir, FileKind kind, std::int64_t step = 3, std::size_t dim = kDim) {
  const fs::path file = dir / schema(kind).file_name;
  h5::Writer w(file, kind, test_provenance(step));
  write_layout(w, kind, dim);
  w.commit();
  return file;
}

/// The InputError message of validating `file` (as `kind`); fails the test if none is thrown.
std::string input_error(const fs::path& file, std::optional<FileKind> kind) {
  try {
    validate_file(file, kind);
  } catch (const InputError& e) {
    EXPECT_EQ(e.code(), ExitCode::bad_input);
    EXPECT_CONTAINS(e.what(), file.string());
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "not an InputError: " << e.what();
    return e.what();
  }
  ADD_FAILURE() << "validate_file accepted " << file;
  return {};
}

// ---- raw HDF5 access, to damage files in ways the Writer never would ------------------------

template <class T>
hid_t native();
template <> hid_t native<double>() { return H5T_NATIVE_DOUBLE; }
template <> hid_t native<float>() { return H5T_NATIVE_FLOAT; }
template <> hid_t native<std::int64_t>() { return H5T_NATIVE_INT64; }
template <> hid_t native<std::int32_t>() { return H5T_NATIVE_INT32; }

class RawFile {
 public:
  static RawFile open(const fs::path& file) { return RawFile(H5Fopen(file.c_str(), H5F_ACC_RDWR, H5P_DEFAULT)); }
  static RawFile create(const fs::path& file) {
    return RawFile(H5Fcreate(file.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT));
  }
  ~RawFile() {
    if (id_ >= 0) H5Fclose(id_);
  }
  RawFile(const RawFile&) = delete;
  hid_t id() const { return id_; }

  /// Creates (after deleting any existing one) a dataset of the given shape and contents.
  template <class T>
  void put(const std::string& path, const std::vector<hsize_t>& dims, const std::vector<T>& data) {
    if (H5Lexists(id_, path.c_str(), H5P_DEFAULT) > 0) H5Ldelete(id_, path.c_str(), H5P_DEFAULT);
    const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t ds = H5Dcreate2(id_, path.c_str(), native<T>(), space, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(ds, 0) << path;
    ASSERT_GE(H5Dwrite(ds, native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()), 0);
    H5Dclose(ds);
    H5Pclose(lcpl);
    H5Sclose(space);
  }
  /// Overwrites the contents of an existing dataset (same shape).
  template <class T>
  void overwrite(const std::string& path, const std::vector<T>& data) {
    const hid_t ds = H5Dopen2(id_, path.c_str(), H5P_DEFAULT);
    ASSERT_GE(ds, 0) << path;
    ASSERT_GE(H5Dwrite(ds, native<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()), 0);
    H5Dclose(ds);
  }
  void remove(const std::string& path) { ASSERT_GE(H5Ldelete(id_, path.c_str(), H5P_DEFAULT), 0) << path; }
  void remove_attribute(const std::string& object, const std::string& name) {
    ASSERT_GE(H5Adelete_by_name(id_, object.c_str(), name.c_str(), H5P_DEFAULT), 0) << object << " " << name;
  }
  /// Overwrites the value of an existing scalar root attribute.
  template <class T>
  void set_root_attribute(const char* name, T value) {
    const hid_t attr = H5Aopen(id_, name, H5P_DEFAULT);
    ASSERT_GE(attr, 0) << name;
    ASSERT_GE(H5Awrite(attr, native<T>(), &value), 0);
    H5Aclose(attr);
  }
  template <class T>
  void add_root_attribute(const char* name, T value) {
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t attr = H5Acreate2(id_, name, native<T>(), space, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(H5Awrite(attr, native<T>(), &value), 0);
    H5Aclose(attr);
    H5Sclose(space);
  }
  void add_root_string(const char* name, const std::string& value) {
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    H5Tset_cset(type, H5T_CSET_UTF8);
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t attr = H5Acreate2(id_, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* p = value.c_str();
    ASSERT_GE(H5Awrite(attr, type, &p), 0);
    H5Aclose(attr);
    H5Sclose(space);
    H5Tclose(type);
  }

 private:
  explicit RawFile(hid_t id) : id_(id) { EXPECT_GE(id, 0) << "cannot open the file with the raw HDF5 API"; }
  hid_t id_;
};

void silence_hdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

}  // namespace

// ---- schemas --------------------------------------------------------------------------------

TEST(Schema, EveryKindHasItsLayout) {
  for (FileKind kind : {FileKind::geometry, FileKind::deformation, FileKind::texture, FileKind::image}) {
    const FileSchema& s = schema(kind);
    EXPECT_EQ(s.kind, kind);
    EXPECT_EQ(s.file_name, to_string(kind) + ".h5");
    EXPECT_EQ(s.version, kind == FileKind::texture ? 2 : 1);  // texture 2: carriers linked, no body positions
    EXPECT_FALSE(s.datasets.empty());
    EXPECT_FALSE(s.description.empty());
    for (const auto& d : s.datasets) EXPECT_EQ(s.find(d.path), &d);
    EXPECT_EQ(s.find("/no/such/dataset"), nullptr);
  }
}

TEST(Schema, FixedPathsOfTheDesign) {
  // DESIGN.md fixes these paths and types; outside tools rely on them.
  const DatasetSpec* image = schema(FileKind::image).find("/image");
  ASSERT_NE(image, nullptr);
  EXPECT_EQ(image->dtype, Dtype::uint16);
  EXPECT_EQ(shape_to_string(image->shape), "[nz, ny, nx]");
  ASSERT_EQ(image->attributes.size(), 2u);
  EXPECT_EQ(image->attributes[0].name, "voxel_size_um");
  EXPECT_EQ(image->attributes[0].shape, std::vector<std::int64_t>{3});
  const DatasetSpec* labels = schema(FileKind::texture).find("/labels");
  ASSERT_NE(labels, nullptr);
  EXPECT_EQ(labels->dtype, Dtype::uint16);
  const DatasetSpec* vertices = schema(FileKind::deformation).find("/cell/vertices");
  ASSERT_NE(vertices, nullptr);
  EXPECT_EQ(shape_to_string(vertices->shape), "[n_vertices, 3]");
  const DatasetSpec* tets = schema(FileKind::deformation).find("/cell/tetrahedra");
  ASSERT_NE(tets, nullptr);
  EXPECT_EQ(tets->index_into, "n_vertices");
  EXPECT_EQ(schema(FileKind::geometry).find("/filopodia/nodes/parent")->index_min, -1);
}

TEST(Schema, ProvenanceAndSolverAttributes) {
  std::vector<std::string> names;
  for (const auto& a : provenance_attributes()) names.push_back(a.name);
  EXPECT_EQ(names, (std::vector<std::string>{"schema_version", "schema", "module", "module_version", "step", "time_s",
                                             "delta_t_s", "params_sha256"}));
  names.clear();
  for (const auto& a : solver_attributes()) names.push_back(a.name);
  EXPECT_EQ(names,
            (std::vector<std::string>{"iterations", "residual", "residual_unit", "status", "message"}));
}

TEST(Schema, FileKindNames) {
  EXPECT_EQ(to_string(FileKind::texture), "texture");
  EXPECT_EQ(file_kind_from_name("deformation"), FileKind::deformation);
  try {
    file_kind_from_name("geometri");
    FAIL() << "expected UsageError";
  } catch (const UsageError& e) {
    EXPECT_CONTAINS(e.what(), "'geometri' is not a file kind");
    EXPECT_CONTAINS(e.what(), "(did you mean 'geometry'?)");
  }
  EXPECT_EQ(file_kind_from_filename("/run/steps/0003/image.h5"), FileKind::image);
  EXPECT_EQ(file_kind_from_filename("geometry.h5"), FileKind::geometry);
  EXPECT_EQ(file_kind_from_filename("geometry.h5.tmp"), std::nullopt);
  EXPECT_EQ(file_kind_from_filename("other.h5"), std::nullopt);
  EXPECT_EQ(to_string(Dtype::uint16), "uint16");
  EXPECT_EQ(shape_to_string({Dim{std::string("n")}, Dim{std::int64_t{3}}}), "[n, 3]");
}

// ---- round trips ----------------------------------------------------------------------------

class RoundTrip : public ::testing::TestWithParam<FileKind> {};

TEST_P(RoundTrip, EveryDatasetAttributeAndProvenanceReadsBack) {
  const FileKind kind = GetParam();
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), kind);
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));

  h5::Reader r(file, kind);
  for (const DatasetSpec& spec : schema(kind).datasets) {
    ASSERT_TRUE(r.has(spec.path)) << spec.path;
    with_type(spec.dtype, [&](auto tag) {
      using T = decltype(tag);
      const h5::Array<T> a = r.read<T>(spec.path);
      EXPECT_EQ(a.shape, shape_of(spec, kDim)) << spec.path;
      EXPECT_EQ(a.data, contents<T>(spec, kDim)) << spec.path;
    });
    for (const AttributeSpec& at : spec.attributes)
      EXPECT_EQ(r.attribute(spec.path, at.name), attribute_contents(at)) << spec.path << " " << at.name;
  }
  const h5::Provenance want = test_provenance();
  const h5::Provenance& got = r.provenance();
  EXPECT_EQ(got.module, want.module);
  EXPECT_EQ(got.module_version, want.module_version);
  EXPECT_EQ(got.step, want.step);
  EXPECT_EQ(got.time_s, want.time_s);
  EXPECT_EQ(got.delta_t_s, want.delta_t_s);
  EXPECT_EQ(got.params_sha256, want.params_sha256);
}

TEST_P(RoundTrip, SummaryDescribesTheFile) {
  const FileKind kind = GetParam();
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), kind);
  const FileSummary s = validate_file(file);  // kind read from the file
  EXPECT_EQ(s.kind, kind);
  EXPECT_EQ(s.schema_version, schema(kind).version);
  EXPECT_EQ(s.datasets.size(), schema(kind).datasets.size());
  EXPECT_FALSE(s.dims.empty());
  for (const auto& [name, extent] : s.dims) EXPECT_EQ(extent, static_cast<std::int64_t>(kDim)) << name;
  EXPECT_EQ(s.attributes.at("module"), "filogen-test");
  EXPECT_EQ(s.attributes.at("step"), "3");
  EXPECT_EQ(s.attributes.at("schema"), to_string(kind));
  for (const auto& d : s.datasets) {
    ASSERT_NE(d.spec, nullptr);
    EXPECT_EQ(d.spec->path, d.path);
    EXPECT_TRUE(d.min.has_value()) << d.path;
  }
  EXPECT_TRUE(s.solvers.empty());
}

TEST_P(RoundTrip, ToTextMentionsEveryDataset) {
  const FileKind kind = GetParam();
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), kind);
  const std::string text = validate_file(file, kind).to_text(file);
  EXPECT_CONTAINS(text, file.string());
  EXPECT_CONTAINS(text, "valid " + to_string(kind) + " file (schema version " + std::to_string(schema(kind).version) + ")");
  EXPECT_CONTAINS(text, "written by filogen-test 0.1.0-test, step 3");
  for (const DatasetSpec& spec : schema(kind).datasets) EXPECT_CONTAINS(text, spec.path);
}

TEST_P(RoundTrip, RequiredDatasetsAloneAreValid) {
  const FileKind kind = GetParam();
  TempDir dir;
  const fs::path file = dir.path() / schema(kind).file_name;
  {
    h5::Writer w(file, kind, test_provenance());
    write_layout(w, kind, kDim, /*required_only=*/true);
    w.commit();
  }
  h5::Reader r(file, kind);
  for (const DatasetSpec& spec : schema(kind).datasets) EXPECT_EQ(r.has(spec.path), spec.required) << spec.path;
}

TEST_P(RoundTrip, EmptyDimensionsAreValid) {
  // A step without filopodia, particles or voxels: every symbolic dimension 0.
  const FileKind kind = GetParam();
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), kind, 0, /*dim=*/0);
  h5::Reader r(file, kind);
  for (const DatasetSpec& spec : schema(kind).datasets)
    with_type(spec.dtype, [&](auto tag) {
      using T = decltype(tag);
      const h5::Array<T> a = r.read<T>(spec.path);
      EXPECT_EQ(a.shape, shape_of(spec, 0)) << spec.path;
      EXPECT_EQ(a.data, contents<T>(spec, 0)) << spec.path;
    });
}

INSTANTIATE_TEST_SUITE_P(AllKinds, RoundTrip,
                         ::testing::Values(FileKind::geometry, FileKind::deformation, FileKind::texture,
                                           FileKind::image),
                         [](const ::testing::TestParamInfo<FileKind>& info) { return to_string(info.param); });

TEST(H5Writer, SolverSummaryIsStoredAndListed) {
  TempDir dir;
  const fs::path file = dir.path() / "deformation.h5";
  {
    h5::Writer w(file, FileKind::deformation, test_provenance());
    write_layout(w, FileKind::deformation);
    SolverSummary s;
    s.name = "gauss_seidel";
    s.iterations = 17;
    s.residual = 1.5e-5;
    s.residual_unit = "um";
    s.status = SolverSummary::Status::converged;
    s.message = "base constraint met";
    w.write_solver(s);
    SolverSummary g;
    g.name = "gillespie";
    g.iterations = 123456;
    g.status = SolverSummary::Status::max_iterations;
    w.write_solver(g);
    w.commit();
  }
  h5::Reader r(file, FileKind::deformation);
  const auto& solvers = r.summary().solvers;
  ASSERT_EQ(solvers.size(), 2u);
  EXPECT_EQ(solvers[0], "gauss_seidel: converged, 17 iterations, residual 1.5e-05 um; base constraint met");
  EXPECT_CONTAINS(solvers[1], "gillespie: max_iterations, 123456 iterations");
  EXPECT_CONTAINS(r.summary().to_text(file), "solver gauss_seidel: converged");
}

TEST(H5Reader, OptionalDatasetAbsent) {
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  {
    h5::Writer w(file, FileKind::image, test_provenance());
    write_layout(w, FileKind::image, kDim, /*required_only=*/true);
    w.commit();
  }
  h5::Reader r(file, FileKind::image);
  EXPECT_TRUE(r.has("/image"));
  EXPECT_FALSE(r.has("/labels"));
  try {
    r.read<std::uint16_t>("/labels");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), file.string());
    EXPECT_CONTAINS(e.what(), "/labels");
  }
}

TEST(H5Reader, MissingAttributeIsAnInputError) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::image);
  h5::Reader r(file, FileKind::image);
  try {
    r.attribute("/image", "no_such_attribute");
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), file.string());
    EXPECT_CONTAINS(e.what(), "no_such_attribute");
  }
}

TEST(H5Reader, ReadingWithTheWrongTypeOrPathIsALogicError) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  h5::Reader r(file, FileKind::deformation);
  EXPECT_THROW(r.read<float>("/cell/vertices"), std::logic_error);
  EXPECT_THROW(r.read<double>("/cell/not_in_layout"), std::logic_error);
}

TEST(H5Reader, CanBeMoved) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::image);
  h5::Reader a(file, FileKind::image);
  h5::Reader b(std::move(a));
  EXPECT_EQ(b.read<std::uint16_t>("/image").size(), kDim * kDim * kDim);
}

// ---- rejections -----------------------------------------------------------------------------

TEST(Validate, MissingFile) {
  TempDir dir;
  const fs::path file = dir.path() / "geometry.h5";
  EXPECT_CONTAINS(input_error(file, FileKind::geometry), "not found");
  EXPECT_THROW(h5::Reader(file, FileKind::geometry), InputError);
}

TEST(Validate, FolderIsNotAFile) {
  TempDir dir;
  EXPECT_CONTAINS(input_error(dir.path(), FileKind::geometry), "is a folder");
}

TEST(Validate, TextFileIsNotHdf5) {
  TempDir dir;
  const fs::path file = dir.path() / "geometry.h5";
  std::ofstream(file) << "this is not an HDF5 file\n";
  EXPECT_CONTAINS(input_error(file, FileKind::geometry), "not an HDF5 file");
}

TEST(Validate, EmptyFileIsNotHdf5) {
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  std::ofstream{file};
  EXPECT_CONTAINS(input_error(file, FileKind::image), "not an HDF5 file");
}

TEST(Validate, TruncatedFile) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  fs::resize_file(file, fs::file_size(file) / 2);
  const std::string m = input_error(file, FileKind::deformation);
  EXPECT_TRUE(m.find("truncated") != std::string::npos || m.find("corrupt") != std::string::npos) << m;
  EXPECT_THROW(h5::Reader(file, FileKind::deformation), InputError);
}

TEST(Validate, WrongSchemaVersion) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry);
  RawFile::open(file).set_root_attribute<std::int64_t>("schema_version", 99);
  const std::string m = input_error(file, FileKind::geometry);
  EXPECT_CONTAINS(m, "schema version 99");
  EXPECT_CONTAINS(m, "reads version 1");
}

TEST(Validate, WrongDtype) {
  // Built with the raw C API: every provenance attribute, but /cell/vertices as int32.
  silence_hdf5();
  TempDir dir;
  const fs::path file = dir.path() / "deformation.h5";
  {
    RawFile f = RawFile::create(file);
    f.add_root_attribute<std::int64_t>("schema_version", 1);
    f.add_root_string("schema", "deformation");
    f.add_root_string("module", "hand-made");
    f.add_root_string("module_version", "0");
    f.add_root_attribute<std::int64_t>("step", 1);
    f.add_root_attribute<double>("time_s", 20.0);
    f.add_root_attribute<double>("delta_t_s", 20.0);
    f.add_root_string("params_sha256", "0");
    f.put<std::int32_t>("/cell/vertices", {2, 3}, {0, 1, 2, 3, 4, 5});
  }
  const std::string m = input_error(file, FileKind::deformation);
  EXPECT_CONTAINS(m, "dataset /cell/vertices has dtype int32, expected float64");
}

TEST(Validate, WrongRootAttributeType) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::image);
  {
    RawFile f = RawFile::open(file);
    f.remove_attribute("/", "step");
    f.add_root_attribute<double>("step", 3.0);
  }
  EXPECT_CONTAINS(input_error(file, FileKind::image), "root attribute 'step' is float64, expected int64");
}

TEST(Validate, MissingProvenanceAttribute) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture);
  RawFile::open(file).remove_attribute("/", "params_sha256");
  EXPECT_CONTAINS(input_error(file, FileKind::texture), "root attribute 'params_sha256' is missing");
}

TEST(Validate, MissingRequiredDataset) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  RawFile::open(file).remove("/cell/centroid");
  EXPECT_CONTAINS(input_error(file, FileKind::deformation), "dataset /cell/centroid is missing");
}

TEST(Validate, MissingDatasetAttribute) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::image);
  RawFile::open(file).remove_attribute("/image", "voxel_size_um");
  EXPECT_CONTAINS(input_error(file, FileKind::image), "dataset /image lacks its attribute 'voxel_size_um'");
}

TEST(Validate, InconsistentDimension) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  RawFile::open(file).put<double>("/cell/rest_vertices", {3, 3}, std::vector<double>(9, 0.0));
  const std::string m = input_error(file, FileKind::deformation);
  EXPECT_CONTAINS(m, "dataset /cell/rest_vertices has n_vertices = 3");
  EXPECT_CONTAINS(m, "(/cell/vertices) has n_vertices = 2");
}

TEST(Validate, WrongFixedExtent) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  RawFile::open(file).put<double>("/cell/centroid", {4}, {0, 0, 0, 0});
  EXPECT_CONTAINS(input_error(file, FileKind::deformation), "dataset /cell/centroid has shape [4], expected [3]");
}

TEST(Validate, WrongRank) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  RawFile::open(file).put<double>("/cell/vertices", {6}, std::vector<double>(6, 0.0));
  EXPECT_CONTAINS(input_error(file, FileKind::deformation), "dataset /cell/vertices has shape [6], expected [n_vertices, 3]");
}

TEST(Validate, IndexOutOfRange) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  std::vector<std::int32_t> tets(kDim * 4, 0);
  tets[5] = static_cast<std::int32_t>(kDim);  // == n_vertices: one past the last vertex
  RawFile::open(file).overwrite<std::int32_t>("/cell/tetrahedra", tets);
  const std::string m = input_error(file, FileKind::deformation);
  EXPECT_CONTAINS(m, "dataset /cell/tetrahedra holds index 2 but n_vertices = 2");
  EXPECT_CONTAINS(m, "allowed [0, 2)");
}

TEST(Validate, IndexBelowMinimum) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  std::vector<std::int32_t> tets(kDim * 4, 0);
  tets[0] = -1;
  RawFile::open(file).overwrite<std::int32_t>("/cell/tetrahedra", tets);
  EXPECT_CONTAINS(input_error(file, FileKind::deformation), "dataset /cell/tetrahedra holds index -1 below the allowed minimum 0");
}

TEST(Validate, MinusOneMarksARootParent) {
  // /filopodia/nodes/parent allows −1 ("no parent") but nothing below it.
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry);
  RawFile::open(file).overwrite<std::int32_t>("/filopodia/nodes/parent", {-1, 0});
  EXPECT_NO_THROW(validate_file(file, FileKind::geometry));
  RawFile::open(file).overwrite<std::int32_t>("/filopodia/nodes/parent", {-2, 0});
  EXPECT_CONTAINS(input_error(file, FileKind::geometry), "dataset /filopodia/nodes/parent holds index -2");
}

TEST(Validate, NanInAFloatDataset) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::deformation);
  std::vector<double> v(kDim * 3, 1.0);
  v[4] = std::numeric_limits<double>::quiet_NaN();
  RawFile::open(file).overwrite<double>("/cell/vertices", v);
  EXPECT_CONTAINS(input_error(file, FileKind::deformation), "dataset /cell/vertices holds NaN or infinite values");
}

TEST(Validate, InfinityInAFloat32Dataset) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture);
  std::vector<float> v(kDim * 3, 1.0f);
  v[0] = std::numeric_limits<float>::infinity();
  RawFile::open(file).overwrite<float>("/particles/filopodia/position", v);
  EXPECT_CONTAINS(input_error(file, FileKind::texture), "dataset /particles/filopodia/position holds NaN or infinite values");
}

TEST(Validate, WrongKindRequested) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry);
  EXPECT_CONTAINS(input_error(file, FileKind::image), "holds the geometry.h5 layout, expected the image.h5 layout");
  EXPECT_THROW(h5::Reader(file, FileKind::deformation), InputError);
  EXPECT_NO_THROW(validate_file(file, FileKind::geometry));
}

TEST(Validate, UnknownSchemaName) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry);
  {
    RawFile f = RawFile::open(file);
    f.remove_attribute("/", "schema");
    f.add_root_string("schema", "geometri");
  }
  EXPECT_CONTAINS(input_error(file, std::nullopt), "root attribute schema = 'geometri' is not one of");
}

TEST(Validate, HdfFileWithoutSchemaAttribute) {
  silence_hdf5();
  TempDir dir;
  const fs::path file = dir.path() / "foreign.h5";
  { RawFile f = RawFile::create(file); }
  EXPECT_CONTAINS(input_error(file, std::nullopt), "root attribute 'schema' is missing");
}

TEST(Validate, IncompleteSolverGroup) {
  TempDir dir;
  const fs::path file = dir.path() / "geometry.h5";
  {
    h5::Writer w(file, FileKind::geometry, test_provenance());
    write_layout(w, FileKind::geometry);
    SolverSummary s;
    s.name = "gillespie";
    w.write_solver(s);
    w.commit();
  }
  RawFile::open(file).remove_attribute("/solver/gillespie", "status");
  EXPECT_CONTAINS(input_error(file, FileKind::geometry), "solver summary /solver/gillespie lacks attribute 'status'");
}

// ---- writer ---------------------------------------------------------------------------------

TEST(H5Writer, CommitOfIncompleteFileThrowsAndLeavesNothing) {
  TempDir dir;
  const fs::path file = dir.path() / "deformation.h5";
  {
    h5::Writer w(file, FileKind::deformation, test_provenance());
    write_layout(w, FileKind::deformation, kDim, false, /*skip=*/"/cell/velocities");
    try {
      w.commit();
      FAIL() << "commit accepted a file without /cell/velocities";
    } catch (const Error& e) {
      EXPECT_CONTAINS(e.what(), file.string());
      EXPECT_CONTAINS(e.what(), "/cell/velocities");
    }
    EXPECT_FALSE(fs::exists(file));
  }
  EXPECT_FALSE(fs::exists(file));
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(H5Writer, DestroyedWithoutCommitLeavesNothing) {
  TempDir dir;
  const fs::path file = dir.path() / "texture.h5";
  {
    h5::Writer w(file, FileKind::texture, test_provenance());
    write_layout(w, FileKind::texture);
    EXPECT_TRUE(fs::exists(file.string() + ".tmp"));  // written to the temporary name
    EXPECT_FALSE(fs::exists(file));
  }
  EXPECT_FALSE(fs::exists(file));
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(H5Writer, ProgrammingErrorsAreLogicErrors) {
  TempDir dir;
  h5::Writer w(dir.path() / "deformation.h5", FileKind::deformation, test_provenance());
  const std::vector<double> six(6, 0.0);
  EXPECT_THROW(w.write<double>("/cell/not_in_layout", six, {2, 3}), std::logic_error);
  EXPECT_THROW(w.write<double>("/image", six, {1, 2, 3}), std::logic_error);        // another layout's path
  EXPECT_THROW(w.write<float>("/cell/vertices", std::vector<float>(6), {2, 3}), std::logic_error);  // dtype
  EXPECT_THROW(w.write<double>("/cell/vertices", six, {6}), std::logic_error);      // rank
  EXPECT_THROW(w.write<double>("/cell/vertices", six, {3, 3}), std::logic_error);   // count
  EXPECT_THROW(w.write_attribute("/cell/centroid", "x", {1.0}), std::logic_error);  // not written yet
}

TEST(H5Writer, CommitTwiceIsALogicError) {
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  h5::Writer w(file, FileKind::image, test_provenance());
  write_layout(w, FileKind::image);
  w.commit();
  EXPECT_THROW(w.commit(), std::logic_error);
  EXPECT_NO_THROW(validate_file(file, FileKind::image));
}

TEST(H5Writer, NonexistentFolderIsAnIoError) {
  TempDir dir;
  const fs::path file = dir.path() / "missing" / "geometry.h5";
  try {
    h5::Writer w(file, FileKind::geometry, test_provenance());
    FAIL() << "expected IoError";
  } catch (const IoError& e) {
    EXPECT_CONTAINS(e.what(), file.string());
  }
}

TEST(H5Writer, CommitReplacesAnExistingFile) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry, /*step=*/1);
  make_valid_file(dir.path(), FileKind::geometry, /*step=*/2);
  EXPECT_EQ(h5::Reader(file, FileKind::geometry).provenance().step, 2);
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
}

TEST(H5Writer, FailedCommitKeepsTheOldFileIntact) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::geometry, /*step=*/1);
  const auto old_size = fs::file_size(file);
  {
    h5::Writer w(file, FileKind::geometry, test_provenance(2));
    write_layout(w, FileKind::geometry, kDim, false, /*skip=*/"/filopodia/nodes/radius");
    EXPECT_THROW(w.commit(), Error);
    // While the failed writer still exists the old file is untouched too.
    EXPECT_EQ(h5::Reader(file, FileKind::geometry).provenance().step, 1);
  }
  EXPECT_EQ(fs::file_size(file), old_size);
  h5::Reader r(file, FileKind::geometry);
  EXPECT_EQ(r.provenance().step, 1);
  EXPECT_TRUE(r.has("/filopodia/nodes/radius"));
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
}

TEST(H5Writer, StaleTmpFromACrashIsOverwritten) {
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  std::ofstream(file.string() + ".tmp") << "half-written garbage";
  make_valid_file(dir.path(), FileKind::image);
  EXPECT_NO_THROW(validate_file(file, FileKind::image));
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));
}

/// /image of `file` read through HDF5's own filter pipeline (zlib), as h5py and Fiji read it,
/// not through our chunk decoder.
std::vector<std::uint16_t> image_read_by_hdf5(const fs::path& file) {
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t ds = H5Dopen2(f, "/image", H5P_DEFAULT);
  const hid_t space = H5Dget_space(ds);
  std::vector<std::uint16_t> values(static_cast<std::size_t>(H5Sget_simple_extent_npoints(space)));
  EXPECT_GE(H5Dread(ds, H5T_NATIVE_UINT16, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0);
  H5Sclose(space);
  H5Dclose(ds);
  H5Fclose(f);
  return values;
}

TEST(H5Writer, ImageIsCompressedAndReadsBack) {
  // A larger /image exercises the chunked, shuffled, deflated layout and the block-wise scan.
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  constexpr std::size_t nz = 5, ny = 64, nx = 48;
  std::vector<std::uint16_t> image(nz * ny * nx);
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = static_cast<std::uint16_t>((i * 37) % 65536);
  {
    h5::Writer w(file, FileKind::image, test_provenance());
    w.write<std::uint16_t>("/image", image, {nz, ny, nx});
    w.write_attribute("/image", "voxel_size_um", {1.0, 0.126, 0.126});
    w.write_attribute("/image", "origin_um", {0.0, -3.5, 2.25});
    w.commit();
  }
  h5::Reader r(file, FileKind::image);
  const auto a = r.read<std::uint16_t>("/image");
  EXPECT_EQ(a.shape, (std::vector<std::size_t>{nz, ny, nx}));
  EXPECT_EQ(a.data, image);
  EXPECT_EQ(r.attribute("/image", "voxel_size_um"), (std::vector<double>{1.0, 0.126, 0.126}));
  EXPECT_EQ(r.summary().dims.at("nx"), 48);
  ASSERT_EQ(r.summary().datasets.size(), 1u);
  EXPECT_EQ(*r.summary().datasets[0].min, 0.0);
  EXPECT_EQ(*r.summary().datasets[0].max, static_cast<double>(*std::max_element(image.begin(), image.end())));
  // Chunks of mostly non-zero, noisy values, coded by our encoder: HDF5's own filter pipeline
  // (zlib), as h5py and Fiji use it, reads the same values.
  EXPECT_EQ(image_read_by_hdf5(file), image);
}

TEST(H5Writer, SparseImagesWithNoisyLowBytesRoundTripThroughHdf5sOwnFilters) {
  // A third of the voxels hold small counts: a noisy low byte plane and a zero high byte plane in
  // each chunk's one stream.
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  constexpr std::size_t nz = 9, ny = 70, nx = 66;
  std::vector<std::uint16_t> image(nz * ny * nx, 0);
  std::uint64_t x = 12345;
  for (auto& v : image) {
    x = x * 6364136223846793005ull + 1442695040888963407ull;
    if ((x >> 60) < 5) v = static_cast<std::uint16_t>(1 + ((x >> 33) % 200));
  }
  {
    h5::Writer w(file, FileKind::image, test_provenance());
    w.write<std::uint16_t>("/image", image, {nz, ny, nx});
    w.write_attribute("/image", "voxel_size_um", {1.0, 0.126, 0.126});
    w.write_attribute("/image", "origin_um", {0.0, 0.0, 0.0});
    w.commit();
  }
  EXPECT_EQ(h5::Reader(file, FileKind::image).read<std::uint16_t>("/image").data, image);
  EXPECT_EQ(image_read_by_hdf5(file), image);
}

TEST(Shuffle, MatchesHdf5sByteOrderForEveryValueSizeAndRoundTrips) {
  // Byte b of value i goes to b · n + i (HDF5's shuffle filter), for the word-wise fast paths
  // (2, 4, 8 bytes) as for the byte-wise loop (3 bytes).
  for (const std::size_t size : {1, 2, 3, 4, 8}) {
    const std::size_t n = 1000;
    std::vector<unsigned char> values(n * size), shuffled(n * size), back(n * size);
    std::uint64_t x = 7;
    for (auto& v : values) v = static_cast<unsigned char>((x = x * 6364136223846793005ull + 1) >> 56);
    h5::detail::shuffle(values.data(), n, size, shuffled.data());
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t b = 0; b < size; ++b) ASSERT_EQ(shuffled[b * n + i], values[i * size + b]) << size;
    h5::detail::unshuffle(shuffled.data(), n, size, back.data());
    EXPECT_EQ(back, values) << size;
  }
}

// 16-bit counts written as the layout's uint32 /phantom read back as the same values.
TEST(H5Writer, WidenedChunkedImageReadsBackAsTheFileType) {
  TempDir dir;
  const std::array<std::int64_t, 3> shape = {9, 70, 130};
  const ChunkLayout layout(shape);
  std::vector<std::uint8_t> stored(static_cast<std::size_t>(layout.chunk_count()), 0);
  stored[0] = stored[3] = 1;
  ChunkedImage<std::uint16_t> narrow(shape, stored);
  ChunkedImage<std::uint32_t> wide(shape, stored);
  for (std::int64_t z = 0; z < 8; ++z)
    for (std::int64_t y = 0; y < 64; ++y)
      for (std::int64_t x = 0; x < 64; ++x) {
        const auto v = static_cast<std::uint16_t>((x * 7 + y * 3 + z) % 9 == 0 ? 60000 + x : (x + y) % 5);
        *narrow.find(z, y, x) = v;
        *wide.find(z, y, x) = v;
      }
  for (const bool widened : {true, false}) {
    const fs::path file = dir.path() / (widened ? "a.h5" : "b.h5");
    h5::Writer w(file, FileKind::texture, test_provenance());
    if (widened) w.write_widened<std::uint32_t>("/phantom", narrow);
    else w.write("/phantom", wide);
    w.write("/labels", narrow);
    for (const char* path : {"/phantom", "/labels"}) {
      w.write_attribute(path, "voxel_size_um", {0.1, 0.1, 0.1});
      w.write_attribute(path, "origin_um", {0.0, 0.0, 0.0});
    }
    w.write_attribute("/phantom", "quantization", {64.0});
    w.write("/particles/body/tetrahedron", std::vector<std::int32_t>{0}, {1});
    w.write("/particles/body/barycentric", std::vector<float>(4, 0.25f), {1, 4});
    w.write("/particles/filopodia/position", std::vector<float>{}, {0, 3});
    w.write("/particles/filopodia/label", std::vector<std::uint16_t>{}, {0});
    w.commit();
  }
  const h5::Reader a(dir.path() / "a.h5", FileKind::texture), b(dir.path() / "b.h5", FileKind::texture);
  const auto pa = a.read<std::uint32_t>("/phantom"), pb = b.read<std::uint32_t>("/phantom");
  EXPECT_EQ(pa.data, pb.data);
  EXPECT_EQ(pa.data, wide.to_dense());
  EXPECT_EQ(sha256_file(dir.path() / "a.h5") == sha256_file(dir.path() / "b.h5"), true);  // the same file
}

TEST(H5Writer, ChunkedImageWritesTheFileOfItsDenseImageWithoutItsAbsentChunks) {
  // The image of ChunkedImage reads back (by our reader and by HDF5's own filters) as the dense
  // one; its absent chunks and its stored chunks of zeros are not allocated in the file.
  TempDir dir;
  const std::array<std::int64_t, 3> shape = {19, 130, 70};
  const ChunkLayout layout(shape);
  std::vector<std::uint8_t> stored(static_cast<std::size_t>(layout.chunk_count()), 0);
  layout.mark_box({3, 10, 5}, {12, 80, 66}, stored);
  ChunkedImage<std::uint16_t> image(shape, stored);
  std::vector<std::uint16_t> dense(static_cast<std::size_t>(image.size()), 0);
  std::uint64_t x = 99;
  for (std::int64_t z = 3; z <= 12; ++z)
    for (std::int64_t y = 10; y <= 80; ++y)
      for (std::int64_t i = 5; i <= 66; ++i) {
        x = x * 6364136223846793005ull + 1442695040888963407ull;
        if ((x >> 61) != 0 || (z >= 8 && y >= 64)) continue;  // one stored chunk stays zero
        const auto v = static_cast<std::uint16_t>(1 + ((x >> 33) % 300));
        *image.find(z, y, i) = v;
        dense[static_cast<std::size_t>((z * shape[1] + y) * shape[2] + i)] = v;
      }
  const std::vector<std::size_t> dims = {19, 130, 70};
  for (const bool chunked : {true, false}) {
    const fs::path file = dir.path() / (chunked ? "chunked.h5" : "dense.h5");
    h5::Writer w(file, FileKind::image, test_provenance());
    if (chunked) w.write("/image", image);
    else w.write<std::uint16_t>("/image", dense, dims);
    w.write_attribute("/image", "voxel_size_um", {1.0, 0.126, 0.126});
    w.write_attribute("/image", "origin_um", {0.0, 0.0, 0.0});
    w.commit();
  }
  for (const char* name : {"chunked.h5", "dense.h5"}) {
    EXPECT_EQ(h5::Reader(dir.path() / name, FileKind::image).read<std::uint16_t>("/image").data, dense) << name;
    EXPECT_EQ(image_read_by_hdf5(dir.path() / name), dense) << name;
  }
  auto allocated = [](const fs::path& file) {
    const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, "/image", H5P_DEFAULT);
    hsize_t n = 0;
    H5Dget_num_chunks(ds, H5S_ALL, &n);
    H5Dclose(ds);
    H5Fclose(f);
    return n;
  };
  EXPECT_EQ(allocated(dir.path() / "chunked.h5"), allocated(dir.path() / "dense.h5"));
  EXPECT_LT(allocated(dir.path() / "chunked.h5"), static_cast<hsize_t>(image.stored_chunks()));
}

TEST(Validate, SolverAttributeOfTheWrongType) {
  // A /solver group whose residual is a string (a foreign or damaged file) must be rejected with
  // a message, not read as a number.
  TempDir dir;
  const fs::path file = dir.path() / "geometry.h5";
  {
    h5::Writer w(file, FileKind::geometry, test_provenance());
    write_layout(w, FileKind::geometry);
    SolverSummary s;
    s.name = "gillespie";
    w.write_solver(s);
    w.commit();
  }
  {
    RawFile f = RawFile::open(file);
    f.remove_attribute("/solver/gillespie", "residual");
    const hid_t group = H5Gopen2(f.id(), "/solver/gillespie", H5P_DEFAULT);
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t attr = H5Acreate2(group, "residual", type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* text = "small";
    H5Awrite(attr, type, &text);
    H5Aclose(attr);
    H5Sclose(space);
    H5Tclose(type);
    H5Gclose(group);
  }
  // Validated in a child process: the current validator dereferences the missing number and
  // crashes, which must fail this test, not abort the whole test program.
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  EXPECT_EXIT(
      {
        try {
          validate_file(file, FileKind::geometry);
        } catch (const InputError& e) {
          std::fprintf(stderr, "%s\n", e.what());
          std::exit(0);
        }
        std::exit(1);
      },
      ::testing::ExitedWithCode(0), "/solver/gillespie.*residual");
}

TEST(Validate, DatasetAttributeOfTheWrongType) {
  // texture.h5:/phantom's quantization must be a float64 scalar; a string there would pass a
  // count-only check and then fail later in Reader::attribute as "missing".
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture);
  {
    RawFile f = RawFile::open(file);
    f.remove_attribute("/phantom", "quantization");
    const hid_t ds = H5Dopen2(f.id(), "/phantom", H5P_DEFAULT);
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t attr = H5Acreate2(ds, "quantization", type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* text = "64";
    H5Awrite(attr, type, &text);
    H5Aclose(attr);
    H5Sclose(space);
    H5Tclose(type);
    H5Dclose(ds);
  }
  const std::string m = input_error(file, FileKind::texture);
  EXPECT_CONTAINS(m, "/phantom");
  EXPECT_CONTAINS(m, "quantization");
}

TEST(H5Writer, SameContentsGiveByteIdenticalFiles) {
  // DESIGN.md, "Determinism": a rerun on the same inputs gives the same file, so the manifest's
  // output hash can be compared between runs (no creation times in object headers).
  TempDir a, b;
  for (FileKind kind : {FileKind::geometry, FileKind::deformation, FileKind::texture, FileKind::image}) {
    const fs::path fa = make_valid_file(a.path(), kind);
    const fs::path fb = make_valid_file(b.path(), kind);
    EXPECT_EQ(sha256_file(fa), sha256_file(fb)) << to_string(kind);
  }
}

// ---- value checks without reading back (commit) and with data kept (Reader) -----------------

namespace {
/// The message of the Error a commit() refuses with, after write_layout with `replace` written
/// instead of the layout's contents for one dataset; checks nothing is left behind.
template <class T>
std::string commit_error(FileKind kind, const std::string& path, const std::vector<T>& replace) {
  TempDir dir;
  const fs::path file = dir.path() / schema(kind).file_name;
  std::string message;
  {
    h5::Writer w(file, kind, test_provenance());
    write_layout(w, kind, kDim, false, /*skip=*/path);
    w.write<T>(path, replace, shape_of(*schema(kind).find(path), kDim));
    for (const AttributeSpec& a : schema(kind).find(path)->attributes) w.write_attribute(path, a.name, attribute_contents(a));
    try {
      w.commit();
      ADD_FAILURE() << "commit accepted " << path;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ExitCode::internal);
      EXPECT_CONTAINS(e.what(), "refusing to commit " + file.string() + ": the output does not match its schema");
      message = e.what();
    }
    EXPECT_FALSE(fs::exists(file));
  }
  EXPECT_TRUE(fs::is_empty(dir.path()));
  return message;
}

/// The InputError message of opening `file` with h5::Reader (the path that keeps the data).
std::string reader_error(const fs::path& file, FileKind kind) {
  try {
    h5::Reader r(file, kind);
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), file.string());
    return e.what();
  }
  ADD_FAILURE() << "h5::Reader accepted " << file;
  return {};
}
}  // namespace

TEST(H5Writer, CommitRefusesNonFiniteValuesOfItsOwnOutput) {
  std::vector<double> v(kDim * 3, 1.0);
  v[4] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_CONTAINS(commit_error(FileKind::deformation, "/cell/vertices", v), "dataset /cell/vertices holds NaN or infinite values");
  std::vector<float> p(kDim * 3, 1.0f);
  p[5] = -std::numeric_limits<float>::infinity();
  EXPECT_CONTAINS(commit_error(FileKind::texture, "/particles/filopodia/position", p),
                  "dataset /particles/filopodia/position holds NaN or infinite values");
}

TEST(H5Writer, CommitRefusesIndicesOutOfRangeInItsOwnOutput) {
  std::vector<std::int32_t> tets(kDim * 4, 0);
  tets[5] = static_cast<std::int32_t>(kDim);
  const std::string m = commit_error(FileKind::deformation, "/cell/tetrahedra", tets);
  EXPECT_CONTAINS(m, "dataset /cell/tetrahedra holds index 2 but n_vertices = 2");
  EXPECT_CONTAINS(m, "allowed [0, 2)");
  EXPECT_CONTAINS(commit_error(FileKind::geometry, "/filopodia/nodes/parent", std::vector<std::int32_t>{-2, 0}),
                  "dataset /filopodia/nodes/parent holds index -2 below the allowed minimum -1");
}

TEST(H5Writer, CommitRefusesAShapeThatDisagreesWithAnEarlierDataset) {
  // Structure is still checked on the re-opened file: n_vertices 3 here, 2 in /cell/vertices.
  TempDir dir;
  const fs::path file = dir.path() / "deformation.h5";
  h5::Writer w(file, FileKind::deformation, test_provenance());
  write_layout(w, FileKind::deformation, kDim, false, /*skip=*/"/cell/velocities");
  w.write<double>("/cell/velocities", std::vector<double>(9, 0.0), {3, 3});
  try {
    w.commit();
    FAIL() << "commit accepted inconsistent n_vertices";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ExitCode::internal);
    EXPECT_CONTAINS(e.what(), "dataset /cell/velocities has n_vertices = 3 along axis 0");
  }
  EXPECT_FALSE(fs::exists(file));
}

TEST(H5Reader, RefusesBadValuesWithTheMessagesOfValidate) {
  // The Reader reads uncompressed datasets whole (and keeps them): same checks, same messages.
  TempDir dir;
  const fs::path d = make_valid_file(dir.path(), FileKind::deformation);
  std::vector<std::int32_t> tets(kDim * 4, 0);
  tets[5] = static_cast<std::int32_t>(kDim);
  RawFile::open(d).overwrite<std::int32_t>("/cell/tetrahedra", tets);
  EXPECT_EQ(reader_error(d, FileKind::deformation), input_error(d, FileKind::deformation));
  EXPECT_CONTAINS(reader_error(d, FileKind::deformation), "dataset /cell/tetrahedra holds index 2 but n_vertices = 2");

  const fs::path t = make_valid_file(dir.path(), FileKind::texture);
  std::vector<float> v(kDim * 4, 0.25f);
  v[7] = std::numeric_limits<float>::quiet_NaN();
  RawFile::open(t).overwrite<float>("/particles/body/barycentric", v);
  EXPECT_EQ(reader_error(t, FileKind::texture), input_error(t, FileKind::texture));
  EXPECT_CONTAINS(reader_error(t, FileKind::texture), "dataset /particles/body/barycentric holds NaN or infinite values");
}

TEST(H5Reader, TruncatedTextureFileIsRefused) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture, 3, /*dim=*/40);
  fs::resize_file(file, fs::file_size(file) * 9 / 10);
  const std::string m = reader_error(file, FileKind::texture);
  EXPECT_TRUE(m.find("truncated") != std::string::npos || m.find("corrupt") != std::string::npos) << m;
}

TEST(H5Reader, CorruptImageChunkIsRefused) {
  // Damaged deflate data inside a chunk of a compressed image: the slab-wise scan reports it.
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  constexpr std::size_t nz = 4, ny = 64, nx = 64;
  std::vector<std::uint16_t> image(nz * ny * nx);
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = static_cast<std::uint16_t>((i * 7919) % 4099);
  {
    h5::Writer w(file, FileKind::image, test_provenance());
    w.write<std::uint16_t>("/image", image, {nz, ny, nx});
    w.write_attribute("/image", "voxel_size_um", {1.0, 0.126, 0.126});
    w.write_attribute("/image", "origin_um", {0.0, 0.0, 0.0});
    w.commit();
  }
  haddr_t address = 0;
  hsize_t size = 0;
  {
    RawFile f = RawFile::open(file);
    const hid_t ds = H5Dopen2(f.id(), "/image", H5P_DEFAULT);
    const hsize_t offset[3] = {2, 0, 0};
    unsigned mask = 0;
    ASSERT_GE(H5Dget_chunk_info_by_coord(ds, offset, &mask, &address, &size), 0);
    H5Dclose(ds);
  }
  ASSERT_GT(size, 64u);
  {
    std::fstream out(file, std::ios::in | std::ios::out | std::ios::binary);
    out.seekp(static_cast<std::streamoff>(address + size / 2));
    const std::string garbage(32, '\xA5');
    out.write(garbage.data(), static_cast<std::streamsize>(garbage.size()));
  }
  EXPECT_CONTAINS(input_error(file, FileKind::image), "dataset /image cannot be read: the file is truncated or corrupt");
  EXPECT_CONTAINS(reader_error(file, FileKind::image), "dataset /image cannot be read");
}

TEST(H5Reader, KeptDatasetsReadTheSameOnceAndAgain) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture);
  h5::Reader r(file, FileKind::texture);
  const DatasetSpec& pos = *schema(FileKind::texture).find("/particles/filopodia/position");
  for (int i = 0; i < 2; ++i) {  // first from what validation kept, then from the file
    const auto a = r.read<float>(pos.path);
    EXPECT_EQ(a.shape, shape_of(pos, kDim));
    EXPECT_EQ(a.data, contents<float>(pos, kDim));
  }
  const DatasetSpec& phantom = *schema(FileKind::texture).find("/phantom");
  EXPECT_EQ(r.read<std::uint32_t>(phantom.path).data, contents<std::uint32_t>(phantom, kDim));
}

TEST(Validate, RangeOfALargeImageSpansItsSlabs) {
  // More than one 4 MiB slab: the minimum sits in the first slice, the maximum in the last.
  TempDir dir;
  const fs::path file = dir.path() / "image.h5";
  constexpr std::size_t nz = 40, ny = 256, nx = 256;
  std::vector<std::uint16_t> image(nz * ny * nx, 7);
  image[3] = 2;
  image[image.size() - 2] = 60000;
  {
    h5::Writer w(file, FileKind::image, test_provenance());
    w.write<std::uint16_t>("/image", image, {nz, ny, nx});
    w.write_attribute("/image", "voxel_size_um", {1.0, 0.126, 0.126});
    w.write_attribute("/image", "origin_um", {0.0, 0.0, 0.0});
    w.commit();
  }
  const FileSummary s = validate_file(file, FileKind::image);
  ASSERT_EQ(s.datasets.size(), 1u);
  EXPECT_EQ(*s.datasets[0].min, 2.0);
  EXPECT_EQ(*s.datasets[0].max, 60000.0);
}

TEST(H5Reader, ACallerThatReadsSomeDatasetsGetsThemCheckedAndNotTheOthers) {
  TempDir dir;
  const fs::path file = make_valid_file(dir.path(), FileKind::texture);
  std::vector<float> v(kDim * 3, 1.0f);
  v[0] = std::numeric_limits<float>::infinity();
  RawFile::open(file).overwrite<float>("/particles/filopodia/position", v);
  // The microscope reads /phantom only: bad particle values cannot reach its output.
  h5::Reader r(file, FileKind::texture, {"/phantom"});
  const DatasetSpec& phantom = *schema(FileKind::texture).find("/phantom");
  EXPECT_EQ(r.read<std::uint32_t>(phantom.path).data, contents<std::uint32_t>(phantom, kDim));
  EXPECT_THROW(r.read<float>("/particles/filopodia/position"), std::logic_error);  // its values were not checked
  // A caller that reads the particles gets the error, and so does one that reads everything.
  try {
    h5::Reader bad(file, FileKind::texture, {"/phantom", "/particles/filopodia/position"});
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "dataset /particles/filopodia/position holds NaN or infinite values");
  }
  EXPECT_CONTAINS(input_error(file, FileKind::texture), "dataset /particles/filopodia/position holds NaN or infinite values");
  // The structure of the unread datasets is still checked.
  fs::create_directories(dir.path() / "other");
  const fs::path other = make_valid_file(dir.path() / "other", FileKind::texture);
  RawFile::open(other).remove("/particles/filopodia/position");
  try {
    h5::Reader missing(other, FileKind::texture, {"/phantom"});
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "dataset /particles/filopodia/position is missing");
  }
}

namespace {

/// A texture.h5 with images of `shape` (a bright blob in one corner, zeros elsewhere) and, unless
/// `carriers_in` is given, its own body particle carriers; with it, links to that file's.
void write_texture_file(const fs::path& file, const std::array<std::size_t, 3>& shape,
                        const std::optional<fs::path>& carriers_in = std::nullopt,
                        const std::vector<std::int32_t>& tet = {0, 1, 2},
                        const std::vector<float>& barycentric = std::vector<float>(12, 0.25f)) {
  h5::Writer w(file, FileKind::texture, test_provenance());
  const std::vector<std::size_t> dims(shape.begin(), shape.end());
  std::vector<std::uint32_t> phantom(shape[0] * shape[1] * shape[2], 0);
  for (std::size_t z = 0; z < 3; ++z)
    for (std::size_t y = 0; y < 5; ++y)
      for (std::size_t x = 0; x < 4; ++x) phantom[(z * shape[1] + y) * shape[2] + x] = static_cast<std::uint32_t>(1 + z + y + x);
  std::vector<std::uint16_t> labels(phantom.begin(), phantom.end());
  for (const char* path : {"/phantom", "/labels"}) {
    if (std::string(path) == "/phantom") w.write(path, phantom, dims);
    else w.write(path, labels, dims);
    w.write_attribute(path, "voxel_size_um", {0.1, 0.1, 0.1});
    w.write_attribute(path, "origin_um", {0.0, 0.0, 0.0});
  }
  w.write_attribute("/phantom", "quantization", {64.0});
  if (carriers_in) {
    w.link("/particles/body/tetrahedron", *carriers_in);
    w.link("/particles/body/barycentric", *carriers_in);
  } else {
    w.write("/particles/body/tetrahedron", tet, {tet.size()});
    w.write("/particles/body/barycentric", barycentric, {tet.size(), 4});
  }
  w.write("/particles/filopodia/position", std::vector<float>{}, {0, 3});
  w.write("/particles/filopodia/label", std::vector<std::uint16_t>{}, {0});
  w.commit();
}

}  // namespace

TEST(H5Writer, CompressedImagesRoundTripAndTheirAllZeroChunksAreNotStored) {
  TempDir dir;
  // Extents that are not multiples of the 8 × 64 × 64 chunk: edge chunks are stored whole.
  const std::array<std::size_t, 3> shape = {21, 130, 70};
  write_texture_file(dir.path() / "texture.h5", shape);
  const h5::Reader r(dir.path() / "texture.h5", FileKind::texture);
  const auto phantom = r.read<std::uint32_t>("/phantom");
  ASSERT_EQ(phantom.shape, (std::vector<std::size_t>{21, 130, 70}));
  for (std::size_t z = 0; z < shape[0]; ++z)
    for (std::size_t y = 0; y < shape[1]; ++y)
      for (std::size_t x = 0; x < shape[2]; ++x) {
        const std::uint32_t expected = z < 3 && y < 5 && x < 4 ? static_cast<std::uint32_t>(1 + z + y + x) : 0;
        ASSERT_EQ(phantom.data[(z * shape[1] + y) * shape[2] + x], expected) << z << " " << y << " " << x;
      }
  // One of the 3 × 3 × 2 chunks holds the blob; the other 17 are not allocated.
  const hid_t file = H5Fopen((dir.path() / "texture.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t ds = H5Dopen2(file, "/phantom", H5P_DEFAULT);
  hsize_t allocated = 0;
  const hid_t space = H5Dget_space(ds);
  H5Dget_num_chunks(ds, space, &allocated);
  EXPECT_EQ(allocated, 1u);
  H5Sclose(space);
  H5Dclose(ds);
  H5Fclose(file);
}

TEST(H5Writer, LinkedCarriersAreReadThroughTheLinkAndAMissingTargetIsNamed) {
  TempDir dir;
  fs::create_directories(dir.path() / "0000");
  fs::create_directories(dir.path() / "0001");
  write_texture_file(dir.path() / "0000" / "texture.h5", {4, 6, 5});
  write_texture_file(dir.path() / "0001" / "texture.h5", {4, 6, 5}, fs::path("../0000/texture.h5"));
  {
    const h5::Reader r(dir.path() / "0001" / "texture.h5", FileKind::texture,
                       {"/particles/body/tetrahedron", "/particles/body/barycentric"});
    EXPECT_EQ(r.read<std::int32_t>("/particles/body/tetrahedron").data, (std::vector<std::int32_t>{0, 1, 2}));
    EXPECT_EQ(r.read<float>("/particles/body/barycentric").data, std::vector<float>(12, 0.25f));
    EXPECT_EQ(r.link_target("/particles/body/barycentric"), dir.path() / "0001" / "../0000/texture.h5");
  }
  fs::remove(dir.path() / "0000" / "texture.h5");
  EXPECT_CONTAINS(input_error(dir.path() / "0001" / "texture.h5", FileKind::texture),
                  "dataset /particles/body/tetrahedron is a link to /particles/body/tetrahedron in ../0000/texture.h5 "
                  "(relative to this file's folder), which cannot be opened");
}

TEST(H5Reader, SmallFilesAreReadWholeButNotTheTargetsOfTheirLinks) {
  TempDir dir;
  write_texture_file(dir.path() / "carriers.h5", {4, 8, 8});
  write_texture_file(dir.path() / "texture.h5", {4, 8, 8}, dir.path() / "carriers.h5");
  auto driver_of_file_of = [](hid_t object) {
    const hid_t file = H5Iget_file_id(object), fapl = H5Fget_access_plist(file);
    const hid_t driver = H5Pget_driver(fapl);
    H5Pclose(fapl);
    H5Fclose(file);
    return driver;
  };
  // A small file without links: read whole (the core driver), one read instead of one per block.
  const h5::detail::Handle plain = h5::detail::open_read_only(dir.path() / "carriers.h5");
  ASSERT_TRUE(plain.valid());
  EXPECT_EQ(driver_of_file_of(plain.get()), H5FD_CORE);
  // HDF5 would open a link's target with the driver of the file holding the link, reading it
  // whole however large: a file with external links is opened as a large one is.
  const h5::detail::Handle linking = h5::detail::open_read_only(dir.path() / "texture.h5");
  ASSERT_TRUE(linking.valid());
  EXPECT_NE(driver_of_file_of(linking.get()), H5FD_CORE);
  const h5::detail::Handle target(H5Dopen2(linking.get(), "/particles/body/tetrahedron", H5P_DEFAULT), H5Dclose);
  ASSERT_TRUE(target.valid());
  EXPECT_NE(driver_of_file_of(target.get()), H5FD_CORE);
  // Both read as before.
  const h5::Reader r(dir.path() / "texture.h5", FileKind::texture);
  EXPECT_EQ(r.read<std::int32_t>("/particles/body/tetrahedron").data, (std::vector<std::int32_t>{0, 1, 2}));
}

// Large uncompressed datasets are mapped from the file, not copied: a view of them has the values
// read<T>() gives, through an external link too, outlives its Reader, and a bad value in them is
// still found by validation. Small ones are read.
TEST(H5Reader, ViewsOfLargeUncompressedDatasetsAreTheFilesValuesAndOutliveTheReader) {
  TempDir dir;
  fs::create_directories(dir.path() / "0000");
  fs::create_directories(dir.path() / "0001");
  constexpr std::size_t kParticles = 300000;  // barycentric 4.8 MB (mapped), tetrahedron 1.2 MB (read)
  static_assert(16 * kParticles >= h5::detail::kMinMappedBytes && 4 * kParticles < h5::detail::kMinMappedBytes);
  std::vector<std::int32_t> tet(kParticles);
  std::vector<float> barycentric(4 * kParticles);
  for (std::size_t i = 0; i < kParticles; ++i) {
    tet[i] = static_cast<std::int32_t>(i % 7);
    for (std::size_t k = 0; k < 4; ++k) barycentric[4 * i + k] = static_cast<float>((i + k) % 5) / 10.0f;
  }
  write_texture_file(dir.path() / "0000" / "texture.h5", {4, 6, 5}, std::nullopt, tet, barycentric);
  write_texture_file(dir.path() / "0001" / "texture.h5", {4, 6, 5}, fs::path("../0000/texture.h5"));
  const std::vector<std::string> carriers = {"/particles/body/tetrahedron", "/particles/body/barycentric"};
  for (const char* step : {"0000", "0001"}) {
    std::optional<h5::View<float>> b;
    std::optional<h5::View<std::int32_t>> t;
    {
      const h5::Reader r(dir.path() / step / "texture.h5", FileKind::texture, carriers);
      b = r.view<float>("/particles/body/barycentric");
      t = r.view<std::int32_t>("/particles/body/tetrahedron");
      EXPECT_EQ(r.read<float>("/particles/body/barycentric").data, barycentric);  // read again from the file
    }
    EXPECT_EQ(b->shape, (std::vector<std::size_t>{kParticles, 4}));
    EXPECT_TRUE(std::ranges::equal(b->values, barycentric)) << step;
    EXPECT_TRUE(std::ranges::equal(t->values, tet)) << step;
    // Mapped: step 0's file is in this process's mappings while the view lives, and the writer
    // put the large dataset on a page boundary (unaligned values are read instead).
    {
      const hid_t file = H5Fopen((dir.path() / "0000" / "texture.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
      const hid_t ds = H5Dopen2(file, "/particles/body/barycentric", H5P_DEFAULT);
      EXPECT_EQ(H5Dget_offset(ds) % h5::detail::kMappedAlignment, 0u);
      H5Dclose(ds);
      H5Fclose(file);
    }
    std::ifstream maps("/proc/self/maps");
    const std::string all((std::istreambuf_iterator<char>(maps)), std::istreambuf_iterator<char>());
    EXPECT_NE(all.find("0000/texture.h5"), std::string::npos) << step;
  }
  // A NaN written into the mapped dataset's bytes is found, as when it was read.
  {
    const hid_t file = H5Fopen((dir.path() / "0000" / "texture.h5").c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(file, "/particles/body/barycentric", H5P_DEFAULT);
    barycentric[12345] = std::numeric_limits<float>::quiet_NaN();
    H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, barycentric.data());
    H5Dclose(ds);
    H5Fclose(file);
  }
  try {
    const h5::Reader r(dir.path() / "0001" / "texture.h5", FileKind::texture, carriers);  // maps them
    FAIL() << "a NaN carrier was accepted";
  } catch (const InputError& e) {
    EXPECT_CONTAINS(e.what(), "dataset /particles/body/barycentric holds NaN or infinite values");
  }
}

namespace {
/// A 3-D uint16 dataset "/d" of `shape` in a new file, chunked `chunk`, written by HDF5's own
/// filter pipeline (`shuffle` then deflate level 4) with H5Dwrite; `fill` a user fill value.
void write_with_hdf5_filters(const fs::path& file, const std::vector<std::uint16_t>& values,
                             const std::array<hsize_t, 3>& shape, const std::array<hsize_t, 3>& chunk, bool shuffle,
                             std::optional<std::uint16_t> fill = std::nullopt) {
  const hid_t f = H5Fcreate(file.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t space = H5Screate_simple(3, shape.data(), nullptr);
  const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  H5Pset_chunk(dcpl, 3, chunk.data());
  if (shuffle) H5Pset_shuffle(dcpl);
  H5Pset_deflate(dcpl, 4);
  if (fill) H5Pset_fill_value(dcpl, H5T_NATIVE_UINT16, &*fill);
  const hid_t ds = H5Dcreate2(f, "/d", H5T_NATIVE_UINT16, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  H5Dwrite(ds, H5T_NATIVE_UINT16, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
  H5Dclose(ds);
  H5Pclose(dcpl);
  H5Sclose(space);
  H5Fclose(f);
}
}  // namespace

TEST(H5Reader, ChunksWrittenByHdf5sOwnShuffleAndDeflateDecodeToTheSameValuesAsH5Dread) {
  TempDir dir;
  const std::array<hsize_t, 3> shape = {9, 11, 13}, chunk = {4, 5, 6};  // edge chunks on every axis
  std::vector<std::uint16_t> values(9 * 11 * 13, 0);
  for (std::size_t i = 0; i < values.size(); ++i)
    if ((i / 13) % 3 != 0) values[i] = static_cast<std::uint16_t>((i * 2654435761u) >> 16);  // some zero rows
  const fs::path file = dir.path() / "d.h5";
  write_with_hdf5_filters(file, values, shape, chunk, true);
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t ds = H5Dopen2(f, "/d", H5P_DEFAULT);
  std::vector<std::uint16_t> decoded(values.size(), 7);
  const std::optional<bool> ok = h5::detail::read_shuffled_deflate_chunks<std::uint16_t, std::uint16_t>(ds, decoded.data());
  ASSERT_TRUE(ok.has_value());
  EXPECT_TRUE(*ok);
  EXPECT_EQ(decoded, values);
  // Decoded straight into floats, by the decoder and by read_all_as_float, which an image reader uses.
  const std::vector<float> expected(values.begin(), values.end());
  std::vector<float> as_float(values.size(), 7.0f), via_read_all(values.size(), 7.0f);
  EXPECT_EQ((h5::detail::read_shuffled_deflate_chunks<std::uint16_t, float>(ds, as_float.data())), std::optional<bool>(true));
  EXPECT_EQ(as_float, expected);
  EXPECT_TRUE(h5::detail::read_all_as_float(ds, Dtype::uint16, via_read_all.data()));
  EXPECT_EQ(via_read_all, expected);
  // A wrong file type is not decoded here (H5Dread converts it).
  std::vector<std::uint32_t> wide(values.size());
  EXPECT_FALSE((h5::detail::read_shuffled_deflate_chunks<std::uint32_t, std::uint32_t>(ds, wide.data()).has_value()));
  H5Dclose(ds);
  H5Fclose(f);
}

TEST(H5Reader, OtherPipelinesAndNonZeroFillValuesAreLeftToH5DreadAndACorruptChunkIsReported) {
  TempDir dir;
  const std::array<hsize_t, 3> shape = {4, 6, 8}, chunk = {2, 3, 4};
  std::vector<std::uint16_t> values(4 * 6 * 8);
  for (std::size_t i = 0; i < values.size(); ++i) values[i] = static_cast<std::uint16_t>(i);
  auto decode = [&](const fs::path& file) {
    const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, "/d", H5P_DEFAULT);
    std::vector<std::uint16_t> out(values.size());
    const std::optional<bool> r = h5::detail::read_shuffled_deflate_chunks<std::uint16_t, std::uint16_t>(ds, out.data());
    H5Dclose(ds);
    H5Fclose(f);
    return r;
  };
  write_with_hdf5_filters(dir.path() / "deflate-only.h5", values, shape, chunk, false);
  EXPECT_FALSE(decode(dir.path() / "deflate-only.h5").has_value());
  write_with_hdf5_filters(dir.path() / "fill.h5", values, shape, chunk, true, std::uint16_t{5});
  EXPECT_FALSE(decode(dir.path() / "fill.h5").has_value());
  // One chunk replaced by bytes that are not a zlib stream.
  const fs::path bad = dir.path() / "bad.h5";
  write_with_hdf5_filters(bad, values, shape, chunk, true);
  {
    const hid_t f = H5Fopen(bad.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, "/d", H5P_DEFAULT);
    const hsize_t origin[3] = {2, 3, 4};
    const std::vector<unsigned char> garbage(40, 0xAB);
    ASSERT_GE(H5Dwrite_chunk(ds, H5P_DEFAULT, 0, origin, garbage.size(), garbage.data()), 0);
    H5Dclose(ds);
    H5Fclose(f);
  }
  const std::optional<bool> r = decode(bad);
  ASSERT_TRUE(r.has_value());
  EXPECT_FALSE(*r);
}
