// Metrics on hand-computed cases.
#include <catch2/catch.hpp>

#include "train/metrics.h"

using namespace diva;
using namespace diva::model;
using namespace diva::train;

namespace {
Pose rest() {
  Pose p;
  for (int j = 0; j < kNumSegments; ++j) {
    p.rot[size_t(j)] = Mat3::Identity();
    p.pos[size_t(j)] = Vec3(0, 0.1 * j, 0);
  }
  return p;
}
}  // namespace

TEST_CASE("metrics: position and rotation errors per joint set", "[metrics]") {
  MetricAccumulator acc(60.0);
  acc.begin_sequence();
  Pose gt = rest(), pred = rest();
  pred.pos[Pelvis] += Vec3(0.03, 0, 0.04);          // 5 cm
  pred.rot[Pelvis] = rot_y(M_PI / 6);                // 30 deg
  pred.pos[LeftFoot] += Vec3(0, 0.08, 0);            // 8 cm, lower body
  pred.pos[Head] += Vec3(0.02, 0, 0);                // 2 cm, upper body
  pred.rot[RightHand] = rot_x(M_PI / 2);             // 90 deg, upper
  const float cp[2] = {0.7f, 0.2f}, cg[2] = {1.f, 1.f};
  acc.add(pred, gt, cp, cg, 3);
  Metrics m = acc.result();
  CHECK(m.mppe == Approx(5.0));
  CHECK(m.mpre == Approx(30.0));
  CHECK(m.mjpe == Approx((8.0 + 2.0) / 22));
  CHECK(m.mjre == Approx(90.0 / 22));
  CHECK(m.mujpe == Approx(2.0 / 14));
  CHECK(m.mujre == Approx(90.0 / 14));
  CHECK(m.mljpe == Approx(8.0 / 8));
  CHECK(m.mljre == Approx(0.0));
  CHECK(m.contact_acc == Approx(50.0));
  CHECK(acc.by_category().at(3).mppe == Approx(5.0));
  CHECK(acc.by_segment()[LeftFoot].first == Approx(8.0));
}

TEST_CASE("metrics: velocity error and jitter", "[metrics]") {
  MetricAccumulator acc(10.0);
  acc.begin_sequence();
  Pose gt = rest();
  // The prediction moves every joint by t^3 cm along x: third difference 6 cm a frame.
  for (int t = 0; t < 5; ++t) {
    Pose pred = rest();
    for (auto& p : pred.pos) p += Vec3(0.01 * t * t * t, 0, 0);
    acc.add(pred, gt, nullptr, nullptr);
  }
  Metrics m = acc.result();
  // Velocities (cm/s): frames 1..4 differ by 1, 7, 19, 37 cm, times fps 10.
  CHECK(m.mpjve == Approx((1 + 7 + 19 + 37) * 10.0 / 4));
  // Jerk 0.06 m x fps^3 = 60 m/s^3 = 0.6 in 10^2 m/s^3.
  CHECK(m.jitter == Approx(0.6));
  CHECK(m.jitter_gt == Approx(0.0));
  acc.begin_sequence();  // a new sequence does not difference across the boundary
  acc.add(rest(), gt, nullptr, nullptr);
  CHECK(acc.result().mpjve == Approx((1 + 7 + 19 + 37) * 10.0 / 4));
}

TEST_CASE("metrics: interleaved sequences keep separate velocity histories", "[metrics]") {
  // Two static sequences far apart, frames interleaved: no velocity error at all.
  MetricAccumulator acc(60.0);
  Pose a = rest(), b = rest();
  for (auto& p : b.pos) p += Vec3(5, 0, 0);
  for (int t = 0; t < 6; ++t) {
    acc.add(a, a, nullptr, nullptr, -1, 0);
    acc.add(b, b, nullptr, nullptr, -1, 1);
  }
  CHECK(acc.result().mpjve == Approx(0.0));
  CHECK(acc.result().jitter_gt == Approx(0.0));
}
