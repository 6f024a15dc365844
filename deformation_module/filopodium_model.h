// SPDX-License-Identifier: GPL-3.0-or-later
// From the geometry module's dense filopodium trees (one node per 50 nm compartment) to beam
// trees of coarser elements and back (issue #4, item 1: "model only what the scene needs").
//
// Beam nodes (a subset of the tree nodes): the base, every `stride`-th node of each branch
// (stride = round(beam_element_length / l_c), counted from the branch's origin so the choice is
// stable while a filopodium grows), each branch tip and each branch point; a stride node closer
// than stride/2 compartments to its branch tip is dropped, so no element is shorter than half a
// stride (except a branch shorter than that, which is one element).
// Elements: between consecutive beam nodes along each branch; the radius is the mean of the two
// end radii (radii fall linearly along a branch); the rest length is the rest arc length: l_c
// per compartment and the tip segment's current length (the geometry module places tips anew).
// Rest shape: each branch is straight in its own rest frame; a side branch leaves its mother's
// node frame with the rotation it had when it first appeared (kept in deformation.h5), the
// primary branch leaves the base with the base's rest rotation Ω in its tetrahedron.
// Back to the tree: every other node lies on one element at arc-length parameter t; its position
// is the cubic Hermite curve of the element (end tangents from the end nodes' frames, scaled by
// the chord), its frame the slerp of the end frames, its velocity linear in t. A tip less than
// 1.5 compartments beyond its last beam node (a side branch just born, a tip segment of a few
// nm) is no beam: it rides rigidly on that node, its force applied there with its moment.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <unordered_map>
#include <vector>

#include "deformation_module/coupled_system.h"

namespace filogen::deformation {

/// One filopodium's nodes as in geometry.h5, in file order (a parent comes before its children).
struct FilopodiumNodes {
  std::int32_t filopodium = 1;
  std::int32_t base_tetrahedron = 0;
  std::array<double, 4> base_barycentric{};
  double base_radius_um = 0.25;
  std::vector<std::int64_t> id;
  std::vector<Eigen::Vector3d> position;
  std::vector<double> radius;
  std::vector<std::int32_t> branch;
  std::vector<std::int32_t> parent;  ///< local index, −1 for the base
  std::vector<Eigen::Vector3d> force;
};

/// A node's state from the previous deformation.h5.
struct NodeState {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Matrix<double, 6, 1> velocity = Eigen::Matrix<double, 6, 1>::Zero();
};

/// Rest rotations that persist between steps: Ω per filopodium and, per side branch, its rest
/// rotation relative to its mother node's frame.
struct RestFrames {
  std::map<std::int32_t, Eigen::Matrix3d> base;
  std::map<std::pair<std::int32_t, std::int32_t>, Eigen::Matrix3d> branch;
};

struct BeamModel {
  FilopodiumNodes nodes;
  bool has_beam = false;                 ///< false when the filopodium is shorter than one compartment
  FilopodiumBody body;
  std::vector<std::int32_t> beam_node;   ///< per tree node: its beam node, or −1
  std::vector<std::int32_t> element;     ///< per tree node without a beam node: the element it lies on
  std::vector<double> parameter;         ///< … and its arc-length parameter t in (0, 1)
  /// Riders: tree nodes carried rigidly by another tree node (its index here, −1 otherwise) —
  /// a tip less than 1.5 compartments beyond its last beam node, with the nodes in between, and
  /// every node of a filopodium too short for one element (carried by its base).
  std::vector<std::int32_t> carrier;
  std::vector<Eigen::Vector3d> offset;          ///< rider position in the carrier's frame [µm]
  std::vector<Eigen::Matrix3d> relative_frame;  ///< rider frame in the carrier's frame
};

struct BeamModelSettings {
  BeamMaterial material;
  double element_length_um = 0.5;
  double compartment_um = 0.05;
};

/// Builds the beam tree of one filopodium. Node frames come from `previous` where a node
/// persists, else from its nearest ancestor (a new side branch from its mother's frame turned
/// onto its first segment, a new filopodium from its first segment's direction). Rest rotations
/// missing from `rest` are set from the current shape (so the filopodium starts unstrained) and
/// added to it.
BeamModel build_beam_model(const FilopodiumNodes& nodes, const std::unordered_map<std::int64_t, NodeState>& previous,
                           RestFrames& rest, const TetBody& body, const Eigen::VectorXd& x,
                           const BeamModelSettings& settings);

/// Positions, frames and velocities of every tree node from the beam state (see above); without
/// a beam every node moves rigidly with the mapped base.
void tree_node_states(const BeamModel& model, const FilopodiumBody& body, const TetBody& cell, const Eigen::VectorXd& x,
                      std::vector<Eigen::Vector3d>& position, std::vector<NodeState>& state);

}  // namespace filogen::deformation
