#include "data/derive.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Dense>

#include "nn/error.h"

namespace diva::data {

namespace {

// Row of (A^T A)^-1 A^T for the quadratic coefficient c of a + b s + c s^2 over the local
// times s = 0 .. N-1 relative to the window start, shifted so the window is centred.
Eigen::VectorXd sg_weights(int64_t M) {
  const int64_t N = 2 * M + 1;
  Eigen::MatrixXd A(N, 3);
  for (int64_t i = 0; i < N; ++i) A(i, 0) = 1, A(i, 1) = double(i - M), A(i, 2) = double(i - M) * double(i - M);
  return ((A.transpose() * A).inverse() * A.transpose()).row(2).transpose();
}

}  // namespace

std::vector<Vec3> sg_second_derivative(const std::vector<Vec3>& x, double fps, int half_width) {
  const int64_t T = int64_t(x.size());
  DIVA_CHECK(T >= 3, "sg_second_derivative: ", T, " samples, need >= 3");
  DIVA_CHECK(fps > 0 && half_width >= 1, "sg_second_derivative: fps ", fps, ", half-width ", half_width);
  const int64_t M = std::min<int64_t>(half_width, (T - 1) / 2), N = 2 * M + 1;
  const Eigen::VectorXd w = sg_weights(M);
  std::vector<Vec3> out(static_cast<size_t>(T));
  const double f2 = 2 * fps * fps;  // a quadratic's second derivative is 2c at every s
  for (int64_t t = 0; t < T; ++t) {
    const int64_t s0 = std::clamp<int64_t>(t - M, 0, T - N);  // window start, slid inwards at the ends
    Vec3 acc = Vec3::Zero();
    for (int64_t i = 0; i < N; ++i) acc += w[i] * x[size_t(s0 + i)];
    out[size_t(t)] = acc * f2;
  }
  return out;
}

double sg_gain(int M, double fps, double f) {
  const Eigen::VectorXd w = sg_weights(M);
  const double om = 2 * 3.14159265358979323846 * f;
  double h = 0;
  for (int i = -M; i <= M; ++i) h += w[i + M] * std::cos(om * double(i) / fps);
  return h * 2 * fps * fps / -(om * om);
}

double sg_cutoff_hz(int M, double fps) {
  double lo = 1e-3, hi = fps / 2;
  if (sg_gain(M, fps, hi) > std::sqrt(0.5)) return hi;
  for (int i = 0; i < 60; ++i) {
    const double m = 0.5 * (lo + hi);
    (sg_gain(M, fps, m) > std::sqrt(0.5) ? lo : hi) = m;
  }
  return lo;
}

double sg_noise_gain(int M, double fps) { return 2 * fps * fps * sg_weights(M).norm(); }

double position_jitter(const std::vector<Vec3>& x) {
  const int64_t T = int64_t(x.size());
  if (T < 5) return 0;
  std::vector<double> d;
  d.reserve(size_t(T - 4) * 3);
  for (int64_t t = 0; t + 4 < T; ++t) {
    const Vec3 v = x[size_t(t)] - 4 * x[size_t(t + 1)] + 6 * x[size_t(t + 2)] - 4 * x[size_t(t + 3)] + x[size_t(t + 4)];
    for (int k = 0; k < 3; ++k) d.push_back(std::abs(v[k]));
  }
  std::nth_element(d.begin(), d.begin() + long(d.size() / 2), d.end());
  return d[d.size() / 2] / 0.6745 / std::sqrt(70.0);  // MAD -> sigma, then the difference's gain
}

int sg_half_width_for(double jitter, double fps) {
  const int max_m = std::max(1, int(std::lround(kDerivedAccMaxWindow * fps / 2)));
  int M = 1;
  while (M < max_m && jitter * sg_noise_gain(M, fps) > kDerivedAccNoise) ++M;
  return M;
}

std::vector<DerivedAcc> derive_free_acc(Clip& c) {
  DIVA_CHECK(c.frames >= 3, "derive_free_acc: clip '", c.name, "' has ", c.frames, " frames, need >= 3");
  for (const auto& s : required_sensors())
    if (c.sensor_index(s) < 0) c.sensors.push_back(s);
  const int64_t T = c.frames, S = int64_t(c.sensors.size());
  c.free_acc.assign(size_t(T * S * 3), 0.0);
  std::vector<Vec3> p(static_cast<size_t>(T));
  std::vector<DerivedAcc> out;
  for (int s = 0; s < S; ++s) {
    const int seg = model::segment_index(c.sensors[size_t(s)]);
    DIVA_CHECK(seg >= 0, "derive_free_acc: sensor '", c.sensors[size_t(s)], "' is not a segment");
    for (int64_t t = 0; t < T; ++t) p[size_t(t)] = c.pos(t, seg);
    DerivedAcc d;
    d.sensor = c.sensors[size_t(s)];
    d.jitter = position_jitter(p);
    d.half_width = sg_half_width_for(d.jitter, c.fps);
    d.cutoff_hz = sg_cutoff_hz(d.half_width, c.fps);
    const std::vector<Vec3> a = sg_second_derivative(p, c.fps, d.half_width);
    for (int64_t t = 0; t < T; ++t) c.set_acc(t, s, a[size_t(t)]);
    out.push_back(d);
  }
  c.acc_derived = true;
  return out;
}

std::string describe(const std::vector<DerivedAcc>& d, double fps) {
  std::string s;
  char b[160];
  for (const DerivedAcc& x : d) {
    std::snprintf(b, sizeof b, "%s%s: jitter %.2f mm, window %d frames (%.3f s), -3 dB at %.1f Hz", s.empty() ? "" : "; ",
                  x.sensor.c_str(), x.jitter * 1000, 2 * x.half_width + 1, (2 * x.half_width + 1) / fps, x.cutoff_hz);
    s += b;
  }
  return s;
}

void derive_contacts(Clip& c) {
  const int64_t T = c.frames;
  DIVA_CHECK(T >= 2, "derive_contacts: clip '", c.name, "' has ", T, " frames, need >= 2");
  // Heel ~ the Foot segment origin (ankle), toe ~ the Toe segment origin.
  const int pts[4] = {model::LeftFoot, model::LeftToe, model::RightFoot, model::RightToe};
  c.heel_toe.assign(size_t(T) * 4, 0);
  c.contacts.assign(size_t(T) * 2, 0);
  for (int k = 0; k < 4; ++k) {
    std::vector<double> y(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) y[size_t(t)] = c.pos(t, pts[k]).y();
    std::vector<double> sorted = y;
    const size_t q = size_t(0.02 * double(T - 1));
    std::nth_element(sorted.begin(), sorted.begin() + q, sorted.end());
    const double ground = sorted[q];
    for (int64_t t = 0; t < T; ++t) {
      const int64_t a = std::max<int64_t>(0, t - 1), b = std::min<int64_t>(T - 1, t + 1);
      const double speed = (c.pos(b, pts[k]) - c.pos(a, pts[k])).norm() * c.fps / double(b - a);
      c.heel_toe[size_t(t) * 4 + k] = (y[size_t(t)] - ground < 0.04 && speed < 0.3) ? 1 : 0;
    }
  }
  for (int64_t t = 0; t < T; ++t)
    for (int f = 0; f < 2; ++f)
      c.contacts[size_t(t) * 2 + f] = c.heel_toe[size_t(t) * 4 + 2 * f] | c.heel_toe[size_t(t) * 4 + 2 * f + 1];
  c.contacts_derived = true;
}

}  // namespace diva::data
