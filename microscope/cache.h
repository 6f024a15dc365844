// SPDX-License-Identifier: GPL-3.0-or-later
// Reuse across the invocations of a run (one process per frame): the PSF and the convolution
// kernel's spectrum, kept in the run's cache folder (OUT/cache, `--cache-dir`) next to the FFTW
// wisdom. On the presets they cost 0.04–0.05 s (PSF) and 0.03–0.05 s (the kernel's forward FFT
// and scaling on a ~100 × 220 × 320 grid) per frame; a cached kernel is mapped read-only from its
// file (map_kernel), not copied.
//
// Exactness: a cached value is the one this executable computed from the same inputs, so a run
// gives bit-identical images with or without its cache. The key of a PSF is a SHA-256 of every
// input of compute_psf (the optical parameters, the voxel size, the measured PSF file's contents
// for psf = "file") and of the executable's identity (its size, modification time and inode:
// a rebuilt executable never reads its predecessor's cache); the key of a kernel spectrum adds
// the PSF's values, the padded FFT grid, the thread count and the planning mode (plans of
// different kinds may round differently). Files are written atomically; a file of another key,
// size or format is ignored. The FFT grid follows the cell's signal box (microscope/imaging.h), so
// a run keeps the kernels of its kKernelCacheEntries most recently used grids, one file each.
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include "microscope/psf.h"

namespace filogen::microscope {

/// compute_psf(optics, voxel_size_um), read from cache_dir/psf-<key>.bin when that holds it and
/// written there otherwise (without a cache folder: computed).
Psf cached_psf(const Optics& optics, const std::array<double, 3>& voxel_size_um,
               const std::optional<std::filesystem::path>& cache_dir);

/// The key of a kernel spectrum (see above); `plan` names the FFTW planning ("estimate",
/// "measure").
std::string kernel_key(const Psf& psf, const std::array<std::int64_t, 3>& padded, int threads, const std::string& plan);

/// How many kernel spectra a cache folder keeps (the least recently used is evicted).
constexpr std::size_t kKernelCacheEntries = 6;

/// A kernel spectrum mapped read-only from its cache file (no copy, no fresh memory: the pages
/// are the page cache's).
class MappedKernel {
 public:
  MappedKernel(void* base, std::size_t bytes, const float* spectrum) : base_(base), bytes_(bytes), spectrum_(spectrum) {}
  ~MappedKernel();
  MappedKernel(const MappedKernel&) = delete;
  MappedKernel& operator=(const MappedKernel&) = delete;
  /// `count` complex floats, interleaved (re, im).
  const float* spectrum() const { return spectrum_; }

 private:
  void* base_;
  std::size_t bytes_;
  const float* spectrum_;
};

/// The `count` complex floats stored for `key` in cache_dir/kernel-<key>.bin, mapped, and the file
/// marked as used; nullptr when the file is absent, of another key or of another size.
std::unique_ptr<MappedKernel> map_kernel(const std::filesystem::path& cache_dir, const std::string& key,
                                         std::size_t count);
/// Writes them to cache_dir/kernel-<key>.bin and evicts the least recently used kernels beyond
/// kKernelCacheEntries; a failure (full disk) is only logged.
void write_kernel(const std::filesystem::path& cache_dir, const std::string& key, const float* spectrum,
                  std::size_t count);

}  // namespace filogen::microscope
