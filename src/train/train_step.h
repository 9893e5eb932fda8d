#pragma once
// One optimisation step of the F-Model on a batch (§3.8): the batch's inputs and the CVAE
// noise, scheduled sampling, the forward, Eq. 1, the backward, gradient clipping, the
// schedule's learning rate and Adam. The noise stream is the run's (saved in its
// checkpoints): every draw of a step comes from it, in a fixed order, so the same seed
// gives the same steps.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "data/windows.h"
#include "model/loss.h"
#include "model/networks.h"
#include "nn/layers.h"
#include "nn/optim.h"
#include "train/config.h"
#include "train/dist.h"

namespace diva::train {

// The training inputs of a batch, both streams: features, previous lower body, ground
// truth, the condition sources, and the CVAE noise (eps, the previous-lower keep mask,
// the contact flips) drawn from `noise`, R_proj's stream first. The previous lower body
// is the batch's own tensor (scheduled sampling overwrites it in place).
model::FModelInputs training_inputs(const data::Batch& b, const TrainConfig& cfg, nn::Rng& noise);
// Eq. 1's targets: the ground truth of `in` (training_inputs), the contacts and each
// window's skeleton (B, 23, 3).
model::LossTargets training_targets(const data::Batch& b, const model::FModelInputs& in, const nn::Tensor& offsets);

struct StepResult {
  double lr = 0, total = 0, grad_norm = 0;  // grad_norm: before clipping
  std::vector<std::pair<std::string, double>> terms;  // Eq. 1's unweighted terms, in order
  // A chunked step over MPI: seconds in the ranks' collectives (on any thread), and the part
  // of them the step waited for (not hidden behind the backward pass).
  double comm_seconds = 0, exposed_seconds = 0;
};

// The chunks of each batch this process computes (train.chunk > 0): chunk k is windows
// [k chunk, (k + 1) chunk) of the batch; rank r of N has chunks [first, first + count).
struct ChunkShare {
  int64_t chunk = 0, chunks = 1, first = 0, count = 1;
  // train.batch / train.chunk chunks over `world`'s ranks: a power of two of chunks (the
  // config's rule) over a power of two of ranks that divides it.
  static ChunkShare of(const TrainConfig& cfg, const dist::World& world);
};

// Fills `b` with windows [first, first + n) of the step's batch and `offsets` with their
// skeletons, and returns their dataset (DataSource::fill).
using ChunkFill =
    std::function<const data::WindowDataset&(int64_t first, int64_t n, data::Batch& b, nn::Tensor& offsets)>;

class TrainStep {
 public:
  // Adam (or AdamW) over net's parameters with the config's rate, decay and schedule.
  // `last_checkpoint`: where the run keeps its last good checkpoint, named when a step
  // diverges.
  TrainStep(model::FModel& net, const data::WindowDataset& windows, const TrainConfig& cfg, nn::Rng& noise,
            std::string last_checkpoint);

  // The update with 0-based index `step` on `batch` (offsets: DataSource::next), the
  // model in training mode. Scheduled sampling (cvae.prev_rollout) rewrites the batch's
  // previous lower body of the windows it picks. A non-finite network output, loss term
  // or gradient stops with an error naming it and the last good checkpoint.
  StepResult run(data::Batch& batch, const nn::Tensor& offsets, int64_t step);
  // The same update over chunks (train.chunk > 0): this process runs its share of the
  // batch's chunks, each filled by `fill`, with its own noise stream (from the run's,
  // keyed by the step and the chunk index) and its own BatchNorm statistics; the chunks'
  // gradients, loss terms and BatchNorm statistics of every rank are combined in the fixed
  // order of dist::World, so the update is bitwise the same for any number of ranks.
  StepResult run_chunked(const ChunkFill& fill, int64_t step, const dist::World& world);

  nn::Adam& adam() { return adam_; }
  const nn::LrSchedule& schedule() const { return sched_; }

 private:
  [[noreturn]] void diverged(int64_t step, const std::string& what) const;
  // Stops the step when an output feeding the loss is not finite.
  void check_outputs(const model::FModelOut& fo, int64_t step) const;
  // A batch's inputs and CVAE noise, scheduled sampling (over `windows`, the batch's
  // dataset), the forward and Eq. 1, every draw from `noise` in that order; the gradients
  // zeroed for the backward.
  model::LossTerms forward_loss(const data::WindowDataset& windows, data::Batch& batch, const nn::Tensor& offsets,
                                int64_t step, nn::Rng& noise);
  // Clipping, the schedule's rate and Adam on the gradients now in the parameters.
  void update(StepResult& r, int64_t step);
  model::FModel& net_;
  const data::WindowDataset& windows_;
  TrainConfig cfg_;
  nn::Rng& noise_;
  std::string last_checkpoint_;
  nn::Adam adam_;
  nn::LrSchedule sched_;
  // run_chunked's gradient buffers, kept from step to step (fresh ones cost page faults).
  std::optional<dist::TreeSum> tree_;
  std::vector<float> flat_, sum_;
};

}  // namespace diva::train
