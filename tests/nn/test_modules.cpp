// Modules: registry and names, train/eval, dtype conversion, and a float64 gradient check
// of every module with respect to its input and every parameter.
#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "support/helpers.h"
#include "nn/transformer.h"
#include "support/gradcheck.h"

using namespace diva::nn;
using diva::test::rand64;
using V = std::vector<Tensor>;

namespace {
// Gradient check of a module: inputs are x plus every parameter, substituted in place.
void check_module(const std::string& name, Module& m, const Tensor& x,
                  const std::function<Tensor(const Tensor&)>& fwd) {
  m.to(DType::F64);
  V inputs{x};
  for (auto& [n, p] : m.named_parameters()) inputs.push_back(p);
  CHECK_GRAD(name, [&](const V& v) { return fwd(v[0]); }, inputs);
}
}  // namespace

TEST_CASE("module: dotted names, counts, duplicate names rejected", "[module]") {
  Rng rng(3);
  EncoderOptions o;
  o.layer = {8, 2, 16, 0.1, 1e-5, false};
  o.layers = 2;
  TransformerEncoder enc(o, rng);
  auto names = enc.named_parameters();
  REQUIRE(names.size() == 2 * 12);
  CHECK(names[0].first == "layers.0.self_attn.in_proj_weight");
  CHECK(names[1].first == "layers.0.self_attn.in_proj_bias");
  CHECK(names[2].first == "layers.0.self_attn.out_proj.weight");
  CHECK(names.back().first == "layers.1.norm2.bias");
  // Per layer: 3*8*8+3*8 + 8*8+8 + 16*8+16 + 8*16+8 + 4*8 = 600.
  CHECK(enc.num_parameters() == 2 * 600);
  CHECK(enc.summary().find("layers (ModuleList): 1,200") != std::string::npos);
  BatchNorm1d bn({4});
  auto st = bn.state();
  CHECK(st.size() == 5);
  CHECK(st[2].first == "running_mean");

  struct Bad : Module {
    Bad() : Module("Bad") {
      register_parameter("w", Tensor::zeros({1}));
      register_parameter("w", Tensor::zeros({1}));
    }
  };
  CHECK_THROWS_AS(Bad(), diva::Error);
  struct Dotted : Module {
    Dotted() : Module("Dotted") { register_parameter("a.b", Tensor::zeros({1})); }
  };
  CHECK_THROWS_AS(Dotted(), diva::Error);
}

TEST_CASE("module: deterministic initialisation from a seed, train/eval recursion", "[module]") {
  Rng r1(9), r2(9), r3(10);
  Linear a({5, 4, true}, r1), b({5, 4, true}, r2), c({5, 4, true}, r3);
  CHECK(a.weight.to_vector() == b.weight.to_vector());
  CHECK(a.weight.to_vector() != c.weight.to_vector());
  for (double w : a.weight.to_vector()) CHECK(std::abs(w) <= 1.0 / std::sqrt(5.0));
  EncoderLayerOptions o{8, 2, 16, 0.1, 1e-5, false};
  TransformerEncoderLayer l(o, r1);
  l.eval();
  CHECK(!l.self_attn->is_training());
  CHECK(!l.dropout1->is_training());
  l.train();
  CHECK(l.norm2->is_training());
  // Conversion keeps members and registry the same object.
  l.to(DType::F64);
  CHECK(l.linear1->weight.dtype() == DType::F64);
  CHECK(l.named_parameters()[4].second.same(l.linear1->weight));
}

TEST_CASE("module: dropout in training is seeded; eval is identity", "[module]") {
  Dropout d(0.5);
  Tensor x = Tensor::ones({1000});
  Rng r1(4), r2(4);
  Tensor y1 = d.forward(x, &r1), y2 = d.forward(x, &r2);
  CHECK(y1.to_vector() == y2.to_vector());
  double kept = 0;
  for (double v : y1.to_vector()) {
    CHECK((v == 0.0 || v == 2.0));
    kept += v > 0;
  }
  CHECK(kept > 400);
  CHECK(kept < 600);
  CHECK_THROWS_AS(d.forward(x, nullptr), diva::Error);
  d.eval();
  CHECK(d.forward(x, nullptr).same(x));
}

TEST_CASE("gradcheck: every module w.r.t. input and parameters", "[module][grad]") {
  Rng rng(11);
  {
    Linear m({4, 3, true}, rng);
    check_module("Linear", m, rand64({2, 5, 4}, 1), [&](const Tensor& x) { return m.forward(x); });
  }
  {
    LayerNorm m({6});
    check_module("LayerNorm", m, rand64({3, 6}, 2), [&](const Tensor& x) { return m.forward(x); });
  }
  {
    BatchNorm1d m({3});
    check_module("BatchNorm1d train", m, rand64({4, 3, 5}, 3), [&](const Tensor& x) {
      Tensor rm = m.running_mean.clone(), rv = m.running_var.clone();
      Tensor y = m.forward(x);
      m.running_mean.copy_from(rm);  // keep the check's repeated calls identical
      m.running_var.copy_from(rv);
      return y;
    });
    m.eval();
    check_module("BatchNorm1d eval", m, rand64({4, 3}, 4), [&](const Tensor& x) { return m.forward(x); });
  }
  {
    Conv1d m({3, 2, 5, 2, true}, rng);
    check_module("Conv1d", m, rand64({2, 3, 7}, 5), [&](const Tensor& x) { return m.forward(x); });
  }
  {
    PositionalEncoding m(6, 10);
    check_module("PositionalEncoding", m, rand64({2, 7, 6}, 6), [&](const Tensor& x) { return m.forward(x); });
  }
  {
    MultiheadAttention m({8, 2, 0.0}, rng);
    Tensor mask = Tensor::zeros({2, 5}, DType::F64);
    mask.set(3, 1.0);
    mask.set(4, 1.0);
    check_module("MultiheadAttention masked", m, rand64({2, 5, 8}, 7),
                 [&](const Tensor& x) { return m.forward(x, mask); });
  }
  for (bool pre : {false, true}) {
    EncoderOptions o;
    o.layer = {8, 2, 12, 0.0, 1e-5, pre};
    o.layers = 2;
    o.final_norm = pre;
    TransformerEncoder m(o, rng);
    check_module(pre ? "TransformerEncoder pre-norm" : "TransformerEncoder post-norm", m, rand64({2, 4, 8}, 8),
                 [&](const Tensor& x) { return m.forward(x); });
  }
}

TEST_CASE("gradcheck: encoder layer with dropout held fixed by a re-seeded Rng", "[module][grad]") {
  Rng init(12);
  EncoderLayerOptions o{8, 2, 12, 0.3, 1e-5, false};
  TransformerEncoderLayer m(o, init);
  m.to(DType::F64);
  V inputs{rand64({2, 4, 8}, 9)};
  for (auto& [n, p] : m.named_parameters()) inputs.push_back(p);
  CHECK_GRAD("TransformerEncoderLayer dropout", [&](const V& v) {
    Rng noise(77);  // the same masks on every evaluation
    return m.forward(v[0], Tensor(), &noise);
  }, inputs);
}

TEST_CASE("encoder forward_rows: the chosen rows of the full forward, bit for bit", "[module]") {
  // Float32 under NoGrad (the live frame's route) and recording, post- and pre-norm, with a
  // key mask, at 1 and 2 threads.
  const int saved = num_threads();
  for (bool norm_first : {false, true}) {
    EncoderOptions o;
    o.layer = {32, 4, 64, 0.1, 1e-5, norm_first};
    o.layers = 2;
    o.final_norm = norm_first;
    Rng init(5);
    TransformerEncoder enc(o, init);
    enc.eval();
    Rng data(6);
    Tensor x = randn({1, 40, 32}, data), mask = Tensor::zeros({1, 40});
    mask.set(39, 1.0);
    for (int threads : {1, 2})
      for (bool grad : {false, true}) {
        set_num_threads(threads);
        std::unique_ptr<NoGrad> ng(grad ? nullptr : new NoGrad);
        const Tensor full = enc.forward(x, mask);
        const Tensor rows = enc.forward_rows(x, mask, 25, 40);
        INFO("norm_first " << norm_first << ", " << threads << " threads, grad " << grad);
        REQUIRE(rows.shape() == Shape{1, 15, 32});
        // Bit for bit where the active kernels run these products (every table but the
        // scalar reference, which leaves them to the BLAS: its sums depend on the row count).
        if (kernels::active().products)
          CHECK(rows.to_vector() == ops::slice(full, 1, 25, 40).to_vector());
        else
          CHECK(diva::test::max_abs_diff(rows, ops::slice(full, 1, 25, 40)) < 1e-5);
      }
    set_num_threads(saved);
    CHECK_THROWS_AS(enc.forward_rows(x, mask, 30, 41), diva::Error);
    CHECK_THROWS_AS(enc.forward_rows(x, mask, 5, 5), diva::Error);
    enc.train();  // training with dropout: the draws would not line up
    CHECK_THROWS_AS(enc.forward_rows(x, mask, 25, 40), diva::Error);
  }
}
