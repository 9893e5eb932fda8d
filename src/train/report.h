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

struct EvalReport {
  std::string checkpoint, data_dir, split;
  std::string model_label = "DivaTrack";  // "AvatarPoser-style" for the baseline arch
  bool oracle_contacts = false;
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
};

struct EvalRequest {
  int64_t max_frames = -1;
  bool sample_z = false;
  uint64_t seed = 1;
  bool use_contacts = true;
  bool feedback = true;
  bool oracle_contacts = false;   // ground-truth contacts condition the L-Model (Table 6)
  data::FeatureOptions features;  // the checkpoint's (config data.accel)
  double model_fps = 0;           // the checkpoint's training rate: clips at another rate are refused
  data::TrackerPerturbation perturb;  // test-time perturbation of the tracker input (OnlineOptions::perturb)
  uint64_t perturb_seed = 1;
  const model::CalibModel* calib = nullptr;  // also evaluate with predicted skeletons
  std::vector<float> mean_pose;              // baseline pose (207), empty: no baseline
  std::function<void(const std::string& stage, int done, int total)> progress;
};

// With a calibration model, every clip's skeleton is predicted (and its calibration poses
// checked) before anything is evaluated, so a clip without them fails at once.
EvalReport evaluate_clips(model::FModel& model, const std::vector<const data::Clip*>& clips, const EvalRequest& req);

// The skeleton the calibration model predicts from a clip's six calibration poses.
model::Offsets predict_skeleton(const model::CalibModel& calib, const data::Clip& clip);

std::string format_report(const EvalReport& r);
void write_report_json(const std::string& path, const EvalReport& r);
void write_report_csv(const std::string& path, const EvalReport& r);

}  // namespace diva::train
