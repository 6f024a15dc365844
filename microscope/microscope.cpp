// SPDX-License-Identifier: GPL-3.0-or-later
#include "microscope/microscope.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>

#include "common/error.h"
#include "common/log.h"
#include "common/parallel.h"
#include "common/tiff_io.h"
#include "microscope/cache.h"
#include "microscope/imaging.h"
#include "microscope/psf.h"

namespace filogen::microscope {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::array<double, 3> attribute3(const h5::Reader& r, const std::string& dataset, const std::string& name) {
  const std::vector<double> v = r.attribute(dataset, name);
  if (v.size() != 3) throw InputError(fmt::format("{} attribute {} has {} values, expected 3", dataset, name, v.size()));
  return {v[0], v[1], v[2]};
}

/// The phantom I(x) = Q · count (Eq. 13) as floats on the texture grid, decoded from the
/// texture.h5 straight into floats (counts below 2^24 convert exactly).
Volume read_phantom(const h5::Reader& texture) {
  auto counts = texture.read_as_float("/phantom");
  Volume v;
  for (std::size_t a = 0; a < 3; ++a) v.shape[a] = static_cast<std::int64_t>(counts.dim(a));
  v.voxel_size_um = attribute3(texture, "/phantom", "voxel_size_um");
  v.origin_um = attribute3(texture, "/phantom", "origin_um");
  for (double d : v.voxel_size_um)
    if (!(d > 0.0)) throw InputError(fmt::format("texture.h5: /phantom voxel_size_um must be positive, got {}", d));
  const double q = texture.attribute("/phantom", "quantization").at(0);
  v.data = std::move(counts.data);
  if (q != 1.0)
    for (float& x : v.data) x = static_cast<float>(q * x);
  return v;
}

}  // namespace

void run(const ModuleInvocation& inv) {
  const Params& p = inv.params;
  const int threads = default_threads();
  const auto t0 = std::chrono::steady_clock::now();
  const h5::Reader& texture = inv.open("texture");
  Volume phantom = read_phantom(texture);

  const Optics optics = Optics::from(p.microscope);
  std::optional<std::filesystem::path> cache;
  if (inv.cache_dir) {
    std::filesystem::create_directories(*inv.cache_dir);
    cache = *inv.cache_dir;
  }
  const double t_read = seconds_since(t0);
  const Psf psf = cached_psf(optics, phantom.voxel_size_um, cache);
  const double t_psf = seconds_since(t0);
  Volume image = output_grid(phantom, {p.microscope.voxel_size_z_um, p.microscope.voxel_size_xy_um, p.microscope.voxel_size_xy_um});
  blur_onto(std::move(phantom), psf, image, threads, cache, p.microscope.fft_planning == "measure");
  const double t_blur = seconds_since(t0);

  apply_illumination(image, p.microscope.illumination_falloff);
  const std::vector<std::uint16_t> counts =
      expose(image, p.camera, static_cast<std::uint64_t>(p.run.seed), static_cast<std::uint64_t>(inv.step), threads);
  const double t_camera = seconds_since(t0);
  const double max_count = std::ldexp(1.0, static_cast<int>(p.camera.bit_depth)) - 1.0;
  const auto saturated = std::count_if(counts.begin(), counts.end(), [&](std::uint16_t c) { return c >= max_count; });
  const double saturated_fraction = counts.empty() ? 0.0 : static_cast<double>(saturated) / static_cast<double>(counts.size());
  if (saturated > 0)
    log::warn("step {}: {} pixels ({:.3f}%) are saturated at {}: lower [camera] photons_per_unit or exposure", inv.step,
              saturated, 100.0 * saturated_fraction, max_count);

  if (inv.tiff) {
    if (!inv.tiff->parent_path().empty()) std::filesystem::create_directories(inv.tiff->parent_path());
    tiff::write_imagej_tiff(*inv.tiff, counts.data(), image.shape, image.voxel_size_um);
  }
  const double t_tiff = seconds_since(t0);
  h5::Writer w(inv.out, FileKind::image, inv.provenance());
  const std::vector<std::size_t> shape = {static_cast<std::size_t>(image.shape[0]), static_cast<std::size_t>(image.shape[1]),
                                          static_cast<std::size_t>(image.shape[2])};
  w.write("/image", counts, shape);
  w.write_attribute("/image", "voxel_size_um", {image.voxel_size_um.begin(), image.voxel_size_um.end()});
  w.write_attribute("/image", "origin_um", {image.origin_um.begin(), image.origin_um.end()});
  SolverSummary psf_summary;
  psf_summary.name = "psf";
  psf_summary.iterations = psf.size();
  psf_summary.status = SolverSummary::Status::converged;
  psf_summary.message = fmt::format("{} {} PSF, {} × {} × {} voxels, lateral FWHM {:.3f} µm, axial FWHM {:.3f} µm",
                                    optics.mode, optics.model, psf.shape[0], psf.shape[1], psf.shape[2],
                                    lateral_fwhm_um(psf), axial_fwhm_um(psf));
  w.write_solver(psf_summary);
  SolverSummary camera;
  camera.name = "camera";
  camera.iterations = saturated;
  camera.residual = saturated_fraction;
  camera.residual_unit = "fraction of saturated pixels";
  camera.status = saturated > 0 ? SolverSummary::Status::max_iterations : SolverSummary::Status::converged;
  camera.message = saturated > 0 ? "some pixels are saturated" : "no saturated pixels";
  w.write_solver(camera);
  w.commit();
  log::info("step {}: image {} × {} × {}, read {:.2f} s, PSF {:.2f} s, blur {:.2f} s, camera {:.2f} s, TIFF {:.2f} s, "
            "image.h5 {:.2f} s, total {:.2f} s",
            inv.step, image.shape[0], image.shape[1], image.shape[2], t_read, t_psf - t_read, t_blur - t_psf,
            t_camera - t_blur, t_tiff - t_camera, seconds_since(t0) - t_tiff, seconds_since(t0));
}

}  // namespace filogen::microscope
