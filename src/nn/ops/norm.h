#pragma once
// Normalisation layers with PyTorch semantics: layer norm over the last dim and
// BatchNorm1d over the batch (and time) dims.
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::nn::ops {

// x: (..., C); weight, bias: (C) or undefined (no affine part). out: (..., C).
// y = (x - mean) / sqrt(var + eps) * weight + bias, with the biased variance of each row.
Tensor layer_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, double eps = 1e-5);

// layer_norm(x + dropout(y, p, training, *rng), weight, bias, eps) as one op, bit for bit
// (the post-norm encoder's residual): the same draws of rng, output and gradients, without
// the dropped branch and the sum as separate passes. x, y: the same (..., C). Not training,
// or p = 0: layer_norm(x + y), drawing nothing (rng may then be null).
Tensor add_dropout_layer_norm(const Tensor& x, const Tensor& y, const Tensor& weight, const Tensor& bias, double eps,
                              double p, bool training, Rng* rng);

// x: (B, C) or (B, C, T); weight, bias: (C) or undefined; running_mean, running_var: (C)
// buffers or undefined. out: x's shape.
// training: normalises with the statistics of this batch over (B) or (B, T), biased
//   variance, and, when the buffers are given, updates them in place (not recorded):
//   running = (1 - momentum) * running + momentum * batch_stat, where the variance that
//   goes into running_var is the unbiased one (n / (n - 1)), as PyTorch does. Needs more
//   than one value per channel.
// eval: normalises with running_mean and running_var, which must be given.
Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor running_mean,
                  Tensor running_var, bool training, double momentum = 0.1, double eps = 1e-5);

}  // namespace diva::nn::ops
