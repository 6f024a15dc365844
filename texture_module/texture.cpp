// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/texture.h"

#include <fmt/format.h>

#include <chrono>
#include <cmath>

#include "common/error.h"
#include "common/log.h"
#include "common/parallel.h"

namespace filogen::texture {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}
using clock = std::chrono::steady_clock;

/// Filopodium particles and masks of the current step, composed with the body into the images.
void finish_frame(TextureFrame& f, const TetMesh& mesh, const std::vector<Branch>& branches, const Params& p,
                  int threads) {
  auto t0 = clock::now();
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  std::vector<std::vector<std::int64_t>> voxels(branches.size());
  std::vector<std::vector<float>> pos(branches.size());
  std::vector<std::vector<std::uint16_t>> lab(branches.size());
  parallel_for(static_cast<std::int64_t>(branches.size()), threads, [&](std::int64_t i) {
    const auto b = static_cast<std::size_t>(i);
    voxels[b] = rasterize_surface(branch_surface(branches[b], f.grid.voxel_um), f.grid);
    branch_particles(branches[b], p.texture.m_axial_per_um, p.texture.m_radial_per_um2, seed, pos[b], lab[b]);
  });
  f.filopodium_positions.clear();
  f.filopodium_labels.clear();
  for (std::size_t b = 0; b < branches.size(); ++b) {
    f.filopodium_positions.insert(f.filopodium_positions.end(), pos[b].begin(), pos[b].end());
    f.filopodium_labels.insert(f.filopodium_labels.end(), lab[b].begin(), lab[b].end());
  }
  f.times.filopodia = seconds_since(t0);
  t0 = clock::now();
  f.labels = label_image(mesh, branches, voxels, f.grid, f.stats);
  f.times.labels = seconds_since(t0);
  t0 = clock::now();
  f.phantom = phantom_counts(f.body, mesh, f.filopodium_positions, f.grid, f.labels, f.stats, threads);
  f.times.phantom = seconds_since(t0);
}

double inner_coarseness(const Params& p) {
  return entity_value(p.texture.inner_coarseness, p.run.seed, "texture.inner_coarseness", 0);
}

}  // namespace

TextureFrame initialize_texture(const TetMesh& mesh, const std::vector<Branch>& branches, const Params& p, int threads) {
  TextureFrame f;
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  f.grid = initial_field_of_view(mesh, branches, p.texture);
  auto t0 = clock::now();
  const BodyRaster raster = rasterize_tetrahedra(mesh, f.grid, threads);
  f.times.rasterize_body = seconds_since(t0);
  if (raster.inside == 0)
    throw InputError(fmt::format("the body mesh ({} tetrahedra, {:.3g} µm³) covers no voxel centre at [texture] "
                                 "voxel_size_um = {}: use a smaller voxel or a larger body",
                                 mesh.tets.size(), mesh.volume(), p.texture.voxel_size_um));
  t0 = clock::now();
  const std::vector<float> image = body_texture_image(raster, p.texture, inner_coarseness(p), seed, threads);
  f.times.body_texture = seconds_since(t0);
  t0 = clock::now();
  f.body = seed_body_particles(mesh, face_neighbours(mesh), raster, image, p.texture.quantization, seed, threads,
                               f.seeding);
  f.times.body_particles = seconds_since(t0);
  finish_frame(f, mesh, branches, p, threads);
  return f;
}

TextureFrame advance_texture(TextureFrame previous, const TetMesh& next, const std::vector<Branch>& branches,
                             const Params& p, int threads) {
  TextureFrame f;
  f.body = std::move(previous.body);
  auto t0 = clock::now();
  f.advection = advection_stats(f.body, next, threads);
  f.times.body_particles = seconds_since(t0);
  f.grid = follow_field_of_view(previous.grid, next.centroid());
  finish_frame(f, next, branches, p, threads);
  return f;
}

namespace {

std::string describe(const ModuleInvocation& inv, const std::string& flag) {
  return fmt::format("--{} (step {})", flag, flag == "deformation" ? inv.step : inv.step - 1);
}

Grid read_grid(const h5::Reader& r, const std::string& what) {
  Grid g;
  const auto vs = r.attribute("/phantom", "voxel_size_um");
  const auto origin = r.attribute("/phantom", "origin_um");
  if (vs.size() != 3 || origin.size() != 3 || vs[0] != vs[1] || vs[1] != vs[2] || !(vs[0] > 0.0))
    throw InputError(fmt::format("{}: /phantom voxel_size_um and origin_um must have 3 values with an isotropic "
                                 "positive voxel",
                                 what));
  g.voxel_um = vs[0];
  g.origin_um = {origin[2], origin[1], origin[0]};
  for (const auto& d : r.summary().datasets)
    if (d.path == "/phantom") {
      g.n = {static_cast<std::int64_t>(d.shape.at(2)), static_cast<std::int64_t>(d.shape.at(1)),
             static_cast<std::int64_t>(d.shape.at(0))};
    }
  if (g.size() <= 0)
    throw InputError(fmt::format("{}: /phantom is empty ({} × {} × {} voxels): the previous step's field of view is "
                                 "needed to keep the grid",
                                 what, g.n[0], g.n[1], g.n[2]));
  return g;
}

BodyParticles read_body_particles(const h5::Reader& r) {
  // Views: step 0's file's pages, mapped (no copy, no fresh memory).
  h5::View<std::int32_t> tet = r.view<std::int32_t>("/particles/body/tetrahedron");
  h5::View<float> barycentric = r.view<float>("/particles/body/barycentric");
  BodyParticles b;
  b.tet = tet.values;
  b.barycentric = barycentric.values;
  b.tet_storage = std::move(tet.storage);
  b.barycentric_storage = std::move(barycentric.storage);
  return b;
}

/// The file holding the body particle carriers that `previous` (a texture.h5) uses: the target of
/// its links, or the file itself (step 0's, or one written by a module that stores them).
std::filesystem::path carrier_file(const h5::Reader& previous) {
  const auto tet = previous.link_target("/particles/body/tetrahedron");
  const auto bary = previous.link_target("/particles/body/barycentric");
  if (tet != bary)
    throw InputError(fmt::format("{}: /particles/body/tetrahedron and /particles/body/barycentric are not stored "
                                 "together (links to {} and {})",
                                 previous.path().string(), tet ? tet->string() : "none", bary ? bary->string() : "none"));
  return tet.value_or(previous.path());
}

/// `target` as a path relative to the folder of `file` (as an external link in `file` is stored),
/// or absolute when no relative path exists.
std::filesystem::path relative_to_folder_of(const std::filesystem::path& target, const std::filesystem::path& file) {
  const auto folder = std::filesystem::absolute(file).parent_path();
  const auto relative = std::filesystem::absolute(target).lexically_normal().lexically_relative(folder.lexically_normal());
  return relative.empty() ? std::filesystem::absolute(target) : relative;
}

}  // namespace

void write_texture(const std::filesystem::path& out, const h5::Provenance& provenance, const TextureFrame& f,
                   double quantization, const std::vector<SolverSummary>& summaries,
                   const std::optional<std::filesystem::path>& carriers_in) {
  const Grid& g = f.grid;
  h5::Writer w(out, FileKind::texture, provenance);
  const std::vector<double> vs = {g.voxel_um, g.voxel_um, g.voxel_um};
  const std::vector<double> origin = {g.origin_um.z, g.origin_um.y, g.origin_um.x};
  if (const auto* narrow = f.phantom.narrow()) w.write_widened<std::uint32_t>("/phantom", *narrow);
  else w.write("/phantom", *f.phantom.wide());
  w.write_attribute("/phantom", "voxel_size_um", vs);
  w.write_attribute("/phantom", "origin_um", origin);
  w.write_attribute("/phantom", "quantization", {quantization});
  w.write("/labels", f.labels);
  w.write_attribute("/labels", "voxel_size_um", vs);
  w.write_attribute("/labels", "origin_um", origin);
  const std::size_t nb = f.body.size(), nf = f.filopodium_labels.size();
  if (carriers_in) {
    const auto target = relative_to_folder_of(*carriers_in, out);
    w.link("/particles/body/tetrahedron", target);
    w.link("/particles/body/barycentric", target);
  } else {
    w.write("/particles/body/tetrahedron", f.body.tet, {nb});
    w.write("/particles/body/barycentric", f.body.barycentric, {nb, 4});
  }
  w.write("/particles/filopodia/position", f.filopodium_positions, {nf, 3});
  w.write("/particles/filopodia/label", f.filopodium_labels, {nf});
  for (const auto& s : summaries) w.write_solver(s);
  SolverSummary fov;
  fov.name = "field_of_view";
  fov.iterations = f.stats.clipped_particles;
  const double total = static_cast<double>(nb + nf);
  fov.residual = total > 0 ? static_cast<double>(f.stats.clipped_particles) / total : 0.0;
  fov.residual_unit = "fraction of particles outside the grid";
  fov.status = f.stats.clipped_particles == 0 ? SolverSummary::Status::converged : SolverSummary::Status::failed;
  fov.message = fmt::format(
      "{} × {} × {} voxels of {} µm (x, y, z), origin ({:.3f}, {:.3f}, {:.3f}) µm; {} body voxels, {} branch voxels "
      "({} overlapping voxels resolved by priority body > lower label); {} particles outside the grid; {} body "
      "particles in voxels outside M_b",
      g.n[0], g.n[1], g.n[2], g.voxel_um, g.origin_um.x, g.origin_um.y, g.origin_um.z, f.stats.body_voxels,
      f.stats.filopodium_voxels, f.stats.overlap_voxels, f.stats.clipped_particles, nb + nf == 0 ? 0 : f.stats.body_particles_outside_mask);
  w.write_solver(fov);
  w.commit();
}

namespace {

void log_frame(const ModuleInvocation& inv, const TextureFrame& f) {
  if (f.stats.clipped_particles > 0)
    log::warn("step {}: {} particles lie outside the {} × {} × {} field of view and are not in the phantom (raise "
              "[texture] reach_xy_um / reach_z_um)",
              inv.step, f.stats.clipped_particles, f.grid.n[0], f.grid.n[1], f.grid.n[2]);
  log::info("step {}: {} body + {} filopodium particles, grid {} × {} × {}, {} body voxels, {} branch voxels; "
            "rasterize {:.3f} s, texture {:.3f} s, body particles {:.3f} s, filopodia {:.3f} s, labels {:.3f} s, "
            "phantom {:.3f} s",
            inv.step, f.body.size(), f.filopodium_labels.size(), f.grid.n[0], f.grid.n[1], f.grid.n[2],
            f.stats.body_voxels, f.stats.filopodium_voxels, f.times.rasterize_body, f.times.body_texture,
            f.times.body_particles, f.times.filopodia, f.times.labels, f.times.phantom);
}

}  // namespace

void run(const ModuleInvocation& inv) {
  const Params& p = inv.params;
  const int threads = default_threads();
  const auto t0 = clock::now();
  const std::string def_what = describe(inv, "deformation");
  const TetMesh mesh = read_body_mesh(inv.open("deformation"), def_what);
  const std::vector<Branch> branches = read_branches(inv.open("deformation"), def_what);
  if (inv.init) {
    const TextureFrame f = initialize_texture(mesh, branches, p, threads);
    SolverSummary s;
    s.name = "body_particles";
    s.iterations = f.seeding.particles;
    s.status = SolverSummary::Status::converged;
    s.residual = f.seeding.particles > 0 ? static_cast<double>(f.seeding.at_centre) / static_cast<double>(f.seeding.particles) : 0.0;
    s.residual_unit = "fraction of particles placed at their voxel centre";
    s.message = fmt::format("{} particles = Σ⌈Ĩ/Q⌉ over {} voxels of M_b (Q = {}), {} placed at their voxel centre after "
                            "8 jitters outside the body",
                            f.seeding.particles, f.stats.body_voxels, p.texture.quantization, f.seeding.at_centre);
    write_texture(inv.out, inv.provenance(), f, p.texture.quantization, {s}, std::nullopt);
    log_frame(inv, f);
  } else {
    const std::string prev_what = describe(inv, "prev-deformation"), tex_what = describe(inv, "texture");
    const TetMesh prev = read_body_mesh(inv.open("prev-deformation"), prev_what);
    if (prev.tets != mesh.tets || prev.vertices.size() != mesh.vertices.size())
      throw InputError(fmt::format("{}: /cell/tetrahedra ({} tetrahedra on {} vertices) differs from {} ({} on {}): the "
                                   "body mesh topology must stay fixed for the run",
                                   def_what, mesh.tets.size(), mesh.vertices.size(), prev_what, prev.tets.size(),
                                   prev.vertices.size()));
    const h5::Reader& tex = inv.open("texture");
    TextureFrame previous;
    previous.grid = read_grid(tex, tex_what);
    if (std::abs(previous.grid.voxel_um - p.texture.voxel_size_um) > 1e-9 * p.texture.voxel_size_um)
      throw InputError(fmt::format("{}: /phantom voxel_size_um = {} differs from [texture] voxel_size_um = {}: the "
                                   "voxel size is fixed for a run",
                                   tex_what, previous.grid.voxel_um, p.texture.voxel_size_um));
    previous.body = read_body_particles(tex);  // checked as the phantom bins them (FrameStats::invalid_carrier)
    const std::filesystem::path carriers = carrier_file(tex);
    if (std::filesystem::weakly_canonical(carriers) == std::filesystem::weakly_canonical(inv.out))
      throw UsageError(fmt::format("--out {} is the file that holds the body particle carriers this step links to: "
                                   "write the step to its own file",
                                   inv.out.string()));
    TextureFrame f = advance_texture(std::move(previous), mesh, branches, p, threads);
    if (f.stats.invalid_carrier >= 0)
      throw_invalid_carrier(f.body, static_cast<std::size_t>(f.stats.invalid_carrier), prev,
                            tex_what + " against " + prev_what);
    SolverSummary s;
    s.name = "advection";
    s.iterations = static_cast<std::int64_t>(f.body.size());
    s.residual = f.body.size() > 0 ? static_cast<double>(f.advection.particles_in_inverted) / static_cast<double>(f.body.size()) : 0.0;
    s.residual_unit = "fraction of particles in inverted tetrahedra";
    s.status = f.advection.inverted_tetrahedra == 0 ? SolverSummary::Status::converged : SolverSummary::Status::failed;
    s.message = fmt::format("{} particles moved at fixed barycentric coordinates (none farther than the largest vertex "
                            "displacement, {:.4f} µm); {} inverted tetrahedra carrying {} particles (kept at the same "
                            "barycentric coordinates)",
                            f.body.size(), max_vertex_displacement_um(prev, mesh), f.advection.inverted_tetrahedra,
                            f.advection.particles_in_inverted);
    if (f.advection.inverted_tetrahedra > 0)
      log::warn("step {}: {} tetrahedra of the body mesh are inverted; their {} particles keep their barycentric "
                "coordinates",
                inv.step, f.advection.inverted_tetrahedra, f.advection.particles_in_inverted);
    write_texture(inv.out, inv.provenance(), f, p.texture.quantization, {s}, carriers);
    log_frame(inv, f);
  }
  log::info("step {}: texture written to {} in {:.2f} s", inv.step, inv.out.string(), seconds_since(t0));
}

}  // namespace filogen::texture
