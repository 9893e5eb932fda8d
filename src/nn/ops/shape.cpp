// Shape ops. Every non-view op here is a strided copy in one of three forms: an outer x
// block x inner layout (slice, concat, index_select) or a full permutation.
#include "nn/ops/shape.h"

#include <cstring>
#include <numeric>

#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/tape.h"

namespace diva::nn::ops {

Tensor reshape_as(const Tensor& a, const Shape& shape) {
  DIVA_CHECK(shape.numel() == a.numel(), "reshape: cannot reshape ", a.shape(), " to ", shape);
  Tensor out = a.view(shape);
  Tape::current().record("reshape", {&a}, out, [as = a.shape()](BackwardCtx& c) {
    c.add(0, c.grad_out().view(as));
  });
  return out;
}

Tensor reshape(const Tensor& a, const std::vector<int64_t>& dims) {
  int infer = -1;
  int64_t known = 1;
  for (size_t k = 0; k < dims.size(); ++k) {
    if (dims[k] == -1) {
      DIVA_CHECK(infer < 0, "reshape: more than one -1 in the target shape for ", a.shape());
      infer = int(k);
    } else {
      DIVA_CHECK(dims[k] >= 0, "reshape: negative extent ", dims[k]);
      known *= dims[k];
    }
  }
  std::vector<int64_t> d = dims;
  if (infer >= 0) {
    DIVA_CHECK(known > 0 && a.numel() % known == 0, "reshape: cannot infer -1 reshaping ",
               a.shape());
    d[infer] = a.numel() / known;
  }
  return reshape_as(a, Shape(d));
}

Tensor unsqueeze(const Tensor& a, int dim) {
  const int d = normalize_dim(dim, a.dim() + 1, "unsqueeze");
  std::vector<int64_t> s = a.shape().vec();
  s.insert(s.begin() + d, 1);
  return reshape_as(a, Shape(s));
}

Tensor squeeze(const Tensor& a, int dim) {
  const int d = normalize_dim(dim, a.dim(), "squeeze");
  DIVA_CHECK(a.shape()[d] == 1, "squeeze: dim ", dim, " of ", a.shape(), " is not 1");
  std::vector<int64_t> s = a.shape().vec();
  s.erase(s.begin() + d);
  return reshape_as(a, Shape(s));
}

Tensor flatten(const Tensor& a, int start_dim, int end_dim) {
  const int s0 = normalize_dim(start_dim, a.dim(), "flatten");
  const int s1 = normalize_dim(end_dim, a.dim(), "flatten");
  DIVA_CHECK(s0 <= s1, "flatten: start ", start_dim, " after end ", end_dim);
  std::vector<int64_t> s;
  for (int k = 0; k < s0; ++k) s.push_back(a.shape()[k]);
  int64_t m = 1;
  for (int k = s0; k <= s1; ++k) m *= a.shape()[k];
  s.push_back(m);
  for (int k = s1 + 1; k < a.dim(); ++k) s.push_back(a.shape()[k]);
  return reshape_as(a, Shape(s));
}

namespace {

// Copies a (shape s) into out, permuted: out index k reads a's dim perm[k].
template <class T>
void permute_kernel(const Tensor& a, const std::vector<int>& perm, Tensor& out) {
  const Shape& os = out.shape();
  const int r = os.size();
  int64_t sa[Shape::kMaxDims], sp[Shape::kMaxDims];
  detail::contiguous_strides(a.shape(), sa);
  for (int k = 0; k < r; ++k) sp[k] = sa[perm[k]];
  const T* pa = a.data<T>();
  T* po = out.data<T>();
  const int64_t n = os.numel();
  if (n == 0) return;
  const int64_t inner = os[r - 1], rows = n / inner, is = sp[r - 1];
#pragma omp parallel for schedule(static) if (n > detail::kParallelElems)
  for (int64_t row = 0; row < rows; ++row) {
    int64_t rem = row, off = 0;
    for (int k = r - 2; k >= 0; --k) {
      off += (rem % os[k]) * sp[k];
      rem /= os[k];
    }
    T* dst = po + row * inner;
    for (int64_t j = 0; j < inner; ++j) dst[j] = pa[off + j * is];
  }
}

// View of a tensor as (outer, extent along dim, inner).
struct Split3 {
  int64_t outer = 1, mid = 1, inner = 1;
};
Split3 split3(const Shape& s, int d) {
  Split3 r;
  for (int k = 0; k < d; ++k) r.outer *= s[k];
  r.mid = s[d];
  for (int k = d + 1; k < s.size(); ++k) r.inner *= s[k];
  return r;
}

}  // namespace

Tensor permute(const Tensor& a, const std::vector<int>& perm) {
  const int r = a.dim();
  DIVA_CHECK(int(perm.size()) == r, "permute: ", perm.size(), " dims given for ", a.shape());
  std::vector<int> p(r);
  std::vector<bool> seen(r, false);
  Shape os;
  for (int k = 0; k < r; ++k) {
    p[k] = normalize_dim(perm[k], r, "permute");
    DIVA_CHECK(!seen[p[k]], "permute: dim ", perm[k], " repeated for ", a.shape());
    seen[p[k]] = true;
    os.push_back(a.shape()[p[k]]);
  }
  Tensor out = Tensor::empty(os, a.dtype());
  if (r > 0) dispatch(a.dtype(), [&](auto z) { permute_kernel<decltype(z)>(a, p, out); });
  else out.copy_from(a);
  Tape::current().record("permute", {&a}, out, [p](BackwardCtx& c) {
    std::vector<int> inv(p.size());
    for (size_t k = 0; k < p.size(); ++k) inv[p[k]] = int(k);
    c.add(0, permute(c.grad_out(), inv));
  });
  return out;
}

Tensor transpose(const Tensor& a, int d0, int d1) {
  std::vector<int> p(a.dim());
  std::iota(p.begin(), p.end(), 0);
  std::swap(p[normalize_dim(d0, a.dim(), "transpose")], p[normalize_dim(d1, a.dim(), "transpose")]);
  return permute(a, p);
}

// a: (..., N, ...) along dim; out: (..., end - start, ...).
Tensor slice(const Tensor& a, int dim, int64_t start, int64_t end) {
  const int d = normalize_dim(dim, a.dim(), "slice");
  const int64_t n = a.shape()[d];
  if (start < 0) start += n;
  if (end < 0) end += n;
  DIVA_CHECK(0 <= start && start <= end && end <= n, "slice: range [", start, ", ", end,
             ") out of bounds for dim ", dim, " of ", a.shape());
  Shape os = a.shape();
  os[d] = end - start;
  const Split3 s = split3(a.shape(), d);
  const size_t es = dtype_size(a.dtype());
  Tensor out = Tensor::empty(os, a.dtype());
  const char* src = static_cast<const char*>(a.raw());
  char* dst = static_cast<char*>(out.raw());
  const size_t block = size_t((end - start) * s.inner) * es;
  for (int64_t o = 0; o < s.outer; ++o)
    std::memcpy(dst + o * block, src + size_t((o * s.mid + start) * s.inner) * es, block);
  Tape::current().record("slice", {&a}, out, [as = a.shape(), d, start, end](BackwardCtx& c) {
    const Tensor& g = c.grad_out();
    Tensor ga = Tensor::zeros(as, g.dtype());
    const Split3 s = split3(as, d);
    const size_t es = dtype_size(g.dtype());
    const size_t block = size_t((end - start) * s.inner) * es;
    const char* gs = static_cast<const char*>(g.raw());
    char* gd = static_cast<char*>(ga.raw());
    for (int64_t o = 0; o < s.outer; ++o)
      std::memcpy(gd + size_t((o * s.mid + start) * s.inner) * es, gs + o * block, block);
    c.add(0, ga);
  });
  return out;
}

// parts: same shape except along dim; out: extents along dim summed.
Tensor concat(const std::vector<Tensor>& parts, int dim) {
  DIVA_CHECK(!parts.empty(), "concat: no tensors");
  const Tensor& first = parts[0];
  const int d = normalize_dim(dim, first.dim(), "concat");
  Shape os = first.shape();
  os[d] = 0;
  for (const Tensor& p : parts) {
    check_same_dtype("concat", first, p);
    DIVA_CHECK(p.dim() == first.dim(), "concat: rank of ", p.shape(), " differs from ", first.shape());
    for (int k = 0; k < p.dim(); ++k)
      DIVA_CHECK(k == d || p.shape()[k] == first.shape()[k], "concat along dim ", dim, ": ",
                 p.shape(), " does not match ", first.shape());
    os[d] += p.shape()[d];
  }
  Tensor out = Tensor::empty(os, first.dtype());
  const Split3 so = split3(os, d);
  const size_t es = dtype_size(first.dtype());
  char* dst = static_cast<char*>(out.raw());
  std::vector<int64_t> offsets;
  int64_t at = 0;
  for (const Tensor& p : parts) {
    offsets.push_back(at);
    const int64_t m = p.shape()[d];
    const size_t block = size_t(m * so.inner) * es;
    const char* src = static_cast<const char*>(p.raw());
    for (int64_t o = 0; o < so.outer; ++o)
      std::memcpy(dst + size_t((o * so.mid + at) * so.inner) * es, src + o * block, block);
    at += m;
  }
  std::vector<int64_t> sizes;
  for (const Tensor& p : parts) sizes.push_back(p.shape()[d]);
  Tape::current().record("concat", parts, out, [d, offsets, sizes](BackwardCtx& c) {
    for (size_t i = 0; i < sizes.size(); ++i)
      if (c.needs(int(i))) c.add(int(i), slice(c.grad_out(), d, offsets[i], offsets[i] + sizes[i]));
  });
  return out;
}

// a: (..., N, ...) along dim; out: (..., index.size(), ...).
Tensor index_select(const Tensor& a, int dim, const std::vector<int64_t>& index) {
  const int d = normalize_dim(dim, a.dim(), "index_select");
  const int64_t n = a.shape()[d];
  for (int64_t i : index)
    DIVA_CHECK(i >= 0 && i < n, "index_select: index ", i, " out of range for dim ", dim, " of ",
               a.shape());
  Shape os = a.shape();
  os[d] = int64_t(index.size());
  const Split3 s = split3(a.shape(), d);
  const size_t es = dtype_size(a.dtype());
  const size_t row = size_t(s.inner) * es;
  Tensor out = Tensor::empty(os, a.dtype());
  const char* src = static_cast<const char*>(a.raw());
  char* dst = static_cast<char*>(out.raw());
  const int64_t m = int64_t(index.size());
  for (int64_t o = 0; o < s.outer; ++o)
    for (int64_t k = 0; k < m; ++k)
      std::memcpy(dst + size_t(o * m + k) * row, src + size_t(o * s.mid + index[k]) * row, row);
  Tape::current().record("index_select", {&a}, out, [as = a.shape(), d, index](BackwardCtx& c) {
    const Tensor& g = c.grad_out();
    Tensor ga = Tensor::zeros(as, g.dtype());
    const Split3 s = split3(as, d);
    const int64_t m = int64_t(index.size());
    dispatch(g.dtype(), [&](auto z) {
      using T = decltype(z);
      const T* pg = g.data<T>();
      T* pa = ga.data<T>();
      for (int64_t o = 0; o < s.outer; ++o)
        for (int64_t k = 0; k < m; ++k) {
          T* dst = pa + (o * s.mid + index[k]) * s.inner;
          const T* src = pg + (o * m + k) * s.inner;
          for (int64_t j = 0; j < s.inner; ++j) dst[j] += src[j];
        }
    });
    c.add(0, ga);
  });
  return out;
}

}  // namespace diva::nn::ops
