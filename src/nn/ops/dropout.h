#pragma once
// Dropout: inverted (kept entries are scaled by 1 / (1 - p) during training, so eval is
// the identity). The noise comes from an Rng the caller passes, or is given outright.
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::nn::ops {

// x: any; out: x's shape. Each element is kept with probability 1 - p (one rng.uniform()
// draw per element, in flat order, kept when the draw is >= p) and scaled by 1 / (1 - p).
// p = 0 or !training: returns x itself and draws nothing. p = 1: all zeros.
Tensor dropout(const Tensor& x, double p, bool training, Rng& rng);

// The keep-scales dropout() multiplies by, for n elements in flat order: keep[i] =
// 1 / (1 - p) when draw i (rng.uniform()) is >= p, else 0 (all 0 when p = 1). Draws
// exactly the numbers dropout() draws, so fused kernels (ops::attention) that apply
// dropout themselves give the same masks as the composite for the same seed.
template <class T>
void dropout_keep(Rng& rng, double p, int64_t n, T* keep);

// x: any; mask: 0/1 entries, x's dtype, broadcastable to x's shape (a (B, 1, C) mask
// drops whole channels per sample). out: x's shape = x * mask / (1 - p), p in [0, 1).
// The mask always applies (p only sets the scale), so tests and parity checks can hold
// the noise fixed; the mask is a constant and receives no gradient.
Tensor dropout_mask(const Tensor& x, const Tensor& mask, double p);

}  // namespace diva::nn::ops
