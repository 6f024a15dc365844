// SPDX-License-Identifier: GPL-3.0-or-later
#include "deformation_module/loads.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

#include "common/error.h"
#include "common/rng.h"

namespace filogen::deformation {
double body_volume_um3(const TetBody& body) {
  double v = 0.0;
  for (double w : body.lumped_volume_um3()) v += w;
  return v;
}

double equivalent_radius_um(const TetBody& body) { return std::cbrt(3.0 * body_volume_um3(body) / (4.0 * M_PI)); }

Eigen::Vector3d volume_centroid(const TetBody& body, const Eigen::VectorXd& x) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  const auto& vol = body.lumped_volume_um3();
  for (std::size_t i = 0; i < vol.size(); ++i) c += vol[i] * x.segment<3>(3 * static_cast<Eigen::Index>(i));
  return c / body_volume_um3(body);
}

BodySurface body_surface(const TetBody& body) {
  BodySurface s;
  s.faces = body.boundary_faces();
  std::vector<char> on(body.vertex_count(), 0);
  for (const auto& f : s.faces)
    for (auto v : f) on[v] = 1;
  for (int i = 0; i < body.vertex_count(); ++i)
    if (on[i]) s.vertices.push_back(i);
  return s;
}

double PressureField::at(const Eigen::Vector3d& X) const {
  double p = 0.0;
  for (std::size_t k = 0; k < centres.size(); ++k)
    p += amplitudes[k] * std::exp(-(X - centres[k]).squaredNorm() / (2.0 * width_um * width_um));
  return p;
}

PressureField draw_pressure_field(const TetBody& body, const BodySurface& surface, double magnitude,
                                  std::uint64_t seed, std::int64_t step, int bump_count) {
  PressureField f;
  f.width_um = 0.35 * equivalent_radius_um(body);
  if (surface.vertices.empty() || magnitude == 0.0) return f;
  Rng rng(seed, "deformation.pressure", static_cast<std::uint64_t>(step), 0);
  for (int k = 0; k < bump_count; ++k) {
    f.centres.push_back(body.rest_vertices()[surface.vertices[rng.below(surface.vertices.size())]]);
    f.amplitudes.push_back(rng.uniform(-1.0, 1.0));
  }
  double peak = 0.0;
  for (auto v : surface.vertices) peak = std::max(peak, std::abs(f.at(body.rest_vertices()[v])));
  if (peak > 0.0)
    for (auto& a : f.amplitudes) a *= magnitude / peak;
  return f;
}

std::vector<double> face_pressures(const TetBody& body, const BodySurface& surface, const PressureField& field) {
  std::vector<double> p(surface.faces.size(), 0.0);
  if (field.centres.empty()) return p;
  const auto& X = body.rest_vertices();
  for (std::size_t i = 0; i < surface.faces.size(); ++i) {
    const auto& face = surface.faces[i];
    p[i] = field.at((X[face[0]] + X[face[1]] + X[face[2]]) / 3.0);
  }
  return p;
}

Eigen::VectorXd pressure_forces(const BodySurface& surface, const std::vector<double>& face_pressure,
                                const Eigen::VectorXd& x) {
  if (face_pressure.size() != surface.faces.size())
    throw std::invalid_argument("pressure_forces: one pressure per surface face expected");
  Eigen::VectorXd f = Eigen::VectorXd::Zero(x.size());
  for (std::size_t i = 0; i < surface.faces.size(); ++i) {
    const auto& face = surface.faces[i];
    const double p = face_pressure[i];
    if (p == 0.0) continue;
    const Eigen::Vector3d a = x.segment<3>(3 * face[0]), b = x.segment<3>(3 * face[1]), c = x.segment<3>(3 * face[2]);
    const Eigen::Vector3d area_normal = 0.5 * (b - a).cross(c - a);  // |.| = area, outward
    const Eigen::Vector3d share = -p * area_normal / 3.0;
    for (auto v : face) f.segment<3>(3 * v) += share;
  }
  return f;
}

Trajectory::Trajectory(const MotionParams& motion, std::uint64_t seed, double dt, double t_end) {
  if (motion.trajectory == "csv") {
    const std::filesystem::path path = motion.trajectory_file.value;
    std::ifstream in(path);
    if (!in) throw InputError("[motion] trajectory_file " + path.string() + ": cannot be read");
    std::string line;
    int number = 0;
    while (std::getline(in, line)) {
      ++number;
      if (line.empty() || line[0] == '#') continue;
      std::string fields = line;
      std::replace(fields.begin(), fields.end(), ',', ' ');
      std::istringstream row(fields);
      double t, x, y, z;
      if (!(row >> t >> x >> y >> z)) {
        if (t_.empty() && number == 1) continue;  // a header
        throw InputError(path.string() + ":" + std::to_string(number) + ": expected t_s,x_um,y_um,z_um, got \"" +
                         line + "\"");
      }
      if (!t_.empty() && !(t > t_.back()))
        throw InputError(path.string() + ":" + std::to_string(number) + ": times must increase (" +
                         std::to_string(t) + " s after " + std::to_string(t_.back()) + " s)");
      t_.push_back(t);
      p_.emplace_back(x, y, z);
    }
    if (t_.empty()) throw InputError(path.string() + ": no trajectory rows (expected t_s,x_um,y_um,z_um)");
    if (t_.front() > 0.0 || t_.back() < t_end)
      throw InputError(path.string() + ": the trajectory covers t = " + std::to_string(t_.front()) + " … " +
                       std::to_string(t_.back()) + " s but the run needs 0 … " + std::to_string(t_end) + " s");
    const Eigen::Vector3d first = p_.front();
    for (auto& p : p_) p -= first;
    return;
  }
  // Persistent random walk: OU velocity per axis, exact discretization at ΔT.
  const double decay = std::exp(-dt / motion.persistence_s);
  const double sigma = motion.speed_um_per_s / std::sqrt(M_PI / 2.0);  // E|v| of a 2D Gaussian = σ√(π/2)
  Rng rng(seed, "deformation.trajectory", 0, 0);
  Eigen::Vector3d v(sigma * rng.normal(), sigma * rng.normal(), 0.0);
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  t_.push_back(0.0);
  p_.push_back(p);
  const auto steps = static_cast<std::int64_t>(std::ceil(t_end / dt - 1e-9));
  for (std::int64_t i = 1; i <= std::max<std::int64_t>(steps, 1); ++i) {
    p += v * dt;  // (the exact OU position integral differs by O(ΔT/τ); this is the walk we define)
    t_.push_back(static_cast<double>(i) * dt);
    p_.push_back(p);
    const double s = sigma * std::sqrt(1.0 - decay * decay);
    v = decay * v + Eigen::Vector3d(s * rng.normal(), s * rng.normal(), 0.0);
  }
}

Eigen::Vector3d Trajectory::displacement_at(double t) const {
  if (t <= t_.front()) return p_.front();
  if (t >= t_.back()) return p_.back();
  const auto it = std::upper_bound(t_.begin(), t_.end(), t);
  const std::size_t k = static_cast<std::size_t>(it - t_.begin());
  const double w = (t - t_[k - 1]) / (t_[k] - t_[k - 1]);
  return (1.0 - w) * p_[k - 1] + w * p_[k];
}

Eigen::Vector3d step_rotation(double gamma, std::uint64_t seed, std::int64_t step) {
  Rng rng(seed, "deformation.rotation", static_cast<std::uint64_t>(step), 0);
  const double z = rng.uniform(-1.0, 1.0), phi = rng.uniform(0.0, 2.0 * M_PI);
  const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
  return gamma * Eigen::Vector3d(r * std::cos(phi), r * std::sin(phi), z);
}

std::vector<std::int32_t> handle_vertices(const TetBody& body) {
  const Eigen::Vector3d c = volume_centroid(body, body.rest_positions());
  const double radius = 0.3 * equivalent_radius_um(body);
  std::vector<std::pair<double, std::int32_t>> d;
  for (int i = 0; i < body.vertex_count(); ++i) d.emplace_back((body.rest_vertices()[i] - c).norm(), i);
  std::sort(d.begin(), d.end());
  std::vector<std::int32_t> out;
  for (std::size_t k = 0; k < d.size(); ++k)
    if (k < 4 || d[k].first <= radius) out.push_back(d[k].second);
  std::sort(out.begin(), out.end());
  return out;
}

double handle_stiffness_pn_per_um(const TetBody& body) {
  return 10.0 * body.material().young_modulus_pn_per_um2 * equivalent_radius_um(body);
}

}  // namespace filogen::deformation
