#pragma once
// End-to-end training of the F-Model with Eq. 1 (§3.8), and of the calibration MLP (§3.3).
//
// A run writes into its out_dir: last.h5 (every checkpoint_every steps, atomically),
// best.h5 (the lowest validation MJPE), train_log.csv (every loss term, every step),
// val_log.csv (the paper's metrics of each validation, with the mean-pose baseline).
// Resuming from last.h5 continues bitwise-identically to an uninterrupted run with the
// same seed and thread count: weights, buffers, Adam moments, the noise RNG and the data
// order are all restored.
#include <functional>
#include <string>
#include <vector>

#include "data/windows.h"
#include "train/config.h"
#include "train/data_source.h"
#include "train/dist.h"
#include "train/metrics.h"

namespace diva::train {

struct TrainerOptions {
  // The ranks of a data-parallel run (mpirun; train/dist.h); nullptr: this process alone.
  // Every rank runs train_fmodel with the same config; rank 0 alone logs, validates and
  // writes the checkpoints and the logs.
  const dist::World* world = nullptr;
  std::string resume;       // checkpoint to resume from; empty: start fresh
  int64_t stop_after = -1;  // stop (with a checkpoint, like Ctrl-C) after this many steps
  std::function<void(const std::string&)> log;  // one line per call; default: stdout
  bool progress = true;     // the live progress line (only on a terminal)
};

struct TrainSummary {
  int64_t start_step = 0, end_step = 0;
  bool interrupted = false;
  std::vector<double> losses;  // total loss of every step run here
  std::vector<std::string> term_names;
  std::vector<double> first_terms, last_terms;  // per-term means of the first / last log window
  bool has_val = false;
  Metrics val, best_val, baseline;
  std::string last_checkpoint, best_checkpoint, data_dir;
  // In the ranks' collectives, this process's steps together, and the part of it the
  // steps waited for (the rest overlapped the backward pass).
  double comm_seconds = 0, exposed_seconds = 0;
  // A data-parallel run: each rank's peak resident memory (MB), in rank order.
  std::vector<double> peak_mb;
};

TrainSummary train_fmodel(const TrainConfig& cfg, const TrainerOptions& opt = {});

struct CalibSummary {
  std::vector<double> losses;
  std::vector<std::string> joint_names;       // Table 3 groups (Chest ... Toe)
  std::vector<double> bone_error_cm;          // mean |bone length error| per group, test split
  double mean_error_cm = 0;
  std::string checkpoint;
};
CalibSummary train_calibration(const TrainConfig& cfg, const TrainerOptions& opt = {});

// Scheduled sampling (cvae.prev_rollout): the previous lower body of the windows `chosen`
// (indices into `batch`) becomes the model's own prediction of it. The model runs as at
// inference (eval mode, no gradients, z = 0 or drawn from `noise` with cvae.sample_z) over
// the cvae.prev_rollout_windows windows before each chosen one, the first with no history
// and each later one fed the one before, exactly as evaluate_online slides over a clip; a
// window at the start of its clip has no history (zeros). Writes batch.y_prev_lower_proj /
// _traj, in the batch windows' own frames, and leaves the model in eval mode.
void rollout_prev_lower(model::FModel& net, const data::WindowDataset& ds, data::Batch& batch,
                        const std::vector<int64_t>& chosen, const TrainConfig& cfg, nn::Rng& noise);

// Ctrl-C / SIGTERM: the running training loop writes a checkpoint and returns.
void install_stop_handlers();
void request_stop();
bool stop_requested();

}  // namespace diva::train
