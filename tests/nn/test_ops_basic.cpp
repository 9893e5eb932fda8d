// Float64 gradient checks (random projection vs central differences) for elementwise,
// reduction, shape and matrix ops, with forward values checked on hand cases.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "nn/nn.h"
#include "support/gradcheck.h"

using namespace diva::nn;
using diva::test::rand64;
using diva::test::uniform64;
using V = std::vector<Tensor>;

TEST_CASE("elementwise: forward values with broadcasting", "[ops]") {
  Tensor a = Tensor::from_vector(std::vector<double>{1, 2, 3, 4, 5, 6}, {2, 3});
  Tensor b = Tensor::from_vector(std::vector<double>{10, 20, 30}, {3});
  Tensor c = Tensor::from_vector(std::vector<double>{100, 200}, {2, 1});
  CHECK((a + b).to_vector() == std::vector<double>{11, 22, 33, 14, 25, 36});
  CHECK((a * c).to_vector() == std::vector<double>{100, 200, 300, 800, 1000, 1200});
  CHECK(ops::broadcast_shapes({2, 1, 3}, {4, 1}, "t") == Shape({2, 4, 3}));
  CHECK_THROWS_AS(ops::broadcast_shapes({2, 3}, {4}, "t"), diva::Error);
  CHECK(ops::sigmoid(Tensor::scalar(-1000.0, DType::F64)).item() == 0.0);
  CHECK(ops::sigmoid(Tensor::scalar(1000.0, DType::F64)).item() == 1.0);
}

struct BinCase {
  const char* name;
  Shape a, b;
};

TEST_CASE("gradcheck: binary elementwise ops over broadcast shapes", "[ops][grad]") {
  const BinCase cases[] = {{"same", {3, 4}, {3, 4}},       {"row", {2, 3, 4}, {4}},
                           {"col", {2, 3, 4}, {3, 1}},     {"scalar", {5}, {}},
                           {"both", {2, 1, 4}, {1, 3, 1}}, {"lead", {1, 4}, {3, 1, 4}}};
  for (const BinCase& bc : cases) {
    Tensor a = rand64(bc.a, 1), b = uniform64(bc.b, 2, 0.5, 2.0);
    CHECK_GRAD(std::string("add ") + bc.name, [](const V& x) { return x[0] + x[1]; }, V{a, b});
    CHECK_GRAD(std::string("sub ") + bc.name, [](const V& x) { return x[0] - x[1]; }, V{a, b});
    CHECK_GRAD(std::string("mul ") + bc.name, [](const V& x) { return x[0] * x[1]; }, V{a, b});
    CHECK_GRAD(std::string("div ") + bc.name, [](const V& x) { return x[0] / x[1]; }, V{a, b});
  }
}

TEST_CASE("gradcheck: unary elementwise ops", "[ops][grad]") {
  Tensor x = rand64({3, 5}, 3);
  Tensor pos = uniform64({3, 5}, 4, 0.2, 3.0);
  // Away from the kinks at 0: |x| >= 0.1.
  Tensor nz = uniform64({3, 5}, 5, 0.1, 2.0);
  {
    NoGrad ng;
    for (int64_t i = 0; i < nz.numel(); i += 2) nz.set(i, -nz.get(i));
  }
  CHECK_GRAD("exp", [](const V& v) { return ops::exp(v[0]); }, V{x});
  CHECK_GRAD("log", [](const V& v) { return ops::log(v[0]); }, V{pos});
  CHECK_GRAD("sqrt", [](const V& v) { return ops::sqrt(v[0]); }, V{pos});
  CHECK_GRAD("square", [](const V& v) { return ops::square(v[0]); }, V{x});
  CHECK_GRAD("tanh", [](const V& v) { return ops::tanh(v[0]); }, V{x});
  CHECK_GRAD("sigmoid", [](const V& v) { return ops::sigmoid(v[0]); }, V{x});
  CHECK_GRAD("gelu", [](const V& v) { return ops::gelu(v[0]); }, V{x});
  CHECK_GRAD("relu", [](const V& v) { return ops::relu(v[0]); }, V{nz});
  CHECK_GRAD("abs", [](const V& v) { return ops::abs(v[0]); }, V{nz});
  CHECK_GRAD("clamp", [](const V& v) { return ops::clamp(v[0], -0.05, 1.5); }, V{nz});
  CHECK_GRAD("neg", [](const V& v) { return -v[0]; }, V{x});
  CHECK_GRAD("scalar ops", [](const V& v) { return (v[0] * 3.0 + 1.0) / 2.0 - 0.5; }, V{x});
}

TEST_CASE("tanh in float: within 3 ulp of the double tanh everywhere, exact at 0, +-1 far out, NaN kept", "[ops]") {
  // A sweep over [-12, 12] (both branches of the vector kernel and the switch at 0.625),
  // tiny and subnormal magnitudes, and an odd count so the masked tail is used.
  std::vector<float> xs;
  for (int i = -120001; i <= 120001; ++i) xs.push_back(float(i) * 1e-4f);
  for (float v : {1e-30f, 1e-40f, 3e-8f, 0.6249999f, 0.625f, 0.6250001f, 9.0f, 20.0f, 90.0f, 1e30f})
    xs.push_back(v), xs.push_back(-v);
  xs.push_back(0.0f);
  xs.push_back(-0.0f);
  Tensor x = Tensor::empty({int64_t(xs.size())});
  std::copy(xs.begin(), xs.end(), x.data<float>());
  const Tensor y = ops::tanh(x);
  for (size_t i = 0; i < xs.size(); ++i) {  // 1.5 ulp at worst when written
    const double want = std::tanh(double(xs[i]));
    const float got = y.data<float>()[i];
    const double ulp = std::nextafter(float(std::fabs(want)), 2.0f) - float(std::fabs(want));
    const double err = std::fabs(double(got) - want) / std::max(ulp, 1e-45);
    INFO("x = " << xs[i] << ": tanh " << got << ", double " << want << " (" << err << " ulp)");
    REQUIRE(err <= 3.0);
    REQUIRE(std::signbit(got) == std::signbit(xs[i]));
  }
  Tensor special = Tensor::empty({3});
  special.data<float>()[0] = std::nanf("");
  special.data<float>()[1] = std::numeric_limits<float>::infinity();
  special.data<float>()[2] = -std::numeric_limits<float>::infinity();
  const Tensor ys = ops::tanh(special);
  CHECK(std::isnan(ys.data<float>()[0]));
  CHECK(ys.data<float>()[1] == 1.0f);
  CHECK(ys.data<float>()[2] == -1.0f);
}

TEST_CASE("gradcheck: reductions", "[ops][grad]") {
  Tensor x = rand64({2, 3, 4}, 6);
  CHECK_GRAD("sum all", [](const V& v) { return ops::sum(v[0]); }, V{x});
  CHECK_GRAD("mean all", [](const V& v) { return ops::mean(v[0]); }, V{x});
  CHECK_GRAD("sum dim 1", [](const V& v) { return ops::sum(v[0], {1}); }, V{x});
  CHECK_GRAD("sum dims 0,2 keep", [](const V& v) { return ops::sum(v[0], {0, 2}, true); }, V{x});
  CHECK_GRAD("mean dim -1", [](const V& v) { return ops::mean(v[0], {-1}); }, V{x});
  CHECK_GRAD("broadcast_to", [](const V& v) { return ops::broadcast_to(v[0], {2, 3, 4}); },
             V{rand64({3, 1}, 7)});
  Tensor y = Tensor::from_vector(std::vector<double>{1, 2, 3, 4, 5, 6}, {2, 3});
  CHECK(ops::sum(y, {0}).to_vector() == std::vector<double>{5, 7, 9});
  CHECK(ops::mean(y, {1}).to_vector() == std::vector<double>{2, 5});
  CHECK(ops::sum(y).item() == 21);
}

TEST_CASE("gradcheck: shape ops", "[ops][grad]") {
  Tensor x = rand64({2, 3, 4}, 8);
  CHECK_GRAD("reshape", [](const V& v) { return ops::reshape(v[0], {4, -1}) * 2.0; }, V{x});
  CHECK_GRAD("permute", [](const V& v) { return ops::permute(v[0], {2, 0, 1}); }, V{x});
  CHECK_GRAD("transpose", [](const V& v) { return ops::transpose(v[0], 0, 2); }, V{x});
  CHECK_GRAD("slice", [](const V& v) { return ops::slice(v[0], 1, 1, 3); }, V{x});
  CHECK_GRAD("slice neg", [](const V& v) { return ops::slice(v[0], -1, -3, -1); }, V{x});
  CHECK_GRAD("concat", [](const V& v) { return ops::concat({v[0], v[1], v[0]}, 1); },
             V{x, rand64({2, 2, 4}, 9)});
  CHECK_GRAD("index_select repeats", [](const V& v) { return ops::index_select(v[0], 2, {3, 0, 3, 1}); }, V{x});
  CHECK_GRAD("unsqueeze/squeeze", [](const V& v) { return ops::squeeze(ops::unsqueeze(v[0], 1), 1); }, V{x});
  CHECK_GRAD("flatten", [](const V& v) { return ops::flatten(v[0], 1, 2); }, V{x});
  Tensor p = Tensor::from_vector(std::vector<double>{1, 2, 3, 4, 5, 6}, {2, 3});
  CHECK(ops::transpose(p, 0, 1).to_vector() == std::vector<double>{1, 4, 2, 5, 3, 6});
  CHECK(ops::slice(p, 1, 1, 3).to_vector() == std::vector<double>{2, 3, 5, 6});
  CHECK(ops::concat({p, p}, 0).shape() == Shape({4, 3}));
  CHECK(ops::index_select(p, 0, {1, 1}).to_vector() == std::vector<double>{4, 5, 6, 4, 5, 6});
  CHECK_THROWS_AS(ops::slice(p, 1, 2, 5), diva::Error);
  CHECK_THROWS_AS(ops::index_select(p, 0, {2}), diva::Error);
  CHECK_THROWS_AS(ops::concat({p, Tensor::zeros({2, 2}, DType::F64)}, 0), diva::Error);
  CHECK_THROWS_AS(ops::permute(p, {0, 0}), diva::Error);
}

TEST_CASE("gradcheck: matmul with transposes and batching", "[ops][grad]") {
  for (bool ta : {false, true})
    for (bool tb : {false, true}) {
      const std::string tag = std::string(ta ? "T" : "N") + (tb ? "T" : "N");
      Tensor a = rand64(ta ? Shape{2, 4, 3} : Shape{2, 3, 4}, 10);
      Tensor b = rand64(tb ? Shape{2, 5, 4} : Shape{2, 4, 5}, 11);
      Tensor b2 = rand64(tb ? Shape{5, 4} : Shape{4, 5}, 12);
      CHECK_GRAD("bmm " + tag, [=](const V& v) { return ops::matmul(v[0], v[1], ta, tb); }, V{a, b});
      CHECK_GRAD("matmul shared b " + tag, [=](const V& v) { return ops::matmul(v[0], v[1], ta, tb); },
                 V{a, b2});
    }
  CHECK_GRAD("matmul 2d", [](const V& v) { return ops::matmul(v[0], v[1]); },
             V{rand64({3, 4}, 13), rand64({4, 2}, 14)});
  CHECK_GRAD("matmul 4d", [](const V& v) { return ops::matmul(v[0], v[1], false, true); },
             V{rand64({2, 2, 3, 4}, 15), rand64({2, 2, 5, 4}, 16)});
  CHECK_GRAD("linear", [](const V& v) { return ops::linear(v[0], v[1], v[2]); },
             V{rand64({2, 3, 4}, 17), rand64({5, 4}, 18), rand64({5}, 19)});
  CHECK_GRAD("linear no bias", [](const V& v) { return ops::linear(v[0], v[1]); },
             V{rand64({3, 4}, 20), rand64({2, 4}, 21)});
  CHECK_THROWS_AS(ops::matmul(Tensor::zeros({2, 3}), Tensor::zeros({4, 2})), diva::Error);
  CHECK_THROWS_AS(ops::linear(Tensor::zeros({2, 3}), Tensor::zeros({4, 2})), diva::Error);
}

TEST_CASE("gemm: BLAS matches the reference loop on odd shapes, both dtypes", "[gemm]") {
  Rng rng(5);
  const int64_t shapes[][3] = {{1, 1, 1}, {7, 13, 5}, {33, 17, 65}, {129, 3, 257}, {64, 64, 64}};
  for (auto& s : shapes)
    for (bool ta : {false, true})
      for (bool tb : {false, true}) {
        const int64_t M = s[0], N = s[1], K = s[2];
        Tensor A = randn({M * K}, rng), B = randn({K * N}, rng), C = randn({M * N}, rng);
        Tensor C2 = C.clone();
        gemm(ta, tb, M, N, K, 0.5f, A.data<float>(), ta ? M : K, B.data<float>(), tb ? K : N, 2.0f,
             C.data<float>(), N);
        gemm_reference<float>(ta, tb, M, N, K, 0.5f, A.data<float>(), ta ? M : K, B.data<float>(),
                              tb ? K : N, 2.0f, C2.data<float>(), N);
        for (int64_t i = 0; i < M * N; ++i) REQUIRE(C.get(i) == Approx(C2.get(i)).epsilon(1e-4).margin(1e-4));
        Tensor Ad = A.to(DType::F64), Bd = B.to(DType::F64), Cd = Tensor::zeros({M * N}, DType::F64);
        Tensor Cd2 = Cd.clone();
        gemm(ta, tb, M, N, K, 1.0, Ad.data<double>(), ta ? M : K, Bd.data<double>(), tb ? K : N, 0.0,
             Cd.data<double>(), N);
        gemm_reference<double>(ta, tb, M, N, K, 1.0, Ad.data<double>(), ta ? M : K, Bd.data<double>(),
                               tb ? K : N, 0.0, Cd2.data<double>(), N);
        for (int64_t i = 0; i < M * N; ++i) REQUIRE(Cd.get(i) == Approx(Cd2.get(i)).epsilon(1e-12).margin(1e-12));
      }
}

namespace {
// nn::gemm against the reference loop on one float shape with padded row strides; C starts
// as NaN when beta is 0 (it must be overwritten, not scaled).
void check_gemm_route(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float beta, Rng& rng,
                      bool blocked_engine = false, float alpha = 0.75f) {
  const int64_t lda = (ta ? M : K) + 3, ldb = (tb ? K : N) + 5, ldc = N + 2;
  Tensor A = randn({(ta ? K : M) * lda}, rng), B = randn({(tb ? N : K) * ldb}, rng);
  Tensor C = beta == 0.0f ? Tensor::full({M * ldc}, std::nanf("")) : randn({M * ldc}, rng);
  Tensor C2 = C.clone();
  if (blocked_engine)  // C = A op(B) (beta 0) or C += A op(B) (beta 1)
    gemm_blocked(tb, M, N, K, A.data<float>(), lda, B.data<float>(), ldb, beta != 0.0f, C.data<float>(), ldc);
  else
    gemm(ta, tb, M, N, K, alpha, A.data<float>(), lda, B.data<float>(), ldb, beta, C.data<float>(), ldc);
  gemm_reference<float>(ta, tb, M, N, K, alpha, A.data<float>(), lda, B.data<float>(), ldb, beta,
                        C2.data<float>(), ldc);
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      INFO((blocked_engine ? "gemm_blocked" : "gemm") << " ta=" << ta << " tb=" << tb << " M=" << M << " N=" << N << " K=" << K << " beta=" << beta
                 << " at (" << i << ", " << j << ")");
      REQUIRE(C.get(i * ldc + j) == Approx(C2.get(i * ldc + j)).epsilon(1e-4).margin(1e-4));
    }
  for (int64_t i = 0; i < M; ++i)  // the padding between rows is never written
    for (int64_t j = N; j < ldc; ++j) {
      const float a = C.get(i * ldc + j), b = C2.get(i * ldc + j);
      REQUIRE(((std::isnan(a) && std::isnan(b)) || a == b));
    }
}
}  // namespace

TEST_CASE("gemm: the small-product kernel and the threaded split match the reference", "[gemm]") {
  Rng rng(11);
  const int saved = num_threads();
  for (int nt : {1, 2}) {
    set_num_threads(nt);
    // A W^T at few rows: the active table's small-product kernel (tails in M, N and K, the
    // threshold itself), the BLAS with the scalar table.
    for (int64_t M : {int64_t(1), int64_t(3), int64_t(4), int64_t(5), int64_t(29), kSmallGemmRows})
      for (int64_t N : {1, 3, 4, 7, 130})
        for (int64_t K : {1, 15, 16, 17, 100})
          for (float beta : {0.0f, 2.0f}) check_gemm_route(false, true, M, N, K, beta, rng);
    check_gemm_route(false, true, kSmallGemmRows + 1, 64, 48, 1.0f, rng);
    check_gemm_route(false, true, 29, 1024, 256, 0.0f, rng);  // large enough to be threaded
    // Large products split by rows (M >= N) and by columns, every transpose.
    for (bool ta : {false, true})
      for (bool tb : {false, true}) {
        check_gemm_route(ta, tb, 301, 70, 150, 0.0f, rng);
        check_gemm_route(ta, tb, 60, 290, 170, 1.0f, rng);
        // A long inner dimension (the weight-gradient shape): K split, partials added.
        for (float beta : {0.0f, 0.5f}) check_gemm_route(ta, tb, 130, 60, 1203, beta, rng);
        // C = A op(B) and C += A op(B) with K <= 2048, N <= 1024 and 768+ rows a thread: the
        // blocked engine (where the table uses it) at one thread and in each half of the row split
        // at two; with alpha 0.75 or a transposed A, the BLAS.
        for (float beta : {0.0f, 1.0f}) check_gemm_route(ta, tb, 1560, 40, 530, beta, rng, false, 1.0f);
        check_gemm_route(ta, tb, 1560, 40, 530, 0.0f, rng);
      }
    // A^T B much wider than tall: computed as B^T A and transposed back, beta 0 over NaN.
    for (float beta : {0.0f, 1.0f}) check_gemm_route(true, false, 60, 290, 170, beta, rng);
  }
  set_num_threads(saved);
}

TEST_CASE("gemm_blocked: the blocked engine matches the reference on odd shapes and strides", "[gemm]") {
  Rng rng(21);
  // Tails of the strip (12 rows with AVX-512, 6 with AVX2), the panel (32 or 16 columns),
  // the 16 x 16 packing transposes, the 256-deep and 192-row blocks. Not accumulating, C starts as NaN and must be overwritten.
  const int64_t shapes[][3] = {{1, 1, 1},      {11, 17, 15},   {12, 32, 16},  {13, 33, 17},  {25, 31, 255},
                               {200, 70, 257}, {193, 16, 600}, {401, 65, 40}, {5, 100, 513}, {30, 9, 1}};
  for (auto& s : shapes)
    for (bool tb : {false, true})
      for (float beta : {0.0f, 1.0f}) check_gemm_route(false, tb, s[0], s[1], s[2], beta, rng, true, 1.0f);
  float a = 0, c = 0;
  CHECK_THROWS_AS(gemm_blocked(false, 1, 1, 0, &a, 1, &a, 1, false, &c, 1), diva::Error);
}

TEST_CASE("gemm: results do not depend on the thread count", "[gemm]") {
  Rng rng(12);
  const int saved = num_threads();
  // A W^T at few rows (the small-product kernel), large A W^T (the BLAS split), and A B
  // through the blocked engine (one call at 1 thread, row blocks shared out at 2). Where
  // our kernels run, each output is summed in one fixed order: equal bit for bit.
  struct Case {
    int64_t M, N, K;
    bool tb, exact;
  };
  const Case cases[] = {{29, 1024, 256, true, true},  {87, 256, 1024, true, true},  {700, 256, 300, true, false},
                        {64, 700, 300, true, true},   {1560, 40, 530, false, true}};
  for (const Case& c : cases) {
    const int64_t M = c.M, N = c.N, K = c.K, ldb = c.tb ? K : N;
    Tensor A = randn({M * K}, rng), B = randn({N * K}, rng);
    Tensor C1 = Tensor::zeros({M * N}), C2 = Tensor::zeros({M * N});
    set_num_threads(1);
    gemm(false, c.tb, M, N, K, 1.0f, A.data<float>(), K, B.data<float>(), ldb, 0.0f, C1.data<float>(), N);
    set_num_threads(2);
    gemm(false, c.tb, M, N, K, 1.0f, A.data<float>(), K, B.data<float>(), ldb, 0.0f, C2.data<float>(), N);
    INFO("M=" << M << " N=" << N << " K=" << K);
    if (c.exact && kernels::active().products) {
      for (int64_t i = 0; i < M * N; ++i) REQUIRE(C1.get(i) == C2.get(i));
    } else {
      for (int64_t i = 0; i < M * N; ++i) REQUIRE(C1.get(i) == Approx(C2.get(i)).epsilon(1e-4).margin(1e-3));  // sums of 300 terms ~ 17
    }
  }
  set_num_threads(saved);
}

TEST_CASE("gemm_packed: matches the reference on odd shapes, with and without bias, any thread count", "[gemm]") {
  Rng rng(21);
  const int saved = num_threads();
  const int64_t shapes[][3] = {{1, 1, 1},   {5, 17, 7},   {12, 32, 33}, {13, 33, 256},
                               {29, 100, 64}, {96, 65, 129}, {1, 128, 7424},
                               // enough work for two threads: split by panels (3 row
                               // blocks), by rows (4 and 8 blocks), K in pieces
                               {29, 130, 1100}, {40, 70, 1500}, {96, 100, 300}};
  for (auto& s : shapes) {
    const int64_t M = s[0], N = s[1], K = s[2];
    const int64_t lda = K + 3, ldc = N + 2, ldw = K + 1;  // padded strides (ldw: the packer's input)
    Tensor A = randn({M * lda}, rng), W = randn({N * ldw}, rng), bias = randn({N}, rng);
    const PackedWeight P(W.data<float>(), N, K, ldw);
    CHECK(P.panel == kernels::active().panel);
    CHECK(P.panels() == (N + P.panel - 1) / P.panel);
    for (bool with_bias : {false, true}) {
      Tensor C = Tensor::full({M * ldc}, std::nanf("")), R = C.clone(), C2 = C.clone();
      set_num_threads(1);
      gemm_packed(M, A.data<float>(), lda, P, with_bias ? bias.data<float>() : nullptr, C.data<float>(), ldc);
      set_num_threads(2);
      gemm_packed(M, A.data<float>(), lda, P, with_bias ? bias.data<float>() : nullptr, C2.data<float>(), ldc);
      gemm_reference<float>(false, true, M, N, K, 1.0f, A.data<float>(), lda, W.data<float>(), ldw, 0.0f,
                            R.data<float>(), ldc);
      for (int64_t i = 0; i < M; ++i) {
        for (int64_t j = 0; j < N; ++j) {
          INFO("M=" << M << " N=" << N << " K=" << K << " bias=" << with_bias << " at (" << i << ", " << j << ")");
          const double want = R.get(i * ldc + j) + (with_bias ? bias.get(j) : 0.0);
          REQUIRE(C.get(i * ldc + j) == Approx(want).epsilon(1e-4).margin(1e-3 * std::sqrt(double(K))));
          REQUIRE(C.get(i * ldc + j) == C2.get(i * ldc + j));  // one summation order per output
        }
        for (int64_t j = N; j < ldc; ++j) REQUIRE(std::isnan(C.get(i * ldc + j)));  // padding untouched
      }
    }
  }
  set_num_threads(saved);
  CHECK_THROWS_AS(PackedWeight(nullptr, 0, 4, 4), diva::Error);
}

TEST_CASE("Tensor::derived: made once, remade after a write through a mutable handle", "[gemm]") {
  Tensor w = Tensor::ones({4, 3});
  int made = 0;
  auto make = [&] {
    ++made;
    return std::static_pointer_cast<const void>(std::make_shared<const float>(w.get(0)));
  };
  const Tensor& cw = w;
  auto a = cw.derived(1, make);
  (void)cw.data<float>();  // a read: still valid
  auto b = cw.derived(1, make);
  CHECK(made == 1);
  CHECK(a == b);
  w.data<float>()[0] = 5.0f;  // a write
  auto c = cw.derived(1, make);
  CHECK(made == 2);
  CHECK(*std::static_pointer_cast<const float>(c) == 5.0f);
  cw.derived(2, make);  // another key replaces the slot
  CHECK(made == 3);
}

TEST_CASE("packed inference route: linear and conv1d under NoGrad match the recorded route, never stale",
          "[gemm]") {
  Rng rng(31);
  Tensor x = randn({1, 29, 48}, rng), w = randn({70, 48}, rng), b = randn({70}, rng);
  w.set_requires_grad(true);
  auto close = [](const Tensor& p, const Tensor& q) {
    REQUIRE(p.numel() == q.numel());
    for (int64_t i = 0; i < p.numel(); ++i) REQUIRE(p.get(i) == Approx(q.get(i)).epsilon(1e-5).margin(1e-5));
  };
  const Tensor recorded = ops::linear_relu(x, w, b);  // records: the BLAS / small route
  Tensor fast;
  {
    NoGrad ng;
    fast = ops::linear_relu(x, w, b);  // packs w
    close(fast, recorded);
    // An optimizer-style in-place update of the weight: the packed copy must follow it.
    float* pw = w.data<float>();
    for (int64_t i = 0; i < w.numel(); ++i) pw[i] *= -0.5f;
    close(ops::linear(x, w, b), [&] {
      Tensor r = Tensor::empty({1, 29, 70});
      gemm_reference<float>(false, true, 29, 70, 48, 1.0f, x.data<float>(), 48, w.data<float>(), 48, 0.0f,
                            r.data<float>(), 70);
      for (int64_t i = 0; i < r.numel(); ++i) r.set(i, r.get(i) + b.get(i % 70));
      return r;
    }());
  }
  // conv1d: each entry's padded input read in place through the tap-major packed weight,
  // one entry and three (3 x 29 = 87 rows: still the packed route), padding up to k - 1.
  for (int64_t B : {1, 3})
    for (int64_t pad : {0, 2, 4}) {
      INFO("B=" << B << " padding=" << pad);
      Tensor cx = randn({B, 16, 29}, rng), cw = randn({24, 16, 5}, rng), cb = randn({24}, rng);
      cw.set_requires_grad(true);
      const Tensor crec = ops::conv1d(cx, cw, cb, pad);
      NoGrad ng;
      close(ops::conv1d(cx, cw, cb, pad), crec);
      float* pw = cw.data<float>();  // in place: the packed copy must follow
      for (int64_t i = 0; i < cw.numel(); ++i) pw[i] *= -0.5f;
      close(ops::conv1d(cx, cw, cb, pad), ops::conv1d_reference(cx, cw, cb, pad));
    }
}

TEST_CASE("gemm_packed: rows zero outside their k0..k1 range may skip those products, long K in pieces", "[gemm]") {
  Rng rng(23);
  const int saved = num_threads();
  // {M, N, K}: ragged ranges in one row block and across blocks, K over one 1024 piece.
  const int64_t shapes[][3] = {{7, 40, 50}, {29, 33, 2600}, {96, 64, 300}, {1, 128, 7424}, {60, 64, 2100}};
  for (auto& s : shapes) {
    const int64_t M = s[0], N = s[1], K = s[2];
    Tensor A = randn({M * K}, rng), W = randn({N * K}, rng), bias = randn({N}, rng);
    std::vector<int64_t> k0(static_cast<size_t>(M)), k1(static_cast<size_t>(M));
    for (int64_t i = 0; i < M; ++i) {
      // Row i is nonzero on [k0, k1): some rows empty, some full, the rest ragged.
      k0[size_t(i)] = i % 5 == 0 ? 0 : (i * 37) % K;
      k1[size_t(i)] = i % 7 == 3 ? k0[size_t(i)] : i % 5 == 0 ? K : std::min(K, k0[size_t(i)] + 1 + (i * 101) % K);
      for (int64_t k = 0; k < K; ++k)
        if (k < k0[size_t(i)] || k >= k1[size_t(i)]) A.set(i * K + k, 0.0);
    }
    const PackedWeight P(W.data<float>(), N, K, K);
    Tensor full = Tensor::empty({M * N}), R = Tensor::empty({M * N});
    gemm_packed(M, A.data<float>(), K, P, bias.data<float>(), full.data<float>(), N);
    gemm_reference<float>(false, true, M, N, K, 1.0f, A.data<float>(), K, W.data<float>(), K, 0.0f, R.data<float>(), N);
    for (int nt : {1, 2}) {
      set_num_threads(nt);
      Tensor C = Tensor::full({M * N}, std::nanf(""));
      gemm_packed(M, A.data<float>(), K, P, bias.data<float>(), C.data<float>(), N, k0.data(), k1.data());
      for (int64_t i = 0; i < M * N; ++i) {
        INFO("M=" << M << " N=" << N << " K=" << K << " threads=" << nt << " at " << i);
        REQUIRE(C.get(i) == full.get(i));  // the same sums, bit for bit (up to a zero's sign)
        REQUIRE(C.get(i) == Approx(R.get(i) + bias.get(i % N)).epsilon(1e-4).margin(1e-3 * std::sqrt(double(K))));
      }
    }
  }
  set_num_threads(saved);
  float a = 1, c = 0;
  const PackedWeight P(&a, 1, 1, 1);
  CHECK_THROWS_AS(gemm_packed(kSmallGemmRows + 1, &a, 1, P, nullptr, &c, 1), diva::Error);
}

TEST_CASE("run_packed: learns which product follows which on a thread; the hint never changes a result",
          "[gemm]") {
  Rng rng(27);
  const int64_t M = 29, K = 1300, N = 70;  // two pieces of K, three panels
  Tensor A = randn({M * K}, rng), W1 = randn({N * K}, rng), W2 = randn({N * K}, rng);
  const auto p1 = std::make_shared<const PackedWeight>(W1.data<float>(), N, K, K);
  const auto p2 = std::make_shared<const PackedWeight>(W2.data<float>(), N, K, K);
  Tensor want1 = Tensor::empty({M * N}), want2 = Tensor::empty({M * N});
  gemm_packed(M, A.data<float>(), K, *p1, nullptr, want1.data<float>(), N);
  gemm_packed(M, A.data<float>(), K, *p2, nullptr, want2.data<float>(), N);
  for (int frame = 0; frame < 3; ++frame) {  // p1 then p2, as a frame's products come
    Tensor c1 = Tensor::empty({M * N}), c2 = Tensor::empty({M * N});
    ops::run_packed(p1, M, A.data<float>(), K, nullptr, c1.data<float>(), N);
    ops::run_packed(p2, M, A.data<float>(), K, nullptr, c2.data<float>(), N);
    for (int64_t i = 0; i < M * N; ++i) {
      REQUIRE(c1.get(i) == want1.get(i));
      REQUIRE(c2.get(i) == want2.get(i));
    }
    CHECK(p1->followed_by() == p2);
    CHECK(p2->followed_by() == (frame == 0 ? nullptr : p1));
  }
  Tensor c = Tensor::empty({M * N});
  gemm_packed(M, A.data<float>(), K, *p1, nullptr, c.data<float>(), N, nullptr, nullptr, p2.get());
  for (int64_t i = 0; i < M * N; ++i) REQUIRE(c.get(i) == want1.get(i));
}

TEST_CASE("conv1d_packed_frames: any frame range equals conv1d, frames on the padding alone give zero",
          "[gemm]") {
  Rng rng(29);
  struct Case {
    int64_t C, O, K, P, T;
  };
  // The paper's decoder shape scaled down, an even kernel, padding past the kernel (the
  // edge frames see only zeros), one channel.
  for (const Case& c : {Case{16, 24, 29, 14, 29}, Case{5, 40, 4, 1, 9}, Case{3, 7, 3, 4, 6}, Case{1, 33, 5, 2, 8}}) {
    INFO("C=" << c.C << " O=" << c.O << " K=" << c.K << " P=" << c.P << " T=" << c.T);
    Tensor x = randn({1, c.C, c.T}, rng), w = randn({c.O, c.C, c.K}, rng);
    NoGrad ng;
    const Tensor ref = ops::conv1d_reference(x, w, Tensor(), c.P);  // (1, O, To)
    const int64_t To = ref.size(2);
    std::vector<float> xp(size_t((c.T + 2 * c.P) * c.C), 0.0f);
    for (int64_t ch = 0; ch < c.C; ++ch)
      for (int64_t t = 0; t < c.T; ++t) xp[size_t((t + c.P) * c.C + ch)] = float(x.get(ch * c.T + t));
    for (auto [t0, t1] : {std::pair<int64_t, int64_t>{0, To}, {To - 1, To}, {1, std::max<int64_t>(1, To - 2)}}) {
      std::vector<float> out(size_t((t1 - t0) * c.O), std::nanf(""));
      const bool packed = ops::conv1d_packed_frames(w, xp.data(), c.T, c.P, t0, t1, out.data());
      REQUIRE(packed == small_gemm_enabled());  // false, writing nothing, where the kernels are off
      if (!packed) return;
      for (int64_t t = t0; t < t1; ++t)
        for (int64_t o = 0; o < c.O; ++o) {
          const double want = ref.get(o * To + t);
          REQUIRE(out[size_t((t - t0) * c.O + o)] == Approx(want).epsilon(1e-5).margin(1e-5 * std::sqrt(double(c.C * c.K))));
          if (t + c.K <= c.P || t >= c.T + c.P) REQUIRE(out[size_t((t - t0) * c.O + o)] == 0.0f);
        }
    }
    std::vector<float> out(size_t(c.O));
    CHECK_THROWS_AS(ops::conv1d_packed_frames(w, xp.data(), c.T, c.P, 0, To + 1, out.data()), diva::Error);
  }
}
