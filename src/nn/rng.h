#pragma once
// Deterministic random numbers: xoshiro256** seeded through splitmix64. The state is four
// 64-bit words, saved in checkpoints so a resumed run draws the same numbers. Every
// stochastic op takes an Rng& (or the noise itself), never a hidden global.
#include <array>
#include <cstdint>

#include "nn/tensor.h"

namespace diva::nn {

class Rng {
 public:
  explicit Rng(uint64_t seed = 0) { reseed(seed); }
  void reseed(uint64_t seed);
  uint64_t next_u64();
  double uniform();  // [0, 1), 53 random bits
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  double normal();   // N(0, 1), Box-Muller (no cached second value: state is just s_)
  bool bernoulli(double p) { return uniform() < p; }
  int64_t randint(int64_t n);  // [0, n)
  // An independent stream derived from this one (advances this one by one draw).
  Rng split();

  std::array<uint64_t, 4> state() const { return s_; }
  void set_state(const std::array<uint64_t, 4>& s);

 private:
  std::array<uint64_t, 4> s_{};
};

Tensor randn(const Shape& shape, Rng& rng, DType dtype = DType::F32, double stddev = 1.0);
Tensor rand_uniform(const Shape& shape, Rng& rng, double lo, double hi, DType dtype = DType::F32);

}  // namespace diva::nn
