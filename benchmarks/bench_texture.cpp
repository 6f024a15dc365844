// SPDX-License-Identifier: GPL-3.0-or-later
// filogen-bench-texture: wall time per step of the texture module (issue #5) against the paper's
// Table II (TM: 4 s per frame for the overexpressing cell, 28 s for the phospho-defective one).
//
// For each preset (examples/overexpressing.toml, examples/phospho_defective.toml) it builds a
// realistic synthetic scene without CGAL: a tetrahedral star body of the preset's [cell] size
// (semi-axes R·√e, R/√e, R·f, low-order radial roughness) and the preset's filopodia at the length
// they reach late in a run (overexpressing: 12 unbranched filopodia of r = 0.25 µm, 1.5 µm long;
// phospho-defective: 5 filopodia of r = 1.0 → 0.3 µm, 8 µm long, each with 2 side branches of
// 3 µm), at the preset's phantom voxel (0.126 µm). It times step 0 (rasterization, EDT, Perlin,
// seeding), then `--steps` steps, each with a new smooth deformation and a 0.2 µm translation of
// the body and 0.1 µm of filopodium growth (inverted tetrahedra, if the deformation makes any, are
// counted and printed), and prints per step the computation (advection,
// rasterization of M_b and of every M_φ, filopodium particles, labels and phantom), the write
// of texture.h5 (deflate-compressed images; the body particle carriers are links to step 0's
// file) and the read of the carriers back, the bytes per particle in memory and in the files, and
// the module's own step as the supervisor runs it (in process), with its parsing and validation.
// Usage: filogen-bench-texture [--threads T] [--steps S] [--preset overexpressing|phospho-defective]
#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <thread>

#include "common/huge_pages.h"
#include "common/h5.h"
#include "common/module_contract.h"
#include "common/sha256.h"
#include "common/params.h"
#include "common/schema.h"
#include "texture_module/synthetic.h"
#include "texture_module/texture.h"
#include "benchmarks/timing.h"

using namespace filogen;
using namespace filogen::texture;

namespace {

using bench::now_s;

struct Scene {
  TetMesh body;
  std::vector<Branch> branches;
};

Scene make_scene(const Params& p, bool phospho, double growth_um, Vec3 shift, double wobble) {
  const double R = p.cell.radius_um, e = p.cell.elongation, f = p.cell.flattening;
  const double a = R * std::sqrt(e), b = R / std::sqrt(e), c = R * f;
  const double rough = p.cell.roughness;
  Scene s;
  s.body = ellipsoid_mesh(a, b, c, 14, shift, [&](Vec3 d) {
    return 1.0 + rough * (0.6 * std::sin(3.0 * std::atan2(d.y, d.x)) * (1.0 - d.z * d.z) + 0.4 * d.x * d.y);
  });
  for (Vec3& v : s.body.vertices) {  // a smooth non-affine deformation of the step
    const Vec3 q = v - shift;
    v = v + wobble * Vec3{std::sin(0.3 * q.y), std::cos(0.25 * q.x), 0.3 * std::sin(0.2 * (q.x + q.y))};
  }
  const int n = phospho ? 5 : 12;
  for (int k = 1; k <= n; ++k) {
    const double phi = 2.0 * M_PI * (k - 0.5) / n;
    const Vec3 d{std::cos(phi), std::sin(phi), 0.0};
    const Vec3 base = shift + Vec3{0.98 * a * d.x, 0.98 * b * d.y, 0.0};
    if (phospho) {
      const double L = 8.0 + growth_um;
      s.branches.push_back(straight_branch(k, 0, base, d, L, 1.0, 0.3));
      for (int j = 1; j <= 2; ++j) {
        const double at = 2.5 * j;  // fork position along the mother
        const Vec3 side = normalized(d + (j == 1 ? 0.8 : -0.8) * Vec3{-d.y, d.x, 0.0});
        const double r = 1.0 - 0.7 * at / L;
        s.branches.push_back(straight_branch(k, j, base + at * d, side, 3.0 + growth_um, 0.6 * r, 0.2));
      }
    } else {
      s.branches.push_back(straight_branch(k, 0, base, d, 1.5 + growth_um, 0.25, 0.1));
    }
  }
  return s;
}

/// deformation.h5 of `step` holding the scene (node trees: the root is the primary branch's start,
/// a side branch hangs on its mother's node nearest to its start).
void write_deformation(const std::filesystem::path& file, std::int64_t step, const std::string& sha, const Scene& s) {
  h5::Provenance p;
  p.module = "filogen-bench-texture";
  p.step = step;
  p.params_sha256 = sha;
  std::vector<SyntheticNode> nodes;
  auto add = [&](Vec3 x, double r, std::int32_t k, std::int32_t j, std::int32_t parent) {
    const auto index = static_cast<std::int32_t>(nodes.size());
    nodes.push_back({index, x, r, k, j, parent});
    return index;
  };
  std::int32_t mother_start = -1;  // node index of the current primary branch's points[1]
  const Branch* mother = nullptr;
  for (const Branch& b : s.branches) {
    std::int32_t parent;
    if (b.branch == 0) {
      parent = add(b.points[0], b.radii[0], b.filopodium, 0, -1);
      mother = &b;
      mother_start = parent + 1;
    } else {
      std::size_t best = 1;
      for (std::size_t i = 1; i < mother->points.size(); ++i)
        if (norm(mother->points[i] - b.points[0]) < norm(mother->points[best] - b.points[0])) best = i;
      parent = mother_start + static_cast<std::int32_t>(best) - 1;
    }
    for (std::size_t i = 1; i < b.points.size(); ++i) parent = add(b.points[i], b.radii[i], b.filopodium, b.branch, parent);
  }
  write_rest_deformation(file, p, s.body, s.body.centroid(), nodes);
}

}  // namespace

int main(int argc, char** argv) {
  filogen::enable_huge_pages(argv);  // as the modules run (common/huge_pages.h)
  int threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  int steps = 5;
  std::string only;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--steps")) steps = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--preset")) only = argv[i + 1];
  }
  const std::filesystem::path tmp = std::filesystem::temp_directory_path() / "filogen-bench-texture";
  std::filesystem::create_directories(tmp);
  fmt::print("filogen-bench-texture: {} threads, {} steps per preset\n", threads, steps);
  struct Preset {
    const char* name;
    const char* file;
    bool phospho;
    double paper_s;
  };
  for (const Preset& preset : {Preset{"overexpressing", "overexpressing.toml", false, 4.0},
                               Preset{"phospho-defective", "phospho_defective.toml", true, 28.0}}) {
    if (!only.empty() && only != preset.name) continue;
    Params p = load_params(std::filesystem::path(FILOGEN_SOURCE_DIR) / "examples" / preset.file);
    resolve_run_draws(p);
    Scene scene = make_scene(p, preset.phospho, 0.0, {}, 0.0);
    double t0 = now_s();
    TextureFrame frame = initialize_texture(scene.body, scene.branches, p, threads);
    const double init_s = now_s() - t0;
    h5::Provenance prov;
    prov.module = "filogen-bench-texture";
    t0 = now_s();
    const auto step0 = tmp / "texture0.h5";  // holds the body particle carriers for the run
    write_texture(step0, prov, frame, p.texture.quantization, {}, std::nullopt);
    const double init_write_s = now_s() - t0;
    const auto step0_bytes = std::filesystem::file_size(step0);
    fmt::print("\n{}: body {} tetrahedra, {:.0f} µm³; {} branches; grid {} × {} × {} = {:.1f} M voxels of {} µm\n",
               preset.name, scene.body.tets.size(), scene.body.volume(), scene.branches.size(), frame.grid.n[0],
               frame.grid.n[1], frame.grid.n[2], frame.grid.size() / 1e6, frame.grid.voxel_um);
    fmt::print("  step 0: {} body particles ({} body voxels), {} filopodium particles; compute {:.3f} s (rasterize "
               "{:.3f}, EDT + Perlin {:.3f}, seeding {:.3f}, filopodia {:.3f}, labels {:.3f}, phantom {:.3f}), write {:.3f} s\n",
               frame.body.size(), frame.stats.body_voxels, frame.filopodium_labels.size(), init_s,
               frame.times.rasterize_body, frame.times.body_texture, frame.times.body_particles, frame.times.filopodia,
               frame.times.labels, frame.times.phantom, init_write_s);
    double sum_compute = 0, sum_write = 0, sum_read = 0, sum_validate = 0;
    std::vector<double> totals, computes;
    for (int s = 1; s <= steps; ++s) {
      scene = make_scene(p, preset.phospho, 0.1 * s, Vec3{0.2 * s, 0.05 * s, 0.0}, 0.01 * s);
      t0 = now_s();
      frame = advance_texture(std::move(frame), scene.body, scene.branches, p, threads);
      const double compute = now_s() - t0;
      t0 = now_s();
      write_texture(tmp / "texture.h5", prov, frame, p.texture.quantization, {}, step0);
      const double write = now_s() - t0;
      t0 = now_s();
      validate_file(tmp / "texture.h5", FileKind::texture);  // a full validation, values scanned in slabs
      const double validate = now_s() - t0;
      t0 = now_s();
      {
        // As the next step reads it: the carriers, through the links to step 0's file.
        const h5::Reader r(tmp / "texture.h5", FileKind::texture,
                           {"/particles/body/tetrahedron", "/particles/body/barycentric"});
        const auto tet = r.read<std::int32_t>("/particles/body/tetrahedron");
        const auto bary = r.read<float>("/particles/body/barycentric");
        if (tet.size() != frame.body.size() || bary.size() != 4 * frame.body.size()) return 1;
      }
      const double read = now_s() - t0;
      sum_compute += compute, sum_write += write, sum_read += read, sum_validate += validate;
      totals.push_back(compute + write + read);
      computes.push_back(compute);
      fmt::print("  step {}: compute {:.3f} s (inverted check {:.3f}, filopodia {:.3f}, labels with M_b {:.3f}, "
                 "phantom with the advection {:.3f}), "
                 "write {:.3f} s, read back {:.3f} s (validate_file alone: {:.3f} s); {} filopodium "
                 "particles, {} clipped, {} inverted tetrahedra\n",
                 s, compute, frame.times.body_particles, frame.times.filopodia, frame.times.labels,
                 frame.times.phantom, write, read, validate, frame.filopodium_labels.size(), frame.stats.clipped_particles,
                 frame.advection.inverted_tetrahedra);
    }
    const double per_step = (sum_compute + sum_write + sum_read) / steps;
    auto median = [](std::vector<double> v) {
      std::sort(v.begin(), v.end());
      return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
    };
    const auto file_bytes = std::filesystem::file_size(tmp / "texture.h5");
    const double nb = static_cast<double>(frame.body.size()), nf = static_cast<double>(frame.filopodium_labels.size());
    fmt::print("  per step: compute {:.3f} s + write {:.3f} s + read {:.3f} s = {:.3f} s; paper Table II {} s -> "
               "{:.0f}× faster (compute alone {:.0f}×); the write includes commit()'s schema check (structure on the "
               "re-opened file, values from the written buffers), the read the next step's validation of the carriers "
               "it reads through the links to step 0's file, kept for read<T>() (validate_file of every value alone "
               "{:.3f} s, common/h5)\n",
               sum_compute / steps, sum_write / steps, sum_read / steps, per_step, preset.paper_s,
               preset.paper_s / per_step, preset.paper_s * steps / sum_compute, sum_validate / steps);
    fmt::print("  median step: {:.3f} s in all ({:.0f}× faster than Table II), compute {:.3f} s ({:.0f}×)\n",
               median(totals), preset.paper_s / median(totals), median(computes), preset.paper_s / median(computes));
    fmt::print("  bytes per particle: body {} B in memory (tetrahedron 4 + barycentric 16; positions are computed "
               "as the phantom bins them, never stored), {} B in "
               "step 0's file (the carriers: tetrahedron + barycentric) and 0 B in later ones (links to step 0's), "
               "filopodium {} B (position 12 + label 2); texture.h5 of step 0 {:.1f} MB, of a later step {:.2f} MB "
               "= {:.2f} B per particle with the compressed images\n",
               sizeof(std::int32_t) + 4 * sizeof(float), sizeof(std::int32_t) + 4 * sizeof(float),
               3 * sizeof(float) + sizeof(std::uint16_t), step0_bytes / 1e6, file_bytes / 1e6,
               static_cast<double>(file_bytes) / (nb + nf));
    // The module itself, as the supervisor runs it (one invocation per step; here in process).
    const std::filesystem::path params_file = std::filesystem::path(FILOGEN_SOURCE_DIR) / "examples" / preset.file;
    const std::string sha = sha256_file(params_file);
    const auto d = [&](int i) { return (tmp / fmt::format("deformation{}.h5", i)).string(); };
    const auto t = [&](int i) { return (tmp / fmt::format("texture{}.h5", i)).string(); };
    write_deformation(d(0), 0, sha, make_scene(p, preset.phospho, 0.0, {}, 0.0));
    const double module_init =
        bench::module_wall_s(Module::texture, run,
                             {"--params", params_file.string(), "--step", "0", "--init", "--deformation", d(0), "--out",
                              t(0), "--log-level", "error"});
    std::vector<double> module_steps, module_parse;
    for (int s = 1; s <= steps; ++s) {
      write_deformation(d(s), s, sha, make_scene(p, preset.phospho, 0.1 * s, Vec3{0.2 * s, 0.05 * s, 0.0}, 0.01 * s));
      double parse_s = 0.0;
      module_steps.push_back(bench::module_wall_s(
          Module::texture, run,
          {"--params", params_file.string(), "--step", std::to_string(s), "--prev-deformation", d(s - 1),
           "--deformation", d(s), "--texture", t(s - 1), "--out", t(s), "--log-level", "error"},
          &parse_s));
      module_parse.push_back(parse_s);
      std::filesystem::remove(d(s - 1));
      if (s > 1) std::filesystem::remove(t(s - 1));  // step 0's holds the carriers the later ones link to
    }
    fmt::print("  module (parse + validate inputs + run + write, in process): step 0 {:.3f} s; later steps median {:.3f} s "
               "= {:.0f}× faster than Table II's {} s (parsing the parameters and validating the inputs, carriers "
               "mapped: median {:.3f} s)\n",
               module_init, median(module_steps), preset.paper_s / median(module_steps), preset.paper_s,
               median(module_parse));
  }
  std::filesystem::remove_all(tmp);
  return 0;
}
