#pragma once
// Training losses, each reduced to a single value (shape ()).
#include "nn/tensor.h"

namespace diva::nn::ops {

// pred, target: the same shape (...), n elements; weight: undefined, or a per-element
// weight or 0/1 mask broadcastable to that shape. Every loss is the mean over all n
// elements of weight * loss_i, dividing by n (not by the sum of the weights, which is
// PyTorch's rule for weighted BCE); to average over a mask's kept entries only, scale the
// result by n / sum(mask). pred, target and weight all receive gradients when tracked.

// loss_i = |pred - target|; gradient sign(pred - target), 0 at 0 (PyTorch).
Tensor l1_loss(const Tensor& pred, const Tensor& target, const Tensor& weight = Tensor());

// loss_i = (pred - target)^2.
Tensor mse_loss(const Tensor& pred, const Tensor& target, const Tensor& weight = Tensor());

// prob in [0, 1] (checked), target usually in [0, 1]:
// loss_i = -(target * max(log p, -100) + (1 - target) * max(log(1 - p), -100)),
// PyTorch's clamp, so p = 0 or 1 gives a finite loss. The gradient with respect to p is
// PyTorch's (p - target) / max(p (1 - p), 1e-12): the exact derivative wherever the
// clamp is inactive, and finite at p = 0 or 1.
Tensor bce_loss(const Tensor& prob, const Tensor& target, const Tensor& weight = Tensor());

// How kl_normal divides the sum of its per-element terms.
enum class KLReduction {
  BatchMean,    // by mu.size(0): the mean over the batch of each sample's summed KL
  ElementMean,  // by mu.numel(): the mean over every latent element
};

// mu, logvar: (B, ...) the same shape, a diagonal Gaussian N(mu, exp(logvar)).
// KL(N(mu, exp(logvar)) || N(0, I)) = -0.5 * sum(1 + logvar - mu^2 - exp(logvar)),
// divided as `reduction` says. BatchMean (the default) is the VAE convention and keeps
// the KL weight independent of the latent width.
Tensor kl_normal(const Tensor& mu, const Tensor& logvar,
                 KLReduction reduction = KLReduction::BatchMean);

}  // namespace diva::nn::ops
