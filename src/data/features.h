#pragma once
// Network inputs, targets and reference frames (paper §3.1, §3.2; DESIGN.md §4).
//
// Dimension letters: T = 29 input frames of a window (l + 1, l = 28), read from 30 raw
// frames so the first input frame has a velocity; J = 23 joints.
//
// Per input frame, 81 features:
//   for each tracker (head, left hand, right hand), 21 values (§3.1):
//     position 3 | rotation 6D 6 | velocity 9 = (linear 3, 6D of R_{t-1}^T R_t 6) | acceleration 3
//   then the head projected on the ground (x^HP), 18 values:
//     position 3 (y = 0) | yaw-only rotation 6D 6 | velocity 9 (linear 3, 6D of the yaw change 6)
// Linear velocities are finite differences times the frame rate (m/s); the relative
// rotations are in the body frame, so they are the same in every reference frame.
// Accelerations are the IMU free accelerations (m/s^2), rotated into the reference frame.
//
// Targets per input frame, 23 joints x 9 = 207 (upper 15 x 9 = 135 first, lower 8 x 9 = 72
// after): the joint's global position and its GLOBAL rotation (6D), both expressed in the
// window's reference frame; contacts 2 (left, right). Global rather than parent-relative
// rotations keep joint errors from compounding down the chain; model/skeleton.h converts.
//
// Reference frames: origin at the ground-projected head of the middle frame t - l/2
// (input index 14); R_proj faces that head's heading; R_traj faces the horizontal head
// displacement from input frame 0 to 28. When that displacement is shorter than
// `traj_min_disp` we blend towards R_proj's forward: v = d + eps (1 - |d|/eps)^2 f_proj.
// It equals the paper's definition for |d| >= eps, is smooth in d and reaches f_proj at
// d = 0. (No continuous direction field can extend d/|d| over the whole disc, so one
// singular point remains, at d = -0.38 eps f_proj; there we return f_proj.)
// model::FeatureOptions::traj_fallback = false turns this off: the paper's d / |d|.
#include <cstdint>
#include <string>
#include <vector>

#include "data/clip.h"
#include "model/inputs.h"  // model::FeatureOptions: the model's feature options

namespace diva::model {
class CalibModel;  // model/networks.h
}

namespace diva::data {

constexpr int kRawWindow = 30;
constexpr int kWindow = 29;
constexpr int kMidFrame = 14;  // t - l/2 as an input index
constexpr int kTrackerDim = 21;
constexpr int kHeadProjDim = 18;
constexpr int kFeatureDim = 3 * kTrackerDim + kHeadProjDim;  // 81
constexpr int kJointDim = 9;
constexpr int kUpperDim = model::kNumUpper * kJointDim;  // 135
constexpr int kLowerDim = model::kNumLower * kJointDim;  // 72
constexpr int kFullDim = model::kNumSegments * kJointDim;  // 207
constexpr int kContactDim = 2;
constexpr int kCalibJoints = model::kNumSegments - 1;  // offsets without the pelvis (§3.3)

// A yaw-only frame on the ground: world = R_y(yaw) * local + origin.
struct RefFrame {
  Vec3 origin = Vec3::Zero();
  double yaw = 0;
  Mat3 rotation() const { return model::rot_y(yaw); }
  Vec3 to_local(const Vec3& p) const;       // points
  Vec3 dir_to_local(const Vec3& v) const;   // directions, velocities
};

// One frame of the three trackers (head, left hand, right hand; kTrackerSegments order):
// everything the input features are made of. World frame; acc = free acceleration, m/s^2.
struct TrackerSample {
  std::array<Vec3, 3> pos;
  std::array<Mat3, 3> rot;
  std::array<Vec3, 3> acc;
};

// Per-frame world-space quantities that windows read, computed once per clip in double
// and kept as float (288 values a frame). Windows then only rotate and translate. The
// trackers' input (what a headset reports: kTrk*) is kept apart from the body's ground
// truth (kPos, kRot), which targets read: a perturbed or offset tracker
// (data/augment.h) changes the input, never the targets.
class FrameTable {
 public:
  static constexpr int kStride = 288;
  explicit FrameTable(const Clip& clip);
  // `frames` blank frames (categories -1) at `fps`, to be filled by set_trackers: the
  // runtime's sliding window of tracker-only input (src/runtime), where only the tracker
  // slots exist and window_features / reference_frames are all that may be read.
  FrameTable(int64_t frames, double fps);
  int64_t frames() const { return frames_; }
  double fps() const { return fps_; }
  const float* frame(int64_t t) const { return &data_[size_t(t) * kStride]; }
  int32_t category(int64_t t) const { return category_[size_t(t)]; }

  // Writes frame t's tracker slots (the trackers' positions and rotations, their
  // velocities, relative rotations and accelerations, the projected head's velocity and
  // yaw change, the head yaw) from this frame's sample and the previous frame's (null at
  // the start of a sequence: zero velocities). The one implementation of these
  // quantities: the clip constructor calls it for every frame too.
  void set_trackers(int64_t t, const TrackerSample& cur, const TrackerSample* prev);
  // Frame t's tracker sample as set_trackers stored it (rotations back from 6D).
  TrackerSample trackers(int64_t t) const;
  // A table of frames [begin, begin + n) of `src`, every slot copied (a window's own copy
  // to perturb).
  FrameTable(const FrameTable& src, int64_t begin, int64_t n);
  // Moves frames [n, frames) to [0, frames - n), leaving the last n as they were (the
  // caller overwrites them); a sliding window advances by n frames without allocating.
  void shift(int64_t n);

  // Offsets inside one frame's block.
  static constexpr int kPos = 0;           // (J, 3) joint positions
  static constexpr int kRot = 69;          // (J, 6) joint rotations, 6D, world
  static constexpr int kTrkVel = 207;      // (3, 3) tracker linear velocity, world
  static constexpr int kTrkDRot = 216;     // (3, 6) tracker relative rotation, body
  static constexpr int kTrkAcc = 234;      // (3, 3) tracker free acceleration, world
  static constexpr int kHpVel = 243;       // (3) projected head velocity, world
  static constexpr int kHpDRot = 246;      // (6) projected head yaw change
  static constexpr int kHeadYaw = 252;     // (2) sin, cos of the head yaw
  static constexpr int kContacts = 254;    // (2)
  static constexpr int kTrkPos = 256;      // (3, 3) tracker positions, world (the input)
  static constexpr int kTrkRot = 265;      // (3, 6) tracker rotations, 6D, world (the input)

 private:
  int64_t frames_ = 0;
  double fps_ = 0;
  std::vector<float> data_;
  std::vector<int32_t> category_;
};

struct WindowFrames {
  RefFrame proj, traj;
};

// Reference frames of the window of raw frames [start, start + 30).
WindowFrames reference_frames(const FrameTable& ft, int64_t start, const model::FeatureOptions& opt = {});

// x: (T, 81), y: (T, 207), y_prev_lower: (T, 72) the lower body one frame earlier (raw
// frames start .. start + 28, the L-model's previous-window condition, §3.5), expressed
// in the same frame; contacts: (T, 2). Any output pointer may be null. opt.accel picks the
// acceleration channels.
void window_features(const FrameTable& ft, int64_t start, const RefFrame& ref, float* x,
                     const model::FeatureOptions& opt = {});
void window_targets(const FrameTable& ft, int64_t start, const RefFrame& ref, float* y, float* y_prev_lower);
void window_contacts(const FrameTable& ft, int64_t start, float* contacts);

// AvatarPoser's own input (Jiang et al. 2022, its code), in the world frame and not
// normalised: x (T, 54), per input frame the three trackers' (head, left hand, right hand)
// 6D rotations (18), the 6D of their R_{t-1}^T R_t (18), positions (9, m) and position
// differences from the frame before (9, m per frame). No acceleration, no head projection.
constexpr int kAvatarPoserDim = 54;
void avatarposer_features(const FrameTable& ft, int64_t start, float* x);

// R_traj -> R_proj: both frames share the origin, so re-expressing is the yaw rotation
// R_y(yaw_traj - yaw_proj) applied to every position, direction and 6D column.
Mat3 traj_to_proj(const WindowFrames& w);
// In place on (T, 207) targets and on (T, 81) features.
void targets_traj_to_proj(const Mat3& D, float* y, int T);
void features_traj_to_proj(const Mat3& D, float* x, int T);

// Calibration sample (§3.3): inputs (6, 3, 9) = for each pose, position and 6D rotation of
// head, left hand, right hand in that pose's ground-projected head frame; targets (22, 3)
// = the subject's offsets of segments 1..22. The clip must carry calibration poses.
void calibration_sample(const Clip& clip, float* x, float* y);
// The skeleton the calibration model predicts from a clip's six calibration poses: its
// calibration_sample through the model (no gradients), the pelvis's row zero.
model::Offsets predict_skeleton(const model::CalibModel& calib, const Clip& clip);

}  // namespace diva::data
