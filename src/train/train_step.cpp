#include "train/train_step.h"

#include <cmath>
#include <filesystem>
#include <sstream>

#include "nn/ops/shape.h"
#include "nn/tape.h"
#include "train/trainer.h"

namespace diva::train {

using nn::Tensor;

namespace {

// A 0/1 mask with P(1) = p.
Tensor bernoulli_mask(const nn::Shape& s, double p, nn::Rng& rng) {
  Tensor m = Tensor::empty(s);
  float* d = m.data<float>();
  for (int64_t i = 0; i < m.numel(); ++i) d[i] = rng.uniform() < p ? 1.f : 0.f;
  return m;
}

nn::AdamOptions adam_options(const OptimConfig& o) {
  nn::AdamOptions ao;
  ao.lr = o.lr;
  ao.weight_decay = o.weight_decay;
  ao.decoupled = o.optimizer == "adamw";
  return ao;
}

}  // namespace

model::FModelInputs training_inputs(const data::Batch& b, const TrainConfig& cfg, nn::Rng& noise) {
  const int64_t B = b.size, T = data::kWindow;
  model::FModelInputs in;
  auto stream = [&](model::PModelInputs& p, const Tensor& x, const Tensor& y, const Tensor& prev) {
    p.x = x;
    p.prev_lower = prev;
    p.gt_upper = nn::ops::slice(y, 2, 0, model::kUpperDim);
    p.gt_lower = nn::ops::slice(y, 2, model::kUpperDim, model::kFullDim);
    p.gt_contact = b.contacts;
    p.upper_source = cfg.cvae.upper_source;
    p.contact_source = cfg.cvae.contact_source;
    p.use_contacts = cfg.model.use_contacts;
    p.noise.eps = nn::randn({B, cfg.model.net.latent}, noise);
    const bool per_sample = cfg.cvae.prev_dropout_mode == "sample";
    p.noise.prev_drop = per_sample ? 0.0 : cfg.cvae.prev_dropout;  // a sample-level keep is not rescaled
    if (cfg.cvae.prev_dropout > 0)
      p.noise.prev_keep = bernoulli_mask(per_sample ? nn::Shape{B, 1, 1} : nn::Shape{B, T, model::kLowerDim},
                                         1.0 - cfg.cvae.prev_dropout, noise);
    if (cfg.cvae.contact_flip > 0) p.noise.flip = bernoulli_mask({B, T, 2}, cfg.cvae.contact_flip, noise);
  };
  stream(in.proj, b.x_proj, b.y_proj, b.y_prev_lower_proj);
  stream(in.traj, b.x_traj, b.y_traj, b.y_prev_lower_traj);
  in.traj_to_proj = b.traj_to_proj;
  in.x_world = b.x_world;
  in.proj_to_world = b.proj_to_world;
  return in;
}

model::LossTargets training_targets(const data::Batch& b, const model::FModelInputs& in, const Tensor& offsets) {
  model::LossTargets tg;
  tg.proj_to_world = b.proj_to_world;
  tg.upper_proj = in.proj.gt_upper;
  tg.lower_proj = in.proj.gt_lower;
  tg.upper_traj = in.traj.gt_upper;
  tg.lower_traj = in.traj.gt_lower;
  tg.contact = b.contacts;
  tg.offsets = offsets;
  return tg;
}

TrainStep::TrainStep(model::FModel& net, const data::WindowDataset& windows, const TrainConfig& cfg, nn::Rng& noise,
                     std::string last_checkpoint)
    : net_(net),
      windows_(windows),
      cfg_(cfg),
      noise_(noise),
      last_checkpoint_(std::move(last_checkpoint)),
      adam_(net.named_parameters(), adam_options(cfg.optim)),
      sched_(cfg.lr_schedule()) {
  DIVA_CHECK(cfg.model.net.frames == data::kWindow, "model.frames = ", cfg.model.net.frames, " but the data layer makes windows of ",
             data::kWindow, " frames");
}

void TrainStep::diverged(int64_t step, const std::string& what) const {
  nn::Tape::current().clear();
  DIVA_FAIL("step ", step, ": ", what, "; training stopped. The last good checkpoint is kept",
            std::filesystem::exists(last_checkpoint_) ? ": " + last_checkpoint_ : std::string(" (none written yet)"));
}

StepResult TrainStep::run(data::Batch& batch, const Tensor& offsets, int64_t step) {
  model::FModelInputs in = training_inputs(batch, cfg_, noise_);
  const double p_roll = cfg_.cvae.rollout_prob(step);
  if (p_roll > 0) {
    std::vector<int64_t> chosen;
    for (int64_t i = 0; i < batch.size; ++i)
      if (noise_.uniform() < p_roll) chosen.push_back(i);
    if (!chosen.empty()) rollout_prev_lower(net_, windows_, batch, chosen, cfg_, noise_);
    net_.train();
  }
  const model::LossTargets tg = training_targets(batch, in, offsets);

  adam_.zero_grad();
  const model::FModelOut fo = net_.forward(in, &noise_);
  auto is = [](double x) {
    std::ostringstream s;
    s << " is " << x;
    return s.str();
  };
  // Outputs first: a non-finite probability would otherwise fail inside the BCE check.
  for (const auto& [term, t] : {std::pair{"contact_proj", fo.proj.contact}, {"contact_traj", fo.traj.contact},
                                {"contact_blend", fo.contact}, {"full", fo.full}, {"upper_proj", fo.proj.upper},
                                {"upper_traj", fo.traj.upper}, {"lower_proj", fo.proj.lower},
                                {"lower_traj", fo.traj.lower}}) {
    if (!t.defined()) continue;  // the baseline has no P-Model outputs or contacts
    const float* d = t.data<float>();
    for (int64_t i = 0; i < t.numel(); ++i)
      if (!std::isfinite(d[i])) diverged(step, std::string("the network output feeding loss term '") + term + "'" + is(d[i]));
  }
  const model::LossTerms L = model::fmodel_loss(fo, tg, cfg_.loss);
  StepResult r;
  for (const auto& [n, v] : L.terms) {
    const double x = v.item();
    if (!std::isfinite(x)) diverged(step, "loss term '" + n + "'" + is(x));
    r.terms.emplace_back(n, x);
  }
  nn::backward(L.total);
  const auto named = net_.named_parameters();
  r.grad_norm = cfg_.optim.clip_grad > 0 ? nn::clip_grad_norm(named, cfg_.optim.clip_grad) : nn::grad_norm(named);
  if (!std::isfinite(r.grad_norm)) {
    std::string bad = "?";
    for (const auto& [n, p] : named)
      if (p.grad().defined() && !std::isfinite(nn::grad_norm({{n, p}}))) {
        bad = n;
        break;
      }
    diverged(step, "gradient is not finite (first at parameter '" + bad + "')");
  }
  r.lr = sched_.at(step);
  adam_.set_lr(r.lr);
  adam_.step();
  r.total = L.total.item();
  return r;
}

}  // namespace diva::train
