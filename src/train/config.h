#pragma once
// Training configuration: the fields configs/*.toml set, with their defaults. The keys
// that set them, their ranges and their meaning are one table (train/config_keys.h, which
// lifts the model's keys from model/model_config.h), from which reading, writing,
// validation and docs/CONFIG.md are all made. The resolved config is written into every
// checkpoint as TOML text, so a checkpoint alone rebuilds its model (model::ModelConfig
// reads the model's part of it).
#include <cstdint>
#include <string>

#include "data/augment.h"
#include "model/loss.h"
#include "model/model_config.h"
#include "model/networks.h"
#include "nn/hdf5.h"
#include "nn/optim.h"
#include "nn/toml.h"

namespace diva::train {

struct DataConfig {
  std::string dir;             // dataset folder with manifest.tsv; empty: generate one
  std::string gen_dir = "runs/data";  // where generated data goes
  uint64_t gen_seed = 1;
  int gen_subjects = 12;
  int gen_test_subjects = 2;
  int gen_val_subjects = 2;
  double gen_hours = 0.5;
  double gen_clip_seconds = 60;
  int stride = 1;              // raw frames between training windows
  int64_t norm_windows = 20000;
  // Each gradient chunk (train.chunk) draws its windows from its own fixed share of the
  // training clips (data::deal_clips), so a rank of a data-parallel run reads only the
  // clips of its chunks: a batch stratified over the shares, the same for any rank count.
  bool shard = false;
  // data.accel and data.traj_fallback are the model's: TrainConfig::model.features.
};

struct CvaeConfig {
  double prev_dropout = 0.9;   // §3.5
  // "element": inverted dropout per value, as nn.Dropout (kept values x 1/(1-p));
  // "sample": the whole previous-window lower body of a sample is dropped (zeroed) with
  // probability p and otherwise kept as is, so what the model sees at inference (a full,
  // unscaled history) also occurs in training.
  std::string prev_dropout_mode = "element";
  double contact_flip = 0.1;   // §3.5
  model::ConditionSource upper_source = model::ConditionSource::Predicted;
  model::ConditionSource contact_source = model::ConditionSource::GroundTruth;
  // cvae.use_contacts is the model's: TrainConfig::model.use_contacts.
  bool sample_z = false;       // inference: z ~ N(0, I) seeded (true) or z = 0 (false)
  // Scheduled sampling against exposure bias: the probability that a training window's
  // previous lower body is the model's own prediction (rolled out, without gradients,
  // over the prev_rollout_windows windows before it, the first from no history, as the
  // online protocol does) instead of the ground truth; it ramps up linearly from 0 over
  // the first prev_rollout_ramp steps (0: from the start).
  double prev_rollout = 0;
  int prev_rollout_windows = 2;
  int64_t prev_rollout_ramp = 0;
  double rollout_prob(int64_t step) const;  // at this step
};

struct OptimConfig {
  std::string optimizer = "adam";  // adam | adamw
  double lr = 1e-4;                // §3.8
  double weight_decay = 0;
  double clip_grad = 1.0;          // max global gradient norm; 0 disables
  // The schedule's form (kind, warm-up, step, floor); its base rate and length are lr and
  // train.steps, filled by TrainConfig::lr_schedule() (and nowhere else).
  nn::LrSchedule schedule;
};

struct TrainLoopConfig {
  int64_t steps = 60000;       // §3.8
  int64_t batch = 256;         // §3.8
  uint64_t seed = 1;
  int threads = 0;             // 0: OMP_NUM_THREADS / all cores (over the ranks of a node)
  // Windows per gradient chunk: the batch's forward and backward run chunk by chunk, each
  // with its own noise and BatchNorm statistics, and the gradients are summed in a fixed
  // tree, so that any number of ranks gives the same weights (train/dist.h). 0: the whole
  // batch at once (one process only).
  int64_t chunk = 0;
  // MB of gradients per bucket that a data-parallel step reduces while its last chunk's
  // backward pass goes on; 0: the whole gradient after the backward. The weights are the
  // same either way. Off by default: the reducing thread polls, and on a machine whose
  // cores all compute it costs more than it hides (docs/DISTRIBUTED.md).
  double bucket_mb = 0;
  int64_t log_every = 50;
  int64_t val_every = 1000;
  int64_t checkpoint_every = 1000;
  std::string out_dir = "runs/train";
};

struct EvalConfig {
  int val_clips = 8;            // clips of the validation split used while training
  int64_t val_max_frames = 600; // frames per clip in the online protocol while training
};

struct CalibConfig {  // calib.hidden is the model's: TrainConfig::model.calib_hidden
  int64_t steps = 2000;
  int64_t batch = 64;
  double lr = 1e-3;
  // Cosine from lr to 0 over the steps.
  nn::LrSchedule lr_schedule() const;
};

struct TrainConfig {
  // The model's part (name, [model], cvae.use_contacts, data.accel, data.traj_fallback,
  // calib.hidden): what a checkpoint needs to be loaded and run without the trainer.
  model::ModelConfig model;
  // [augment]: what a real headset does to the tracker input (data/augment.h), a fresh
  // draw per training window; every key 0 (off) by default.
  data::TrackerPerturbation augment;
  model::LossWeights loss;
  CvaeConfig cvae;
  OptimConfig optim;
  TrainLoopConfig train;
  DataConfig data;
  EvalConfig eval;
  CalibConfig calib;

  // Reads every key of the table; an unknown key, a wrong type or a value the key does
  // not allow is an error naming the file, the line, the key and what it must be.
  static TrainConfig from_toml(const nn::Toml& t);
  static TrainConfig load(const std::string& path);
  // All of the config a checkpoint stores (attribute /config), read as from_toml reads a
  // file: resuming a run, reporting one, exporting it. (model::load_fmodel reads only the
  // model's keys of it.)
  static TrainConfig from_checkpoint(const h5::File& f);
  static TrainConfig from_checkpoint(const std::string& path);
  // The resolved config as TOML: from_toml(to_toml()) is this config exactly.
  std::string to_toml() const;
  // The checks from_toml makes, for a config built in code ("config: key '...' must be").
  void validate() const;
  // The F-Model's learning rate of every step: optim.schedule with base rate optim.lr
  // over train.steps steps.
  nn::LrSchedule lr_schedule() const;
};

}  // namespace diva::train
