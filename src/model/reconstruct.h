#pragma once
// Final pose reconstruction (§3.7): the pelvis position comes from walking down from the
// tracked head along the predicted spine rotations with the (calibrated or known) bone
// offsets; then forward kinematics of every segment from that pelvis, the predicted
// global rotations and the skeleton. Works in any frame: give head position, pose and
// result in the same frame.
#include "model/skeleton.h"

namespace diva::model {

struct Pose {
  Positions pos;  // (J, 3)
  Rotations rot;  // (J) global rotations
};

// y_full: 207 floats (23 x [p 3, 6D 6]) in the frame of head_pos; the 6D columns are made
// orthonormal by Gram-Schmidt. Only the rotations of the prediction are used.
Pose reconstruct_pose(const float* y_full, const Vec3& head_pos, const Offsets& offsets);
// The pose the targets describe directly (positions and rotations as given).
Pose pose_from_vector(const float* y_full);

}  // namespace diva::model
