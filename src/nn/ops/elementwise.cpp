// Elementwise ops: forward kernels and their backward, side by side.
#include "nn/ops/elementwise.h"

#include <algorithm>
#include <cmath>
#include <type_traits>

#include "nn/kernels/kernels.h"
#include "nn/ops/kernel_util.h"
#include "nn/ops/reduce.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op) {
  const int r = std::max(a.size(), b.size());
  Shape out;
  for (int k = 0; k < r; ++k) {
    const int ka = k - (r - a.size()), kb = k - (r - b.size());
    const int64_t da = ka >= 0 ? a[ka] : 1, db = kb >= 0 ? b[kb] : 1;
    DIVA_CHECK(da == db || da == 1 || db == 1, op, ": shapes ", a, " and ", b,
               " do not broadcast (dim ", k, ": ", da, " vs ", db, ")");
    out.push_back(da == 1 ? db : da);
  }
  return out;
}

namespace {

// out[i] = f(a[i'], b[i'']) over the broadcast shape `os`. The last dim is the inner loop.
template <class T, class F>
void binary_kernel(const Tensor& a, const Tensor& b, Tensor& out, F f) {
  const Shape& os = out.shape();
  const T* pa = a.data<T>();
  const T* pb = b.data<T>();
  T* po = out.data<T>();
  const int64_t n = os.numel();
  if (n == 0) return;
  if (a.shape() == os && b.shape() == os) {
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) po[i] = f(pa[i], pb[i]);
    return;
  }
  if (b.numel() == 1 && a.shape() == os) {
    const T s = pb[0];
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) po[i] = f(pa[i], s);
    return;
  }
  const int r = os.size();
  int64_t sa[Shape::kMaxDims], sb[Shape::kMaxDims];
  detail::broadcast_strides(a.shape(), os, sa);
  detail::broadcast_strides(b.shape(), os, sb);
  const int64_t inner = r ? os[r - 1] : 1;
  const int64_t rows = n / inner;
  const int64_t ia = r ? sa[r - 1] : 0, ib = r ? sb[r - 1] : 0;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
  for (int64_t row = 0; row < rows; ++row) {
    int64_t rem = row, oa = 0, ob = 0;
    for (int k = r - 2; k >= 0; --k) {
      const int64_t idx = rem % os[k];
      rem /= os[k];
      oa += idx * sa[k];
      ob += idx * sb[k];
    }
    T* dst = po + row * inner;
    for (int64_t j = 0; j < inner; ++j) dst[j] = f(pa[oa + j * ia], pb[ob + j * ib]);
  }
}

template <class F>
Tensor binary(const char* op, const Tensor& a, const Tensor& b, F f) {
  check_same_dtype(op, a, b);
  Tensor out = Tensor::empty(broadcast_shapes(a.shape(), b.shape(), op), a.dtype());
  dispatch(a.dtype(), [&](auto z) {
    using T = decltype(z);
    binary_kernel<T>(a, b, out, [&](T x, T y) { return f(x, y); });
  });
  return out;
}

// y = f(x); backward gx = g * df(x, y). vf, where given: f over a float array (a kernel
// of the active table, nn/kernels), used for float tensors in chunks split over threads.
struct NoVector {};
template <class F, class DF, class VF = NoVector>
Tensor unary(const char* op, const Tensor& a, F f, DF df, VF vf = {}) {
  Tensor out = Tensor::empty(a.shape(), a.dtype());
  const int64_t n = a.numel();
  dispatch(a.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* x = a.data<T>();
    T* y = out.data<T>();
    if constexpr (std::is_same_v<T, float> && !std::is_same_v<VF, NoVector>) {
      constexpr int64_t kChunk = 4096;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
      for (int64_t i = 0; i < n; i += kChunk) vf(x + i, y + i, std::min(kChunk, n - i));
      return;
    }
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) y[i] = f(x[i]);
  });
  Tape& tape = Tape::current();
  if (tape.wants({&a})) {
    Tensor y = out;
    tape.record(op, {&a}, out, [a, y, df](BackwardCtx& c) {
      const Tensor& g = c.grad_out();
      Tensor gx = Tensor::empty(a.shape(), a.dtype());
      const int64_t n = a.numel();
      dispatch(a.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* x = a.data<T>();
        const T* yy = y.data<T>();
        const T* gg = g.data<T>();
        T* o = gx.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
        for (int64_t i = 0; i < n; ++i) o[i] = gg[i] * df(x[i], yy[i]);
      });
      c.add(0, gx);
    });
  }
  return out;
}

}  // namespace

// a, b: broadcastable; out: broadcast shape.
Tensor add(const Tensor& a, const Tensor& b) {
  Tensor out = binary("add", a, b, [](auto x, auto y) { return x + y; });
  Tape::current().record("add", {&a, &b}, out, [sa = a.shape(), sb = b.shape()](BackwardCtx& c) {
    if (c.needs(0)) c.add(0, sum_to(c.grad_out(), sa));
    if (c.needs(1)) c.add(1, sum_to(c.grad_out(), sb));
  });
  return out;
}

Tensor sub(const Tensor& a, const Tensor& b) {
  Tensor out = binary("sub", a, b, [](auto x, auto y) { return x - y; });
  Tape::current().record("sub", {&a, &b}, out, [sa = a.shape(), sb = b.shape()](BackwardCtx& c) {
    if (c.needs(0)) c.add(0, sum_to(c.grad_out(), sa));
    if (c.needs(1)) c.add(1, neg(sum_to(c.grad_out(), sb)));
  });
  return out;
}

Tensor mul(const Tensor& a, const Tensor& b) {
  Tensor out = binary("mul", a, b, [](auto x, auto y) { return x * y; });
  Tape& tape = Tape::current();
  if (tape.wants({&a, &b})) {
    tape.record("mul", {&a, &b}, out, [a, b](BackwardCtx& c) {
      if (c.needs(0)) c.add(0, sum_to(mul(c.grad_out(), b), a.shape()));
      if (c.needs(1)) c.add(1, sum_to(mul(c.grad_out(), a), b.shape()));
    });
  }
  return out;
}

Tensor div(const Tensor& a, const Tensor& b) {
  Tensor out = binary("div", a, b, [](auto x, auto y) { return x / y; });
  Tape& tape = Tape::current();
  if (tape.wants({&a, &b})) {
    tape.record("div", {&a, &b}, out, [a, b, out](BackwardCtx& c) {
      if (c.needs(0)) c.add(0, sum_to(div(c.grad_out(), b), a.shape()));
      // d(a/b)/db = -(a/b)/b
      if (c.needs(1)) c.add(1, sum_to(neg(div(mul(c.grad_out(), out), b)), b.shape()));
    });
  }
  return out;
}

Tensor add_scalar(const Tensor& a, double s) {
  return unary("add_scalar", a, [s](auto x) { return x + decltype(x)(s); },
               [](auto x, auto) { return decltype(x)(1); });
}

Tensor mul_scalar(const Tensor& a, double s) {
  return unary("mul_scalar", a, [s](auto x) { return x * decltype(x)(s); },
               [s](auto x, auto) { return decltype(x)(s); });
}

Tensor neg(const Tensor& a) {
  return unary("neg", a, [](auto x) { return -x; }, [](auto x, auto) { return decltype(x)(-1); });
}

Tensor exp(const Tensor& a) {
  return unary("exp", a, [](auto x) { return std::exp(x); }, [](auto, auto y) { return y; });
}

Tensor log(const Tensor& a) {
  return unary("log", a, [](auto x) { return std::log(x); },
               [](auto x, auto) { return decltype(x)(1) / x; });
}

Tensor sqrt(const Tensor& a) {
  return unary("sqrt", a, [](auto x) { return std::sqrt(x); },
               [](auto, auto y) { return decltype(y)(0.5) / y; });
}

Tensor abs(const Tensor& a) {
  return unary("abs", a, [](auto x) { return std::abs(x); }, [](auto x, auto) {
    using T = decltype(x);
    return x > T(0) ? T(1) : (x < T(0) ? T(-1) : T(0));
  });
}

Tensor square(const Tensor& a) {
  return unary("square", a, [](auto x) { return x * x; },
               [](auto x, auto) { return decltype(x)(2) * x; });
}

Tensor tanh(const Tensor& a) {
  auto f = [](auto x) { return std::tanh(x); };
  auto df = [](auto, auto y) { return decltype(y)(1) - y * y; };
  return unary("tanh", a, f, df, [](const float* x, float* y, int64_t n) { kernels::active().tanh(x, y, n); });
}

Tensor sigmoid(const Tensor& a) {
  return unary("sigmoid", a,
               [](auto x) {
                 using T = decltype(x);
                 // Stable for large |x|: never exponentiates a large positive number.
                 if (x >= T(0)) return T(1) / (T(1) + std::exp(-x));
                 const T e = std::exp(x);
                 return e / (T(1) + e);
               },
               [](auto, auto y) { return y * (decltype(y)(1) - y); });
}

Tensor relu(const Tensor& a) {
  return unary("relu", a, [](auto x) { return x > decltype(x)(0) ? x : decltype(x)(0); },
               [](auto x, auto) { return x > decltype(x)(0) ? decltype(x)(1) : decltype(x)(0); });
}

Tensor gelu(const Tensor& a) {
  return unary("gelu", a,
               [](auto x) {
                 using T = decltype(x);
                 return T(0.5) * x * (T(1) + std::erf(x * T(M_SQRT1_2)));
               },
               [](auto x, auto) {
                 using T = decltype(x);
                 const T cdf = T(0.5) * (T(1) + std::erf(x * T(M_SQRT1_2)));
                 const T pdf = std::exp(T(-0.5) * x * x) * T(0.5 * M_2_SQRTPI * M_SQRT1_2);
                 return cdf + x * pdf;
               });
}

Tensor clamp(const Tensor& a, double lo, double hi) {
  DIVA_CHECK(lo <= hi, "clamp: lo ", lo, " > hi ", hi);
  return unary("clamp", a,
               [lo, hi](auto x) {
                 using T = decltype(x);
                 return x < T(lo) ? T(lo) : (x > T(hi) ? T(hi) : x);
               },
               [lo, hi](auto x, auto) {
                 using T = decltype(x);
                 return x >= T(lo) && x <= T(hi) ? T(1) : T(0);
               });
}

void add_(Tensor& dst, const Tensor& src) { axpy_(dst, 1.0, src); }

void axpy_(Tensor& dst, double alpha, const Tensor& src) {
  DIVA_CHECK(dst.shape() == src.shape(), "add_: shape ", src.shape(), " into ", dst.shape());
  check_same_dtype("add_", dst, src);
  const int64_t n = dst.numel();
  dispatch(dst.dtype(), [&](auto z) {
    using T = decltype(z);
    T* d = dst.data<T>();
    const T* s = src.data<T>();
    const T al = T(alpha);
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) d[i] += al * s[i];
  });
}

}  // namespace diva::nn::ops
