#pragma once
// Umbrella header of the autograd layer.
#include "nn/error.h"
#include "nn/gemm.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/matmul.h"
#include "nn/ops/norm.h"
#include "nn/ops/reduce.h"
#include "nn/ops/shape.h"
#include "nn/ops/softmax.h"
#include "nn/rng.h"
#include "nn/tape.h"
#include "nn/tensor.h"
