// Dropout. The random draws run in one sequential pass in flat order: the same seed gives
// the same mask for any thread count.
#include "nn/ops/dropout.h"

#include <array>
#include <cmath>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {
inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
}  // namespace

// The mask is drawn in one sequential pass (the stream has no cheap jump to an arbitrary
// offset), so it is the one serial part of dropout; the generator runs inline on a local
// copy of the state rather than one out-of-line Rng::uniform() call per element.
// Rng::uniform() is (u >> 11) * 2^-53, exact in double, so "uniform() >= p" is the integer
// test (u >> 11) >= ceil(p * 2^53): the same decision, bit for bit.
template <class T>
void dropout_keep(Rng& rng, double p, int64_t n, T* keep) {
  DIVA_CHECK(p >= 0.0 && p <= 1.0, "dropout_keep: p = ", p, " outside [0, 1]");
  const T scale = p < 1.0 ? T(1.0 / (1.0 - p)) : T(0);
  const uint64_t threshold = uint64_t(std::ceil(p * 0x1.0p53));
  std::array<uint64_t, 4> s = rng.state();
  uint64_t s0 = s[0], s1 = s[1], s2 = s[2], s3 = s[3];
  for (int64_t i = 0; i < n; ++i) {
    // xoshiro256**, as Rng::next_u64.
    const uint64_t u = rotl(s1 * 5, 7) * 9;
    const uint64_t t = s1 << 17;
    s2 ^= s0;
    s3 ^= s1;
    s1 ^= s2;
    s0 ^= s3;
    s2 ^= t;
    s3 = rotl(s3, 45);
    keep[i] = (u >> 11) >= threshold ? scale : T(0);
  }
  rng.set_state({s0, s1, s2, s3});
}
template void dropout_keep<float>(Rng&, double, int64_t, float*);
template void dropout_keep<double>(Rng&, double, int64_t, double*);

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
    T* pk = keep.data<T>();
    dropout_keep<T>(rng, p, n, pk);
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
