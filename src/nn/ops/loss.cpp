// Losses: fused elementwise terms with one deterministic reduction. Sums run over fixed
// blocks of kBlock elements (in parallel) whose partials are then added in block order,
// all in double, so the value does not depend on the thread count.
#include "nn/ops/loss.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/ops/reduce.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {

constexpr int64_t kBlock = 1 << 14;

// sum_i term(i) for i in [0, n), blocked as above.
template <class F>
double blocked_sum(int64_t n, F term) {
  const int64_t blocks = (n + kBlock - 1) / kBlock;
  std::vector<double> part(size_t(std::max<int64_t>(blocks, 1)), 0.0);
#pragma omp parallel for schedule(static) if (n > kParallelElems)
  for (int64_t bk = 0; bk < blocks; ++bk) {
    const int64_t i0 = bk * kBlock, i1 = std::min(n, i0 + kBlock);
    double s = 0;
    for (int64_t i = i0; i < i1; ++i) s += term(i);
    part[size_t(bk)] = s;
  }
  double s = 0;
  for (double p : part) s += p;
  return s;
}

// Per-element loss and its partial derivatives in the prediction and the target.
struct L1 {
  template <class T> static T f(T p, T t) { return std::abs(p - t); }
  template <class T> static T dp(T p, T t) { return p > t ? T(1) : (p < t ? T(-1) : T(0)); }
  template <class T> static T dt(T p, T t) { return -dp(p, t); }
};
struct MSE {
  template <class T> static T f(T p, T t) { return (p - t) * (p - t); }
  template <class T> static T dp(T p, T t) { return T(2) * (p - t); }
  template <class T> static T dt(T p, T t) { return T(-2) * (p - t); }
};
struct BCE {
  template <class T> static T log_p(T p) { return std::max(std::log(p), T(-100)); }
  template <class T> static T log_q(T p) { return std::max(std::log(T(1) - p), T(-100)); }
  template <class T> static T f(T p, T t) { return -(t * log_p(p) + (T(1) - t) * log_q(p)); }
  template <class T> static T dp(T p, T t) { return (p - t) / std::max((T(1) - p) * p, T(1e-12)); }
  template <class T> static T dt(T p, T) { return log_q(p) - log_p(p); }
};

// pred, target: (...) n elements; weight: broadcastable or undefined; out: () =
// (1 / n) sum_i w_i f(p_i, t_i).
// Backward: gp_i = g w_i dp_i / n, gt_i = g w_i dt_i / n, gw_i = g f_i / n (summed to
// weight's shape).
template <class L>
Tensor elementwise_loss(const char* op, const Tensor& pred, const Tensor& target, const Tensor& weight) {
  check_same_dtype(op, pred, target);
  DIVA_CHECK(pred.shape() == target.shape(), op, ": prediction ", pred.shape(), " and target ",
             target.shape(), " differ in shape");
  DIVA_CHECK(pred.numel() > 0, op, ": empty input ", pred.shape());
  Tensor w;  // weight broadcast to pred's shape (a constant copy; recorded below as weight)
  if (weight.defined()) {
    check_same_dtype(op, pred, weight);
    DIVA_CHECK(broadcast_shapes(weight.shape(), pred.shape(), op) == pred.shape(), op, ": weight ",
               weight.shape(), " does not broadcast to the input ", pred.shape());
    NoGrad ng;
    w = broadcast_to(weight, pred.shape());
  }
  const int64_t n = pred.numel();
  Tensor out = Tensor::empty(Shape{}, pred.dtype());
  dispatch(pred.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pp = pred.data<T>();
    const T* pt = target.data<T>();
    const T* pw = w.defined() ? w.data<T>() : nullptr;
    const double s = blocked_sum(n, [&](int64_t i) {
      const double v = double(L::f(pp[i], pt[i]));
      return pw ? double(pw[i]) * v : v;
    });
    out.data<T>()[0] = T(s / double(n));
  });
  Tape& tape = Tape::current();
  if (tape.wants({&pred, &target, &weight})) {
    tape.record(op, {&pred, &target, &weight}, out, [pred, target, w, weight](BackwardCtx& c) {
      const int64_t n = pred.numel();
      const bool np = c.needs(0), nt = c.needs(1), nw = c.needs(2);
      Tensor gp = np ? Tensor::empty(pred.shape(), pred.dtype()) : Tensor();
      Tensor gt = nt ? Tensor::empty(pred.shape(), pred.dtype()) : Tensor();
      Tensor gw = nw ? Tensor::empty(pred.shape(), pred.dtype()) : Tensor();
      dispatch(pred.dtype(), [&](auto z) {
        using T = decltype(z);
        const T scale = T(c.grad_out().item() / double(n));
        const T* pp = pred.data<T>();
        const T* pt = target.data<T>();
        const T* pw = w.defined() ? w.data<T>() : nullptr;
        T* op_ = np ? gp.data<T>() : nullptr;
        T* ot = nt ? gt.data<T>() : nullptr;
        T* ow = nw ? gw.data<T>() : nullptr;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
        for (int64_t i = 0; i < n; ++i) {
          const T s = pw ? scale * pw[i] : scale;
          if (op_) op_[i] = s * L::dp(pp[i], pt[i]);
          if (ot) ot[i] = s * L::dt(pp[i], pt[i]);
          if (ow) ow[i] = scale * L::f(pp[i], pt[i]);
        }
      });
      if (np) c.add(0, gp);
      if (nt) c.add(1, gt);
      if (nw) c.add(2, sum_to(gw, weight.shape()));
    });
  }
  return out;
}

}  // namespace

Tensor l1_loss(const Tensor& pred, const Tensor& target, const Tensor& weight) {
  return elementwise_loss<L1>("l1_loss", pred, target, weight);
}

Tensor mse_loss(const Tensor& pred, const Tensor& target, const Tensor& weight) {
  return elementwise_loss<MSE>("mse_loss", pred, target, weight);
}

Tensor bce_loss(const Tensor& prob, const Tensor& target, const Tensor& weight) {
  check_same_dtype("bce_loss", prob, target);
  int64_t bad = -1;
  dispatch(prob.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* p = prob.data<T>();
    for (int64_t i = 0; i < prob.numel() && bad < 0; ++i)
      if (!(p[i] >= T(0) && p[i] <= T(1))) bad = i;  // NaN fails too
  });
  DIVA_CHECK(bad < 0, "bce_loss: probabilities ", prob.shape(), " must lie in [0, 1], element ", bad,
             " is ", bad >= 0 ? prob.get(bad) : 0.0);
  return elementwise_loss<BCE>("bce_loss", prob, target, weight);
}

// mu, logvar: (B, ...); out: () = -0.5 * sum(1 + lv - mu^2 - exp(lv)) / D, D = B or numel.
Tensor kl_normal(const Tensor& mu, const Tensor& logvar, KLReduction reduction) {
  check_same_dtype("kl_normal", mu, logvar);
  DIVA_CHECK(mu.shape() == logvar.shape(), "kl_normal: mu ", mu.shape(), " and logvar ",
             logvar.shape(), " differ in shape");
  DIVA_CHECK(mu.dim() >= 1 && mu.numel() > 0, "kl_normal: need a (B, ...) input, got ", mu.shape());
  const int64_t n = mu.numel();
  const double D = reduction == KLReduction::BatchMean ? double(mu.shape()[0]) : double(n);
  Tensor out = Tensor::empty(Shape{}, mu.dtype());
  dispatch(mu.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pm = mu.data<T>();
    const T* pl = logvar.data<T>();
    const double s = blocked_sum(n, [&](int64_t i) {
      const double m = double(pm[i]), l = double(pl[i]);
      return 1.0 + l - m * m - std::exp(l);
    });
    out.data<T>()[0] = T(-0.5 * s / D);
  });
  Tape& tape = Tape::current();
  if (tape.wants({&mu, &logvar})) {
    // d/dmu = mu / D, d/dlogvar = 0.5 (exp(lv) - 1) / D.
    tape.record("kl_normal", {&mu, &logvar}, out, [mu, logvar, D](BackwardCtx& c) {
      const int64_t n = mu.numel();
      const bool nm = c.needs(0), nl = c.needs(1);
      Tensor gm = nm ? Tensor::empty(mu.shape(), mu.dtype()) : Tensor();
      Tensor gl = nl ? Tensor::empty(mu.shape(), mu.dtype()) : Tensor();
      dispatch(mu.dtype(), [&](auto z) {
        using T = decltype(z);
        const T scale = T(c.grad_out().item() / D);
        const T* pm = mu.data<T>();
        const T* pl = logvar.data<T>();
        T* om = nm ? gm.data<T>() : nullptr;
        T* ol = nl ? gl.data<T>() : nullptr;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
        for (int64_t i = 0; i < n; ++i) {
          if (om) om[i] = scale * pm[i];
          if (ol) ol[i] = scale * T(0.5) * (std::exp(pl[i]) - T(1));
        }
      });
      if (nm) c.add(0, gm);
      if (nl) c.add(1, gl);
    });
  }
  return out;
}

}  // namespace diva::nn::ops
