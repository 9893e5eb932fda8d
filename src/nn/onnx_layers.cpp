#include "nn/onnx_layers.h"

#include <cmath>

#include "nn/error.h"
#include "nn/ops/positional.h"

namespace diva::nn::onnx {

namespace {
// (out, in) -> its transpose (in, out), the right operand of MatMul.
std::vector<float> transposed(const Tensor& w) {
  DIVA_CHECK(w.dim() == 2, "onnx linear: weight ", w.shape(), " is not (out, in)");
  const int64_t O = w.size(0), I = w.size(1);
  std::vector<float> t(size_t(O * I));
  for (int64_t o = 0; o < O; ++o)
    for (int64_t i = 0; i < I; ++i) t[size_t(i * O + o)] = float(w.get(o * I + i));
  return t;
}

// (B, T', E) -> (B, H, T', D) with perm (0, 2, 1, 3), or keys as (B, H, D, T) with (0, 2, 3, 1).
std::string heads(Graph& g, const std::string& x, int64_t H, int64_t D, const std::vector<int64_t>& perm) {
  const std::string r = g.node("Reshape", {x, g.ints({0, -1, H, D})});
  return g.node("Transpose", {r}, {Attr::ints("perm", perm)});
}
}  // namespace

std::string slice(Graph& g, const std::string& x, int64_t axis, int64_t first, int64_t last) {
  return g.node("Slice", {x, g.ints({first}), g.ints({last}), g.ints({axis})});
}

std::string linear(Graph& g, const Tensor& weight, const Tensor& bias, const std::string& name, const std::string& x) {
  Graph::Scope s(g, name);
  const std::string w = g.weight(name + ".weight^T", {weight.size(1), weight.size(0)}, transposed(weight));
  std::string y = g.node("MatMul", {x, w});
  if (bias.defined()) y = g.node("Add", {y, g.weight(name + ".bias", bias)});
  return y;
}

std::string linear(Graph& g, const Linear& m, const std::string& name, const std::string& x) {
  return linear(g, m.weight, m.bias, name, x);
}

std::string layer_norm(Graph& g, const LayerNorm& m, const std::string& name, const std::string& x) {
  Graph::Scope s(g, name);
  return g.node("LayerNormalization", {x, g.weight(name + ".weight", m.weight), g.weight(name + ".bias", m.bias)},
                {Attr::i("axis", -1), Attr::f("epsilon", float(m.options.eps))});
}

std::string positional(Graph& g, const PositionalEncoding& m, const std::string& name, const std::string& x,
                       int64_t T) {
  DIVA_CHECK(T >= 1 && T <= m.max_len, "onnx positional '", name, "': T = ", T, " outside [1, ", m.max_len, "]");
  Graph::Scope s(g, name);
  // The module's own table (ops::sinusoidal_encoding), its first T rows; shared by every
  // stream of one module.
  const std::string table = name + ".table";
  const Tensor t = ops::sinusoidal_encoding(m.max_len, m.d, DType::F32);
  std::vector<float> rows(size_t(T * m.d));
  for (int64_t i = 0; i < T * m.d; ++i) rows[size_t(i)] = float(t.get(i));
  const std::string w = table + "[" + std::to_string(T) + "]";
  if (!g.has(w)) g.weight(w, {T, m.d}, rows);  // else emitted for an earlier stream
  return g.node("Add", {x, w});
}

std::string attention(Graph& g, const MultiheadAttention& m, const std::string& name, const std::string& x,
                      Rows rows) {
  const int64_t E = m.options.dim, H = m.options.heads, D = E / H;
  std::string qkv = linear(g, m.in_proj_weight, m.in_proj_bias, name + ".in_proj", x);  // (B, T, 3E)
  Graph::Scope s(g, name);
  std::string q = slice(g, qkv, 2, 0, E);
  const std::string k = slice(g, qkv, 2, E, 2 * E), v = slice(g, qkv, 2, 2 * E, 3 * E);
  if (!rows.all()) q = slice(g, q, 1, rows.first, rows.last);
  // q scaled before the product, as ours and PyTorch's (not the scores).
  q = g.node("Mul", {q, g.weight(name + ".scale", {}, {float(1.0 / std::sqrt(double(D)))})});
  const std::string qh = heads(g, q, H, D, {0, 2, 1, 3}), kh = heads(g, k, H, D, {0, 2, 3, 1}),
                    vh = heads(g, v, H, D, {0, 2, 1, 3});
  const std::string p = g.node("Softmax", {g.node("MatMul", {qh, kh})}, {Attr::i("axis", -1)});  // (B, H, T', T)
  std::string ctx = g.node("Transpose", {g.node("MatMul", {p, vh})}, {Attr::ints("perm", {0, 2, 1, 3})});
  ctx = g.node("Reshape", {ctx, g.ints({0, -1, E})});  // (B, T', E)
  return linear(g, *m.out_proj, name + ".out_proj", ctx);
}

std::string encoder_layer(Graph& g, const TransformerEncoderLayer& m, const std::string& name, const std::string& x,
                          Rows rows) {
  const std::string xr = rows.all() ? x : slice(g, x, 1, rows.first, rows.last);
  auto ff = [&](const std::string& h) {
    const std::string a = g.node("Relu", {linear(g, *m.linear1, name + ".linear1", h)});
    return linear(g, *m.linear2, name + ".linear2", a);
  };
  if (m.options.norm_first) {
    const std::string a = attention(g, *m.self_attn, name + ".self_attn", layer_norm(g, *m.norm1, name + ".norm1", x), rows);
    const std::string h = g.node("Add", {xr, a});
    return g.node("Add", {h, ff(layer_norm(g, *m.norm2, name + ".norm2", h))});
  }
  const std::string a = attention(g, *m.self_attn, name + ".self_attn", x, rows);
  const std::string h = layer_norm(g, *m.norm1, name + ".norm1", g.node("Add", {xr, a}));
  return layer_norm(g, *m.norm2, name + ".norm2", g.node("Add", {h, ff(h)}));
}

std::string encoder(Graph& g, const TransformerEncoder& m, const std::string& name, const std::string& x, Rows rows) {
  std::string h = x;
  for (size_t i = 0; i < m.layers.size(); ++i)
    h = encoder_layer(g, *m.layers[i], name + ".layers." + std::to_string(i), h,
                      i + 1 == m.layers.size() ? rows : Rows{});
  return m.norm ? layer_norm(g, *m.norm, name + ".norm", h) : h;
}

FoldedConv fold_batch_norm(const Conv1d& conv, const BatchNorm1d& bn) {
  const Conv1dOptions& o = conv.options;
  DIVA_CHECK(bn.options.channels == o.out, "fold_batch_norm: BatchNorm1d(", bn.options.channels, ") after Conv1d(",
             o.in, " -> ", o.out, ")");
  FoldedConv f{o.out, o.in, o.kernel, o.padding, {}, {}};
  f.weight.resize(size_t(o.out * o.in * o.kernel));
  f.bias.resize(size_t(o.out));
  const int64_t n = o.in * o.kernel;
  for (int64_t c = 0; c < o.out; ++c) {
    const double s = (bn.weight.defined() ? bn.weight.get(c) : 1.0) / std::sqrt(bn.running_var.get(c) + bn.options.eps);
    const double b = conv.bias.defined() ? conv.bias.get(c) : 0.0;
    for (int64_t i = 0; i < n; ++i) f.weight[size_t(c * n + i)] = float(conv.weight.get(c * n + i) * s);
    f.bias[size_t(c)] = float((b - bn.running_mean.get(c)) * s + (bn.bias.defined() ? bn.bias.get(c) : 0.0));
  }
  return f;
}

std::string conv1d(Graph& g, const FoldedConv& c, const std::string& name, const std::string& x) {
  Graph::Scope s(g, name);
  const std::string w = g.weight(name + ".weight", {c.out, c.in, c.kernel}, c.weight);
  const std::string b = g.weight(name + ".bias", {c.out}, c.bias);
  return g.node("Conv", {x, w, b},
                {Attr::ints("kernel_shape", {c.kernel}), Attr::ints("pads", {c.padding, c.padding}),
                 Attr::ints("strides", {1}), Attr::ints("dilations", {1}), Attr::i("group", 1)});
}

std::string conv1d(Graph& g, const Conv1d& m, const std::string& name, const std::string& x) {
  const Conv1dOptions& o = m.options;
  FoldedConv c{o.out, o.in, o.kernel, o.padding, {}, std::vector<float>(size_t(o.out), 0.f)};
  c.weight.resize(size_t(m.weight.numel()));
  for (int64_t i = 0; i < m.weight.numel(); ++i) c.weight[size_t(i)] = float(m.weight.get(i));
  if (m.bias.defined())
    for (int64_t i = 0; i < o.out; ++i) c.bias[size_t(i)] = float(m.bias.get(i));
  return conv1d(g, c, name, x);
}

}  // namespace diva::nn::onnx
