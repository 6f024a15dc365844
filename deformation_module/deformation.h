// SPDX-License-Identifier: GPL-3.0-or-later
// Deformation module (paper II-B): corotational Timoshenko beams and tetrahedra, implicit Euler, constraint
// coupling, cell motion.
#pragma once
#include <Eigen/Core>
#include <utility>
#include <vector>

#include "common/h5.h"
#include "common/module_contract.h"
#include "deformation_module/coupled_system.h"
#include "deformation_module/filopodium_model.h"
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
  /// The first internal step to try [s] (0: the nominal h): the previous step's first accepted
  /// one (deformation.h5 /integration/first_step_s) when that file has it, else (step 1) r_K/4.
  double first_step_s = 0.0;
};
StepSettings step_settings(const Params& p);
/// The body material of [deformation] (E_c, ν_c, density).
BodyMaterial body_material(const DeformationParams& d);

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

/// Everything one global step works on, read from the module's input files as run() does (also
/// for benchmarks and tests that re-simulate a step with other settings).
struct StepProblem {
  explicit StepProblem(TetBody b) : body(std::move(b)) {}
  TetBody body;
  Eigen::VectorXd x0, v0;              ///< body state at the start of the step (3n)
  std::vector<BeamModel> models;       ///< one per filopodium of geometry.h5, file order
  RestFrames rest;                     ///< persistent rest frames (with those added by the models)
  std::vector<FilopodiumBody> beams;   ///< the models that have a beam, in model order
  std::vector<std::size_t> beam_of_model;  ///< per model: its index in `beams`, or SIZE_MAX
  StepLoads loads;                     ///< unset for the initial step
  StepSettings settings;
};

/// Reads the step's problem: the body and filopodia of `geometry` (this step's geometry.h5) and,
/// for a step > 0, the body state, node states and rest frames of `previous` (the previous step's
/// deformation.h5) and the step's loads and settings from `p`. For the initial step `previous`
/// is null and the body is the rest mesh of geometry.h5. Throws InputError (with context).
StepProblem load_step_problem(const Params& p, const h5::Reader& geometry, const h5::Reader* previous,
                              std::int64_t step);

/// Produces the step's deformation output from a validated invocation (common/module_contract.h).
void run(const ModuleInvocation& invocation);

}  // namespace filogen::deformation
