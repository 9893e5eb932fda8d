#pragma once
// When an F-Model run writes its checkpoints, and how it resumes from one. last.h5: every
// train.checkpoint_every steps, at the last step and when the run stops; best.h5: after a
// validation whose MJPE is below every earlier one of the run (resumed parts included).
// Both are written atomically (nn::save_checkpoint) with everything a resumed run needs:
// weights, buffers, Adam's moments, the noise stream, the step, the mean pose, the best
// MJPE so far and the training seconds.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "model/networks.h"
#include "nn/optim.h"
#include "nn/rng.h"
#include "train/config.h"

namespace diva::train {

// A run killed while saving leaves "<checkpoint>.tmp.<pid>" (h5::write_atomically): the
// next start of the same run removes those of `outputs`, and logs each.
void remove_stale_saves(const std::vector<std::string>& outputs, const std::function<void(const std::string&)>& log);

// A run's checkpoints: <train.out_dir>/last.h5 and best.h5.
std::string last_checkpoint_path(const TrainConfig& cfg);
std::string best_checkpoint_path(const TrainConfig& cfg);

// Where a run starts: step 0 of a fresh run, or a checkpoint's state.
struct RunStart {
  int64_t step = 0;
  double best_mjpe = INFINITY;  // inf before the first validation
  double seconds = 0;           // training seconds of the run before this process
  std::vector<float> mean_pose;
};

// Loads `path` into net, adam and the noise stream and returns its state; the config that
// matters for the trajectory (model, seed, batch, architecture, B-Model form, streams,
// features) must be the checkpoint's.
RunStart resume_run(const std::string& path, const TrainConfig& cfg, model::FModel& net, nn::Adam& adam,
                    nn::Rng& noise);

class CheckpointPolicy {
 public:
  // For the run in cfg.train.out_dir; `start` gives the mean pose and the best MJPE so far.
  // fps: the training data's frame rate, recorded in every checkpoint.
  CheckpointPolicy(const TrainConfig& cfg, const model::FModel& net, const nn::Adam& adam, const nn::Rng& noise,
                   const RunStart& start, double fps);

  const std::string& last_path() const { return last_; }
  const std::string& best_path() const { return best_; }
  double best_mjpe() const { return best_mjpe_; }

  // After step `step` (1-based count of steps done): writes last.h5 when it is due, and
  // says whether it did.
  bool after_step(int64_t step, double seconds);
  // Writes last.h5 now (a stopped run).
  void write_last(int64_t step, double seconds);
  // After the validation at `step` gave `mjpe`: writes best.h5 when it is the lowest so
  // far, and says whether it did.
  bool after_validation(int64_t step, double mjpe, double seconds);

 private:
  void save(const std::string& path, int64_t step, double seconds) const;
  TrainConfig cfg_;
  const model::FModel& net_;
  const nn::Adam& adam_;
  const nn::Rng& noise_;
  std::vector<float> mean_pose_;
  double best_mjpe_, fps_;
  std::string last_, best_;
};

}  // namespace diva::train
