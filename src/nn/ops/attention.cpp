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
#include <type_traits>
#include <vector>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "nn/ops/dropout.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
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

// n values from src to dst: the rows here are 29-32 values, too short for a memcpy call,
// which GCC makes of any plain copy loop. With AVX-512, masked register moves (never
// turned into a call); elsewhere the loop.
template <class T>
inline void copy_row(T* __restrict dst, const T* __restrict src, int64_t n) {
#if defined(__AVX512F__)
  constexpr int64_t W = Simd<T>::W;
  for (int64_t i = 0; i < n; i += W) {
    const unsigned m = n - i >= W ? (1u << W) - 1 : (1u << (n - i)) - 1;
    if constexpr (std::is_same_v<T, float>)
      _mm512_mask_storeu_ps(dst + i, __mmask16(m), _mm512_maskz_loadu_ps(__mmask16(m), src + i));
    else
      _mm512_mask_storeu_pd(dst + i, __mmask8(m), _mm512_maskz_loadu_pd(__mmask8(m), src + i));
  }
#else
  for (int64_t i = 0; i < n; ++i) dst[i] = src[i];
#endif
}

#if defined(__AVX512F__)
// GCC 12 flags its own _mm512_undefined_ps() idiom ("__Y = __Y") inside the AVX-512
// intrinsics once they are inlined here: a false positive in the compiler's header. The
// suppression covers the helpers below and the kernels they are inlined into.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#if defined(__AVX512F__)
using detail::exp16;

// Horizontal reduction of 16 floats (op: max or add) by a butterfly of in-register
// shuffles (GCC 12's _mm512_reduce_* intrinsics trip its own -Wmaybe-uninitialized).
template <class Op>
inline float hreduce16(__m512 v, Op op) {
  v = op(v, _mm512_shuffle_f32x4(v, v, 0x4E));
  v = op(v, _mm512_shuffle_f32x4(v, v, 0xB1));
  v = op(v, _mm512_permute_ps(v, 0x4E));
  v = op(v, _mm512_permute_ps(v, 0xB1));
  return _mm512_cvtss_f32(v);
}

// Softmax of one padded float row of `chunks` x 16 scores in place, over the lanes set in
// valid[c] (keys that exist and are not padding); every other lane becomes 0, and so does
// a row with no valid lane, as softmax_forward.
inline void softmax_row16(float* si, int64_t chunks, const __mmask16* valid) {
  __m512 m = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
  for (int64_t c = 0; c < chunks; ++c) m = _mm512_mask_max_ps(m, valid[c], m, _mm512_loadu_ps(si + 16 * c));
  const float mx = hreduce16(m, [](__m512 a, __m512 b) { return _mm512_max_ps(a, b); });
  if (mx == -std::numeric_limits<float>::infinity()) {
    for (int64_t c = 0; c < chunks; ++c) _mm512_storeu_ps(si + 16 * c, _mm512_setzero_ps());
    return;
  }
  const __m512 vm = _mm512_set1_ps(mx);
  __m512 sum = _mm512_setzero_ps();
  for (int64_t c = 0; c < chunks; ++c) {
    const __m512 e = _mm512_maskz_mov_ps(valid[c], exp16(_mm512_sub_ps(_mm512_loadu_ps(si + 16 * c), vm)));
    _mm512_storeu_ps(si + 16 * c, e);
    sum = _mm512_add_ps(sum, e);
  }
  const __m512 inv = _mm512_set1_ps(1.0f / hreduce16(sum, [](__m512 a, __m512 b) { return _mm512_add_ps(a, b); }));
  for (int64_t c = 0; c < chunks; ++c) _mm512_storeu_ps(si + 16 * c, _mm512_mul_ps(_mm512_loadu_ps(si + 16 * c), inv));
}
#endif

// R rows of C = A B (or A^T B): column blocks of two registers, then single registers;
// 2R (or R) accumulators. The entry (row r, k) of the logical A is A[r si + k sk].
template <class T, int R>
inline void small_rows(int64_t N, int64_t K, const T* A, int64_t si, int64_t sk, const T* B, int64_t ldb, T* C,
                       int64_t ldc) {
  using V = typename Simd<T>::V;
  constexpr int64_t W = Simd<T>::W;
  int64_t j = 0;
  for (; j + 2 * W <= N; j += 2 * W) {
    V c0[R], c1[R];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) c0[r] = V{}, c1[r] = V{};
    for (int64_t k = 0; k < K; ++k) {
      const V b0 = vload(B + k * ldb + j), b1 = vload(B + k * ldb + j + W);
#pragma GCC unroll 8
      for (int r = 0; r < R; ++r) {
        const T x = A[r * si + k * sk];
        c0[r] += x * b0;
        c1[r] += x * b1;
      }
    }
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) vstore(C + r * ldc + j, c0[r]), vstore(C + r * ldc + j + W, c1[r]);
  }
  for (; j < N; j += W) {
    V c[R];
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) c[r] = V{};
    for (int64_t k = 0; k < K; ++k) {
      const V b = vload(B + k * ldb + j);
#pragma GCC unroll 8
      for (int r = 0; r < R; ++r) c[r] += A[r * si + k * sk] * b;
    }
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) vstore(C + r * ldc + j, c[r]);
  }
}

// C (M, N) = A (M, K) B (K, N) for the tiny per-head products (29 x 32 x 32 in the paper
// config), row-major with row strides lda, ldb, ldc; N is a multiple of the SIMD width.
// With TA, A is stored transposed, (K, M) with row stride lda, and C = A^T B: the same
// kernel, only the broadcast entries of A are read down a column. Blocks of 8 rows x 2
// registers (16 accumulators, enough to cover the FMA latency), then 4, then 1. Every C
// element sums over k in ascending order whichever block computes it, so the result does
// not depend on M, on the blocking or on the thread that runs it.
template <class T, bool TA = false>
void small_gemm(int64_t M, int64_t N, int64_t K, const T* A, int64_t lda, const T* B, int64_t ldb, T* C,
                int64_t ldc) {
  // Entry (row i, k) of the logical A.
  const int64_t si = TA ? 1 : lda, sk = TA ? lda : 1;
  int64_t i = 0;
  for (; i + 8 <= M; i += 8) small_rows<T, 8>(N, K, A + i * si, si, sk, B, ldb, C + i * ldc, ldc);
  for (; i + 4 <= M; i += 4) small_rows<T, 4>(N, K, A + i * si, si, sk, B, ldb, C + i * ldc, ldc);
  for (; i < M; ++i) small_rows<T, 1>(N, K, A + i * si, si, sk, B, ldb, C + i * ldc, ldc);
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
#if defined(__AVX512F__)
    std::vector<__mmask16> valid(size_t(Tp / 16 + 1));
#endif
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
        }
        copy_row(vl + t * Dp, v, D);
      }
      small_gemm<T>(Tn, Tp, D, qs, Dp, kt, Tp, s, Tp);  // scores (T, Tp)
      T* P = probs ? probs + bh * Tn * Tn : nullptr;
      const T* keep_bh = keep ? keep + bh * Tn * Tn : nullptr;
#if defined(__AVX512F__)
      constexpr bool kVectorSoftmax = std::is_same_v<T, float>;
#else
      constexpr bool kVectorSoftmax = false;
#endif
      if constexpr (kVectorSoftmax) {
#if defined(__AVX512F__)
        // Float rows in whole registers (Tp is a multiple of 16): keys that exist and are
        // not padding are the valid lanes.
        for (int64_t c = 0; c < Tp / 16; ++c) {
          unsigned m = 0;
          for (int64_t l = 0; l < 16; ++l) {
            const int64_t j = 16 * c + l;
            if (j < Tn && !(pad && pad[b * Tn + j])) m |= 1u << l;
          }
          valid[size_t(c)] = __mmask16(m);
        }
        for (int64_t i = 0; i < Tn; ++i) softmax_row16(s + i * Tp, Tp / 16, valid.data());
#endif
      } else {
        for (int64_t i = 0; i < Tn; ++i) {
          T* si = s + i * Tp;
          // Softmax over keys as softmax_forward: padding keys are -inf logits, an
          // all-padding row is zeros.
          if (pad)
            for (int64_t j = 0; j < Tn; ++j)
              if (pad[b * Tn + j]) si[j] = ninf;
          detail::softmax_row(si, Tn);
        }
      }
      for (int64_t i = 0; i < Tn; ++i) {
        T* si = s + i * Tp;
        if (P) copy_row(P + i * Tn, si, Tn);
        if (keep_bh)
          for (int64_t j = 0; j < Tn; ++j) si[j] *= keep_bh[i * Tn + j];
      }
      small_gemm<T>(Tn, Dp, Tn, s, Tp, vl, Dp, cl, Dp);  // context (T, Dp) = w v
      for (int64_t t = 0; t < Tn; ++t) copy_row(out + (b * Tn + t) * d.E + h * D, cl + t * Dp, D);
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
    T* wl = sc.f.data();   // (T, Tp)  w, the weights after dropout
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
        for (int64_t c = 0; c < D; ++c) qs[t * Dp + c] = q[c] * scale;
        copy_row(kl + t * Dp, k, D);
        copy_row(gl + t * Dp, g, D);
        for (int64_t c = 0; c < D; ++c) vt[c * Tp + t] = v[c];
      }
      for (int64_t i = 0; i < Tn; ++i) {
        if (keep_bh)
          for (int64_t j = 0; j < Tn; ++j) wl[i * Tp + j] = P[i * Tn + j] * keep_bh[i * Tn + j];
        else
          copy_row(wl + i * Tp, P + i * Tn, Tn);
      }
      small_gemm<T, true>(Tn, Dp, Tn, wl, Tp, gl, Dp, r1, Dp);  // dV (T, Dp) = w^T G
      for (int64_t t = 0; t < Tn; ++t) copy_row(dqkv + ((b * Tn + t) * 3 + 2) * E + h * D, r1 + t * Dp, D);
      small_gemm<T>(Tn, Tp, D, gl, Dp, vt, Tp, dw, Tp);  // dW (T, Tp) = G V^T
      // Through dropout and softmax (softmax_backward's operations; the row dot in four
      // interleaved partial sums).
      for (int64_t i = 0; i < Tn; ++i) {
        T* dwi = dw + i * Tp;
        const T* Pi = P + i * Tn;
        if (keep_bh)
          for (int64_t j = 0; j < Tn; ++j) dwi[j] *= keep_bh[i * Tn + j];
        T part[4] = {0, 0, 0, 0};
        int64_t j = 0;
        for (; j + 4 <= Tn; j += 4)
          for (int u = 0; u < 4; ++u) part[u] += dwi[j + u] * Pi[j + u];
        for (; j < Tn; ++j) part[0] += dwi[j] * Pi[j];
        const T dot = (part[0] + part[1]) + (part[2] + part[3]);
        for (j = 0; j < Tn; ++j) dwi[j] = Pi[j] * (dwi[j] - dot);  // now dS row i
      }
      small_gemm<T>(Tn, Dp, Tn, dw, Tp, kl, Dp, r1, Dp);        // dQ / scale = dS K
      small_gemm<T, true>(Tn, Dp, Tn, dw, Tp, qs, Dp, r2, Dp);  // dK = dS^T (scale q)
      for (int64_t t = 0; t < Tn; ++t) {
        T* dq = dqkv + ((b * Tn + t) * 3 + 0) * E + h * D;
        for (int64_t c = 0; c < D; ++c) dq[c] = r1[t * Dp + c] * scale;
        copy_row(dqkv + ((b * Tn + t) * 3 + 1) * E + h * D, r2 + t * Dp, D);
      }
    }
  }
}

#if defined(__AVX512F__)
#pragma GCC diagnostic pop
#endif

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
