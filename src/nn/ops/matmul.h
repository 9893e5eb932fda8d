#pragma once
// Matrix products: batched matmul with optional transposes, and Linear (x W^T + b).
#include <memory>

#include "nn/gemm.h"
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::nn::ops {

// a: (..., M, K) — or (..., K, M) with trans_a; b: (..., K, N) — or (..., N, K) with
// trans_b — where b's batch dims equal a's, or b is 2-D and shared by the whole batch.
// out: (..., M, N).
Tensor matmul(const Tensor& a, const Tensor& b, bool trans_a = false, bool trans_b = false);

// x: (..., in); weight: (out, in) as PyTorch; bias: (out) or undefined. out: (..., out).
Tensor linear(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor());

// relu(linear(x, weight, bias)) as one op: the ReLU is applied in place on the product and
// its backward gates the gradient by the output, so no pre-activation is stored.
Tensor linear_relu(const Tensor& x, const Tensor& weight, const Tensor& bias = Tensor());

// W's packed form for per-frame inference (nn::PackedWeight, made once and cached with W's
// storage until W is written): W float, (N, ...) contiguous, its trailing dims flattened
// into K. taps > 1: a Conv1d weight (O, C, taps) packed tap-major (see PackedWeight).
// Null where the packed kernels are off (not compiled in, or turned off). For products that
// are not recorded: a weight being trained is written every step and would be repacked.
std::shared_ptr<const PackedWeight> packed_weight(const Tensor& weight, int64_t taps = 1);

// gemm_packed through w, learning the order of a frame's products as it goes: the packed
// product run last on this thread records w as its follower, and w's follower from last
// time has its first panel fetched under w's last (gemm_packed's `then`). The results are
// gemm_packed's; only the memory traffic is scheduled.
void run_packed(const std::shared_ptr<const PackedWeight>& w, int64_t rows, const float* A, int64_t lda,
                const float* bias, float* C, int64_t ldc, const int64_t* k0 = nullptr, const int64_t* k1 = nullptr);

// The per-frame inference product C (rows, N) = A (rows, K) W^T + bias through W's packed
// form, when rows <= kSmallGemmRows and the packed kernels are on; otherwise returns false
// and does nothing. bias: N values or null.
bool packed_product(const Tensor& weight, int64_t rows, const float* A, const float* bias, float* C);

// dropout(relu(linear(x, weight, bias)), p, training, rng) as one op, bit for bit: the same
// draws of rng, the same output and gradients. Backward gates the gradient by the output
// ([out > 0] * 1 / (1 - p)), so neither the pre-activation nor the mask is kept. Not
// training, or p = 0: linear_relu, drawing nothing.
Tensor linear_relu_dropout(const Tensor& x, const Tensor& weight, const Tensor& bias, double p, bool training,
                           Rng& rng);

}  // namespace diva::nn::ops
