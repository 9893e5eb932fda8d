#pragma once
// Float64 gradient check by random projection: L(x) = sum(f(x) * R) for a fixed random R.
// One backward pass gives dL/dx for every input; central differences of L give the same
// numerically. The check names the op, the input and the first bad element.
#include <functional>
#include <string>
#include <vector>

#include <catch2/catch.hpp>

#include "nn/nn.h"

namespace diva::test {

struct GradCheckOptions {
  double eps = 1e-6;   // central-difference step
  double atol = 1e-6;  // |analytic - numeric| <= atol + rtol * |numeric|
  double rtol = 1e-5;
  uint64_t seed = 1234;  // of the projection tensor R
  // Large inputs (network parameters): check this many elements per input, spread
  // evenly; -1 checks every element.
  int64_t max_checks_per_input = -1;
};

struct GradCheckResult {
  bool ok = true;
  std::string message;
};

using Fn = std::function<nn::Tensor(const std::vector<nn::Tensor>&)>;

// `inputs` must be float64; every input that has requires_grad set is checked.
GradCheckResult gradcheck(const std::string& name, const Fn& f, const std::vector<nn::Tensor>& inputs,
                          const GradCheckOptions& opt = {});

// A float64 tensor of the given values (row-major), no gradient.
nn::Tensor vec64(const std::vector<double>& values, const nn::Shape& shape);
// Random float64 tensor with entries N(0, scale^2), requires_grad set.
nn::Tensor rand64(const nn::Shape& shape, uint64_t seed, double scale = 1.0);
// Entries uniform in [lo, hi], requires_grad set.
nn::Tensor uniform64(const nn::Shape& shape, uint64_t seed, double lo, double hi);

// Max relative error between two tensors: max |a - b| / max(1, max |b|) elementwise scale.
double max_rel_diff(const nn::Tensor& a, const nn::Tensor& b);

}  // namespace diva::test

#define CHECK_GRAD(name, f, inputs, ...)                                              \
  do {                                                                                \
    auto _r = ::diva::test::gradcheck(name, f, inputs, ##__VA_ARGS__);                 \
    INFO(_r.message);                                                                 \
    CHECK(_r.ok);                                                                     \
  } while (0)
