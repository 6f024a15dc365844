// SPDX-License-Identifier: GPL-3.0-or-later
// The typed parameters of a filogen run: one struct per TOML section, units in the field
// names, in-class defaults, the paper's symbol in each field's description.
//
// Each struct lists its fields once, in `visit`, with name, description and allowed range;
// that one list drives parsing, range validation, unknown-key detection, the resolved
// OUT/params.toml and the documentation (`filogen params --list`). Cross-field rules live in
// `check()`. Internal units are µm, s and pN (DESIGN.md, "Units"); a field whose name carries
// another unit (e.g. `_kpa`, `_nm`) is converted by the module that uses it, through the helper
// next to the field.
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "common/param_types.h"

namespace filogen {

/// [run]: the global time line and the supervisor (paper Alg. 1).
struct RunParams {
  std::int64_t seed = 1;       ///< run seed; every random stream is keyed by it
  double delta_t_s = 20.0;     ///< ΔT: global time step, one frame interval
  double t_lim_s = 580.0;      ///< T_lim: time of the last frame; frames = floor(T_lim/ΔT) + 1
  double module_timeout_s = 3600.0;  ///< a module invocation running longer is killed

  /// Number of frames (steps 0 .. frames-1). The paper's loop `i·ΔT ≤ T_lim` would render a
  /// frame at t = T_lim + ΔT; we stop at the last frame with t ≤ T_lim (30 frames for Table I).
  std::int64_t frame_count() const;

  template <class V>
  void visit(V& v) {
    v(seed, "seed", "run seed: all random streams are keyed by (seed, module, step, entity)",
      Range::closed(0, 9007199254740991.0));
    v(delta_t_s, "delta_t_s", "ΔT: global time step = frame interval [s]", Range::positive());
    v(t_lim_s, "t_lim_s", "T_lim: simulated time of the last frame [s]; frames = floor(T_lim/ΔT)+1",
      Range::non_negative());
    v(module_timeout_s, "module_timeout_s",
      "wall-time limit of one module invocation [s]; a module running longer is killed", Range::positive());
  }
  void check() const;
};

/// [modules]: executables to run instead of the built-in modules (for swapping in one's own).
/// Empty means the built-in `filogen-<name>` next to the `filogen` executable.
struct ModulesParams {
  FilePath geometry, deformation, texture, microscope;

  template <class V>
  void visit(V& v) {
    v(geometry, "geometry", "executable used as the geometry module (default: built-in filogen-geometry)");
    v(deformation, "deformation", "executable used as the deformation module (default: built-in)");
    v(texture, "texture", "executable used as the texture module (default: built-in)");
    v(microscope, "microscope", "executable used as the microscope module (default: built-in)");
  }
  void check() const {}
};

/// [cell]: the initial cell body (geometry module, --init). Either a generated smooth
/// star-shaped body (an ellipsoid perturbed by low-order noise) or a user's labelled mask.
struct CellParams {
  double radius_um = 10.0;        ///< mean semi-axis in the substrate (xy) plane
  double elongation = 1.3;        ///< ratio of the long to the short xy semi-axis (≥ 1)
  double flattening = 0.35;       ///< ratio of the z semi-axis to the mean xy semi-axis
  double roughness = 0.08;        ///< relative amplitude of the low-order surface noise
  std::int64_t roughness_order = 4;  ///< highest spherical-harmonic-like order of the noise
  double mesh_size_um = 1.2;      ///< target tetrahedron edge length of the body mesh
  FilePath mask_file;             ///< optional labelled mask (TIFF/HDF5 with voxel size) to mesh
  std::int64_t mask_label = 1;    ///< label of the cell in mask_file

  template <class V>
  void visit(V& v) {
    v(radius_um, "radius_um", "mean xy semi-axis of the generated body [µm]", Range::positive());
    v(elongation, "elongation", "long/short xy semi-axis ratio of the generated body", Range::closed(1.0, 10.0));
    v(flattening, "flattening", "z semi-axis / mean xy semi-axis (adherent cells are flat)",
      Range::open(0.0, 2.0));
    v(roughness, "roughness", "relative amplitude of the low-order surface noise", Range::half_open(0.0, 0.5));
    v(roughness_order, "roughness_order", "highest order of the surface noise", Range::closed(0, 12));
    v(mesh_size_um, "mesh_size_um", "target edge length of the tetrahedral body mesh [µm]",
      Range::positive());
    v(mask_file, "mask_file", "labelled mask (TIFF or HDF5 with voxel size) meshed instead of the generated body");
    v(mask_label, "mask_label", "label of the cell in mask_file", Range::closed(1, 65535));
  }
  void check() const;
};

/// [filopodia]: number, placement, shape and lifetime of filopodia (paper II-A2, II-A3, Table I "Shape").
struct FilopodiaParams {
  std::int64_t count = 5;               ///< N_φ: initial number of filopodia
  double p_branch = 0.5;                ///< P_b: branching probability per filopodium and ΔT
  /// P_a: probability of an appearance per ΔT. With `appearance = "per_site"` (default) each of the
  /// N_φ sites of the cell sprouts a new filopodium with P_a per ΔT, so Binomial(N_φ, P_a) appear
  /// per step and, with P_d, the population fluctuates about N_φ·P_a/P_d growing ones (plus the
  /// retracting ones): the overexpressing preset's P_a = P_d keeps about N_φ. With "per_cell"
  /// (the paper's literal wording, Section II) at most one appears per ΔT, with P_a, and the
  /// population decays to about P_a/P_d (= 1 for the overexpressing preset: docs/presets.md).
  double p_appear = 0.0;
  std::string appearance = "per_site";  ///< per_site | per_cell: how P_a is read (see p_appear)
  double p_disappear = 0.0;             ///< P_d: probability that a filopodium starts retracting per ΔT
  double r_m_um = 1.0;                  ///< r_m: mean base radius
  double r_epsilon_um = 0.3;            ///< r_ε: base radius is U(r_m − r_ε, r_m + r_ε)
  double tip_radius_fraction = 1.0 / 3.0;  ///< tip radius / base radius (paper: one third)
  Drawn initial_length_um = Drawn::uniform(3.0, 4.0, Drawn::Scope::entity);  ///< l_0
  double direction_spread_deg = 20.0;   ///< spread of the initial direction about the outward normal
  double branch_angle_min_deg = 50.0;   ///< lower bound of the branching angle U(50°, 70°)
  double branch_angle_max_deg = 70.0;   ///< upper bound of the branching angle
  /// Fewest filaments a branch keeps at a branching (ours; the paper splits off "a random portion").
  /// A bundle of one or two filaments cannot push a membrane tube out (filopodia hold 10–30,
  /// paper III-A), and with 1 a filopodium of n_f = 16 keeps splitting into a bush of up to 16
  /// branches over a 30-frame run; 4 allows at most 3 branchings of a 16-filament filopodium,
  /// "several branches" (Figs. 4, 6). 1 is the paper's literal reading.
  std::int64_t min_branch_filaments = 4;
  double tip_force_pn = 12.0;           ///< F_tip: tip force magnitude (see the presets for the Table I mapping)
  double retraction_flow_factor = 5.0;  ///< retrograde flow multiplier of a disappearing filopodium (paper: 5)

  template <class V>
  void visit(V& v) {
    v(count, "count", "N_φ: initial number of filopodia", Range::closed(0, 1000));
    v(p_branch, "p_branch", "P_b: branching probability per filopodium and global step", Range::probability());
    v(p_appear, "p_appear", "P_a: probability of a filopodium appearance per global step (see appearance)",
      Range::probability());
    v(appearance, "appearance",
      "per_site (each of the N_φ sites sprouts a filopodium with P_a per step: the population stays near "
      "N_φ·P_a/P_d) or per_cell (at most one new filopodium per step, with P_a: the paper's literal wording)",
      Choices{{"per_site", "per_cell"}});
    v(p_disappear, "p_disappear", "P_d: probability that a filopodium starts to disappear per global step",
      Range::probability());
    v(r_m_um, "r_m_um", "r_m: mean base radius [µm]", Range::positive());
    v(r_epsilon_um, "r_epsilon_um", "r_ε: base radius is U(r_m − r_ε, r_m + r_ε) [µm]", Range::non_negative());
    v(tip_radius_fraction, "tip_radius_fraction", "tip radius / base radius (paper: 1/3)", Range::closed(0.01, 1.0));
    v(initial_length_um, "initial_length_um", "l_0: initial filopodium length [µm]", Range::positive(),
      "filopodium");
    v(direction_spread_deg, "direction_spread_deg",
      "standard deviation of the initial direction about the outward surface normal [°]", Range::closed(0, 90));
    v(branch_angle_min_deg, "branch_angle_min_deg", "lower bound of the branching angle [°] (paper: 50)",
      Range::closed(0, 180));
    v(branch_angle_max_deg, "branch_angle_max_deg", "upper bound of the branching angle [°] (paper: 70)",
      Range::closed(0, 180));
    v(min_branch_filaments, "min_branch_filaments",
      "fewest filaments each of mother and daughter keeps at a branching (ours; 1 = the paper's literal reading)",
      Range::closed(1, 500));
    v(tip_force_pn, "tip_force_pn", "F_tip: magnitude of the force on each branch tip [pN]", Range::non_negative());
    v(retraction_flow_factor, "retraction_flow_factor",
      "retrograde-flow multiplier of a disappearing filopodium (paper: 5)", Range::at_least(1.0));
  }
  void check() const;
};

/// [growth]: stochastic filament growth after Lan & Papoian 2008 (paper II-A1, Table I "Gillespie").
struct GrowthParams {
  std::string method = "exact";          ///< exact | hybrid | reaction_limited (geometry_module/filament_growth.h)
  double hybrid_step_s = 0.002;          ///< hybrid: time step of the mean-field diffusion and reaction leaps
  double diffusion_um2_per_s = 5.0;      ///< D: free-monomer diffusion constant
  std::int64_t filaments = 16;           ///< n_f: actin filaments per filopodium
  double compartment_length_um = 0.05;   ///< l_c: compartment length (paper: 50 nm)
  double monomer_step_nm = 2.7;          ///< δ: filament length change per (de)polymerization
  double bulk_monomers = 5.0;            ///< a_0: free monomers per compartment at the base (reservoir)
  double k_d_per_s = 1.0;                ///< k_d: depolymerization rate
  double k_0_per_s = 52.4;               ///< k_0: bare polymerization rate (per tip monomer)
  double kbt_pn_nm = 4.1;                ///< k_BT: thermal energy
  double sigma_nm = 10.0;                ///< σ: membrane fluctuation amplitude
  Drawn membrane_force_pn = Drawn::uniform(1.5, 2.5, Drawn::Scope::entity);  ///< f: total membrane load
  Drawn retrograde_flow_nm_per_s = Drawn::uniform(30.0, 50.0, Drawn::Scope::entity);  ///< ν_retr
  std::int64_t propensity_refresh_events = 100000;  ///< exact method: recompute the total propensity this often

  template <class V>
  void visit(V& v) {
    v(method, "method",
      "exact (every monomer hop and reaction an event; the reference), hybrid (mean-field diffusion, "
      "stochastic reactions; fast) or reaction_limited (infinitely fast diffusion, a_j = a_0; fastest)",
      Choices{{"exact", "hybrid", "reaction_limited"}});
    v(hybrid_step_s, "hybrid_step_s", "hybrid: time step of diffusion and reaction leaps [s]",
      Range::open(0.0, 1.0));
    v(diffusion_um2_per_s, "diffusion_um2_per_s", "D: diffusion constant of free actin monomers [µm²/s]",
      Range::positive());
    v(filaments, "filaments", "n_f: actin filaments per filopodium", Range::closed(1, 1000));
    v(compartment_length_um, "compartment_length_um", "l_c: compartment length [µm] (paper: 0.05)",
      Range::open(0.0, 10.0));
    v(monomer_step_nm, "monomer_step_nm", "δ: length change per polymerization [nm] (paper: 2.7)",
      Range::positive());
    v(bulk_monomers, "bulk_monomers", "a_0: free monomers per compartment at the base (paper: 5)",
      Range::non_negative());
    v(k_d_per_s, "k_d_per_s", "k_d: depolymerization rate [1/s]", Range::non_negative());
    v(k_0_per_s, "k_0_per_s", "k_0: bare polymerization rate [1/s]", Range::non_negative());
    v(kbt_pn_nm, "kbt_pn_nm", "k_BT: thermal energy [pN·nm] (4.1 at 24 °C)", Range::positive());
    v(sigma_nm, "sigma_nm", "σ: membrane fluctuation amplitude in the load-sharing weights [nm]",
      Range::positive());
    v(membrane_force_pn, "membrane_force_pn", "f: total membrane load on a filopodium tip [pN]",
      Range::non_negative(), "filopodium");
    v(retrograde_flow_nm_per_s, "retrograde_flow_nm_per_s", "ν_retr: retrograde flow velocity [nm/s]",
      Range::non_negative(), "filopodium");
    v(propensity_refresh_events, "propensity_refresh_events",
      "exact method: recompute the running total propensity every this many events", Range::closed(1, 1e12));
  }
  void check() const {}
};

/// [deformation]: mechanics of the body and the filopodia (paper II-B, Table I "Deformation").
struct DeformationParams {
  double young_modulus_filopodium_kpa = 1.0;  ///< E_φ
  double poisson_filopodium = 0.45;           ///< ν_φ
  double young_modulus_cell_kpa = 50.0;       ///< E_c
  double poisson_cell = 0.4;                  ///< ν_c
  double density_pg_per_um3 = 1.0;            ///< mass density (water: 1 pg/µm³)
  double internal_step_s = 5.0;               ///< h: nominal implicit-Euler step inside one ΔT (step control shortens it)
  double rayleigh_stiffness_s = 0.1;          ///< r_K in B = r_K K + r_M M
  double rayleigh_mass_per_s = 0.1;           ///< r_M
  double cell_pressure_pa = 500.0;            ///< P_cb: magnitude of the random surface pressures
  double beam_element_length_um = 0.5;        ///< target beam element length (coarser than l_c)
  double coupling_tolerance_um = 1e-4;        ///< Gauss–Seidel tolerance on the base constraint
  std::int64_t coupling_max_iterations = 200; ///< Gauss–Seidel iteration limit
  double medium_viscosity_pa_s = 1e-3;        ///< η of the medium around the cell (water: 1e-3 Pa·s)
  std::string body_factorization = "per_run";  ///< per_run | per_global_step | per_internal_step (deformation_module/coupled_system.h)

  double young_modulus_filopodium_pn_per_um2() const { return young_modulus_filopodium_kpa * 1000.0; }
  double young_modulus_cell_pn_per_um2() const { return young_modulus_cell_kpa * 1000.0; }
  double cell_pressure_pn_per_um2() const { return cell_pressure_pa; }
  /// 1 pg = 1e-9 of our mass unit pN·s²/µm (= 1 mg).
  double density_pn_s2_per_um4() const { return density_pg_per_um3 * 1e-9; }
  /// 1 Pa·s = 1 pN·s/µm².
  double viscosity_pn_s_per_um2() const { return medium_viscosity_pa_s; }

  template <class V>
  void visit(V& v) {
    v(young_modulus_filopodium_kpa, "young_modulus_filopodium_kpa", "E_φ: Young's modulus of filopodia [kPa]",
      Range::positive());
    v(poisson_filopodium, "poisson_filopodium", "ν_φ: Poisson ratio of filopodia", Range::half_open(-1.0, 0.5));
    v(young_modulus_cell_kpa, "young_modulus_cell_kpa", "E_c: Young's modulus of the cell body [kPa]",
      Range::positive());
    v(poisson_cell, "poisson_cell", "ν_c: Poisson ratio of the cell body", Range::half_open(-1.0, 0.5));
    v(density_pg_per_um3, "density_pg_per_um3", "mass density of body and filopodia [pg/µm³] (water: 1)",
      Range::positive());
    v(internal_step_s, "internal_step_s", "h: nominal implicit-Euler step inside one global step (the step control shortens it) [s]", Range::positive());
    v(rayleigh_stiffness_s, "rayleigh_stiffness_s", "r_K: Rayleigh stiffness damping [s]", Range::non_negative());
    v(rayleigh_mass_per_s, "rayleigh_mass_per_s", "r_M: Rayleigh mass damping [1/s]", Range::non_negative());
    v(cell_pressure_pa, "cell_pressure_pa", "P_cb: magnitude of the random pressures on the body surface [Pa]",
      Range::non_negative());
    v(beam_element_length_um, "beam_element_length_um",
      "target length of one beam element (coarser than the 50 nm compartments) [µm]", Range::positive());
    v(coupling_tolerance_um, "coupling_tolerance_um", "Gauss–Seidel tolerance on the base constraint [µm]",
      Range::positive());
    v(coupling_max_iterations, "coupling_max_iterations", "Gauss–Seidel iteration limit", Range::closed(1, 1e6));
    v(medium_viscosity_pa_s, "medium_viscosity_pa_s",
      "η: viscosity of the medium; drag on body and filopodia [Pa·s] (water: 1e-3)", Range::positive());
    v(body_factorization, "body_factorization",
      "factorize the body matrix once per run at the rest state (kept in OUT/cache, fastest), once per global step "
      "(frozen Jacobian) or at every internal step (reference)",
      Choices{{"per_run", "per_global_step", "per_internal_step"}});
  }
  void check() const;
};

/// [motion]: motion of the whole cell (paper II-B4).
struct MotionParams {
  std::string trajectory = "random_walk";   ///< random_walk | csv
  FilePath trajectory_file;                 ///< CSV of centroid positions (t_s, x_um, y_um, z_um)
  double speed_um_per_s = 0.01;             ///< random walk: mean centroid speed
  double persistence_s = 300.0;             ///< random walk: direction persistence time
  double rotation_rad = 0.1;                ///< γ: random rotation angle per global step

  template <class V>
  void visit(V& v) {
    v(trajectory, "trajectory", "centroid trajectory: random_walk (persistent) or csv (trajectory_file)",
      Choices{{"random_walk", "csv"}});
    v(trajectory_file, "trajectory_file", "CSV with columns t_s,x_um,y_um,z_um (trajectory = \"csv\")");
    v(speed_um_per_s, "speed_um_per_s", "random walk: mean centroid speed [µm/s]", Range::non_negative());
    v(persistence_s, "persistence_s", "random walk: persistence time of the direction [s]", Range::positive());
    v(rotation_rad, "rotation_rad", "γ: random rotation angle of the cell per global step [rad]",
      Range::closed(0, 3.14159265358979));
  }
  void check() const;
};

/// [texture]: particles, Perlin texture, phantom and label grid (paper II-C, Table I "Texture").
struct TextureParams {
  double voxel_size_um = 0.126;       ///< isotropic phantom voxel size (paper: 0.126 µm)
  Drawn inner_coarseness = 1.0;       ///< C_ci [µm] (meanings of C, S, Fl, Fi: texture_module/perlin.h)
  double inner_smoothness = 0.3;      ///< S_ci
  double inner_flicker = 1.0;         ///< Fl_ci
  double inner_fineness = 6.0;        ///< Fi_ci
  double boundary_coarseness = 2.5;   ///< C_cb
  double boundary_smoothness = 0.2;   ///< S_cb
  double boundary_flicker = 1.0;      ///< Fl_cb
  double boundary_fineness = 6.0;     ///< Fi_cb
  double boundary_width_um = 0.1;     ///< w: width of the cortical band (Eq. 12)
  double transition_width_um = 0.05;  ///< s: width of the blending strip (Eq. 12)
  double quantization = 64.0;         ///< Q: intensity per particle
  double m_axial_per_um = 5.0;        ///< M_axial (see the presets for the mapping)
  double m_radial_per_um2 = 252.0;    ///< M_radial: particles per disc = M_radial·r² (Table I 4 / 0.126², docs/presets.md)
  double margin_um = 2.0;             ///< empty margin around the cell in the field of view
  double reach_xy_um = 8.0;           ///< room kept in x and y beyond the body for filopodia (ours)
  double reach_z_um = 1.0;            ///< room kept in z beyond the body for filopodia (ours)
  double inner_intensity = 128.0;     ///< peak of Ĩ_ci (Eq. 10) in phantom units (ours, 8-bit reading)
  double boundary_intensity = 255.0;  ///< peak of Ĩ_cb (Eq. 11) in phantom units (ours, 8-bit reading)

  template <class V>
  void visit(V& v) {
    v(voxel_size_um, "voxel_size_um", "isotropic phantom voxel size [µm] (paper: 0.126)", Range::open(0.0, 10.0));
    v(inner_coarseness, "inner_coarseness",
      "C_ci: coarseness of the inner Perlin noise [µm]: first-octave lattice spacing, the largest blobs "
      "(texture_module/perlin.h)",
      Range::positive());
    v(inner_smoothness, "inner_smoothness", "S_ci: smoothness of the inner noise: persistence, octave o has amplitude S^o",
      Range::closed(0.0, 1.0));
    v(inner_flicker, "inner_flicker", "Fl_ci: flickering of the inner noise: contrast gain, ρ = clamp(½ + Fl·n̂, 0, 1)",
      Range::non_negative());
    v(inner_fineness, "inner_fineness", "Fi_ci: fineness of the inner noise: number of octaves (rounded)",
      Range::closed(1, 16));
    v(boundary_coarseness, "boundary_coarseness",
      "C_cb: coarseness of the cortical Perlin noise [µm]: first-octave lattice spacing", Range::positive());
    v(boundary_smoothness, "boundary_smoothness", "S_cb: smoothness of the cortical noise: persistence",
      Range::closed(0.0, 1.0));
    v(boundary_flicker, "boundary_flicker", "Fl_cb: flickering of the cortical noise: contrast gain",
      Range::non_negative());
    v(boundary_fineness, "boundary_fineness", "Fi_cb: fineness of the cortical noise: number of octaves (rounded)",
      Range::closed(1, 16));
    v(boundary_width_um, "boundary_width_um", "w: width of the bright cortical band (Eq. 12) [µm]",
      Range::non_negative());
    v(transition_width_um, "transition_width_um", "s: width of the blending strip (Eq. 12) [µm]",
      Range::positive());
    v(quantization, "quantization", "Q: fluorescence intensity carried by one particle", Range::positive());
    v(m_axial_per_um, "m_axial_per_um", "M_axial: filopodium sampling discs per µm of axis", Range::positive());
    v(m_radial_per_um2, "m_radial_per_um2",
      "M_radial: particles per disc = M_radial · r² [1/µm²] (Table I value / 0.126², docs/presets.md)",
      Range::positive());
    v(margin_um, "margin_um", "empty margin kept around the cell in the field of view [µm]",
      Range::non_negative());
    v(reach_xy_um, "reach_xy_um",
      "room kept in x and y beyond the initial body and filopodia for filopodium growth [µm] "
      "(the field of view follows the cell centroid; docs/texture.md)",
      Range::non_negative());
    v(reach_z_um, "reach_z_um", "room kept in z beyond the initial body and filopodia [µm] (docs/texture.md)",
      Range::non_negative());
    v(inner_intensity, "inner_intensity",
      "peak intensity of the inner texture Ĩ_ci (Eq. 10); particles per voxel = ⌈Ĩ/Q⌉", Range::positive());
    v(boundary_intensity, "boundary_intensity",
      "peak intensity of the cortical texture Ĩ_cb (Eq. 11); particles per voxel = ⌈Ĩ/Q⌉", Range::positive());
  }
  void check() const {}
};

/// [microscope]: optics and sampling (paper II-D). Defaults: water Plan-Apochromat 63×/1.20,
/// spinning-disk confocal, GFP.
struct MicroscopeParams {
  std::string psf = "gibson_lanni";       ///< gaussian | born_wolf | gibson_lanni | file
  FilePath psf_file;                      ///< measured PSF (psf = "file")
  std::string mode = "confocal";          ///< widefield | confocal
  double numerical_aperture = 1.2;        ///< NA of the objective
  double immersion_index = 1.333;         ///< refractive index of the immersion medium (water)
  double sample_index = 1.36;             ///< refractive index of the specimen
  double emission_wavelength_nm = 510.0;  ///< GFP emission peak
  double excitation_wavelength_nm = 488.0;  ///< laser line
  double pinhole_airy_units = 1.0;        ///< confocal pinhole diameter [Airy units]
  double sample_depth_um = 3.0;           ///< depth of the imaged plane below the coverslip (Gibson–Lanni)
  double illumination_falloff = 0.3;      ///< relative intensity drop at the field corner (0: even)
  std::string fft_planning = "estimate";  ///< estimate | measure (FFTW plans, see microscope/imaging.h)
  double voxel_size_xy_um = 0.126;        ///< output lateral pixel size
  double voxel_size_z_um = 1.0;           ///< output axial spacing (integrated over each slice)

  template <class V>
  void visit(V& v) {
    v(psf, "psf", "PSF model: gaussian (fast), born_wolf, gibson_lanni, or file (psf_file)",
      Choices{{"gaussian", "born_wolf", "gibson_lanni", "file"}});
    v(psf_file, "psf_file", "measured PSF, TIFF or HDF5 with its voxel size (psf = \"file\")");
    v(mode, "mode", "widefield or confocal (excitation × emission through the pinhole)",
      Choices{{"widefield", "confocal"}});
    v(numerical_aperture, "numerical_aperture", "NA of the objective", Range::open(0.0, 1.7));
    v(immersion_index, "immersion_index", "refractive index of the immersion medium", Range::closed(1.0, 2.0));
    v(sample_index, "sample_index", "refractive index of the specimen", Range::closed(1.0, 2.0));
    v(emission_wavelength_nm, "emission_wavelength_nm", "emission wavelength [nm]", Range::closed(200, 2000));
    v(excitation_wavelength_nm, "excitation_wavelength_nm", "excitation wavelength [nm]",
      Range::closed(200, 2000));
    v(pinhole_airy_units, "pinhole_airy_units", "confocal pinhole diameter [Airy units]", Range::positive());
    v(sample_depth_um, "sample_depth_um",
      "depth of the imaged plane below the coverslip, for the Gibson–Lanni index-mismatch aberration [µm]",
      Range::closed(0.0, 500.0));
    v(illumination_falloff, "illumination_falloff",
      "relative intensity drop of the smooth illumination field at the field corner (0: even)",
      Range::half_open(0.0, 1.0));
    v(fft_planning, "fft_planning",
      "FFTW planning: estimate (no planning time) or measure (each new FFT size planned once, seconds, kept in "
      "OUT/cache/fftw3f.wisdom for later steps; ~10% faster transforms)",
      Choices{{"estimate", "measure"}});
    v(voxel_size_xy_um, "voxel_size_xy_um", "output lateral pixel size [µm]", Range::open(0.0, 10.0));
    v(voxel_size_z_um, "voxel_size_z_um", "output axial spacing [µm]", Range::open(0.0, 50.0));
  }
  void check() const;
};

/// [camera]: the detector (paper II-D). Defaults: an sCMOS camera of the class used on spinning-disk
/// confocals (Hamamatsu ORCA-Flash4.0 V3 data sheet: QE 0.82 at 510 nm, 1.4 e⁻ rms read noise,
/// 0.06 e⁻/px/s dark current at −10 °C, 30 000 e⁻ full well, 16-bit).
struct CameraParams {
  double photons_per_unit = 2.0;          ///< photons reaching a pixel per unit of blurred phantom intensity
  double quantum_efficiency = 0.82;       ///< QE at the emission wavelength
  double exposure_s = 0.1;                ///< exposure time per plane
  double dark_current_e_per_s = 0.06;     ///< dark current per pixel
  double read_noise_e = 1.4;              ///< read-out noise (rms electrons)
  double gain_adu_per_e = 0.46;           ///< conversion gain
  double offset_adu = 100.0;              ///< bias offset
  double full_well_e = 30000.0;           ///< saturation charge
  std::int64_t bit_depth = 16;            ///< ADC bits (values clipped to 2^bits − 1)

  template <class V>
  void visit(V& v) {
    v(photons_per_unit, "photons_per_unit", "photons per unit of blurred phantom intensity", Range::positive());
    v(quantum_efficiency, "quantum_efficiency", "quantum efficiency", Range::closed(0.0, 1.0));
    v(exposure_s, "exposure_s", "exposure time per plane [s]", Range::positive());
    v(dark_current_e_per_s, "dark_current_e_per_s", "dark current per pixel [e⁻/s]", Range::non_negative());
    v(read_noise_e, "read_noise_e", "read-out noise [e⁻ rms]", Range::non_negative());
    v(gain_adu_per_e, "gain_adu_per_e", "conversion gain [ADU/e⁻]", Range::positive());
    v(offset_adu, "offset_adu", "bias offset [ADU]", Range::closed(0, 65535));
    v(full_well_e, "full_well_e", "full-well capacity [e⁻]", Range::positive());
    v(bit_depth, "bit_depth", "ADC bit depth", Range::closed(8, 16));
  }
  void check() const {}
};

/// All parameters of a run. OUT/params.toml holds them resolved.
struct Params {
  RunParams run;
  ModulesParams modules;
  CellParams cell;
  FilopodiaParams filopodia;
  GrowthParams growth;
  DeformationParams deformation;
  MotionParams motion;
  TextureParams texture;
  MicroscopeParams microscope;
  CameraParams camera;

  template <class V>
  void visit_sections(V& v) {
    v.section("run", run, "global time line and supervisor (paper Alg. 1)");
    v.section("modules", modules, "custom module executables (empty: built-in)");
    v.section("cell", cell, "initial cell body (paper II-B2; geometry module --init)");
    v.section("filopodia", filopodia, "number, shape and lifetime of filopodia (paper II-A2, II-A3)");
    v.section("growth", growth, "stochastic filament growth, Lan & Papoian 2008 (paper II-A1)");
    v.section("deformation", deformation, "mechanics of body and filopodia (paper II-B)");
    v.section("motion", motion, "motion of the whole cell (paper II-B4)");
    v.section("texture", texture, "particles, phantom and labels (paper II-C)");
    v.section("microscope", microscope, "optics and sampling (paper II-D)");
    v.section("camera", camera, "detector noise model (paper II-D)");
  }
  /// Runs every section's range validation and cross-field check. Throws UsageError.
  void validate() const;
};

/// Parses TOML text. `source` names the file in messages; relative FilePaths are made absolute
/// against `base_dir`. Every value is range-checked; unknown sections and keys are rejected
/// with a did-you-mean suggestion. Throws UsageError (bad value, bad TOML syntax).
///
/// `overrides` are command-line overrides (`filogen run ... --set SECTION.KEY=VALUE`), applied in
/// order on top of the text's values (a later one of the same key wins):
///   - SECTION.KEY names a key of one section, e.g. `camera.photons_per_unit`, `run.seed`;
///   - VALUE is a TOML value: `4`, `2.5`, `1e-3`, `true`, `"text"`,
///     `{ uniform = [3.0, 4.0], per = "filopodium" }`. A VALUE that is not TOML and holds no
///     quotes, brackets, braces, '#' or white space is taken as a string (`growth.method=hybrid`);
///   - each one is checked like a value of the file (type, range, choices, unknown key with a
///     did-you-mean), with messages that begin "--set SECTION.KEY=VALUE: "; the cross-field
///     checks (`check()`) run once all are applied;
///   - a relative path in VALUE is taken relative to the current working directory (where the
///     command was typed), not to `base_dir`.
Params parse_params(std::string_view toml_text, const std::string& source,
                    const std::filesystem::path& base_dir, const std::vector<std::string>& overrides = {});
/// Reads and parses a parameter file, with optional `--set` overrides (see parse_params). This
/// is the one place where `filogen run` and `filogen params` load parameters.
Params load_params(const std::filesystem::path& file, const std::vector<std::string>& overrides = {});
/// Makes every per-run draw (Drawn with Scope::run) with the run seed; afterwards those fields
/// are fixed. Per-entity draws are left for the modules (see Drawn).
void resolve_run_draws(Params& params);
/// The value of a per-entity parameter for one entity (fixed values are returned as they are).
/// `key` is "section.name", e.g. "filopodia.initial_length_um".
double entity_value(const Drawn& d, std::int64_t run_seed, std::string_view key, std::uint64_t entity);
/// The resolved parameter file: every section and key with its description as a comment.
std::string to_toml(const Params& params);
/// One line per parameter: "[section] key = default  # description (allowed range)".
std::string describe_params();

}  // namespace filogen
