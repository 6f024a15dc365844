// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/filopodia.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "common/error.h"
#include "common/rng.h"

namespace filogen::texture {

double Branch::length() const {
  double l = 0.0;
  for (std::size_t i = 1; i < points.size(); ++i) l += norm(points[i] - points[i - 1]);
  return l;
}

std::vector<Branch> read_branches(const h5::Reader& r, const std::string& what) {
  const auto pos = r.read<double>("/filopodia/nodes/position");
  const auto rad = r.read<double>("/filopodia/nodes/radius");
  const auto filo = r.read<std::int32_t>("/filopodia/nodes/filopodium");
  const auto br = r.read<std::int32_t>("/filopodia/nodes/branch");
  const auto parent = r.read<std::int32_t>("/filopodia/nodes/parent");
  const std::size_t n = pos.dim(0);
  auto point = [&](std::size_t i) { return Vec3{pos.data[3 * i], pos.data[3 * i + 1], pos.data[3 * i + 2]}; };
  std::map<std::pair<std::int32_t, std::int32_t>, std::int32_t> head;  // (k, j) → first node
  std::vector<std::int32_t> next(n, -1);                                // child on the same branch
  for (std::size_t i = 0; i < n; ++i) {
    if (!(rad.data[i] > 0.0))
      throw InputError(fmt::format("{}: /filopodia/nodes/radius[{}] = {} must be positive", what, i, rad.data[i]));
    const std::int32_t p = parent.data[i];
    if (p < 0) continue;  // the root: the base of filopodium k
    const auto key = std::make_pair(filo.data[i], br.data[i]);
    const auto pu = static_cast<std::size_t>(p);
    const bool continues = parent.data[pu] >= 0 && filo.data[pu] == filo.data[i] && br.data[pu] == br.data[i];
    if (filo.data[pu] != filo.data[i])
      throw InputError(fmt::format("{}: /filopodia/nodes/parent[{}] = {} belongs to filopodium {}, not {}", what, i, p,
                                   filo.data[pu], filo.data[i]));
    if (continues) {
      if (next[pu] >= 0)
        throw InputError(fmt::format("{}: nodes {} and {} both continue node {} on branch {} of filopodium {}", what,
                                     next[pu], i, p, br.data[i], filo.data[i]));
      next[pu] = static_cast<std::int32_t>(i);
    } else {
      if (head.count(key))
        throw InputError(fmt::format("{}: branch {} of filopodium {} starts twice (nodes {} and {})", what, key.second,
                                     key.first, head[key], i));
      head[key] = static_cast<std::int32_t>(i);
    }
  }
  std::vector<Branch> out;
  for (const auto& [key, first] : head) {
    const auto [k, j] = key;
    if (k < 1 || j < 0 || j >= 100 || 100 * static_cast<std::int64_t>(k) + j > 65535)
      throw InputError(fmt::format("{}: filopodium {} branch {} has no label in the coding 100·k + j (k ≥ 1, "
                                   "0 ≤ j < 100, 100·k + j ≤ 65535)",
                                   what, k, j));
    Branch b;
    b.filopodium = k;
    b.branch = j;
    b.label = static_cast<std::uint16_t>(100 * k + j);
    // The branch starts at its parent node (the base, or the mother's node at the fork) with its
    // own first radius: a side branch is not as thick as its mother where it leaves it.
    const auto start = static_cast<std::size_t>(parent.data[static_cast<std::size_t>(first)]);
    b.points.push_back(point(start));
    b.radii.push_back(rad.data[static_cast<std::size_t>(first)]);
    std::size_t guard = 0;
    for (std::int32_t i = first; i >= 0; i = next[static_cast<std::size_t>(i)]) {
      if (++guard > n) throw InputError(fmt::format("{}: the nodes of branch {} of filopodium {} form a cycle", what, j, k));
      b.points.push_back(point(static_cast<std::size_t>(i)));
      b.radii.push_back(rad.data[static_cast<std::size_t>(i)]);
    }
    out.push_back(std::move(b));
  }
  std::sort(out.begin(), out.end(), [](const Branch& a, const Branch& b) { return a.label < b.label; });
  return out;
}

Surface branch_surface(const Branch& b, double min_spacing_um) {
  constexpr int kCircle = 10;
  Surface s;
  if (b.points.size() < 2) return s;
  // Keep points at least min_spacing apart along the arc; always the first and the tip.
  std::vector<std::size_t> keep{0};
  double since = 0.0;
  for (std::size_t i = 1; i + 1 < b.points.size(); ++i) {
    since += norm(b.points[i] - b.points[i - 1]);
    if (since >= min_spacing_um) {
      keep.push_back(i);
      since = 0.0;
    }
  }
  const std::size_t last = b.points.size() - 1;
  if (keep.size() >= 2 && since + norm(b.points[last] - b.points[last - 1]) < 0.5 * min_spacing_um) keep.pop_back();
  keep.push_back(last);
  std::vector<Vec3> q;
  std::vector<double> r;
  for (std::size_t i : keep)
    if (q.empty() || norm(b.points[i] - q.back()) > 1e-9) {
      q.push_back(b.points[i]);
      r.push_back(b.radii[i]);
    }
  if (q.size() < 2) return s;
  const std::size_t m = q.size() - 1;
  Vec3 u;
  for (std::size_t k = 0; k <= m; ++k) {
    const Vec3 n = normalized(k == 0 ? q[1] - q[0] : (k == m ? q[m] - q[m - 1] : q[k + 1] - q[k - 1]));
    u = k == 0 ? any_perpendicular(n) : normalized(u - dot(u, n) * n);  // parallel transport
    if (norm(u) < 0.5 || std::abs(dot(u, n)) > 1e-6) u = any_perpendicular(n);
    const Vec3 w = cross(n, u);
    for (int i = 0; i < kCircle; ++i) {
      const double t = 2.0 * M_PI * i / kCircle;
      s.vertices.push_back(q[k] + r[k] * (std::cos(t) * u + std::sin(t) * w));
    }
  }
  const auto base_centre = static_cast<std::int32_t>(s.vertices.size());
  s.vertices.push_back(q[0]);
  s.vertices.push_back(q[m]);
  auto v = [](std::size_t k, int i) { return static_cast<std::int32_t>(k * kCircle + static_cast<std::size_t>((i + kCircle) % kCircle)); };
  for (std::size_t k = 0; k < m; ++k)
    for (int i = 0; i < kCircle; ++i) {
      s.triangles.push_back({v(k, i), v(k, i + 1), v(k + 1, i)});
      s.triangles.push_back({v(k, i + 1), v(k + 1, i + 1), v(k + 1, i)});
    }
  for (int i = 0; i < kCircle; ++i) {
    s.triangles.push_back({base_centre, v(0, i + 1), v(0, i)});
    s.triangles.push_back({base_centre + 1, v(m, i), v(m, i + 1)});
  }
  return s;
}

void branch_particles(const Branch& b, double m_axial_per_um, double m_radial_per_um2, std::uint64_t seed,
                      std::vector<float>& positions, std::vector<std::uint16_t>& labels) {
  if (b.points.size() < 2) return;
  const double spacing = 1.0 / m_axial_per_um;
  const double total = b.length();
  double cumulative = 0.0;
  std::size_t seg = 0;
  double seg_start = 0.0;  // arc length at points[seg]
  auto seg_length = [&](std::size_t k) { return norm(b.points[k + 1] - b.points[k]); };
  for (std::uint64_t i = 0;; ++i) {
    const double s = (static_cast<double>(i) + 0.5) * spacing;
    if (s >= total) break;
    while (seg + 2 < b.points.size() && seg_start + seg_length(seg) < s) seg_start += seg_length(seg++);
    const double len = seg_length(seg);
    const double f = len > 0.0 ? std::clamp((s - seg_start) / len, 0.0, 1.0) : 0.0;
    const double r = (1.0 - f) * b.radii[seg] + f * b.radii[seg + 1];
    const double before = std::floor(cumulative);
    cumulative += m_radial_per_um2 * r * r;
    const auto count = static_cast<std::int64_t>(std::floor(cumulative) - before);
    if (count <= 0) continue;
    const Vec3 t = normalized(b.points[seg + 1] - b.points[seg]);
    const Vec3 u = any_perpendicular(t), w = cross(t, u);
    const Vec3 centre = b.points[seg] + (f * len) * t;
    Rng rng(seed, "texture-filopodia", 0, (static_cast<std::uint64_t>(b.label) << 32) | i);
    for (std::int64_t k = 0; k < count; ++k) {
      const double rho = r * std::sqrt(rng.uniform()), phi = 2.0 * M_PI * rng.uniform();
      // Axial jitter over the disc spacing, kept on the branch.
      const double a = std::clamp(s + (rng.uniform() - 0.5) * spacing, 0.0, total) - s;
      const Vec3 p = centre + a * t + (rho * std::cos(phi)) * u + (rho * std::sin(phi)) * w;
      positions.insert(positions.end(), {static_cast<float>(p.x), static_cast<float>(p.y), static_cast<float>(p.z)});
      labels.push_back(b.label);
    }
  }
}

}  // namespace filogen::texture
