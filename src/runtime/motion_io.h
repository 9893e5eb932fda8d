#pragma once
// Getting tracker frames into a diva::Tracker and poses out of it, for apps/divatrack and
// the tests: tracker CSV (file or a stream), clips, pose CSV, BVH and clip export.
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
// The predicted motion as a clip (data::write_clip validates and writes it): segment
// poses, contacts thresholded at 0.5, accelerations derived from the motion (flagged, as
// are the contacts), one category "predicted".
data::Clip clip_from_poses(const PoseSequence& seq, const std::string& name);

}  // namespace diva::runtime
