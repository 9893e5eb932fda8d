// Reductions. Summation order is fixed for a given shape and thread count, so results
// are deterministic.
#include "nn/ops/reduce.h"

#include <algorithm>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/ops/shape.h"
#include "nn/tape.h"

namespace diva::nn::ops {

namespace {

// out (shape `to`, broadcastable to g's shape) = sum of g over the broadcast dims.
template <class T>
void sum_to_kernel(const Tensor& g, Tensor& out) {
  const Shape& gs = g.shape();
  const Shape& os = out.shape();
  const T* pg = g.data<T>();
  T* po = out.data<T>();
  const int64_t n = gs.numel(), on = os.numel();
  std::fill(po, po + on, T(0));
  if (n == 0) return;
  const int r = gs.size();
  int64_t so[Shape::kMaxDims];
  detail::broadcast_strides(os, gs, so);
  // Fast path: out is a trailing block repeated over leading rows (bias-like).
  bool trailing = true;
  for (int k = 0, lead = 1; k < r; ++k) {
    if (so[k] == 0 && !lead) trailing = false;
    if (so[k] != 0) lead = 0;
  }
  if (trailing && on > 0) {
    const int64_t rows = n / on;
    for (int64_t row = 0; row < rows; ++row) {
      const T* src = pg + row * on;
      for (int64_t j = 0; j < on; ++j) po[j] += src[j];
    }
    return;
  }
  const int64_t inner = gs[r - 1], rows = n / inner, is = so[r - 1];
  for (int64_t row = 0; row < rows; ++row) {
    int64_t rem = row, oo = 0;
    for (int k = r - 2; k >= 0; --k) {
      oo += (rem % gs[k]) * so[k];
      rem /= gs[k];
    }
    const T* src = pg + row * inner;
    if (is == 0) {
      T acc = 0;
      for (int64_t j = 0; j < inner; ++j) acc += src[j];
      po[oo] += acc;
    } else {
      for (int64_t j = 0; j < inner; ++j) po[oo + j] += src[j];
    }
  }
}

template <class T>
void broadcast_kernel(const Tensor& a, Tensor& out) {
  const Shape& os = out.shape();
  const T* pa = a.data<T>();
  T* po = out.data<T>();
  const int64_t n = os.numel();
  if (n == 0) return;
  const int r = os.size();
  int64_t sa[Shape::kMaxDims];
  detail::broadcast_strides(a.shape(), os, sa);
  const int64_t inner = r ? os[r - 1] : 1, rows = n / inner, is = r ? sa[r - 1] : 0;
#pragma omp parallel for schedule(static) if (n > detail::kParallelElems)
  for (int64_t row = 0; row < rows; ++row) {
    int64_t rem = row, oa = 0;
    for (int k = r - 2; k >= 0; --k) {
      oa += (rem % os[k]) * sa[k];
      rem /= os[k];
    }
    T* dst = po + row * inner;
    for (int64_t j = 0; j < inner; ++j) dst[j] = pa[oa + j * is];
  }
}

Shape reduced_shape(const Shape& s, const std::vector<int>& dims, bool keepdim,
                    std::vector<bool>& reduce, const char* op) {
  reduce.assign(s.size(), false);
  for (int d : dims) {
    const int k = normalize_dim(d, s.size(), op);
    DIVA_CHECK(!reduce[k], op, ": dim ", d, " given twice for shape ", s);
    reduce[k] = true;
  }
  Shape out;
  for (int k = 0; k < s.size(); ++k) {
    if (!reduce[k]) out.push_back(s[k]);
    else if (keepdim) out.push_back(1);
  }
  return out;
}

}  // namespace

// g: any shape broadcast from `shape`; out: `shape`.
Tensor sum_to(const Tensor& g, const Shape& shape) {
  if (g.shape() == shape) return g;
  // Validate that `shape` broadcasts to g's shape.
  DIVA_CHECK(broadcast_shapes(shape, g.shape(), "sum_to") == g.shape(), "sum_to: ", shape,
             " does not broadcast to ", g.shape());
  Tensor out = Tensor::empty(shape, g.dtype());
  dispatch(g.dtype(), [&](auto z) { sum_to_kernel<decltype(z)>(g, out); });
  Tape::current().record("sum_to", {&g}, out, [gs = g.shape()](BackwardCtx& c) {
    c.add(0, broadcast_to(c.grad_out(), gs));
  });
  return out;
}

// a: broadcastable to shape; out: shape.
Tensor broadcast_to(const Tensor& a, const Shape& shape) {
  DIVA_CHECK(broadcast_shapes(a.shape(), shape, "broadcast_to") == shape, "broadcast_to: ",
             a.shape(), " does not broadcast to ", shape);
  if (a.shape() == shape) return a;
  Tensor out = Tensor::empty(shape, a.dtype());
  dispatch(a.dtype(), [&](auto z) { broadcast_kernel<decltype(z)>(a, out); });
  Tape::current().record("broadcast_to", {&a}, out, [as = a.shape()](BackwardCtx& c) {
    c.add(0, sum_to(c.grad_out(), as));
  });
  return out;
}

// a: any; out: (). Accumulates in double so long float sums keep their precision.
Tensor sum(const Tensor& a) {
  Tensor out = Tensor::empty(Shape{}, a.dtype());
  dispatch(a.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* p = a.data<T>();
    const int64_t n = a.numel();
    double acc = 0;
    for (int64_t i = 0; i < n; ++i) acc += double(p[i]);
    out.data<T>()[0] = T(acc);
  });
  Tape::current().record("sum", {&a}, out, [as = a.shape()](BackwardCtx& c) {
    c.add(0, broadcast_to(c.grad_out(), as));
  });
  return out;
}

Tensor mean(const Tensor& a) {
  DIVA_CHECK(a.numel() > 0, "mean: empty tensor ", a.shape());
  return mul_scalar(sum(a), 1.0 / double(a.numel()));
}

// a: any; out: a's shape without (or with size-1) `dims`.
Tensor sum(const Tensor& a, const std::vector<int>& dims, bool keepdim) {
  std::vector<bool> reduce;
  const Shape out_shape = reduced_shape(a.shape(), dims, keepdim, reduce, "sum");
  Shape kept;  // same rank as a, 1 along reduced dims
  for (int k = 0; k < a.dim(); ++k) kept.push_back(reduce[k] ? 1 : a.shape()[k]);
  Tensor s = sum_to(a, kept);
  return keepdim ? s : reshape_as(s, out_shape);
}

Tensor mean(const Tensor& a, const std::vector<int>& dims, bool keepdim) {
  std::vector<bool> reduce;
  reduced_shape(a.shape(), dims, keepdim, reduce, "mean");
  int64_t count = 1;
  for (int k = 0; k < a.dim(); ++k)
    if (reduce[k]) count *= a.shape()[k];
  DIVA_CHECK(count > 0, "mean: reducing over an empty extent of ", a.shape());
  return mul_scalar(sum(a, dims, keepdim), 1.0 / double(count));
}

}  // namespace diva::nn::ops
