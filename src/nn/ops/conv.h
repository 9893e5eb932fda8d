#pragma once
// 1-D convolution over time (PyTorch Conv1d semantics: cross-correlation, stride 1,
// zero padding on both ends, no dilation or groups).
#include <cstdint>

#include "nn/tensor.h"

namespace diva::nn::ops {

// x: (B, Cin, T); weight: (Cout, Cin, K); bias: (Cout) or undefined; padding >= 0.
// out: (B, Cout, To) with To = T + 2 * padding - K + 1 (must be >= 1), and
//   out[b, o, t] = bias[o] + sum_{c, k} weight[o, c, k] * x[b, c, t + k - padding],
// x read as zero outside [0, T). im2col + one GEMM per batch chunk, backward via col2im;
// unrecorded float chunks of at most kSmallGemmRows rows go through conv1d_packed_frames.
Tensor conv1d(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
              int64_t padding = 0);

// Output frames [t0, t1) of conv1d for one batch entry at inference, through the weight's
// tap-major packed form (ops::packed_weight): xp is the entry's input frame-major and
// padded, (T + 2 padding) x Cin row-major with zero frames at both ends, and is read in
// place as its own im2col matrix; the taps that fall on the padding are skipped. out:
// (t1 - t0) x Cout row-major, without the bias. Returns false, writing nothing, where the
// packed kernels are off or t1 - t0 exceeds kSmallGemmRows. Not recorded.
bool conv1d_packed_frames(const Tensor& weight, const float* xp, int64_t T, int64_t padding, int64_t t0,
                          int64_t t1, float* out);

// Same contract, plain direct loops forward and backward: the reference the fast path is
// tested against.
Tensor conv1d_reference(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor(),
                        int64_t padding = 0);

}  // namespace diva::nn::ops
