#pragma once
// Basic layers as Modules, each with an options struct and PyTorch's parameter names and
// default initialisation, so PyTorch state dicts map onto ours name for name.
#include <vector>

#include "nn/module.h"

namespace diva::nn {

struct LinearOptions {
  int64_t in = 0, out = 0;
  bool bias = true;
};
// x: (..., in) -> (..., out). weight (out, in), bias (out).
class Linear : public Module {
 public:
  Linear(const LinearOptions& o, Rng& rng);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  LinearOptions options;
};

struct LayerNormOptions {
  int64_t dim = 0;
  double eps = 1e-5;
};
// Normalises over the last dim. weight = 1, bias = 0 at start.
class LayerNorm : public Module {
 public:
  explicit LayerNorm(const LayerNormOptions& o);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  LayerNormOptions options;
};

struct BatchNorm1dOptions {
  int64_t channels = 0;
  double eps = 1e-5;
  double momentum = 0.1;
};
// x: (B, C) or (B, C, T). Training: batch statistics, running stats updated in place;
// eval: running statistics. Buffers running_mean, running_var, num_batches_tracked.
class BatchNorm1d : public Module {
 public:
  explicit BatchNorm1d(const BatchNorm1dOptions& o);
  Tensor forward(const Tensor& x);
  // A step over several chunks of a batch (train.chunk): with `defer` set, each training
  // forward normalises by its own chunk's statistics (ghost batch norm) and, instead of
  // updating the running ones, appends to `deferred` the count of values per channel, then
  // the chunk's mean and unbiased variance (C values each, as the update would use them);
  // the step gathers every chunk's and updates the running statistics once, as one
  // forward over the whole batch would.
  bool defer = false;
  std::vector<double> deferred;
  // The one running-statistics update of a batch from its K equal chunks' deferred rows
  // (row k at rows + k stride: n, C means, C variances): running = (1 - momentum) running
  // + momentum x the batch's mean and unbiased variance, and one more tracked batch.
  void update_running_from_chunks(const double* rows, int64_t K, size_t stride);
  Tensor weight, bias, running_mean, running_var, num_batches_tracked;
  BatchNorm1dOptions options;
};

// Inverted dropout with probability p; identity in eval mode or when p = 0. The noise
// comes from the Rng passed in (required when it is active).
class Dropout : public Module {
 public:
  explicit Dropout(double p) : Module("Dropout"), p(p) {}
  Tensor forward(const Tensor& x, Rng* rng) const;
  double p;
};

struct Conv1dOptions {
  int64_t in = 0, out = 0, kernel = 1, padding = 0;
  bool bias = true;
};
// x: (B, in, T) -> (B, out, T + 2 padding - kernel + 1). weight (out, in, kernel).
class Conv1d : public Module {
 public:
  Conv1d(const Conv1dOptions& o, Rng& rng);
  Tensor forward(const Tensor& x) const;
  Tensor weight, bias;
  Conv1dOptions options;
};

// Adds the fixed sinusoidal table to x: (B, T, d), T <= max_len. No parameters; the
// table is a constant (not a buffer), so checkpoints do not carry it.
class PositionalEncoding : public Module {
 public:
  PositionalEncoding(int64_t d, int64_t max_len);
  Tensor forward(const Tensor& x) const;
  int64_t d, max_len;

 private:
  Tensor table_f32_, table_f64_;  // (max_len, d)
};

}  // namespace diva::nn
