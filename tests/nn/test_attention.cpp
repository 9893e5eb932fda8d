// Fused scaled dot-product attention (ops::attention) against its composite of primitives
// (ops::attention_reference): outputs, gradients and the dropout draws agree, for several
// shapes, with and without a key mask (including an all-padding sample) and dropout; a
// float64 gradient check of the fused backward; bitwise determinism; argument errors.
#include <catch2/catch.hpp>

#include <omp.h>

#include "nn/nn.h"
#include "nn/ops/attention.h"
#include "nn/transformer.h"
#include "support/gradcheck.h"

using namespace diva::nn;
using diva::test::max_rel_diff;
using diva::test::rand64;
using V = std::vector<Tensor>;

namespace {

struct Case {
  int64_t B, T, E, H;
  bool mask;
  double p;
};

// (B, T) key mask: sample 0 pads its last two keys; sample 1 (when B > 1) pads every key,
// so its queries must come out as zeros in both implementations.
Tensor make_mask(int64_t B, int64_t T, DType dt) {
  Tensor m = Tensor::zeros({B, T}, dt);
  m.set(T - 1, 1.0);
  if (T > 2) m.set(T - 2, 1.0);
  if (B > 1)
    for (int64_t t = 0; t < T; ++t) m.set(T + t, 1.0);
  return m;
}

struct Run {
  Tensor out, grad;
  std::array<uint64_t, 4> rng_after;
};

// Forward + backward of loss = sum(out * R) with a fixed projection R.
Run run(bool fused, const Case& c, DType dt) {
  Tensor qkv = rand64({c.B, c.T, 3 * c.E}, 100 + c.T).to(dt);
  qkv.set_requires_grad(true);
  Tensor R = rand64({c.B, c.T, c.E}, 200 + c.T).to(dt);
  Tensor mask = c.mask ? make_mask(c.B, c.T, dt) : Tensor();
  Rng rng(77);
  Tensor out = fused ? ops::attention(qkv, c.H, mask, c.p, &rng) : ops::attention_reference(qkv, c.H, mask, c.p, &rng);
  backward(ops::sum(ops::mul(out, R)));
  return {out, qkv.grad(), rng.state()};
}

}  // namespace

TEST_CASE("attention: fused matches the composite (outputs, gradients, dropout draws)", "[attention]") {
  const std::vector<Case> cases = {
      {2, 5, 8, 2, false, 0.0},  {2, 5, 8, 2, true, 0.0},  {3, 29, 64, 8, false, 0.0},
      {3, 29, 64, 8, true, 0.3}, {1, 17, 12, 3, false, 0.5}, {2, 16, 32, 1, true, 0.1},
      {4, 33, 24, 2, false, 0.2},
  };
  for (const Case& c : cases) {
    for (DType dt : {DType::F64, DType::F32}) {
      const double tol = dt == DType::F64 ? 1e-12 : 1e-5;
      INFO("B=" << c.B << " T=" << c.T << " E=" << c.E << " H=" << c.H << " mask=" << c.mask << " p=" << c.p
                << " " << dtype_name(dt));
      const Run f = run(true, c, dt), r = run(false, c, dt);
      CHECK(max_rel_diff(f.out, r.out) < tol);
      CHECK(max_rel_diff(f.grad, r.grad) < tol);
      CHECK(f.rng_after == r.rng_after);  // the same number of draws, hence the same masks
      if (c.mask && c.B > 1) {            // the all-padding sample: zeros, zero gradient
        for (int64_t i = c.T * c.E; i < 2 * c.T * c.E; ++i) REQUIRE(f.out.get(i) == 0.0);
      }
    }
  }
}

TEST_CASE("attention: float64 gradient check of the fused backward", "[attention][grad]") {
  Tensor mask = make_mask(2, 6, DType::F64);
  mask.set(6, 0.0);  // sample 1 keeps one key: a row with a single nonzero weight
  CHECK_GRAD("attention", [](const V& v) { return ops::attention(v[0], 2); }, V{rand64({2, 6, 24}, 1)});
  CHECK_GRAD("attention masked", [mask](const V& v) { return ops::attention(v[0], 3, mask); },
             V{rand64({2, 6, 18}, 2)});
  CHECK_GRAD("attention dropout fixed seed", [](const V& v) {
    Rng r(5);
    return ops::attention(v[0], 2, Tensor(), 0.3, &r);
  }, V{rand64({2, 5, 12}, 3)});
  CHECK_GRAD("attention T=29 masked dropout", [](const V& v) {
    Rng r(6);
    Tensor m = Tensor::zeros({1, 29}, DType::F64);
    m.set(28, 1.0);
    return ops::attention(v[0], 2, m, 0.1, &r);
  }, V{rand64({1, 29, 12}, 4)});
}

TEST_CASE("attention: bitwise deterministic for a seed, for any thread count", "[attention]") {
  const Case c{8, 29, 64, 8, true, 0.1};
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  const Run a = run(true, c, DType::F32);
  omp_set_num_threads(2);
  const Run b = run(true, c, DType::F32), b2 = run(true, c, DType::F32);
  omp_set_num_threads(saved);
  CHECK(a.out.to_vector() == b.out.to_vector());
  CHECK(a.grad.to_vector() == b.grad.to_vector());
  CHECK(b.out.to_vector() == b2.out.to_vector());
  CHECK(b.grad.to_vector() == b2.grad.to_vector());
}

TEST_CASE("attention: MultiheadAttention in training uses the fused op with its dropout", "[attention]") {
  // The module's output equals in_proj -> attention_reference -> out_proj with the same
  // seed: the module draws its attention dropout exactly as the composite would.
  Rng init(3);
  MultiheadAttention m({16, 4, 0.2}, init);
  m.to(DType::F64);
  Tensor x = rand64({2, 7, 16}, 9);
  Rng r1(4), r2(4);
  Tensor y = m.forward(x, Tensor(), &r1);
  Tensor qkv = ops::linear(x, m.in_proj_weight, m.in_proj_bias);
  Tensor ref = m.out_proj->forward(ops::attention_reference(qkv, 4, Tensor(), 0.2, &r2));
  CHECK(max_rel_diff(y, ref) < 1e-12);
  CHECK(r1.state() == r2.state());
  m.eval();  // eval: no dropout, no draws
  const auto before = r1.state();
  m.forward(x, Tensor(), &r1);
  CHECK(r1.state() == before);
}

TEST_CASE("attention: argument errors", "[attention]") {
  Tensor qkv = rand64({2, 5, 24}, 1);
  CHECK_THROWS_AS(ops::attention(rand64({2, 5, 25}, 1), 2), diva::Error);  // not 3E
  CHECK_THROWS_AS(ops::attention(qkv, 3), diva::Error);                   // E = 8 not a multiple of 3
  CHECK_THROWS_AS(ops::attention(qkv, 2, Tensor::zeros({2, 4}, DType::F64)), diva::Error);
  CHECK_THROWS_AS(ops::attention(qkv, 2, Tensor(), 0.1, nullptr), diva::Error);
  CHECK_THROWS_AS(ops::attention(rand64({10, 24}, 1), 2), diva::Error);
}

TEST_CASE("attention: dropout_keep (its mask source) equals sequential Rng::uniform draws", "[attention][dropout]") {
  // Large masks are drawn in jumped-ahead lanes; they must be the sequential stream bit for
  // bit, and leave the Rng where n sequential draws would.
  for (int64_t n : {int64_t(1000), int64_t(1) << 16, int64_t(100003), int64_t(1) << 20}) {
    for (double p : {0.1, 0.5, 0.9}) {
      Rng a(n + 17), b(n + 17);
      std::vector<float> keep(static_cast<size_t>(n));
      ops::dropout_keep<float>(a, p, n, keep.data());
      const float scale = float(1.0 / (1.0 - p));
      int64_t bad = -1;
      for (int64_t i = 0; i < n && bad < 0; ++i)
        if (keep[size_t(i)] != (b.uniform() >= p ? scale : 0.0f)) bad = i;
      INFO("n = " << n << " p = " << p << " first mismatch at " << bad);
      CHECK(bad == -1);
      CHECK(a.state() == b.state());
      // The float64 variant (gradient checks) draws the same decisions.
      Rng c(n + 17), d(n + 17);
      std::vector<double> keep64(static_cast<size_t>(n));
      ops::dropout_keep<double>(c, p, n, keep64.data());
      const double scale64 = 1.0 / (1.0 - p);
      bad = -1;
      for (int64_t i = 0; i < n && bad < 0; ++i)
        if (keep64[size_t(i)] != (d.uniform() >= p ? scale64 : 0.0)) bad = i;
      INFO("float64: first mismatch at " << bad);
      CHECK(bad == -1);
      CHECK(c.state() == d.state());
    }
  }
}

TEST_CASE("attention: linear_relu (the encoder's fused feed-forward input) equals relu(linear)", "[attention][grad]") {
  // Kept away from the kink: entries of x W^T + b near 0 would make central differences
  // straddle it, so the check uses a bias that pushes most outputs clear of 0 both ways.
  Tensor x = rand64({3, 4, 6}, 1), w = rand64({5, 6}, 2), b = rand64({5}, 3, 2.0);
  Tensor y = ops::linear_relu(x, w, b), r = ops::relu(ops::linear(x, w, b));
  CHECK(max_rel_diff(y, r) == 0.0);
  CHECK_GRAD("linear_relu", [](const V& v) { return ops::linear_relu(v[0], v[1], v[2]); }, V{x, w, b});
  CHECK_GRAD("linear_relu no bias", [](const V& v) { return ops::linear_relu(v[0], v[1]); },
             V{rand64({7, 6}, 4), rand64({3, 6}, 5)});
}

TEST_CASE("attention: linear_relu_dropout equals dropout(relu(linear)) bit for bit", "[attention][dropout][grad]") {
  // Float32 at the feed-forward's width, large enough for the lane-jumped mask path: the
  // output, every gradient and the Rng afterwards are those of the composite.
  for (int threads : {1, 2}) {
    set_num_threads(threads);
    Tensor x = rand64({9, 29, 32}, 11).to(DType::F32), w = rand64({300, 32}, 12).to(DType::F32);
    Tensor b = rand64({300}, 13).to(DType::F32), R = rand64({9, 29, 300}, 14).to(DType::F32);
    for (Tensor* t : {&x, &w, &b}) t->set_requires_grad(true);
    auto grads = [&](bool fused) {
      for (Tensor* t : {&x, &w, &b}) t->zero_grad();
      Rng rng(5);
      Tensor y = fused ? ops::linear_relu_dropout(x, w, b, 0.3, true, rng)
                       : ops::dropout(ops::relu(ops::linear(x, w, b)), 0.3, true, rng);
      backward(ops::sum(ops::mul(y, R)));
      return std::make_tuple(y, x.grad(), w.grad(), b.grad(), rng.state());
    };
    const auto [yf, gxf, gwf, gbf, sf] = grads(true);
    const auto [yc, gxc, gwc, gbc, sc] = grads(false);
    INFO(threads << " threads");
    CHECK(yf.to_vector() == yc.to_vector());
    CHECK(gxf.to_vector() == gxc.to_vector());
    CHECK(gwf.to_vector() == gwc.to_vector());
    CHECK(gbf.to_vector() == gbc.to_vector());
    CHECK(sf == sc);
  }
  set_num_threads(1);
  // Eval and p = 0: plain linear_relu, no draws.
  Tensor x = rand64({3, 4, 6}, 1), w = rand64({5, 6}, 2), b = rand64({5}, 3, 2.0);
  Rng rng(9);
  const auto before = rng.state();
  CHECK(ops::linear_relu_dropout(x, w, b, 0.5, false, rng).to_vector() == ops::linear_relu(x, w, b).to_vector());
  CHECK(ops::linear_relu_dropout(x, w, b, 0.0, true, rng).to_vector() == ops::linear_relu(x, w, b).to_vector());
  CHECK(rng.state() == before);
  CHECK_THROWS_AS(ops::linear_relu_dropout(x, w, b, 1.5, true, rng), diva::Error);
  // Float64 gradient check, the mask fixed by the seed; the bias keeps outputs off the kink.
  CHECK_GRAD("linear_relu_dropout", [](const V& v) {
    Rng r(21);
    return ops::linear_relu_dropout(v[0], v[1], v[2], 0.4, true, r);
  }, V{x, w, b});
}
