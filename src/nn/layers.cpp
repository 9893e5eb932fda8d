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
  if (is_training()) num_batches_tracked.set(0, num_batches_tracked.get(0) + 1);
  return ops::batch_norm(x, weight, bias, running_mean, running_var, is_training(), options.momentum,
                         options.eps);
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
