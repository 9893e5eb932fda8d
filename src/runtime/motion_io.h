#pragma once
// Getting tracker frames into a diva::Tracker and poses out of it, for apps/divatrack and
// the tests: tracker CSV (file or a stream), clips, pose CSV, BVH and clip export, and the
// network windows that check an ONNX deployment.
//
// Tracker CSV: one frame a line, 31 comma-separated columns
//   time, then for head, lhand, rhand: px py pz qw qx qy qz ax ay az
// (seconds; metres; quaternion w, x, y, z; free acceleration m/s^2; our world frame, Y
// up). A header line (any first field that is not a number) is skipped. A device whose
// ten cells are empty or "nan" is missing in that frame (DeviceSample::valid = 0).
//
// Pose CSV: time, status, ticks, then for each of the 23 segments
// <Name>_px _py _pz _qw _qx _qy _qz, then contact_left, contact_right.
//
// BVH: data::write_bvh (data/export.h) of the predicted motion, read back by
// data::import_bvh.
#include <iosfwd>
#include <string>
#include <vector>

#include "data/clip.h"
#include "data/export.h"
#include "runtime/tracker.h"

namespace diva::runtime {

constexpr int kTrackerCsvColumns = 31;
std::string tracker_csv_header();
// Parses one line; false (with the reason in *error) when it is not a frame. A header
// line returns false with an empty *error.
bool parse_tracker_csv(const std::string& line, TrackerFrame& out, std::string* error);
std::string format_tracker_csv(const TrackerFrame& f);

std::string pose_csv_header();
std::string format_pose_csv(const TrackerPose& p);

// The clip's tracker channels (head, hands: segment pose and sensor acceleration) as the
// frames a live session would deliver, frame t at time t / fps.
std::vector<TrackerFrame> frames_from_clip(const data::Clip& clip);

// A predicted motion: the tracker's poses at consecutive model ticks.
struct PoseSequence {
  double fps = 60;
  model::Offsets skeleton = model::Offsets::Zero();
  std::vector<TrackerPose> poses;
};

void write_bvh(const std::string& path, const PoseSequence& seq);

// Network windows (Tracker::last_window() of every tick), the files that check an ONNX
// export of the same checkpoint on the same windows (tools/web/onnx_run.mjs; `divatrack
// --windows`): dir/case.json names the inputs and outputs with their shapes (without the
// batch), in order; dir/inputs.f32 and dir/outputs.f32 hold each window's inputs and this
// runtime's outputs in that order, float32 little-endian. Refuses windows whose z was drawn.
struct WindowTensor {
  const char* name;
  std::vector<int> dims;
};
const std::vector<WindowTensor>& network_window_inputs();   // x_proj, x_traj, prev_lower_*, traj_to_proj
const std::vector<WindowTensor>& network_window_outputs();  // full, contact, lower_proj, lower_traj
void write_network_windows(const std::string& dir, const std::vector<NetworkWindow>& windows);
// A window's inputs / outputs, flattened in the order above.
std::vector<float> window_inputs(const NetworkWindow& w);
std::vector<float> window_outputs(const NetworkWindow& w);
// The predicted motion as a clip (data::write_clip validates and writes it): segment
// poses, contacts thresholded at 0.5, accelerations derived from the motion (flagged, as
// are the contacts), one category "predicted".
data::Clip clip_from_poses(const PoseSequence& seq, const std::string& name);

}  // namespace diva::runtime
