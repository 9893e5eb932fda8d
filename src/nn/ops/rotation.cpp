// Rotation ops. Every kernel is a loop over independent 3x3 problems with fixed-size
// inner code; backward recomputes the cheap forward quantities instead of saving them.
//
// Letters: N = number of matrices (the product of the leading dims); a 3x3 matrix is 9
// contiguous values, row-major.
#include "nn/ops/rotation.h"

#include <cmath>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/ops/reduce.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {

constexpr double kNormEps = 1e-12;

template <class T> inline T dot3(const T* a, const T* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
template <class T> inline void cross3(const T* a, const T* b, T* o) {
  o[0] = a[1] * b[2] - a[2] * b[1];
  o[1] = a[2] * b[0] - a[0] * b[2];
  o[2] = a[0] * b[1] - a[1] * b[0];
}

// b = a / max(|a|, eps); returns the divisor.
template <class T> inline T normalize3(const T* a, T* b) {
  const T n = std::sqrt(dot3(a, a));
  const T d = n > T(kNormEps) ? n : T(kNormEps);
  for (int i = 0; i < 3; ++i) b[i] = a[i] / d;
  return d;
}
// Adjoint of normalize3: ga = (gb - b (b . gb)) / |a| above eps, gb / eps below.
template <class T> inline void normalize3_backward(T d, const T* b, const T* gb, T* ga) {
  const bool clamped = !(d > T(kNormEps));
  const T s = clamped ? T(0) : dot3(b, gb);
  for (int i = 0; i < 3; ++i) ga[i] = (gb[i] - b[i] * s) / d;
}

// Gram-Schmidt on one 6-vector, keeping what backward needs.
template <class T> struct GS {
  T a1[3], a2[3], b1[3], b2[3], b3[3], u[3], s, d1, d2;
  explicit GS(const T* x) {
    for (int i = 0; i < 3; ++i) {
      a1[i] = x[i];
      a2[i] = x[3 + i];
    }
    d1 = normalize3(a1, b1);
    s = dot3(b1, a2);
    for (int i = 0; i < 3; ++i) u[i] = a2[i] - s * b1[i];
    d2 = normalize3(u, b2);
    cross3(b1, b2, b3);
  }
};

// Leading ("batch") dims of two operands and their broadcast, with strides in units of
// one operand block (9 values for a matrix, 3 for a vector).
struct BatchBroadcast {
  Shape out;  // broadcast batch shape
  int64_t n = 1;
  int64_t sa[Shape::kMaxDims] = {}, sb[Shape::kMaxDims] = {};
  bool same = false;  // both operands already have the broadcast batch shape

  BatchBroadcast(const Shape& ba, const Shape& bb, const char* op, const Shape& fa, const Shape& fb) {
    const int r = std::max(ba.size(), bb.size());
    for (int k = 0; k < r; ++k) {
      const int ka = k - (r - ba.size()), kb = k - (r - bb.size());
      const int64_t da = ka >= 0 ? ba[ka] : 1, db = kb >= 0 ? bb[kb] : 1;
      DIVA_CHECK(da == db || da == 1 || db == 1, op, ": leading dims of ", fa, " and ", fb,
                 " do not broadcast");
      out.push_back(da == 1 ? db : da);
    }
    n = out.numel();
    detail::broadcast_strides(ba, out, sa);
    detail::broadcast_strides(bb, out, sb);
    same = ba == out && bb == out;
  }
  // Block offsets of operand a and b for flat batch index i.
  void offsets(int64_t i, int64_t& oa, int64_t& ob) const {
    if (same) {
      oa = ob = i;
      return;
    }
    oa = ob = 0;
    for (int k = out.size() - 1; k >= 0; --k) {
      const int64_t idx = i % out[k];
      i /= out[k];
      oa += idx * sa[k];
      ob += idx * sb[k];
    }
  }
};

Shape drop_last(const Shape& s, int k) {
  Shape o;
  for (int i = 0; i < s.size() - k; ++i) o.push_back(s[i]);
  return o;
}

Shape with_tail(const Shape& batch, std::initializer_list<int64_t> tail) {
  Shape o = batch;
  for (int64_t t : tail) o.push_back(t);
  return o;
}

void check_mat(const char* op, const Tensor& a, const char* what) {
  DIVA_CHECK(a.dim() >= 2 && a.shape().at(-1) == 3 && a.shape().at(-2) == 3, op, ": ", what,
             " must be (..., 3, 3), got ", a.shape());
}

}  // namespace

// ---------------------------------------------------------------------------------------
// x: (N, 6); out: (N, 3, 3) with out[n, i, j] = b_j[i].
Tensor rot6d_to_matrix(const Tensor& x) {
  DIVA_CHECK(x.dim() >= 1 && x.shape().at(-1) == 6, "rot6d_to_matrix: input must be (..., 6), got ",
             x.shape());
  Shape os = drop_last(x.shape(), 1);
  os.push_back(3);
  os.push_back(3);
  Tensor out = Tensor::empty(os, x.dtype());
  const int64_t N = x.numel() / 6;
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* px = x.data<T>();
    T* po = out.data<T>();
#pragma omp parallel for schedule(static) if (N * 9 > kParallelElems)
    for (int64_t n = 0; n < N; ++n) {
      const GS<T> g(px + n * 6);
      T* R = po + n * 9;
      for (int i = 0; i < 3; ++i) {
        R[i * 3 + 0] = g.b1[i];
        R[i * 3 + 1] = g.b2[i];
        R[i * 3 + 2] = g.b3[i];
      }
    }
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x})) {
    tape.record("rot6d_to_matrix", {&x}, out, [x, N](BackwardCtx& c) {
      // With gb_j the column j of gR:
      //   b3 = b1 x b2:              gb1 += b2 x gb3,  gb2 += gb3 x b1
      //   b2 = normalize(u):         gu = normalize'(gb2)
      //   u = a2 - (b1 . a2) b1:     ga2 = gu - (gu . b1) b1,  gb1 -= (gu . b1) a2 + s gu
      //   b1 = normalize(a1):        ga1 = normalize'(gb1)
      const Tensor& gR = c.grad_out();
      Tensor gx = Tensor::empty(x.shape(), x.dtype());
      dispatch(x.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* px = x.data<T>();
        const T* pg = gR.data<T>();
        T* po = gx.data<T>();
#pragma omp parallel for schedule(static) if (N * 9 > kParallelElems)
        for (int64_t n = 0; n < N; ++n) {
          const GS<T> g(px + n * 6);
          const T* G = pg + n * 9;
          T gb1[3], gb2[3], gb3[3], t1[3], t2[3], gu[3];
          for (int i = 0; i < 3; ++i) {
            gb1[i] = G[i * 3 + 0];
            gb2[i] = G[i * 3 + 1];
            gb3[i] = G[i * 3 + 2];
          }
          cross3(g.b2, gb3, t1);
          cross3(gb3, g.b1, t2);
          for (int i = 0; i < 3; ++i) {
            gb1[i] += t1[i];
            gb2[i] += t2[i];
          }
          normalize3_backward(g.d2, g.b2, gb2, gu);
          const T gub1 = dot3(gu, g.b1);
          T* ga1 = po + n * 6;
          T* ga2 = ga1 + 3;
          for (int i = 0; i < 3; ++i) {
            ga2[i] = gu[i] - gub1 * g.b1[i];
            gb1[i] -= gub1 * g.a2[i] + g.s * gu[i];
          }
          normalize3_backward(g.d1, g.b1, gb1, ga1);
        }
      });
      c.add(0, gx);
    });
  }
  return out;
}

// R: (N, 3, 3); out: (N, 6) = [R[:, 0], R[:, 1]] (columns 0 and 1).
Tensor matrix_to_rot6d(const Tensor& R) {
  check_mat("matrix_to_rot6d", R, "input");
  Shape os = drop_last(R.shape(), 2);
  os.push_back(6);
  Tensor out = Tensor::empty(os, R.dtype());
  const int64_t N = R.numel() / 9;
  // Flat index in a 3x3 block of each of the six outputs.
  static constexpr int kSrc[6] = {0, 3, 6, 1, 4, 7};
  dispatch(R.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pr = R.data<T>();
    T* po = out.data<T>();
    for (int64_t n = 0; n < N; ++n)
      for (int k = 0; k < 6; ++k) po[n * 6 + k] = pr[n * 9 + kSrc[k]];
  });
  Tape::current().record("matrix_to_rot6d", {&R}, out, [rs = R.shape(), N](BackwardCtx& c) {
    const Tensor& g = c.grad_out();
    Tensor gr = Tensor::zeros(rs, g.dtype());
    dispatch(g.dtype(), [&](auto z) {
      using T = decltype(z);
      const T* pg = g.data<T>();
      T* po = gr.data<T>();
      for (int64_t n = 0; n < N; ++n)
        for (int k = 0; k < 6; ++k) po[n * 9 + kSrc[k]] = pg[n * 6 + k];
    });
    c.add(0, gr);
  });
  return out;
}

// ---------------------------------------------------------------------------------------
namespace {

// C[n] = op(A[n]) @ op(B[n]) for 3x3 blocks; ta/tb transpose an operand. A and B are
// read through the broadcast offsets of bb; C has bb.n blocks.
template <class T>
void mat3_mul(const BatchBroadcast& bb, const T* A, bool ta, const T* B, bool tb, T* C) {
#pragma omp parallel for schedule(static) if (bb.n * 9 > kParallelElems)
  for (int64_t n = 0; n < bb.n; ++n) {
    int64_t oa, ob;
    bb.offsets(n, oa, ob);
    const T* a = A + oa * 9;
    const T* b = B + ob * 9;
    T* o = C + n * 9;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) {
        T s = 0;
        for (int k = 0; k < 3; ++k) s += (ta ? a[k * 3 + i] : a[i * 3 + k]) * (tb ? b[j * 3 + k] : b[k * 3 + j]);
        o[i * 3 + j] = s;
      }
  }
}

}  // namespace

// a: (A..., 3, 3), b: (B..., 3, 3); out: (bcast(A, B), 3, 3).
Tensor rotmat_mul(const Tensor& a, const Tensor& b) {
  check_mat("rotmat_mul", a, "left operand");
  check_mat("rotmat_mul", b, "right operand");
  check_same_dtype("rotmat_mul", a, b);
  const BatchBroadcast bb(drop_last(a.shape(), 2), drop_last(b.shape(), 2), "rotmat_mul", a.shape(),
                          b.shape());
  Tensor out = Tensor::empty(with_tail(bb.out, {3, 3}), a.dtype());
  dispatch(a.dtype(), [&](auto z) {
    using T = decltype(z);
    mat3_mul<T>(bb, a.data<T>(), false, b.data<T>(), false, out.data<T>());
  });
  Tape& tape = Tape::current();
  if (tape.wants({&a, &b})) {
    tape.record("rotmat_mul", {&a, &b}, out, [a, b, bb](BackwardCtx& c) {
      // ga = g b^T, gb = a^T g per block, then summed over the dims each one broadcast.
      const Tensor& g = c.grad_out();
      const Shape full = g.shape();
      // g is indexed like the output: offsets (n, n) for g, broadcast offsets for a / b.
      const BatchBroadcast gb_(bb.out, drop_last(b.shape(), 2), "rotmat_mul", full, b.shape());
      const BatchBroadcast ag_(drop_last(a.shape(), 2), bb.out, "rotmat_mul", a.shape(), full);
      dispatch(g.dtype(), [&](auto z) {
        using T = decltype(z);
        if (c.needs(0)) {
          Tensor ga = Tensor::empty(full, g.dtype());
          mat3_mul<T>(gb_, g.data<T>(), false, b.data<T>(), true, ga.data<T>());
          c.add(0, sum_to(ga, a.shape()));
        }
        if (c.needs(1)) {
          Tensor gbt = Tensor::empty(full, g.dtype());
          mat3_mul<T>(ag_, a.data<T>(), true, g.data<T>(), false, gbt.data<T>());
          c.add(1, sum_to(gbt, b.shape()));
        }
      });
    });
  }
  return out;
}

// a: (N, 3, 3); out: (N, 3, 3) = a^T.
Tensor rotmat_transpose(const Tensor& a) {
  check_mat("rotmat_transpose", a, "input");
  Tensor out = Tensor::empty(a.shape(), a.dtype());
  auto kernel = [](const Tensor& src, Tensor& dst) {
    const int64_t N = src.numel() / 9;
    dispatch(src.dtype(), [&](auto z) {
      using T = decltype(z);
      const T* p = src.data<T>();
      T* o = dst.data<T>();
      for (int64_t n = 0; n < N; ++n)
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) o[n * 9 + j * 3 + i] = p[n * 9 + i * 3 + j];
    });
  };
  kernel(a, out);
  Tape::current().record("rotmat_transpose", {&a}, out, [kernel](BackwardCtx& c) {
    Tensor ga = Tensor::empty(c.grad_out().shape(), c.grad_out().dtype());
    kernel(c.grad_out(), ga);
    c.add(0, ga);
  });
  return out;
}

// R: (A..., 3, 3), v: (B..., 3); out: (bcast(A, B), 3), out[i] = sum_j R[i][j] v[j].
Tensor rotmat_apply(const Tensor& R, const Tensor& v) {
  check_mat("rotmat_apply", R, "rotation");
  DIVA_CHECK(v.dim() >= 1 && v.shape().at(-1) == 3, "rotmat_apply: vector must be (..., 3), got ",
             v.shape(), " (rotation ", R.shape(), ")");
  check_same_dtype("rotmat_apply", R, v);
  const BatchBroadcast bb(drop_last(R.shape(), 2), drop_last(v.shape(), 1), "rotmat_apply", R.shape(),
                          v.shape());
  Tensor out = Tensor::empty(with_tail(bb.out, {3}), R.dtype());
  dispatch(R.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pr = R.data<T>();
    const T* pv = v.data<T>();
    T* po = out.data<T>();
#pragma omp parallel for schedule(static) if (bb.n * 9 > kParallelElems)
    for (int64_t n = 0; n < bb.n; ++n) {
      int64_t orr, ov;
      bb.offsets(n, orr, ov);
      const T* m = pr + orr * 9;
      const T* x = pv + ov * 3;
      for (int i = 0; i < 3; ++i) po[n * 3 + i] = m[i * 3] * x[0] + m[i * 3 + 1] * x[1] + m[i * 3 + 2] * x[2];
    }
  });
  Tape& tape = Tape::current();
  if (tape.wants({&R, &v})) {
    tape.record("rotmat_apply", {&R, &v}, out, [R, v, bb](BackwardCtx& c) {
      // gR[i][j] = g[i] v[j], gv[j] = sum_i R[i][j] g[i], per block, then summed over the
      // broadcast dims.
      const Tensor& g = c.grad_out();
      dispatch(g.dtype(), [&](auto z) {
        using T = decltype(z);
        const T* pr = R.data<T>();
        const T* pv = v.data<T>();
        const T* pg = g.data<T>();
        const bool nr = c.needs(0), nv = c.needs(1);
        Tensor gR = nr ? Tensor::empty(with_tail(bb.out, {3, 3}), g.dtype()) : Tensor();
        Tensor gv = nv ? Tensor::empty(with_tail(bb.out, {3}), g.dtype()) : Tensor();
        T* ogr = nr ? gR.data<T>() : nullptr;
        T* ogv = nv ? gv.data<T>() : nullptr;
#pragma omp parallel for schedule(static) if (bb.n * 9 > kParallelElems)
        for (int64_t n = 0; n < bb.n; ++n) {
          int64_t orr, ov;
          bb.offsets(n, orr, ov);
          const T* m = pr + orr * 9;
          const T* x = pv + ov * 3;
          const T* gg = pg + n * 3;
          if (ogr)
            for (int i = 0; i < 3; ++i)
              for (int j = 0; j < 3; ++j) ogr[n * 9 + i * 3 + j] = gg[i] * x[j];
          if (ogv)
            for (int j = 0; j < 3; ++j) ogv[n * 3 + j] = m[j] * gg[0] + m[3 + j] * gg[1] + m[6 + j] * gg[2];
        }
        if (nr) c.add(0, sum_to(gR, R.shape()));
        if (nv) c.add(1, sum_to(gv, v.shape()));
      });
    });
  }
  return out;
}

}  // namespace diva::nn::ops
