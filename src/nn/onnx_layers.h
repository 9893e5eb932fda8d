#pragma once
// Our modules' inference (eval) arithmetic as ONNX nodes (src/nn/onnx.h). Each function
// appends what the module's forward computes in eval mode to g and returns the output
// value; `name` is the module's dotted path (its checkpoint name), which names its
// initializers and scopes its nodes. Shapes as in the modules: B (a graph symbol), T, C.
#include <string>
#include <vector>

#include "nn/layers.h"
#include "nn/onnx.h"
#include "nn/transformer.h"

namespace diva::nn::onnx {

// Rows [first, last) of a sequence (dim 1); last < 0: every row. The forward_rows of the
// attention and encoder modules: the output only for these query rows.
struct Rows {
  int64_t first = 0, last = -1;
  bool all() const { return last < 0; }
};

// x: (..., in) -> (..., out): MatMul by the transposed weight ("<name>.weight^T"), Add bias.
std::string linear(Graph& g, const Linear& m, const std::string& name, const std::string& x);
// The same for a weight (out, in) and bias (out) held outside a Linear (the packed
// attention in-projection).
std::string linear(Graph& g, const Tensor& weight, const Tensor& bias, const std::string& name, const std::string& x);
// LayerNormalization over the last dim (opset 17).
std::string layer_norm(Graph& g, const LayerNorm& m, const std::string& name, const std::string& x);
// x (B, T, d) + the sinusoidal table's first T rows.
std::string positional(Graph& g, const PositionalEncoding& m, const std::string& name, const std::string& x,
                       int64_t T);
// Multi-head self-attention without a key mask: x (B, T, E) -> (B, rows, E).
std::string attention(Graph& g, const MultiheadAttention& m, const std::string& name, const std::string& x,
                      Rows rows = {});
std::string encoder_layer(Graph& g, const TransformerEncoderLayer& m, const std::string& name, const std::string& x,
                          Rows rows = {});
// Every layer in full but the last, which (and the final norm) runs for `rows`.
std::string encoder(Graph& g, const TransformerEncoder& m, const std::string& name, const std::string& x,
                    Rows rows = {});

// Rows [first, last) of x along `axis` (a Slice with constant bounds).
std::string slice(Graph& g, const std::string& x, int64_t axis, int64_t first, int64_t last);

// A Conv1d followed by a BatchNorm1d in eval, folded into one convolution:
// w' = w s, b' = (b - mean) s + beta, s = gamma / sqrt(var + eps), computed in double.
struct FoldedConv {
  int64_t out = 0, in = 0, kernel = 0, padding = 0;
  std::vector<float> weight;  // (out, in, kernel)
  std::vector<float> bias;    // (out)
};
FoldedConv fold_batch_norm(const Conv1d& conv, const BatchNorm1d& bn);
// x (B, C, T) -> (B, out, T'): ONNX Conv with the folded weight.
std::string conv1d(Graph& g, const FoldedConv& c, const std::string& name, const std::string& x);
// x (B, C, T) -> (B, out, T'): an unfolded Conv1d.
std::string conv1d(Graph& g, const Conv1d& m, const std::string& name, const std::string& x);

}  // namespace diva::nn::onnx
