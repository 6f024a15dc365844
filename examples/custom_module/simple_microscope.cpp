// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-example-microscope: a deliberately simple replacement for filogen-microscope, written
// only against the documented module contract (README "Module contract") and the layouts of
// schemas/texture.toml, schemas/image.toml and schemas/provenance.toml. It uses nothing of
// filogen's own code: plain HDF5 C API, libtiff and the C++ standard library.
//
// The "optics": phantom intensity I = quantization * count, blurred by a separable Gaussian
// (sigma 0.15 um lateral, 0.5 um axial), summed over z-slabs to a ~1 um axial grid, scaled so the
// brightest voxel of the frame reads 4000 ADU above a 100 ADU offset, rounded. No noise.
#include <hdf5.h>
#include <tiffio.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace fs = std::filesystem;

namespace {

constexpr const char* kModule = "simple-microscope (example)";
constexpr const char* kVersion = "1.0";
constexpr double kSigmaXyUm = 0.15, kSigmaZUm = 0.5, kOutVoxelZUm = 1.0;
constexpr double kOffsetAdu = 100.0, kFullScaleAdu = 4000.0;

struct Failure : std::runtime_error {
  int code;
  Failure(int c, const std::string& what) : std::runtime_error(what), code(c) {}
};

// ---- SHA-256 (FIPS 180-4) of a file, for the params_sha256 attribute ----------------------
std::string sha256_file(const fs::path& path) {
  static const uint32_t k[64] = {
      0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
      0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
      0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
      0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
      0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
      0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
      0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
      0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Failure(3, path.string() + ": cannot be read");
  std::vector<unsigned char> msg((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const uint64_t bits = uint64_t(msg.size()) * 8;
  msg.push_back(0x80);
  while (msg.size() % 64 != 56) msg.push_back(0);
  for (int i = 7; i >= 0; --i) msg.push_back(static_cast<unsigned char>(bits >> (8 * i)));
  uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
  auto rotr = [](uint32_t x, int n) { return (x >> n) | (x << (32 - n)); };
  for (std::size_t off = 0; off < msg.size(); off += 64) {
    uint32_t w[64];
    for (int i = 0; i < 16; ++i)
      w[i] = uint32_t(msg[off + 4 * i]) << 24 | uint32_t(msg[off + 4 * i + 1]) << 16 |
             uint32_t(msg[off + 4 * i + 2]) << 8 | uint32_t(msg[off + 4 * i + 3]);
    for (int i = 16; i < 64; ++i) {
      const uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
      const uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
      w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
    for (int i = 0; i < 64; ++i) {
      const uint32_t t1 = hh + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i];
      const uint32_t t2 = (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
      hh = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
  }
  char hex[65];
  for (int i = 0; i < 8; ++i) std::snprintf(hex + 8 * i, 9, "%08x", h[i]);
  return std::string(hex, 64);
}

// ---- HDF5 helpers ---------------------------------------------------------------------------
void check(herr_t status, const std::string& what, int code = 3) {
  if (status < 0) throw Failure(code, what);
}

std::vector<double> read_double_attribute(hid_t object, const char* name, std::size_t n, const std::string& where) {
  if (H5Aexists(object, name) <= 0) throw Failure(3, where + ": attribute " + name + " missing");
  const hid_t a = H5Aopen(object, name, H5P_DEFAULT);
  const hid_t space = H5Aget_space(a);
  const hssize_t count = H5Sget_simple_extent_npoints(space);
  H5Sclose(space);
  if (count != hssize_t(n)) {
    H5Aclose(a);
    throw Failure(3, where + ": attribute " + name + " has the wrong size");
  }
  std::vector<double> v(n);
  const herr_t st = H5Aread(a, H5T_NATIVE_DOUBLE, v.data());
  H5Aclose(a);
  check(st, where + ": cannot read attribute " + name);
  return v;
}

void write_attr_double(hid_t object, const char* name, const std::vector<double>& v, bool scalar) {
  const hsize_t n = v.size();
  const hid_t space = scalar ? H5Screate(H5S_SCALAR) : H5Screate_simple(1, &n, nullptr);
  const hid_t a = H5Acreate2(object, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(a, H5T_NATIVE_DOUBLE, v.data()), std::string("writing attribute ") + name, 4);
  H5Aclose(a);
  H5Sclose(space);
}

void write_attr_int64(hid_t object, const char* name, int64_t v) {
  const hid_t space = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(object, name, H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(a, H5T_NATIVE_INT64, &v), std::string("writing attribute ") + name, 4);
  H5Aclose(a);
  H5Sclose(space);
}

void write_attr_string(hid_t object, const char* name, const std::string& v) {
  const hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, v.size() + 1);
  H5Tset_strpad(type, H5T_STR_NULLTERM);
  H5Tset_cset(type, H5T_CSET_UTF8);
  const hid_t space = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(object, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  check(H5Awrite(a, type, v.c_str()), std::string("writing attribute ") + name, 4);
  H5Aclose(a);
  H5Sclose(space);
  H5Tclose(type);
}

struct Volume {
  std::size_t nz = 0, ny = 0, nx = 0;
  std::vector<double> v;  // [z][y][x]
  std::array<double, 3> voxel{}, origin{};
  double& at(std::size_t z, std::size_t y, std::size_t x) { return v[(z * ny + y) * nx + x]; }
};

struct Texture {
  Volume intensity;
  double time_s = 0, delta_t_s = 0;
};

Texture read_texture(const fs::path& path) {
  const std::string where = path.string();
  if (!fs::exists(path)) throw Failure(3, where + ": no such file");
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) throw Failure(3, where + ": not an HDF5 file");
  Texture t;
  try {
    t.time_s = read_double_attribute(f, "time_s", 1, where)[0];
    t.delta_t_s = read_double_attribute(f, "delta_t_s", 1, where)[0];
    if (H5Lexists(f, "phantom", H5P_DEFAULT) <= 0) throw Failure(3, where + ": dataset /phantom missing");
    const hid_t d = H5Dopen2(f, "/phantom", H5P_DEFAULT);
    const hid_t space = H5Dget_space(d);
    hsize_t dims[3] = {0, 0, 0};
    if (H5Sget_simple_extent_ndims(space) != 3) throw Failure(3, where + ": /phantom is not 3-D");
    H5Sget_simple_extent_dims(space, dims, nullptr);
    H5Sclose(space);
    Volume& vol = t.intensity;
    vol.nz = dims[0], vol.ny = dims[1], vol.nx = dims[2];
    std::vector<uint32_t> counts(vol.nz * vol.ny * vol.nx);
    check(H5Dread(d, H5T_NATIVE_UINT32, H5S_ALL, H5S_ALL, H5P_DEFAULT, counts.data()), where + ": cannot read /phantom");
    const auto vs = read_double_attribute(d, "voxel_size_um", 3, where + ":/phantom");
    const auto org = read_double_attribute(d, "origin_um", 3, where + ":/phantom");
    const double q = read_double_attribute(d, "quantization", 1, where + ":/phantom")[0];
    H5Dclose(d);
    std::copy(vs.begin(), vs.end(), vol.voxel.begin());
    std::copy(org.begin(), org.end(), vol.origin.begin());
    vol.v.resize(counts.size());
    for (std::size_t i = 0; i < counts.size(); ++i) vol.v[i] = q * counts[i];
  } catch (...) {
    H5Fclose(f);
    throw;
  }
  H5Fclose(f);
  return t;
}

// ---- the "optics" -----------------------------------------------------------------------------
/// Blurs along one axis (0 z, 1 y, 2 x) with a normalized Gaussian of sigma_vox voxels.
void blur_axis(Volume& vol, int axis, double sigma_vox) {
  if (sigma_vox < 1e-3) return;
  const int r = std::max(1, int(std::ceil(3.0 * sigma_vox)));
  std::vector<double> kernel(2 * r + 1);
  double sum = 0;
  for (int i = -r; i <= r; ++i) sum += kernel[i + r] = std::exp(-0.5 * i * i / (sigma_vox * sigma_vox));
  for (auto& k : kernel) k /= sum;
  const std::size_t n[3] = {vol.nz, vol.ny, vol.nx};
  const std::size_t stride[3] = {vol.ny * vol.nx, vol.nx, 1};
  const std::size_t len = n[axis];
  std::vector<double> line(len);
  for (std::size_t base = 0; base < vol.v.size(); ++base) {
    // visit every line once: base is a line start when its coordinate along axis is 0
    if ((base / stride[axis]) % len != 0) continue;
    for (std::size_t i = 0; i < len; ++i) line[i] = vol.v[base + i * stride[axis]];
    for (std::size_t i = 0; i < len; ++i) {
      double acc = 0;
      for (int j = -r; j <= r; ++j) {
        const long idx = long(i) + j;
        if (idx >= 0 && idx < long(len)) acc += kernel[j + r] * line[idx];  // zero outside
      }
      vol.v[base + i * stride[axis]] = acc;
    }
  }
}

Volume image_of(Volume phantom) {
  blur_axis(phantom, 0, kSigmaZUm / phantom.voxel[0]);
  blur_axis(phantom, 1, kSigmaXyUm / phantom.voxel[1]);
  blur_axis(phantom, 2, kSigmaXyUm / phantom.voxel[2]);
  // Sum slabs of f phantom slices into one output slice of ~kOutVoxelZUm.
  const std::size_t f = std::max<std::size_t>(1, std::size_t(std::lround(kOutVoxelZUm / phantom.voxel[0])));
  Volume out;
  out.nz = (phantom.nz + f - 1) / f, out.ny = phantom.ny, out.nx = phantom.nx;
  out.v.assign(out.nz * out.ny * out.nx, 0.0);
  out.voxel = {f * phantom.voxel[0], phantom.voxel[1], phantom.voxel[2]};
  out.origin = {phantom.origin[0] + 0.5 * double(f - 1) * phantom.voxel[0], phantom.origin[1], phantom.origin[2]};
  for (std::size_t z = 0; z < phantom.nz; ++z)
    for (std::size_t y = 0; y < phantom.ny; ++y)
      for (std::size_t x = 0; x < phantom.nx; ++x) out.at(z / f, y, x) += phantom.at(z, y, x);
  return out;
}

std::vector<uint16_t> to_adu(const Volume& img) {
  const double peak = img.v.empty() ? 0.0 : *std::max_element(img.v.begin(), img.v.end());
  const double gain = peak > 0 ? kFullScaleAdu / peak : 0.0;
  std::vector<uint16_t> adu(img.v.size());
  for (std::size_t i = 0; i < adu.size(); ++i)
    adu[i] = uint16_t(std::clamp(std::lround(kOffsetAdu + gain * img.v[i]), 0L, 65535L));
  return adu;
}

// ---- outputs, each written to X.tmp and renamed ------------------------------------------------
void write_image(const fs::path& out, const Volume& img, const std::vector<uint16_t>& adu, int64_t step,
                 const Texture& tex, const std::string& params_sha) {
  const fs::path tmp = out.string() + ".tmp";
  const hid_t f = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0) throw Failure(4, tmp.string() + ": cannot be created");
  write_attr_int64(f, "schema_version", 1);
  write_attr_string(f, "schema", "image");
  write_attr_string(f, "module", kModule);
  write_attr_string(f, "module_version", kVersion);
  write_attr_int64(f, "step", step);
  write_attr_double(f, "time_s", {tex.time_s}, true);
  write_attr_double(f, "delta_t_s", {tex.delta_t_s}, true);
  write_attr_string(f, "params_sha256", params_sha);

  const hsize_t dims[3] = {img.nz, img.ny, img.nx};
  const hid_t space = H5Screate_simple(3, dims, nullptr);
  const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
  const hsize_t chunk[3] = {1, img.ny, img.nx};  // one chunk per z-slice, deflated
  H5Pset_chunk(dcpl, 3, chunk);
  H5Pset_shuffle(dcpl);
  H5Pset_deflate(dcpl, 1);
  const hid_t d = H5Dcreate2(f, "/image", H5T_STD_U16LE, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  check(H5Dwrite(d, H5T_NATIVE_UINT16, H5S_ALL, H5S_ALL, H5P_DEFAULT, adu.data()), "writing /image", 4);
  write_attr_double(d, "voxel_size_um", {img.voxel.begin(), img.voxel.end()}, false);
  write_attr_double(d, "origin_um", {img.origin.begin(), img.origin.end()}, false);
  H5Dclose(d);
  H5Pclose(dcpl);
  H5Sclose(space);
  check(H5Fclose(f), tmp.string() + ": cannot be closed", 4);
  fs::rename(tmp, out);
}

void write_tiff(const fs::path& out, const Volume& img, const std::vector<uint16_t>& adu) {
  if (out.has_parent_path()) fs::create_directories(out.parent_path());
  const fs::path tmp = out.string() + ".tmp";
  TIFF* t = TIFFOpen(tmp.c_str(), "w");
  if (!t) throw Failure(4, tmp.string() + ": cannot be created");
  const std::string desc = "ImageJ=1.11a\nimages=" + std::to_string(img.nz) + "\nslices=" + std::to_string(img.nz) +
                           "\nunit=micron\nspacing=" + std::to_string(img.voxel[0]) + "\n";
  for (std::size_t z = 0; z < img.nz; ++z) {
    TIFFSetField(t, TIFFTAG_IMAGEWIDTH, uint32_t(img.nx));
    TIFFSetField(t, TIFFTAG_IMAGELENGTH, uint32_t(img.ny));
    TIFFSetField(t, TIFFTAG_BITSPERSAMPLE, 16);
    TIFFSetField(t, TIFFTAG_SAMPLESPERPIXEL, 1);
    TIFFSetField(t, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
    TIFFSetField(t, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
    TIFFSetField(t, TIFFTAG_ROWSPERSTRIP, uint32_t(img.ny));
    TIFFSetField(t, TIFFTAG_RESOLUTIONUNIT, RESUNIT_NONE);
    TIFFSetField(t, TIFFTAG_XRESOLUTION, float(1.0 / img.voxel[2]));
    TIFFSetField(t, TIFFTAG_YRESOLUTION, float(1.0 / img.voxel[1]));
    if (z == 0) TIFFSetField(t, TIFFTAG_IMAGEDESCRIPTION, desc.c_str());
    TIFFSetField(t, TIFFTAG_SUBFILETYPE, FILETYPE_PAGE);
    const uint16_t* slice = adu.data() + z * img.ny * img.nx;
    if (TIFFWriteEncodedStrip(t, 0, const_cast<uint16_t*>(slice), tmsize_t(img.ny * img.nx * 2)) < 0) {
      TIFFClose(t);
      throw Failure(4, tmp.string() + ": write failed");
    }
    TIFFWriteDirectory(t);
  }
  TIFFClose(t);
  fs::rename(tmp, out);
}

const char* kUsage =
    "filogen-example-microscope: a simple microscope (Gaussian blur, axial binning, no noise)\n"
    "written against filogen's documented module contract only.\n\n"
    "usage: filogen-example-microscope --params P --step N [--init] --texture SN/texture.h5\n"
    "                                  --out SN/image.h5 [--tiff FILE.tif] [--cache-dir DIR]\n"
    "                                  [--log-level LEVEL]\n\n"
    "  --params     resolved parameter file (only its SHA-256 is used)\n"
    "  --step       global step to produce\n"
    "  --init       accepted (step 0); changes nothing\n"
    "  --texture    input texture.h5 (its /phantom is imaged)\n"
    "  --out        output image.h5, written atomically\n"
    "  --tiff       also write the frame as a multi-page 16-bit TIFF\n"
    "  --cache-dir, --log-level   accepted and ignored\n";

}  // namespace

int main(int argc, char** argv) {
  std::string params, texture, out, tiff;
  long long step = -1;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw Failure(2, a + " needs a value");
        return argv[++i];
      };
      if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else if (a == "--init") {
      } else if (a == "--params") params = value();
      else if (a == "--step") {
        const std::string s = value();
        char* end = nullptr;
        step = std::strtoll(s.c_str(), &end, 10);
        if (s.empty() || *end || step < 0) throw Failure(2, "--step: not a non-negative integer: " + s);
      } else if (a == "--texture") texture = value();
      else if (a == "--out") out = value();
      else if (a == "--tiff") tiff = value();
      else if (a == "--cache-dir" || a == "--log-level") value();
      else throw Failure(2, "unknown argument " + a + " (see --help)");
    }
    if (params.empty() || texture.empty() || out.empty() || step < 0)
      throw Failure(2, "--params, --step, --texture and --out are required (see --help)");
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported by us, once

    const std::string sha = sha256_file(params);
    const Texture tex = read_texture(texture);
    const Volume img = image_of(tex.intensity);
    const std::vector<uint16_t> adu = to_adu(img);
    write_image(out, img, adu, step, tex, sha);
    if (!tiff.empty()) write_tiff(tiff, img, adu);
    std::fprintf(stderr, "%s: step %lld, %zux%zux%zu image written to %s\n", kModule, step, img.nz, img.ny, img.nx,
                 out.c_str());
    return 0;
  } catch (const Failure& e) {
    std::fprintf(stderr, "filogen-example-microscope: error: %s\n", e.what());
    return e.code;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "filogen-example-microscope: error: %s\n", e.what());
    return 4;
  }
}
