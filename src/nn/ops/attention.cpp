// Scaled dot-product attention: the fused kernel with its hand-written backward, and the
// composite of primitives it is tested against.
//
// Letters: B batch, T frames, H heads, D head width, E = H * D; qkv rows are [q | k | v].
//
// Why fused: the composite permutes qkv into (3, B, H, T, D), runs B*H tiny batched
// GEMMs (T x T x D = 29 x 29 x 32 in the paper config) through the BLAS, and walks the
// (B, H, T, T) weights through softmax and dropout as separate full-size passes, each in
// and out of memory. Here one (b, h) at a time keeps its scores, weights and head slices
// in a few KB of cache, and reads q, k, v straight out of the packed rows.
#include "nn/ops/attention.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "nn/ops/dropout.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/shape.h"
#include "nn/ops/softmax.h"
#include "nn/tape.h"

namespace diva::nn::ops {

namespace {

// One 64-byte SIMD register of T (16 floats, 8 doubles), as a GCC/Clang vector type; the
// compiler keeps locals of this type in registers and turns a * b + c into FMAs.
template <class T>
struct Simd {
  typedef T V __attribute__((vector_size(64)));
  static constexpr int64_t W = 64 / sizeof(T);
};
template <class T>
inline typename Simd<T>::V vload(const T* p) {
  typename Simd<T>::V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class T>
inline void vstore(T* p, const typename Simd<T>::V& v) {
  std::memcpy(p, &v, sizeof v);
}

inline int64_t round_up(int64_t n, int64_t w) { return (n + w - 1) / w * w; }

// C (M, N) = A (M, K) B (K, N) for the tiny per-head products (29 x 32 x 32 in the paper
// config), row-major with row strides lda, ldb, ldc; N is a multiple of the SIMD width.
// Blocks of 4 rows x 2 registers keep 8 accumulators in registers. Every C element sums
// over k in ascending order whichever block computes it, so the result does not depend on
// M, on the blocking or on the thread that runs it.
template <class T>
void small_gemm(int64_t M, int64_t N, int64_t K, const T* A, int64_t lda, const T* B, int64_t ldb, T* C,
                int64_t ldc) {
  using V = typename Simd<T>::V;
  constexpr int64_t W = Simd<T>::W;
  int64_t i = 0;
  for (; i + 4 <= M; i += 4) {
    const T* a0 = A + i * lda;
    const T* a1 = a0 + lda;
    const T* a2 = a1 + lda;
    const T* a3 = a2 + lda;
    int64_t j = 0;
    for (; j + 2 * W <= N; j += 2 * W) {
      V c00{}, c01{}, c10{}, c11{}, c20{}, c21{}, c30{}, c31{};
      for (int64_t k = 0; k < K; ++k) {
        const V b0 = vload(B + k * ldb + j), b1 = vload(B + k * ldb + j + W);
        c00 += a0[k] * b0;
        c01 += a0[k] * b1;
        c10 += a1[k] * b0;
        c11 += a1[k] * b1;
        c20 += a2[k] * b0;
        c21 += a2[k] * b1;
        c30 += a3[k] * b0;
        c31 += a3[k] * b1;
      }
      T* c = C + i * ldc + j;
      vstore(c, c00), vstore(c + W, c01), vstore(c + ldc, c10), vstore(c + ldc + W, c11);
      vstore(c + 2 * ldc, c20), vstore(c + 2 * ldc + W, c21), vstore(c + 3 * ldc, c30),
          vstore(c + 3 * ldc + W, c31);
    }
    for (; j < N; j += W) {
      V c0{}, c1{}, c2{}, c3{};
      for (int64_t k = 0; k < K; ++k) {
        const V b = vload(B + k * ldb + j);
        c0 += a0[k] * b;
        c1 += a1[k] * b;
        c2 += a2[k] * b;
        c3 += a3[k] * b;
      }
      T* c = C + i * ldc + j;
      vstore(c, c0), vstore(c + ldc, c1), vstore(c + 2 * ldc, c2), vstore(c + 3 * ldc, c3);
    }
  }
  for (; i < M; ++i) {
    const T* a = A + i * lda;
    for (int64_t j = 0; j < N; j += W) {
      V c0{};
      for (int64_t k = 0; k < K; ++k) c0 += a[k] * vload(B + k * ldb + j);
      vstore(C + i * ldc + j, c0);
    }
  }
}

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

// Row t of part `part` (0 = q, 1 = k, 2 = v), head h, batch b: D contiguous values.
template <class T>
inline const T* head_row(const T* qkv, const Dims& d, int64_t b, int64_t t, int part, int64_t h) {
  return qkv + ((b * d.T + t) * 3 + part) * d.E + h * d.D;
}

// Local buffers of one (b, h), padded so rows are whole SIMD registers: Tp = T and Dp = D
// rounded up to the SIMD width. Padding is zero and never read as data.
template <class T>
struct HeadScratch {
  int64_t Tp, Dp;
  std::vector<T> a, b, c, e, f, g;
  HeadScratch(int64_t T_, int64_t D_)
      : Tp(round_up(T_, Simd<T>::W)), Dp(round_up(D_, Simd<T>::W)) {
    const size_t n = size_t(std::max(T_, D_) * std::max(Tp, Dp));
    for (auto* v : {&a, &b, &c, &e, &f, &g}) v->assign(n, T(0));
  }
};

// Forward for every (b, h).
//   qkv (B, T, 3E); pad (B, T) or null (1 = padding key); keep (B, H, T, T) keep-scales or
//   null; out (B, T, E); probs (B, H, T, T) softmax weights before dropout, or null when
//   no backward will need them.
template <class T>
void attention_forward(const Dims& d, const T* qkv, const uint8_t* pad, const T* keep, T* out, T* probs) {
  const int64_t Tn = d.T, D = d.D, BH = d.B * d.H;
  const T scale = T(1.0 / std::sqrt(double(D)));  // PyTorch scales q, not the scores
  const T ninf = -std::numeric_limits<T>::infinity();
#pragma omp parallel if (BH > 1 && BH * Tn * Tn * D > (1 << 15))
  {
    HeadScratch<T> sc(Tn, D);
    const int64_t Tp = sc.Tp, Dp = sc.Dp;
    T* qs = sc.a.data();  // (T, Dp)  q * scale
    T* kt = sc.b.data();  // (D, Tp)  k transposed
    T* vl = sc.c.data();  // (T, Dp)  v
    T* s = sc.e.data();   // (T, Tp)  scores, then weights
    T* cl = sc.f.data();  // (T, Dp)  context
#pragma omp for schedule(static)
    for (int64_t bh = 0; bh < BH; ++bh) {
      const int64_t b = bh / d.H, h = bh % d.H;
      for (int64_t t = 0; t < Tn; ++t) {
        const T* q = head_row(qkv, d, b, t, 0, h);
        const T* k = head_row(qkv, d, b, t, 1, h);
        const T* v = head_row(qkv, d, b, t, 2, h);
        for (int64_t c = 0; c < D; ++c) {
          qs[t * Dp + c] = q[c] * scale;
          kt[c * Tp + t] = k[c];
          vl[t * Dp + c] = v[c];
        }
      }
      small_gemm<T>(Tn, Tp, D, qs, Dp, kt, Tp, s, Tp);  // scores (T, Tp)
      T* P = probs ? probs + bh * Tn * Tn : nullptr;
      const T* keep_bh = keep ? keep + bh * Tn * Tn : nullptr;
      for (int64_t i = 0; i < Tn; ++i) {
        T* si = s + i * Tp;
        // Softmax over keys exactly as softmax_forward: padding keys are -inf logits,
        // an all-padding row is zeros.
        if (pad)
          for (int64_t j = 0; j < Tn; ++j)
            if (pad[b * Tn + j]) si[j] = ninf;
        T m = ninf;
        for (int64_t j = 0; j < Tn; ++j) m = si[j] > m ? si[j] : m;
        if (m == ninf) {
          for (int64_t j = 0; j < Tn; ++j) si[j] = T(0);
        } else {
          T sum = 0;
          for (int64_t j = 0; j < Tn; ++j) {
            si[j] = std::exp(si[j] - m);
            sum += si[j];
          }
          const T inv = T(1) / sum;
          for (int64_t j = 0; j < Tn; ++j) si[j] *= inv;
        }
        if (P) std::memcpy(P + i * Tn, si, size_t(Tn) * sizeof(T));
        if (keep_bh)
          for (int64_t j = 0; j < Tn; ++j) si[j] *= keep_bh[i * Tn + j];
      }
      small_gemm<T>(Tn, Dp, Tn, s, Tp, vl, Dp, cl, Dp);  // context (T, Dp) = w v
      for (int64_t t = 0; t < Tn; ++t) std::memcpy(out + (b * Tn + t) * d.E + h * D, cl + t * Dp, size_t(D) * sizeof(T));
    }
  }
}

// Backward for every (b, h): from dout (B, T, E) to dqkv (B, T, 3E), every element written.
//   With w = P * keep (the weights after dropout) and G the head's rows of dout:
//   dV = w^T G;  dW = G V^T;  dP = dW * keep;  dS = P * (dP - rowsum(dP * P));
//   dQ = scale * dS K;  dK = dS^T (scale * Q).
template <class T>
void attention_backward(const Dims& d, const T* qkv, const T* probs, const T* keep, const T* dout, T* dqkv) {
  const int64_t Tn = d.T, D = d.D, E = d.E, BH = d.B * d.H;
  const T scale = T(1.0 / std::sqrt(double(D)));
#pragma omp parallel if (BH > 1 && BH * Tn * Tn * D > (1 << 15))
  {
    HeadScratch<T> sc(Tn, D), sc2(Tn, D);
    const int64_t Tp = sc.Tp, Dp = sc.Dp;
    T* qs = sc.a.data();   // (T, Dp)  q * scale
    T* kl = sc.b.data();   // (T, Dp)  k
    T* vt = sc.c.data();   // (D, Tp)  v transposed
    T* gl = sc.e.data();   // (T, Dp)  dout rows of the head
    T* wt = sc.f.data();   // (T, Tp)  w transposed, later dS transposed
    T* dw = sc.g.data();   // (T, Tp)  dW, then dS
    T* r1 = sc2.a.data();  // (T, Dp)  dV, then dQ
    T* r2 = sc2.b.data();  // (T, Dp)  dK
#pragma omp for schedule(static)
    for (int64_t bh = 0; bh < BH; ++bh) {
      const int64_t b = bh / d.H, h = bh % d.H;
      const T* P = probs + bh * Tn * Tn;
      const T* keep_bh = keep ? keep + bh * Tn * Tn : nullptr;
      for (int64_t t = 0; t < Tn; ++t) {
        const T* q = head_row(qkv, d, b, t, 0, h);
        const T* k = head_row(qkv, d, b, t, 1, h);
        const T* v = head_row(qkv, d, b, t, 2, h);
        const T* g = dout + (b * Tn + t) * E + h * D;
        for (int64_t c = 0; c < D; ++c) {
          qs[t * Dp + c] = q[c] * scale;
          kl[t * Dp + c] = k[c];
          vt[c * Tp + t] = v[c];
          gl[t * Dp + c] = g[c];
        }
      }
      for (int64_t i = 0; i < Tn; ++i)
        for (int64_t j = 0; j < Tn; ++j)
          wt[j * Tp + i] = keep_bh ? P[i * Tn + j] * keep_bh[i * Tn + j] : P[i * Tn + j];
      small_gemm<T>(Tn, Dp, Tn, wt, Tp, gl, Dp, r1, Dp);  // dV (T, Dp) = w^T G
      for (int64_t t = 0; t < Tn; ++t)
        std::memcpy(dqkv + ((b * Tn + t) * 3 + 2) * E + h * D, r1 + t * Dp, size_t(D) * sizeof(T));
      small_gemm<T>(Tn, Tp, D, gl, Dp, vt, Tp, dw, Tp);  // dW (T, Tp) = G V^T
      // Through dropout and softmax (softmax_backward's order of operations).
      for (int64_t i = 0; i < Tn; ++i) {
        T* dwi = dw + i * Tp;
        const T* Pi = P + i * Tn;
        if (keep_bh)
          for (int64_t j = 0; j < Tn; ++j) dwi[j] *= keep_bh[i * Tn + j];
        T dot = 0;
        for (int64_t j = 0; j < Tn; ++j) dot += dwi[j] * Pi[j];
        for (int64_t j = 0; j < Tn; ++j) {
          dwi[j] = Pi[j] * (dwi[j] - dot);  // now dS row i
          wt[j * Tp + i] = dwi[j];
        }
      }
      small_gemm<T>(Tn, Dp, Tn, dw, Tp, kl, Dp, r1, Dp);  // dQ / scale = dS K
      small_gemm<T>(Tn, Dp, Tn, wt, Tp, qs, Dp, r2, Dp);  // dK = dS^T (scale q)
      for (int64_t t = 0; t < Tn; ++t) {
        T* dq = dqkv + ((b * Tn + t) * 3 + 0) * E + h * D;
        for (int64_t c = 0; c < D; ++c) dq[c] = r1[t * Dp + c] * scale;
        std::memcpy(dqkv + ((b * Tn + t) * 3 + 1) * E + h * D, r2 + t * Dp, size_t(D) * sizeof(T));
      }
    }
  }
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
