// SPDX-License-Identifier: GPL-3.0-or-later
#include "supervisor/ground_truth.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <tuple>

#include "common/atomic_file.h"
#include "common/error.h"
#include "common/parallel.h"
#include "common/h5.h"
#include "common/log.h"
#include "common/module_contract.h"
#include "common/tiff_io.h"
#include "supervisor/manifest.h"

namespace filogen::supervisor {
namespace fs = std::filesystem;

std::string frame_digits(std::int64_t frame) { return fmt::format("{:03}", frame); }
std::string numbered_tif(const char* prefix, std::int64_t frame) { return fmt::format("{}{:03}.tif", prefix, frame); }

namespace {

/// The input indices whose voxel centres lie in each output voxel's cell along one axis, as
/// [first, last) clamped to the input grid, with `cells` the unclamped count (input centres in
/// the cell, inside the grid or not). An output voxel narrower than the input spacing may hold
/// no input centre: it takes the input voxel that holds its own centre (centre sampling).
struct AxisCover {
  std::vector<std::int64_t> first, last, cells;
};

AxisCover axis_cover(double in_origin, double in_step, std::int64_t in_count, double out_origin, double out_step,
                     std::int64_t out_count) {
  AxisCover c;
  for (std::int64_t i = 0; i < out_count; ++i) {
    const double centre = out_origin + static_cast<double>(i) * out_step;
    const double lo = (centre - 0.5 * out_step - in_origin) / in_step;
    const double hi = (centre + 0.5 * out_step - in_origin) / in_step;
    std::int64_t a = static_cast<std::int64_t>(std::ceil(lo)), b = static_cast<std::int64_t>(std::ceil(hi));
    if (b <= a) {  // no input centre inside: the voxel under the output centre
      a = static_cast<std::int64_t>(std::llround((centre - in_origin) / in_step));
      b = a + 1;
    }
    c.cells.push_back(b - a);
    c.first.push_back(std::clamp<std::int64_t>(a, 0, in_count));
    c.last.push_back(std::clamp<std::int64_t>(b, 0, in_count));
  }
  return c;
}

}  // namespace

void cover_labels(const LabelGrid& in, LabelGrid& out) {
  std::array<AxisCover, 3> cover;
  for (int a = 0; a < 3; ++a)
    cover[a] = axis_cover(in.origin_um[a], in.voxel_size_um[a], in.shape[a], out.origin_um[a], out.voxel_size_um[a],
                          out.shape[a]);
  out.data.assign(static_cast<std::size_t>(out.shape[0] * out.shape[1] * out.shape[2]), 0);
  // Output planes on all threads (each output voxel depends on its own input cells only).
  parallel_for(out.shape[0], default_threads(), [&](std::int64_t z) {
    std::vector<std::pair<std::uint16_t, std::int64_t>> counts;  // branch label → covered input voxels
    auto o = static_cast<std::size_t>(z * out.shape[1] * out.shape[2]);
    for (std::int64_t y = 0; y < out.shape[1]; ++y)
      for (std::int64_t x = 0; x < out.shape[2]; ++x, ++o) {
        const auto zi = static_cast<std::size_t>(z), yi = static_cast<std::size_t>(y), xi = static_cast<std::size_t>(x);
        const std::int64_t cells = cover[0].cells[zi] * cover[1].cells[yi] * cover[2].cells[xi];
        std::int64_t body = 0;
        counts.clear();
        for (std::int64_t iz = cover[0].first[zi]; iz < cover[0].last[zi]; ++iz)
          for (std::int64_t iy = cover[1].first[yi]; iy < cover[1].last[yi]; ++iy) {
            const std::uint16_t* row = in.data.data() + (iz * in.shape[1] + iy) * in.shape[2];
            for (std::int64_t ix = cover[2].first[xi]; ix < cover[2].last[xi]; ++ix) {
              const std::uint16_t label = row[ix];
              if (label == 0) continue;
              if (label == kBodyLabel) {
                ++body;
                continue;
              }
              auto it = std::find_if(counts.begin(), counts.end(), [&](const auto& c) { return c.first == label; });
              if (it == counts.end()) counts.emplace_back(label, 1);
              else ++it->second;
            }
          }
        if (!counts.empty()) {
          // The branch covering most input voxels; ties go to the lower label.
          auto best = counts.front();
          for (const auto& c : counts)
            if (c.second > best.second || (c.second == best.second && c.first < best.first)) best = c;
          out.data[o] = best.first;
        } else if (2 * body >= cells && body > 0) {
          out.data[o] = kBodyLabel;
        }
      }
  });
}

std::int64_t completed_frames(const fs::path& out) {
  const fs::path manifest_file = out / "manifest.json";
  if (!fs::exists(manifest_file))
    throw InputError(fmt::format("{} is not a filogen run folder: {} is missing", out.string(), manifest_file.string()));
  const Manifest m = Manifest::load(manifest_file);
  if (m.frames < 1) throw InputError(fmt::format("{}: frames = {}, expected at least 1", manifest_file.string(), m.frames));
  for (std::int64_t s = 0; s < m.frames; ++s)
    for (Module mod : all_modules) {
      const ModuleRecord* r = m.find(s, mod);
      if (!r)
        throw InputError(fmt::format("{}: incomplete run: step {} {} has no completed record in {} (continue it with "
                                     "`filogen resume {}`)",
                                     out.string(), s, to_string(mod), manifest_file.string(), out.string()));
      if (!fs::exists(out / r->output))
        throw InputError(fmt::format("{}: incomplete run: step {} {} output {} is missing", out.string(), s,
                                     to_string(mod), (out / r->output).string()));
    }
  return m.frames;
}

namespace {

std::array<double, 3> attribute3(const h5::Reader& r, const std::string& dataset, const std::string& name) {
  const std::vector<double> v = r.attribute(dataset, name);
  if (v.size() != 3) throw InputError(fmt::format("{}@{}: expected 3 values, got {}", dataset, name, v.size()));
  return {v[0], v[1], v[2]};
}

using BranchKey = std::pair<std::int32_t, std::int32_t>;  // (filopodium k, branch j)

struct BranchHistory {
  std::int32_t parent_branch = -1;
  std::uint16_t label = 0;
  std::int64_t first = -1, last = -1;
};

std::string num(double v) { return fmt::format("{:.6g}", v); }

}  // namespace

LabelGrid camera_mask(const fs::path& texture_file, const fs::path& image_file) {
  LabelGrid phantom, mask;
  {
    h5::Reader tex(texture_file, FileKind::texture, {"/labels"});
    const auto labels = tex.read<std::uint16_t>("/labels");
    for (int a = 0; a < 3; ++a) phantom.shape[a] = static_cast<std::int64_t>(labels.dim(a));
    phantom.voxel_size_um = attribute3(tex, "/labels", "voxel_size_um");
    phantom.origin_um = attribute3(tex, "/labels", "origin_um");
    phantom.data = labels.data;
  }
  {
    h5::Reader img(image_file, FileKind::image);
    const auto& dims = img.summary().dims;
    mask.shape = {dims.at("nz"), dims.at("ny"), dims.at("nx")};
    mask.voxel_size_um = attribute3(img, "/image", "voxel_size_um");
    mask.origin_um = attribute3(img, "/image", "origin_um");
  }
  for (int a = 0; a < 3; ++a)
    if (!(phantom.voxel_size_um[a] > 0) || !(mask.voxel_size_um[a] > 0))
      throw InputError(fmt::format("{} and {}: voxel_size_um must be positive", texture_file.string(),
                                   image_file.string()));
  cover_labels(phantom, mask);
  return mask;
}

bool ground_truth_present(const fs::path& out, std::int64_t frames) {
  for (const char* f : {"tips.csv", "lengths.csv", "lifetimes.csv", "events.csv"})
    if (!fs::exists(out / "tracks" / f)) return false;
  for (std::int64_t s = 0; s < frames; ++s)
    if (!fs::exists(out / "masks" / numbered_tif("mask_t", s))) return false;
  return true;
}

void write_ground_truth(const fs::path& out) {
  const std::int64_t frames = completed_frames(out);
  fs::create_directories(out / "masks");
  fs::create_directories(out / "tracks");

  std::string tips = "filopodium,branch,parent_branch,frame,x_um,y_um,z_um\n";
  std::string lengths = "filopodium,branch,frame,length_um,in_mask\n";
  std::int64_t branch_frames = 0, missing_from_mask = 0;
  std::map<BranchKey, BranchHistory> history;
  std::map<std::int32_t, std::int32_t> previous_state;  // filopodium → state at the previous frame
  std::vector<std::tuple<std::int64_t, int, std::int32_t, std::int32_t, std::int32_t>> events;
  // events: (frame, order, filopodium, branch, parent_branch); order 0 appearance, 1 branching,
  // 2 retraction_start, 3 disappearance — sorted before writing.
  double delta_t_s = 0.0;

  for (std::int64_t s = 0; s < frames; ++s) {
    // Mask on the camera grid (centre sampling of the phantom labels).
    const LabelGrid mask =
        camera_mask(StepPaths::file(out, s, FileKind::texture), StepPaths::file(out, s, FileKind::image));
    std::vector<char> in_mask(65536, 0);
    for (std::uint16_t v : mask.data) in_mask[v] = 1;
    tiff::write_imagej_tiff(out / "masks" / numbered_tif("mask_t", s), mask.data.data(), mask.shape,
                            mask.voxel_size_um);

    // Branches present at this frame (geometry) and their tips (deformed positions).
    h5::Reader geo(StepPaths::file(out, s, FileKind::geometry), FileKind::geometry);
    if (s == 0) delta_t_s = geo.provenance().delta_t_s;
    const auto b_fil = geo.read<std::int32_t>("/filopodia/branches/filopodium");
    const auto b_br = geo.read<std::int32_t>("/filopodia/branches/branch");
    const auto b_par = geo.read<std::int32_t>("/filopodia/branches/parent_branch");
    const auto b_len = geo.read<double>("/filopodia/branches/length");
    const auto b_lab = geo.read<std::uint16_t>("/filopodia/branches/label");
    const auto f_id = geo.read<std::int32_t>("/filopodia/filopodium/id");
    const auto f_state = geo.read<std::int32_t>("/filopodia/filopodium/state");

    h5::Reader def(StepPaths::file(out, s, FileKind::deformation), FileKind::deformation);
    const auto n_pos = def.read<double>("/filopodia/nodes/position");
    const auto n_fil = def.read<std::int32_t>("/filopodia/nodes/filopodium");
    const auto n_br = def.read<std::int32_t>("/filopodia/nodes/branch");
    const auto n_par = def.read<std::int32_t>("/filopodia/nodes/parent");
    const std::size_t n_nodes = n_fil.size();
    // A node is a branch tip when no other node of the same branch has it as parent; the tip
    // of a branch is its last such node in file order (there is one in a valid tree).
    std::vector<char> has_child(n_nodes, 0);
    for (std::size_t i = 0; i < n_nodes; ++i) {
      const std::int32_t p = n_par.data[i];
      if (p >= 0 && static_cast<std::size_t>(p) < n_nodes && static_cast<std::size_t>(p) != i &&
          n_fil.data[static_cast<std::size_t>(p)] == n_fil.data[i] && n_br.data[static_cast<std::size_t>(p)] == n_br.data[i])
        has_child[static_cast<std::size_t>(p)] = 1;
    }
    std::map<BranchKey, std::size_t> tip;
    for (std::size_t i = 0; i < n_nodes; ++i)
      if (!has_child[i]) tip[{n_fil.data[i], n_br.data[i]}] = i;

    std::set<BranchKey> present;
    for (std::size_t b = 0; b < b_fil.size(); ++b) {
      const BranchKey key{b_fil.data[b], b_br.data[b]};
      if (!present.insert(key).second) {
        log::warn("step {}: branch {} of filopodium {} is listed twice in geometry.h5; the first entry is used", s,
                  key.second, key.first);
        continue;
      }
      BranchHistory& h = history[key];
      if (h.first < 0) {
        h.first = s;
        h.parent_branch = b_par.data[b];
        h.label = b_lab.data[b];
        events.emplace_back(s, key.second == 0 ? 0 : 1, key.first, key.second, b_par.data[b]);
      }
      h.last = s;
      const bool visible = in_mask[b_lab.data[b]] != 0;
      ++branch_frames;
      missing_from_mask += visible ? 0 : 1;
      lengths += fmt::format("{},{},{},{},{}\n", key.first, key.second, s, num(b_len.data[b]), visible ? 1 : 0);
      const auto t = tip.find(key);
      if (t != tip.end()) {
        const double* p = &n_pos.data[3 * t->second];
        tips += fmt::format("{},{},{},{},{},{},{}\n", key.first, key.second, b_par.data[b], s, num(p[0]), num(p[1]),
                            num(p[2]));
      }
    }
    for (std::size_t f = 0; f < f_id.size(); ++f) {
      const auto it = previous_state.find(f_id.data[f]);
      if (f_state.data[f] == 1 && (it == previous_state.end() || it->second != 1))
        events.emplace_back(s, 2, f_id.data[f], -1, -1);
      previous_state[f_id.data[f]] = f_state.data[f];
    }
    for (const auto& [key, h] : history)
      if (h.last == s - 1 && !present.count(key)) events.emplace_back(s, 3, key.first, key.second, h.parent_branch);
  }

  std::string lifetimes =
      "filopodium,branch,parent_branch,label,first_frame,last_frame,lifetime_frames,lifetime_s,ends_before_run_end\n";
  for (const auto& [key, h] : history)
    lifetimes += fmt::format("{},{},{},{},{},{},{},{},{}\n", key.first, key.second, h.parent_branch, h.label, h.first,
                             h.last, h.last - h.first + 1, num(static_cast<double>(h.last - h.first) * delta_t_s),
                             h.last < frames - 1 ? 1 : 0);
  std::sort(events.begin(), events.end());
  static const char* names[] = {"appearance", "branching", "retraction_start", "disappearance"};
  std::string ev = "frame,event,filopodium,branch,parent_branch\n";
  for (const auto& [frame, order, k, j, p] : events)
    ev += fmt::format("{},{},{},{},{}\n", frame, names[order], k, j, p);

  write_file_atomically(out / "tracks" / "tips.csv", tips);
  write_file_atomically(out / "tracks" / "lengths.csv", lengths);
  write_file_atomically(out / "tracks" / "lifetimes.csv", lifetimes);
  write_file_atomically(out / "tracks" / "events.csv", ev);
  log::info("ground truth: {} masks in {}, {} branches in {}", frames, (out / "masks").string(), history.size(),
            (out / "tracks").string());
  if (missing_from_mask > 0)
    log::info("ground truth: {} of {} branch-frames have no voxel in the masks (no voxel outside the body in "
              "the phantom; lengths.csv in_mask = 0)",
              missing_from_mask, branch_frames);
}

}  // namespace filogen::supervisor
