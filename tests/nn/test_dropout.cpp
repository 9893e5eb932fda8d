// Dropout: keep rate and scaling, determinism from the seed, identity in eval and at
// p = 0, the fixed-mask variant with its gradient check, and argument errors.
#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "nn/ops/dropout.h"
#include "support/gradcheck.h"

using namespace diva::nn;
using diva::test::rand64;
using V = std::vector<Tensor>;

TEST_CASE("dropout: inverted scaling, keep rate, seed determinism", "[dropout]") {
  Tensor x = Tensor::ones({200, 250});
  Rng rng(42);
  Tensor y = ops::dropout(x, 0.3, true, rng);
  int64_t kept = 0;
  for (int64_t i = 0; i < y.numel(); ++i) {
    const double v = y.get(i);
    REQUIRE((v == 0.0 || v == Approx(1 / 0.7).epsilon(1e-6)));
    kept += v != 0.0;
  }
  // 50000 draws: the kept fraction is 0.7 +- 0.01 with overwhelming probability.
  CHECK(double(kept) / 50000 == Approx(0.7).margin(0.01));
  Rng again(42);
  Tensor y2 = ops::dropout(x, 0.3, true, again);
  CHECK(y2.to_vector() == y.to_vector());
  Tensor y3 = ops::dropout(x, 0.3, true, rng);  // the stream moved on: a new mask
  CHECK(y3.to_vector() != y.to_vector());
  // The mean is preserved in expectation.
  CHECK(ops::mean(y).item() == Approx(1.0).margin(0.02));
}

TEST_CASE("dropout: eval and p = 0 are the identity and draw nothing; p = 1 zeroes", "[dropout]") {
  Tensor x = rand64({3, 4}, 1);
  Rng rng(3);
  const auto before = rng.state();
  CHECK(ops::dropout(x, 0.5, false, rng).same(x));
  CHECK(ops::dropout(x, 0.0, true, rng).same(x));
  CHECK(rng.state() == before);
  Tensor z = ops::dropout(x, 1.0, true, rng);
  for (int64_t i = 0; i < z.numel(); ++i) CHECK(z.get(i) == 0.0);
}

TEST_CASE("dropout: the gradient flows through the kept entries only", "[dropout][grad]") {
  Tensor x = rand64({4, 5}, 2);
  Rng rng(9);
  Tensor y = ops::dropout(x, 0.4, true, rng);
  backward(ops::sum(y));
  for (int64_t i = 0; i < x.numel(); ++i) {
    const double keep = y.get(i) / x.get(i);  // 0 or 1 / 0.6
    CHECK(x.grad().get(i) == Approx(keep).epsilon(1e-12));
  }
  // Gradcheck with the noise held fixed: the same seed gives the same mask on every call.
  CHECK_GRAD("dropout fixed seed", [](const V& v) {
    Rng r(11);
    return ops::dropout(v[0], 0.25, true, r);
  }, V{rand64({3, 7}, 3)});
}

TEST_CASE("dropout_mask: values, broadcast masks, gradcheck, errors", "[dropout][grad]") {
  Tensor x = Tensor::from_vector(std::vector<double>{1, 2, 3, 4}, {2, 2});
  Tensor m = Tensor::from_vector(std::vector<double>{1, 0, 0, 1}, {2, 2});
  CHECK(ops::dropout_mask(x, m, 0.5).to_vector() == std::vector<double>{2, 0, 0, 8});
  CHECK(ops::dropout_mask(x, m, 0.0).to_vector() == std::vector<double>{1, 0, 0, 4});
  Tensor xb = rand64({2, 3, 4}, 4);
  Tensor chan = Tensor::from_vector(std::vector<double>{1, 0, 1, 1, 1, 0, 0, 1}, {2, 1, 4});
  CHECK_GRAD("dropout_mask", [m](const V& v) { return ops::dropout_mask(v[0], m, 0.2); }, V{rand64({2, 2}, 5)});
  CHECK_GRAD("dropout_mask channel mask", [chan](const V& v) { return ops::dropout_mask(v[0], chan, 0.3); },
             V{xb});
  CHECK_THROWS_AS(ops::dropout_mask(x, Tensor::from_vector(std::vector<double>{1, 0.5, 0, 1}, {2, 2}), 0.5),
                  diva::Error);
  CHECK_THROWS_AS(ops::dropout_mask(x, Tensor::ones({3}, DType::F64), 0.5), diva::Error);
  CHECK_THROWS_AS(ops::dropout_mask(x, Tensor::ones({2, 2}), 0.5), diva::Error);  // dtype
  CHECK_THROWS_AS(ops::dropout_mask(x, m, 1.0), diva::Error);
  Rng rng(1);
  try {
    ops::dropout(x, 1.5, true, rng);
    FAIL("no error");
  } catch (const diva::Error& e) {
    const std::string s = e.what();
    CHECK(s.find("dropout") != std::string::npos);
    CHECK(s.find("(2, 2)") != std::string::npos);
  }
}
