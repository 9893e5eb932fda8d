#pragma once
// The training data of an F-Model run: the dataset (generated when data.dir is empty), its
// training windows and validation clips, the seeded batch order, the normalisation
// statistics and the mean pose of a fresh run, and each window's skeleton. Augmentation
// ([augment]) is the windows' own: BatchSampler gives each batch its seed.
//
// With data.shard, the training clips are dealt into one fixed share per gradient chunk
// (data::deal_clips over the manifest), and chunk k of every batch is drawn from share k
// by its own sampler. A rank of a data-parallel run loads only the shares of its chunks;
// the statistics of a fresh run are summed over the shares in share order, so every
// number is the same for any number of ranks.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "data/windows.h"
#include "model/networks.h"
#include "train/config.h"
#include "train/dist.h"

namespace diva::train {

using LogFn = std::function<void(const std::string&)>;

// Makes sure the config's dataset exists (generating it when data.dir is empty) and
// returns its folder.
std::string ensure_dataset(const DataConfig& d, const LogFn& log);

class DataSource {
 public:
  // Loads the training split, or with data.shard this rank's shares of it (one per chunk
  // of ChunkShare::of(cfg, world)), and, with `validation`, the validation split when there
  // is one (otherwise the log says validation is skipped); cuts the training windows; the
  // batch order starts at step 0. (Ranks other than 0 of a data-parallel run do not
  // validate.) Sharded, every rank of `world` must construct it (the log line of what each
  // rank reads is gathered).
  DataSource(const TrainConfig& cfg, const LogFn& log, bool validation = true,
             const dist::World& world = dist::World::alone());

  const std::string& dir() const { return dir_; }
  // The windows and clips of the first share this process holds (unsharded: the whole
  // training split).
  const data::WindowDataset& windows() const { return *shares_.front().ds; }
  const std::vector<data::Clip>& train_clips() const { return shares_.front().clips; }
  const std::vector<data::Clip>& val_clips() const { return val_; }
  bool sharded() const { return cfg_.data.shard; }
  // Sharded: the shares (= chunks of a batch), and the first one this process holds.
  int num_shares() const { return num_shares_; }
  int first_share() const { return first_share_; }

  // A fresh run: the inputs' per-stream mean and std over data.norm_windows windows into
  // the model's buffers; returns the mean last-frame pose (the validation's baseline).
  // Sharded, each share samples norm_windows / shares windows and the shares' sums
  // (statistic_sums) of every rank of `world` are added in share order (a collective).
  std::vector<float> normalise(model::FModel& net, const dist::World& world = dist::World::alone()) const;
  // One row per share held, in share order: data::NormSums::kRow values, then the
  // kFullDim + 1 of last_frame_pose_sums.
  std::vector<double> statistic_sums() const;
  static constexpr int64_t kStatRow = data::NormSums::kRow + data::kFullDim + 1;

  // The batch order from step `step` on (a resumed run), as if `step` batches were drawn.
  void start_at(int64_t step);
  // The next training batch (augmented when [augment] asks for it), and its skeletons
  // (B, 23, 3) for the loss's forward kinematics. Unsharded only.
  void next(data::Batch& b, nn::Tensor& offsets);
  // The same in two parts, for a step over chunks (train.chunk): the next batch's windows
  // (one draw per share held; unsharded, one for the whole batch), then windows
  // [first, first + n) of it, filled as next() fills them, with their skeletons. Returns
  // the windows' dataset (for scheduled sampling's rollout). Sharded, [first, first + n)
  // must be one chunk held here.
  using Draw = std::vector<data::BatchSampler::BatchDraw>;
  Draw draw();
  const data::WindowDataset& fill(const Draw& d, int64_t first, int64_t n, data::Batch& b,
                                  nn::Tensor& offsets) const;

 private:
  struct Share {
    int index = 0;  // 0 unsharded
    std::vector<data::Clip> clips;
    std::unique_ptr<data::WindowDataset> ds;
    std::unique_ptr<data::BatchSampler> sampler;
  };
  uint64_t sampler_seed(int share) const;
  nn::Tensor offsets(const Share& s, const data::Batch& b) const;
  TrainConfig cfg_;
  std::string dir_;
  int num_shares_ = 1, first_share_ = 0;
  int64_t per_batch_ = 0;  // windows each share gives a batch: train.batch, or train.chunk sharded
  std::vector<Share> shares_;
  std::vector<data::Clip> val_;
};

}  // namespace diva::train
