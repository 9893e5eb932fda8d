// Sinusoidal positional encoding table.
#include "nn/ops/positional.h"

#include <cmath>

namespace diva::nn::ops {

// out: (T, d). Computed in double and rounded once, so the float32 table is the
// correctly rounded value rather than the tutorial's float32 arithmetic (they differ by
// about 1e-6 at t = 100, inside the float32 parity tolerance).
Tensor sinusoidal_encoding(int64_t T, int64_t d, DType dtype) {
  DIVA_CHECK(T >= 0 && d > 0, "sinusoidal_encoding: invalid size T=", T, " d=", d);
  Tensor pe = Tensor::empty(Shape{T, d}, dtype);
  dispatch(dtype, [&](auto z) {
    using T_ = decltype(z);
    T_* p = pe.data<T_>();
    for (int64_t i = 0; 2 * i < d; ++i) {
      // 10000^(-2i/d), written as the tutorial's exp(2i * -ln(10000) / d).
      const double freq = std::exp(double(2 * i) * (-std::log(10000.0) / double(d)));
      for (int64_t t = 0; t < T; ++t) {
        const double a = double(t) * freq;
        p[t * d + 2 * i] = T_(std::sin(a));
        if (2 * i + 1 < d) p[t * d + 2 * i + 1] = T_(std::cos(a));
      }
    }
  });
  return pe;
}

}  // namespace diva::nn::ops
