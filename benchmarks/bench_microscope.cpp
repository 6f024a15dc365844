// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-microscope: wall time per frame of the virtual microscope (issue #6).
//
// For each preset it builds a phantom the size the texture module makes for that cell (the body
// ellipsoid of [cell] and its initial filopodia plus [texture] margin_um plus reach_xy_um /
// reach_z_um, texture_module/frame.h,
// at the preset's phantom voxel size), filled with particles in a cortical shell and along 8
// filopodia reaching 2 µm (overexpressing) or 6 µm (phospho-defective) beyond the body, and prints:
//   - PSF computation time, the PSF's size, and the relative L2 error of the image made with the
//     Gaussian approximation against the one made with the preset's full model;
//   - the microscope's time per frame (PSF, blur cropped to signal + PSF support and integrated
//     onto the camera grid's planes, illumination, camera) with estimated FFT plans (the default), then with
//     fft_planning = "measure" (first frame plans and saves wisdom, the next loads it), against the
//     paper's Table II (12 s and 36 s), with a cache folder as the module has (OUT/cache): frame 0
//     computes the PSF and the kernel spectrum and saves them, later frames read them
//     (microscope/cache.h); HDF5 input and output are not included;
//   - on the same volume, the time of one plain full-volume FFT convolution (the textbook one:
//     FFTW's multi-threaded 3D plans, estimated, on the linear convolution's grid; the physical
//     limit), and the ratio of our blur and z-integration to it;
//   - the Gaussian approximation's time per frame and its image error against the full model;
//   - the module itself as the supervisor runs it, in process (argument parsing, validation of the
//     texture.h5 input, which also holds the carriers of the preset's ~1.6 M body particles, imaging,
//     writing image.h5 and the TIFF atomically with fsync), over `--run-frames` frames whose
//     filopodia reach a different length each, so the FFT grid changes as in a run and a new grid
//     computes its kernel spectrum (OUT/cache as the module keeps it).
// Usage: filogen-bench-microscope [--threads T] [--frames F] [--run-frames N]
#include <fftw3.h>
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <set>
#include <thread>

#include "common/h5.h"
#include "common/huge_pages.h"
#include "common/module_contract.h"
#include "common/params.h"
#include "common/rng.h"
#include "common/sha256.h"
#include "microscope/cache.h"
#include "microscope/imaging.h"
#include "microscope/microscope.h"
#include "microscope/psf.h"
#include "benchmarks/timing.h"

using namespace filogen;
using namespace filogen::microscope;

namespace {

using bench::now_s;

Volume synthetic_phantom(const Params& p, double initial_filopodia_um, double filopodia_um, std::uint64_t seed) {
  const double a = p.cell.radius_um * std::sqrt(p.cell.elongation), b = p.cell.radius_um / std::sqrt(p.cell.elongation);
  const double c = p.cell.radius_um * p.cell.flattening;
  const double m = p.texture.margin_um, d = p.texture.voxel_size_um;
  Volume v;
  v.voxel_size_um = {d, d, d};
  // The texture module's field of view (texture_module/frame.h): the body's half extent plus
  // margin_um plus the reach left for the filopodia, per axis.
  auto voxels = [&](double half_um) { return 2 * static_cast<std::int64_t>(std::ceil(half_um / d)) + 1; };
  v.shape = {voxels(c + m + p.texture.reach_z_um), voxels(b + initial_filopodia_um + m + p.texture.reach_xy_um),
             voxels(a + initial_filopodia_um + m + p.texture.reach_xy_um)};
  for (std::size_t i = 0; i < 3; ++i) v.origin_um[i] = -0.5 * (v.shape[i] - 1) * d;
  v.data.assign(static_cast<std::size_t>(v.size()), 0.0f);
  Rng rng(seed, "bench-microscope", 0, 0);
  auto deposit = [&](double x, double y, double z) {
    const auto iz = static_cast<std::int64_t>(std::lround((z - v.origin_um[0]) / d));
    const auto iy = static_cast<std::int64_t>(std::lround((y - v.origin_um[1]) / d));
    const auto ix = static_cast<std::int64_t>(std::lround((x - v.origin_um[2]) / d));
    if (iz < 0 || iy < 0 || ix < 0 || iz >= v.shape[0] || iy >= v.shape[1] || ix >= v.shape[2]) return;
    v.data[static_cast<std::size_t>((iz * v.shape[1] + iy) * v.shape[2] + ix)] += static_cast<float>(p.texture.quantization);
  };
  // Body: particles at density ~1 per voxel in the inner volume, 4 per voxel in a 0.5 µm cortex.
  const double voxel_volume = d * d * d;
  const auto inner = static_cast<std::int64_t>(4.0 / 3.0 * M_PI * a * b * c / voxel_volume);
  for (std::int64_t i = 0; i < inner; ++i) {
    const double x = rng.uniform(-a, a), y = rng.uniform(-b, b), z = rng.uniform(-c, c);
    const double r = x * x / (a * a) + y * y / (b * b) + z * z / (c * c);
    if (r > 1.0) continue;
    deposit(x, y, z);
    if (r > 0.8)
      for (int k = 0; k < 3; ++k) deposit(x, y, z);
  }
  // Filopodia: 8 straight radial ones in the mid plane, 0.2 µm thick.
  for (int f = 0; f < 8; ++f) {
    const double phi = 2 * M_PI * f / 8;
    for (int k = 0; k < 20000; ++k) {
      const double s = rng.uniform(0.0, filopodia_um);
      const double x = (a + s) * std::cos(phi) + rng.normal(0, 0.1), y = (b + s) * std::sin(phi) + rng.normal(0, 0.1);
      deposit(x, y, rng.normal(0, 0.1));
    }
  }
  return v;
}

double relative_l2(const Volume& a, const Volume& b) {
  double num = 0, den = 0;
  for (std::size_t i = 0; i < a.data.size(); ++i) {
    num += (a.data[i] - b.data[i]) * (a.data[i] - b.data[i]);
    den += b.data[i] * b.data[i];
  }
  return std::sqrt(num / den);
}

/// `phantom` as a texture.h5 of `step` (counts = intensity / Q), with the carriers of
/// `body_particles` particles in a mesh of 16464 tetrahedra, as the texture module writes for the
/// presets at step 0 (later steps link to those: smaller files, the same work for the microscope,
/// which reads /phantom only).
void write_texture(const std::filesystem::path& file, const Volume& phantom, const Params& p, std::int64_t step,
                   const std::string& params_sha, std::size_t body_particles) {
  h5::Provenance prov;
  prov.module = "filogen-bench-microscope";
  prov.step = step;
  prov.delta_t_s = p.run.delta_t_s;
  prov.params_sha256 = params_sha;
  h5::Writer w(file, FileKind::texture, prov);
  const std::vector<std::size_t> shape = {static_cast<std::size_t>(phantom.shape[0]), static_cast<std::size_t>(phantom.shape[1]),
                                          static_cast<std::size_t>(phantom.shape[2])};
  std::vector<std::uint32_t> counts(phantom.data.size());
  std::vector<std::uint16_t> labels(phantom.data.size());
  for (std::size_t i = 0; i < counts.size(); ++i) {
    counts[i] = static_cast<std::uint32_t>(std::lround(phantom.data[i] / p.texture.quantization));
    labels[i] = counts[i] > 0 ? 50 : 0;
  }
  const std::vector<double> voxel(phantom.voxel_size_um.begin(), phantom.voxel_size_um.end());
  const std::vector<double> origin(phantom.origin_um.begin(), phantom.origin_um.end());
  w.write("/phantom", counts, shape);
  w.write_attribute("/phantom", "voxel_size_um", voxel);
  w.write_attribute("/phantom", "origin_um", origin);
  w.write_attribute("/phantom", "quantization", {p.texture.quantization});
  w.write("/labels", labels, shape);
  w.write_attribute("/labels", "voxel_size_um", voxel);
  w.write_attribute("/labels", "origin_um", origin);
  Rng rng(1, "bench-microscope-particles", 0, 0);
  std::vector<float> barycentric(4 * body_particles, 0.25f);
  std::vector<std::int32_t> tetrahedron(body_particles);
  for (std::size_t i = 0; i < body_particles; ++i) tetrahedron[i] = static_cast<std::int32_t>(rng.below(16464));
  w.write("/particles/body/tetrahedron", tetrahedron, {body_particles});
  w.write("/particles/body/barycentric", barycentric, {body_particles, 4});
  w.write("/particles/filopodia/position", std::vector<float>{}, {0, 3});
  w.write("/particles/filopodia/label", std::vector<std::uint16_t>{}, {0});
  w.commit();
}

/// The textbook FFT convolution, the physical limit our blur is compared with: the whole phantom
/// zero-padded to the linear convolution's grid (n + k − 1 raised to a fast size), FFTW's own
/// multi-threaded 3D real-to-complex plans with the module's planning (estimate), the product
/// with the PSF's spectrum, the 3D inverse, and the phantom's grid cut out.
class PlainFftConvolution {
 public:
  PlainFftConvolution(const Psf& psf, const std::array<std::int64_t, 3>& shape, int threads) : shape_(shape) {
    for (std::size_t a = 0; a < 3; ++a) padded_[a] = FftConvolver::fast_size(shape[a] + psf.shape[a] - 1);
    const auto [pz, py, px] = padded_;
    complex_ = static_cast<std::size_t>(pz * py * (px / 2 + 1));
    real_ = fftwf_alloc_real(static_cast<std::size_t>(pz * py * px));
    spectrum_ = fftwf_alloc_complex(complex_);
    kernel_ = fftwf_alloc_complex(complex_);
    fftwf_init_threads();
    fftwf_plan_with_nthreads(threads);
    const int n[3] = {static_cast<int>(pz), static_cast<int>(py), static_cast<int>(px)};
    forward_ = fftwf_plan_dft_r2c(3, n, real_, spectrum_, FFTW_ESTIMATE);
    inverse_ = fftwf_plan_dft_c2r(3, n, spectrum_, real_, FFTW_ESTIMATE);
    std::fill_n(real_, pz * py * px, 0.0f);
    const std::int64_t cz = psf.shape[0] / 2, cy = psf.shape[1] / 2, cx = psf.shape[2] / 2;
    for (std::int64_t z = 0; z < psf.shape[0]; ++z)
      for (std::int64_t y = 0; y < psf.shape[1]; ++y)
        for (std::int64_t x = 0; x < psf.shape[2]; ++x)
          real_[((z - cz + pz) % pz * py + (y - cy + py) % py) * px + (x - cx + px) % px] = psf.at(z, y, x);
    fftwf_execute_dft_r2c(forward_, real_, kernel_);
    const float scale = 1.0f / static_cast<float>(pz * py * px);
    for (std::size_t i = 0; i < complex_; ++i) kernel_[i][0] *= scale, kernel_[i][1] *= scale;
  }
  ~PlainFftConvolution() {
    fftwf_destroy_plan(forward_);
    fftwf_destroy_plan(inverse_);
    fftwf_free(real_);
    fftwf_free(spectrum_);
    fftwf_free(kernel_);
  }
  PlainFftConvolution(const PlainFftConvolution&) = delete;
  PlainFftConvolution& operator=(const PlainFftConvolution&) = delete;
  const std::array<std::int64_t, 3>& padded_shape() const { return padded_; }

  void convolve(const float* in, float* out) {
    const auto [pz, py, px] = padded_;
    std::fill_n(real_, pz * py * px, 0.0f);
    for (std::int64_t z = 0; z < shape_[0]; ++z)
      for (std::int64_t y = 0; y < shape_[1]; ++y)
        std::copy_n(in + (z * shape_[1] + y) * shape_[2], shape_[2], real_ + (z * py + y) * px);
    fftwf_execute(forward_);
    for (std::size_t i = 0; i < complex_; ++i) {
      const float a = spectrum_[i][0], b = spectrum_[i][1], c = kernel_[i][0], d = kernel_[i][1];
      spectrum_[i][0] = a * c - b * d;
      spectrum_[i][1] = a * d + b * c;
    }
    fftwf_execute(inverse_);
    for (std::int64_t z = 0; z < shape_[0]; ++z)
      for (std::int64_t y = 0; y < shape_[1]; ++y)
        std::copy_n(real_ + (z * py + y) * px, shape_[2], out + (z * shape_[1] + y) * shape_[2]);
  }

 private:
  std::array<std::int64_t, 3> shape_{}, padded_{};
  std::size_t complex_ = 0;
  float* real_ = nullptr;
  fftwf_complex* spectrum_ = nullptr;
  fftwf_complex* kernel_ = nullptr;
  fftwf_plan forward_ = nullptr, inverse_ = nullptr;
};

/// The expected camera signal of `phantom` imaged with `psf`, as the module computes it.
Volume camera_signal(Volume phantom, const Psf& psf, const Params& p, int threads,
                     const std::optional<std::filesystem::path>& cache, bool measure) {
  Volume image = output_grid(phantom, {p.microscope.voxel_size_z_um, p.microscope.voxel_size_xy_um, p.microscope.voxel_size_xy_um});
  blur_onto(std::move(phantom), psf, image, threads, cache, measure);
  apply_illumination(image, p.microscope.illumination_falloff);
  return image;
}

}  // namespace

int main(int argc, char** argv) {
  filogen::enable_huge_pages(argv);  // as the modules run (common/huge_pages.h)
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  int frames = 3, run_frames = 10;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--frames")) frames = std::atoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--run-frames")) run_frames = std::max(2, std::atoi(argv[i + 1]));
  }
  struct Preset {
    const char* name;
    double paper_s;     // Table II, microscope time per frame
    double initial_filopodia_um;  // initial_length_um: the step-0 field of view holds them
    double filopodia_um;          // drawn in the phantom
  };
  const Preset presets[] = {{"overexpressing", 12.0, 0.0, 2.0}, {"phospho_defective", 36.0, 3.5, 6.0}};
  fmt::print("filogen-bench-microscope: {} threads\n", threads);
  const auto cache = std::filesystem::temp_directory_path() / "filogen-bench-microscope";
  std::filesystem::remove_all(cache);
  std::filesystem::create_directories(cache);
  for (const Preset& preset : presets) {
    Params p = load_params(std::string(FILOGEN_SOURCE_DIR) + "/examples/" + preset.name + ".toml");
    const Volume phantom = synthetic_phantom(p, preset.initial_filopodia_um, preset.filopodia_um, 1);
    fmt::print("\n== {}: phantom {} × {} × {} voxels of {} µm ({:.1f} M), {} {} PSF\n", preset.name, phantom.shape[0],
               phantom.shape[1], phantom.shape[2], phantom.voxel_size_um[0], phantom.size() / 1e6, p.microscope.mode,
               p.microscope.psf);
    const Optics optics = Optics::from(p.microscope);
    double t0 = now_s();
    const Psf psf = compute_psf(optics, phantom.voxel_size_um);
    const double t_psf = now_s() - t0;
    Optics gauss = optics;
    gauss.model = "gaussian";
    t0 = now_s();
    const Psf gpsf = compute_psf(gauss, phantom.voxel_size_um);
    const double t_gpsf = now_s() - t0;
    fmt::print("PSF: {} × {} × {} in {:.3f} s (Gaussian approximation: {} × {} × {} in {:.4f} s)\n", psf.shape[0],
               psf.shape[1], psf.shape[2], t_psf, gpsf.shape[0], gpsf.shape[1], gpsf.shape[2], t_gpsf);
    const BlurRegion region = blur_region(phantom, psf.shape);
    fmt::print("blur: signal + PSF reach {} × {} × {}, FFT grid {} × {} × {} (the plain linear convolution's: {} × {} × {})\n",
               region.box.shape()[0], region.box.shape()[1], region.box.shape()[2],
               FftConvolver::fast_size(region.period[0]), FftConvolver::fast_size(region.period[1]),
               FftConvolver::fast_size(region.period[2]), FftConvolver::fast_size(phantom.shape[0] + psf.shape[0] - 1),
               FftConvolver::fast_size(phantom.shape[1] + psf.shape[1] - 1),
               FftConvolver::fast_size(phantom.shape[2] + psf.shape[2] - 1));

    std::filesystem::remove_all(cache);
    std::filesystem::create_directories(cache);
    // Frames with the preset's planning (estimate), then two with fft_planning = "measure"
    // (the first plans and saves wisdom, the second loads it).
    for (int f = 0; f < frames + 2; ++f) {
      const bool measure = f >= frames;
      Volume input = phantom;  // the module moves its phantom in: the copy is not timed
      t0 = now_s();
      const Psf frame_psf = cached_psf(optics, phantom.voxel_size_um, cache);
      const double t_frame_psf = now_s() - t0;
      const Volume signal = camera_signal(std::move(input), frame_psf, p, threads, cache, measure);
      const double t_blur = now_s() - t0 - t_frame_psf;
      const auto counts = expose(signal, p.camera, 1, static_cast<std::uint64_t>(f), threads);
      const double t_frame = now_s() - t0;
      const char* what = !measure ? "estimated plans" : f == frames ? "measure: planning, wisdom saved" : "measure: wisdom loaded";
      fmt::print("frame {} ({}{}): {:.3f} s (PSF {:.3f} s, blur and z-integration {:.3f} s)  = {:.0f}x faster than Table II's {} s\n", f,
                 what, f == 0 || f == frames ? ", caches filled" : ", caches read", t_frame, t_frame_psf, t_blur,
                 preset.paper_s / t_frame, preset.paper_s);
      if (f + 1 == frames) {  // on the estimated path
        // Physical limit: one full-volume FFT convolution with the same planning, planning excluded.
        t0 = now_s();
        PlainFftConvolution full(psf, phantom.shape, threads);  // plans + PSF spectrum
        std::vector<float> out(phantom.data.size());
        full.convolve(phantom.data.data(), out.data());
        const double t_full_from_scratch = now_s() - t0;
        t0 = now_s();
        full.convolve(phantom.data.data(), out.data());
        const double t_full = now_s() - t0;
        fmt::print("plain full-volume FFT convolution ({} × {} × {} padded): {:.3f} s with plans and PSF spectrum "
                   "ready, {:.3f} s from scratch; our blur / them = {:.2f}, {:.2f}\n",
                   full.padded_shape()[0], full.padded_shape()[1], full.padded_shape()[2], t_full, t_full_from_scratch,
                   t_blur / t_full, t_blur / t_full_from_scratch);
        // The Gaussian approximation as the module runs it: a first frame fills the cache with its
        // kernel spectrum, the timed second one reads it (as frames 1, 2, … above).
        (void)camera_signal(phantom, gpsf, p, threads, cache, false);
        Volume ginput = phantom;
        t0 = now_s();
        const Volume gsignal = camera_signal(std::move(ginput), gpsf, p, threads, cache, false);
        const auto gcounts = expose(gsignal, p.camera, 1, 0, threads);
        const double t_gauss = now_s() - t0;
        fmt::print("Gaussian approximation ({} × {} × {} kernel, caches read): {:.3f} s per frame = {:.0f}x faster "
                   "than Table II; image's relative L2 error against the full model's {:.4f}\n",
                   gpsf.shape[0], gpsf.shape[1], gpsf.shape[2], t_gauss, preset.paper_s / t_gauss,
                   relative_l2(gsignal, signal));
        (void)gcounts;
        (void)counts;
      }
    }
    // The module, in process, over the frames of a run: the filopodia reach a different length
    // every frame (between half and all of the preset's), so the signal box and the FFT grid
    // change as in a run, and a new grid costs a kernel spectrum.
    const auto run_dir = std::filesystem::temp_directory_path() / "filogen-bench-microscope-run";
    std::filesystem::remove_all(run_dir);
    std::filesystem::create_directories(run_dir / "cache");
    const std::filesystem::path params_file =
        std::filesystem::path(FILOGEN_SOURCE_DIR) / "examples" / (std::string(preset.name) + ".toml");
    const std::string sha = sha256_file(params_file);
    constexpr std::size_t kPresetBodyParticles = 1600000;  // docs/benchmarks/texture.txt
    std::vector<double> module_frames;
    std::set<std::array<std::int64_t, 3>> grids;
    double texture_mb = 0.0;
    for (int f = 1; f <= run_frames; ++f) {
      const double reach = preset.filopodia_um * (0.5 + 0.5 * std::fmod(0.618034 * f, 1.0));
      const Volume frame_phantom = synthetic_phantom(p, preset.initial_filopodia_um, reach, static_cast<std::uint64_t>(f));
      const BlurRegion r = blur_region(frame_phantom, psf.shape);
      grids.insert({FftConvolver::fast_size(r.period[0]), FftConvolver::fast_size(r.period[1]),
                    FftConvolver::fast_size(r.period[2])});
      const auto texture = run_dir / fmt::format("texture{}.h5", f);
      write_texture(texture, frame_phantom, p, f, sha, kPresetBodyParticles);
      texture_mb = static_cast<double>(std::filesystem::file_size(texture)) / 1e6;
      module_frames.push_back(bench::module_wall_s(
          Module::microscope, microscope::run,
          {"--params", params_file.string(), "--step", std::to_string(f), "--texture", texture.string(), "--out",
           (run_dir / "image.h5").string(), "--tiff", (run_dir / "t.tif").string(), "--cache-dir",
           (run_dir / "cache").string(), "--log-level", "warn"}));
      std::filesystem::remove(texture);
    }
    std::vector<double> later(module_frames.begin() + 1, module_frames.end());  // frame 1 computes the PSF
    std::sort(later.begin(), later.end());
    double mean = 0.0;
    for (double t : later) mean += t / static_cast<double>(later.size());
    fmt::print("module over {} frames of a run (parse + validate texture.h5 of {:.0f} MB + image + write image.h5 and "
               "TIFF, in process; {} FFT grids, so {} kernel spectra computed): frames 2-{} mean {:.3f} s = {:.0f}x, "
               "median {:.3f} s = {:.0f}x faster than Table II's {} s\n",
               run_frames, texture_mb, grids.size(), grids.size(), run_frames, mean, preset.paper_s / mean,
               later[later.size() / 2], preset.paper_s / later[later.size() / 2], preset.paper_s);
    std::filesystem::remove_all(run_dir);
  }
  std::filesystem::remove_all(cache);
  return 0;
}
