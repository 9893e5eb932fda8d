#pragma once
// 1-D convolution over time (PyTorch Conv1d semantics: cross-correlation, stride 1,
// zero padding on both ends, no dilation or groups).
#include <cstdint>

#include "nn/tensor.h"

namespace diva::nn::ops {

// x: (B, Cin, T); weight: (Cout, Cin, K); bias: (Cout) or undefined; padding >= 0.
// out: (B, Cout, To) with To = T + 2 * padding - K + 1 (must be >= 1), and
//   out[b, o, t] = bias[o] + sum_{c, k} weight[o, c, k] * x[b, c, t + k - padding],
// x read as zero outside [0, T). im2col + one GEMM per batch chunk, backward via col2im.
Tensor conv1d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
              int64_t padding = 0);

// Same contract, plain direct loops forward and backward: the reference the fast path is
// tested against.
Tensor conv1d_reference(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                        int64_t padding = 0);

}  // namespace diva::nn::ops
