// PyTorch parity: fixtures written by tools/make_fixtures.py (PyTorch 1.13, float64).
// The same weights and inputs must give the same outputs, input gradients and parameter
// gradients: to 1e-5 relative (max-norm) in float64 and 1e-4 in float32.
#include <catch2/catch.hpp>

#include <cmath>

#include "nn/checkpoint.h"
#include "nn/nn.h"
#include "nn/transformer.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::nn;

using diva::test::rel_err;

namespace {

std::string fixture(const std::string& name) { return std::string(DIVA_SOURCE_DIR) + "/tests/fixtures/" + name; }

using Forward = std::function<Tensor(Module&, const Tensor& x, const Tensor& mask)>;

// Loads the fixture into `m` at dtype `dt`, runs forward + backward and compares.
void check_fixture(const std::string& name, Module& m, const Forward& fwd, DType dt, double tol, bool train = true) {
  h5::File f = h5::File::open_fixture(fixture(name));
  m.to(DType::F64);
  read_state(f, "params", m);
  m.to(dt);
  m.train(train);
  m.zero_grad();
  Tensor x = f.read_tensor("inputs/x", dt);
  x.set_requires_grad(true);
  Tensor mask = f.exists("inputs/key_mask") ? f.read_tensor("inputs/key_mask", dt) : Tensor();
  Tensor y = fwd(m, x, mask);
  const Tensor proj = f.read_tensor("proj", dt);
  backward(ops::sum(ops::mul(y, proj)));
  INFO(name << " " << dtype_name(dt));
  const double e_out = rel_err(y, f.read_tensor("output", dt));
  INFO("output rel err " << e_out);
  CHECK(e_out < tol);
  const double e_in = rel_err(x.grad(), f.read_tensor("grad_inputs/x", dt));
  INFO("input grad rel err " << e_in);
  CHECK(e_in < tol);
  for (auto& [pname, p] : m.named_parameters()) {
    REQUIRE(p.grad().defined());
    const double e = rel_err(p.grad(), f.read_tensor("grads/" + diva::nn::name_to_path(pname), dt));
    INFO("grad " << pname << " rel err " << e);
    CHECK(e < tol);
  }
  if (f.exists("after"))
    for (auto& [bname, b] : m.named_buffers()) {
      const double e = rel_err(b, f.read_tensor("after/" + diva::nn::name_to_path(bname), dt));
      INFO("buffer " << bname << " after the call, rel err " << e);
      CHECK(e < tol);
    }
}

const Forward kSeq = [](Module& m, const Tensor& x, const Tensor& mask) {
  if (auto* l = dynamic_cast<TransformerEncoderLayer*>(&m)) return l->forward(x, mask);
  if (auto* a = dynamic_cast<MultiheadAttention*>(&m)) return a->forward(x, mask);
  if (auto* c = dynamic_cast<Conv1d*>(&m)) return c->forward(x);
  if (auto* b = dynamic_cast<BatchNorm1d*>(&m)) return b->forward(x);
  if (auto* n = dynamic_cast<LayerNorm*>(&m)) return n->forward(x);
  FAIL("unknown module");
  return Tensor();
};

}  // namespace

TEST_CASE("parity: MultiheadAttention with and without key mask", "[parity]") {
  for (const char* name : {"mha.h5", "mha_masked.h5"})
    for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
      Rng rng(1);
      MultiheadAttention m({16, 4, 0.0}, rng);
      check_fixture(name, m, kSeq, dt, tol);
    }
}

TEST_CASE("parity: TransformerEncoderLayer post-norm and pre-norm", "[parity]") {
  for (bool pre : {false, true})
    for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
      Rng rng(1);
      EncoderLayerOptions o;
      o.dim = 16;
      o.heads = 4;
      o.ff = 24;
      o.dropout = 0.0;
      o.norm_first = pre;
      TransformerEncoderLayer m(o, rng);
      check_fixture(pre ? "encoder_layer_prenorm.h5" : "encoder_layer.h5", m, kSeq, dt, tol);
    }
}

TEST_CASE("parity: Conv1d (k=29 pad 14, k=1, k=4 pad 1)", "[parity]") {
  struct C {
    const char* file;
    int64_t in, out, k, pad;
  };
  for (C c : {C{"conv1d_k29.h5", 5, 6, 29, 14}, C{"conv1d_k1.h5", 6, 2, 1, 0}, C{"conv1d_k4.h5", 3, 4, 4, 1}})
    for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
      Rng rng(1);
      Conv1d m({c.in, c.out, c.k, c.pad, true}, rng);
      check_fixture(c.file, m, kSeq, dt, tol);
    }
}

TEST_CASE("parity: BatchNorm1d train (running stats) and eval; LayerNorm", "[parity]") {
  for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
    BatchNorm1d bn({6});
    check_fixture("batchnorm_train.h5", bn, kSeq, dt, tol, true);
    BatchNorm1d bn2({6});
    check_fixture("batchnorm_eval.h5", bn2, kSeq, dt, tol, false);
    LayerNorm ln({16});
    check_fixture("layernorm.h5", ln, kSeq, dt, tol);
  }
}

TEST_CASE("parity: Adam and AdamW 5-step trajectories", "[parity][optim]") {
  for (const char* name : {"adam.h5", "adamw.h5"})
    for (auto [dt, tol] : {std::pair{DType::F64, 1e-5}, std::pair{DType::F32, 1e-4}}) {
      h5::File f = h5::File::open_fixture(fixture(name));
      Rng rng(1);
      Linear lin({4, 3, true}, rng);
      lin.to(DType::F64);
      read_state(f, "params", lin);
      lin.to(dt);
      AdamOptions o;
      o.lr = f.attr_double("/", "lr");
      o.weight_decay = f.attr_double("/", "weight_decay");
      o.decoupled = f.attr_double("/", "decoupled") != 0;
      Adam opt(lin.named_parameters(), o);
      const Tensor x = f.read_tensor("inputs/x", dt), y = f.read_tensor("inputs/y", dt);
      for (int step = 0; step < 5; ++step) {
        opt.zero_grad();
        Tensor loss = ops::mean(ops::square(ops::sub(lin.forward(x), y)));
        INFO(name << " step " << step << " " << dtype_name(dt));
        CHECK(std::abs(loss.item() - f.read_tensor("loss/" + std::to_string(step), DType::F64).item()) <
              tol * std::abs(loss.item()));
        backward(loss);
        opt.step();
        CHECK(opt.step_count() == step + 1);
        CHECK(rel_err(lin.weight, f.read_tensor("steps/" + std::to_string(step) + "/weight", dt)) < tol);
        CHECK(rel_err(lin.bias, f.read_tensor("steps/" + std::to_string(step) + "/bias", dt)) < tol);
      }
    }
}
