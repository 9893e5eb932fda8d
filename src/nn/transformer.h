#pragma once
// Multi-head self-attention and the transformer encoder, PyTorch-compatible in math,
// defaults and parameter names (batch_first layout):
//   self_attn.in_proj_weight (3E, E), self_attn.in_proj_bias (3E),
//   self_attn.out_proj.weight (E, E), self_attn.out_proj.bias (E),
//   linear1 (ff, E), linear2 (E, ff), norm1, norm2.
#include <memory>
#include <vector>

#include "nn/layers.h"

namespace diva::nn {

struct AttentionOptions {
  int64_t dim = 256;
  int64_t heads = 8;
  double dropout = 0.0;  // on the attention weights, as PyTorch
};

// x: (B, T, E); key_mask: undefined, or (B, T) with nonzero = this key is padding and is
// ignored (PyTorch's key_padding_mask). out: (B, T, E).
class MultiheadAttention : public Module {
 public:
  MultiheadAttention(const AttentionOptions& o, Rng& rng);
  Tensor forward(const Tensor& x, const Tensor& key_mask = Tensor(), Rng* rng = nullptr) const;
  // Rows [q0, q1) of forward(x, key_mask) (dim 1), bit for bit, with the output projection
  // only for those queries (keys and values still come from every row). Inference only:
  // refuses training mode with dropout, whose draws would not line up.
  Tensor forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const;
  Tensor in_proj_weight, in_proj_bias;
  std::shared_ptr<Linear> out_proj;
  AttentionOptions options;

 private:
  friend class TransformerEncoderLayer;
  // The one implementation of both: output rows [q0, q1), or every row when q1 < 0.
  Tensor forward_impl(const Tensor& x, const Tensor& key_mask, Rng* rng, int64_t q0, int64_t q1) const;
};

struct EncoderLayerOptions {
  int64_t dim = 256;
  int64_t heads = 8;
  int64_t ff = 1024;
  double dropout = 0.1;
  double eps = 1e-5;
  bool norm_first = false;  // false: post-norm (PyTorch's default, the paper's config)
};

// Post-norm: x = norm1(x + drop(sa(x))); x = norm2(x + drop(linear2(drop(relu(linear1(x)))))).
// Pre-norm:  x = x + drop(sa(norm1(x)));  x = x + drop(ff(norm2(x))).
class TransformerEncoderLayer : public Module {
 public:
  TransformerEncoderLayer(const EncoderLayerOptions& o, Rng& rng);
  Tensor forward(const Tensor& x, const Tensor& key_mask = Tensor(), Rng* rng = nullptr) const;
  // Rows [q0, q1) of forward(x, key_mask), bit for bit: attention reads every row, the
  // rest of the layer runs only for these (a live frame's decoder needs a few rows of the
  // last layer). Inference only, as MultiheadAttention::forward_rows.
  Tensor forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const;
  std::shared_ptr<MultiheadAttention> self_attn;
  std::shared_ptr<Linear> linear1, linear2;
  std::shared_ptr<LayerNorm> norm1, norm2;
  std::shared_ptr<Dropout> dropout, dropout1, dropout2;
  EncoderLayerOptions options;

 private:
  // The one implementation of both: output rows [q0, q1), or every row when q1 < 0.
  Tensor forward_impl(const Tensor& x, const Tensor& key_mask, Rng* rng, int64_t q0, int64_t q1) const;
};

struct EncoderOptions {
  EncoderLayerOptions layer;
  int64_t layers = 3;
  bool final_norm = false;  // a LayerNorm after the stack ("norm"), usual with pre-norm
};

// A stack of encoder layers: layers.0 ... layers.N-1 (+ norm).
class TransformerEncoder : public Module {
 public:
  TransformerEncoder(const EncoderOptions& o, Rng& rng);
  Tensor forward(const Tensor& x, const Tensor& key_mask = Tensor(), Rng* rng = nullptr) const;
  // Rows [q0, q1) of forward(x, key_mask), bit for bit: every layer but the last in full,
  // the last (and the final norm) only for these rows. Inference only.
  Tensor forward_rows(const Tensor& x, const Tensor& key_mask, int64_t q0, int64_t q1) const;
  std::vector<std::shared_ptr<TransformerEncoderLayer>> layers;
  std::shared_ptr<LayerNorm> norm;
  EncoderOptions options;

 private:
  struct Layers : Module {
    Layers() : Module("ModuleList") {}
    using Module::register_module;
  };
  std::shared_ptr<Layers> list_;
};

}  // namespace diva::nn
