// SPDX-License-Identifier: GPL-3.0-or-later
#include "geometry_module/geometry.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>

#include "common/error.h"
#include "common/log.h"
#include "common/parallel.h"
#include "geometry_module/dynamics.h"
#include "geometry_module/scene.h"

namespace filogen::geometry {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Stream of the scene-level decisions (appearance) of a step; filopodia use their id.
constexpr std::uint64_t kSceneEntity = 0;

SolverSummary mesh_summary(const MeshQuality& q) {
  SolverSummary s;
  s.name = "mesh";
  s.iterations = q.tetrahedron_count;
  s.residual = q.relative_volume_error;
  s.residual_unit = "relative volume error";
  s.status = SolverSummary::Status::converged;
  s.message = fmt::format(
      "CGAL Mesh_3 (perturb, exude): {} vertices, {} tetrahedra, dihedral angles [{:.1f}°, {:.1f}°], volume {:.2f} "
      "µm³ against {:.2f} µm³",
      q.vertex_count, q.tetrahedron_count, q.min_dihedral_deg, q.max_dihedral_deg, q.mesh_volume_um3,
      q.target_volume_um3);
  return s;
}

SolverSummary growth_summary(const GrowthStats& g, const std::string& method, std::size_t filopodia) {
  SolverSummary s;
  s.name = "filament_growth";
  s.iterations = g.events;
  s.residual = 0.0;
  s.residual_unit = "";
  s.status = SolverSummary::Status::converged;
  s.message = fmt::format("method {}: {} {} over {:.1f} s of filopodium time in {} filopodia ({} rebuilds)", method,
                          g.events, method == "hybrid" ? "time steps" : "events", g.simulated_s, filopodia, g.rebuilds);
  return s;
}

void write_output(const ModuleInvocation& inv, const Scene& scene, bool with_cell,
                  const std::vector<SolverSummary>& summaries) {
  h5::Writer w(inv.out, FileKind::geometry, inv.provenance());
  write_scene(w, scene, inv.params.growth.compartment_length_um, inv.params.filopodia.tip_radius_fraction, with_cell);
  for (const auto& s : summaries) w.write_solver(s);
  w.commit();
}

void run_init(const ModuleInvocation& inv) {
  const Params& p = inv.params;
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  Scene scene;
  MeshQuality quality;
  if (!p.cell.mask_file.empty()) {
    try {
      const LabelVolume volume = read_label_volume(p.cell.mask_file.value);
      scene.cell = mesh_label_volume(volume, p.cell.mask_label, p.cell.mesh_size_um, quality);
    } catch (const Error&) {
      rethrow_with_context("[cell] mask_file " + p.cell.mask_file.value);
    }
  } else {
    Rng shape_rng(seed, "geometry-cell", 0, 0);
    const StarBody body(p.cell, shape_rng);
    scene.cell = mesh_star_body(body, p.cell.mesh_size_um, quality);
  }
  log::info("body mesh: {} vertices, {} tetrahedra, min dihedral {:.1f}°, volume error {:.2f}%, {:.2f} s",
            quality.vertex_count, quality.tetrahedron_count, quality.min_dihedral_deg,
            100.0 * quality.relative_volume_error, quality.wall_s);
  const Surface surface = boundary_surface(scene.cell);
  for (std::int64_t k = 0; k < p.filopodia.count; ++k) {
    const std::int32_t id = scene.next_filopodium_id++;
    Rng rng(seed, "geometry", 0, static_cast<std::uint64_t>(id));
    scene.filopodia.push_back(place_filopodium(id, scene.cell, surface, p, rng));
  }
  write_output(inv, scene, true, {mesh_summary(quality)});
}

void run_step(const ModuleInvocation& inv) {
  const Params& p = inv.params;
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  Scene scene = read_scene(inv.open("geometry"));
  apply_deformation(scene, inv.open("deformation"));
  const GrowthConstants constants = GrowthConstants::from(p.growth);
  const GrowthMethod method = growth_method_from_name(p.growth.method);

  const auto t0 = std::chrono::steady_clock::now();
  std::vector<GrowthStats> stats(scene.filopodia.size());
  std::vector<std::vector<Event>> events(scene.filopodia.size());
  parallel_for(static_cast<std::int64_t>(scene.filopodia.size()), default_threads(), [&](std::int64_t i) {
    Filopodium& fp = scene.filopodia[static_cast<std::size_t>(i)];
    Rng rng(seed, "geometry", static_cast<std::uint64_t>(inv.step), static_cast<std::uint64_t>(fp.id));
    // Counted in a local: neighbouring filopodia's entries of `stats` share a cache line.
    GrowthStats local;
    advance_filopodium(fp, p, constants, method, rng, local, events[static_cast<std::size_t>(i)]);
    stats[static_cast<std::size_t>(i)] = local;
  });
  GrowthStats total;
  for (const auto& s : stats) {
    total.events += s.events;
    total.rebuilds += s.rebuilds;
    total.simulated_s += s.simulated_s;
  }
  const double wall = seconds_since(t0);

  // Filopodia that retracted completely are gone (paper II: disappearance; II-A: a branch of
  // zero length is removed).
  std::vector<Event> all;
  for (auto& e : events) all.insert(all.end(), e.begin(), e.end());
  std::vector<Filopodium> kept;
  for (auto& fp : scene.filopodia) {
    if (fp.growth.length() <= 0.0) all.push_back({Event::Kind::removed, fp.id});
    else kept.push_back(std::move(fp));
  }
  scene.filopodia = std::move(kept);

  Rng scene_rng(seed, "geometry", static_cast<std::uint64_t>(inv.step), kSceneEntity);
  const std::int64_t appearing = appearance_count(p.filopodia, scene_rng);
  if (appearing > 0) {
    const Surface surface = boundary_surface(scene.cell);
    for (std::int64_t k = 0; k < appearing; ++k) {
      const std::int32_t id = scene.next_filopodium_id++;
      Rng rng(seed, "geometry", static_cast<std::uint64_t>(inv.step), static_cast<std::uint64_t>(id));
      scene.filopodia.push_back(place_filopodium(id, scene.cell, surface, p, rng));
      all.push_back({Event::Kind::appeared, id});
    }
  }
  for (const auto& e : all) log::info("step {}: {}", inv.step, e.to_string());
  log::info("step {}: {} filopodia, growth ({}) {:.2f} s wall", inv.step, scene.filopodia.size(), p.growth.method, wall);
  write_output(inv, scene, false, {growth_summary(total, p.growth.method, stats.size())});
}

}  // namespace

void run(const ModuleInvocation& inv) {
  if (inv.init) run_init(inv);
  else run_step(inv);
}

}  // namespace filogen::geometry
