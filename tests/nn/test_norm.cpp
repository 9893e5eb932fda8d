// Layer norm and batch norm: hand-computed values, the running-statistics update rule
// (unbiased variance, momentum), train vs eval, float64 gradient checks and shape errors.
#include <cmath>

#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva::nn;
using diva::test::rand64;
using diva::test::vec64;
using diva::test::uniform64;
using V = std::vector<Tensor>;

TEST_CASE("layer_norm: hand-computed values with and without the affine part", "[norm]") {
  Tensor x = vec64({1, 2, 3, 4, 10, 10, 10, 10}, {2, 4});
  Tensor y = ops::layer_norm(x, Tensor(), Tensor(), 1e-5);
  const double r = 1 / std::sqrt(1.25 + 1e-5);  // biased variance of 1..4 is 1.25
  const double want[] = {-1.5 * r, -0.5 * r, 0.5 * r, 1.5 * r, 0, 0, 0, 0};
  for (int i = 0; i < 8; ++i) CHECK(y.get(i) == Approx(want[i]).epsilon(1e-13).margin(1e-15));
  Tensor w = vec64({1, 2, 3, 4}, {4}), b = vec64({0, 1, 0, -1}, {4});
  Tensor ya = ops::layer_norm(x, w, b, 1e-5);
  CHECK(ya.get(1) == Approx(-0.5 * r * 2 + 1).epsilon(1e-13));
  CHECK(ya.get(7) == Approx(-1.0).epsilon(1e-13));  // a constant row maps to the bias
  // Float32 agrees on a larger input that takes the threaded path.
  Tensor big = rand64({128, 3, 256}, 2, 3.0);
  Tensor wb = rand64({256}, 3), bb = rand64({256}, 4);
  Tensor y64 = ops::layer_norm(big, wb, bb);
  Tensor y32 = ops::layer_norm(big.to(DType::F32), wb.to(DType::F32), bb.to(DType::F32));
  CHECK(diva::test::max_rel_diff(y32.to(DType::F64), y64) < 2e-5);
}

TEST_CASE("gradcheck: layer_norm on several shapes", "[norm][grad]") {
  const Shape shapes[] = {{5}, {3, 4}, {2, 3, 6}, {1, 1, 2}};
  for (const Shape& s : shapes) {
    const int64_t C = s[s.size() - 1];
    Tensor x = rand64(s, 5, 2.0), w = rand64({C}, 6), b = rand64({C}, 7);
    CHECK_GRAD("layer_norm affine " + s.str(), [](const V& v) { return ops::layer_norm(v[0], v[1], v[2]); },
               V{x, w, b});
    CHECK_GRAD("layer_norm plain " + s.str(),
               [](const V& v) { return ops::layer_norm(v[0], Tensor(), Tensor(), 1e-3); }, V{x});
    CHECK_GRAD("layer_norm weight only " + s.str(),
               [](const V& v) { return ops::layer_norm(v[0], v[1], Tensor()); }, V{x, w});
  }
}

TEST_CASE("add_dropout_layer_norm equals layer_norm(x + dropout(y)) bit for bit", "[norm][dropout]") {
  // Float32 at the encoder's width and enough rows for the lane-jumped mask path: output,
  // both input gradients, the affine gradients and the Rng afterwards match the composite.
  for (int threads : {1, 2}) {
    set_num_threads(threads);
    Tensor x = rand64({8, 29, 300}, 1).to(DType::F32), y = rand64({8, 29, 300}, 2).to(DType::F32);
    Tensor w = rand64({300}, 3).to(DType::F32), b = rand64({300}, 4).to(DType::F32);
    Tensor R = rand64({8, 29, 300}, 5).to(DType::F32);
    for (Tensor* t : {&x, &y, &w, &b}) t->set_requires_grad(true);
    for (double p : {0.0, 0.2}) {
      auto run = [&](bool fused) {
        for (Tensor* t : {&x, &y, &w, &b}) t->zero_grad();
        Rng rng(7);
        Tensor out = fused ? ops::add_dropout_layer_norm(x, y, w, b, 1e-5, p, true, &rng)
                           : ops::layer_norm(ops::add(x, ops::dropout(y, p, true, rng)), w, b, 1e-5);
        backward(ops::sum(ops::mul(out, R)));
        return std::make_tuple(out.to_vector(), x.grad().to_vector(), y.grad().to_vector(), w.grad().to_vector(),
                               b.grad().to_vector(), rng.state());
      };
      INFO(threads << " threads, p = " << p);
      CHECK(run(true) == run(false));
    }
  }
  set_num_threads(1);
  // Eval draws nothing and is layer_norm(x + y); a missing Rng in training is an error.
  Tensor x = rand64({3, 5}, 6), y = rand64({3, 5}, 7), w = rand64({5}, 8), b = rand64({5}, 9);
  Rng rng(1);
  const auto before = rng.state();
  CHECK(ops::add_dropout_layer_norm(x, y, w, b, 1e-5, 0.5, false, &rng).to_vector() ==
        ops::layer_norm(ops::add(x, y), w, b, 1e-5).to_vector());
  CHECK(rng.state() == before);
  CHECK(error_of([&] { ops::add_dropout_layer_norm(x, y, w, b, 1e-5, 0.5, true, nullptr); }).find("needs an Rng") !=
        std::string::npos);
  CHECK(error_of([&] { ops::add_dropout_layer_norm(x, rand64({3, 4}, 1), w, b, 1e-5, 0.0, true, nullptr); })
            .find("differ in shape") != std::string::npos);
  CHECK_THROWS_AS(ops::add_dropout_layer_norm(x, y, w, b, 1e-5, 1.5, true, &rng), diva::Error);
}

TEST_CASE("gradcheck: add_dropout_layer_norm with and without dropout", "[norm][grad]") {
  CHECK_GRAD("add_dropout_layer_norm p=0.3", [](const V& v) {
    Rng r(11);
    return ops::add_dropout_layer_norm(v[0], v[1], v[2], v[3], 1e-5, 0.3, true, &r);
  }, V{rand64({2, 3, 7}, 1), rand64({2, 3, 7}, 2), rand64({7}, 3), rand64({7}, 4)});
  CHECK_GRAD("add_dropout_layer_norm no dropout, no affine", [](const V& v) {
    return ops::add_dropout_layer_norm(v[0], v[1], Tensor(), Tensor(), 1e-5, 0.0, true, nullptr);
  }, V{rand64({4, 6}, 5), rand64({4, 6}, 6)});
}

TEST_CASE("batch_norm: training statistics, running update with unbiased variance, eval", "[norm]") {
  // (B=2, C=2, T=2): channel 0 holds {1, 3, 5, 7}, channel 1 holds {2, 2, 2, 6}.
  Tensor x = vec64({1, 3, 2, 2, 5, 7, 2, 6}, {2, 2, 2});
  Tensor rm = vec64({0, 1}, {2}), rv = vec64({1, 2}, {2});
  Tensor w = vec64({2, 1}, {2}), b = vec64({0.5, 0}, {2});
  Tensor y = ops::batch_norm(x, w, b, rm, rv, true, 0.1, 1e-5);
  // Channel 0: mean 4, biased var 5, unbiased 20/3. Channel 1: mean 3, biased 3, unbiased 4.
  const double r0 = 1 / std::sqrt(5 + 1e-5), r1 = 1 / std::sqrt(3 + 1e-5);
  CHECK(y.get(0) == Approx(2 * (1 - 4) * r0 + 0.5).epsilon(1e-13));
  CHECK(y.get(5) == Approx(2 * (7 - 4) * r0 + 0.5).epsilon(1e-13));
  CHECK(y.get(7) == Approx((6 - 3) * r1).epsilon(1e-13));
  CHECK(rm.get(0) == Approx(0.9 * 0 + 0.1 * 4).epsilon(1e-14));
  CHECK(rm.get(1) == Approx(0.9 * 1 + 0.1 * 3).epsilon(1e-14));
  CHECK(rv.get(0) == Approx(0.9 * 1 + 0.1 * 20.0 / 3.0).epsilon(1e-14));
  CHECK(rv.get(1) == Approx(0.9 * 2 + 0.1 * 4).epsilon(1e-14));
  // Eval normalises with the (updated) running statistics and leaves them alone.
  Tensor ye = ops::batch_norm(x, w, b, rm, rv, false, 0.1, 1e-5);
  CHECK(ye.get(0) == Approx(2 * (1 - 0.4) / std::sqrt(0.9 + 2.0 / 3.0 + 1e-5) + 0.5).epsilon(1e-13));
  CHECK(ye.get(7) == Approx((6 - 1.2) / std::sqrt(2.2 + 1e-5)).epsilon(1e-13));
  CHECK(rm.get(0) == Approx(0.4).epsilon(1e-14));
  // (B, C) input: statistics over the batch only.
  Tensor x2 = vec64({1, 10, 3, 20}, {2, 2});
  Tensor y2 = ops::batch_norm(x2, Tensor(), Tensor(), Tensor(), Tensor(), true);
  CHECK(y2.get(0) == Approx(-1 / std::sqrt(1 + 1e-5)).epsilon(1e-13));
  CHECK(y2.get(3) == Approx(5 / std::sqrt(25 + 1e-5)).epsilon(1e-13));
  // Float32 matches float64, buffers included.
  Tensor xb = rand64({16, 8, 29}, 8, 2.0);
  Tensor rm64 = Tensor::zeros({8}, DType::F64), rv64 = Tensor::ones({8}, DType::F64);
  Tensor rm32 = Tensor::zeros({8}), rv32 = Tensor::ones({8});
  Tensor yb64 = ops::batch_norm(xb, Tensor(), Tensor(), rm64, rv64, true);
  Tensor yb32 = ops::batch_norm(xb.to(DType::F32), Tensor(), Tensor(), rm32, rv32, true);
  CHECK(diva::test::max_rel_diff(yb32.to(DType::F64), yb64) < 1e-5);
  CHECK(diva::test::max_rel_diff(rv32.to(DType::F64), rv64) < 1e-6);
}

TEST_CASE("gradcheck: batch_norm train and eval, (B, C) and (B, C, T)", "[norm][grad]") {
  const Shape shapes[] = {{4, 3}, {2, 3, 5}, {3, 2, 1}, {1, 2, 4}};
  for (const Shape& s : shapes) {
    const int64_t C = s[1];
    Tensor x = rand64(s, 9, 2.0), w = rand64({C}, 10), b = rand64({C}, 11);
    // The buffers change on every training call; the training output does not use them.
    Tensor rm = Tensor::zeros({C}, DType::F64), rv = Tensor::ones({C}, DType::F64);
    CHECK_GRAD("batch_norm train " + s.str(),
               [rm, rv](const V& v) { return ops::batch_norm(v[0], v[1], v[2], rm, rv, true); },
               V{x, w, b});
    CHECK_GRAD("batch_norm train plain " + s.str(),
               [](const V& v) { return ops::batch_norm(v[0], Tensor(), Tensor(), Tensor(), Tensor(), true); },
               V{x});
    Tensor em = rand64({C}, 12), ev = uniform64({C}, 13, 0.5, 2.0);
    em.set_requires_grad(false);
    ev.set_requires_grad(false);
    CHECK_GRAD("batch_norm eval " + s.str(),
               [em, ev](const V& v) { return ops::batch_norm(v[0], v[1], v[2], em, ev, false); },
               V{x, w, b});
  }
}

TEST_CASE("norm: errors name the op and the shapes", "[norm]") {
  Tensor x = Tensor::zeros({2, 3, 4}, DType::F64);
  std::string m = error_of([&] { ops::layer_norm(x, Tensor::ones({3}, DType::F64), Tensor()); });
  CHECK(m.find("layer_norm") != std::string::npos);
  CHECK(m.find("(3,)") != std::string::npos);
  CHECK(m.find("(2, 3, 4)") != std::string::npos);
  m = error_of([&] { ops::batch_norm(x, Tensor::ones({4}, DType::F64), Tensor(), Tensor(), Tensor(), true); });
  CHECK(m.find("batch_norm") != std::string::npos);
  CHECK(m.find("(4,)") != std::string::npos);
  CHECK_THROWS_AS(ops::batch_norm(Tensor::zeros({2, 3, 4, 5}), Tensor(), Tensor(), Tensor(), Tensor(), true),
                  diva::Error);
  // One value per channel cannot be normalised in training (PyTorch refuses too).
  CHECK_THROWS_AS(ops::batch_norm(Tensor::zeros({1, 3}), Tensor(), Tensor(), Tensor(), Tensor(), true),
                  diva::Error);
  // Eval without running statistics, and a lone buffer.
  CHECK_THROWS_AS(ops::batch_norm(x, Tensor(), Tensor(), Tensor(), Tensor(), false), diva::Error);
  CHECK_THROWS_AS(ops::batch_norm(x, Tensor(), Tensor(), Tensor::zeros({3}, DType::F64), Tensor(), true),
                  diva::Error);
  CHECK_THROWS_AS(ops::layer_norm(x, Tensor::ones({4}), Tensor()), diva::Error);  // dtype
}
