#pragma once
// Rotation ops on 3x3 matrices stored row-major in the last two dims: R[..., i, j] with
// i the row and j the column. Forward kinematics is built from these.
//
// Project convention for the 6D representation: the first two COLUMNS of R, stored
// [c0.x, c0.y, c0.z, c1.x, c1.y, c1.z] (PyTorch3D uses the first two rows instead).
#include "nn/tensor.h"

namespace diva::nn::ops {

// x: (..., 6); out: (..., 3, 3). Gram-Schmidt: a1 = x[0:3], a2 = x[3:6],
// b1 = normalize(a1), b2 = normalize(a2 - (b1 . a2) b1), b3 = b1 x b2, R = [b1 b2 b3] as
// columns. normalize(v) = v / max(|v|, 1e-12) like torch's F.normalize, so a degenerate
// input (a1 = 0, or a2 parallel to a1) gives a finite, non-orthonormal result, not NaN.
Tensor rot6d_to_matrix(const Tensor& x);

// R: (..., 3, 3); out: (..., 6), the first two columns (the inverse of rot6d_to_matrix on
// rotation matrices).
Tensor matrix_to_rot6d(const Tensor& R);

// a: (A..., 3, 3), b: (B..., 3, 3) with A and B broadcastable; out: (broadcast, 3, 3),
// out = a @ b per matrix. A (3, 3) operand applies to the whole batch.
Tensor rotmat_mul(const Tensor& a, const Tensor& b);

// a: (..., 3, 3); out: (..., 3, 3) = a^T per matrix (the inverse of a rotation).
Tensor rotmat_transpose(const Tensor& a);

// R: (A..., 3, 3), v: (B..., 3) with A and B broadcastable; out: (broadcast, 3) = R v.
Tensor rotmat_apply(const Tensor& R, const Tensor& v);

}  // namespace diva::nn::ops
