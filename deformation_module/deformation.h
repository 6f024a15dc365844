// SPDX-License-Identifier: GPL-3.0-or-later
// Deformation module (paper II-B): corotational Timoshenko beams and tetrahedra, implicit Euler, constraint
// coupling, cell motion.
#pragma once
#include <Eigen/Core>
#include <vector>

#include "common/module_contract.h"
#include "deformation_module/coupled_system.h"
#include "deformation_module/loads.h"

namespace filogen::deformation {

/// One-line description shown by `filogen-deformation --help`.
inline constexpr const char* summary =
    "Deformation module (paper II-B): corotational Timoshenko beams and tetrahedra, implicit Euler, constraint "
    "coupling, cell motion.";

/// The loads of one global step ΔT: the handle moves from the start to the end displacement of
/// the trajectory and turns by the rotation vector `rotation` (both linearly over the internal
/// steps); the pressure field is constant over ΔT; tip forces are in the filopodium bodies.
struct StepLoads {
  Eigen::Vector3d start_displacement = Eigen::Vector3d::Zero();
  Eigen::Vector3d end_displacement = Eigen::Vector3d::Zero();
  Eigen::Vector3d rotation = Eigen::Vector3d::Zero();
  PressureField pressure;
};

struct StepSettings {
  std::int64_t internal_steps = 1;  ///< ΔT / h rounded up, h shortened to divide ΔT
  CouplingSettings coupling;
};
StepSettings step_settings(const Params& p);

struct StepResult {
  Eigen::VectorXd x, v;
  std::vector<FilopodiumBody> filopodia;
  IntegrationReport report;
  double elastic_energy = 0.0;
  std::int32_t inverted = 0;
};

/// Simulates one global step of the coupled body and filopodia (the module's work, callable
/// from benchmarks and tests) with CoupledSystem::integrate.
StepResult advance(const TetBody& body, const Eigen::VectorXd& x0, const Eigen::VectorXd& v0,
                   std::vector<FilopodiumBody> filopodia, const StepLoads& loads, const StepSettings& settings);

/// Produces the step's deformation output from a validated invocation (common/module_contract.h).
void run(const ModuleInvocation& invocation);

}  // namespace filogen::deformation
