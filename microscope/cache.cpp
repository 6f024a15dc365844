// SPDX-License-Identifier: GPL-3.0-or-later
#include "microscope/cache.h"

#include <fmt/format.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <vector>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/log.h"
#include "common/sha256.h"

namespace filogen::microscope {
namespace fs = std::filesystem;
namespace {

constexpr char kPsfMagic[8] = {'F', 'G', 'P', 'S', 'F', '0', '0', '1'};
constexpr char kKernelMagic[8] = {'F', 'G', 'K', 'E', 'R', '0', '0', '1'};
constexpr std::size_t kKeyBytes = 64;  // hex SHA-256

std::string executable_identity() {
  struct stat st {};
  if (::stat("/proc/self/exe", &st) != 0) return "unknown executable";
  return fmt::format("exe {} {} {}.{}", st.st_size, st.st_ino, st.st_mtim.tv_sec, st.st_mtim.tv_nsec);
}

/// The whole file, or nullopt when it cannot be read.
std::optional<std::string> slurp(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) return std::nullopt;
  std::string s((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return s;
}

void save(const fs::path& file, const std::string& bytes) {
  try {
    fs::create_directories(file.parent_path());
    write_file_atomically(file, bytes);
  } catch (const std::exception& e) {
    log::warn("cache {} not written: {}", file.string(), e.what());
  }
}

template <class T>
void append(std::string& s, const T& v) {
  s.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

}  // namespace

Psf cached_psf(const Optics& optics, const std::array<double, 3>& voxel_size_um,
               const std::optional<fs::path>& cache_dir) {
  if (!cache_dir) return compute_psf(optics, voxel_size_um);
  std::string description = fmt::format(
      "psf v1 | {} | model {} mode {} NA {:.17g} n_i {:.17g} n_s {:.17g} em {:.17g} ex {:.17g} pinhole {:.17g} "
      "depth {:.17g} | voxel {:.17g} {:.17g} {:.17g}",
      executable_identity(), optics.model, optics.mode, optics.numerical_aperture, optics.immersion_index,
      optics.sample_index, optics.emission_wavelength_um, optics.excitation_wavelength_um, optics.pinhole_airy_units,
      optics.sample_depth_um, voxel_size_um[0], voxel_size_um[1], voxel_size_um[2]);
  if (optics.model == "file") description += " | file " + optics.psf_file + " " + sha256_file(optics.psf_file);
  const std::string key = sha256_hex(description);
  const fs::path file = *cache_dir / fmt::format("psf-{}.bin", key.substr(0, 16));

  if (const auto bytes = slurp(file)) {
    const std::size_t header = sizeof(kPsfMagic) + kKeyBytes + 3 * sizeof(std::int64_t) + 3 * sizeof(double);
    if (bytes->size() >= header && std::memcmp(bytes->data(), kPsfMagic, sizeof(kPsfMagic)) == 0 &&
        bytes->compare(sizeof(kPsfMagic), kKeyBytes, key) == 0) {
      Psf psf;
      const char* p = bytes->data() + sizeof(kPsfMagic) + kKeyBytes;
      std::memcpy(psf.shape.data(), p, 3 * sizeof(std::int64_t));
      std::memcpy(psf.voxel_size_um.data(), p + 3 * sizeof(std::int64_t), 3 * sizeof(double));
      const bool sane = psf.shape[0] > 0 && psf.shape[1] > 0 && psf.shape[2] > 0 && psf.size() < (1LL << 34);
      if (sane && bytes->size() == header + static_cast<std::size_t>(psf.size()) * sizeof(float)) {
        psf.data.resize(static_cast<std::size_t>(psf.size()));
        std::memcpy(psf.data.data(), bytes->data() + header, psf.data.size() * sizeof(float));
        return psf;
      }
    }
  }
  Psf psf = compute_psf(optics, voxel_size_um);
  std::string out(kPsfMagic, sizeof(kPsfMagic));
  out += key;
  for (auto n : psf.shape) append(out, n);
  for (auto d : psf.voxel_size_um) append(out, d);
  out.append(reinterpret_cast<const char*>(psf.data.data()), psf.data.size() * sizeof(float));
  save(file, out);
  return psf;
}

std::string kernel_key(const Psf& psf, const std::array<std::int64_t, 3>& padded, int threads, const std::string& plan) {
  Sha256 h;
  h.update(fmt::format("kernel v2 [column][kz] | {} | psf {} {} {} voxel {:.17g} {:.17g} {:.17g} | grid {} {} {} | threads {} | plan {} |",
                       executable_identity(), psf.shape[0], psf.shape[1], psf.shape[2], psf.voxel_size_um[0],
                       psf.voxel_size_um[1], psf.voxel_size_um[2], padded[0], padded[1], padded[2], threads, plan));
  h.update(reinterpret_cast<const char*>(psf.data.data()), psf.data.size() * sizeof(float));
  return h.hex_digest();
}

namespace {
fs::path kernel_file(const fs::path& cache_dir, const std::string& key) {
  return cache_dir / fmt::format("kernel-{}.bin", key.substr(0, 16));
}
}  // namespace

MappedKernel::~MappedKernel() { ::munmap(base_, bytes_); }

std::unique_ptr<MappedKernel> map_kernel(const fs::path& cache_dir, const std::string& key, std::size_t count) {
  const fs::path file = kernel_file(cache_dir, key);
  const std::size_t header = sizeof(kKernelMagic) + kKeyBytes + sizeof(std::uint64_t);
  const std::size_t bytes = header + 2 * count * sizeof(float);
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return nullptr;
  struct stat st {};
  void* base = MAP_FAILED;
  if (::fstat(fd, &st) == 0 && static_cast<std::size_t>(st.st_size) == bytes)
    base = ::mmap(nullptr, bytes, PROT_READ, MAP_PRIVATE | MAP_POPULATE, fd, 0);
  ::close(fd);
  if (base == MAP_FAILED) return nullptr;
  const char* p = static_cast<const char*>(base);
  std::uint64_t stored_count = 0;
  std::memcpy(&stored_count, p + sizeof(kKernelMagic) + kKeyBytes, sizeof(stored_count));
  if (std::memcmp(p, kKernelMagic, sizeof(kKernelMagic)) != 0 ||
      std::memcmp(p + sizeof(kKernelMagic), key.data(), kKeyBytes) != 0 || stored_count != count) {
    ::munmap(base, bytes);
    return nullptr;
  }
  std::error_code ec;  // most recently used: evicted last
  fs::last_write_time(file, fs::file_time_type::clock::now(), ec);
  return std::make_unique<MappedKernel>(base, bytes, reinterpret_cast<const float*>(p + header));
}

void write_kernel(const fs::path& cache_dir, const std::string& key, const float* spectrum, std::size_t count) {
  std::string out;
  out.reserve(sizeof(kKernelMagic) + key.size() + sizeof(std::uint64_t) + 2 * count * sizeof(float));
  out.append(kKernelMagic, sizeof(kKernelMagic));
  out += key;
  append(out, static_cast<std::uint64_t>(count));
  out.append(reinterpret_cast<const char*>(spectrum), 2 * count * sizeof(float));
  save(kernel_file(cache_dir, key), out);
  // Evict the least recently used kernels beyond kKernelCacheEntries.
  std::vector<std::pair<fs::file_time_type, fs::path>> kernels;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(cache_dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.rfind("kernel-", 0) == 0 && entry.path().extension() == ".bin")
      kernels.emplace_back(fs::last_write_time(entry.path(), ec), entry.path());
  }
  if (kernels.size() <= kKernelCacheEntries) return;
  std::sort(kernels.begin(), kernels.end());
  for (std::size_t i = 0; i + kKernelCacheEntries < kernels.size(); ++i) fs::remove(kernels[i].second, ec);
}

}  // namespace filogen::microscope
