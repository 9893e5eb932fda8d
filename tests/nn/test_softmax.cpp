// Softmax, masked softmax and log-softmax: hand-computed values, stability for large
// logits, the fully masked row, float64 gradient checks and shape errors.
#include <cmath>
#include <limits>

#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva::nn;
using diva::test::rand64;
using V = std::vector<Tensor>;

namespace {
const double kInf = std::numeric_limits<double>::infinity();

}  // namespace

TEST_CASE("softmax: hand-computed values, rows sum to 1, large logits stay finite", "[softmax]") {
  Tensor x = Tensor::from_vector(std::vector<double>{0, std::log(3.0), 1000, 1000}, {2, 2});
  Tensor y = ops::softmax(x);
  CHECK(y.get(0) == Approx(0.25).epsilon(1e-14));
  CHECK(y.get(1) == Approx(0.75).epsilon(1e-14));
  CHECK(y.get(2) == Approx(0.5).epsilon(1e-14));  // exp(1000) would overflow unshifted
  CHECK(y.get(3) == Approx(0.5).epsilon(1e-14));
  Tensor l = ops::log_softmax(x);
  CHECK(l.get(0) == Approx(std::log(0.25)).epsilon(1e-14));
  CHECK(l.get(1) == Approx(std::log(0.75)).epsilon(1e-14));
  CHECK(l.get(2) == Approx(std::log(0.5)).epsilon(1e-12));  // 1000 - lse loses ~1 ulp of 1000
  // Float32 agrees with float64 on a wider random case.
  Tensor r = rand64({4, 7, 9}, 3, 5.0);
  Tensor y64 = ops::softmax(r), y32 = ops::softmax(r.to(DType::F32));
  CHECK(diva::test::max_rel_diff(y32.to(DType::F64), y64) < 1e-6);
  Tensor l32 = ops::log_softmax(r.to(DType::F32));
  CHECK(diva::test::max_rel_diff(l32.to(DType::F64), ops::log_softmax(r)) < 1e-5);
  Tensor rows = ops::sum(y64, {-1});
  for (int64_t i = 0; i < rows.numel(); ++i) CHECK(rows.get(i) == Approx(1.0).epsilon(1e-13));
}

TEST_CASE("softmax: a large input takes the threaded path and matches per-row values", "[softmax]") {
  Tensor x = rand64({300, 200}, 4, 3.0);  // 60000 elements > the parallel threshold
  Tensor y = ops::softmax(x);
  Tensor first = ops::softmax(ops::slice(x, 0, 299, 300));
  for (int64_t j = 0; j < 200; ++j) REQUIRE(y.get(299 * 200 + j) == first.get(j));
}

TEST_CASE("masked_softmax: -inf keys get zero weight; a fully masked row gives zeros", "[softmax]") {
  // scores (B=2, H=1, T=2, S=3); key mask (B, 1, 1, S): sample 1 masks every key.
  Tensor x = Tensor::from_vector(std::vector<double>{1, 2, 3, 0, 0, 0, 5, 6, 7, 1, 1, 1}, {2, 1, 2, 3});
  Tensor mask = Tensor::from_vector(std::vector<double>{0, 0, -kInf, -kInf, -kInf, -kInf}, {2, 1, 1, 3});
  Tensor y = ops::masked_softmax(x, mask);
  const double e = std::exp(1.0);
  CHECK(y.get(0) == Approx(1 / (1 + e)).epsilon(1e-14));
  CHECK(y.get(1) == Approx(e / (1 + e)).epsilon(1e-14));
  CHECK(y.get(2) == 0.0);
  CHECK(y.get(3) == Approx(0.5).epsilon(1e-14));
  for (int64_t i = 6; i < 12; ++i) CHECK(y.get(i) == 0.0);
  // The gradient through a fully masked row is exactly zero, never NaN.
  Tensor xg = x.clone().set_requires_grad(true);
  Tensor loss = ops::sum(ops::mul(ops::masked_softmax(xg, mask), rand64({2, 1, 2, 3}, 5)));
  backward(loss);
  for (int64_t i = 0; i < 12; ++i) REQUIRE(std::isfinite(xg.grad().get(i)));
  for (int64_t i = 6; i < 12; ++i) CHECK(xg.grad().get(i) == 0.0);
  CHECK(xg.grad().get(2) == 0.0);
  // Float32 gives the same zeros.
  Tensor y32 = ops::masked_softmax(x.to(DType::F32), mask.to(DType::F32));
  for (int64_t i = 6; i < 12; ++i) CHECK(y32.get(i) == 0.0);
}

TEST_CASE("gradcheck: softmax and log_softmax on several shapes", "[softmax][grad]") {
  const Shape shapes[] = {{5}, {3, 4}, {2, 3, 1}, {1, 1, 6}, {2, 2, 3, 5}};
  for (const Shape& s : shapes) {
    Tensor x = rand64(s, 7, 2.0);
    CHECK_GRAD("softmax " + s.str(), [](const V& v) { return ops::softmax(v[0]); }, V{x});
    CHECK_GRAD("log_softmax " + s.str(), [](const V& v) { return ops::log_softmax(v[0]); }, V{x});
  }
}

TEST_CASE("gradcheck: masked_softmax with finite, -inf and fully masked rows", "[softmax][grad]") {
  // Learned additive bias broadcast over the batch: gradients to both x and the mask.
  Tensor x = rand64({2, 3, 4}, 8), bias = rand64({3, 4}, 9);
  CHECK_GRAD("masked_softmax learned bias", [](const V& v) { return ops::masked_softmax(v[0], v[1]); },
             V{x, bias});
  Tensor bias_row = rand64({2, 1, 4}, 10);
  CHECK_GRAD("masked_softmax per-sample bias", [](const V& v) { return ops::masked_softmax(v[0], v[1]); },
             V{x, bias_row});
  // Key mask with -inf entries (a constant) and one fully masked sample.
  Tensor km = Tensor::from_vector(std::vector<double>{0, -kInf, 0, 0, -kInf, -kInf, -kInf, -kInf},
                                  {2, 1, 4});
  CHECK_GRAD("masked_softmax key mask", [km](const V& v) { return ops::masked_softmax(v[0], km); }, V{x});
  Tensor scores = rand64({2, 2, 3, 4}, 11);
  Tensor km4 = km.view({2, 1, 1, 4});
  CHECK_GRAD("masked_softmax attention", [km4](const V& v) { return ops::masked_softmax(v[0], km4); },
             V{scores});
}

TEST_CASE("softmax: errors name the op and the shapes", "[softmax]") {
  Tensor x = Tensor::zeros({2, 3, 4}, DType::F64);
  const std::string m = error_of([&] { ops::masked_softmax(x, Tensor::zeros({2, 5}, DType::F64)); });
  CHECK(m.find("masked_softmax") != std::string::npos);
  CHECK(m.find("(2, 5)") != std::string::npos);
  CHECK(m.find("(2, 3, 4)") != std::string::npos);
  CHECK_THROWS_AS(ops::masked_softmax(x, Tensor::zeros({4})), diva::Error);  // dtype
  CHECK_THROWS_AS(ops::softmax(Tensor::scalar(1.0)), diva::Error);
  CHECK_THROWS_AS(ops::log_softmax(Tensor::scalar(1.0)), diva::Error);
  // A mask that would grow the output is rejected, not silently broadcast.
  CHECK_THROWS_AS(ops::masked_softmax(Tensor::zeros({3, 4}, DType::F64), x), diva::Error);
}
