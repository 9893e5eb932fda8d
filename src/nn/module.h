#pragma once
// Module: a plain class that owns named parameters, buffers and child modules, in
// registration order. Names are dotted paths ("encoder.layers.0.self_attn.in_proj_weight")
// and are what checkpoints store, so renaming a member breaks loading loudly.
//
// Members hold Tensor handles to the same values as the registry; in-place operations
// (loading, dtype conversion, optimizer steps) keep both in sync.
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::nn {

using NamedTensors = std::vector<std::pair<std::string, Tensor>>;

class Module {
 public:
  explicit Module(std::string type_name) : type_name_(std::move(type_name)) {}
  virtual ~Module() = default;
  Module(const Module&) = delete;
  Module& operator=(const Module&) = delete;

  const std::string& type_name() const { return type_name_; }

  NamedTensors named_parameters(const std::string& prefix = "") const;
  NamedTensors named_buffers(const std::string& prefix = "") const;
  // Parameters then buffers: everything a checkpoint stores for the module.
  NamedTensors state(const std::string& prefix = "") const;
  std::vector<std::pair<std::string, Module*>> named_children() const;
  std::vector<Tensor> parameters() const;
  int64_t num_parameters() const;

  // Training mode, recursively. Subclasses that need to react override on_train().
  void train(bool on = true);
  void eval() { train(false); }
  bool is_training() const { return training_; }

  // Converts every parameter and buffer (and gradient) to dtype d, recursively.
  void to(DType d);
  DType dtype() const;  // of the first parameter (F32 when there is none)
  void zero_grad();

  // One line per child with its parameter count: "encoder (TransformerEncoder): 1,579,008".
  std::string summary(int depth = 2) const;

 protected:
  Tensor& register_parameter(const std::string& name, Tensor t);
  Tensor& register_buffer(const std::string& name, Tensor t);
  template <class M>
  std::shared_ptr<M> register_module(const std::string& name, std::shared_ptr<M> m) {
    check_name(name);
    children_.emplace_back(name, m);
    return m;
  }
  virtual void on_train(bool) {}

 private:
  void check_name(const std::string& name) const;
  void summary_into(std::string& out, const std::string& prefix, int depth) const;
  std::string type_name_;
  bool training_ = true;
  NamedTensors params_, buffers_;
  std::vector<std::pair<std::string, std::shared_ptr<Module>>> children_;
};

// Dotted state name <-> HDF5 path: "enc.linear1.weight" <-> "enc/linear1/weight".
std::string name_to_path(const std::string& dotted);
std::string path_to_name(const std::string& path);

// PyTorch's default Linear/Conv initialisation: U(-1/sqrt(fan_in), 1/sqrt(fan_in)), which is
// kaiming_uniform(a = sqrt(5)) for the weight and the bias rule alike.
Tensor init_uniform_fan_in(const Shape& shape, int64_t fan_in, Rng& rng);
// Xavier/Glorot uniform: U(-a, a), a = sqrt(6 / (fan_in + fan_out)).
Tensor init_xavier_uniform(const Shape& shape, int64_t fan_in, int64_t fan_out, Rng& rng);

}  // namespace diva::nn
