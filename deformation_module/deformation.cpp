// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/deformation.h"

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <unordered_map>

#include "common/error.h"
#include "common/log.h"
#include "common/parallel.h"
#include "common/progress.h"
#include "deformation_module/filopodium_model.h"
#include "deformation_module/loads.h"
#include "deformation_module/rotation.h"

namespace filogen::deformation {
namespace {


Eigen::Vector3d row3(const h5::Array<double>& a, std::size_t i) {
  return {a.data[3 * i], a.data[3 * i + 1], a.data[3 * i + 2]};
}

struct CellInput {
  std::vector<Eigen::Vector3d> rest;
  std::vector<std::array<std::int32_t, 4>> tetrahedra;
  Eigen::VectorXd x, v;
};

CellInput read_cell(const h5::Reader& r, bool deformation_file) {
  CellInput c;
  const auto t = r.read<std::int32_t>("/cell/tetrahedra");
  for (std::size_t i = 0; i < t.dim(0); ++i)
    c.tetrahedra.push_back({t.data[4 * i], t.data[4 * i + 1], t.data[4 * i + 2], t.data[4 * i + 3]});
  const auto rest = r.read<double>(deformation_file ? "/cell/rest_vertices" : "/cell/vertices");
  for (std::size_t i = 0; i < rest.dim(0); ++i) c.rest.push_back(row3(rest, i));
  const auto x = r.read<double>("/cell/vertices");
  c.x = Eigen::Map<const Eigen::VectorXd>(x.data.data(), static_cast<Eigen::Index>(x.data.size()));
  if (deformation_file) {
    const auto v = r.read<double>("/cell/velocities");
    c.v = Eigen::Map<const Eigen::VectorXd>(v.data.data(), static_cast<Eigen::Index>(v.data.size()));
  } else {
    c.v = Eigen::VectorXd::Zero(c.x.size());
  }
  return c;
}

/// The filopodia of a geometry.h5, grouped per filopodium (file order kept).
std::vector<FilopodiumNodes> read_filopodia(const h5::Reader& g) {
  const auto f_id = g.read<std::int32_t>("/filopodia/filopodium/id");
  const auto f_tet = g.read<std::int32_t>("/filopodia/filopodium/base_tetrahedron");
  const auto f_bary = g.read<double>("/filopodia/filopodium/base_barycentric");
  const auto f_radius = g.read<double>("/filopodia/filopodium/base_radius");
  std::vector<FilopodiumNodes> out(f_id.size());
  std::unordered_map<std::int32_t, std::size_t> by_id;
  for (std::size_t k = 0; k < f_id.size(); ++k) {
    out[k].filopodium = f_id.data[k];
    out[k].base_tetrahedron = f_tet.data[k];
    for (int j = 0; j < 4; ++j) out[k].base_barycentric[static_cast<std::size_t>(j)] = f_bary.data[4 * k + static_cast<std::size_t>(j)];
    out[k].base_radius_um = f_radius.data[k];
    by_id[f_id.data[k]] = k;
  }
  const auto id = g.read<std::int64_t>("/filopodia/nodes/id");
  const auto pos = g.read<double>("/filopodia/nodes/position");
  const auto radius = g.read<double>("/filopodia/nodes/radius");
  const auto filo = g.read<std::int32_t>("/filopodia/nodes/filopodium");
  const auto branch = g.read<std::int32_t>("/filopodia/nodes/branch");
  const auto parent = g.read<std::int32_t>("/filopodia/nodes/parent");
  const auto force = g.read<double>("/filopodia/nodes/force");
  std::vector<std::int32_t> local(id.size(), -1);
  for (std::size_t i = 0; i < id.size(); ++i) {
    const auto it = by_id.find(filo.data[i]);
    if (it == by_id.end())
      throw InputError(fmt::format("geometry.h5: /filopodia/nodes/filopodium[{}] = {} is not in /filopodia/filopodium/id",
                                   i, filo.data[i]));
    FilopodiumNodes& f = out[it->second];
    local[i] = static_cast<std::int32_t>(f.id.size());
    f.id.push_back(id.data[i]);
    f.position.push_back(row3(pos, i));
    f.radius.push_back(radius.data[i]);
    f.branch.push_back(branch.data[i]);
    const auto p = parent.data[i];
    if (p >= 0 && (static_cast<std::size_t>(p) >= i || filo.data[static_cast<std::size_t>(p)] != filo.data[i]))
      throw InputError(fmt::format("geometry.h5: node {} has parent {} of another filopodium or after it", i, p));
    f.parent.push_back(p < 0 ? -1 : local[static_cast<std::size_t>(p)]);
    f.force.push_back(row3(force, i));
  }
  return out;
}

std::unordered_map<std::int64_t, NodeState> read_node_states(const h5::Reader& d) {
  std::unordered_map<std::int64_t, NodeState> out;
  const auto id = d.read<std::int64_t>("/filopodia/nodes/id");
  const auto q = d.read<double>("/filopodia/nodes/orientation");
  const auto v = d.read<double>("/filopodia/nodes/velocity");
  for (std::size_t i = 0; i < id.size(); ++i) {
    NodeState s;
    s.rotation = from_wxyz(&q.data[4 * i]);
    for (int k = 0; k < 6; ++k) s.velocity(k) = v.data[6 * i + static_cast<std::size_t>(k)];
    out[id.data[i]] = s;
  }
  return out;
}

RestFrames read_rest_frames(const h5::Reader& d) {
  RestFrames r;
  if (d.has("/filopodia/bases/filopodium")) {
    const auto f = d.read<std::int32_t>("/filopodia/bases/filopodium");
    const auto q = d.read<double>("/filopodia/bases/rest_rotation");
    for (std::size_t i = 0; i < f.size(); ++i) r.base[f.data[i]] = from_wxyz(&q.data[4 * i]);
  }
  if (d.has("/filopodia/side_branches/filopodium")) {
    const auto f = d.read<std::int32_t>("/filopodia/side_branches/filopodium");
    const auto b = d.read<std::int32_t>("/filopodia/side_branches/branch");
    const auto q = d.read<double>("/filopodia/side_branches/rest_rotation");
    for (std::size_t i = 0; i < f.size(); ++i) r.branch[{f.data[i], b.data[i]}] = from_wxyz(&q.data[4 * i]);
  }
  return r;
}

void check_bases(const std::vector<FilopodiumNodes>& filopodia, const TetBody& body) {
  for (const auto& f : filopodia) {
    if (f.base_tetrahedron < 0 || f.base_tetrahedron >= body.tetrahedron_count())
      throw InputError(fmt::format("geometry.h5: filopodium {} has base tetrahedron {} but the body has {} tetrahedra",
                                   f.filopodium, f.base_tetrahedron, body.tetrahedron_count()));
  }
}

struct Output {
  const TetBody* body;
  Eigen::VectorXd x, v;
  std::vector<BeamModel> models;
  std::vector<FilopodiumBody> bodies;
  RestFrames rest;
  std::vector<SolverSummary> summaries;
  double first_step_s = 0.0;  ///< first accepted internal step (0: none, e.g. the initial step)
};

void write_output(const ModuleInvocation& inv, const Output& o) {
  h5::Writer w(inv.out, FileKind::deformation, inv.provenance());
  const TetBody& body = *o.body;
  const std::size_t nv = static_cast<std::size_t>(body.vertex_count());
  std::vector<double> x(o.x.data(), o.x.data() + o.x.size()), v(o.v.data(), o.v.data() + o.v.size()), rest;
  for (const auto& p : body.rest_vertices()) rest.insert(rest.end(), {p.x(), p.y(), p.z()});
  std::vector<std::int32_t> tets;
  for (const auto& t : body.tetrahedra()) tets.insert(tets.end(), t.begin(), t.end());
  w.write("/cell/vertices", x, {nv, 3});
  w.write("/cell/rest_vertices", rest, {nv, 3});
  w.write("/cell/velocities", v, {nv, 3});
  w.write("/cell/tetrahedra", tets, {tets.size() / 4, 4});
  const Eigen::Vector3d c = volume_centroid(body, o.x);
  w.write("/cell/centroid", std::vector<double>{c.x(), c.y(), c.z()}, {3});

  std::vector<std::int64_t> id;
  std::vector<double> position, orientation, velocity, radius;
  std::vector<std::int32_t> filopodium, branch, parent;
  for (std::size_t k = 0; k < o.models.size(); ++k) {
    const BeamModel& m = o.models[k];
    std::vector<Eigen::Vector3d> p;
    std::vector<NodeState> s;
    tree_node_states(m, o.bodies[k], body, o.x, p, s);
    const auto offset = static_cast<std::int32_t>(id.size());
    for (std::size_t i = 0; i < m.nodes.id.size(); ++i) {
      id.push_back(m.nodes.id[i]);
      position.insert(position.end(), {p[i].x(), p[i].y(), p[i].z()});
      const auto q = to_wxyz(s[i].rotation);
      orientation.insert(orientation.end(), q.begin(), q.end());
      for (int j = 0; j < 6; ++j) velocity.push_back(s[i].velocity(j));
      radius.push_back(m.nodes.radius[i]);
      filopodium.push_back(m.nodes.filopodium);
      branch.push_back(m.nodes.branch[i]);
      parent.push_back(m.nodes.parent[i] < 0 ? -1 : offset + m.nodes.parent[i]);
    }
  }
  const std::size_t nn = id.size();
  w.write("/filopodia/nodes/id", id, {nn});
  w.write("/filopodia/nodes/position", position, {nn, 3});
  w.write("/filopodia/nodes/orientation", orientation, {nn, 4});
  w.write("/filopodia/nodes/velocity", velocity, {nn, 6});
  w.write("/filopodia/nodes/radius", radius, {nn});
  w.write("/filopodia/nodes/filopodium", filopodium, {nn});
  w.write("/filopodia/nodes/branch", branch, {nn});
  w.write("/filopodia/nodes/parent", parent, {nn});
  // Rest frames of the filopodia present (dropped with their filopodium or branch).
  std::vector<std::int32_t> base_f, side_f, side_b;
  std::vector<double> base_q, side_q;
  for (const auto& m : o.models) {
    const auto f = m.nodes.filopodium;
    base_f.push_back(f);
    const auto q = to_wxyz(o.rest.base.at(f));
    base_q.insert(base_q.end(), q.begin(), q.end());
    std::vector<std::int32_t> branches(m.nodes.branch.begin(), m.nodes.branch.end());
    std::sort(branches.begin(), branches.end());
    branches.erase(std::unique(branches.begin(), branches.end()), branches.end());
    for (auto b : branches) {
      const auto it = o.rest.branch.find({f, b});
      if (it == o.rest.branch.end()) continue;
      side_f.push_back(f);
      side_b.push_back(b);
      const auto r = to_wxyz(it->second);
      side_q.insert(side_q.end(), r.begin(), r.end());
    }
  }
  w.write("/filopodia/bases/filopodium", base_f, {base_f.size()});
  w.write("/filopodia/bases/rest_rotation", base_q, {base_f.size(), 4});
  w.write("/filopodia/side_branches/filopodium", side_f, {side_f.size()});
  w.write("/filopodia/side_branches/branch", side_b, {side_f.size()});
  w.write("/filopodia/side_branches/rest_rotation", side_q, {side_f.size(), 4});
  if (o.first_step_s > 0.0) w.write("/integration/first_step_s", std::vector<double>{o.first_step_s}, {1});
  for (const auto& s : o.summaries) w.write_solver(s);
  w.commit();
}

BeamModelSettings beam_settings(const Params& p) {
  BeamModelSettings s;
  s.material.young_modulus_pn_per_um2 = p.deformation.young_modulus_filopodium_pn_per_um2();
  s.material.poisson = p.deformation.poisson_filopodium;
  s.material.density = p.deformation.density_pn_s2_per_um4();
  s.element_length_um = p.deformation.beam_element_length_um;
  s.compartment_um = p.growth.compartment_length_um;
  return s;
}

}  // namespace

BodyMaterial body_material(const DeformationParams& d) {
  BodyMaterial m;
  m.young_modulus_pn_per_um2 = d.young_modulus_cell_pn_per_um2();
  m.poisson = d.poisson_cell;
  m.density = d.density_pn_s2_per_um4();
  return m;
}

StepSettings step_settings(const Params& p) {
  StepSettings s;
  const double dt = p.run.delta_t_s;
  s.internal_steps = std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(dt / p.deformation.internal_step_s - 1e-9)));
  s.coupling.step_s = dt / static_cast<double>(s.internal_steps);
  s.coupling.damping.stiffness_s = p.deformation.rayleigh_stiffness_s;
  s.coupling.damping.mass_per_s = p.deformation.rayleigh_mass_per_s;
  s.coupling.viscosity_pn_s_per_um2 = p.deformation.viscosity_pn_s_per_um2();
  s.coupling.tolerance_um = p.deformation.coupling_tolerance_um;
  s.coupling.max_iterations = p.deformation.coupling_max_iterations;
  s.coupling.body_factorization = p.deformation.body_factorization == "per_run"          ? BodyFactorization::per_run
                                  : p.deformation.body_factorization == "per_global_step" ? BodyFactorization::per_global_step
                                                                                          : BodyFactorization::per_internal_step;
  return s;
}

StepResult advance(const TetBody& body, const Eigen::VectorXd& x0, const Eigen::VectorXd& v0,
                   std::vector<FilopodiumBody> filopodia, const StepLoads& loads, const StepSettings& settings) {
  CoupledSystem system(body, x0, v0, std::move(filopodia), settings.coupling);
  const BodySurface surface = body_surface(body);
  const std::vector<double> face_pressure = face_pressures(body, surface, loads.pressure);
  const auto handle_ids = handle_vertices(body);
  // The handle's rest centroid and its current rigid pose.
  Eigen::Vector3d rest_c = Eigen::Vector3d::Zero();
  std::vector<double> on_handle(static_cast<std::size_t>(body.vertex_count()), 0.0);
  for (auto i : handle_ids) {
    rest_c += body.rest_vertices()[static_cast<std::size_t>(i)];
    on_handle[static_cast<std::size_t>(i)] = 1.0;
  }
  rest_c /= static_cast<double>(handle_ids.size());
  const Eigen::Matrix3d R_start = best_fit_rotation(x0, body.rest_positions(), on_handle);
  Handle handle;
  handle.vertices = handle_ids;
  handle.targets.resize(handle_ids.size());
  handle.stiffness_pn_per_um = handle_stiffness_pn_per_um(body) / static_cast<double>(handle_ids.size());

  const double dt = settings.coupling.step_s * static_cast<double>(settings.internal_steps);  // ΔT
  Progress progress("ms of simulated time", static_cast<std::int64_t>(std::llround(dt * 1000.0)));
  const IntegrationReport ir = system.integrate(dt, [&](double s, const Eigen::VectorXd& x, Eigen::VectorXd& f, Handle& h) {
    const Eigen::Vector3d c = rest_c + loads.start_displacement + s * (loads.end_displacement - loads.start_displacement);
    const Eigen::Matrix3d R = exp_map(s * loads.rotation) * R_start;
    for (std::size_t k = 0; k < handle_ids.size(); ++k)
      h.targets[k] = c + R * (body.rest_vertices()[static_cast<std::size_t>(handle_ids[k])] - rest_c);
    f = pressure_forces(surface, face_pressure, x);
    progress.update(static_cast<std::int64_t>(std::llround(s * dt * 1000.0)));
  }, handle, settings.first_step_s);
  StepResult result;
  result.report = ir;
  result.x = system.body_positions();
  result.v = system.body_velocities();
  result.filopodia = system.filopodia();
  result.elastic_energy = system.elastic_energy();
  result.inverted = body.inverted_count(result.x);
  return result;
}

StepProblem load_step_problem(const Params& p, const h5::Reader& geometry, const h5::Reader* previous_file,
                              std::int64_t step) {
  const bool init = previous_file == nullptr;
  const auto seed = static_cast<std::uint64_t>(p.run.seed);
  CellInput cell;
  RestFrames rest;
  std::unordered_map<std::int64_t, NodeState> previous;
  if (init) {
    if (!geometry.has("/cell/vertices"))
      throw InputError("geometry.h5 of step 0 has no /cell/vertices: the body mesh is written by filogen-geometry --init");
    cell = read_cell(geometry, false);
  } else {
    cell = read_cell(*previous_file, true);
    previous = read_node_states(*previous_file);
    rest = read_rest_frames(*previous_file);
  }
  StepProblem problem([&] {
    try {
      return TetBody(cell.rest, cell.tetrahedra, body_material(p.deformation));
    } catch (const Error&) {
      rethrow_with_context(init ? "geometry.h5 /cell" : "deformation.h5 /cell");
    }
  }());
  const TetBody& body = problem.body;
  problem.x0 = std::move(cell.x);
  problem.v0 = std::move(cell.v);
  const auto filopodia_nodes = read_filopodia(geometry);
  check_bases(filopodia_nodes, body);
  const BeamModelSettings bs = beam_settings(p);
  // The beam models are built while another thread finds the body's boundary (TetBody caches
  // it), which the pressure loads need: 0.6 and 0.7 ms on the phospho-defective cell.
  parallel_for(2, default_threads(), [&](std::int64_t item) {
    if (item == 0) {
      body.boundary_faces();
      return;
    }
    for (const auto& f : filopodia_nodes) {
      try {
        problem.models.push_back(build_beam_model(f, previous, rest, body, problem.x0, bs));
      } catch (const Error&) {
        rethrow_with_context("geometry.h5 filopodium " + std::to_string(f.filopodium));
      }
    }
  });
  problem.rest = std::move(rest);
  for (const auto& m : problem.models)
    if (m.has_beam) {
      problem.beam_of_model.push_back(problem.beams.size());
      problem.beams.push_back(m.body);
    } else {
      problem.beam_of_model.push_back(SIZE_MAX);
    }
  problem.settings = step_settings(p);
  if (!init && previous_file->has("/integration/first_step_s"))
    problem.settings.first_step_s = previous_file->read<double>("/integration/first_step_s").data.at(0);
  else if (!init && p.deformation.rayleigh_stiffness_s > 0.0)
    // No earlier step to go by (step 1): the loads jump at the start of the step and the
    // stiffness-damped filopodia and body relax to them within r_K, so the first internal step
    // is tried at r_K/4 (from the nominal h it was redone 4 times on both presets).
    problem.settings.first_step_s = std::min(problem.settings.coupling.step_s, 0.25 * p.deformation.rayleigh_stiffness_s);
  if (!init) {
    const Trajectory trajectory(p.motion, seed, p.run.delta_t_s, static_cast<double>(step) * p.run.delta_t_s);
    StepLoads& loads = problem.loads;
    loads.start_displacement = trajectory.displacement_at(static_cast<double>(step - 1) * p.run.delta_t_s);
    loads.end_displacement = trajectory.displacement_at(static_cast<double>(step) * p.run.delta_t_s);
    loads.rotation = step_rotation(p.motion.rotation_rad, seed, step);
    loads.pressure = draw_pressure_field(body, body_surface(body), p.deformation.cell_pressure_pn_per_um2(), seed, step);
  }
  return problem;
}

void run(const ModuleInvocation& inv) {
  const Params& p = inv.params;
  const auto t0 = std::chrono::steady_clock::now();
  if (p.deformation.internal_step_s > p.run.delta_t_s)
    throw UsageError(fmt::format("[deformation] internal_step_s = {} must not exceed [run] delta_t_s = {}",
                                 p.deformation.internal_step_s, p.run.delta_t_s));
  StepProblem problem =
      load_step_problem(p, inv.open("geometry"), inv.init ? nullptr : &inv.open("deformation"), inv.step);
  problem.settings.coupling.factor_cache_dir = inv.cache_dir;  // per_run: the rest-state factor
  const TetBody& body = problem.body;
  Output out;
  out.body = &body;
  out.models = std::move(problem.models);
  if (inv.init) {
    out.x = problem.x0;
    out.v = problem.v0;
    for (const auto& m : out.models) out.bodies.push_back(m.body);
    out.rest = problem.rest;
    SolverSummary s;
    s.name = "deformation";
    s.status = SolverSummary::Status::not_run;
    s.message = "initial state: rest body, filopodia as placed by the geometry module";
    out.summaries.push_back(s);
    write_output(inv, out);
    return;
  }
  // ---- simulate ΔT --------------------------------------------------------------------------
  const StepSettings& settings = problem.settings;
  const auto& beam_of_model = problem.beam_of_model;
  const StepResult r = [&] {
    try {
      return advance(body, problem.x0, problem.v0, std::move(problem.beams), problem.loads, settings);
    } catch (const Error&) {
      rethrow_with_context(fmt::format("step {}", inv.step));
    }
  }();
  out.x = r.x;
  out.v = r.v;
  for (std::size_t k = 0; k < out.models.size(); ++k)
    out.bodies.push_back(beam_of_model[k] == SIZE_MAX ? out.models[k].body : r.filopodia[beam_of_model[k]]);
  out.rest = problem.rest;
  out.first_step_s = r.report.first_step_s;
  SolverSummary gs;
  gs.name = "gauss_seidel";
  const IntegrationReport& ir = r.report;
  gs.iterations = ir.max_iterations;
  gs.residual = ir.max_residual_um;
  gs.residual_unit = "um";
  gs.status = ir.converged ? SolverSummary::Status::converged : SolverSummary::Status::max_iterations;
  gs.message = fmt::format(
      "base coupling over {} internal steps (nominal h {:.4g} s): worst sweeps {}, predicted violation {:.3g} µm, "
      "actual violation after a step {:.3g} µm and {:.3g} rad",
      ir.steps, settings.coupling.step_s, ir.max_iterations, ir.max_residual_um, ir.max_violation_um,
      ir.max_violation_rad);
  out.summaries.push_back(gs);
  SolverSummary ie;
  ie.name = "implicit_euler";
  ie.iterations = ir.steps;
  ie.residual = static_cast<double>(r.inverted);
  ie.residual_unit = "inverted tetrahedra";
  ie.status = r.inverted == 0 ? SolverSummary::Status::converged : SolverSummary::Status::failed;
  ie.message = fmt::format(
      "{} internal steps (nominal h {:.4g} s, smallest {:.4g} s, {} redone shorter), elastic energy {:.4g} pN·µm, {} "
      "inverted tetrahedra, {} beam trees",
      ir.steps, settings.coupling.step_s, ir.smallest_step_s, ir.rejected_steps, r.elastic_energy, r.inverted,
      r.filopodia.size());
  out.summaries.push_back(ie);
  if (r.inverted > 0) log::warn("{} body tetrahedra are inverted after step {}", r.inverted, inv.step);
  if (ir.forced_steps > 0)
    log::warn("{} internal steps were taken at the smallest step {:.3g} s although they changed the beams or the body "
              "more than the step control allows",
              ir.forced_steps, settings.coupling.step_s / 4096.0);
  if (!ir.converged)
    log::warn("base coupling did not reach {} µm within {} Gauss–Seidel sweeps (left {:.3g} µm)",
              settings.coupling.tolerance_um, settings.coupling.max_iterations, ir.max_residual_um);
  write_output(inv, out);
  log::info("time in body assembly {:.3f} s, body factorization and solves {:.3f} s ({} factorizations), filopodia "
            "{:.3f} s, coupling {:.3f} s ({} compliance updates), update {:.3f} s",
            ir.times.body_assembly, ir.times.body_factorization, ir.times.factorizations, ir.times.trees,
            ir.times.coupling, ir.times.compliance_updates, ir.times.update);
  log::info("deformation step {}: {} internal steps ({} redone), {} filopodia, {:.3f} s", inv.step, ir.steps,
            ir.rejected_steps,
            out.models.size(), std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}

}  // namespace filogen::deformation
