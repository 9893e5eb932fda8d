#pragma once
// Small helpers shared by the tests.
#include <algorithm>
#include <cmath>
#include <functional>
#include <string>

#include "nn/error.h"
#include "nn/tensor.h"

namespace diva::test {

// The message of the diva::Error that f throws, or "" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const diva::Error& e) {
    return e.what();
  }
  return "";
}

// max |a - b| / max |b| over all elements (absolute when b is all zero): the max-norm
// relative error the parity tests use.
inline double rel_err(const nn::Tensor& a, const nn::Tensor& b) {
  DIVA_CHECK(a.shape() == b.shape(), "rel_err: shapes ", a.shape(), " and ", b.shape());
  double num = 0, den = 0;
  for (int64_t i = 0; i < a.numel(); ++i) {
    num = std::max(num, std::abs(a.get(i) - b.get(i)));
    den = std::max(den, std::abs(b.get(i)));
  }
  return den > 0 ? num / den : num;
}

// max |a - b| over all elements (shapes must agree).
inline double max_abs_diff(const nn::Tensor& a, const nn::Tensor& b) {
  DIVA_CHECK(a.shape() == b.shape(), "max_abs_diff: shapes ", a.shape(), " and ", b.shape());
  double m = 0;
  for (int64_t i = 0; i < a.numel(); ++i) m = std::max(m, std::abs(a.get(i) - b.get(i)));
  return m;
}

// mean |a - b| over all elements (shapes must agree).
inline double mean_abs_diff(const nn::Tensor& a, const nn::Tensor& b) {
  DIVA_CHECK(a.shape() == b.shape(), "mean_abs_diff: shapes ", a.shape(), " and ", b.shape());
  double s = 0;
  for (int64_t i = 0; i < a.numel(); ++i) s += std::abs(a.get(i) - b.get(i));
  return a.numel() ? s / double(a.numel()) : 0.0;
}

}  // namespace diva::test
