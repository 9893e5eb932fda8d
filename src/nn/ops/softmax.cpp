// Softmax family. Rows are independent, so every kernel is a loop over rows (split over
// OpenMP threads when large) with a short, sequential inner loop: results do not depend
// on the thread count.
//
// Shapes: rows = product of the leading dims, N = the last dim.
#include "nn/ops/softmax.h"

#include <cmath>
#include <limits>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/ops/reduce.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {

// Where row `row` of the mask starts, and its stride along the last dim, for a mask
// broadcast to x's shape `xs`. `ms` are the mask's broadcast strides (detail::).
inline int64_t mask_row_offset(const Shape& xs, const int64_t* ms, int64_t row) {
  int64_t rem = row, off = 0;
  for (int k = xs.size() - 2; k >= 0; --k) {
    off += (rem % xs[k]) * ms[k];
    rem /= xs[k];
  }
  return off;
}

// x: (rows, N); mask: broadcast to (rows, N) or null; y: (rows, N).
// y = exp(v - max v) / sum, v = x + mask. A row with max v = -inf is all zeros.
template <class T>
void softmax_forward(const Tensor& x, const Tensor* mask, Tensor& y) {
  const Shape& xs = x.shape();
  const int64_t n = xs.numel();
  if (n == 0) return;
  const int64_t N = xs[xs.size() - 1], rows = n / N;
  const T* px = x.data<T>();
  T* py = y.data<T>();
  const T* pm = mask ? mask->data<T>() : nullptr;
  int64_t ms[Shape::kMaxDims] = {};
  if (mask) detail::broadcast_strides(mask->shape(), xs, ms);
  const int64_t mstep = mask ? ms[xs.size() - 1] : 0;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
  for (int64_t r = 0; r < rows; ++r) {
    const T* xr = px + r * N;
    T* yr = py + r * N;
    // The masked logits are staged in y so the mask is read once.
    if (pm) {
      const T* mr = pm + mask_row_offset(xs, ms, r);
      for (int64_t j = 0; j < N; ++j) yr[j] = xr[j] + mr[j * mstep];
    } else {
      for (int64_t j = 0; j < N; ++j) yr[j] = xr[j];
    }
    detail::softmax_row(yr, N);
  }
}

// y, g: (rows, N); gx: (rows, N) = y * (g - sum_j g_j y_j).
template <class T>
void softmax_backward(const Tensor& y, const Tensor& g, Tensor& gx) {
  const int64_t n = y.numel();
  if (n == 0) return;
  const int64_t N = y.shape()[y.dim() - 1], rows = n / N;
  const T* py = y.data<T>();
  const T* pg = g.data<T>();
  T* po = gx.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
  for (int64_t r = 0; r < rows; ++r) {
    const T* yr = py + r * N;
    const T* gr = pg + r * N;
    T* o = po + r * N;
    T dot = 0;
    for (int64_t j = 0; j < N; ++j) dot += gr[j] * yr[j];
    for (int64_t j = 0; j < N; ++j) o[j] = yr[j] * (gr[j] - dot);
  }
}

Tensor softmax_impl(const char* op, const Tensor& x, const Tensor* mask) {
  DIVA_CHECK(x.dim() >= 1, op, ": input must have at least 1 dim, got ", x.shape());
  if (mask) {
    check_same_dtype(op, x, *mask);
    DIVA_CHECK(broadcast_shapes(mask->shape(), x.shape(), op) == x.shape(), op, ": mask ",
               mask->shape(), " does not broadcast to the input ", x.shape());
  }
  Tensor y = Tensor::empty(x.shape(), x.dtype());
  dispatch(x.dtype(), [&](auto z) { softmax_forward<decltype(z)>(x, mask, y); });
  Tape& tape = Tape::current();
  const Tensor none;
  const Tensor& m = mask ? *mask : none;
  if (tape.wants({&x, &m})) {
    tape.record(op, {&x, &m}, y, [y, ms = m.defined() ? m.shape() : Shape{}](BackwardCtx& c) {
      Tensor gx = Tensor::empty(y.shape(), y.dtype());
      dispatch(y.dtype(), [&](auto z) { softmax_backward<decltype(z)>(y, c.grad_out(), gx); });
      if (c.needs(1)) c.add(1, sum_to(gx, ms));
      if (c.needs(0)) c.add(0, gx);
    });
  }
  return y;
}

}  // namespace

Tensor softmax(const Tensor& x) { return softmax_impl("softmax", x, nullptr); }

Tensor masked_softmax(const Tensor& x, const Tensor& mask) {
  DIVA_CHECK(mask.defined(), "masked_softmax: undefined mask for input ", x.shape());
  return softmax_impl("masked_softmax", x, &mask);
}

// x: (rows, N); out: (rows, N) = x - max - log(sum exp(x - max)).
Tensor log_softmax(const Tensor& x) {
  DIVA_CHECK(x.dim() >= 1, "log_softmax: input must have at least 1 dim, got ", x.shape());
  Tensor y = Tensor::empty(x.shape(), x.dtype());
  const int64_t n = x.numel();
  const int64_t N = x.shape()[x.dim() - 1], rows = N ? n / N : 0;
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* px = x.data<T>();
    T* py = y.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t r = 0; r < rows; ++r) {
      const T* xr = px + r * N;
      T* yr = py + r * N;
      T m = -std::numeric_limits<T>::infinity();
      for (int64_t j = 0; j < N; ++j) m = xr[j] > m ? xr[j] : m;
      T s = 0;
      for (int64_t j = 0; j < N; ++j) s += std::exp(xr[j] - m);
      const T lse = m + std::log(s);
      for (int64_t j = 0; j < N; ++j) yr[j] = xr[j] - lse;
    }
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x})) {
    // gx = g - softmax(x) * sum_j g_j, with softmax(x) = exp(y).
    tape.record("log_softmax", {&x}, y, [y, rows, N](BackwardCtx& c) {
      const Tensor& g = c.grad_out();
      Tensor gx = Tensor::empty(y.shape(), y.dtype());
      dispatch(y.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* py = y.data<T>();
        const T* pg = g.data<T>();
        T* po = gx.data<T>();
#pragma omp parallel for schedule(static) if (rows * N > kParallelElems)
        for (int64_t r = 0; r < rows; ++r) {
          const T* yr = py + r * N;
          const T* gr = pg + r * N;
          T* o = po + r * N;
          T s = 0;
          for (int64_t j = 0; j < N; ++j) s += gr[j];
          for (int64_t j = 0; j < N; ++j) o[j] = gr[j] - std::exp(yr[j]) * s;
        }
      });
      c.add(0, gx);
    });
  }
  return y;
}

}  // namespace diva::nn::ops
