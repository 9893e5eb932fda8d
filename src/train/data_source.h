#pragma once
// The training data of an F-Model run: the dataset (generated when data.dir is empty), its
// training windows and validation clips, the seeded batch order, the normalisation
// statistics and the mean pose of a fresh run, and each window's skeleton. Augmentation
// ([augment]) is the windows' own: BatchSampler gives each batch its seed.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "data/windows.h"
#include "model/networks.h"
#include "train/config.h"

namespace diva::train {

using LogFn = std::function<void(const std::string&)>;

// Makes sure the config's dataset exists (generating it when data.dir is empty) and
// returns its folder.
std::string ensure_dataset(const DataConfig& d, const LogFn& log);

class DataSource {
 public:
  // Loads the training split (and, with `validation`, the validation split when there is
  // one; otherwise the log says validation is skipped) and cuts the training windows; the
  // batch order starts at step 0. (Ranks other than 0 of a data-parallel run do not
  // validate.)
  DataSource(const TrainConfig& cfg, const LogFn& log, bool validation = true);

  const std::string& dir() const { return dir_; }
  const data::WindowDataset& windows() const { return *ds_; }
  const std::vector<data::Clip>& train_clips() const { return train_; }
  const std::vector<data::Clip>& val_clips() const { return val_; }

  // A fresh run: the inputs' per-stream mean and std over data.norm_windows windows into
  // the model's buffers, and the mean last-frame pose (the validation's baseline).
  void normalise(model::FModel& net) const;
  std::vector<float> mean_pose() const;

  // The batch order from step `step` on (a resumed run), as if `step` batches were drawn.
  void start_at(int64_t step);
  // The next training batch (augmented when [augment] asks for it).
  void next(data::Batch& b);
  // The same in two parts, for a step over chunks (train.chunk): the next batch's windows,
  // then windows [first, first + n) of it, filled as next() fills them.
  data::BatchSampler::BatchDraw draw();
  void fill(const data::BatchSampler::BatchDraw& d, int64_t first, int64_t n, data::Batch& b) const;
  // (B, 23, 3): the skeleton of each window's clip, for the loss's forward kinematics.
  nn::Tensor offsets(const data::Batch& b) const;

 private:
  TrainConfig cfg_;
  std::string dir_;
  std::vector<data::Clip> train_, val_;
  std::unique_ptr<data::WindowDataset> ds_;
  std::unique_ptr<data::BatchSampler> sampler_;
};

}  // namespace diva::train
