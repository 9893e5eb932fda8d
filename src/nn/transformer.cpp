// Multi-head attention = packed in-projection, the fused scaled dot-product attention of
// ops/attention.h (tested against its composite of primitives), out-projection.
#include "nn/transformer.h"

#include <cmath>
#include <limits>

#include "nn/ops/attention.h"
#include "nn/ops/dropout.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/norm.h"
#include "nn/ops/shape.h"
#include "nn/ops/softmax.h"

namespace diva::nn {

MultiheadAttention::MultiheadAttention(const AttentionOptions& o, Rng& rng)
    : Module("MultiheadAttention"), options(o) {
  DIVA_CHECK(o.dim > 0 && o.heads > 0 && o.dim % o.heads == 0, "MultiheadAttention: dim ", o.dim,
             " must be a positive multiple of heads ", o.heads);
  // PyTorch: xavier_uniform on the packed (3E, E) projection, zero biases.
  in_proj_weight = register_parameter("in_proj_weight", init_xavier_uniform({3 * o.dim, o.dim}, o.dim, 3 * o.dim, rng));
  in_proj_bias = register_parameter("in_proj_bias", Tensor::zeros({3 * o.dim}));
  out_proj = register_module("out_proj", std::make_shared<Linear>(LinearOptions{o.dim, o.dim, true}, rng));
  out_proj->bias.fill(0.0);
}

namespace {
// forward_rows' preconditions: rows inside x, and inference (no dropout to draw).
void check_rows(const char* who, const Module& m, double dropout, const Tensor& x, int64_t q0, int64_t q1) {
  DIVA_CHECK(x.dim() == 3, who, ": input ", x.shape(), " is not (B, T, E)");
  DIVA_CHECK(0 <= q0 && q0 < q1 && q1 <= x.size(1), who, ": rows [", q0, ", ", q1, ") outside the ", x.size(1),
             " rows of ", x.shape());
  DIVA_CHECK(!m.is_training() || dropout == 0.0, who, " is for inference; this module trains with dropout ",
             dropout);
}
// Rows [q0, q1) of t along dim 1; t itself when q1 < 0 (every row).
Tensor rows_of(const Tensor& t, int64_t q0, int64_t q1) { return q1 < 0 ? t : ops::slice(t, 1, q0, q1); }
}  // namespace

// x: (B, T, E) -> (B, T, E). Heads H, head width D = E / H.
Tensor MultiheadAttention::forward(const Tensor& x, const Tensor& key_mask, Rng* rng) const {
  return forward_impl(x, key_mask, rng, 0, -1);
}

Tensor MultiheadAttention::forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const {
  check_rows("MultiheadAttention::forward_rows", *this, options.dropout, x, q0, q1);
  return forward_impl(x, key_mask, nullptr, q0, q1);
}

Tensor MultiheadAttention::forward_impl(const Tensor& x, const Tensor& key_mask, Rng* rng, int64_t q0,
                                        int64_t q1) const {
  const int64_t E = options.dim, H = options.heads;
  DIVA_CHECK(x.dim() == 3 && x.size(2) == E, "MultiheadAttention(dim=", E, "): input ", x.shape(),
             " is not (B, T, ", E, ")");
  const double p = is_training() ? options.dropout : 0.0;
  DIVA_CHECK(p == 0.0 || rng != nullptr, "MultiheadAttention: attention dropout in training needs an Rng");
  Tensor qkv = ops::linear(x, in_proj_weight, in_proj_bias);  // (B, T, 3E)
  // The fused kernel; ops::attention_reference is the same math from primitives. Keys and
  // values come from every row; the output projection runs for the rows asked.
  Tensor ctx = ops::attention(qkv, H, key_mask, p, rng);      // (B, T, E)
  return out_proj->forward(rows_of(ctx, q0, q1));
}

TransformerEncoderLayer::TransformerEncoderLayer(const EncoderLayerOptions& o, Rng& rng)
    : Module("TransformerEncoderLayer"), options(o) {
  self_attn = register_module("self_attn", std::make_shared<MultiheadAttention>(
                                               AttentionOptions{o.dim, o.heads, o.dropout}, rng));
  linear1 = register_module("linear1", std::make_shared<Linear>(LinearOptions{o.dim, o.ff, true}, rng));
  dropout = register_module("dropout", std::make_shared<Dropout>(o.dropout));
  linear2 = register_module("linear2", std::make_shared<Linear>(LinearOptions{o.ff, o.dim, true}, rng));
  norm1 = register_module("norm1", std::make_shared<LayerNorm>(LayerNormOptions{o.dim, o.eps}));
  norm2 = register_module("norm2", std::make_shared<LayerNorm>(LayerNormOptions{o.dim, o.eps}));
  dropout1 = register_module("dropout1", std::make_shared<Dropout>(o.dropout));
  dropout2 = register_module("dropout2", std::make_shared<Dropout>(o.dropout));
}

// x: (B, T, E) -> (B, T, E).
Tensor TransformerEncoderLayer::forward(const Tensor& x, const Tensor& key_mask, Rng* rng) const {
  return forward_impl(x, key_mask, rng, 0, -1);
}

Tensor TransformerEncoderLayer::forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const {
  check_rows("TransformerEncoderLayer::forward_rows", *this, options.dropout, x, q0, q1);
  return forward_impl(x, key_mask, nullptr, q0, q1);
}

Tensor TransformerEncoderLayer::forward_impl(const Tensor& x, const Tensor& key_mask, Rng* rng, int64_t q0,
                                             int64_t q1) const {
  auto ff_inner = [&](const Tensor& h) {
    // linear1, ReLU and dropout fused: the same math and draws as
    // dropout->forward(ops::relu(linear1->forward(h)), rng).
    Tensor a;
    if (dropout->is_training() && dropout->p > 0.0) {
      DIVA_CHECK(rng != nullptr, "Dropout(p=", dropout->p, ") in training mode needs an Rng");
      a = ops::linear_relu_dropout(h, linear1->weight, linear1->bias, dropout->p, true, *rng);
    } else {
      a = ops::linear_relu(h, linear1->weight, linear1->bias);
    }
    return linear2->forward(a);
  };
  const Tensor xr = rows_of(x, q0, q1);
  if (options.norm_first) {
    Tensor h = ops::add(xr, dropout1->forward(self_attn->forward_impl(norm1->forward(x), key_mask, rng, q0, q1), rng));
    return ops::add(h, dropout2->forward(ff_inner(norm2->forward(h)), rng));
  }
  // Post-norm: norm(x + dropout(branch)) fused, the same math and draws as
  // norm1->forward(ops::add(x, dropout1->forward(branch, rng))).
  auto add_norm = [&](const Tensor& res, const Tensor& branch, const LayerNorm& norm, const Dropout& drop) {
    return ops::add_dropout_layer_norm(res, branch, norm.weight, norm.bias, norm.options.eps, drop.p,
                                       drop.is_training(), rng);
  };
  Tensor h = add_norm(xr, self_attn->forward_impl(x, key_mask, rng, q0, q1), *norm1, *dropout1);
  return add_norm(h, ff_inner(h), *norm2, *dropout2);
}

TransformerEncoder::TransformerEncoder(const EncoderOptions& o, Rng& rng)
    : Module("TransformerEncoder"), options(o) {
  DIVA_CHECK(o.layers > 0, "TransformerEncoder: at least one layer");
  list_ = register_module("layers", std::make_shared<Layers>());
  for (int64_t i = 0; i < o.layers; ++i)
    layers.push_back(list_->register_module(std::to_string(i), std::make_shared<TransformerEncoderLayer>(o.layer, rng)));
  if (o.final_norm) norm = register_module("norm", std::make_shared<LayerNorm>(LayerNormOptions{o.layer.dim, o.layer.eps}));
}

Tensor TransformerEncoder::forward(const Tensor& x, const Tensor& key_mask, Rng* rng) const {
  Tensor h = x;
  for (const auto& l : layers) h = l->forward(h, key_mask, rng);
  return norm ? norm->forward(h) : h;
}

Tensor TransformerEncoder::forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const {
  check_rows("TransformerEncoder::forward_rows", *this, options.layer.dropout, x, q0, q1);
  Tensor h = x;
  for (size_t i = 0; i + 1 < layers.size(); ++i) h = layers[i]->forward(h, key_mask, nullptr);
  h = layers.back()->forward_rows(h, key_mask, q0, q1);
  return norm ? norm->forward(h) : h;
}

}  // namespace diva::nn
