#pragma once
// Scaled dot-product attention over packed projections, the core of multi-head
// self-attention (PyTorch's math: q is scaled by 1/sqrt(D) before the product, softmax
// over keys, dropout on the attention weights, weights times values).
//
// Letters: B batch, T frames (queries = keys), H heads, D head width, E = H * D.
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::nn::ops {

// qkv: (B, T, 3E), each row [q | k | v] with head h in columns [h D, (h+1) D) of each
//      part, exactly as Linear(E -> 3E) with PyTorch's packed in_proj produces it.
// key_mask: undefined, or (B, T) with nonzero = this key is padding and is ignored; a
//      query whose keys are all padding gets zeros (as masked_softmax).
// p: dropout probability on the attention weights; 0 = none. When p > 0, rng is required
//      and B*H*T*T keep draws are taken in the flat order of (B, H, T, T), the order
//      ops::dropout would draw them on the weights tensor.
// out: (B, T, E) with head h in columns [h D, (h+1) D) (the heads already concatenated).
//
// Fused: each (b, h) computes scores, softmax, dropout and the weighted values in
// cache-sized local buffers, in parallel over B*H, with no permuted copies; backward
// is hand-written from the saved weights. Results do not depend on the thread count.
Tensor attention(const Tensor& qkv, int64_t heads, const Tensor& key_mask = Tensor(), double p = 0.0,
                 Rng* rng = nullptr);

// The same contract composed from primitives (reshape, permute, slice, batched matmul,
// masked softmax, dropout), whose backward is the primitives' backward. The reference the
// fused op is tested against.
Tensor attention_reference(const Tensor& qkv, int64_t heads, const Tensor& key_mask = Tensor(),
                           double p = 0.0, Rng* rng = nullptr);

}  // namespace diva::nn::ops
