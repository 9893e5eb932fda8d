// The ARM64 NEON kernels (AdvSIMD is part of every ARMv8-A core, so this file needs no
// extra flags): generic.inl's kernels at the register blocks that fit 32 registers of 4
// floats. The packed product's 6 x 16 block is 24 accumulators, 4 panel loads and one
// broadcast (ld1r) per k (29 registers); the small product's 2 x 2 block of 16-lane sums
// is 16 accumulators.
#include "nn/kernels/kernels.h"

#if defined(__aarch64__)
#include <arm_neon.h>

namespace diva::nn::kernels {
namespace {

constexpr int64_t kPanel = 16;
constexpr int kBlockRows = 6;
constexpr int kDotRows = 2, kDotCols = 2;

#include "nn/kernels/simd_neon.inl"
using S = F32;
#include "nn/kernels/generic.inl"

void keep_lanes_f32(uint64_t* st, int64_t len, uint64_t threshold, float scale, float* keep) {
  keep_lanes<float>(st, len, threshold, scale, keep, len);
}
void keep_lanes_f64(uint64_t* st, int64_t len, uint64_t threshold, double scale, double* keep) {
  keep_lanes<double>(st, len, threshold, scale, keep, len);
}

constexpr Kernels kTable = {
    Isa::Neon, "neon", F32::kDescribe, kPanel, kBlockRows, /*products=*/true, /*blocked=*/false, packed_rows, pack_panels_generic, dot_nt,
    tanh_array, Attention<F32>::scratch, Attention<F32>::forward, Attention<F32>::backward, keep_lanes_f32,
    keep_lanes_f64, fma_peak, fma_peak_flops,
};

}  // namespace

const Kernels* neon_kernels() { return &kTable; }

}  // namespace diva::nn::kernels

#else
namespace diva::nn::kernels {
const Kernels* neon_kernels() { return nullptr; }
}  // namespace diva::nn::kernels
#endif
