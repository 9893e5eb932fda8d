// Resampling and the rigid-skeleton fit (issue 13): the operations every importer and the
// --resample options of divaeval and divatrack share.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/resample.h"
#include "data/synth.h"

using namespace diva::data;
using namespace diva::model;

namespace {

const Clip& clip60() {
  static const Clip c = [] {
    diva::nn::Rng rng(5);
    GenClipOptions o;
    o.seconds = 5;
    return generate_clip(sample_subject("s", rng), {Category::Walk, Category::Gestures}, 3, o, "r");
  }();
  return c;
}

}  // namespace

TEST_CASE("resample: slerp is the geodesic at constant speed", "[resample]") {
  const Quat a(1, 0, 0, 0), b = matrix_to_quat(rot_y(1.2));
  for (double u : {0.0, 0.25, 0.5, 1.0})
    CHECK(rotation_angle_between(quat_to_matrix(slerp(a, b, u)), rot_y(1.2 * u)) < 1e-12);
  CHECK(rotation_angle_between(quat_to_matrix(slerp(a, -b, 0.5)), rot_y(0.6)) < 1e-12);  // the shorter way
}

TEST_CASE("resample: the same rate is the identity, other rates keep the time span and the skeleton", "[resample]") {
  const Clip& c = clip60();
  const Clip same = resample_clip(c, 60);
  CHECK(same.frames == c.frames);
  for (size_t i = 0; i < c.positions.size(); ++i) REQUIRE(same.positions[i] == Approx(c.positions[i]).margin(1e-9));
  CHECK(same.free_acc == c.free_acc);
  for (double fps : {30.0, 24.0, 100.0, 240.0}) {
    const Clip r = resample_clip(c, fps);
    INFO(fps << " Hz");
    CHECK(r.fps == fps);
    CHECK(double(r.frames - 1) / fps <= double(c.frames - 1) / 60.0 + 1e-9);
    CHECK(double(r.frames) / fps > double(c.frames - 1) / 60.0);
    CHECK(fk_residual(r) < 1e-9);  // rigid: positions by forward kinematics
    CHECK((r.offsets - c.offsets).cwiseAbs().maxCoeff() == 0.0);
    validate_clip(r, "resampled");
    // At a time both clips share, the values are the source's.
    const int64_t k = int64_t(std::llround(fps / 10));  // 0.1 s... when fps / 10 is a whole number
    if (std::abs(fps / 10 - double(k)) < 1e-9) {
      CHECK((r.pos(k, RightHand) - c.pos(6, RightHand)).norm() < 1e-9);
      CHECK(r.contacts[size_t(k) * 2] == c.contacts[12]);
    }
  }
  // Between two frames: pelvis linear, orientations slerped.
  const Clip up = resample_clip(c, 120);
  CHECK((up.pos(21, Pelvis) - 0.5 * (c.pos(10, Pelvis) + c.pos(11, Pelvis))).norm() < 1e-12);
  CHECK(rotation_angle_between(up.rot(21, LeftForeArm),
                               quat_to_matrix(slerp(c.quat(10, LeftForeArm), c.quat(11, LeftForeArm), 0.5))) < 1e-9);
  // Measured accelerations: interpolated up, averaged over each output interval down.
  const int h = c.sensor_index("Head");
  CHECK((up.acc(21, h) - 0.5 * (c.acc(10, h) + c.acc(11, h))).norm() < 1e-12);
  const Clip down = resample_clip(c, 20);  // 3 source frames per output frame: t-1, t, t+1
  CHECK((down.acc(5, h) - (c.acc(14, h) + c.acc(15, h) + c.acc(16, h)) / 3.0).norm() < 1e-12);
  CHECK_THROWS_WITH(resample_clip(c, 0), Catch::Contains("positive"));
}

TEST_CASE("resample: derived accelerations are derived again at the new rate", "[resample]") {
  Clip c = clip60();
  c.acc_derived = true;
  const Clip r = resample_clip(c, 30);
  CHECK(r.acc_derived);
  const int h = r.sensor_index("Head");
  const Vec3 d2 = (r.pos(21, Head) - 2 * r.pos(20, Head) + r.pos(19, Head)) * 900.0;
  CHECK((r.acc(20, h) - d2).norm() < 1e-6);
}

TEST_CASE("rigid fit: median offsets, re-solved positions, the largest deviation reported", "[resample]") {
  Clip c = clip60();
  CHECK(fk_residual(c) < 1e-9);
  // Lengthen the left shin by 4.9 cm on a fifth of the frames (the real exports).
  const Vec3 down(0, -0.049, 0);
  for (int64_t t = 0; t < c.frames; t += 5) {
    const Mat3 R = c.rot(t, LeftLowerLeg);
    for (int j : {LeftFoot, LeftToe}) c.set_pos(t, j, c.pos(t, j) + R * down);
  }
  int seg = -1;
  CHECK(fk_residual(c, &seg) > 0.04);
  CHECK((seg == LeftFoot || seg == LeftToe));  // both moved by the same 4.9 cm
  const RigidFit fit = fit_rigid_skeleton(c);
  CHECK(fit.max_length_spread == Approx(0.049).margin(1e-6));
  CHECK(fit.spread_segment == LeftFoot);
  CHECK(fit.max_residual == Approx(0.049).margin(1e-6));
  CHECK((fit.residual_segment == LeftFoot || fit.residual_segment == LeftToe));
  CHECK((c.offsets - clip60().offsets).cwiseAbs().maxCoeff() < 1e-9);
  CHECK(fk_residual(c) < 1e-9);
  for (size_t i = 0; i < c.positions.size(); ++i) REQUIRE(c.positions[i] == Approx(clip60().positions[i]).margin(1e-9));
}
