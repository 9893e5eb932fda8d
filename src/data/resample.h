#pragma once
// Clip-level operations that importers, divaeval and divatrack share: a rigid skeleton
// fitted to a non-rigid recording, and resampling to another frame rate (issue 13).
#include <cstdint>
#include <string>

#include "data/clip.h"

namespace diva::data {

// What fitting one rigid skeleton to a recording changed.
struct RigidFit {
  // Largest |recorded position - forward kinematics| over every frame and segment, m,
  // where forward kinematics runs from the recorded pelvis position, the recorded
  // orientations and the fitted offsets. For a rigid source this is its rounding error.
  double max_residual = 0;
  int residual_segment = 0;
  int64_t residual_frame = 0;
  // Largest spread (max - min over frames) of one bone's length in the recording, m.
  double max_length_spread = 0;
  int spread_segment = 0;
};

// One skeleton for the whole clip: each offset is the per-component median over frames of
// G_parent^T (p_j - p_parent), robust to the frames where a fusion engine stretches a bone.
// The positions are then re-solved by forward kinematics from the pelvis, so the clip is
// rigid and every frame agrees with clip.offsets exactly. Returns what it changed.
RigidFit fit_rigid_skeleton(Clip& clip);

// Largest |position - FK(pelvis, orientations, offsets)| of a clip as it is, m (0 for a
// clip whose positions follow its offsets).
double fk_residual(const Clip& clip, int* segment = nullptr, int64_t* frame = nullptr);

// The clip at another frame rate, the same time span (frame k at k / fps): the pelvis
// position linear and every orientation slerped between the two source frames around each
// output time, the other positions by forward kinematics from those and clip.offsets (so
// the skeleton stays rigid; at a source frame every value is the source's). Measured
// accelerations: averaged over each output interval when the rate drops (as an IMU's
// delta-velocity output is), interpolated linearly when it rises; derived ones are
// derived again at the new rate. Contacts, heel/toe channels and categories: the nearest
// source frame. Calibration poses are kept. The source must be rigid (fit_rigid_skeleton).
Clip resample_clip(const Clip& clip, double fps);

// Spherical linear interpolation between unit quaternions (w, x, y, z), the shorter arc.
Quat slerp(const Quat& a, const Quat& b, double u);

}  // namespace diva::data
