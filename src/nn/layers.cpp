#include "nn/layers.h"

#include "nn/ops/conv.h"
#include "nn/ops/dropout.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/norm.h"
#include "nn/ops/positional.h"
#include "nn/ops/shape.h"

namespace diva::nn {

Linear::Linear(const LinearOptions& o, Rng& rng) : Module("Linear"), options(o) {
  DIVA_CHECK(o.in > 0 && o.out > 0, "Linear: in and out must be positive, got ", o.in, " -> ", o.out);
  weight = register_parameter("weight", init_uniform_fan_in({o.out, o.in}, o.in, rng));
  if (o.bias) bias = register_parameter("bias", init_uniform_fan_in({o.out}, o.in, rng));
}

Tensor Linear::forward(const Tensor& x) const { return ops::linear(x, weight, bias); }

LayerNorm::LayerNorm(const LayerNormOptions& o) : Module("LayerNorm"), options(o) {
  DIVA_CHECK(o.dim > 0, "LayerNorm: dim must be positive");
  weight = register_parameter("weight", Tensor::ones({o.dim}));
  bias = register_parameter("bias", Tensor::zeros({o.dim}));
}

Tensor LayerNorm::forward(const Tensor& x) const { return ops::layer_norm(x, weight, bias, options.eps); }

BatchNorm1d::BatchNorm1d(const BatchNorm1dOptions& o) : Module("BatchNorm1d"), options(o) {
  DIVA_CHECK(o.channels > 0, "BatchNorm1d: channels must be positive");
  weight = register_parameter("weight", Tensor::ones({o.channels}));
  bias = register_parameter("bias", Tensor::zeros({o.channels}));
  running_mean = register_buffer("running_mean", Tensor::zeros({o.channels}));
  running_var = register_buffer("running_var", Tensor::ones({o.channels}));
  num_batches_tracked = register_buffer("num_batches_tracked", Tensor::zeros({}));
}

Tensor BatchNorm1d::forward(const Tensor& x) {
  if (is_training() && defer) {
    // momentum 1: the op leaves exactly this batch's mean and unbiased variance in them.
    Tensor mean = Tensor::zeros({options.channels}, running_mean.dtype());
    Tensor var = Tensor::ones({options.channels}, running_var.dtype());
    Tensor y = ops::batch_norm(x, weight, bias, mean, var, true, 1.0, options.eps);
    deferred.push_back(double(x.numel() / options.channels));  // values per channel
    for (int64_t c = 0; c < options.channels; ++c) deferred.push_back(mean.get(c));
    for (int64_t c = 0; c < options.channels; ++c) deferred.push_back(var.get(c));
    return y;
  }
  if (is_training()) num_batches_tracked.set(0, num_batches_tracked.get(0) + 1);
  return ops::batch_norm(x, weight, bias, running_mean, running_var, is_training(), options.momentum,
                         options.eps);
}

void BatchNorm1d::update_running_from_chunks(const double* rows, int64_t K, size_t stride) {
  DIVA_CHECK(K >= 1, "BatchNorm1d::update_running_from_chunks: no chunk");
  const int64_t C = options.channels;
  const double m = options.momentum, n = rows[0], Kd = double(K);
  for (int64_t c = 0; c < C; ++c) {
    auto mean_of = [&](int64_t k) { return rows[size_t(k) * stride + 1 + size_t(c)]; };
    auto var_of = [&](int64_t k) { return rows[size_t(k) * stride + 1 + size_t(C + c)]; };
    double mu = 0;
    for (int64_t k = 0; k < K; ++k) mu += mean_of(k);
    mu /= Kd;
    double v = 0;  // the batch's biased variance: the chunks' (biased) plus their means' spread
    for (int64_t k = 0; k < K; ++k) {
      const double d = mean_of(k) - mu;
      v += var_of(k) * (n - 1) / n + d * d;
    }
    v /= Kd;
    running_mean.set(c, (1 - m) * running_mean.get(c) + m * mu);
    running_var.set(c, (1 - m) * running_var.get(c) + m * v * (Kd * n) / (Kd * n - 1));
  }
  num_batches_tracked.set(0, num_batches_tracked.get(0) + 1);
}

Tensor Dropout::forward(const Tensor& x, Rng* rng) const {
  if (!is_training() || p == 0.0) return x;
  DIVA_CHECK(rng != nullptr, "Dropout(p=", p, ") in training mode needs an Rng");
  return ops::dropout(x, p, true, *rng);
}

Conv1d::Conv1d(const Conv1dOptions& o, Rng& rng) : Module("Conv1d"), options(o) {
  DIVA_CHECK(o.in > 0 && o.out > 0 && o.kernel > 0 && o.padding >= 0, "Conv1d: invalid options in=", o.in,
             " out=", o.out, " kernel=", o.kernel, " padding=", o.padding);
  weight = register_parameter("weight", init_uniform_fan_in({o.out, o.in, o.kernel}, o.in * o.kernel, rng));
  if (o.bias) bias = register_parameter("bias", init_uniform_fan_in({o.out}, o.in * o.kernel, rng));
}

Tensor Conv1d::forward(const Tensor& x) const { return ops::conv1d(x, weight, bias, options.padding); }

PositionalEncoding::PositionalEncoding(int64_t d_, int64_t max_len_)
    : Module("PositionalEncoding"), d(d_), max_len(max_len_) {
  table_f32_ = ops::sinusoidal_encoding(max_len, d, DType::F32);
  table_f64_ = ops::sinusoidal_encoding(max_len, d, DType::F64);
}

Tensor PositionalEncoding::forward(const Tensor& x) const {
  DIVA_CHECK(x.dim() == 3 && x.size(2) == d && x.size(1) <= max_len, "PositionalEncoding(d=", d,
             ", max_len=", max_len, "): input ", x.shape(), " is not (B, T <= max_len, d)");
  const Tensor& table = x.dtype() == DType::F32 ? table_f32_ : table_f64_;
  return ops::add(x, x.size(1) == max_len ? table : ops::slice(table, 0, 0, x.size(1)));
}

}  // namespace diva::nn
