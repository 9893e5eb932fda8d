#include "nn/tensor.h"

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <ostream>

#include <unistd.h>

namespace diva::nn {

const char* dtype_name(DType d) { return d == DType::F32 ? "float32" : "float64"; }

Shape::Shape(std::initializer_list<int64_t> dims) {
  DIVA_CHECK(dims.size() <= kMaxDims, "Shape: at most ", kMaxDims, " dims, got ", dims.size());
  for (int64_t v : dims) push_back(v);
}

Shape::Shape(const std::vector<int64_t>& dims) {
  DIVA_CHECK(dims.size() <= kMaxDims, "Shape: at most ", kMaxDims, " dims, got ", dims.size());
  for (int64_t v : dims) push_back(v);
}

void Shape::push_back(int64_t v) {
  DIVA_CHECK(n_ < kMaxDims, "Shape: at most ", kMaxDims, " dims");
  DIVA_CHECK(v >= 0, "Shape: negative extent ", v);
  d_[n_++] = v;
}

int64_t Shape::at(int i) const {
  return d_[normalize_dim(i, n_, "Shape::at")];
}

int64_t Shape::numel() const {
  int64_t n = 1;
  for (int i = 0; i < n_; ++i) n *= d_[i];
  return n;
}

std::string Shape::str() const {
  std::string s = "(";
  for (int i = 0; i < n_; ++i) {
    if (i) s += ", ";
    s += std::to_string(d_[i]);
  }
  if (n_ == 1) s += ",";
  return s + ")";
}

bool Shape::operator==(const Shape& o) const {
  if (n_ != o.n_) return false;
  for (int i = 0; i < n_; ++i)
    if (d_[i] != o.d_[i]) return false;
  return true;
}

std::ostream& operator<<(std::ostream& os, const Shape& s) { return os << s.str(); }

int normalize_dim(int dim, int rank, const char* op) {
  int d = dim < 0 ? dim + rank : dim;
  DIVA_CHECK(d >= 0 && d < rank, op, ": dim ", dim, " out of range for rank ", rank);
  return d;
}

// ---------------------------------------------------------------------------------------
// Caching pool: freed blocks are kept per exact byte size and handed out again. Training
// repeats the same shapes every step, so after the first step nearly every allocation
// is a hit. The cache is bounded; past the bound, blocks go back to the system.
namespace {
struct Pool {
  std::mutex mu;
  std::multimap<size_t, void*> free_blocks;
  PoolStats stats;
  // Up to half the machine's memory stays cached: a paper-size training step (B = 256)
  // frees and re-allocates several GiB of activations, and every block returned to the
  // system would be page-faulted in again on the next step.
  const size_t max_cached = [] {
    const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
    return pages > 0 && page > 0 ? size_t(pages) * size_t(page) / 2 : size_t(4) << 30;
  }();

  void* get(size_t bytes) {
    {
      std::lock_guard<std::mutex> lk(mu);
      auto it = free_blocks.find(bytes);
      if (it != free_blocks.end()) {
        void* p = it->second;
        free_blocks.erase(it);
        stats.cached_bytes -= bytes;
        stats.live_bytes += bytes;
        ++stats.hits;
        return p;
      }
      ++stats.misses;
      stats.live_bytes += bytes;
    }
    void* p = std::aligned_alloc(64, (bytes + 63) / 64 * 64);
    DIVA_CHECK(p != nullptr, "out of memory allocating ", bytes, " bytes");
    return p;
  }
  void put(void* p, size_t bytes) {
    std::lock_guard<std::mutex> lk(mu);
    stats.live_bytes -= bytes;
    if (stats.cached_bytes + bytes > max_cached) {
      std::free(p);
      return;
    }
    free_blocks.emplace(bytes, p);
    stats.cached_bytes += bytes;
  }
  void release() {
    std::lock_guard<std::mutex> lk(mu);
    for (auto& [b, p] : free_blocks) std::free(p);
    free_blocks.clear();
    stats.cached_bytes = 0;
  }
  ~Pool() { release(); }
};
Pool& pool() {
  static Pool* p = new Pool;  // never destroyed: tensors may outlive static destruction
  return *p;
}
}  // namespace

PoolStats pool_stats() {
  std::lock_guard<std::mutex> lk(pool().mu);
  return pool().stats;
}
void pool_release_cached() { pool().release(); }

Storage::Storage(size_t bytes) : bytes_(bytes) {
  ptr_ = bytes ? pool().get(bytes) : nullptr;
}
Storage::~Storage() {
  if (ptr_) pool().put(ptr_, bytes_);
}

// ---------------------------------------------------------------------------------------
Tensor TensorImpl::make(const Shape& shape, DType dtype) {
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = shape;
  impl->dtype = dtype;
  impl->storage = std::make_shared<Storage>(size_t(shape.numel()) * dtype_size(dtype));
  return Tensor(std::move(impl));
}

Tensor Tensor::empty(const Shape& shape, DType dtype) { return TensorImpl::make(shape, dtype); }

Tensor Tensor::zeros(const Shape& shape, DType dtype) {
  Tensor t = empty(shape, dtype);
  if (t.numel()) std::memset(t.raw(), 0, size_t(t.numel()) * dtype_size(dtype));
  return t;
}

Tensor Tensor::ones(const Shape& shape, DType dtype) { return full(shape, 1.0, dtype); }

Tensor Tensor::full(const Shape& shape, double value, DType dtype) {
  Tensor t = empty(shape, dtype);
  t.fill(value);
  return t;
}

Tensor Tensor::scalar(double value, DType dtype) { return full(Shape{}, value, dtype); }

Tensor Tensor::from_vector(const std::vector<float>& v, const Shape& shape) {
  DIVA_CHECK(int64_t(v.size()) == shape.numel(), "from_vector: ", v.size(),
             " values for shape ", shape);
  Tensor t = empty(shape, DType::F32);
  if (!v.empty()) std::memcpy(t.raw(), v.data(), v.size() * sizeof(float));
  return t;
}

Tensor Tensor::from_vector(const std::vector<double>& v, const Shape& shape) {
  DIVA_CHECK(int64_t(v.size()) == shape.numel(), "from_vector: ", v.size(),
             " values for shape ", shape);
  Tensor t = empty(shape, DType::F64);
  if (!v.empty()) std::memcpy(t.raw(), v.data(), v.size() * sizeof(double));
  return t;
}

const Shape& Tensor::shape() const {
  DIVA_CHECK(defined(), "shape(): undefined tensor");
  return impl_->shape;
}
int64_t Tensor::numel() const { return shape().numel(); }
DType Tensor::dtype() const {
  DIVA_CHECK(defined(), "dtype(): undefined tensor");
  return impl_->dtype;
}

void* Tensor::raw() {
  DIVA_CHECK(defined(), "raw(): undefined tensor");
  return static_cast<char*>(impl_->storage->data()) + impl_->offset * dtype_size(impl_->dtype);
}
const void* Tensor::raw() const {
  DIVA_CHECK(defined(), "raw(): undefined tensor");
  const Storage& st = *impl_->storage;
  return static_cast<const char*>(st.data()) + impl_->offset * dtype_size(impl_->dtype);
}

std::shared_ptr<const void> Tensor::derived(uint64_t key,
                                            const std::function<std::shared_ptr<const void>()>& make) const {
  DIVA_CHECK(defined(), "derived(): undefined tensor");
  static std::mutex mu;  // derived values are rare and made once: one lock for all
  Storage& st = *impl_->storage;
  std::lock_guard<std::mutex> lk(mu);
  const uint64_t v = st.version();
  if (!st.derived_ || st.derived_key_ != key || st.derived_version_ != v) {
    st.derived_ = make();
    st.derived_key_ = key;
    st.derived_version_ = v;
  }
  return st.derived_;
}

double Tensor::get(int64_t i) const {
  DIVA_CHECK(i >= 0 && i < numel(), "get: index ", i, " out of range for shape ", shape());
  return dispatch(dtype(), [&](auto z) -> double {
    using T = decltype(z);
    return double(data<T>()[i]);
  });
}

void Tensor::set(int64_t i, double v) {
  DIVA_CHECK(i >= 0 && i < numel(), "set: index ", i, " out of range for shape ", shape());
  dispatch(dtype(), [&](auto z) {
    using T = decltype(z);
    data<T>()[i] = T(v);
  });
}

double Tensor::item() const {
  DIVA_CHECK(numel() == 1, "item(): tensor of shape ", shape(), " is not a single value");
  return get(0);
}

std::vector<double> Tensor::to_vector() const {
  std::vector<double> out(static_cast<size_t>(numel()));
  dispatch(dtype(), [&](auto z) {
    using T = decltype(z);
    const T* p = data<T>();
    for (size_t i = 0; i < out.size(); ++i) out[i] = double(p[i]);
  });
  return out;
}

Tensor Tensor::clone() const {
  Tensor t = empty(shape(), dtype());
  if (numel()) std::memcpy(t.raw(), raw(), size_t(numel()) * dtype_size(dtype()));
  return t;
}

Tensor Tensor::to(DType d) const {
  Tensor t = empty(shape(), d);
  t.copy_from(*this);
  return t;
}

void Tensor::copy_from(const Tensor& src) {
  DIVA_CHECK(src.shape() == shape(), "copy_from: shape ", src.shape(), " into ", shape());
  const int64_t n = numel();
  if (src.dtype() == dtype()) {
    if (n && raw() != src.raw()) std::memmove(raw(), src.raw(), size_t(n) * dtype_size(dtype()));
    return;
  }
  dispatch(dtype(), [&](auto zd) {
    using D = decltype(zd);
    dispatch(src.dtype(), [&](auto zs) {
      using S = decltype(zs);
      D* d = data<D>();
      const S* s = src.data<S>();
      for (int64_t i = 0; i < n; ++i) d[i] = D(s[i]);
    });
  });
}

void Tensor::convert_(DType d) {
  DIVA_CHECK(defined(), "convert_: undefined tensor");
  if (d == dtype()) return;
  Tensor c = to(d);
  impl_->storage = c.impl_->storage;
  impl_->offset = 0;
  impl_->dtype = d;
  if (impl_->grad.defined()) impl_->grad.convert_(d);
}

void Tensor::fill(double v) {
  dispatch(dtype(), [&](auto z) {
    using T = decltype(z);
    T* p = data<T>();
    const int64_t n = numel();
    for (int64_t i = 0; i < n; ++i) p[i] = T(v);
  });
}

Tensor Tensor::view(const Shape& s) const {
  DIVA_CHECK(s.numel() == numel(), "view: cannot view ", shape(), " as ", s);
  auto impl = std::make_shared<TensorImpl>();
  impl->shape = s;
  impl->dtype = impl_->dtype;
  impl->storage = impl_->storage;
  impl->offset = impl_->offset;
  return Tensor(std::move(impl));
}

bool Tensor::requires_grad() const { return defined() && impl_->requires_grad; }
Tensor& Tensor::set_requires_grad(bool on) {
  DIVA_CHECK(defined(), "set_requires_grad: undefined tensor");
  impl_->requires_grad = on;
  return *this;
}
Tensor Tensor::grad() const {
  DIVA_CHECK(defined(), "grad(): undefined tensor");
  return impl_->grad;
}
void Tensor::zero_grad() {
  if (defined()) impl_->grad = Tensor();
}
void Tensor::set_grad(const Tensor& g) {
  DIVA_CHECK(defined(), "set_grad: undefined tensor");
  DIVA_CHECK(!g.defined() || g.shape() == shape(), "set_grad: gradient ", g.shape(),
             " for tensor ", shape());
  impl_->grad = g;
}

std::string Tensor::str(int max_elems) const {
  if (!defined()) return "Tensor(undefined)";
  std::ostringstream os;
  os << "Tensor" << shape() << " " << dtype_name(dtype()) << " [";
  const int64_t n = numel();
  for (int64_t i = 0; i < n && i < max_elems; ++i) os << (i ? ", " : "") << get(i);
  if (n > max_elems) os << ", ...";
  os << "]";
  return os.str();
}

void check_same_dtype(const char* op, const Tensor& a, const Tensor& b) {
  DIVA_CHECK(a.dtype() == b.dtype(), op, ": dtype mismatch ", dtype_name(a.dtype()), a.shape(),
             " vs ", dtype_name(b.dtype()), b.shape());
}

}  // namespace diva::nn
