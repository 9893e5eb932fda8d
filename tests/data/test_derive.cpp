// Derived accelerations (issue 13): the Savitzky-Golay filter's response, the jitter
// estimate that picks its window, and on generated clips how close a derivation from
// positions comes to the generator's own free acceleration, with and without the
// millimetre jitter of motion-capture positions.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/derive.h"
#include "data/quality.h"
#include "data/synth.h"

using namespace diva::data;
using diva::model::Vec3;

namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Vec3> sine(double fps, double f, int T) {
  std::vector<Vec3> x(size_t(T), Vec3::Zero());
  for (int t = 0; t < T; ++t) x[size_t(t)].x() = std::cos(2 * kPi * f * t / fps);
  return x;
}

// Generated motion of every category, with the generator's acceleration free of its
// sensor noise and strike transients (what positions can tell), and the full signal.
struct Pair {
  Clip clean, full;
};
const Pair& generated() {
  static const Pair p = [] {
    std::vector<Category> all;
    for (int k = 0; k < kNumCategories; ++k) all.push_back(Category(k));
    diva::nn::Rng rng(4);
    const Subject s = sample_subject("s", rng);
    GenClipOptions o;
    o.seconds = 80;
    Pair r;
    r.full = generate_clip(s, all, 9, o, "full");
    o.acc_noise = 0, o.impacts = false;
    r.clean = generate_clip(s, all, 9, o, "clean");
    return r;
  }();
  return p;
}

// RMS of |a| and of |a - b| over tracker k's frames 1 .. T-2.
std::pair<double, double> rms_and_error(const Clip& a, const Clip& b, int k) {
  double r = 0, e = 0;
  int64_t n = 0;
  for (int64_t t = 1; t + 1 < a.frames; ++t, ++n) r += b.acc(t, k).squaredNorm(), e += (a.acc(t, k) - b.acc(t, k)).squaredNorm();
  return {std::sqrt(r / double(n)), std::sqrt(e / double(n))};
}

}  // namespace

TEST_CASE("derive: the Savitzky-Golay second derivative's gain and cutoff", "[derive]") {
  // Exact on a quadratic, at the ends too (the window slides inwards).
  std::vector<Vec3> q(50);
  for (int t = 0; t < 50; ++t) q[size_t(t)] = Vec3(0.5 * 3.0 * (t / 60.0) * (t / 60.0), 0, 0);
  for (int M : {1, 4, 9})
    for (const Vec3& a : sg_second_derivative(q, 60, M)) REQUIRE(a.x() == Approx(3.0).margin(1e-9));
  // M = 1 is the plain central second difference: gain (2 - 2 cos w) / w^2 at w = 2 pi f / fps.
  const double w = 2 * kPi * 5 / 60.0;
  CHECK(sg_gain(1, 60, 5) == Approx((2 - 2 * std::cos(w)) / (w * w)).epsilon(1e-12));
  // The gain function is what the filter does to a sinusoid.
  for (int M : {1, 3, 7}) {
    const auto x = sine(60, 2.5, 600);
    const auto a = sg_second_derivative(x, 60, M);
    const double want = -std::pow(2 * kPi * 2.5, 2) * sg_gain(M, 60, 2.5);
    CHECK(a[300].x() == Approx(want * x[300].x()).epsilon(1e-9));
  }
  // The -3 dB frequencies derive.h states at 60 Hz, and the noise each window leaves.
  CHECK(sg_cutoff_hz(1, 60) == Approx(19.1).margin(0.05));
  CHECK(sg_cutoff_hz(3, 60) == Approx(6.2).margin(0.05));
  CHECK(sg_cutoff_hz(7, 60) == Approx(2.8).margin(0.05));
  CHECK(sg_cutoff_hz(15, 60) == Approx(1.3).margin(0.05));
  CHECK(sg_gain(7, 60, 2.8) == Approx(std::sqrt(0.5)).margin(0.01));
  CHECK(sg_noise_gain(1, 60) == Approx(3600.0 * std::sqrt(6.0)).epsilon(1e-9));  // fps^2 sqrt(1 + 4 + 1)
}

TEST_CASE("derive: the jitter estimate picks the window", "[derive]") {
  const Clip& c = generated().clean;
  std::vector<Vec3> head(size_t(c.frames));
  for (int64_t t = 0; t < c.frames; ++t) head[size_t(t)] = c.pos(t, diva::model::Head);
  CHECK(position_jitter(head) < 2e-5);  // clean motion: the plain second difference
  CHECK(sg_half_width_for(position_jitter(head), c.fps) == 1);
  diva::nn::Rng rng(3);
  for (double sigma : {5e-4, 1.5e-3, 3e-3}) {
    std::vector<Vec3> noisy = head;
    for (Vec3& p : noisy) p += sigma * Vec3(rng.normal(), rng.normal(), rng.normal());
    const double j = position_jitter(noisy);
    INFO("sigma " << sigma << " estimated " << j);
    CHECK(j == Approx(sigma).epsilon(0.08));
    const int M = sg_half_width_for(j, c.fps);
    CHECK(j * sg_noise_gain(M, c.fps) <= kDerivedAccNoise + 1e-12);
    CHECK((M == 1 || j * sg_noise_gain(M - 1, c.fps) > kDerivedAccNoise));
  }
  CHECK(sg_half_width_for(1.0, 60) == 15);  // at most kDerivedAccMaxWindow = 0.5 s
}

TEST_CASE("derive: on generated clips the derivation reproduces the generator's free acceleration", "[derive]") {
  const Pair& g = generated();
  Clip d = g.clean;
  const std::vector<DerivedAcc> info = derive_free_acc(d);
  REQUIRE(d.acc_derived);
  for (const DerivedAcc& x : info) CHECK(x.half_width == 1);
  // Measured (all 22 categories, 80 s): head 8 %, hands 14 % RMS error against the
  // motion's own acceleration; the rest is content near the Nyquist rate that the
  // generator's 8x internal rate has and 60 Hz positions do not.
  for (int k = 0; k < 3; ++k) {
    const auto [rms, err] = rms_and_error(d, g.clean, k);
    const auto [rms_full, err_full] = rms_and_error(d, g.full, k);
    INFO("tracker " << k << ": generator RMS " << rms << ", error " << err << " (" << 100 * err / rms
                    << " %); against the full IMU signal (noise, strike transients) " << err_full << " of " << rms_full);
    CHECK(err < (k == 0 ? 0.10 : 0.17) * rms);
    CHECK(err_full < (k == 0 ? 0.20 : 0.18) * rms_full);
  }
}

TEST_CASE("derive: with 1.5 mm of position jitter the derivation stays within a headset's range", "[derive]") {
  // The real walk: plain second differences gave a head RMS of 23 m/s^2; the same
  // happens to generated positions with 1.5 mm of white jitter.
  const Pair& g = generated();
  Clip noisy = g.clean;
  diva::nn::Rng rng(8);
  for (double& v : noisy.positions) v += 1.5e-3 * rng.normal();
  Clip plain = noisy;
  for (int k = 0; k < 3; ++k) {
    const int seg = diva::model::kTrackerSegments[size_t(k)];
    for (int64_t t = 1; t + 1 < plain.frames; ++t)
      plain.set_acc(t, k, (noisy.pos(t + 1, seg) - 2 * noisy.pos(t, seg) + noisy.pos(t - 1, seg)) * 3600.0);
  }
  const std::vector<DerivedAcc> info = derive_free_acc(noisy);
  const ClipSummary sd = summarize_clip(noisy), sp = summarize_clip(plain), sc = summarize_clip(g.clean);
  INFO(describe(info, noisy.fps) << "\nhead RMS: derived " << sd.acc_rms[0] << ", plain " << sp.acc_rms[0]
                                 << ", generator " << sc.acc_rms[0]);
  for (const DerivedAcc& x : info) CHECK(x.cutoff_hz == Approx(2.8).margin(0.05));
  CHECK(sp.acc_rms[0] > 15.0);
  CHECK(!acc_range_flags(sp).empty());  // flagged by inspect
  CHECK(acc_range_flags(sd).empty());
  CHECK(sd.acc_rms[0] < sc.acc_rms[0]);  // the low-pass removes some real motion, never adds
  CHECK(sd.acc_rms[0] > 0.4 * sc.acc_rms[0]);
}
