#pragma once
// Evaluation reports (DESIGN.md §8): the online protocol over held-out clips with the
// ground-truth skeleton (the paper's DivaTrack) and with the skeleton the calibration
// model predicts (DivaTrack*), the three streams separately (Table 5), the mean-pose
// baseline, and breakdowns per motion category and per segment. Printed as terminal
// tables and written as JSON and CSV.
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "data/augment.h"
#include "data/clip.h"
#include "data/features.h"
#include "model/networks.h"
#include "train/metrics.h"

namespace diva::train {

// One clip through the online protocol, frame by frame, from its first frame (the HTML
// report's 3D viewer and contact timeline). World frame, metres.
struct ClipTrace {
  std::string name;
  double fps = 60;
  int64_t frames = 0;            // traced frames
  int64_t first_predicted = 0;   // the first frame with a prediction (the first window's last)
  std::vector<float> gt, pred;   // (frames, 23, 3) segment positions; pred NaN before first_predicted
  std::vector<float> trackers;   // (frames, 3, 7) head, left hand, right hand: position, quaternion w x y z
  std::vector<float> gt_contact, pred_contact;  // (frames, 2) left, right; pred NaN where there is none
  std::vector<std::string> category_names;
  std::vector<int32_t> category;  // (frames) index into category_names
  bool defined() const { return frames > 0; }
};

struct EvalReport {
  std::string checkpoint, data_dir, split;
  std::string model_label = "DivaTrack";  // model_label() of the model
  bool oracle_contacts = false;
  bool feedback = true, oracle_history = false;
  int clips = 0;
  bool sample_z = false;
  int64_t frames = 0;
  std::vector<std::string> category_names;
  Metrics blend, proj, traj, baseline;
  bool has_calibrated = false;
  Metrics calibrated;
  double calib_bone_error_cm = 0;  // mean |bone length error| of the predicted skeletons
  std::vector<std::string> skipped;        // clips shorter than one window: nothing predicted
  std::vector<std::string> partial_clips;  // partial-body clips (imported with --allow-partial)
  std::map<int, Metrics> by_category;               // blended, ground-truth skeleton
  std::vector<std::pair<double, double>> by_segment;  // (cm, deg) per segment
  ClipTrace trace;                                    // EvalRequest::trace_clip's, when asked
};

struct EvalRequest {
  int64_t max_frames = -1;
  bool sample_z = false;
  uint64_t seed = 1;
  bool use_contacts = true;
  bool feedback = true;
  bool oracle_contacts = false;   // ground-truth contacts condition the L-Model (Table 6)
  bool oracle_history = false;    // the ground-truth previous lower body instead of the feedback
  model::FeatureOptions features;  // the checkpoint's (config data.accel)
  double model_fps = 0;           // the checkpoint's training rate: clips at another rate are refused
  int body_convention = 0;        // the checkpoint's body convention: refused unless current (0: unchecked)
  data::TrackerPerturbation perturb;  // test-time perturbation of the tracker input (OnlineOptions::perturb)
  uint64_t perturb_seed = 1;
  const model::CalibModel* calib = nullptr;  // also evaluate with predicted skeletons
  std::vector<float> mean_pose;              // baseline pose (207), empty: no baseline
  std::function<void(const std::string& stage, int done, int total)> progress;
  int trace_clip = -1;          // >= 0: keep this clip's frames in EvalReport::trace
  int64_t trace_frames = 900;   // at most this many frames of it (15 s at 60 Hz)
};

// "DivaTrack", "DivaTrack (R_proj only)", "AvatarPoser", "AvatarPoser-style (ours)", ...
std::string model_label(const model::FModel& m);

// With a calibration model, every clip's skeleton is predicted (and its calibration poses
// checked) before anything is evaluated, so a clip without them fails at once.
EvalReport evaluate_clips(model::FModel& model, const std::vector<const data::Clip*>& clips, const EvalRequest& req);

std::string format_report(const EvalReport& r);
void write_report_json(const std::string& path, const EvalReport& r);
void write_report_csv(const std::string& path, const EvalReport& r);

}  // namespace diva::train
