#include "train/checkpoints.h"

#include <cmath>

#include "data/windows.h"
#include "nn/checkpoint.h"
#include "nn/hdf5.h"
#include "model/model_file.h"
#include "nn/toml.h"

namespace diva::train {

void remove_stale_saves(const std::vector<std::string>& outputs, const std::function<void(const std::string&)>& log) {
  for (const std::string& p : outputs)
    for (const std::string& r : h5::remove_stale_temporaries(p))
      log("removed " + r + " (a temporary file left by an interrupted save)");
}

std::string last_checkpoint_path(const TrainConfig& cfg) { return cfg.train.out_dir + "/last.h5"; }
std::string best_checkpoint_path(const TrainConfig& cfg) { return cfg.train.out_dir + "/best.h5"; }

RunStart resume_run(const std::string& path, const TrainConfig& cfg, model::FModel& net, nn::Adam& adam,
                    nn::Rng& noise) {
  RunStart s;
  h5::File f = h5::File::open(path);
  nn::CheckpointInfo info = nn::load_checkpoint(f, net, &adam);
  DIVA_CHECK(info.has_rng, path, ": checkpoint has no RNG state; it cannot resume a run");
  noise.set_state(info.rng_state);
  s.step = info.step;
  s.mean_pose = f.read<float>("train/mean_pose", {data::kFullDim});
  s.best_mjpe = f.attr_double("train", "best_mjpe");
  DIVA_CHECK(!std::isnan(s.best_mjpe) && s.best_mjpe >= 0, path, ": attribute train/best_mjpe = ", s.best_mjpe,
             ", expected a validation MJPE (cm) or inf");
  if (f.has_attr("train", "seconds")) s.seconds = f.attr_double("train", "seconds");
  DIVA_CHECK(std::isfinite(s.seconds) && s.seconds >= 0, path, ": attribute train/seconds = ", s.seconds,
             ", expected the run's training seconds so far (>= 0)");
  const TrainConfig stored = TrainConfig::from_toml(nn::Toml::parse(info.config, path + " (stored config)"));
  DIVA_CHECK(stored.model.net.dim == cfg.model.net.dim && stored.model.net.layers == cfg.model.net.layers &&
                 stored.train.seed == cfg.train.seed && stored.train.batch == cfg.train.batch &&
                 stored.train.chunk == cfg.train.chunk && stored.data.shard == cfg.data.shard &&
                 stored.model.net.arch == cfg.model.net.arch && stored.model.net.blend == cfg.model.net.blend &&
                 stored.model.net.streams == cfg.model.net.streams && stored.model.features.accel == cfg.model.features.accel &&
                 stored.model.features.traj_fallback == cfg.model.features.traj_fallback,
             path, ": checkpoint was written by a run with a different model, seed, batch size, gradient chunk, data sharding, "
             "architecture, B-Model form, streams, acceleration source or R_traj fallback");
  return s;
}

CheckpointPolicy::CheckpointPolicy(const TrainConfig& cfg, const model::FModel& net, const nn::Adam& adam,
                                   const nn::Rng& noise, const RunStart& start, double fps)
    : cfg_(cfg),
      net_(net),
      adam_(adam),
      noise_(noise),
      mean_pose_(start.mean_pose),
      best_mjpe_(start.best_mjpe),
      fps_(fps),
      last_(last_checkpoint_path(cfg)),
      best_(best_checkpoint_path(cfg)) {}

void CheckpointPolicy::save(const std::string& path, int64_t step, double seconds) const {
  nn::CheckpointInfo info;
  info.step = step;
  info.has_rng = true;
  info.rng_state = noise_.state();
  info.config = cfg_.to_toml();
  nn::save_checkpoint(path, net_, &adam_, info, [&](h5::File& f) {
    f.write("train/mean_pose", mean_pose_.data(), {data::kFullDim});
    f.set_attr("train", "best_mjpe", best_mjpe_);
    f.set_attr("train", "seconds", seconds);
    model::write_training_meta(f, fps_);
  });
}

bool CheckpointPolicy::after_step(int64_t step, double seconds) {
  if (step % cfg_.train.checkpoint_every != 0 && step != cfg_.train.steps) return false;
  save(last_, step, seconds);
  return true;
}

void CheckpointPolicy::write_last(int64_t step, double seconds) { save(last_, step, seconds); }

bool CheckpointPolicy::after_validation(int64_t step, double mjpe, double seconds) {
  if (!(mjpe < best_mjpe_)) return false;
  best_mjpe_ = mjpe;
  save(best_, step, seconds);
  return true;
}

}  // namespace diva::train
