#pragma once
// Sinusoidal positional encoding ("Attention Is All You Need", as in the PyTorch
// transformer tutorial).
#include <cstdint>

#include "nn/tensor.h"

namespace diva::nn::ops {

// out: (T, d), a constant (no gradient, never recorded):
//   pe[t, 2i]     = sin(t / 10000^(2i / d))
//   pe[t, 2i + 1] = cos(t / 10000^(2i / d))
// For odd d the last column is a sine with no cosine partner (the tutorial's code needs
// an even d). It is added to the token features, not concatenated: for x (B, T, d),
// ops::add(x, pe) broadcasts pe over the batch (PositionalEncoding in nn/layers.h slices
// the first T rows of a table built once for the maximum length).
Tensor sinusoidal_encoding(int64_t T, int64_t d, DType dtype = DType::F32);

}  // namespace diva::nn::ops
