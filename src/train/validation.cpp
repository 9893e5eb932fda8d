#include "train/validation.h"

#include <chrono>

#include "train/evaluate.h"

namespace diva::train {

ValidationHook::ValidationHook(const TrainConfig& cfg, const std::vector<data::Clip>& val_clips,
                               std::vector<float> mean_pose)
    : cfg_(cfg), mean_pose_(std::move(mean_pose)) {
  for (int i = 0; i < int(val_clips.size()) && i < cfg.eval.val_clips; ++i) clips_.push_back(&val_clips[size_t(i)]);
}

bool ValidationHook::due(int64_t step) const {
  return active() && (step % cfg_.train.val_every == 0 || step == cfg_.train.steps);
}

Validation ValidationHook::run(model::FModel& net) const {
  const auto t0 = std::chrono::steady_clock::now();
  OnlineOptions oo;
  oo.max_frames = cfg_.eval.val_max_frames;
  oo.sample_z = cfg_.cvae.sample_z;
  oo.seed = cfg_.train.seed + 11;
  oo.mean_pose = mean_pose_;
  oo.use_contacts = cfg_.model.use_contacts;
  oo.features = cfg_.model.features;
  const OnlineResult r = evaluate_online(net, clips_, oo);
  net.train();
  Validation v;
  v.val = r.blend.result();
  v.baseline = r.baseline.result();
  v.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return v;
}

}  // namespace diva::train
