#pragma once
// The online protocol (§4, DESIGN.md §8): slide over each clip one frame at a time, predict
// the last frame of every 29-frame window, and feed the predicted lower body back as the
// next window's previous-lower condition (re-expressed in the new window's frame). The
// final pose of each frame is reconstructed from the tracked head, the predicted rotations
// and the skeleton (§3.7). Clips run in lockstep, batched together. The windows' inputs are
// data::WindowInputs', the network's step model::FModel::forward_last_frame: both the
// runtime's (diva::Tracker).
#include <functional>
#include <string>
#include <vector>

#include "data/augment.h"
#include "data/clip.h"
#include "data/features.h"
#include "model/networks.h"
#include "train/metrics.h"

namespace diva::train {

struct OnlineOptions {
  int64_t max_frames = -1;  // predicted frames per clip; -1: all
  bool sample_z = false;    // z ~ N(0, I) from `seed`, or z = 0
  uint64_t seed = 1;
  bool use_contacts = true; // the Table 6 ablation feeds zero contacts to the L-Model
  bool feedback = true;     // false: the previous lower body is always zero (no history)
  // Teacher forcing: the previous lower body is the ground truth of every window (as in
  // training without dropout), the upper bound the feedback is measured against.
  bool oracle_history = false;
  bool oracle_contacts = false;  // condition the L-Model on ground-truth contacts (Table 6)
  model::FeatureOptions features;  // must match the training features (the config's data.accel)
  // The model's frame rate (its checkpoint's training rate): a clip at another rate is an
  // error naming both (resample it first: data::resample_clip). 0: not checked.
  double model_fps = 0;
  // The tracker input of every clip perturbed (data/augment.h) with one draw of the
  // constants per clip, from Rng(perturb_seed + clip index); the targets stay clean.
  data::TrackerPerturbation perturb;
  uint64_t perturb_seed = 1;
  // Skeleton per clip for the reconstruction; empty: each clip's own (ground truth).
  std::vector<model::Offsets> skeletons;
  // A mean pose (207, in R_proj) for the trivial baseline; empty: no baseline.
  std::vector<float> mean_pose;
  std::function<void(int clips_done, int clips_total)> on_clip_done;
  // Called for every predicted frame with the blended world-space pose; contact is null
  // for the baseline arch (no contacts).
  std::function<void(int clip, int64_t frame, const model::Pose& world, const float* contact)> on_frame;
};

struct OnlineResult {
  std::vector<std::string> category_names;  // indices used by the accumulators
  std::vector<std::string> skipped;         // clips shorter than one window (30 frames): nothing predicted
  MetricAccumulator blend{60}, proj{60}, traj{60}, baseline{60};  // proj, traj: empty for the baseline arch
  int64_t frames = 0;
};

// Throws when no clip is long enough for one window (nothing would be measured), naming
// the clips and their lengths; shorter clips among longer ones are listed in `skipped`.
OnlineResult evaluate_online(model::FModel& model, const std::vector<const data::Clip*>& clips,
                             const OnlineOptions& opt);

// The mean of the last-frame full-body targets (R_proj) over the training windows: the
// trivial baseline's pose, placed under the tracked head.
std::vector<float> mean_last_frame_pose(const std::vector<data::Clip>& clips, int64_t max_windows, uint64_t seed);
// Its sums: kFullDim sums of the last-frame targets, then the windows counted. The sums of
// several clip sets (the shares of a sharded run) add up, in a fixed order, to the mean of
// their samples together (mean_pose_of).
std::vector<double> last_frame_pose_sums(const std::vector<data::Clip>& clips, int64_t max_windows, uint64_t seed);
std::vector<float> mean_pose_of(const std::vector<double>& sums);

}  // namespace diva::train
