#pragma once
// Tensor: a dense, row-major, contiguous array with an outermost-first shape, like
// PyTorch and HDF5: (B, T, C) has C varying fastest. The element type is a runtime dtype,
// float32 for training and inference, float64 for gradient checks and parity tests; ops
// dispatch on it, so modules and models are written once for both.
//
// Storage is shared by reference: copying a Tensor copies a handle. reshape() and
// narrowing along dim 0 are views over the same storage; everything else allocates.
// Storage comes from a size-keyed caching pool, so a training step that repeats the same
// shapes re-uses the previous step's buffers instead of faulting in fresh pages.
#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <initializer_list>
#include <memory>
#include <string>
#include <vector>

#include "nn/error.h"

namespace diva::nn {

enum class DType : uint8_t { F32, F64 };
const char* dtype_name(DType d);
inline size_t dtype_size(DType d) { return d == DType::F32 ? 4 : 8; }
template <class T> constexpr DType dtype_of();
template <> constexpr DType dtype_of<float>() { return DType::F32; }
template <> constexpr DType dtype_of<double>() { return DType::F64; }

// Shape: up to 8 dimensions, stored inline (no heap allocation per tensor).
class Shape {
 public:
  static constexpr int kMaxDims = 8;
  Shape() = default;
  Shape(std::initializer_list<int64_t> dims);
  explicit Shape(const std::vector<int64_t>& dims);
  int size() const { return n_; }
  int64_t operator[](int i) const { return d_[i]; }
  int64_t& operator[](int i) { return d_[i]; }
  // Negative indices count from the end, as in PyTorch (shape[-1] is the last dim).
  int64_t at(int i) const;
  int64_t numel() const;
  void push_back(int64_t v);
  std::vector<int64_t> vec() const { return {d_.begin(), d_.begin() + n_}; }
  std::string str() const;  // "(2, 3, 4)"
  bool operator==(const Shape& o) const;
  bool operator!=(const Shape& o) const { return !(*this == o); }

 private:
  std::array<int64_t, kMaxDims> d_{};
  int n_ = 0;
};
std::ostream& operator<<(std::ostream& os, const Shape& s);

// Normalises a possibly negative dim index against rank `rank`; throws when out of range.
int normalize_dim(int dim, int rank, const char* op);

// Raw storage block from the caching pool, 64-byte aligned.
class Storage {
 public:
  explicit Storage(size_t bytes);
  ~Storage();
  Storage(const Storage&) = delete;
  Storage& operator=(const Storage&) = delete;
  // Mutable access counts as a write: it advances version().
  void* data() {
    version_.fetch_add(1, std::memory_order_relaxed);
    return ptr_;
  }
  const void* data() const { return ptr_; }
  size_t bytes() const { return bytes_; }
  uint64_t version() const { return version_.load(std::memory_order_relaxed); }

 private:
  friend class Tensor;
  void* ptr_ = nullptr;
  size_t bytes_ = 0;
  std::atomic<uint64_t> version_{0};
  // One value derived from the contents (Tensor::derived), valid at derived_version_.
  std::shared_ptr<const void> derived_;
  uint64_t derived_key_ = 0, derived_version_ = 0;
};

// Pool statistics and control (the pool is process-wide and thread-safe).
struct PoolStats {
  size_t cached_bytes = 0, live_bytes = 0, hits = 0, misses = 0;
};
PoolStats pool_stats();
void pool_release_cached();  // returns every cached block to the system

struct TensorImpl;

class Tensor {
 public:
  Tensor() = default;

  // Factories. `empty` leaves the contents uninitialised.
  static Tensor empty(const Shape& shape, DType dtype = DType::F32);
  static Tensor zeros(const Shape& shape, DType dtype = DType::F32);
  static Tensor ones(const Shape& shape, DType dtype = DType::F32);
  static Tensor full(const Shape& shape, double value, DType dtype = DType::F32);
  static Tensor scalar(double value, DType dtype = DType::F32);
  static Tensor from_vector(const std::vector<float>& v, const Shape& shape);
  static Tensor from_vector(const std::vector<double>& v, const Shape& shape);
  static Tensor zeros_like(const Tensor& t) { return zeros(t.shape(), t.dtype()); }
  static Tensor empty_like(const Tensor& t) { return empty(t.shape(), t.dtype()); }

  bool defined() const { return impl_ != nullptr; }
  const Shape& shape() const;
  int dim() const { return shape().size(); }
  int64_t size(int d) const { return shape().at(d); }
  int64_t numel() const;
  DType dtype() const;
  bool is_f64() const { return dtype() == DType::F64; }

  // Typed access; throws when T does not match the dtype.
  template <class T> T* data();
  template <class T> const T* data() const;
  void* raw();
  const void* raw() const;
  // A value computed from this tensor's contents (gemm's packed weight panels), cached
  // with its storage: make() runs only when nothing is cached under `key` or the storage
  // has been written since. Every mutable access (data<T>() or raw() on a non-const
  // handle) counts as a write; reads through const handles do not. Thread-safe.
  std::shared_ptr<const void> derived(uint64_t key, const std::function<std::shared_ptr<const void>()>& make) const;
  // Scalar read/write by flat index (slow path, for tests and small tensors).
  double get(int64_t flat) const;
  void set(int64_t flat, double v);
  double item() const;  // the value of a one-element tensor
  std::vector<double> to_vector() const;

  // Deep copy (not recorded on the tape), and dtype conversion (a copy).
  Tensor clone() const;
  Tensor to(DType d) const;
  // Copies src's values into this tensor in place (same shape; dtypes may differ).
  void copy_from(const Tensor& src);
  void fill(double v);
  // Converts this value to dtype d in place: every handle to it sees the new dtype
  // (modules use it so members and the parameter registry stay one object).
  void convert_(DType d);

  // View sharing storage with a new shape (same numel). Not recorded: use ops::reshape
  // inside differentiable code.
  Tensor view(const Shape& shape) const;

  // Autograd: a leaf that requires a gradient collects it in grad() on backward().
  bool requires_grad() const;
  Tensor& set_requires_grad(bool on);
  Tensor grad() const;  // undefined tensor when no gradient has been accumulated
  void zero_grad();     // drops the accumulated gradient
  void set_grad(const Tensor& g);

  // Identity for the tape; two handles to the same value compare equal.
  bool same(const Tensor& o) const { return impl_ == o.impl_; }
  TensorImpl* impl() const { return impl_.get(); }
  const std::shared_ptr<TensorImpl>& impl_ptr() const { return impl_; }
  std::string str(int max_elems = 16) const;  // short printable summary

 private:
  explicit Tensor(std::shared_ptr<TensorImpl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<TensorImpl> impl_;
  friend struct TensorImpl;
};

struct TensorImpl {
  Shape shape;
  DType dtype = DType::F32;
  std::shared_ptr<Storage> storage;
  size_t offset = 0;  // in elements
  bool requires_grad = false;
  Tensor grad;  // accumulated leaf gradient
  // Tape bookkeeping: slot of this value on the tape of epoch `tape_epoch`.
  uint64_t tape_epoch = 0;
  int64_t tape_slot = -1;

  static Tensor make(const Shape& shape, DType dtype);
  static Tensor wrap(std::shared_ptr<TensorImpl> impl) { return Tensor(std::move(impl)); }
};

// Calls f(T{}) with T = float or double, matching the dtype.
template <class F>
decltype(auto) dispatch(DType d, F&& f) {
  if (d == DType::F32) return f(float{});
  return f(double{});
}

// Throws unless every tensor has dtype d; `op` names the caller.
void check_same_dtype(const char* op, const Tensor& a, const Tensor& b);

template <class T>
T* Tensor::data() {
  DIVA_CHECK(defined(), "data(): undefined tensor");
  DIVA_CHECK(dtype() == dtype_of<T>(), "data(): tensor is ", dtype_name(dtype()),
             ", asked for ", dtype_name(dtype_of<T>()));
  return static_cast<T*>(raw());
}
template <class T>
const T* Tensor::data() const {
  DIVA_CHECK(defined(), "data(): undefined tensor");
  DIVA_CHECK(dtype() == dtype_of<T>(), "data(): tensor is ", dtype_name(dtype()),
             ", asked for ", dtype_name(dtype_of<T>()));
  return static_cast<const T*>(raw());
}

}  // namespace diva::nn
