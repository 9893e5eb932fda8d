#pragma once
// Shape ops: reshape (a view), permute/transpose, slice, concat, index_select.
#include <vector>

#include "nn/tensor.h"

namespace diva::nn::ops {

// Same elements, new shape; one extent may be -1 (inferred). Shares storage.
Tensor reshape(const Tensor& a, const std::vector<int64_t>& shape);
Tensor reshape_as(const Tensor& a, const Shape& shape);  // exact shape, no -1
Tensor unsqueeze(const Tensor& a, int dim);
Tensor squeeze(const Tensor& a, int dim);
Tensor flatten(const Tensor& a, int start_dim, int end_dim);  // merges [start, end]

// out.shape[k] = a.shape[perm[k]].
Tensor permute(const Tensor& a, const std::vector<int>& perm);
Tensor transpose(const Tensor& a, int d0, int d1);

// Elements [start, end) along dim (negative start/end count from the end).
Tensor slice(const Tensor& a, int dim, int64_t start, int64_t end);
// Joins along dim; all other extents must agree.
Tensor concat(const std::vector<Tensor>& parts, int dim);
// Gathers entries `index` along dim (repeats allowed; backward accumulates).
Tensor index_select(const Tensor& a, int dim, const std::vector<int64_t>& index);

}  // namespace diva::nn::ops
