#pragma once
// Reductions (sum, mean) and their adjoint, broadcast_to.
#include <vector>

#include "nn/tensor.h"

namespace diva::nn::ops {

Tensor sum(const Tensor& a);   // all elements -> shape ()
Tensor mean(const Tensor& a);  // all elements -> shape ()
// Over the given dims (negative allowed); keepdim keeps them as size 1.
Tensor sum(const Tensor& a, const std::vector<int>& dims, bool keepdim = false);
Tensor mean(const Tensor& a, const std::vector<int>& dims, bool keepdim = false);

// Reduces g (a broadcast result) back to `shape` by summing the broadcast dims. Recorded.
Tensor sum_to(const Tensor& g, const Shape& shape);
// Broadcasts a to `shape` (a copy). Recorded; its backward is sum_to.
Tensor broadcast_to(const Tensor& a, const Shape& shape);

}  // namespace diva::nn::ops
