// Tensor storage, views, dtype conversion, and the tape's bookkeeping.
#include <catch2/catch.hpp>

#include "nn/nn.h"
#include "support/gradcheck.h"

using namespace diva::nn;

TEST_CASE("tensor: shape, fill, view shares storage, clone does not", "[tensor]") {
  Tensor t = Tensor::zeros({2, 3, 4});
  CHECK(t.numel() == 24);
  CHECK(t.shape().str() == "(2, 3, 4)");
  CHECK(t.size(-1) == 4);
  t.set(5, 2.5);
  Tensor v = t.view({6, 4});
  CHECK(v.get(5) == 2.5);
  v.set(0, 1.0);
  CHECK(t.get(0) == 1.0);
  Tensor c = t.clone();
  c.set(0, 7.0);
  CHECK(t.get(0) == 1.0);
  CHECK_THROWS_AS(t.view({5, 5}), diva::Error);
  CHECK_THROWS_AS(t.data<double>(), diva::Error);
  Tensor d = t.to(DType::F64);
  CHECK(d.get(5) == 2.5);
  CHECK(d.dtype() == DType::F64);
}

TEST_CASE("tensor: errors name the shapes", "[tensor]") {
  Tensor a = Tensor::zeros({2, 3}), b = Tensor::zeros({4, 3});
  try {
    (void)ops::add(a, b);
    FAIL("no error");
  } catch (const diva::Error& e) {
    std::string m = e.what();
    CHECK(m.find("(2, 3)") != std::string::npos);
    CHECK(m.find("(4, 3)") != std::string::npos);
    CHECK(m.find("add") != std::string::npos);
  }
}

TEST_CASE("pool: a freed block of the same size is re-used", "[tensor]") {
  const PoolStats before = pool_stats();
  { Tensor a = Tensor::empty({1000, 17}); }
  { Tensor b = Tensor::empty({1000, 17}); }
  const PoolStats after = pool_stats();
  CHECK(after.hits >= before.hits + 1);
}

TEST_CASE("tape: records only when an input needs a gradient", "[tape]") {
  Tape& tape = Tape::current();
  tape.clear();
  Tensor a = Tensor::ones({3});
  Tensor b = Tensor::ones({3});
  Tensor c = a + b;
  CHECK(tape.num_nodes() == 0);
  CHECK(!c.requires_grad());
  a.set_requires_grad(true);
  Tensor d = a * b;
  CHECK(tape.num_nodes() == 1);
  CHECK(d.requires_grad());
  {
    NoGrad ng;
    Tensor e = a * b;
    CHECK(tape.num_nodes() == 1);
    CHECK(!e.requires_grad());
  }
  tape.clear();
}

TEST_CASE("tape: gradients accumulate over uses and across backward calls", "[tape]") {
  Tensor x = Tensor::from_vector(std::vector<double>{1, 2, 3}, {3});
  x.set_requires_grad(true);
  // y = sum(x * x + x) -> dy/dx = 2x + 1; x used three times.
  backward(ops::sum(x * x + x));
  CHECK(x.grad().to_vector() == std::vector<double>{3, 5, 7});
  backward(ops::sum(x));  // accumulates
  CHECK(x.grad().to_vector() == std::vector<double>{4, 6, 8});
  x.zero_grad();
  CHECK(!x.grad().defined());
  // The same tensor handed to both inputs of add must not alias the two gradients.
  Tensor y = x + 0.0;
  backward(ops::sum(ops::add(y, y) * y));  // 2 y^2 -> 4 y
  CHECK(x.grad().to_vector() == std::vector<double>{4, 8, 12});
}

TEST_CASE("tape: each leaf is reported once, as soon as its gradient is final", "[tape]") {
  // loss = sum((a * x) * b + c * 0): a and x are used first, b later, c in a branch that
  // reaches the loss with a zero gradient; u is used by nothing that reaches the loss.
  auto leaf = [](std::vector<double> v) {
    Tensor t = Tensor::from_vector(v, {int64_t(v.size())});
    t.set_requires_grad(true);
    return t;
  };
  Tensor x = leaf({1, 2}), a = leaf({3, 4}), b = leaf({5, 6}), c = leaf({7, 8}), u = leaf({1, 1});
  Tensor unused = u * 2.0;  // one statement per node: C++ leaves the order inside one open
  Tensor ax = a * x;
  Tensor axb = ax * b;
  Tensor c0 = c * 0.0;
  Tensor loss = ops::sum(axb + c0);
  std::vector<std::pair<const TensorImpl*, std::vector<double>>> seen;
  backward(loss, [&](const TensorImpl* t) {
    for (const Tensor* p : {&x, &a, &b, &c, &u})
      if (p->impl() == t) seen.emplace_back(t, p->grad().defined() ? p->grad().to_vector() : std::vector<double>{});
  });
  (void)unused;
  REQUIRE(seen.size() == 5);  // every leaf of the tape once, u too (no gradient)
  auto when = [&](const Tensor& t) {
    for (size_t i = 0; i < seen.size(); ++i)
      if (seen[i].first == t.impl()) return int(i);
    return -1;
  };
  // c's and b's last uses come after a's and x's first one: they are final earlier.
  CHECK(when(c) < when(a));
  CHECK(when(b) < when(a));
  CHECK(when(b) < when(x));
  // The gradient handed over is the final one.
  CHECK(seen[size_t(when(x))].second == std::vector<double>{15, 24});
  CHECK(seen[size_t(when(a))].second == std::vector<double>{5, 12});
  CHECK(seen[size_t(when(b))].second == std::vector<double>{3, 8});
  CHECK(seen[size_t(when(c))].second == std::vector<double>{0, 0});
  CHECK(seen[size_t(when(u))].second.empty());
  CHECK(x.grad().to_vector() == std::vector<double>{15, 24});  // not added twice
  CHECK(!u.grad().defined());
}

TEST_CASE("tape: backward needs a scalar loss that depends on a leaf", "[tape]") {
  Tensor x = Tensor::ones({2}, DType::F64);
  x.set_requires_grad(true);
  Tensor y = x * x;
  CHECK_THROWS_AS(backward(y), diva::Error);
  Tape::current().clear();
  Tensor z = ops::sum(Tensor::ones({2}));
  CHECK_THROWS_AS(backward(z), diva::Error);
}

TEST_CASE("tape: deep chains do not recurse", "[tape]") {
  Tensor x = Tensor::scalar(1.0, DType::F64);
  x.set_requires_grad(true);
  Tensor y = x;
  for (int i = 0; i < 200000; ++i) y = y * 1.0;
  backward(y);
  CHECK(x.grad().item() == 1.0);
}

TEST_CASE("tape: a backward shape mismatch names the op", "[tape]") {
  Tensor x = Tensor::ones({3}, DType::F64);
  x.set_requires_grad(true);
  Tensor y = x * 2.0;
  Tensor bad = Tensor::empty({3}, DType::F64);
  Tape::current().record("badop", {&y}, bad, [](BackwardCtx& c) { c.add(0, Tensor::ones({4}, DType::F64)); });
  try {
    backward(ops::sum(bad));
    FAIL("no error");
  } catch (const diva::Error& e) {
    std::string m = e.what();
    CHECK(m.find("badop") != std::string::npos);
    CHECK(m.find("(4,)") != std::string::npos);
    CHECK(m.find("(3,)") != std::string::npos);
  }
}

TEST_CASE("rng: deterministic, state round trip", "[rng]") {
  Rng a(42), b(42);
  for (int i = 0; i < 10; ++i) CHECK(a.next_u64() == b.next_u64());
  auto s = a.state();
  const double u = a.uniform();
  b.set_state(s);
  CHECK(b.uniform() == u);
  Rng c(7);
  double m = 0, v = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double x = c.normal();
    m += x;
    v += x * x;
  }
  m /= n;
  v = v / n - m * m;
  CHECK(std::abs(m) < 0.03);
  CHECK(std::abs(v - 1) < 0.05);
}
