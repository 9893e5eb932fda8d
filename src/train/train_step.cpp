#include "train/train_step.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <unordered_map>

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

namespace {

std::string is(double x) {
  std::ostringstream s;
  s << " is " << x;
  return s.str();
}

// Every BatchNorm1d of a module tree, in registration order.
void batch_norms(nn::Module& m, std::vector<nn::BatchNorm1d*>& out) {
  if (auto* bn = dynamic_cast<nn::BatchNorm1d*>(&m)) out.push_back(bn);
  for (const auto& [name, child] : m.named_children()) batch_norms(*child, out);
}

bool power_of_two(int64_t v) { return v > 0 && (v & (v - 1)) == 0; }

}  // namespace

ChunkShare ChunkShare::of(const TrainConfig& cfg, const dist::World& world) {
  ChunkShare s;
  const int64_t B = cfg.train.batch, C = cfg.train.chunk, N = world.size();
  DIVA_CHECK(C > 0, "train.chunk is 0: a run over ", N, " MPI ranks needs train.chunk > 0 (windows per gradient chunk)");
  DIVA_CHECK(B % C == 0 && power_of_two(B / C), "train.chunk = ", C, " must divide train.batch = ", B,
             " into a power of two of chunks");
  s.chunk = C;
  s.chunks = B / C;
  DIVA_CHECK(power_of_two(N) && s.chunks % N == 0, "a run over ", N, " MPI ranks: the ranks must be a power of two that divides the ",
             s.chunks, " chunks of a batch (train.batch ", B, " / train.chunk ", C, ")");
  s.count = s.chunks / N;
  s.first = world.rank() * s.count;
  return s;
}

void TrainStep::check_outputs(const model::FModelOut& fo, int64_t step) const {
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
}

void TrainStep::update(StepResult& r, int64_t step) {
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
}

model::LossTerms TrainStep::forward_loss(const data::WindowDataset& windows, data::Batch& batch, const Tensor& offsets,
                                         int64_t step, nn::Rng& noise) {
  model::FModelInputs in = training_inputs(batch, cfg_, noise);
  const double p_roll = cfg_.cvae.rollout_prob(step);
  if (p_roll > 0) {
    std::vector<int64_t> chosen;
    for (int64_t i = 0; i < batch.size; ++i)
      if (noise.uniform() < p_roll) chosen.push_back(i);
    if (!chosen.empty()) rollout_prev_lower(net_, windows, batch, chosen, cfg_, noise);
    net_.train();
  }
  const model::LossTargets tg = training_targets(batch, in, offsets);
  adam_.zero_grad();
  const model::FModelOut fo = net_.forward(in, &noise);
  check_outputs(fo, step);
  return model::fmodel_loss(fo, tg, cfg_.loss);
}

StepResult TrainStep::run(data::Batch& batch, const Tensor& offsets, int64_t step) {
  const model::LossTerms L = forward_loss(windows_, batch, offsets, step, noise_);
  StepResult r;
  for (const auto& [n, v] : L.terms) {
    const double x = v.item();
    if (!std::isfinite(x)) diverged(step, "loss term '" + n + "'" + is(x));
    r.terms.emplace_back(n, x);
  }
  nn::backward(L.total);
  update(r, step);
  r.total = L.total.item();
  return r;
}

// Per chunk: its inputs, noise and rollout, the forward (BatchNorm on the chunk's own
// statistics, kept for later), Eq. 1 on the chunk (the mean over its windows) and the
// backward; the gradient goes into a TreeSum. Then, across the ranks: the gradient sums
// (tree_allreduce) and one row per chunk of loss terms and BatchNorm statistics
// (allgather, combined in chunk order). The batch's gradient is the mean of the chunks'
// (the loss of Eq. 1 is a mean over windows, all chunks have the same size).
StepResult TrainStep::run_chunked(const ChunkFill& fill, int64_t step, const dist::World& world) {
  const ChunkShare share = ChunkShare::of(cfg_, world);
  const auto named = net_.named_parameters();
  int64_t P = 0;
  for (const auto& [n, p] : named) {
    DIVA_CHECK(p.dtype() == nn::DType::F32, "run_chunked: parameter '", n, "' is not float32");
    P += p.numel();
  }
  std::vector<nn::BatchNorm1d*> bns;
  batch_norms(net_, bns);
  struct Deferral {  // the BatchNorms defer their running statistics for this step only
    explicit Deferral(const std::vector<nn::BatchNorm1d*>& b) : bns(b) { set(true); }
    ~Deferral() { set(false); }
    void set(bool on) {
      for (nn::BatchNorm1d* bn : bns) {
        bn->defer = on;
        bn->deferred.clear();
      }
    }
    const std::vector<nn::BatchNorm1d*>& bns;
  } deferral(bns);
  // The parameters' places in the flat gradient, and its buckets (train.bucket_mb, from
  // the last parameter back: the order the backward pass finishes them in), which the
  // last chunk's backward hands to the Reducer one by one, in a fixed order.
  std::vector<int64_t> offset(named.size() + 1, 0);
  std::unordered_map<const nn::TensorImpl*, size_t> index_of;
  for (size_t i = 0; i < named.size(); ++i) {
    offset[i + 1] = offset[i] + named[i].second.numel();
    index_of[named[i].second.impl()] = i;
  }
  const bool overlap = world.distributed() && cfg_.train.bucket_mb > 0;
  std::vector<size_t> bucket_of(named.size());
  std::vector<std::pair<size_t, size_t>> buckets;  // parameter ranges [lo, hi)
  {
    const double cap = cfg_.train.bucket_mb * 1e6 / sizeof(float);
    size_t hi = named.size();
    for (size_t i = named.size(); i-- > 0;) {
      if (double(offset[hi] - offset[i]) >= cap || i == 0) {
        buckets.emplace_back(i, hi);
        hi = i;
      }
    }
    for (size_t b = 0; b < buckets.size(); ++b)
      for (size_t i = buckets[b].first; i < buckets[b].second; ++i) bucket_of[i] = b;
  }
  // Every rank draws the same base from the run's stream: chunk k's noise is the same on
  // whichever rank computes it, and the stream (saved in checkpoints) moves on by one.
  const uint64_t base = noise_.next_u64();
  if (!tree_ || tree_->size() != P) tree_.emplace(P);
  dist::TreeSum& grads = *tree_;
  grads.reset();
  std::vector<float>& flat = flat_;
  std::vector<float>& sum = sum_;
  flat.resize(size_t(P));
  sum.resize(size_t(P));
  dist::Reducer reducer(world, sum.data());
  std::vector<char> has_grad(named.size(), 0);
  auto copy_grad = [&](size_t i) {
    const Tensor& p = named[i].second;
    const Tensor g = p.grad();
    if (g.defined()) {
      has_grad[i] = 1;
      std::copy_n(g.data<float>(), p.numel(), flat.data() + offset[i]);
    } else {
      std::fill_n(flat.data() + offset[i], p.numel(), 0.f);
    }
  };
  std::vector<double> rows;  // per local chunk: its terms, then each BatchNorm's mean and var
  std::vector<std::string> names;
  data::Batch batch;
  Tensor offsets;
  for (int64_t c = 0; c < share.count; ++c) {
    const int64_t k = share.first + c;
    nn::Rng noise(base ^ (0x9E3779B97F4A7C15ull * uint64_t(k + 1)));
    const data::WindowDataset& windows = fill(k * share.chunk, share.chunk, batch, offsets);
    const model::LossTerms L = forward_loss(windows, batch, offsets, step, noise);
    names.clear();
    for (const auto& [n, v] : L.terms) {
      const double x = v.item();
      if (!std::isfinite(x)) diverged(step, "loss term '" + n + "' of chunk " + std::to_string(k) + is(x));
      names.push_back(n);
      rows.push_back(x);
    }
    rows.push_back(L.total.item());
    if (c + 1 < share.count || !overlap) {
      nn::backward(L.total);
      for (size_t i = 0; i < named.size(); ++i) copy_grad(i);
      grads.push(flat.data());
      continue;
    }
    // The last chunk: each bucket, once its gradients are final, is summed over this
    // rank's chunks and handed over while the backward pass goes on.
    std::vector<int64_t> missing(buckets.size());
    for (size_t b = 0; b < buckets.size(); ++b) missing[b] = int64_t(buckets[b].second - buckets[b].first);
    std::vector<char> done(named.size(), 0);
    size_t next = 0;
    auto ready = [&](size_t i) {
      done[i] = 1;
      copy_grad(i);
      if (--missing[bucket_of[i]] > 0) return;
      for (; next < buckets.size() && missing[next] == 0; ++next) {
        const int64_t lo = offset[buckets[next].first], hi = offset[buckets[next].second];
        grads.finish_range(flat.data(), lo, hi, sum.data());
        reducer.add(lo, hi);
      }
    };
    nn::backward(L.total, [&](const nn::TensorImpl* t) {
      const auto it = index_of.find(t);
      if (it != index_of.end() && !done[it->second]) ready(it->second);
    });
    for (size_t i = named.size(); i-- > 0;)
      if (!done[i]) ready(i);  // not on the tape: no gradient from this chunk
    grads.reset();
  }
  // One row per chunk: its loss terms and total, then each BatchNorm's statistics.
  const size_t nterms = names.size() + 1;
  std::vector<size_t> width;
  size_t bn_total = 0;
  for (nn::BatchNorm1d* bn : bns) {
    const size_t w = size_t(2 * bn->options.channels + 1);
    DIVA_CHECK(bn->deferred.empty() || bn->deferred.size() == w * size_t(share.count), "run_chunked: a BatchNorm ran ",
               double(bn->deferred.size()) / double(w), " times in ", share.count, " chunks");
    width.push_back(bn->deferred.empty() ? 0 : w);
    bn_total += width.back();
  }
  std::vector<double> local;
  for (int64_t c = 0; c < share.count; ++c) {
    local.insert(local.end(), rows.begin() + long(size_t(c) * nterms), rows.begin() + long(size_t(c + 1) * nterms));
    for (size_t b = 0; b < bns.size(); ++b)
      local.insert(local.end(), bns[b]->deferred.begin() + long(size_t(c) * width[b]),
                   bns[b]->deferred.begin() + long(size_t(c + 1) * width[b]));
  }
  deferral.set(false);
  const auto t0 = std::chrono::steady_clock::now();
  if (!overlap) {
    const std::vector<float>& local_sum = grads.take();
    std::copy(local_sum.begin(), local_sum.end(), sum.begin());
    world.tree_allreduce(sum.data(), P);
  }
  reducer.finish();
  const std::vector<double> all = world.allgather(local.data(), int64_t(local.size()));
  const double exposed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const size_t row = nterms + bn_total;
  const double K = double(share.chunks);

  StepResult r;
  for (size_t t = 0; t < nterms; ++t) {
    double v = 0;
    for (int64_t k = 0; k < share.chunks; ++k) v += all[size_t(k) * row + t];
    if (t + 1 < nterms)
      r.terms.emplace_back(names[t], v / K);
    else
      r.total = v / K;
  }
  // BatchNorm: one running-statistics update from every chunk's statistics.
  size_t col = nterms;
  for (size_t b = 0; b < bns.size(); ++b) {
    if (width[b] == 0) continue;
    bns[b]->update_running_from_chunks(all.data() + col, share.chunks, row);
    col += width[b];
  }
  // The mean gradient of the chunks, where any chunk had one (a structural property).
  const float scale = float(1.0 / K);  // K a power of two: exact
  int64_t o = 0;
  for (size_t i = 0; i < named.size(); ++i) {
    const Tensor& p = named[i].second;
    if (has_grad[i]) {
      Tensor g = Tensor::empty(p.shape());
      float* d = g.data<float>();
      for (int64_t j = 0; j < p.numel(); ++j) d[j] = sum[size_t(o + j)] * scale;
      Tensor pp = p;
      pp.set_grad(g);
    }
    o += p.numel();
  }
  update(r, step);
  r.comm_seconds = world.take_comm_seconds();
  r.exposed_seconds = world.distributed() ? exposed : 0;
  return r;
}

}  // namespace diva::train
