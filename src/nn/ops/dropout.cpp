// Dropout. Element i of the mask is decided by draw i of the Rng's stream (flat order):
// the same seed gives the same mask for any thread count.
#include "nn/ops/dropout.h"

#include <array>
#include <cmath>
#include <cstring>

#include <type_traits>

#include "nn/kernels/kernels.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/kernel_util.h"
#include "nn/tape.h"

namespace diva::nn::ops {

using detail::kParallelElems;

namespace {

// ---------------------------------------------------------------------------------------
// The mask stream, fast and bit for bit the sequential one.
//
// Rng is xoshiro256**: its state advances by a fixed linear map M over GF(2)^256, so the
// state n draws ahead is p_n(M) s with p_n(x) = x^n mod c(x), c the characteristic
// polynomial of M (degree 256). That lets dropout_keep cut the n draws into lanes, jump
// each lane to its offset, and run the lanes side by side (SIMD across lanes, OpenMP
// across groups of lanes): every element still gets draw number i of the stream, so the
// mask is the same for any thread count and the same as n calls of Rng::uniform().

using State = std::array<uint64_t, 4>;
inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

// One xoshiro256** step, as Rng::next_u64.
inline uint64_t step(uint64_t& s0, uint64_t& s1, uint64_t& s2, uint64_t& s3) {
  const uint64_t u = rotl(s1 * 5, 7) * 9;
  const uint64_t t = s1 << 17;
  s2 ^= s0;
  s3 ^= s1;
  s1 ^= s2;
  s0 ^= s3;
  s2 ^= t;
  s3 = rotl(s3, 45);
  return u;
}

// Polynomials over GF(2) of degree < 256, bit i = coefficient of x^i.
using Poly = std::array<uint64_t, 4>;
inline bool bit(const Poly& a, int i) { return (a[i >> 6] >> (i & 63)) & 1; }

// The characteristic polynomial c(x) = x^256 + low(x), found once by Berlekamp-Massey on
// 512 bits of the output of one state bit (the generator has full period 2^256 - 1, so the
// minimal polynomial of that sequence is c itself). Returns low(x).
Poly char_poly_low() {
  uint64_t s0 = 0x9E3779B97F4A7C15ull, s1 = 0xBF58476D1CE4E5B9ull, s2 = 0x94D049BB133111EBull, s3 = 1;
  constexpr int N = 512;
  std::array<uint8_t, N> a{};
  for (int i = 0; i < N; ++i) {
    a[i] = s0 & 1;
    step(s0, s1, s2, s3);
  }
  // Berlekamp-Massey: C(x) = 1 + c_1 x + ... + c_L x^L generates a.
  std::array<uint8_t, N + 1> C{}, Bp{}, Tmp{};
  C[0] = Bp[0] = 1;
  int L = 0, m = 1;
  for (int n = 0; n < N; ++n) {
    uint8_t d = a[n];
    for (int i = 1; i <= L; ++i) d ^= C[i] & a[n - i];
    if (!d) {
      ++m;
      continue;
    }
    Tmp = C;
    for (int i = 0; i + m <= N; ++i) C[i + m] ^= Bp[i];
    if (2 * L <= n) {
      L = n + 1 - L;
      Bp = Tmp;
      m = 1;
    } else {
      ++m;
    }
  }
  DIVA_CHECK(L == 256, "dropout: xoshiro256 characteristic polynomial has degree ", L, ", expected 256");
  // The recurrence a_n = sum c_i a_{n-i} has characteristic polynomial x^L + c_1 x^{L-1} + ... + c_L.
  Poly low{};
  for (int i = 1; i <= L; ++i)
    if (C[i]) low[(L - i) >> 6] |= uint64_t(1) << ((L - i) & 63);
  return low;
}

// a * x mod c.
inline void mul_x(Poly& a, const Poly& low) {
  const bool carry = a[3] >> 63;
  a[3] = (a[3] << 1) | (a[2] >> 63);
  a[2] = (a[2] << 1) | (a[1] >> 63);
  a[1] = (a[1] << 1) | (a[0] >> 63);
  a[0] <<= 1;
  if (carry)
    for (int w = 0; w < 4; ++w) a[w] ^= low[w];
}

// a * b mod c, by Horner over the bits of a.
Poly mul_mod(const Poly& a, const Poly& b, const Poly& low) {
  Poly r{};
  for (int i = 255; i >= 0; --i) {
    mul_x(r, low);
    if (bit(a, i))
      for (int w = 0; w < 4; ++w) r[w] ^= b[w];
  }
  return r;
}

// x^n mod c.
Poly x_pow_mod(uint64_t n, const Poly& low) {
  Poly r{1, 0, 0, 0};
  for (int i = 63; i >= 0; --i) {
    r = mul_mod(r, r, low);
    if ((n >> i) & 1) mul_x(r, low);
  }
  return r;
}

// The state `jump` (= x^n mod c) draws after s: sum over the set bits i of M^i s.
State apply_jump(const State& s, const Poly& jump) {
  uint64_t s0 = s[0], s1 = s[1], s2 = s[2], s3 = s[3];
  State acc{};
  for (int i = 0; i < 256; ++i) {
    if (bit(jump, i)) acc[0] ^= s0, acc[1] ^= s1, acc[2] ^= s2, acc[3] ^= s3;
    step(s0, s1, s2, s3);
  }
  return acc;
}

// Draws `len` keep-scales from state s into keep[0, len), sequentially; returns the state after.
template <class T>
State keep_run(State s, int64_t len, uint64_t threshold, T scale, T* keep) {
  uint64_t s0 = s[0], s1 = s[1], s2 = s[2], s3 = s[3];
  for (int64_t i = 0; i < len; ++i) keep[i] = (step(s0, s1, s2, s3) >> 11) >= threshold ? scale : T(0);
  return {s0, s1, s2, s3};
}

// The lanes are drawn side by side by the active table's kernel (nn/kernels:
// keep_lanes), 16 lanes a call: integer work, the same bits on every ISA.
constexpr int kLanes = 16;

template <class T>
void keep_lanes(const State* st, int64_t len, uint64_t threshold, T scale, T* keep) {
  uint64_t s[4 * kLanes];
  for (int l = 0; l < kLanes; ++l)
    for (int w = 0; w < 4; ++w) s[4 * l + w] = st[l][size_t(w)];
  if constexpr (std::is_same_v<T, float>)
    kernels::active().keep_lanes_f32(s, len, threshold, scale, keep);
  else
    kernels::active().keep_lanes_f64(s, len, threshold, scale, keep);
}

}  // namespace

// Rng::uniform() is (u >> 11) * 2^-53, exact in double, so "uniform() >= p" is the integer
// test (u >> 11) >= ceil(p * 2^53): the same decision, bit for bit.
template <class T>
void dropout_keep(Rng& rng, double p, int64_t n, T* keep) {
  DIVA_CHECK(p >= 0.0 && p <= 1.0, "dropout_keep: p = ", p, " outside [0, 1]");
  const T scale = p < 1.0 ? T(1.0 / (1.0 - p)) : T(0);
  const uint64_t threshold = uint64_t(std::ceil(p * 0x1.0p53));
  constexpr int kGroups = 4;  // groups of kLanes lanes; one OpenMP task each
  constexpr int64_t L = int64_t(kLanes) * kGroups;
  if (n < (int64_t(1) << 16)) {  // jumping costs ~0.1 ms: only worth it for big masks
    rng.set_state(keep_run<T>(rng.state(), n, threshold, scale, keep));
    return;
  }
  static const Poly low = char_poly_low();
  const int64_t len = n / L;  // lanes 0..L-1 draw [l len, (l+1) len); the tail follows
  const Poly jump = x_pow_mod(uint64_t(len), low);
  std::array<State, L + 1> st;
  st[0] = rng.state();
  for (int64_t l = 0; l < L; ++l) st[l + 1] = apply_jump(st[l], jump);
#pragma omp parallel for schedule(static)
  for (int g = 0; g < kGroups; ++g) keep_lanes<T>(&st[size_t(g) * kLanes], len, threshold, scale, keep + g * kLanes * len);
  // st[L] is the state after L * len draws: the tail and the final state come from it.
  rng.set_state(keep_run<T>(st[L], n - L * len, threshold, scale, keep + L * len));
}
template void dropout_keep<float>(Rng&, double, int64_t, float*);
template void dropout_keep<double>(Rng&, double, int64_t, double*);

// x: any shape (n elements); out: same. The saved keep-scale tensor holds 0 or 1 / (1 - p),
// so backward is one multiply: gx = g * keep.
Tensor dropout(const Tensor& x, double p, bool training, Rng& rng) {
  DIVA_CHECK(p >= 0.0 && p <= 1.0, "dropout: p = ", p, " outside [0, 1] for input ", x.shape());
  if (!training || p == 0.0) return x;
  const int64_t n = x.numel();
  Tensor out = Tensor::empty(x.shape(), x.dtype());
  Tensor keep = Tensor::empty(x.shape(), x.dtype());
  dispatch(x.dtype(), [&](auto z) {
    using T = decltype(z);
    T* pk = keep.data<T>();
    dropout_keep<T>(rng, p, n, pk);
    const T* px = x.data<T>();
    T* py = out.data<T>();
#pragma omp parallel for schedule(static) if (n > kParallelElems)
    for (int64_t i = 0; i < n; ++i) py[i] = px[i] * pk[i];
  });
  Tape& tape = Tape::current();
  if (tape.wants({&x})) {
    tape.record("dropout", {&x}, out, [keep](BackwardCtx& c) { c.add(0, mul(c.grad_out(), keep)); });
  }
  return out;
}

Tensor dropout_mask(const Tensor& x, const Tensor& mask, double p) {
  DIVA_CHECK(p >= 0.0 && p < 1.0, "dropout_mask: p = ", p, " outside [0, 1) for input ", x.shape());
  DIVA_CHECK(mask.defined(), "dropout_mask: undefined mask for input ", x.shape());
  check_same_dtype("dropout_mask", x, mask);
  DIVA_CHECK(broadcast_shapes(mask.shape(), x.shape(), "dropout_mask") == x.shape(),
             "dropout_mask: mask ", mask.shape(), " does not broadcast to the input ", x.shape());
  // A mask of other values would silently rescale; catch it here rather than in a loss.
  bool binary = true;
  dispatch(mask.dtype(), [&](auto z) {
    using T = decltype(z);
    const T* pm = mask.data<T>();
    for (int64_t i = 0; i < mask.numel(); ++i) binary = binary && (pm[i] == T(0) || pm[i] == T(1));
  });
  DIVA_CHECK(binary, "dropout_mask: mask ", mask.shape(), " has entries other than 0 and 1");
  // Composed from recorded ops: the mask is a constant, so only x gets a gradient.
  return mul_scalar(mul(x, mask), 1.0 / (1.0 - p));
}

}  // namespace diva::nn::ops
