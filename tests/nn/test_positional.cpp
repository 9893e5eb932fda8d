// Sinusoidal positional encoding: the tutorial's formula at hand-picked entries, both
// dtypes, odd widths, and that it is a constant.
#include <cmath>

#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "nn/ops/positional.h"

using namespace diva::nn;

TEST_CASE("sinusoidal_encoding: values follow sin/cos(t / 10000^(2i/d))", "[positional]") {
  const int64_t T = 29, d = 8;
  Tensor pe = ops::sinusoidal_encoding(T, d, DType::F64);
  CHECK(pe.shape() == Shape({T, d}));
  CHECK(!pe.requires_grad());
  for (int64_t j = 0; j < d; ++j) CHECK(pe.get(j) == (j % 2 == 0 ? 0.0 : 1.0));  // t = 0
  CHECK(pe.get(1 * d + 0) == Approx(std::sin(1.0)).epsilon(1e-15));
  CHECK(pe.get(1 * d + 1) == Approx(std::cos(1.0)).epsilon(1e-15));
  // t = 5, i = 1: frequency 10000^(-2/8) = 0.1.
  CHECK(pe.get(5 * d + 2) == Approx(std::sin(0.5)).epsilon(1e-14));
  CHECK(pe.get(5 * d + 3) == Approx(std::cos(0.5)).epsilon(1e-14));
  // t = 28, i = 3: frequency 10000^(-6/8) = 0.001.
  CHECK(pe.get(28 * d + 6) == Approx(std::sin(0.028)).epsilon(1e-13));
  CHECK(pe.get(28 * d + 7) == Approx(std::cos(0.028)).epsilon(1e-13));
  Tensor pe32 = ops::sinusoidal_encoding(T, d, DType::F32);
  CHECK(pe32.dtype() == DType::F32);
  for (int64_t i = 0; i < pe.numel(); ++i) REQUIRE(pe32.get(i) == Approx(pe.get(i)).margin(1e-7));
}

TEST_CASE("sinusoidal_encoding: odd width, T = 1, added by broadcasting, errors", "[positional]") {
  Tensor pe = ops::sinusoidal_encoding(3, 5, DType::F64);
  // Column 4 is the sine of frequency 10000^(-4/5) with no cosine after it.
  CHECK(pe.get(2 * 5 + 4) == Approx(std::sin(2 * std::pow(10000.0, -0.8))).epsilon(1e-14));
  CHECK(ops::sinusoidal_encoding(1, 4, DType::F64).to_vector() == std::vector<double>{0, 1, 0, 1});
  Tensor x = Tensor::zeros({2, 3, 5}, DType::F64).set_requires_grad(true);
  Tensor y = ops::add(x, pe);
  CHECK(y.get(15 + 2 * 5 + 4) == pe.get(2 * 5 + 4));
  backward(ops::sum(y));
  CHECK(x.grad().get(0) == 1.0);
  CHECK_THROWS_AS(ops::sinusoidal_encoding(4, 0), diva::Error);
  CHECK_THROWS_AS(ops::sinusoidal_encoding(-1, 4), diva::Error);
}
