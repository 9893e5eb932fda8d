// Features, targets and reference frames (issue 3 §5) and windows/batches (§6).
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>

#include "data/features.h"
#include "data/synth.h"
#include "data/windows.h"
#include "nn/error.h"
#include "nn/hdf5.h"
#include "support/helpers.h"

using namespace diva::data;
using namespace diva::model;

namespace {

const Clip& walk_clip() {
  static const Clip c = [] {
    diva::nn::Rng rng(21);
    GenClipOptions opt;
    opt.seconds = 12;
    return generate_clip(sample_subject("s02", rng), {Category::Walk, Category::SideStep, Category::LookAround}, 8,
                         opt, "feat");
  }();
  return c;
}

std::vector<float> features(const Clip& c, int64_t start, bool traj, std::vector<float>* y = nullptr) {
  FrameTable ft(c);
  const WindowFrames w = reference_frames(ft, start);
  std::vector<float> x(kWindow * kFeatureDim);
  window_features(ft, start, traj ? w.traj : w.proj, x.data());
  if (y) {
    y->resize(kWindow * kFullDim);
    window_targets(ft, start, traj ? w.traj : w.proj, y->data(), nullptr);
  }
  return x;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, double(std::abs(a[i] - b[i])));
  return m;
}

// A clip with every segment still except the head, which we script frame by frame.
Clip hand_made(int T, const std::function<void(int, Vec3&, Mat3&)>& head) {
  Clip c;
  c.name = "hand";
  c.fps = 60;
  c.subject_id = "h";
  diva::nn::Rng rng(1);
  c.offsets = sample_subject("h", rng).offsets;
  c.resize(T, {"Head", "LeftHand", "RightHand"});
  c.category_names = {"test"};
  for (int t = 0; t < T; ++t) {
    Rotations G;
    for (auto& R : G) R = Mat3::Identity();
    const Positions P = positions_from_global(Vec3(0, 1, 0), G, c.offsets);
    for (int j = 0; j < kNumSegments; ++j) c.set_pos(t, j, P[j]), c.set_quat(t, j, Quat(1, 0, 0, 0));
    Vec3 hp = P[Head];
    Mat3 hr = Mat3::Identity();
    head(t, hp, hr);
    c.set_pos(t, Head, hp);
    c.set_quat(t, Head, matrix_to_quat(hr));
    for (int s = 0; s < 3; ++s) c.set_acc(t, s, Vec3(0.1 * s, 0.2, -0.3 * t / T));
  }
  return c;
}

}  // namespace

TEST_CASE("features: invariant to rotating about the vertical and moving on the ground", "[features]") {
  const Clip& a = walk_clip();
  for (double yaw : {0.7, -2.5, 3.1}) {
    Clip b = a;
    transform_clip(b, yaw, Vec3(3.2, 0, -1.7));
    for (int64_t start : {int64_t(0), int64_t(100), a.frames - kRawWindow}) {
      for (bool traj : {false, true}) {
        std::vector<float> ya, yb;
        const auto xa = features(a, start, traj, &ya), xb = features(b, start, traj, &yb);
        INFO("yaw " << yaw << " start " << start << " traj " << traj);
        // Float rounding bound: positions ~4 m from the origin after the move carry ~5e-7
        // of rounding, and velocities multiply a difference of two by the frame rate (60).
        CHECK(max_abs_diff(xa, xb) < 6e-5);
        CHECK(max_abs_diff(ya, yb) < 6e-5);
      }
    }
  }
}

TEST_CASE("features: a still head gives a finite R_traj equal to R_proj", "[features]") {
  const Clip c = hand_made(40, [](int, Vec3&, Mat3& R) { R = rot_y(0.4); });
  FrameTable ft(c);
  const WindowFrames w = reference_frames(ft, 3);
  CHECK(std::isfinite(w.traj.yaw));
  CHECK(w.traj.yaw == Approx(w.proj.yaw));
  CHECK(w.proj.yaw == Approx(0.4));
  std::vector<float> x(kWindow * kFeatureDim);
  window_features(ft, 3, w.traj, x.data());
  for (float v : x) CHECK(std::isfinite(v));
  // A tiny drift blends smoothly: R_traj moves continuously away from R_proj.
  double prev = 0;
  for (double d : {0.001, 0.005, 0.01, 0.02, 0.04, 0.08}) {
    const Clip m = hand_made(40, [d](int t, Vec3& p, Mat3& R) { R = rot_y(0.4), p.x() += d * t / 29.0; });
    FrameTable fm(m);
    const double yaw = reference_frames(fm, 3).traj.yaw;
    CHECK(std::isfinite(yaw));
    const double dev = std::abs(yaw - 0.4);
    CHECK(dev >= prev - 1e-12);
    prev = dev;
  }
  CHECK(prev == Approx(std::abs(3.14159265358979 / 2 - 0.4)).margin(1e-6));  // beyond eps: the paper's frame
}

TEST_CASE("features: window matches a direct computation on a hand-made clip", "[features]") {
  // Head walks along +X at 1 m/s (60 Hz), facing +X (yaw 90 degrees), at 1.6 m.
  const Clip c = hand_made(40, [](int t, Vec3& p, Mat3& R) {
    p = Vec3(t / 60.0, 1.6, 2.0);
    R = rot_y(3.14159265358979 / 2);
  });
  FrameTable ft(c);
  const WindowFrames w = reference_frames(ft, 5);
  // Middle input frame = raw 5 + 1 + 14 = 20: origin (20/60, 0, 2), facing +X.
  CHECK((w.proj.origin - Vec3(20 / 60.0, 0, 2)).norm() < 1e-6);
  CHECK(w.proj.yaw == Approx(3.14159265358979 / 2));
  CHECK(w.traj.yaw == Approx(3.14159265358979 / 2));
  std::vector<float> x(kWindow * kFeatureDim);
  window_features(ft, 5, w.proj, x.data());
  for (int t = 0; t < kWindow; ++t) {
    const float* f = &x[size_t(t) * kFeatureDim];
    // Head position: forward (local z) = (t - 14) / 60, height 1.6, no sideways.
    CHECK(f[0] == Approx(0).margin(1e-6));
    CHECK(f[1] == Approx(1.6).margin(1e-6));
    CHECK(f[2] == Approx((t - 14) / 60.0).margin(1e-6));
    // Head rotation in the frame: identity -> 6D (1,0,0, 0,1,0).
    CHECK(f[3] == Approx(1).margin(1e-6));
    CHECK(f[7] == Approx(1).margin(1e-6));
    // Velocity 1 m/s forward; relative rotation identity.
    CHECK(f[11] == Approx(1.0).margin(1e-4));
    CHECK(f[12] == Approx(1).margin(1e-6));
    CHECK(f[16] == Approx(1).margin(1e-6));
    // Projected head: on the ground, same forward offset, yaw 0 in the frame, 1 m/s.
    const float* hp = f + 63;
    CHECK(hp[1] == 0.0f);
    CHECK(hp[2] == Approx((t - 14) / 60.0).margin(1e-6));
    CHECK(hp[3] == Approx(1).margin(1e-6));
    CHECK(hp[11] == Approx(1.0).margin(1e-4));
  }
}

TEST_CASE("features: R_traj -> R_proj change of basis", "[features]") {
  const Clip& c = walk_clip();
  FrameTable ft(c);
  for (int64_t start : {int64_t(30), int64_t(200), int64_t(500)}) {
    const WindowFrames w = reference_frames(ft, start);
    std::vector<float> xp(kWindow * kFeatureDim), xt(kWindow * kFeatureDim), yp(kWindow * kFullDim), yt(kWindow * kFullDim);
    window_features(ft, start, w.proj, xp.data());
    window_features(ft, start, w.traj, xt.data());
    window_targets(ft, start, w.proj, yp.data(), nullptr);
    window_targets(ft, start, w.traj, yt.data(), nullptr);
    const Mat3 D = traj_to_proj(w);
    targets_traj_to_proj(D, yt.data(), kWindow);
    features_traj_to_proj(D, xt.data(), kWindow);
    CHECK(max_abs_diff(yp, yt) < 1e-5);
    // Every feature block (positions, 6D columns, velocities, accelerations, the projected
    // head's yaw) is a vector in the frame, so one rotation maps them all.
    CHECK(max_abs_diff(xp, xt) < 1e-5);
  }
}

TEST_CASE("features: calibration sample shapes and frame", "[features]") {
  const Clip& c = walk_clip();
  REQUIRE(c.has_calibration());
  std::vector<float> x(kNumCalibrationPoses * 27), y(kCalibJoints * 3);
  calibration_sample(c, x.data(), y.data());
  // Each pose's head is at the origin of its own frame horizontally.
  for (int k = 0; k < kNumCalibrationPoses; ++k) {
    CHECK(x[size_t(k) * 27 + 0] == Approx(0).margin(1e-6));
    CHECK(x[size_t(k) * 27 + 2] == Approx(0).margin(1e-6));
  }
  CHECK(y[(RightFoot - 1) * 3 + 1] == Approx(c.offsets(RightFoot, 1)));
  Clip moved = c;
  transform_clip(moved, 1.3, Vec3(2, 0, 5));
  std::vector<float> x2(x.size()), y2(y.size());
  calibration_sample(moved, x2.data(), y2.data());
  CHECK(max_abs_diff(x, x2) < 1e-5);
  const CalibrationBatch cb = calibration_batch({&c, &moved});
  CHECK(cb.x.shape() == diva::nn::Shape({2, 6, 3, 9}));
  CHECK(cb.y.shape() == diva::nn::Shape({2, 22, 3}));
}

TEST_CASE("windows: batches of every tensor, seeded shuffling, normalisation", "[windows]") {
  std::vector<Clip> clips = {walk_clip(), walk_clip()};
  clips[1].subject_id = "other";
  WindowDataset ds(clips, WindowOptions{2, {}, {}});
  CHECK(ds.size() == 2 * ((walk_clip().frames - kRawWindow) / 2 + 1));
  BatchSampler s1(ds, 16, 5), s2(ds, 16, 5), s3(ds, 16, 6);
  Batch a, b, c;
  s1.next(a), s2.next(b), s3.next(c);
  CHECK(a.x_proj.shape() == diva::nn::Shape({16, 29, 81}));
  CHECK(a.x_traj.shape() == diva::nn::Shape({16, 29, 81}));
  CHECK(a.y_proj.shape() == diva::nn::Shape({16, 29, 207}));
  CHECK(a.y_traj.shape() == diva::nn::Shape({16, 29, 207}));
  CHECK(a.y_prev_lower_proj.shape() == diva::nn::Shape({16, 29, 72}));
  CHECK(a.contacts.shape() == diva::nn::Shape({16, 29, 2}));
  CHECK(a.traj_to_proj.shape() == diva::nn::Shape({16, 3, 3}));
  CHECK(a.start == b.start);
  CHECK(a.start != c.start);
  // The previous-frame lower body is the current lower body shifted by one frame.
  Batch d;
  const int64_t idx = 7;
  ds.fill(&idx, 1, d);
  const float* y = d.y_proj.data<float>();
  const float* prev = d.y_prev_lower_proj.data<float>();
  for (int t = 1; t < kWindow; ++t)
    for (int k = 0; k < kLowerDim; ++k) CHECK(prev[t * kLowerDim + k] == y[(t - 1) * kFullDim + kUpperDim + k]);
  // An epoch visits every window once.
  BatchSampler all(ds, 1, 3, true, false);
  std::vector<int> seen(size_t(ds.size()), 0);
  for (int64_t i = 0; i < ds.size(); ++i) {
    all.next(d);
    seen[size_t(std::find_if(&ds.window(0), &ds.window(0) + ds.size(), [&](const WindowRef& w) {
                  return w.clip == d.clip[0] && w.start == d.start[0];
                }) - &ds.window(0))]++;
  }
  CHECK(std::all_of(seen.begin(), seen.end(), [](int v) { return v == 1; }));
  // Normalisation: statistics round trip through HDF5 and standardise the inputs.
  const NormStats st = ds.compute_stats(100000, 1);
  const std::string p = (std::filesystem::path(DIVA_BINARY_DIR) / "test_tmp" / "norm.h5").string();
  std::filesystem::create_directories(std::filesystem::path(p).parent_path());
  {
    diva::h5::File f = diva::h5::File::create(p);
    st.save(f, "data/norm");
  }
  const NormStats back = NormStats::load(diva::h5::File::open(p), "data/norm");
  CHECK(back.mean_proj == st.mean_proj);
  CHECK(back.std_traj == st.std_traj);
  std::vector<int64_t> every(size_t(ds.size()));
  for (int64_t i = 0; i < ds.size(); ++i) every[size_t(i)] = i;
  Batch full;
  ds.fill(every.data(), ds.size(), full, &st);
  const float* x = full.x_proj.data<float>();
  for (int ch : {0, 2, 9, 30, 63 + 9}) {
    double m = 0;
    for (int64_t r = 0; r < ds.size() * kWindow; ++r) m += x[r * kFeatureDim + ch];
    CHECK(std::abs(m / double(ds.size() * kWindow)) < 1e-3);
  }
  // The statistics are those of their sums, and two datasets' sums added are those of
  // both together (every window of each): the sharded run's statistics.
  const NormSums sums = ds.stat_sums(100000, 1);
  CHECK(sums.frames == double(ds.size() * kWindow));
  CHECK(sums.stats().mean_proj == st.mean_proj);
  CHECK(sums.stats().std_traj == st.std_traj);
  CHECK(NormSums::from_row([&] {
          std::vector<double> row(NormSums::kRow);
          sums.to_row(row.data());
          return row;
        }().data()).stats().std_proj == st.std_proj);
  WindowDataset one({clips[0]}, WindowOptions{2, {}, {}}), two({clips[1]}, WindowOptions{2, {}, {}});
  NormSums added;
  added.add(one.stat_sums(100000, 4));
  added.add(two.stat_sums(100000, 5));
  CHECK(added.frames == sums.frames);
  const NormStats both = added.stats();
  for (int c = 0; c < kFeatureDim; ++c) {
    CHECK(both.mean_proj[size_t(c)] == Approx(st.mean_proj[size_t(c)]).margin(1e-6));
    CHECK(both.std_traj[size_t(c)] == Approx(st.std_traj[size_t(c)]).margin(1e-6));
  }
  CHECK(diva::test::error_of([] { NormSums().stats(); }).find("no frame") != std::string::npos);
}

TEST_CASE("windows: mixed frame rates are refused", "[windows]") {
  Clip a = walk_clip(), b = walk_clip();
  b.fps = 120;
  CHECK_THROWS_WITH(WindowDataset({a, b}), Catch::Contains("Hz"));
}

TEST_CASE("features: the acceleration source (IMU, finite differences, none)", "[features]") {
  const Clip& c = walk_clip();
  FrameTable ft(c);
  const int64_t start = 40;
  const WindowFrames w = reference_frames(ft, start);
  std::vector<float> imu(kWindow * kFeatureDim), fd(imu.size()), none(imu.size());
  FeatureOptions o;
  window_features(ft, start, w.traj, imu.data(), o);
  o.accel = AccelSource::FiniteDiff;
  window_features(ft, start, w.traj, fd.data(), o);
  o.accel = AccelSource::None;
  window_features(ft, start, w.traj, none.data(), o);
  const Mat3 Rt = w.traj.rotation().transpose();
  for (int t = 0; t < kWindow; ++t)
    for (int k = 0; k < 3; ++k) {
      const int a = t * kFeatureDim + k * kTrackerDim + 18;
      // Finite differences of the velocity channel itself (which the window carries at
      // offset 9), so the two agree in any reference frame.
      const int64_t raw = start + 1 + t;
      const Vec3 p0 = c.pos(raw - 2, kTrackerSegments[k]), p1 = c.pos(raw - 1, kTrackerSegments[k]),
                 p2 = c.pos(raw, kTrackerSegments[k]);
      const Vec3 expect = Rt * ((p2 - 2 * p1 + p0) * c.fps * c.fps);
      for (int d = 0; d < 3; ++d) {
        CHECK(fd[size_t(a + d)] == Approx(expect[d]).margin(2e-2 * (1 + std::abs(expect[d]))));
        CHECK(none[size_t(a + d)] == 0.0f);
      }
      // Every other channel is the same in all three.
      for (int i = 0; i < kFeatureDim; ++i) {
        const bool acc = i < 3 * kTrackerDim && i % kTrackerDim >= 18;
        if (acc) continue;
        CHECK(fd[size_t(t * kFeatureDim + i)] == imu[size_t(t * kFeatureDim + i)]);
        CHECK(none[size_t(t * kFeatureDim + i)] == imu[size_t(t * kFeatureDim + i)]);
      }
    }
  // The IMU's free acceleration and the second difference of the positions describe the
  // same motion: on a smooth synthetic clip they agree closely on average.
  double num = 0, den = 0;
  for (int t = 0; t < kWindow; ++t)
    for (int k = 0; k < 3; ++k)
      for (int d = 0; d < 3; ++d) {
        const size_t i = size_t(t * kFeatureDim + k * kTrackerDim + 18 + d);
        num += std::abs(fd[i] - imu[i]);
        den += std::abs(imu[i]);
      }
  CHECK(num < 0.5 * den);
  CHECK(std::string(accel_source_name(parse_accel_source("finite_diff"))) == "finite_diff");
  CHECK_THROWS_WITH(parse_accel_source("fd"), Catch::Contains("imu, finite_diff, none"));
}

TEST_CASE("features: without the fallback R_traj is the paper's d / |d| however small the drift", "[features]") {
  FeatureOptions paper;
  paper.traj_fallback = false;
  // Drifting along +X facing yaw 0.4: the paper's R_traj faces +X (yaw pi/2) even for a
  // millimetre; ours blends towards R_proj below traj_min_disp.
  for (double d : {0.001, 0.01, 0.04}) {
    const Clip m = hand_made(40, [d](int t, Vec3& p, Mat3& R) { R = rot_y(0.4), p.x() += d * t / 29.0; });
    FrameTable fm(m);
    INFO("drift " << d << " m");
    CHECK(reference_frames(fm, 3, paper).traj.yaw == Approx(3.14159265358979 / 2).margin(1e-5));
    CHECK(std::abs(reference_frames(fm, 3).traj.yaw - 3.14159265358979 / 2) > 1e-3);
  }
  // A head that does not move at all: d / |d| is undefined; R_proj's forward, never NaN.
  const Clip c = hand_made(40, [](int, Vec3&, Mat3& R) { R = rot_y(0.4); });
  FrameTable ft(c);
  CHECK(reference_frames(ft, 3, paper).traj.yaw == Approx(0.4));
}

TEST_CASE("features: AvatarPoser's input is the trackers' world rotations, angular velocities, positions and "
          "per-frame differences", "[features]") {
  const Clip& c = walk_clip();
  FrameTable ft(c);
  const int64_t start = 100;
  std::vector<float> x(kWindow * kAvatarPoserDim);
  avatarposer_features(ft, start, x.data());
  for (int t = 0; t < kWindow; ++t) {
    const int64_t raw = start + 1 + t;
    const float* f = &x[size_t(t) * kAvatarPoserDim];
    for (int k = 0; k < 3; ++k) {
      const int seg = kTrackerSegments[size_t(k)];
      const Vec6 six = matrix_to_6d(c.rot(raw, seg));
      const Vec6 dr = matrix_to_6d(c.rot(raw - 1, seg).transpose() * c.rot(raw, seg));
      const Vec3 p = c.pos(raw, seg), dp = c.pos(raw, seg) - c.pos(raw - 1, seg);
      for (int d = 0; d < 6; ++d) {
        CHECK(f[k * 6 + d] == Approx(six[d]).margin(1e-6));
        CHECK(f[18 + k * 6 + d] == Approx(dr[d]).margin(1e-5));
      }
      for (int d = 0; d < 3; ++d) {
        CHECK(f[36 + k * 3 + d] == Approx(p[d]).margin(1e-5));
        CHECK(f[45 + k * 3 + d] == Approx(dp[d]).margin(1e-6));  // metres per frame, not per second
      }
    }
  }
  // World coordinates: moving the clip moves the input (the reference-frame features do not).
  Clip moved = c;
  transform_clip(moved, 0.9, Vec3(4, 0, -2));
  FrameTable fm(moved);
  std::vector<float> xm(x.size());
  avatarposer_features(fm, start, xm.data());
  CHECK(max_abs_diff(x, xm) > 1.0);
  CHECK_THROWS_WITH(avatarposer_features(ft, c.frames, x.data()), Catch::Contains("outside the clip"));
}
