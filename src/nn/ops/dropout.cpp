// Dropout. The random draws run in one sequential pass in flat order: the same seed gives
// the same mask for any thread count.
#include "nn/ops/dropout.h"

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

// x: any shape (n elements); out: same. The saved keep-scale tensor holds 0 or 1 / (1 - p),
// so backward is one multiply: gx = g * keep.
Tensor dropout(const Tensor& x, double p, bool training, Rng& rng) {
  DIVA_CHECK(p >= 0.0 && p <= 1.0, "dropout: p = ", p, " outside [0, 1] for input ", x.shape());
  if (!training || p == 0.0) return x;
  const int64_t n = x.numel();
  Tensor out = Tensor::empty(x.shape(), x.dtype());
  Tensor keep = Tensor::empty(x.shape(), x.dtype());
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    const T scale = p < 1.0 ? T(1.0 / (1.0 - p)) : T(0);
    T* pk = keep.data<T>();
    for (int64_t i = 0; i < n; ++i) pk[i] = rng.uniform() >= p ? scale : T(0);
    const T* px = x.data<T>();
    T* py = out.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) py[i] = px[i] * pk[i];
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x})) {
    tape.record("dropout", {&x}, out, [keep](BackwardCtx& c) { c.add(0, mul(c.grad_out(), keep)); });
  }
  return out;
}

Tensor dropout_mask(const Tensor& x, const Tensor& mask, double p) {
  DIVA_CHECK(p >= 0.0 && p < 1.0, "dropout_mask: p = ", p, " outside [0, 1) for input ", x.shape());
  DIVA_CHECK(mask.defined(), "dropout_mask: undefined mask for input ", x.shape());
  check_same_dtype("dropout_mask", x, mask);
  DIVA_CHECK(broadcast_shapes(mask.shape(), x.shape(), "dropout_mask") == x.shape(),
             "dropout_mask: mask ", mask.shape(), " does not broadcast to the input ", x.shape());
  // A mask of other values would silently rescale; catch it here rather than in a loss.
  bool binary = true;
  dispatch(mask.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pm = mask.data<T>();
    for (int64_t i = 0; i < mask.numel(); ++i) binary = binary && (pm[i] == T(0) || pm[i] == T(1));
  });
  DIVA_CHECK(binary, "dropout_mask: mask ", mask.shape(), " has entries other than 0 and 1");
  // Composed from recorded ops: the mask is a constant, so only x gets a gradient.
  return mul_scalar(mul(x, mask), 1.0 / (1.0 - p));
}

}  // namespace diva::nn::ops
