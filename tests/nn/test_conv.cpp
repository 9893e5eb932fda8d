// Conv1d: hand-computed values, the im2col/GEMM path against the direct-loop reference
// (forward and every gradient) on odd shapes, float64 gradient checks and shape errors.
#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "nn/ops/conv.h"
#include "support/gradcheck.h"
#include "support/helpers.h"

using diva::test::error_of;

using namespace diva::nn;
using diva::test::rand64;
using V = std::vector<Tensor>;

namespace {
struct ConvCase {
  int64_t B, C, T, O, K, P;
  bool bias;
};
}  // namespace

TEST_CASE("conv1d: hand-computed values with padding and bias", "[conv]") {
  // One channel, x = [1, 2, 3], kernel [1, 10, 100], padding 1, bias 0.5:
  // out[t] = x[t-1] + 10 x[t] + 100 x[t+1] + 0.5.
  Tensor x = Tensor::from_vector(std::vector<double>{1, 2, 3}, {1, 1, 3});
  Tensor w = Tensor::from_vector(std::vector<double>{1, 10, 100}, {1, 1, 3});
  Tensor b = Tensor::from_vector(std::vector<double>{0.5}, {1});
  const std::vector<double> want = {210.5, 321.5, 32.5};
  CHECK(ops::conv1d(x, w, b, 1).to_vector() == want);
  CHECK(ops::conv1d_reference(x, w, b, 1).to_vector() == want);
  // Two input channels summed, two output channels, K = 1 (a per-frame linear map).
  Tensor x2 = Tensor::from_vector(std::vector<double>{1, 2, 3, 4}, {1, 2, 2});
  Tensor w2 = Tensor::from_vector(std::vector<double>{1, 1, 2, -1}, {2, 2, 1});
  CHECK(ops::conv1d(x2, w2).to_vector() == std::vector<double>{4, 6, -1, 0});
  // K > T with padding: every frame sees some padding. Padded x = [0, 0, 1, 2, 0, 0].
  Tensor x3 = Tensor::from_vector(std::vector<double>{1, 2}, {1, 1, 2});
  Tensor w3 = Tensor::from_vector(std::vector<double>{1, 2, 3, 4}, {1, 1, 4});
  CHECK(ops::conv1d(x3, w3, Tensor(), 2).to_vector() == std::vector<double>{11, 8, 5});
  // Padding beyond K - 1: the edge frames see only padding and give the bias.
  CHECK(ops::conv1d(x, w, b, 3).shape() == Shape({1, 1, 7}));
  CHECK(ops::conv1d(x, w, b, 3).get(0) == 0.5);
  CHECK(ops::conv1d(x, w, b, 3).get(6) == 0.5);
}

TEST_CASE("conv1d: im2col/GEMM path matches the direct loops, forward and backward", "[conv]") {
  const ConvCase cases[] = {{1, 1, 1, 1, 1, 0, true},   {2, 3, 7, 5, 3, 1, true},
                            {3, 5, 11, 4, 29, 14, true}, {2, 4, 5, 3, 1, 0, false},
                            {1, 2, 3, 2, 6, 3, true},    {2, 3, 9, 2, 4, 0, true},
                            {5, 7, 13, 6, 5, 6, false},  {2, 2, 4, 3, 2, 5, true}};
  for (const ConvCase& cc : cases) {
    INFO("B=" << cc.B << " C=" << cc.C << " T=" << cc.T << " O=" << cc.O << " K=" << cc.K
              << " P=" << cc.P);
    Tensor x = rand64({cc.B, cc.C, cc.T}, 1), w = rand64({cc.O, cc.C, cc.K}, 2);
    Tensor b = cc.bias ? rand64({cc.O}, 3) : Tensor();
    Tensor yf = ops::conv1d(x, w, b, cc.P);
    const Tensor R = rand64(yf.shape(), 4);
    backward(ops::sum(ops::mul(yf, R)));
    const Tensor gxf = x.grad(), gwf = w.grad(), gbf = cc.bias ? b.grad() : Tensor();
    x.zero_grad();
    w.zero_grad();
    if (cc.bias) b.zero_grad();
    Tensor yr = ops::conv1d_reference(x, w, b, cc.P);
    backward(ops::sum(ops::mul(yr, R)));
    CHECK(diva::test::max_rel_diff(yf, yr) < 1e-12);
    CHECK(diva::test::max_rel_diff(gxf, x.grad()) < 1e-12);
    CHECK(diva::test::max_rel_diff(gwf, w.grad()) < 1e-12);
    if (cc.bias) CHECK(diva::test::max_rel_diff(gbf, b.grad()) < 1e-12);
    // Float32 fast path against the float64 reference.
    NoGrad ng;
    Tensor y32 = ops::conv1d(x.to(DType::F32), w.to(DType::F32), cc.bias ? b.to(DType::F32) : Tensor(), cc.P);
    CHECK(diva::test::max_rel_diff(y32.to(DType::F64), yr) < 1e-4);
  }
}

TEST_CASE("conv1d: a batch larger than one im2col chunk, forward and backward", "[conv]") {
  // C * K * To = 64 * 29 * 29 = 53824 elements per entry, so 100 entries span two chunks
  // and the weight gradient accumulates across them.
  Rng rng(7);
  Tensor x = randn({100, 64, 29}, rng, DType::F64), w = randn({3, 64, 29}, rng, DType::F64);
  Tensor b = randn({3}, rng, DType::F64);
  x.set_requires_grad(true);
  w.set_requires_grad(true);
  b.set_requires_grad(true);
  const Tensor R = randn({100, 3, 29}, rng, DType::F64);
  Tensor yf = ops::conv1d(x, w, b, 14);
  backward(ops::sum(ops::mul(yf, R)));
  const Tensor gx = x.grad(), gw = w.grad(), gb = b.grad();
  x.zero_grad();
  w.zero_grad();
  b.zero_grad();
  Tensor yr = ops::conv1d_reference(x, w, b, 14);
  backward(ops::sum(ops::mul(yr, R)));
  CHECK(yf.shape() == Shape({100, 3, 29}));
  CHECK(diva::test::max_rel_diff(yf, yr) < 1e-12);
  CHECK(diva::test::max_rel_diff(gx, x.grad()) < 1e-12);
  CHECK(diva::test::max_rel_diff(gw, w.grad()) < 1e-12);
  CHECK(diva::test::max_rel_diff(gb, b.grad()) < 1e-12);
}

TEST_CASE("gradcheck: conv1d and its reference on edge shapes", "[conv][grad]") {
  const ConvCase cases[] = {{2, 3, 6, 2, 3, 1, true}, {1, 2, 1, 3, 1, 0, true}, {2, 2, 3, 2, 5, 2, true},
                            {1, 3, 4, 2, 2, 0, false}, {2, 1, 5, 1, 3, 4, true}, {3, 2, 4, 2, 1, 0, true}};
  for (const ConvCase& cc : cases) {
    const std::string tag = "B" + std::to_string(cc.B) + " C" + std::to_string(cc.C) + " T" +
                            std::to_string(cc.T) + " O" + std::to_string(cc.O) + " K" +
                            std::to_string(cc.K) + " P" + std::to_string(cc.P);
    const int64_t P = cc.P;
    Tensor x = rand64({cc.B, cc.C, cc.T}, 5), w = rand64({cc.O, cc.C, cc.K}, 6);
    if (cc.bias) {
      Tensor b = rand64({cc.O}, 7);
      CHECK_GRAD("conv1d " + tag, [P](const V& v) { return ops::conv1d(v[0], v[1], v[2], P); }, V{x, w, b});
      CHECK_GRAD("conv1d_reference " + tag,
                 [P](const V& v) { return ops::conv1d_reference(v[0], v[1], v[2], P); }, V{x, w, b});
    } else {
      CHECK_GRAD("conv1d " + tag, [P](const V& v) { return ops::conv1d(v[0], v[1], Tensor(), P); }, V{x, w});
    }
  }
  // Only the weight needs a gradient (frozen input), and only the input (frozen weight).
  Tensor xc = rand64({2, 2, 5}, 8), wc = rand64({3, 2, 3}, 9);
  xc.set_requires_grad(false);
  CHECK_GRAD("conv1d weight only", [xc](const V& v) { return ops::conv1d(xc, v[0], Tensor(), 1); }, V{wc});
  Tensor wf = rand64({3, 2, 3}, 10);
  wf.set_requires_grad(false);
  CHECK_GRAD("conv1d input only", [wf](const V& v) { return ops::conv1d(v[0], wf, Tensor(), 1); },
             V{rand64({2, 2, 5}, 11)});
}

TEST_CASE("conv1d: errors name the op and the shapes", "[conv]") {
  Tensor x = Tensor::zeros({2, 3, 5}, DType::F64);
  std::string m = error_of([&] { ops::conv1d(x, Tensor::zeros({4, 2, 3}, DType::F64)); });
  CHECK(m.find("conv1d") != std::string::npos);
  CHECK(m.find("(2, 3, 5)") != std::string::npos);
  CHECK(m.find("(4, 2, 3)") != std::string::npos);
  m = error_of([&] { ops::conv1d(x, Tensor::zeros({4, 3, 7}, DType::F64), Tensor(), 0); });
  CHECK(m.find("longer") != std::string::npos);
  CHECK_THROWS_AS(ops::conv1d(Tensor::zeros({3, 5}, DType::F64), Tensor::zeros({4, 3, 1}, DType::F64)),
                  diva::Error);
  CHECK_THROWS_AS(ops::conv1d(x, Tensor::zeros({4, 3, 1}, DType::F64), Tensor::zeros({3}, DType::F64)),
                  diva::Error);
  CHECK_THROWS_AS(ops::conv1d(x, Tensor::zeros({4, 3, 1}, DType::F64), Tensor(), -1), diva::Error);
  CHECK_THROWS_AS(ops::conv1d(x, Tensor::zeros({4, 3, 1})), diva::Error);  // dtype
  CHECK_THROWS_AS(ops::conv1d_reference(x, Tensor::zeros({4, 2, 1}, DType::F64)), diva::Error);
}
