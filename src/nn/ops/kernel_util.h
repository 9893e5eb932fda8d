#pragma once
// Internal helpers shared by the op families: broadcast strides, threading thresholds,
// the scalar softmax row, and (with AVX-512) tail masks, e^x and tanh for 16 floats.
#include <cmath>
#include <cstdint>
#include <limits>

#include "nn/tensor.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace diva::nn::ops::detail {

// Element counts above which a loop is split over OpenMP threads. Below it the fork
// costs more than the work.
constexpr int64_t kParallelElems = 1 << 15;

// Strides (in elements) of a contiguous tensor of shape `in` read as if broadcast to
// `out` (right-aligned; 0 along broadcast dims). `strides` has out.size() entries.
inline void broadcast_strides(const Shape& in, const Shape& out, int64_t* strides) {
  const int r = out.size(), ri = in.size();
  int64_t st = 1;
  for (int k = r - 1; k >= 0; --k) {
    const int ki = k - (r - ri);
    if (ki < 0) {
      strides[k] = 0;
      continue;
    }
    strides[k] = in[ki] == 1 && out[k] != 1 ? 0 : st;
    st *= in[ki];
  }
}

// Contiguous row-major strides of a shape.
inline void contiguous_strides(const Shape& s, int64_t* strides) {
  int64_t st = 1;
  for (int k = s.size() - 1; k >= 0; --k) {
    strides[k] = st;
    st *= s[k];
  }
}

// Softmax of one row in place: y = exp(y - max y) / sum. A row whose maximum is -inf
// (every entry masked) becomes zeros. The scalar row kernel of softmax and attention.
template <class T>
inline void softmax_row(T* y, int64_t N) {
  const T ninf = -std::numeric_limits<T>::infinity();
  T m = ninf;
  for (int64_t j = 0; j < N; ++j) m = y[j] > m ? y[j] : m;
  if (m == ninf) {
    for (int64_t j = 0; j < N; ++j) y[j] = T(0);
    return;
  }
  T s = 0;
  for (int64_t j = 0; j < N; ++j) {
    y[j] = std::exp(y[j] - m);
    s += y[j];
  }
  const T inv = T(1) / s;
  for (int64_t j = 0; j < N; ++j) y[j] *= inv;
}

#if defined(__AVX512F__)
// GCC 12 flags its own _mm512_undefined_ps() idiom inside the AVX-512 intrinsics once they
// are inlined: a false positive in the compiler's header.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// The first n of 16 lanes (none for n <= 0, all for n >= 16): the mask of a loop's tail.
inline __mmask16 tail_mask16(int64_t n) { return __mmask16(n >= 16 ? 0xFFFF : n <= 0 ? 0 : (1u << n) - 1); }

// e^x for 16 floats with x <= 0 (softmax: scores minus their row maximum; tanh: -2|x|),
// within ~2 ulp: x = n ln 2 + r with |r| <= ln 2 / 2, a degree-6 polynomial for e^r (the
// classic Cephes expf coefficients), scaled by 2^n. Below -88.38 the result is the
// smallest normal or 0.
inline __m512 exp16(__m512 x) {
  x = _mm512_max_ps(x, _mm512_set1_ps(-88.3762626647949f));
  const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693359375f), x);
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.12194440e-4f), r);
  __m512 y = _mm512_set1_ps(1.9875691500e-4f);
  y = _mm512_fmadd_ps(y, r, _mm512_set1_ps(1.3981999507e-3f));
  y = _mm512_fmadd_ps(y, r, _mm512_set1_ps(8.3334519073e-3f));
  y = _mm512_fmadd_ps(y, r, _mm512_set1_ps(4.1665795894e-2f));
  y = _mm512_fmadd_ps(y, r, _mm512_set1_ps(1.6666665459e-1f));
  y = _mm512_fmadd_ps(y, r, _mm512_set1_ps(5.0000001201e-1f));
  y = _mm512_fmadd_ps(_mm512_mul_ps(y, r), r, _mm512_add_ps(r, _mm512_set1_ps(1.0f)));
  return _mm512_scalef_ps(y, n);
}

// tanh of 16 floats, within a few ulp (Cephes tanhf's split): for |x| < 0.625 the odd
// polynomial x + x^3 P(x^2); above, (1 - e) / (1 + e) with e = e^(-2|x|) <= 0.29, which
// has no cancellation and tends to 1 without overflow. The sign is x's; NaN stays NaN.
inline __m512 tanh16(__m512 x) {
  const __m512 sign = _mm512_castsi512_ps(_mm512_and_si512(_mm512_castps_si512(x), _mm512_set1_epi32(int(0x80000000u))));
  const __m512 ax = _mm512_abs_ps(x);
  const __m512 e = exp16(_mm512_mul_ps(ax, _mm512_set1_ps(-2.0f)));
  const __m512 big = _mm512_div_ps(_mm512_sub_ps(_mm512_set1_ps(1.0f), e), _mm512_add_ps(_mm512_set1_ps(1.0f), e));
  const __m512 z = _mm512_mul_ps(x, x);
  __m512 p = _mm512_set1_ps(-5.70498872745e-3f);
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(2.06390887954e-2f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(-5.37397155531e-2f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(1.33314422036e-1f));
  p = _mm512_fmadd_ps(p, z, _mm512_set1_ps(-3.33332819422e-1f));
  const __m512 small = _mm512_fmadd_ps(_mm512_mul_ps(p, z), ax, ax);
  const __mmask16 is_big = _mm512_cmp_ps_mask(ax, _mm512_set1_ps(0.625f), _CMP_GE_OQ);
  // |tanh x| from either branch, then x's sign (so tanh(-0) = -0). NaN: the comparison is
  // false, and the polynomial keeps the NaN.
  return _mm512_or_ps(_mm512_mask_blend_ps(is_big, small, big), sign);
}
#pragma GCC diagnostic pop
#endif

}  // namespace diva::nn::ops::detail
