#pragma once
// Validation while training: the online protocol (evaluate_online) on the first
// eval.val_clips clips of the validation split, eval.val_max_frames frames each, every
// train.val_every steps and at the last step, with the mean-pose baseline beside it.
#include <cstdint>
#include <vector>

#include "data/clip.h"
#include "model/networks.h"
#include "train/config.h"
#include "train/metrics.h"

namespace diva::train {

struct Validation {
  Metrics val, baseline;
  double seconds = 0;  // wall-clock it took (left out of the training seconds)
};

class ValidationHook {
 public:
  // The clips must outlive the hook; mean_pose: the baseline's pose (207, R_proj).
  ValidationHook(const TrainConfig& cfg, const std::vector<data::Clip>& val_clips, std::vector<float> mean_pose);
  // False without validation clips: nothing to validate.
  bool active() const { return !clips_.empty(); }
  // After step `step` (steps done): is a validation due?
  bool due(int64_t step) const;
  // Runs the online protocol on the model and leaves it in training mode.
  Validation run(model::FModel& net) const;

 private:
  TrainConfig cfg_;
  std::vector<const data::Clip*> clips_;
  std::vector<float> mean_pose_;
};

}  // namespace diva::train
