#pragma once
// The 23-segment Xsens MVN skeleton (DESIGN.md §4, paper §3.1) and forward kinematics.
//
// Segment order is fixed: the first 15 (pelvis included) are the upper body, the last 8 the
// lower body, so a full-body vector [upper | lower] is the segments in order. Offsets are
// the skeleton: row j is the position of segment j's origin relative to its parent's
// origin, in the parent's frame, when every local rotation is the identity. Row 0
// (pelvis) is zero: the pelvis position is given separately. Shapes: J = 23 joints.
//
// Body convention (kBodyConvention, docs/FORMAT.md): Xsens MVN v4's, exactly. With every
// segment orientation the identity the body stands in a T-pose and every segment frame is
// aligned with the world: the arms horizontal (upper arm, forearm and hand along -X on
// the right, +X on the left: the body's left is +X), the legs straight down, the toes
// forward (+Z) of and below the feet, the spine and head straight up. The generator, the
// importers, the writers, forward kinematics and the runtime all use it.
#include <array>
#include <string>
#include <string_view>

#include "model/rotation.h"

namespace diva::model {

constexpr int kNumSegments = 23;
constexpr int kNumUpper = 15;
constexpr int kNumLower = 8;
constexpr int kNumTrackers = 3;

enum Segment : int {
  Pelvis = 0, L5, L3, T12, T8, Neck, Head,
  RightShoulder, RightUpperArm, RightForeArm, RightHand,
  LeftShoulder, LeftUpperArm, LeftForeArm, LeftHand,
  RightUpperLeg, RightLowerLeg, RightFoot, RightToe,
  LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftToe,
};

// The Xsens names, in order.
const std::array<std::string_view, kNumSegments>& segment_names();
// Parent index of each segment; -1 for the pelvis. A parent always precedes its child.
const std::array<int, kNumSegments>& segment_parents();
// Index of a segment name, or -1 when unknown.
int segment_index(std::string_view name);
inline bool is_upper(int j) { return j < kNumUpper; }

// The trackers, in feature order: head, left hand, right hand (§3.1: x^H, x^L, x^R).
constexpr std::array<int, kNumTrackers> kTrackerSegments = {Head, LeftHand, RightHand};
const std::array<std::string_view, kNumTrackers>& tracker_names();

using Offsets = Eigen::Matrix<double, kNumSegments, 3, Eigen::RowMajor>;  // (J, 3)
using Rotations = std::array<Mat3, kNumSegments>;
using Positions = std::array<Vec3, kNumSegments>;

// Local (parent-relative) rotations -> global: G_j = G_parent * L_j, G_pelvis = L_pelvis.
Rotations local_to_global(const Rotations& local);
// Global -> local: L_j = G_parent^T * G_j.
Rotations global_to_local(const Rotations& global);
// Positions from global rotations: p_j = p_parent + G_parent * offset_j, p_0 = root.
Positions positions_from_global(const Vec3& root, const Rotations& global, const Offsets& offsets);
// Forward kinematics from local rotations; fills global rotations and positions.
void forward_kinematics(const Vec3& root, const Rotations& local, const Offsets& offsets,
                        Rotations& global_out, Positions& pos_out);
// The offsets a posed skeleton implies: offset_j = G_parent^T (p_j - p_parent).
Offsets offsets_from_pose(const Positions& pos, const Rotations& global);
// Length of each bone |offset_j| (0 for the pelvis).
std::array<double, kNumSegments> bone_lengths(const Offsets& offsets);

// The convention's version, recorded in clips and checkpoints. 1: before issue 13, when
// identity orientations hung the arms down (the arm frames of mvn_v3_frame); 2: MVN v4.
constexpr int kBodyConvention = 2;

// The standing I-pose in the convention: the global rotation of every segment, the
// identity except the arms, which hang at the sides, palms in (mvn_v3_frame(j)^T). The
// runtime's neutral pose.
const Rotations& i_pose();

// Where each bone (segment j's offset from its parent) points in the convention's T-pose,
// as a unit vector in the parent's frame, and how far a subject's may deviate (deg). The
// shoulders' offsets (up and out from T8) are not constrained: dir is zero.
struct BoneDirection {
  Vec3 dir;
  double tolerance_deg;
};
BoneDirection convention_bone_direction(int segment);
// The bone of `offsets` furthest beyond its tolerance (or, when none is, the one closest
// to it): ok is false when a skeleton does not follow the convention, e.g. arm offsets
// pointing down (convention 1) or along a frame turned by a quarter turn (MVNX v3 frames
// read as v4).
struct ConventionCheck {
  bool ok = true;
  int segment = 0;
  double angle_deg = 0, tolerance_deg = 0;
};
ConventionCheck check_convention(const Offsets& offsets);

// MVNX v3-style segment frames relative to MVN v4's, in our axes: R_v3 = R_v4 * C_j. The
// arm segments (upper arm, forearm, hand) are turned 90 degrees about the forward axis,
// so identity orientations hang the arms down: a v3 `tpose` frame then gives
// RightUpperArm (0.707, -0.707, 0, 0) in Xsens axes where v4 gives (1, 0, 0, 0). Every
// other segment: the identity. data::write_mvnx uses it for its v3 variant; the MVNX
// importer does not: it reads each file's frames from the file's own tpose frame.
Mat3 mvn_v3_frame(int segment);

}  // namespace diva::model
