// Losses: hand-computed values (weights and masks included), PyTorch's BCE clamp at
// p = 0 and 1, both KL reductions, float64 gradient checks away from the kinks, errors.
#include <cmath>

#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "nn/ops/loss.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva::nn;
using diva::test::rand64;
using diva::test::vec64;
using diva::test::uniform64;
using V = std::vector<Tensor>;

TEST_CASE("l1 and mse: hand-computed means, weights and masks", "[loss]") {
  Tensor p = vec64({1, 2, 3, 4}, {2, 2}), t = vec64({0, 4, 3, 5}, {2, 2});
  CHECK(ops::l1_loss(p, t).item() == Approx((1 + 2 + 0 + 1) / 4.0));
  CHECK(ops::mse_loss(p, t).item() == Approx((1 + 4 + 0 + 1) / 4.0));
  // A (2, 1) row weight broadcasts; the mean still divides by all 4 elements.
  Tensor w = vec64({2, 0}, {2, 1});
  CHECK(ops::l1_loss(p, t, w).item() == Approx((2 * 1 + 2 * 2) / 4.0));
  CHECK(ops::mse_loss(p, t, w).item() == Approx((2 * 1 + 2 * 4) / 4.0));
  Tensor m = vec64({1, 0, 1, 1}, {2, 2});
  CHECK(ops::mse_loss(p, t, m).item() == Approx((1 + 0 + 1) / 4.0));
  // Float32 and a size that takes the threaded, blocked reduction.
  Tensor a = rand64({300, 250}, 1), b = rand64({300, 250}, 2);
  double want = 0;
  for (int64_t i = 0; i < a.numel(); ++i) want += (a.get(i) - b.get(i)) * (a.get(i) - b.get(i));
  want /= double(a.numel());
  CHECK(ops::mse_loss(a, b).item() == Approx(want).epsilon(1e-12));
  CHECK(ops::mse_loss(a.to(DType::F32), b.to(DType::F32)).item() == Approx(want).epsilon(1e-5));
}

TEST_CASE("bce: values, PyTorch's log clamp at 0 and 1, finite gradients there", "[loss]") {
  Tensor p = vec64({0.9, 0.2, 0.5}, {3}), t = vec64({1, 0, 0.3}, {3});
  const double want = -(std::log(0.9) + std::log(0.8) + 0.3 * std::log(0.5) + 0.7 * std::log(0.5)) / 3;
  CHECK(ops::bce_loss(p, t).item() == Approx(want).epsilon(1e-14));
  // p = 0 with target 1 and p = 1 with target 0: each log clamps to -100.
  Tensor pe = vec64({0, 1, 0, 1}, {4}), te = vec64({1, 0, 0, 1}, {4});
  CHECK(ops::bce_loss(pe, te).item() == Approx(200.0 / 4));
  Tensor pg = pe.clone().set_requires_grad(true);
  backward(ops::bce_loss(pg, te));
  for (int64_t i = 0; i < 4; ++i) CHECK(std::isfinite(pg.grad().get(i)));
  // (p - t) / max(p (1 - p), 1e-12) / n at p = 0, t = 1.
  CHECK(pg.grad().get(0) == Approx(-1e12 / 4));
  CHECK(pg.grad().get(2) == 0.0);
  Tensor w = vec64({2, 0, 1}, {3});
  CHECK(ops::bce_loss(p, t, w).item() == Approx(-(2 * std::log(0.9) + std::log(0.5)) / 3).epsilon(1e-14));
}

TEST_CASE("kl_normal: both reductions, zero at the prior", "[loss]") {
  Tensor mu = vec64({1, 0, 0, 2}, {2, 2}), lv = vec64({0, std::log(2.0), 0, 0}, {2, 2});
  // Per-element terms 1 + lv - mu^2 - exp(lv): -1, log 2 - 1, 0, -4.
  const double sum = -1 + (std::log(2.0) - 1) + 0 - 4;
  CHECK(ops::kl_normal(mu, lv).item() == Approx(-0.5 * sum / 2).epsilon(1e-14));
  CHECK(ops::kl_normal(mu, lv, ops::KLReduction::BatchMean).item() == Approx(-0.5 * sum / 2).epsilon(1e-14));
  CHECK(ops::kl_normal(mu, lv, ops::KLReduction::ElementMean).item() == Approx(-0.5 * sum / 4).epsilon(1e-14));
  Tensor z = Tensor::zeros({3, 5}, DType::F64);
  CHECK(ops::kl_normal(z, z).item() == 0.0);
  CHECK(ops::kl_normal(mu.to(DType::F32), lv.to(DType::F32)).item() == Approx(-0.5 * sum / 2).epsilon(1e-6));
}

TEST_CASE("gradcheck: losses on several shapes, weights included", "[loss][grad]") {
  const Shape shapes[] = {{1}, {4}, {2, 3}, {2, 3, 2}};
  for (const Shape& s : shapes) {
    // Keep |pred - target| >= 0.1 so l1 stays off its kink.
    Tensor p = rand64(s, 3), t = rand64(s, 4);
    {
      NoGrad ng;
      for (int64_t i = 0; i < p.numel(); ++i)
        if (std::abs(p.get(i) - t.get(i)) < 0.1) p.set(i, t.get(i) + 0.5);
    }
    CHECK_GRAD("l1 " + s.str(), [](const V& v) { return ops::l1_loss(v[0], v[1]); }, V{p, t});
    CHECK_GRAD("mse " + s.str(), [](const V& v) { return ops::mse_loss(v[0], v[1]); }, V{p, t});
    Tensor prob = uniform64(s, 5, 0.05, 0.95), target = uniform64(s, 6, 0.0, 1.0);
    CHECK_GRAD("bce " + s.str(), [](const V& v) { return ops::bce_loss(v[0], v[1]); }, V{prob, target});
    Tensor mu = rand64(s, 7), lv = rand64(s, 8, 0.5);
    CHECK_GRAD("kl batch mean " + s.str(), [](const V& v) { return ops::kl_normal(v[0], v[1]); }, V{mu, lv});
    CHECK_GRAD("kl element mean " + s.str(),
               [](const V& v) { return ops::kl_normal(v[0], v[1], ops::KLReduction::ElementMean); }, V{mu, lv});
  }
  // Learned or broadcast weights get a gradient too.
  Tensor p = rand64({2, 3}, 9), t = rand64({2, 3}, 10), w = uniform64({3}, 11, 0.5, 2.0);
  CHECK_GRAD("mse weighted", [](const V& v) { return ops::mse_loss(v[0], v[1], v[2]); }, V{p, t, w});
  Tensor prob = uniform64({2, 3}, 12, 0.1, 0.9), target = uniform64({2, 3}, 13, 0, 1);
  CHECK_GRAD("bce weighted", [](const V& v) { return ops::bce_loss(v[0], v[1], v[2]); }, V{prob, target, w});
  Tensor pa = uniform64({2, 3}, 14, 3, 6), ta = uniform64({2, 3}, 15, -1, 1);  // off the kink
  Tensor mask = vec64({1, 0, 1, 1, 1, 0}, {2, 3});
  CHECK_GRAD("l1 masked", [mask](const V& v) { return ops::l1_loss(v[0], v[1], mask); }, V{pa, ta});
}

TEST_CASE("losses: errors name the op and the shapes", "[loss]") {
  Tensor a = Tensor::zeros({2, 3}, DType::F64), b = Tensor::zeros({3, 2}, DType::F64);
  std::string m = error_of([&] { ops::mse_loss(a, b); });
  CHECK(m.find("mse_loss") != std::string::npos);
  CHECK(m.find("(2, 3)") != std::string::npos);
  CHECK(m.find("(3, 2)") != std::string::npos);
  CHECK_THROWS_AS(ops::l1_loss(a, a, Tensor::ones({2}, DType::F64)), diva::Error);
  CHECK_THROWS_AS(ops::l1_loss(a, Tensor::zeros({2, 3})), diva::Error);  // dtype
  m = error_of([&] { ops::bce_loss(vec64({0.5, 1.5}, {2}), vec64({0, 1}, {2})); });
  CHECK(m.find("bce_loss") != std::string::npos);
  CHECK(m.find("element 1") != std::string::npos);
  CHECK_THROWS_AS(ops::bce_loss(vec64({NAN}, {1}), vec64({0}, {1})), diva::Error);
  CHECK_THROWS_AS(ops::kl_normal(a, b), diva::Error);
  CHECK_THROWS_AS(ops::kl_normal(Tensor::scalar(0.0, DType::F64), Tensor::scalar(0.0, DType::F64)), diva::Error);
}
