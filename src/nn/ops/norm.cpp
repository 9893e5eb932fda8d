// Layer norm and batch norm. Statistics accumulate in double for both dtypes (rows are
// short and float sums of squares lose digits); forward saves mean and rstd so that
// backward is one fused pass that recomputes x_hat instead of storing it.
//
// Letters: B batch, T frames, C channels; rows = every leading element of layer norm's
// (..., C).
#include "nn/ops/norm.h"

#include <algorithm>
#include <cmath>

#include "nn/ops/kernel_util.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {

void check_affine(const char* op, const Tensor& x, const Tensor& p, const char* what, int64_t C) {
  if (!p.defined()) return;
  check_same_dtype(op, x, p);
  DIVA_CHECK(p.dim() == 1 && p.shape()[0] == C, op, ": ", what, " ", p.shape(), " does not match ",
             C, " channels of input ", x.shape());
}

// Columns per task in the weight/bias gradient reductions: each task owns a column
// block and sums over every row in order, so the result is the same for any thread count.
constexpr int64_t kColBlock = 32;

// Row reductions in double with kLanes interleaved partial sums, combined in a fixed tree:
// independent chains that the compiler turns into SIMD, where a single running sum is one
// serial chain of C dependent adds.
constexpr int kLanes = 8;
inline double combine(const double (&a)[kLanes]) {
  return ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]));
}

// sum_j x_j
template <class T>
double row_sum(const T* x, int64_t C) {
  double acc[kLanes] = {};
  int64_t j = 0;
  for (; j + kLanes <= C; j += kLanes)
    for (int u = 0; u < kLanes; ++u) acc[u] += double(x[j + u]);
  for (; j < C; ++j) acc[0] += double(x[j]);
  return combine(acc);
}

// sum_j (x_j - mu)^2
template <class T>
double row_sq_dev(const T* x, int64_t C, double mu) {
  double acc[kLanes] = {};
  int64_t j = 0;
  for (; j + kLanes <= C; j += kLanes)
    for (int u = 0; u < kLanes; ++u) {
      const double d = double(x[j + u]) - mu;
      acc[u] += d * d;
    }
  for (; j < C; ++j) {
    const double d = double(x[j]) - mu;
    acc[0] += d * d;
  }
  return combine(acc);
}

// With d_j = g_j w_j (g_j when w is null) and x_hat_j = (x_j - m) q: s1 = sum_j d_j and
// s2 = sum_j d_j x_hat_j, as layer norm's backward needs them.
template <class T>
void row_backward_sums(const T* g, const T* w, const T* x, T m, T q, int64_t C, double& s1, double& s2) {
  double a1[kLanes] = {}, a2[kLanes] = {};
  int64_t j = 0;
  for (; j + kLanes <= C; j += kLanes)
    for (int u = 0; u < kLanes; ++u) {
      const T d = w ? g[j + u] * w[j + u] : g[j + u];
      a1[u] += double(d);
      a2[u] += double(d) * double((x[j + u] - m) * q);
    }
  for (; j < C; ++j) {
    const T d = w ? g[j] * w[j] : g[j];
    a1[0] += double(d);
    a2[0] += double(d) * double((x[j] - m) * q);
  }
  s1 = combine(a1);
  s2 = combine(a2);
}

}  // namespace

// ---------------------------------------------------------------------------------------
// layer_norm
// x: (rows, C); weight, bias: (C); out: (rows, C); saved mean, rstd: (rows).
Tensor layer_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, double eps) {
  DIVA_CHECK(x.dim() >= 1, "layer_norm: input must have at least 1 dim, got ", x.shape());
  const int64_t C = x.shape()[x.dim() - 1];
  DIVA_CHECK(C > 0, "layer_norm: empty last dim in ", x.shape());
  check_affine("layer_norm", x, weight, "weight", C);
  check_affine("layer_norm", x, bias, "bias", C);
  const int64_t n = x.numel(), rows = n / C;
  Tensor out = Tensor::empty(x.shape(), x.dtype());
  Tensor mean = Tensor::empty(Shape{rows}, x.dtype());
  Tensor rstd = Tensor::empty(Shape{rows}, x.dtype());
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* px = x.data<T>();
    const T* pw = weight.defined() ? weight.data<T>() : nullptr;
    const T* pb = bias.defined() ? bias.data<T>() : nullptr;
    T* py = out.data<T>();
    T* pm = mean.data<T>();
    T* pr = rstd.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t r = 0; r < rows; ++r) {
      const T* xr = px + r * C;
      T* yr = py + r * C;
      const double mu = row_sum(xr, C) / double(C);
      const double rs = 1.0 / std::sqrt(row_sq_dev(xr, C, mu) / double(C) + eps);
      pm[r] = T(mu);
      pr[r] = T(rs);
      const T m = T(mu), q = T(rs);
      for (int64_t j = 0; j < C; ++j) {
        T h = (xr[j] - m) * q;
        if (pw) h *= pw[j];
        if (pb) h += pb[j];
        yr[j] = h;
      }
    }
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x, &weight, &bias})) {
    tape.record("layer_norm", {&x, &weight, &bias}, out,
                [x, weight, mean, rstd, rows, C](BackwardCtx& c) {
      // x_hat = (x - mean) * rstd, dxh = g * w:
      // dx = rstd * (dxh - mean_j(dxh) - x_hat * mean_j(dxh * x_hat))
      // dw = sum_rows g * x_hat, db = sum_rows g.
      const Tensor& g = c.grad_out();
      dispatch(x.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* px = x.data<T>();
        const T* pg = g.data<T>();
        const T* pw = weight.defined() ? weight.data<T>() : nullptr;
        const T* pm = mean.data<T>();
        const T* pr = rstd.data<T>();
        const int64_t n = rows * C;
        if (c.needs(0)) {
          Tensor gx = Tensor::empty(x.shape(), x.dtype());
          T* po = gx.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
          for (int64_t r = 0; r < rows; ++r) {
            const T* xr = px + r * C;
            const T* gr = pg + r * C;
            T* o = po + r * C;
            const T m = pm[r], q = pr[r];
            double s1, s2;
            row_backward_sums(gr, pw, xr, m, q, C, s1, s2);
            const T a = T(s1 / double(C)), b = T(s2 / double(C));
            for (int64_t j = 0; j < C; ++j) {
              const T d = pw ? gr[j] * pw[j] : gr[j];
              o[j] = q * (d - a - (xr[j] - m) * q * b);
            }
          }
          c.add(0, gx);
        }
        if (c.needs(1) || c.needs(2)) {
          Tensor gw = Tensor::zeros(Shape{C}, x.dtype()), gb = Tensor::zeros(Shape{C}, x.dtype());
          T* pgw = gw.data<T>();
          T* pgb = gb.data<T>();
          const int64_t blocks = (C + kColBlock - 1) / kColBlock;
#pragma omp parallel for schedule(static) if (n > kParallelElems)
          for (int64_t bk = 0; bk < blocks; ++bk) {
            const int64_t j0 = bk * kColBlock, j1 = std::min(C, j0 + kColBlock);
            double aw[kColBlock] = {}, ab[kColBlock] = {};
            for (int64_t r = 0; r < rows; ++r) {
              const T* xr = px + r * C;
              const T* gr = pg + r * C;
              const T m = pm[r], q = pr[r];
              for (int64_t j = j0; j < j1; ++j) {
                aw[j - j0] += double(gr[j]) * double((xr[j] - m) * q);
                ab[j - j0] += double(gr[j]);
              }
            }
            for (int64_t j = j0; j < j1; ++j) {
              pgw[j] = T(aw[j - j0]);
              pgb[j] = T(ab[j - j0]);
            }
          }
          if (c.needs(1)) c.add(1, gw);
          if (c.needs(2)) c.add(2, gb);
        }
      });
    });
  }
  return out;
}

// ---------------------------------------------------------------------------------------
// batch_norm
// x: (B, C, L) with L = T, or 1 for a (B, C) input; weight, bias, running stats: (C);
// out: (B, C, L). Channel c's n = B * L values sit at x[b, c, l].
Tensor batch_norm(const Tensor& x, const Tensor& weight, const Tensor& bias, Tensor running_mean,
                  Tensor running_var, bool training, double momentum, double eps) {
  DIVA_CHECK(x.dim() == 2 || x.dim() == 3, "batch_norm: input must be (B, C) or (B, C, T), got ",
             x.shape());
  const int64_t B = x.shape()[0], C = x.shape()[1], L = x.dim() == 3 ? x.shape()[2] : 1;
  const int64_t cnt = B * L;
  check_affine("batch_norm", x, weight, "weight", C);
  check_affine("batch_norm", x, bias, "bias", C);
  check_affine("batch_norm", x, running_mean, "running_mean", C);
  check_affine("batch_norm", x, running_var, "running_var", C);
  DIVA_CHECK(running_mean.defined() == running_var.defined(),
             "batch_norm: give both running_mean and running_var or neither (input ", x.shape(), ")");
  if (training) {
    DIVA_CHECK(cnt > 1, "batch_norm: training needs more than one value per channel, input ",
               x.shape());
  } else {
    DIVA_CHECK(running_mean.defined(), "batch_norm: eval needs running_mean and running_var (input ",
               x.shape(), ")");
  }
  DIVA_CHECK(momentum >= 0 && momentum <= 1, "batch_norm: momentum ", momentum, " outside [0, 1]");
  Tensor out = Tensor::empty(x.shape(), x.dtype());
  Tensor mean = Tensor::empty(Shape{C}, x.dtype());
  Tensor rstd = Tensor::empty(Shape{C}, x.dtype());
  const int64_t n = x.numel();
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* px = x.data<T>();
    const T* pw = weight.defined() ? weight.data<T>() : nullptr;
    const T* pb = bias.defined() ? bias.data<T>() : nullptr;
    T* prm = running_mean.defined() ? running_mean.data<T>() : nullptr;
    T* prv = running_var.defined() ? running_var.data<T>() : nullptr;
    T* py = out.data<T>();
    T* pm = mean.data<T>();
    T* pr = rstd.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t ch = 0; ch < C; ++ch) {
      double mu, rs;
      if (training) {
        double s = 0;
        for (int64_t b = 0; b < B; ++b) {
          const T* xr = px + (b * C + ch) * L;
          for (int64_t l = 0; l < L; ++l) s += double(xr[l]);
        }
        mu = s / double(cnt);
        double v = 0;
        for (int64_t b = 0; b < B; ++b) {
          const T* xr = px + (b * C + ch) * L;
          for (int64_t l = 0; l < L; ++l) {
            const double d = double(xr[l]) - mu;
            v += d * d;
          }
        }
        rs = 1.0 / std::sqrt(v / double(cnt) + eps);
        if (prm) {
          prm[ch] = T((1 - momentum) * double(prm[ch]) + momentum * mu);
          prv[ch] = T((1 - momentum) * double(prv[ch]) + momentum * v / double(cnt - 1));
        }
      } else {
        mu = double(prm[ch]);
        rs = 1.0 / std::sqrt(double(prv[ch]) + eps);
      }
      pm[ch] = T(mu);
      pr[ch] = T(rs);
      // y = x * scale + shift with the affine part folded in.
      const T scale = T(rs * (pw ? double(pw[ch]) : 1.0));
      const T shift = T((pb ? double(pb[ch]) : 0.0) - mu * double(scale));
      for (int64_t b = 0; b < B; ++b) {
        const T* xr = px + (b * C + ch) * L;
        T* yr = py + (b * C + ch) * L;
        for (int64_t l = 0; l < L; ++l) yr[l] = xr[l] * scale + shift;
      }
    }
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x, &weight, &bias})) {
    tape.record("batch_norm", {&x, &weight, &bias}, out,
                [x, weight, mean, rstd, training, B, C, L](BackwardCtx& c) {
      // x_hat = (x - mean) * rstd, dxh = g * w, sums over channel c's n values:
      // training: dx = rstd * (dxh - mean(dxh) - x_hat * mean(dxh * x_hat))
      // eval (constant statistics): dx = rstd * dxh
      // dw = sum g * x_hat, db = sum g.
      const Tensor& g = c.grad_out();
      const bool need_x = c.needs(0), need_w = c.needs(1), need_b = c.needs(2);
      Tensor gx = need_x ? Tensor::empty(x.shape(), x.dtype()) : Tensor();
      Tensor gw = need_w ? Tensor::empty(Shape{C}, x.dtype()) : Tensor();
      Tensor gb = need_b ? Tensor::empty(Shape{C}, x.dtype()) : Tensor();
      dispatch(x.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* px = x.data<T>();
        const T* pg = g.data<T>();
        const T* pw = weight.defined() ? weight.data<T>() : nullptr;
        const T* pm = mean.data<T>();
        const T* pr = rstd.data<T>();
        T* pgx = need_x ? gx.data<T>() : nullptr;
        T* pgw = need_w ? gw.data<T>() : nullptr;
        T* pgb = need_b ? gb.data<T>() : nullptr;
        const int64_t cnt = B * L;
#pragma omp parallel for schedule(static) if (B * C * L > kParallelElems)
        for (int64_t ch = 0; ch < C; ++ch) {
          const T m = pm[ch], q = pr[ch];
          double sg = 0, sgx = 0;  // sum g, sum g * x_hat
          for (int64_t b = 0; b < B; ++b) {
            const T* xr = px + (b * C + ch) * L;
            const T* gr = pg + (b * C + ch) * L;
            for (int64_t l = 0; l < L; ++l) {
              sg += double(gr[l]);
              sgx += double(gr[l]) * double((xr[l] - m) * q);
            }
          }
          if (pgw) pgw[ch] = T(sgx);
          if (pgb) pgb[ch] = T(sg);
          if (!pgx) continue;
          const T w = pw ? pw[ch] : T(1);
          const T a = training ? T(sg / double(cnt)) : T(0);
          const T bb = training ? T(sgx / double(cnt)) : T(0);
          for (int64_t b = 0; b < B; ++b) {
            const T* xr = px + (b * C + ch) * L;
            const T* gr = pg + (b * C + ch) * L;
            T* o = pgx + (b * C + ch) * L;
            for (int64_t l = 0; l < L; ++l) o[l] = q * w * (gr[l] - a - (xr[l] - m) * q * bb);
          }
        }
      });
      if (need_x) c.add(0, gx);
      if (need_w) c.add(1, gw);
      if (need_b) c.add(2, gb);
    });
  }
  return out;
}

}  // namespace diva::nn::ops
