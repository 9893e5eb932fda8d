#include "train/copy_task.h"

#include <cmath>

#include "nn/nn.h"
#include "nn/ops/loss.h"
#include "nn/transformer.h"

namespace diva::train {

using namespace diva::nn;

namespace {

struct CopyNet : Module {
  std::shared_ptr<Linear> embed;
  std::shared_ptr<PositionalEncoding> pos;
  std::shared_ptr<TransformerEncoder> encoder;
  std::shared_ptr<Conv1d> head;
  CopyNet(const CopyTaskOptions& o, Rng& rng) : Module("CopyNet") {
    embed = register_module("embed", std::make_shared<Linear>(LinearOptions{1, o.width, true}, rng));
    pos = register_module("pos", std::make_shared<PositionalEncoding>(o.width, o.frames));
    EncoderOptions eo;
    eo.layer = {o.width, o.heads, 2 * o.width, 0.0, 1e-5, false};
    eo.layers = o.layers;
    encoder = register_module("encoder", std::make_shared<TransformerEncoder>(eo, rng));
    head = register_module("head", std::make_shared<Conv1d>(Conv1dOptions{o.width, 1, 9, 4, true}, rng));
  }
  // x: (B, T, 1) -> (B, T)
  Tensor forward(const Tensor& x) const {
    Tensor h = encoder->forward(pos->forward(embed->forward(x)));  // (B, T, d)
    Tensor y = head->forward(ops::transpose(h, 1, 2));               // (B, 1, T)
    return ops::reshape(y, {x.size(0), x.size(1)});
  }
};

// A smooth random signal (sum of random sinusoids, unit variance) plus white noise, and
// the target: its moving average, delayed. x: (B, T, 1), y: (B, T).
void make_batch(const CopyTaskOptions& o, Rng& rng, Tensor& x, Tensor& y) {
  const int64_t B = o.batch, T = o.frames;
  x = Tensor::empty({B, T, 1});
  y = Tensor::zeros({B, T});
  float* px = x.data<float>();
  float* py = y.data<float>();
  std::vector<double> sig(static_cast<size_t>(T));
  for (int64_t b = 0; b < B; ++b) {
    double amp[3], freq[3], phase[3];
    for (int k = 0; k < 3; ++k) {
      amp[k] = rng.uniform(0.3, 1.0);
      freq[k] = rng.uniform(0.05, 0.4);
      phase[k] = rng.uniform(0, 2 * M_PI);
    }
    for (int64_t t = 0; t < T; ++t) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += amp[k] * std::sin(freq[k] * double(t) + phase[k]);
      sig[size_t(t)] = s + o.noise * rng.normal();
      px[b * T + t] = float(sig[size_t(t)]);
    }
    for (int64_t t = 0; t < T; ++t) {
      const int64_t c = t - o.delay;
      double acc = 0;
      int n = 0;
      for (int64_t k = c - o.smooth / 2; k <= c + o.smooth / 2; ++k)
        if (k >= 0 && k < T) {
          acc += sig[size_t(k)];
          ++n;
        }
      py[b * T + t] = float(n ? acc / n : 0.0);
    }
  }
}

}  // namespace

std::vector<double> train_copy_task(const CopyTaskOptions& o,
                                    const std::function<void(int64_t, double)>& on_step) {
  DIVA_CHECK(o.steps > 0 && o.batch > 0 && o.frames > o.delay + o.smooth, "copy task: invalid options");
  set_num_threads(o.threads);
  Rng init(o.seed), data(o.seed + 1);
  CopyNet net(o, init);
  AdamOptions ao;
  ao.lr = o.lr;
  Adam opt(net.named_parameters(), ao);
  LrSchedule sched;
  sched.kind = LrSchedule::Kind::Cosine;
  sched.base_lr = o.lr;
  sched.warmup_steps = 20;
  sched.total_steps = o.steps;
  sched.min_lr = o.lr * 0.05;
  std::vector<double> losses;
  for (int64_t step = 0; step < o.steps; ++step) {
    Tensor x, y;
    make_batch(o, data, x, y);
    opt.zero_grad();
    Tensor loss = ops::mse_loss(net.forward(x), y);
    backward(loss);
    clip_grad_norm(net.named_parameters(), 1.0);
    opt.set_lr(sched.at(step));
    opt.step();
    losses.push_back(loss.item());
    if (on_step) on_step(step, losses.back());
  }
  return losses;
}

}  // namespace diva::train
