#pragma once
// Weights from a formula, for parity fixtures of models too large to store (the paper's
// F-Model has 23 M parameters): every tensor of a module's state gets values computed from
// a seed and the tensor's name, the same ones tools/fmodel_twin.py (formula_values) gives
// the PyTorch twin's state dict, whose names ours equal.
//
// For a tensor named `name` with n elements, value i uses
//   z = splitmix64(fnv1a64("<seed>/<name>") + (i + 1) * 0x9E3779B97F4A7C15)  (mod 2^64)
//   u = z >> 40 (24 bits),  r = (u + 0.5) / 2^23 - 1  in (-1, 1)
// and by name (leaf = the part after the last '.'):
//   num_batches_tracked           0 (not a formula tensor)
//   running_var                   0.5 + 0.25 r   (BatchNorm statistics away from 0 / 1)
//   running_mean                  0.25 r
//   mean_proj, mean_traj          0.5 r          (input normalisation)
//   std_proj, std_traj            1 + 0.5 r
//   other 1-D, leaf ends "weight" 1 + 0.25 r     (LayerNorm and BatchNorm scales)
//   other 1-D                     0.125 r        (biases)
//   everything else               r / sqrt(n / shape[0])  (1 / sqrt(fan_in))
// Every constant is dyadic, so each value is exact in double and the one rounding is the
// final one to float32: both sides get the same float32 numbers.
#include <cmath>
#include <cstdint>
#include <string>

#include "nn/module.h"
#include "nn/tensor.h"

namespace diva::test {

inline uint64_t fnv1a64(const std::string& s) {
  uint64_t h = 0xCBF29CE484222325ull;
  for (unsigned char c : s) h = (h ^ c) * 0x100000001B3ull;
  return h;
}

// r_i of the tensor whose name hash is h.
inline double formula_uniform(uint64_t h, int64_t i) {
  uint64_t z = h + uint64_t(i + 1) * 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return (double(z >> 40) + 0.5) / 8388608.0 - 1.0;
}

// Fills one tensor with the formula's float32 values (the tensor's dtype: F32, or F64
// holding those numbers); false (untouched) for num_batches_tracked.
inline bool fill_formula(nn::Tensor& t, const std::string& name, uint64_t seed) {
  const size_t dot = name.rfind('.');
  const std::string leaf = dot == std::string::npos ? name : name.substr(dot + 1);
  if (leaf == "num_batches_tracked") return false;
  const int64_t n = t.numel();
  const uint64_t h = fnv1a64(std::to_string(seed) + "/" + name);
  const bool one_d = t.dim() == 1;
  const bool ends_weight = leaf.size() >= 6 && leaf.compare(leaf.size() - 6, 6, "weight") == 0;
  // v = offset + scale * r, or r / sqrt(fan_in) (a division, as the twin computes it).
  double offset = 0, scale = 1, fan_in = 0;
  if (leaf == "running_var") offset = 0.5, scale = 0.25;
  else if (leaf == "running_mean") scale = 0.25;
  else if (name == "mean_proj" || name == "mean_traj") scale = 0.5;
  else if (name == "std_proj" || name == "std_traj") offset = 1.0, scale = 0.5;
  else if (one_d && ends_weight) offset = 1.0, scale = 0.25;
  else if (one_d) scale = 0.125;
  else fan_in = double(n / t.size(0));
  const double root = fan_in > 0 ? std::sqrt(fan_in) : 0;
  auto value = [&](int64_t i) {
    const double r = formula_uniform(h, i);
    return float(root > 0 ? r / root : offset + scale * r);
  };
  if (t.dtype() == nn::DType::F32) {
    float* p = t.data<float>();
    for (int64_t i = 0; i < n; ++i) p[i] = value(i);
  } else {
    double* p = t.data<double>();
    for (int64_t i = 0; i < n; ++i) p[i] = double(value(i));
  }
  return true;
}

// Every parameter and buffer of m; num_batches_tracked set to 0.
inline void fill_formula(nn::Module& m, uint64_t seed) {
  for (auto& [name, t] : m.state()) {
    if (!fill_formula(t, name, seed))
      for (int64_t i = 0; i < t.numel(); ++i) t.set(i, 0.0);
  }
}

}  // namespace diva::test
