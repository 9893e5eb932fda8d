#include "data/resample.h"

#include <algorithm>
#include <cmath>

#include "data/derive.h"
#include "nn/error.h"

namespace diva::data {

using model::kNumSegments;
namespace {
constexpr int J = kNumSegments;

model::Rotations rotations_at(const Clip& c, int64_t t) {
  model::Rotations G;
  for (int j = 0; j < J; ++j) G[size_t(j)] = c.rot(t, j);
  return G;
}

double median(std::vector<double>& v) {
  const size_t h = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + long(h), v.end());
  const double hi = v[h];
  if (v.size() % 2) return hi;
  return 0.5 * (hi + *std::max_element(v.begin(), v.begin() + long(h)));
}

}  // namespace

Quat slerp(const Quat& a0, const Quat& b0, double u) {
  const Quat a = a0.normalized();
  Quat b = b0.normalized();
  double d = a.dot(b);
  if (d < 0) b = -b, d = -d;
  if (d > 0.9995) return (a + u * (b - a)).normalized();  // nearly equal: lerp is exact enough
  const double th = std::acos(std::clamp(d, -1.0, 1.0)), s = std::sin(th);
  return (std::sin((1 - u) * th) / s * a + std::sin(u * th) / s * b).normalized();
}

double fk_residual(const Clip& c, int* segment, int64_t* frame) {
  double worst = 0;
  for (int64_t t = 0; t < c.frames; ++t) {
    const model::Positions P = model::positions_from_global(c.pos(t, 0), rotations_at(c, t), c.offsets);
    for (int j = 1; j < J; ++j) {
      const double e = (P[size_t(j)] - c.pos(t, j)).norm();
      if (e > worst) {
        worst = e;
        if (segment) *segment = j;
        if (frame) *frame = t;
      }
    }
  }
  return worst;
}

RigidFit fit_rigid_skeleton(Clip& c) {
  DIVA_CHECK(c.frames >= 1, "fit_rigid_skeleton: clip '", c.name, "' has no frames");
  const auto& par = model::segment_parents();
  const int64_t T = c.frames;
  RigidFit fit;
  std::vector<double> comp[3];
  for (auto& v : comp) v.resize(size_t(T));
  for (int j = 1; j < J; ++j) {
    double lo = 1e9, hi = 0;
    for (int64_t t = 0; t < T; ++t) {
      const Vec3 o = c.rot(t, par[size_t(j)]).transpose() * (c.pos(t, j) - c.pos(t, par[size_t(j)]));
      for (int k = 0; k < 3; ++k) comp[k][size_t(t)] = o[k];
      lo = std::min(lo, o.norm()), hi = std::max(hi, o.norm());
    }
    for (int k = 0; k < 3; ++k) c.offsets(j, k) = median(comp[k]);
    if (hi - lo > fit.max_length_spread) fit.max_length_spread = hi - lo, fit.spread_segment = j;
  }
  c.offsets.row(0).setZero();
  fit.max_residual = fk_residual(c, &fit.residual_segment, &fit.residual_frame);
  for (int64_t t = 0; t < T; ++t) {
    const model::Positions P = model::positions_from_global(c.pos(t, 0), rotations_at(c, t), c.offsets);
    for (int j = 1; j < J; ++j) c.set_pos(t, j, P[size_t(j)]);
  }
  return fit;
}

Clip resample_clip(const Clip& c, double fps) {
  DIVA_CHECK(std::isfinite(fps) && fps > 0 && fps <= 10000, "resample_clip: target rate ", fps,
             " Hz, expected a positive rate");
  DIVA_CHECK(c.frames >= 2, "resample_clip: clip '", c.name, "' has ", c.frames, " frames, need >= 2");
  const double ratio = c.fps / fps;  // source frames per output frame
  const int64_t Ts = c.frames;
  // Output frame k at k / fps, for every k whose time lies within the source's span (the
  // last source frame is at (Ts - 1) / c.fps); a tiny tolerance keeps exact multiples.
  const int64_t T = int64_t(std::floor(double(Ts - 1) / ratio + 1e-9)) + 1;
  Clip o = c;
  o.fps = fps;
  o.resize(T, c.sensors);
  o.category = std::vector<int32_t>(size_t(T));
  if (!c.heel_toe.empty()) o.heel_toe.assign(size_t(T) * 4, 0);
  const int S = int(c.sensors.size());
  for (int64_t k = 0; k < T; ++k) {
    const double u = std::min(double(k) * ratio, double(Ts - 1));
    const int64_t a = std::min<int64_t>(int64_t(std::floor(u)), Ts - 2);
    const double w = u - double(a);
    const int64_t near = std::clamp<int64_t>(std::llround(u), 0, Ts - 1);
    model::Rotations G;
    for (int j = 0; j < J; ++j) {
      const Quat q = slerp(c.quat(a, j), c.quat(a + 1, j), w);
      o.set_quat(k, j, q);
      G[size_t(j)] = model::quat_to_matrix(q);
    }
    const Vec3 root = (1 - w) * c.pos(a, 0) + w * c.pos(a + 1, 0);
    const model::Positions P = model::positions_from_global(root, G, c.offsets);
    for (int j = 0; j < J; ++j) o.set_pos(k, j, P[size_t(j)]);
    for (int f = 0; f < 2; ++f) o.contacts[size_t(k) * 2 + f] = c.contacts[size_t(near) * 2 + f];
    if (!c.heel_toe.empty())
      for (int q = 0; q < 4; ++q) o.heel_toe[size_t(k) * 4 + q] = c.heel_toe[size_t(near) * 4 + q];
    o.category[size_t(k)] = c.category[size_t(near)];
    if (c.acc_derived) continue;
    for (int s = 0; s < S; ++s) {
      Vec3 acc;
      if (ratio > 1) {  // fewer frames: the mean over the source samples of this interval
        const int64_t lo = std::max<int64_t>(0, int64_t(std::ceil(u - ratio / 2 - 1e-9)));
        const int64_t hi = std::min<int64_t>(Ts - 1, int64_t(std::floor(u + ratio / 2 - 1e-9)));
        acc = Vec3::Zero();
        for (int64_t t = lo; t <= hi; ++t) acc += c.acc(t, s);
        acc /= double(std::max<int64_t>(1, hi - lo + 1));
      } else {
        acc = (1 - w) * c.acc(a, s) + w * c.acc(a + 1, s);
      }
      o.set_acc(k, s, acc);
    }
  }
  if (c.acc_derived) derive_free_acc(o);
  return o;
}

}  // namespace diva::data
