// SPDX-License-Identifier: GPL-3.0-or-later
#include "texture_module/synthetic.h"

#include <algorithm>
#include <cmath>

namespace filogen::texture {

TetMesh ellipsoid_mesh(double a, double b, double c, int cells, Vec3 centre, const std::function<double(Vec3)>& radial) {
  TetMesh m;
  const int n = cells + 1;
  auto id = [&](int i, int j, int k) { return static_cast<std::int32_t>((k * n + j) * n + i); };
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        Vec3 p{-1.0 + 2.0 * i / cells, -1.0 + 2.0 * j / cells, -1.0 + 2.0 * k / cells};
        const double l2 = norm(p), linf = std::max({std::abs(p.x), std::abs(p.y), std::abs(p.z)});
        if (l2 > 0.0) p = (linf / l2) * p;
        if (radial && l2 > 0.0) p = radial(normalized(p)) * p;
        m.vertices.push_back(centre + Vec3{a * p.x, b * p.y, c * p.z});
      }
  static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int k = 0; k < cells; ++k)
    for (int j = 0; j < cells; ++j)
      for (int i = 0; i < cells; ++i)
        for (const auto& perm : perms) {
          // From the cell's corner nearest the centre towards the farthest, so that the six
          // tetrahedra share the cell's radial diagonal (with a tangential one, the radial map
          // folds the cube's corner cells into inverted tetrahedra). Reflecting the Kuhn
          // triangulation per axis keeps every face's triangulation, so the mesh stays conforming.
          const int cell[3] = {i, j, k};
          int x[3], step[3];
          for (int a = 0; a < 3; ++a) {
            const bool negative = 2 * cell[a] + 1 < cells;
            x[a] = negative ? cell[a] + 1 : cell[a];
            step[a] = negative ? -1 : +1;
          }
          std::array<std::int32_t, 4> t;
          t[0] = id(x[0], x[1], x[2]);
          for (int s = 0; s < 3; ++s) {
            x[perm[s]] += step[perm[s]];
            t[static_cast<std::size_t>(s + 1)] = id(x[0], x[1], x[2]);
          }
          m.tets.push_back(t);
          if (m.signed_volume(m.tets.size() - 1) < 0.0) std::swap(m.tets.back()[2], m.tets.back()[3]);
        }
  return m;
}

Branch straight_branch(std::int32_t filopodium, std::int32_t branch, Vec3 base, Vec3 direction, double length_um,
                       double r_base_um, double r_tip_um, double node_spacing_um) {
  Branch b;
  b.filopodium = filopodium;
  b.branch = branch;
  b.label = static_cast<std::uint16_t>(100 * filopodium + branch);
  const Vec3 d = normalized(direction);
  const auto nodes = std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(length_um / node_spacing_um - 1e-9)));
  for (std::int64_t i = 0; i <= nodes; ++i) {
    const double s = std::min(length_um, static_cast<double>(i) * node_spacing_um);
    b.points.push_back(base + s * d);
    b.radii.push_back(r_base_um + (r_tip_um - r_base_um) * s / length_um);
  }
  return b;
}

void write_rest_deformation(const std::filesystem::path& file, const h5::Provenance& provenance, const TetMesh& body,
                            Vec3 centroid, const std::vector<SyntheticNode>& nodes) {
  h5::Writer w(file, FileKind::deformation, provenance);
  std::vector<double> v;
  for (const Vec3& q : body.vertices) v.insert(v.end(), {q.x, q.y, q.z});
  std::vector<std::int32_t> t;
  for (const auto& q : body.tets) t.insert(t.end(), q.begin(), q.end());
  const std::size_t nv = body.vertices.size(), nn = nodes.size();
  w.write("/cell/vertices", v, {nv, 3});
  w.write("/cell/rest_vertices", v, {nv, 3});
  w.write("/cell/velocities", std::vector<double>(3 * nv, 0.0), {nv, 3});
  w.write("/cell/tetrahedra", t, {body.tets.size(), 4});
  w.write("/cell/centroid", std::vector<double>{centroid.x, centroid.y, centroid.z}, {3});
  std::vector<std::int64_t> id;
  std::vector<double> pos, orient, vel, rad;
  std::vector<std::int32_t> k, j, par;
  for (const SyntheticNode& n : nodes) {
    id.push_back(n.id);
    pos.insert(pos.end(), {n.position.x, n.position.y, n.position.z});
    orient.insert(orient.end(), {1, 0, 0, 0});
    vel.insert(vel.end(), {0, 0, 0, 0, 0, 0});
    rad.push_back(n.radius_um);
    k.push_back(n.filopodium);
    j.push_back(n.branch);
    par.push_back(n.parent);
  }
  w.write("/filopodia/nodes/id", id, {nn});
  w.write("/filopodia/nodes/position", pos, {nn, 3});
  w.write("/filopodia/nodes/orientation", orient, {nn, 4});
  w.write("/filopodia/nodes/velocity", vel, {nn, 6});
  w.write("/filopodia/nodes/radius", rad, {nn});
  w.write("/filopodia/nodes/filopodium", k, {nn});
  w.write("/filopodia/nodes/branch", j, {nn});
  w.write("/filopodia/nodes/parent", par, {nn});
  w.commit();
}

}  // namespace filogen::texture
