// Our ONNX writer (src/nn/onnx.h): the protobuf wire format against the encoding guide's
// worked examples, and a Graph that refuses wiring mistakes naming the node. That python3-onnx
// reads our files and re-serialises them byte for byte, and that ONNX Runtime runs them,
// is tests/runtime/test_onnx.cpp.
#include <catch2/catch.hpp>

#include "nn/onnx.h"
#include "nn/onnx_layers.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::nn::onnx;

namespace {
std::string hex(const std::string& b) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (unsigned char c : b) s += std::string(s.empty() ? "" : " ") + d[c >> 4] + d[c & 15];
  return s;
}
}  // namespace

TEST_CASE("ProtoWriter: the protobuf encoding guide's examples", "[onnx]") {
  // developers.google.com/protocol-buffers/docs/encoding: field 1 = 150 is 08 96 01;
  // field 2 = "testing" is 12 07 74 65 73 74 69 6e 67.
  ProtoWriter a;
  a.int_field(1, 150);
  CHECK(hex(a.bytes()) == "08 96 01");
  ProtoWriter b;
  b.bytes_field(2, std::string("testing"));
  CHECK(hex(b.bytes()) == "12 07 74 65 73 74 69 6e 67");
  // Embedded message: field 3 holding the first example is 1a 03 08 96 01.
  ProtoWriter c;
  c.message_field(3, a);
  CHECK(hex(c.bytes()) == "1a 03 08 96 01");
  // Varint edges: 0, 127, 128, 2^63 - 1, and a negative int64 (always ten bytes).
  auto varint = [](int64_t v) {
    ProtoWriter w;
    w.int_field(1, v);
    return hex(w.bytes());
  };
  CHECK(varint(0) == "08 00");
  CHECK(varint(127) == "08 7f");
  CHECK(varint(128) == "08 80 01");
  CHECK(varint(INT64_MAX) == "08 ff ff ff ff ff ff ff ff 7f");
  CHECK(varint(-1) == "08 ff ff ff ff ff ff ff ff ff 01");
  // fixed32 float: 1.0f = 0x3f800000, little-endian, wire type 5.
  ProtoWriter f;
  f.float_field(2, 1.0f);
  CHECK(hex(f.bytes()) == "15 00 00 80 3f");
  // A field number above 15 takes a two-byte key: field 20, wire type 0 = a0 01.
  ProtoWriter k;
  k.int_field(20, 2);
  CHECK(hex(k.bytes()) == "a0 01 02");
}

TEST_CASE("onnx::Graph: wiring mistakes are errors naming the node and the value", "[onnx]") {
  Graph g("g");
  const std::string x = g.input("x", {"batch", 3});
  CHECK_THAT(test::error_of([&] { g.node("Relu", {"y"}); }), Catch::Contains("reads 'y'") && Catch::Contains("Relu_"));
  CHECK_THAT(test::error_of([&] { g.input("x", {1}); }), Catch::Contains("'x' is already defined"));
  CHECK_THAT(test::error_of([&] { g.weight("w", {2, 2}, {1.f, 2.f, 3.f}); }),
             Catch::Contains("3 values for 4 elements"));
  CHECK_THAT(test::error_of([&] { g.output("nothing", "out", {1}); }), Catch::Contains("reads 'nothing'"));
  // Integer constants are shared by value; node names carry the scope.
  CHECK(g.ints({0, -1, 4}) == g.ints({0, -1, 4}));
  CHECK(g.ints({0, -1, 4}) == "const_i64_0_m1_4");
  std::string y;
  {
    Graph::Scope s(g, "enc");
    Graph::Scope t(g, "layers.0");
    y = g.node("Relu", {x});
  }
  CHECK(y.rfind("enc.layers.0/Relu_", 0) == 0);
  g.output(y, "y", {"batch", 3});
  CHECK(g.num_nodes() == 2);  // Relu, and the Identity that names the output
  CHECK(g.serialize({}).size() > 0);
}

TEST_CASE("fold_batch_norm: the folded conv is conv then BatchNorm in eval", "[onnx]") {
  nn::Rng rng(3);
  nn::Conv1d conv({4, 3, 3, 1, true}, rng);
  nn::BatchNorm1d bn({3});
  for (int64_t c = 0; c < 3; ++c) {
    bn.running_mean.set(c, rng.uniform(-1, 1));
    bn.running_var.set(c, rng.uniform(0.2, 2));
    bn.weight.set(c, rng.uniform(0.5, 1.5));
    bn.bias.set(c, rng.uniform(-1, 1));
  }
  bn.eval();
  const nn::Tensor x = nn::randn({2, 4, 7}, rng);
  const nn::Tensor ref = bn.forward(conv.forward(x));  // (2, 3, 7)
  const FoldedConv f = fold_batch_norm(conv, bn);
  // The folded weight applied directly (zero padding 1, kernel 3).
  double worst = 0;
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t o = 0; o < 3; ++o)
      for (int64_t t = 0; t < 7; ++t) {
        double s = f.bias[size_t(o)];
        for (int64_t i = 0; i < 4; ++i)
          for (int64_t k = 0; k < 3; ++k) {
            const int64_t u = t + k - 1;
            if (u >= 0 && u < 7) s += double(f.weight[size_t((o * 4 + i) * 3 + k)]) * x.get((b * 4 + i) * 7 + u);
          }
        worst = std::max(worst, std::abs(s - ref.get((b * 3 + o) * 7 + t)));
      }
  CHECK(worst < 1e-5);
}
