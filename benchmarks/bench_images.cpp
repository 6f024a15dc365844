// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-images: the chunk coders of the compressed images (common/h5.cpp) on a real file.
//
//   filogen-bench-images FILE.h5 [--dataset /phantom] [--repeats 3]
//
// For every compressed 3-D image of FILE (texture.h5: /phantom and /labels; image.h5: /image),
// or the one named by --dataset, it decodes the stored chunks and deflates each again, shuffled
// as HDF5 stores them, with every coder we considered, on one thread: zlib level 1 with its
// default strategy (HDF5's own deflate filter, as h5py writes), zlib level 1 with its run-length
// strategy, libdeflate level 1, and the writer's (h5::detail::deflate_chunk: deflate_rle_dynamic,
// common/deflate_rle.h). The zlib coders here make a stream per chunk, as HDF5's filter does. It
// prints per coder the time (best of --repeats) and the output size, for the chunks that are
// mostly zeros and those that are mostly not, so the choice in
// deflate_chunk can be checked on the user's own data. Get a file with, e.g.:
//   build/bin/filogen run examples/overexpressing.toml -o /tmp/ox --frames 3
//   build/bin/filogen-bench-images /tmp/ox/steps/0002/texture.h5
#include <fmt/format.h>
#include <hdf5.h>
#include <libdeflate.h>
#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include "benchmarks/timing.h"
#include "common/deflate_rle.h"
#include "common/h5_detail.h"

using namespace filogen;

namespace {

struct Chunk {
  std::vector<unsigned char> shuffled;
  std::size_t elements = 0, value_bytes = 0, non_zero = 0;
};

/// The stored chunks of dataset `name` (decoded, shuffled as stored).
std::vector<Chunk> read_chunks(hid_t file, const std::string& name) {
  std::vector<Chunk> out;
  const hid_t ds = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  if (ds < 0) return out;
  const hid_t type = H5Dget_type(ds);
  const std::size_t value_bytes = H5Tget_size(type);
  H5Tclose(type);
  const hid_t dcpl = H5Dget_create_plist(ds);
  hsize_t chunk[3] = {0, 0, 0};
  const bool chunked = H5Pget_layout(dcpl) == H5D_CHUNKED && H5Pget_chunk(dcpl, 3, chunk) == 3;
  H5Pclose(dcpl);
  hsize_t n = 0;
  const hid_t space = H5Dget_space(ds);
  if (!chunked || H5Dget_num_chunks(ds, space, &n) < 0) {
    H5Sclose(space);
    H5Dclose(ds);
    return out;
  }
  const std::size_t elements = chunk[0] * chunk[1] * chunk[2], bytes = elements * value_bytes;
  libdeflate_decompressor* d = libdeflate_alloc_decompressor();
  for (hsize_t i = 0; i < n; ++i) {
    hsize_t offset[3];
    unsigned mask = 0;
    haddr_t address = 0;
    hsize_t size = 0;
    if (H5Dget_chunk_info(ds, space, i, offset, &mask, &address, &size) < 0 || size == 0) continue;
    std::vector<unsigned char> raw(size);
    if (H5Dread_chunk(ds, H5P_DEFAULT, offset, &mask, raw.data()) < 0) continue;
    Chunk c;
    c.elements = elements;
    c.value_bytes = value_bytes;
    c.shuffled.resize(bytes);
    std::size_t got = 0;
    if (libdeflate_zlib_decompress(d, raw.data(), raw.size(), c.shuffled.data(), bytes, &got) != LIBDEFLATE_SUCCESS ||
        got != bytes)
      continue;
    std::vector<unsigned char> values(bytes);
    h5::detail::unshuffle(c.shuffled.data(), elements, value_bytes, values.data());
    for (std::size_t v = 0; v < elements; ++v) {
      bool zero = true;
      for (std::size_t b = 0; b < value_bytes; ++b) zero &= values[v * value_bytes + b] == 0;
      c.non_zero += !zero;
    }
    out.push_back(std::move(c));
  }
  libdeflate_free_decompressor(d);
  H5Sclose(space);
  H5Dclose(ds);
  return out;
}

using Coder = std::function<std::size_t(const Chunk&, std::vector<unsigned char>&)>;

std::size_t zlib_level1(const Chunk& c, std::vector<unsigned char>& out, int strategy) {
  z_stream s{};
  deflateInit2(&s, 1, Z_DEFLATED, 15, 8, strategy);
  out.resize(deflateBound(&s, static_cast<uLong>(c.shuffled.size())));
  s.next_in = const_cast<Bytef*>(c.shuffled.data());
  s.avail_in = static_cast<uInt>(c.shuffled.size());
  s.next_out = out.data();
  s.avail_out = static_cast<uInt>(out.size());
  deflate(&s, Z_FINISH);
  const std::size_t size = s.total_out;
  deflateEnd(&s);
  return size;
}

}  // namespace

int main(int argc, char** argv) {
  std::string path, only;
  int repeats = 3;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--dataset" && i + 1 < argc) only = argv[++i];
    else if (a == "--repeats" && i + 1 < argc) repeats = std::max(1, std::atoi(argv[++i]));
    else if (a == "--help" || a == "-h") path.clear(), i = argc;
    else path = a;
  }
  if (path.empty()) {
    std::fprintf(stderr, "usage: filogen-bench-images FILE.h5 [--dataset /phantom] [--repeats 3]\n");
    return 2;
  }
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) {
    std::fprintf(stderr, "filogen-bench-images: cannot open %s as HDF5\n", path.c_str());
    return 3;
  }
  libdeflate_compressor* ld = libdeflate_alloc_compressor(1);
  const std::vector<std::pair<const char*, Coder>> coders = {
      {"zlib 1 (HDF5's filter)", [](const Chunk& c, auto& out) { return zlib_level1(c, out, Z_DEFAULT_STRATEGY); }},
      {"zlib 1, Z_RLE", [](const Chunk& c, auto& out) { return zlib_level1(c, out, Z_RLE); }},
      {"libdeflate 1",
       [ld](const Chunk& c, auto& out) {
         out.resize(libdeflate_zlib_compress_bound(ld, c.shuffled.size()));
         return libdeflate_zlib_compress(ld, c.shuffled.data(), c.shuffled.size(), out.data(), out.size());
       }},
      {"writer (deflate_rle_dynamic)",
       [](const Chunk& c, auto& out) {
         h5::detail::deflate_chunk(c.shuffled, out);
         return out.size();
       }},
  };
  fmt::print("filogen-bench-images {}: one thread, best of {} runs per coder\n", path, repeats);
  for (const char* name : {"/phantom", "/labels", "/image"}) {
    if (!only.empty() && only != name) continue;
    const std::vector<Chunk> chunks = read_chunks(file, name);
    if (chunks.empty()) continue;
    std::size_t mostly_signal = 0, raw = 0;
    for (const Chunk& c : chunks) {
      mostly_signal += 2 * c.non_zero > c.elements;
      raw += c.shuffled.size();
    }
    fmt::print("{}: {} stored chunks of {} values ({} B each), {} mostly non-zero, {:.1f} MB raw\n", name, chunks.size(),
               chunks[0].elements, chunks[0].value_bytes, mostly_signal, raw / 1e6);
    fmt::print("  {:<29} {:>22} {:>22} {:>18}\n", "coder", "mostly zero: ms / MB", "mostly non-zero: ms / MB",
               "all: ms / MB");
    std::vector<unsigned char> out;
    for (const auto& [label, code] : coders) {
      double best[2] = {1e300, 1e300};
      std::size_t size[2] = {0, 0};
      for (int r = 0; r < repeats; ++r)
        for (int klass = 0; klass < 2; ++klass) {
          std::size_t total = 0;
          const double t0 = bench::now_s();
          for (const Chunk& c : chunks)
            if ((2 * c.non_zero > c.elements) == (klass == 1)) total += code(c, out);
          best[klass] = std::min(best[klass], bench::now_s() - t0);
          size[klass] = total;
        }
      fmt::print("  {:<29} {:>12.1f} / {:<7.3f} {:>14.1f} / {:<7.3f} {:>9.1f} / {:.3f}\n", label, 1e3 * best[0],
                 size[0] / 1e6, 1e3 * best[1], size[1] / 1e6, 1e3 * (best[0] + best[1]), (size[0] + size[1]) / 1e6);
    }
  }
  libdeflate_free_compressor(ld);
  H5Fclose(file);
  return 0;
}
