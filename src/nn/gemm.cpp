#include "nn/gemm.h"

#include <cblas.h>
#include <omp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <vector>

#if defined(__AVX512F__) && defined(__AVX512VL__)
#include <immintrin.h>
#define DIVA_SMALL_GEMM 1
#endif

#include "nn/error.h"
#include "nn/ops/kernel_util.h"

namespace diva::nn {

namespace {
void check_dims(int64_t M, int64_t N, int64_t K) {
  DIVA_CHECK(M >= 0 && N >= 0 && K >= 0, "gemm: negative size M=", M, " N=", N, " K=", K);
  DIVA_CHECK(M < (int64_t(1) << 31) && N < (int64_t(1) << 31) && K < (int64_t(1) << 31),
             "gemm: size beyond 32-bit BLAS M=", M, " N=", N, " K=", K);
}

std::atomic<bool> g_small_gemm{true};
std::atomic<bool> g_large_routes{true};

// Work (multiply-adds) below which a product runs on one thread: a fork costs more.
constexpr int64_t kParallelWork = int64_t(1) << 21;

void blas_sgemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  cblas_sgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
              int(M), int(N), int(K), alpha, A, int(lda), B, int(ldb), beta, C, int(ldc));
}

#ifdef DIVA_SMALL_GEMM
using ops::detail::tail_mask16;

// GCC 12 flags its own _mm512_undefined_ps() idiom ("__Y = __Y") inside the unpack
// intrinsics: a false positive in the compiler's header, not our code.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// Sixteen vectors to one: lane l of the result is the horizontal sum of v[l]. A transpose
// tree (15 adds, 30 shuffles), not sixteen separate reductions.
__attribute__((always_inline)) inline __m512 transpose_sum16(const __m512 (&v)[16]) {
  __m512 q[4];
  for (int g = 0; g < 4; ++g) {
    const __m512* x = v + 4 * g;
    // Within each 128-bit lane: [x0 x1 x2 x3] pairs, then quads.
    const __m512 s01 = _mm512_add_ps(_mm512_unpacklo_ps(x[0], x[1]), _mm512_unpackhi_ps(x[0], x[1]));
    const __m512 s23 = _mm512_add_ps(_mm512_unpacklo_ps(x[2], x[3]), _mm512_unpackhi_ps(x[2], x[3]));
    q[g] = _mm512_add_ps(_mm512_shuffle_ps(s01, s23, _MM_SHUFFLE(1, 0, 1, 0)),
                         _mm512_shuffle_ps(s01, s23, _MM_SHUFFLE(3, 2, 3, 2)));
  }
  // Across the four 128-bit lanes.
  const __m512 u01 = _mm512_add_ps(_mm512_shuffle_f32x4(q[0], q[1], _MM_SHUFFLE(2, 0, 2, 0)),
                                   _mm512_shuffle_f32x4(q[0], q[1], _MM_SHUFFLE(3, 1, 3, 1)));
  const __m512 u23 = _mm512_add_ps(_mm512_shuffle_f32x4(q[2], q[3], _MM_SHUFFLE(2, 0, 2, 0)),
                                   _mm512_shuffle_f32x4(q[2], q[3], _MM_SHUFFLE(3, 1, 3, 1)));
  return _mm512_add_ps(_mm512_shuffle_f32x4(u01, u23, _MM_SHUFFLE(2, 0, 2, 0)),
                       _mm512_shuffle_f32x4(u01, u23, _MM_SHUFFLE(3, 1, 3, 1)));
}

// Row i of a 4x4 result block (lanes 4i..4i+3 of r) into C: nr <= 4 columns,
// alpha * r + beta * C (C is not read when beta is 0).
template <int I>
__attribute__((always_inline)) inline void store_row(__m512 r, __mmask8 m, float beta, float* c) {
  const __m128 v = _mm512_extractf32x4_ps(r, I);
  if (beta == 0.0f)
    _mm_mask_storeu_ps(c, m, v);
  else
    _mm_mask_storeu_ps(c, m, _mm_fmadd_ps(_mm_set1_ps(beta), _mm_maskz_loadu_ps(m, c), v));
}

// One block of C = alpha * A W^T + beta * C: mr <= 4 rows of A (M x K) against nr <= 4 rows
// of W (N x K), both read along K, so neither operand is packed. Rows past mr / nr repeat
// the last one and their results are dropped.
__attribute__((always_inline)) inline void dot_block(int64_t K, const float* A, int64_t lda, int mr,
                                                     const float* W, int64_t ldw, int nr, float alpha,
                                                     float beta, float* C, int64_t ldc) {
  const float* a[4];
  const float* w[4];
  for (int i = 0; i < 4; ++i) a[i] = A + std::min(i, mr - 1) * lda;
  for (int j = 0; j < 4; ++j) w[j] = W + std::min(j, nr - 1) * ldw;
  __m512 acc[16];
  for (auto& v : acc) v = _mm512_setzero_ps();
  auto step = [&](__m512 (&av)[4], __m512 (&wv)[4]) {
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) acc[4 * i + j] = _mm512_fmadd_ps(av[i], wv[j], acc[4 * i + j]);
  };
  int64_t k = 0;
  for (; k + 16 <= K; k += 16) {
    __m512 av[4], wv[4];
    for (int i = 0; i < 4; ++i) av[i] = _mm512_loadu_ps(a[i] + k);
    for (int j = 0; j < 4; ++j) {
      wv[j] = _mm512_loadu_ps(w[j] + k);
      asm("" : "+v"(wv[j]));  // keep it in a register: folded, it would be loaded 4 times
    }
    step(av, wv);
  }
  if (k < K) {
    const __mmask16 m = tail_mask16(K - k);
    __m512 av[4], wv[4];
    for (int i = 0; i < 4; ++i) av[i] = _mm512_maskz_loadu_ps(m, a[i] + k);
    for (int j = 0; j < 4; ++j) wv[j] = _mm512_maskz_loadu_ps(m, w[j] + k);
    step(av, wv);
  }
  const __m512 r = _mm512_mul_ps(_mm512_set1_ps(alpha), transpose_sum16(acc));
  const __mmask8 m = __mmask8((1u << nr) - 1);
  store_row<0>(r, m, beta, C);
  if (mr > 1) store_row<1>(r, m, beta, C + ldc);
  if (mr > 2) store_row<2>(r, m, beta, C + 2 * ldc);
  if (mr > 3) store_row<3>(r, m, beta, C + 3 * ldc);
}

// C (M x N) = alpha * A (M x K) W^T + beta * C, W (N x K) row-major: the Linear forward
// y = x W^T at few rows (per-frame inference), where OpenBLAS spends much of its time
// packing W. Column blocks of 4 are split across threads; each output is summed in one
// fixed order, whatever the thread count.
void small_gemm_nt(int64_t M, int64_t N, int64_t K, float alpha, const float* A, int64_t lda,
                   const float* W, int64_t ldw, float beta, float* C, int64_t ldc) {
  const int64_t nb = (N + 3) / 4;
  const bool par = !omp_in_parallel() && omp_get_max_threads() > 1 && M * N * K >= kParallelWork;
#pragma omp parallel for schedule(static) if (par)
  for (int64_t jb = 0; jb < nb; ++jb) {
    const int64_t j = 4 * jb;
    const int nr = int(std::min<int64_t>(4, N - j));
    // At inference W comes from memory, read once per frame: while this block of W is used
    // against every row block of A, the next one is fetched, a share per row block.
    const int64_t next_rows = std::min<int64_t>(4, N - j - 4), lines = (K + 15) / 16;
    const int64_t row_blocks = (M + 3) / 4, per = (next_rows * lines + row_blocks - 1) / row_blocks;
    int64_t fetched = 0;
    for (int64_t i = 0; i < M; i += 4) {
      for (int64_t e = std::min(next_rows * lines, fetched + per); fetched < e; ++fetched)
        _mm_prefetch(reinterpret_cast<const char*>(W + (j + 4 + fetched / lines) * ldw + 16 * (fetched % lines)),
                     _MM_HINT_T0);
      dot_block(K, A + i * lda, lda, int(std::min<int64_t>(4, M - i)), W + j * ldw, ldw, nr, alpha,
                beta, C + i * ldc + j, ldc);
    }
  }
}

// One row block of the packed product: R rows of A against K rows of one 32-column panel
// (P: K x 32, contiguous). Each output starts from its bias (or, for a later piece of a
// chunked K, from the partial sum already in C) and adds its products in ascending k: one
// FMA chain per output, so blocking, chunking and threads never change a sum. 2R
// accumulators, two panel loads and R broadcasts per k.
// The first `fetch` steps also prefetch two lines each from `next` into L2: this block's
// share of the piece the panel loop reads after this one. At inference the weights come
// from memory once per frame, and this keeps that stream running under the arithmetic.
template <int R>
__attribute__((always_inline)) inline void packed_block(int64_t K, const float* A, int64_t lda, const float* P,
                                                        const float* next, int64_t fetch, bool from_c, __m512 b0,
                                                        __m512 b1, __mmask16 m0, __mmask16 m1, float* C,
                                                        int64_t ldc) {
  __m512 c0[R], c1[R];
  for (int r = 0; r < R; ++r) {
    c0[r] = from_c ? _mm512_maskz_loadu_ps(m0, C + r * ldc) : b0;
    c1[r] = from_c ? _mm512_maskz_loadu_ps(m1, C + r * ldc + 16) : b1;
  }
  for (int64_t k = 0; k < K; ++k) {
    if (k < fetch) {
      _mm_prefetch(reinterpret_cast<const char*>(next + 32 * k), _MM_HINT_T1);
      _mm_prefetch(reinterpret_cast<const char*>(next + 32 * k + 16), _MM_HINT_T1);
    }
    const __m512 p0 = _mm512_load_ps(P + 32 * k), p1 = _mm512_load_ps(P + 32 * k + 16);
    for (int r = 0; r < R; ++r) {
      const __m512 a = _mm512_set1_ps(A[r * lda + k]);
      c0[r] = _mm512_fmadd_ps(a, p0, c0[r]);
      c1[r] = _mm512_fmadd_ps(a, p1, c1[r]);
    }
  }
  for (int r = 0; r < R; ++r) {
    _mm512_mask_storeu_ps(C + r * ldc, m0, c0[r]);
    _mm512_mask_storeu_ps(C + r * ldc + 16, m1, c1[r]);
  }
}

void packed_rows(int R, int64_t K, const float* A, int64_t lda, const float* P, const float* next, int64_t fetch,
                 bool from_c, __m512 b0, __m512 b1, __mmask16 m0, __mmask16 m1, float* C, int64_t ldc) {
  switch (R) {
#define DIVA_PACKED_CASE(n) \
  case n:                   \
    return packed_block<n>(K, A, lda, P, next, fetch, from_c, b0, b1, m0, m1, C, ldc);
    DIVA_PACKED_CASE(1) DIVA_PACKED_CASE(2) DIVA_PACKED_CASE(3) DIVA_PACKED_CASE(4)
    DIVA_PACKED_CASE(5) DIVA_PACKED_CASE(6) DIVA_PACKED_CASE(7) DIVA_PACKED_CASE(8)
    DIVA_PACKED_CASE(9) DIVA_PACKED_CASE(10) DIVA_PACKED_CASE(11) DIVA_PACKED_CASE(12)
#undef DIVA_PACKED_CASE
    default:
      DIVA_CHECK(false, "gemm_packed: row block of ", R, " rows");
  }
}

void gemm_packed_avx512(int64_t M, const float* A, int64_t lda, const PackedWeight& W, const float* bias,
                        float* C, int64_t ldc, const int64_t* k0, const int64_t* k1, const PackedWeight* then) {
  const int64_t N = W.N, K = W.K, panels = W.panels();
  // Row blocks of at most kMaxRows, as even as possible (29 rows: 10, 10, 9).
  constexpr int64_t kMaxRows = 12;
  // K in pieces of at most kChunk rows of a panel (128 KiB), so that a piece stays in L2
  // for all the row blocks while the next one is fetched (a 7424-deep conv panel is 950
  // KiB); C carries the partial sums from one piece to the next.
  constexpr int64_t kChunk = 1024;
  const int64_t blocks = (M + kMaxRows - 1) / kMaxRows, chunks = (K + kChunk - 1) / kChunk;
  // Each block's rows are zero outside [lo, hi): the union of its rows' ranges. (M is at
  // most kSmallGemmRows, checked by gemm_packed.)
  int64_t row0[kSmallGemmRows / kMaxRows + 2], lo[kSmallGemmRows / kMaxRows + 2], hi[kSmallGemmRows / kMaxRows + 2];
  for (int64_t b = 0; b <= blocks; ++b) row0[b] = M * b / blocks;
  for (int64_t b = 0; b < blocks; ++b) {
    lo[b] = K, hi[b] = 0;
    for (int64_t i = row0[b]; i < row0[b + 1]; ++i) {
      lo[b] = std::min(lo[b], k0 ? std::max<int64_t>(0, k0[i]) : 0);
      hi[b] = std::max(hi[b], k1 ? std::min(K, k1[i]) : K);
    }
  }
  const bool par = !omp_in_parallel() && omp_get_max_threads() > 1 && M * N * K >= kParallelWork;
#pragma omp parallel if (par)
  {
    // Several threads split the row blocks when there are at least 4 (37 rows and more):
    // they then read the same panel at about the same time, which comes from memory once
    // into the shared L3. With fewer row blocks they split the panels: thread t takes panels
    // [p_begin, p_end), and fetches the same share of `then`'s panels (the next product
    // splits the same way) under its last one, into its own core's L2.
    const int nthreads = omp_get_num_threads();
    const bool by_rows = nthreads > 1 && blocks >= 4;
    const int t = by_rows ? 0 : omp_get_thread_num(), nt = by_rows ? 1 : nthreads;
    const int64_t b_begin = by_rows ? blocks * omp_get_thread_num() / nthreads : 0;
    const int64_t b_end = by_rows ? blocks * (omp_get_thread_num() + 1) / nthreads : blocks;
    const int64_t p_begin = panels * t / nt, p_end = panels * (t + 1) / nt;
    const float* then_first = then ? then->data() + (then->panels() * t / nt) * PackedWeight::kPanel * then->K : nullptr;
    for (int64_t p = p_begin; p < p_end; ++p) {
      const int64_t j = p * PackedWeight::kPanel, cols = std::min<int64_t>(PackedWeight::kPanel, N - j);
      const __mmask16 m0 = tail_mask16(cols), m1 = tail_mask16(cols - 16);
      const __m512 b0 = bias ? _mm512_maskz_loadu_ps(m0, bias + j) : _mm512_setzero_ps();
      const __m512 b1 = bias ? _mm512_maskz_loadu_ps(m1, bias + j + 16) : _mm512_setzero_ps();
      const float* P = W.data() + p * PackedWeight::kPanel * K;
      for (int64_t b = b_begin; b < b_end; ++b)  // rows that are zero throughout: just the bias
        if (lo[b] >= hi[b])
          for (int64_t i = row0[b]; i < row0[b + 1]; ++i) {
            _mm512_mask_storeu_ps(C + i * ldc + j, m0, b0);
            _mm512_mask_storeu_ps(C + i * ldc + j + 16, m1, b1);
          }
      for (int64_t c = 0; c < chunks; ++c) {
        const int64_t c0 = c * kChunk, c1 = std::min(K, c0 + kChunk);
        // The piece read after this one (the next chunk, else the next panel's first), its
        // rows shared out among the blocks that have work in this chunk.
        // Under the last panel's last piece: the first piece of `then`, the next product's.
        const float* next = c1 < K ? P + 32 * c1 : p + 1 < p_end ? P + PackedWeight::kPanel * K : then_first;
        const int64_t next_rows = !next ? 0
                                  : c1 < K || p + 1 < p_end ? std::min(kChunk, c1 < K ? K - c1 : K)
                                  : std::min(kChunk, then->K);
        int64_t busy = 0;
        for (int64_t b = b_begin; b < b_end; ++b) busy += std::max(lo[b], c0) < std::min(hi[b], c1);
        for (int64_t b = b_begin, nth = 0; b < b_end; ++b) {
          const int64_t s = std::max(lo[b], c0), e = std::min(hi[b], c1);
          if (s >= e) continue;
          const int64_t f0 = next_rows * nth / busy, f1 = next_rows * (nth + 1) / busy;
          ++nth;
          packed_rows(int(row0[b + 1] - row0[b]), e - s, A + row0[b] * lda + s, lda, P + 32 * s,
                      next ? next + 32 * f0 : nullptr, next ? f1 - f0 : 0, s > lo[b], b0, b1, m0, m1,
                      C + row0[b] * ldc + j, ldc);
        }
      }
    }
  }
}

// ---- Blocked engine for large products C (+)= A op(B), A not transposed.
// op(B) is packed once into panels of 32 columns (the layout PackedWeight uses); then C is
// computed in blocks of kBlockRows rows, kBlockDepth rows of K at a time, so each block of
// C stays in L2 across K (OpenBLAS sweeps all of C once per piece of K, from memory).
// Within a block, each strip of up to 12 rows of A is copied as it is into a 13 KiB buffer
// (L1) and run against every panel in turn (packed_rows, the kernel of gemm_packed): A is
// never transposed into micro-panels, which is what the BLAS spends ~9 % of these products
// on.
constexpr int64_t kBlockDepth = 256, kBlockRows = 192;

// r[i] (row i, 16 lanes) -> r[j] holds column j: lane i of r[j] is the old r[i][j].
__attribute__((always_inline)) inline void transpose16x16(__m512 (&r)[16]) {
  __m512 a[16], b[16];
  for (int i = 0; i < 8; ++i) {
    a[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
    a[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 4; ++i) {  // b[4i + c], 128-bit lane l: rows 4i..4i+3 of column 4l + c
    b[4 * i + 0] = _mm512_shuffle_ps(a[4 * i], a[4 * i + 2], 0x44);
    b[4 * i + 1] = _mm512_shuffle_ps(a[4 * i], a[4 * i + 2], 0xEE);
    b[4 * i + 2] = _mm512_shuffle_ps(a[4 * i + 1], a[4 * i + 3], 0x44);
    b[4 * i + 3] = _mm512_shuffle_ps(a[4 * i + 1], a[4 * i + 3], 0xEE);
  }
  for (int c = 0; c < 4; ++c) {  // a 4 x 4 transpose of 128-bit lanes
    const __m512 t0 = _mm512_shuffle_f32x4(b[c], b[4 + c], 0x44), t1 = _mm512_shuffle_f32x4(b[c], b[4 + c], 0xEE);
    const __m512 t2 = _mm512_shuffle_f32x4(b[8 + c], b[12 + c], 0x44), t3 = _mm512_shuffle_f32x4(b[8 + c], b[12 + c], 0xEE);
    r[c] = _mm512_shuffle_f32x4(t0, t2, 0x88);
    r[4 + c] = _mm512_shuffle_f32x4(t0, t2, 0xDD);
    r[8 + c] = _mm512_shuffle_f32x4(t1, t3, 0x88);
    r[12 + c] = _mm512_shuffle_f32x4(t1, t3, 0xDD);
  }
}

// n <= 16 rows of a row-major matrix (row stride ld), kc columns, into a 16-column stripe
// of a panel: dst[k * PackedWeight::kPanel + i] = src[i * ld + k], zero for rows past n.
void pack_transposed(const float* src, int64_t ld, int n, int64_t kc, float* dst) {
  for (int64_t k = 0; k < kc; k += 16) {
    const int64_t q = std::min<int64_t>(16, kc - k);
    __m512 r[16];
    for (int i = 0; i < 16; ++i) r[i] = i < n ? _mm512_maskz_loadu_ps(tail_mask16(q), src + i * ld + k) : _mm512_setzero_ps();
    transpose16x16(r);
    for (int64_t j = 0; j < q; ++j) _mm512_store_ps(dst + (k + j) * PackedWeight::kPanel, r[j]);
  }
}

// op(B)[p0 : p0 + kc, 0 : N] into panels of 32 columns, each kc x 32, zero past N.
void pack_b(bool tb, const float* B, int64_t ldb, int64_t p0, int64_t kc, int64_t N, float* dst) {
  constexpr int64_t kPanel = PackedWeight::kPanel;
  if (!tb) {  // op(B) = B: rows of B, 16 at a time, dealt out to the panels
    for (int64_t kb = 0; kb < kc; kb += 16)
      for (int64_t jb = 0; jb < N; jb += kPanel) {
        const __mmask16 m0 = tail_mask16(N - jb), m1 = tail_mask16(N - jb - 16);
        float* d = dst + jb * kc;
        for (int64_t k = kb; k < std::min(kc, kb + 16); ++k) {
          const float* src = B + (p0 + k) * ldb + jb;
          _mm512_store_ps(d + k * kPanel, _mm512_maskz_loadu_ps(m0, src));
          _mm512_store_ps(d + k * kPanel + 16, _mm512_maskz_loadu_ps(m1, src + 16));
        }
      }
    return;
  }
  for (int64_t jb = 0; jb < N; jb += kPanel) {  // op(B)(k, j) = B[j ldb + k]: 16 x 16 transposes
    const int64_t n = std::min(kPanel, N - jb);
    const float* src = B + jb * ldb + p0;
    pack_transposed(src, ldb, int(std::min<int64_t>(n, 16)), kc, dst + jb * kc);
    pack_transposed(n > 16 ? src + 16 * ldb : src, ldb, int(std::max<int64_t>(0, n - 16)), kc, dst + jb * kc + 16);
  }
}

// Rows [r0, r1) of C = A op(B) (accumulate: C += A op(B)) from the packed op(B) (np
// columns with the padding), in blocks of kBlockRows rows.
void blocked_rows(int64_t r0, int64_t r1, int64_t N, int64_t K, const float* A, int64_t lda, const float* bp,
                  int64_t np, bool accumulate, float* C, int64_t ldc) {
  const __m512 zero = _mm512_setzero_ps();
  // Each strip of A is first copied to a small buffer whose rows are kStripStride apart: A's
  // own rows are often a multiple of 4 KiB apart (K = 1024), which puts a strip's 12 rows in
  // the same L1 and L2 sets, where they evict each other and the panels.
  constexpr int64_t kStripStride = kBlockDepth + 16;
  alignas(64) float strip[12 * kStripStride];
  for (int64_t i0 = r0; i0 < r1; i0 += kBlockRows) {
    const int64_t mc = std::min(kBlockRows, r1 - i0);
    for (int64_t p0 = 0; p0 < K; p0 += kBlockDepth) {
      const int64_t kc = std::min(kBlockDepth, K - p0);
      const float* panels = bp + p0 * np;
      for (int64_t ib = 0; ib < mc; ib += 12) {
        const int rows = int(std::min<int64_t>(12, mc - ib));
        for (int r = 0; r < rows; ++r) {
          const float* src = A + (i0 + ib + r) * lda + p0;
          for (int64_t k = 0; k < kc; k += 16)
            _mm512_store_ps(strip + r * kStripStride + k, _mm512_maskz_loadu_ps(tail_mask16(kc - k), src + k));
        }
        for (int64_t jb = 0; jb < N; jb += PackedWeight::kPanel)
          packed_rows(rows, kc, strip, kStripStride, panels + jb * kc, nullptr, 0, accumulate || p0 > 0, zero, zero,
                      tail_mask16(N - jb), tail_mask16(N - jb - 16), C + (i0 + ib) * ldc + jb, ldc);
      }
    }
  }
}

// C = A op(B) (accumulate: C += A op(B)) through the blocked engine on nt threads (1: the
// calling thread alone). With several, the threads pack shares of op(B) into one buffer,
// then take the row blocks one at a time as they finish, so a core that runs slower for a
// while (this machine's do) does not hold the other up at the end. Which thread computes a
// block does not change its sums: the result is the same at any thread count.
void blocked_sgemm(bool tb, int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B,
                   int64_t ldb, bool accumulate, float* C, int64_t ldc, int nt) {
  struct Free {
    void operator()(float* p) const { std::free(p); }
  };
  // The packed op(B), 64-byte aligned, grown on demand and kept per calling thread across
  // calls (taken here, outside any parallel region of ours, so thread_local is the caller's).
  thread_local std::unique_ptr<float[], Free> packed;
  thread_local size_t capacity = 0;
  const int64_t np = (N + PackedWeight::kPanel - 1) / PackedWeight::kPanel * PackedWeight::kPanel;
  if (size_t(K * np) > capacity) {
    packed.reset(static_cast<float*>(std::aligned_alloc(64, size_t(K * np) * sizeof(float))));
    DIVA_CHECK(packed != nullptr, "gemm: out of memory for a packed operand of ", K * np, " floats");
    capacity = size_t(K * np);
  }
  float* bp = packed.get();
  const int64_t slices = (K + kBlockDepth - 1) / kBlockDepth, blocks = (M + kBlockRows - 1) / kBlockRows;
  if (nt <= 1) {
    for (int64_t p0 = 0; p0 < K; p0 += kBlockDepth) pack_b(tb, B, ldb, p0, std::min(kBlockDepth, K - p0), N, bp + p0 * np);
    blocked_rows(0, M, N, K, A, lda, bp, np, accumulate, C, ldc);
    return;
  }
#pragma omp parallel num_threads(nt)
  {
#pragma omp for schedule(static)
    for (int64_t q = 0; q < slices; ++q) {
      const int64_t p0 = q * kBlockDepth;
      pack_b(tb, B, ldb, p0, std::min(kBlockDepth, K - p0), N, bp + p0 * np);
    }  // the loop's implied barrier: all of op(B) is packed past this point
#pragma omp for schedule(dynamic, 1)
    for (int64_t b = 0; b < blocks; ++b)
      blocked_rows(b * kBlockRows, std::min(M, (b + 1) * kBlockRows), N, K, A, lda, bp, np, accumulate, C, ldc);
  }
}
#pragma GCC diagnostic pop
#endif

// Whether a product with M rows per thread takes the blocked engine: C = A op(B) or
// C += A op(B) (the forward, dX and accumulated products of training), with K and op(B)
// small enough that op(B) packed once fits in the L3 (at most 2048 x 1024) and rows
// enough to amortise the packing. bench_gemm (session 6 in bench/README.md): 1.05-1.09x
// our routes off at these shapes, 1 thread; the weight gradients (A transposed) measured
// slower in this engine and stay with the BLAS.
bool blocked_route(bool ta, int64_t M, int64_t N, int64_t K, float alpha, float beta) {
#ifdef DIVA_SMALL_GEMM
  return !ta && alpha == 1.0f && (beta == 0.0f || beta == 1.0f) && K > 0 && K <= 2048 && N <= 1024 &&
         M >= 4 * kBlockRows && g_large_routes.load(std::memory_order_relaxed);
#else
  (void)ta, (void)M, (void)N, (void)K, (void)alpha, (void)beta;
  return false;
#endif
}

// Rows (or columns) of C split across the threads, each block one single-threaded BLAS
// call (OpenBLAS's OpenMP build runs single-threaded inside our parallel region). At the
// training shapes this scales better than OpenBLAS's own partitioning. Products with a
// long inner dimension (the weight gradients G^T X: K = 7424 tokens against outputs of
// 256-1024) split K instead: each thread multiplies its share of the tokens into its own
// partial C (thread 0 into C itself), and the partials are then added, row blocks in
// parallel. Splitting C there would make every thread pack the whole 7424-row operand.
void split_sgemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                 int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc,
                 int nt) {
  const int64_t unit = 16;  // block edges on whole SIMD widths
  if (K >= 4 * std::max(M, N)) {
    // The caller's partial buffers, reused across calls (no page faults per call); the
    // reference is taken here, outside the region, where thread_local means the caller.
    thread_local std::vector<std::vector<float>> buffers;
    std::vector<std::vector<float>>& partial = buffers;
    if (partial.size() < size_t(nt)) partial.resize(size_t(nt));
    for (int t = 1; t < nt; ++t)
      if (partial[size_t(t)].size() < size_t(M * N)) partial[size_t(t)].resize(size_t(M * N));
#pragma omp parallel num_threads(nt)
    {
      const int t = omp_get_thread_num(), n = omp_get_num_threads();
      const int64_t units = (K + unit - 1) / unit;
      const int64_t k0 = std::min(K, units * t / n * unit), k1 = std::min(K, units * (t + 1) / n * unit);
      const float* a = ta ? A + k0 * lda : A + k0;
      const float* b = tb ? B + k0 : B + k0 * ldb;
      if (t == 0) {
        blas_sgemm(ta, tb, M, N, k1 - k0, alpha, a, lda, b, ldb, beta, C, ldc);
      } else if (k1 > k0) {
        blas_sgemm(ta, tb, M, N, k1 - k0, alpha, a, lda, b, ldb, 0.0f, partial[size_t(t)].data(), N);
      } else {
        std::fill(partial[size_t(t)].begin(), partial[size_t(t)].begin() + M * N, 0.0f);
      }
#pragma omp barrier
      const int64_t r0 = M * t / n, r1 = M * (t + 1) / n;
      for (int u = 1; u < n; ++u) {
        const float* p = partial[size_t(u)].data();
        for (int64_t i = r0; i < r1; ++i)
          for (int64_t j = 0; j < N; ++j) C[i * ldc + j] += p[i * N + j];
      }
    }
    return;
  }
  const bool by_rows = M >= N;
  const int64_t total = by_rows ? M : N;
#pragma omp parallel num_threads(nt)
  {
    const int t = omp_get_thread_num(), n = omp_get_num_threads();
    const int64_t units = (total + unit - 1) / unit;
    const int64_t u0 = units * t / n, u1 = units * (t + 1) / n;
    const int64_t s = std::min(total, u0 * unit), e = std::min(total, u1 * unit);
    if (e > s) {
      if (by_rows)
        blas_sgemm(ta, tb, e - s, N, K, alpha, ta ? A + s : A + s * lda, lda, B, ldb, beta,
                   C + s * ldc, ldc);
      else
        blas_sgemm(ta, tb, M, e - s, K, alpha, A, lda, tb ? B + s * ldb : B + s, ldb, beta, C + s,
                   ldc);
    }
  }
}

// C = alpha A^T B + beta C with C much wider than tall (M rows, N >= 2M columns): the
// weight gradient G^T X of a Linear that narrows (linear2: 256 x 1024 over 7424 tokens).
// The BLAS is slower at few rows (at 1 and 2 threads, ~70 % of peak against ~77 % for the
// same product transposed), so this computes T = B^T A (N x M, the same flags) into a
// scratch and writes C from T's transpose in 32 x 32 tiles.
void transposed_sgemm(int64_t M, int64_t N, int64_t K, float alpha, const float* A, int64_t lda, const float* B,
                      int64_t ldb, float beta, float* C, int64_t ldc) {
  thread_local std::vector<float> scratch;  // per calling thread, kept across calls
  std::vector<float>& T = scratch;
  if (T.size() < size_t(M * N)) T.resize(size_t(M * N));
  gemm(true, false, N, M, K, alpha, B, ldb, A, lda, 0.0f, T.data(), M);  // N >= 2M: not this route again
  const float* t = T.data();
  constexpr int64_t kTile = 32;
  const int64_t tiles = (M + kTile - 1) / kTile;
  const bool par = !omp_in_parallel() && omp_get_max_threads() > 1 && M * N >= (int64_t(1) << 16);
#pragma omp parallel for schedule(static) if (par)
  for (int64_t ib = 0; ib < tiles; ++ib)
    for (int64_t j0 = 0; j0 < N; j0 += kTile)
      for (int64_t i = ib * kTile; i < std::min(M, (ib + 1) * kTile); ++i) {
        float* c = C + i * ldc;
        const int64_t j1 = std::min(N, j0 + kTile);
        if (beta == 0.0f)
          for (int64_t j = j0; j < j1; ++j) c[j] = t[j * M + i];
        else
          for (int64_t j = j0; j < j1; ++j) c[j] = t[j * M + i] + beta * c[j];
      }
}
}  // namespace

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
          int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  check_dims(M, N, K);
  if (M == 0 || N == 0) return;
#ifdef DIVA_SMALL_GEMM
  if (!ta && tb && M <= kSmallGemmRows && K > 0 && g_small_gemm.load(std::memory_order_relaxed)) {
    small_gemm_nt(M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
#endif
  if (ta && !tb && N >= 2 * M && M * N * K >= kParallelWork && g_large_routes.load(std::memory_order_relaxed)) {
    transposed_sgemm(M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
  const int nt = omp_in_parallel() ? 1 : omp_get_max_threads();
  const bool threaded = nt > 1 && M * N * K >= kParallelWork * nt;
#ifdef DIVA_SMALL_GEMM
  if (const int bt = threaded ? nt : 1; blocked_route(ta, M / bt, N, K, alpha, beta)) {
    blocked_sgemm(tb, M, N, K, A, lda, B, ldb, beta != 0.0f, C, ldc, bt);
    return;
  }
#endif
  if (threaded && std::max(M, N) >= 64 * nt)
    split_sgemm(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc, nt);
  else
    blas_sgemm(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}

void gemm_blocked(bool tb, int64_t M, int64_t N, int64_t K, const float* A, int64_t lda, const float* B, int64_t ldb,
                  bool accumulate, float* C, int64_t ldc) {
  check_dims(M, N, K);
  DIVA_CHECK(small_gemm_available(), "gemm_blocked: compiled without AVX-512");
  DIVA_CHECK(K > 0, "gemm_blocked: K=", K, "; the engine needs K >= 1");
  if (M == 0 || N == 0) return;
#ifdef DIVA_SMALL_GEMM
  blocked_sgemm(tb, M, N, K, A, lda, B, ldb, accumulate, C, ldc, 1);
#else
  (void)tb, (void)A, (void)lda, (void)B, (void)ldb, (void)accumulate, (void)C, (void)ldc;
#endif
}

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, double alpha, const double* A,
          int64_t lda, const double* B, int64_t ldb, double beta, double* C, int64_t ldc) {
  check_dims(M, N, K);
  if (M == 0 || N == 0) return;
  cblas_dgemm(CblasRowMajor, ta ? CblasTrans : CblasNoTrans, tb ? CblasTrans : CblasNoTrans,
              int(M), int(N), int(K), alpha, A, int(lda), B, int(ldb), beta, C, int(ldc));
}

bool small_gemm_available() {
#ifdef DIVA_SMALL_GEMM
  return true;
#else
  return false;
#endif
}

void set_small_gemm_enabled(bool on) { g_small_gemm.store(on); }
void set_large_gemm_routes_enabled(bool on) { g_large_routes.store(on); }
bool small_gemm_enabled() { return small_gemm_available() && g_small_gemm.load(std::memory_order_relaxed); }

PackedWeight::PackedWeight(const float* W, int64_t n, int64_t k, int64_t ldw, int64_t taps) : N(n), K(k) {
  DIVA_CHECK(N > 0 && K > 0 && ldw >= K && taps >= 1 && K % taps == 0, "PackedWeight: bad shape N=", N, " K=", K,
             " ldw=", ldw, " taps=", taps);
  const int64_t channels = K / taps;  // column kk = tap * channels + c reads W[j][c * taps + tap]
  const size_t count = size_t(panels() * kPanel * K);
  float* p = static_cast<float*>(std::aligned_alloc(64, (count * sizeof(float) + 63) / 64 * 64));
  DIVA_CHECK(p != nullptr, "PackedWeight: out of memory for ", count, " floats");
  data_.reset(p);
  for (int64_t q = 0; q < panels(); ++q)
    for (int64_t c = 0; c < kPanel; ++c) {
      const int64_t j = q * kPanel + c;
      float* dst = p + q * kPanel * K + c;
      for (int64_t kk = 0; kk < K; ++kk)
        dst[kk * kPanel] = j < N ? W[j * ldw + (kk % channels) * taps + kk / channels] : 0.0f;
    }
}

std::shared_ptr<const PackedWeight> PackedWeight::followed_by() const {
  std::lock_guard<std::mutex> lk(mu_);
  return followed_by_.lock();
}

void PackedWeight::set_followed_by(const std::shared_ptr<const PackedWeight>& next) const {
  std::lock_guard<std::mutex> lk(mu_);
  followed_by_ = next;
}

void gemm_packed(int64_t M, const float* A, int64_t lda, const PackedWeight& W, const float* bias, float* C,
                 int64_t ldc, const int64_t* k0, const int64_t* k1, const PackedWeight* then) {
  check_dims(M, W.N, W.K);
  DIVA_CHECK(M <= kSmallGemmRows, "gemm_packed: ", M, " rows; the packed product takes at most ", kSmallGemmRows);
  if (M == 0) return;
#ifdef DIVA_SMALL_GEMM
  gemm_packed_avx512(M, A, lda, W, bias, C, ldc, k0, k1, then);
#else
  (void)then;
  // Portable form of the same sums: bias, then the products in ascending k.
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < W.N; ++j) {
      const float* P = W.data() + (j / PackedWeight::kPanel) * PackedWeight::kPanel * W.K + j % PackedWeight::kPanel;
      float acc = bias ? bias[j] : 0.0f;
      const int64_t s = k0 ? std::max<int64_t>(0, k0[i]) : 0, e = k1 ? std::min(W.K, k1[i]) : W.K;
      for (int64_t k = s; k < e; ++k) acc = std::fma(A[i * lda + k], P[k * PackedWeight::kPanel], acc);
      C[i * ldc + j] = acc;
    }
#endif
}

void set_num_threads(int n) {
  if (n <= 0) return;
  omp_set_num_threads(n);
  openblas_set_num_threads(n);
}

int num_threads() { return omp_get_max_threads(); }

std::string blas_info() {
  std::string s = openblas_get_config();
  s += ", core ";
  s += openblas_get_corename();
  s += ", " + std::to_string(openblas_get_num_threads()) + " threads";
  if (!small_gemm_available()) s += ", no AVX-512 small-product kernel (all products through the BLAS)";
  if (const char* ct = std::getenv("OPENBLAS_CORETYPE")) {
    s += " (OPENBLAS_CORETYPE=";
    s += ct;
    s += " set in the environment";
    if (__builtin_cpu_supports("avx512f")) s += "; this CPU has AVX-512, unset it for full speed";
    s += ")";
  }
  return s;
}

}  // namespace diva::nn
