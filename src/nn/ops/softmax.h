#pragma once
// Softmax and log-softmax over the last dim, numerically stable (the row max is
// subtracted before exponentiating).
#include "nn/tensor.h"

namespace diva::nn::ops {

// x: (..., N); out: (..., N), each row sums to 1.
Tensor softmax(const Tensor& x);

// x: (..., N); mask: additive, broadcastable to x's shape, e.g. (B, 1, 1, S) against
// attention scores (B, H, T, S), with 0 for keys that count and -inf for keys that do not.
// out: (..., N) = softmax(x + mask).
// A row whose every entry is -inf after masking (a fully masked query) gives all zeros,
// not NaN, and passes no gradient back: it attends to nothing. PyTorch 1.13 gives NaN
// there; zeros keep one padded sample from poisoning a whole batch.
// The mask receives a gradient too (it is just an added term), so a learned bias works.
Tensor masked_softmax(const Tensor& x, const Tensor& mask);

// x: (..., N); out: (..., N) = x - logsumexp(x) along the last dim. A row of all -inf
// gives NaN, as in PyTorch.
Tensor log_softmax(const Tensor& x);

}  // namespace diva::nn::ops
