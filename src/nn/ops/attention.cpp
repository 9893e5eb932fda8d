// Scaled dot-product attention: the fused kernel with its hand-written backward, and the
// composite of primitives it is tested against.
//
// Letters: B batch, T frames, H heads, D head width, E = H * D; qkv rows are [q | k | v].
//
// Why fused: the composite permutes qkv into (3, B, H, T, D), runs B*H tiny batched
// GEMMs (T x T x D = 29 x 29 x 32 in the paper config) through the BLAS, and walks the
// (B, H, T, T) weights through softmax and dropout as separate full-size passes, each in
// and out of memory. Here one (b, h) at a time keeps its scores, weights and head slices
// in a few KB of cache, and reads q, k, v straight out of the packed rows. The per-head
// kernels are the active kernel table's (nn/kernels/generic.inl, Attention); this file
// checks the arguments, draws the dropout masks and runs the (b, h) pairs on the threads.
#include "nn/ops/attention.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "nn/kernels/kernels.h"
#include "nn/ops/dropout.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/shape.h"
#include "nn/ops/softmax.h"
#include "nn/tape.h"

namespace diva::nn::ops {

namespace {

struct Dims {
  int64_t B = 0, T = 0, H = 0, D = 0, E = 0;
};

Dims attention_dims(const char* op, const Tensor& qkv, int64_t heads, const Tensor& key_mask) {
  DIVA_CHECK(qkv.dim() == 3 && qkv.size(2) % 3 == 0, op, ": qkv ", qkv.shape(), " is not (B, T, 3E)");
  Dims d;
  d.B = qkv.size(0);
  d.T = qkv.size(1);
  d.E = qkv.size(2) / 3;
  DIVA_CHECK(heads > 0 && d.E % heads == 0, op, ": width E = ", d.E, " of qkv ", qkv.shape(),
             " is not a positive multiple of heads = ", heads);
  d.H = heads;
  d.D = d.E / heads;
  if (key_mask.defined())
    DIVA_CHECK(key_mask.dim() == 2 && key_mask.size(0) == d.B && key_mask.size(1) == d.T, op, ": key_mask ",
               key_mask.shape(), " is not (B, T) = (", d.B, ", ", d.T, ")");
  return d;
}

// The kernels of one dtype: float from the active table, double from the scalar reference.
template <class T>
struct HeadKernels;
template <>
struct HeadKernels<float> {
  void (*forward)(const kernels::AttentionHead<float>&);
  void (*backward)(const kernels::AttentionHead<float>&);
  int64_t (*scratch)(int64_t, int64_t);
  HeadKernels() {
    const kernels::Kernels& k = kernels::active();
    forward = k.attention_forward, backward = k.attention_backward, scratch = k.attention_scratch;
  }
};
template <>
struct HeadKernels<double> {
  void (*forward)(const kernels::AttentionHead<double>&) = kernels::attention_forward_f64;
  void (*backward)(const kernels::AttentionHead<double>&) = kernels::attention_backward_f64;
  int64_t (*scratch)(int64_t, int64_t) = kernels::attention_scratch_f64;
};

// Runs the head kernel `fn` over every (b, h), (b, h) pairs split across the threads; each
// thread has its own scratch, zeroed once (the kernels keep its padding zero).
//   qkv (B, T, 3E); pad (B, T) or null (1 = padding key); keep (B, H, T, T) keep-scales or
//   null; forward: out (B, T, E), probs (B, H, T, T) softmax weights before dropout, or null
//   when no backward will need them; backward: probs as saved, dout (B, T, E) -> dqkv
//   (B, T, 3E), every element written.
template <class T, class Fn>
void for_each_head(const Dims& d, int64_t scratch_size, Fn fn, const T* qkv, const uint8_t* pad, const T* keep,
                   const T* probs_in, T* probs, T* out, const T* dout, T* dqkv) {
  const int64_t BH = d.B * d.H, Tn = d.T;
#pragma omp parallel if (BH > 1 && BH * Tn * Tn * d.D > (1 << 15))
  {
    std::vector<T> scratch(size_t(scratch_size + 64 / sizeof(T)), T(0));
    T* sp = scratch.data();
    while (reinterpret_cast<uintptr_t>(sp) % 64) ++sp;  // 64-byte aligned, as the kernels ask
#pragma omp for schedule(static)
    for (int64_t bh = 0; bh < BH; ++bh) {
      const int64_t b = bh / d.H;
      kernels::AttentionHead<T> a;
      a.T = Tn, a.D = d.D, a.E = d.E, a.h = bh % d.H;
      a.scale = T(1.0 / std::sqrt(double(d.D)));  // PyTorch scales q, not the scores
      a.qkv = qkv + b * Tn * 3 * d.E;
      a.pad = pad ? pad + b * Tn : nullptr;
      a.keep = keep ? keep + bh * Tn * Tn : nullptr;
      a.probs_in = probs_in ? probs_in + bh * Tn * Tn : nullptr;
      a.probs = probs ? probs + bh * Tn * Tn : nullptr;
      a.out = out ? out + b * Tn * d.E : nullptr;
      a.dout = dout ? dout + b * Tn * d.E : nullptr;
      a.dqkv = dqkv ? dqkv + b * Tn * 3 * d.E : nullptr;
      a.scratch = sp;
      fn(a);
    }
  }
}

template <class T>
void attention_forward(const Dims& d, const T* qkv, const uint8_t* pad, const T* keep, T* out, T* probs) {
  const HeadKernels<T> k;
  for_each_head<T>(d, k.scratch(d.T, d.D), k.forward, qkv, pad, keep, nullptr, probs, out, nullptr, nullptr);
}

template <class T>
void attention_backward(const Dims& d, const T* qkv, const T* probs, const T* keep, const T* dout, T* dqkv) {
  const HeadKernels<T> k;
  for_each_head<T>(d, k.scratch(d.T, d.D), k.backward, qkv, nullptr, keep, probs, nullptr, nullptr, dout, dqkv);
}

}  // namespace

Tensor attention(const Tensor& qkv, int64_t heads, const Tensor& key_mask, double p, Rng* rng) {
  const Dims d = attention_dims("attention", qkv, heads, key_mask);
  DIVA_CHECK(p >= 0.0 && p <= 1.0, "attention: dropout p = ", p, " outside [0, 1]");
  DIVA_CHECK(p == 0.0 || rng != nullptr, "attention: dropout p = ", p, " needs an Rng");
  std::vector<uint8_t> pad;
  if (key_mask.defined()) {
    const std::vector<double> m = key_mask.to_vector();
    pad.resize(m.size());
    for (size_t i = 0; i < m.size(); ++i) pad[i] = m[i] != 0.0;
  }
  Tape& tape = Tape::current();
  const bool record = tape.wants({&qkv});
  const Shape ws{d.B, d.H, d.T, d.T};
  Tensor out = Tensor::empty({d.B, d.T, d.E}, qkv.dtype());
  Tensor probs = record ? Tensor::empty(ws, qkv.dtype()) : Tensor();
  Tensor keep = p > 0.0 ? Tensor::empty(ws, qkv.dtype()) : Tensor();
  dispatch(qkv.dtype(), [&](auto z) {
    using T = decltype(z);
    if (keep.defined()) dropout_keep<T>(*rng, p, keep.numel(), keep.data<T>());
    attention_forward<T>(d, qkv.data<T>(), pad.empty() ? nullptr : pad.data(),
                         keep.defined() ? keep.data<T>() : nullptr, out.data<T>(),
                         record ? probs.data<T>() : nullptr);
  });
  if (record) {
    tape.record("attention", {&qkv}, out, [qkv, probs, keep, d](BackwardCtx& c) {
      Tensor g = Tensor::empty(qkv.shape(), qkv.dtype());
      dispatch(qkv.dtype(), [&](auto z) {
        using T = decltype(z);
        attention_backward<T>(d, qkv.data<T>(), probs.data<T>(), keep.defined() ? keep.data<T>() : nullptr,
                              c.grad_out().data<T>(), g.data<T>());
      });
      c.add(0, g);
    });
  }
  return out;
}

Tensor attention_reference(const Tensor& qkv, int64_t heads, const Tensor& key_mask, double p, Rng* rng) {
  const Dims d = attention_dims("attention_reference", qkv, heads, key_mask);
  const int64_t B = d.B, T = d.T, H = d.H, D = d.D, E = d.E;
  Tensor x = permute(reshape(qkv, {B, T, 3, H, D}), {2, 0, 3, 1, 4});  // (3, B, H, T, D)
  Tensor q = reshape(slice(x, 0, 0, 1), {B, H, T, D});
  Tensor k = reshape(slice(x, 0, 1, 2), {B, H, T, D});
  Tensor v = reshape(slice(x, 0, 2, 3), {B, H, T, D});
  q = mul_scalar(q, 1.0 / std::sqrt(double(D)));
  Tensor scores = matmul(q, k, false, true);  // (B, H, T, T)
  Tensor w;
  if (key_mask.defined()) {
    Tensor add = Tensor::zeros({B, 1, 1, T}, qkv.dtype());
    for (int64_t i = 0; i < B * T; ++i)
      if (key_mask.get(i) != 0.0) add.set(i, -std::numeric_limits<double>::infinity());
    w = masked_softmax(scores, add);
  } else {
    w = softmax(scores);
  }
  if (p > 0.0) {
    DIVA_CHECK(rng != nullptr, "attention_reference: dropout p = ", p, " needs an Rng");
    w = dropout(w, p, true, *rng);
  }
  Tensor ctx = matmul(w, v);                                   // (B, H, T, D)
  return reshape(permute(ctx, {0, 2, 1, 3}), {B, T, E});       // (B, T, E)
}

}  // namespace diva::nn::ops
