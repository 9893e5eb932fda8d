// Tracker perturbations (issue 13): each does what it says to the input and nothing to the
// targets; augmented batches are deterministic for any thread count and resume exactly.
#include <catch2/catch.hpp>

#include <cmath>

#include "data/augment.h"
#include "data/synth.h"
#include "data/windows.h"
#include "nn/gemm.h"

using namespace diva::data;
using namespace diva::model;

namespace {

const Clip& clip() {
  static const Clip c = [] {
    diva::nn::Rng rng(6);
    GenClipOptions o;
    o.seconds = 6;
    return generate_clip(sample_subject("s", rng), {Category::Walk, Category::Gestures}, 4, o, "aug");
  }();
  return c;
}

// The clip's table with its tracker slots perturbed by p (one draw).
FrameTable perturbed(const TrackerPerturbation& p, uint64_t seed = 1) {
  FrameTable t(clip());
  diva::nn::Rng rng(seed);
  perturb_trackers(t, 0, t.frames(), p, rng, t, 0);
  return t;
}

}  // namespace

TEST_CASE("augment: no perturbation leaves the input as it was", "[augment]") {
  const FrameTable clean(clip());
  const FrameTable same = perturbed({});
  for (int64_t t = 0; t < clean.frames(); ++t)
    for (int i = 0; i < FrameTable::kStride; ++i) {
      INFO("frame " << t << " slot " << i);
      // float32 storage: velocities come from positions re-read from floats (60 x 2 ulp of metres)
      REQUIRE(same.frame(t)[i] == Approx(clean.frame(t)[i]).margin(3e-5));
    }
  CHECK(!TrackerPerturbation{}.any());
  CHECK(TrackerPerturbation{}.describe() == "none");
}

TEST_CASE("augment: each perturbation changes the input as stated, never the targets", "[augment]") {
  const FrameTable clean(clip());
  const int64_t T = clean.frames();
  auto sample = [](const FrameTable& t, int64_t f) { return t.trackers(f); };
  SECTION("position and rotation noise") {
    TrackerPerturbation p;
    p.pos_noise = 0.002, p.rot_noise_deg = 1.0;
    const FrameTable n = perturbed(p);
    double dp = 0, da = 0;
    for (int64_t t = 0; t < T; ++t)
      for (int k = 0; k < 3; ++k) {
        dp += (sample(n, t).pos[size_t(k)] - sample(clean, t).pos[size_t(k)]).squaredNorm();
        const double a = rotation_angle_between(sample(n, t).rot[size_t(k)], sample(clean, t).rot[size_t(k)]);
        da += a * a;
      }
    CHECK(std::sqrt(dp / double(3 * T * 3)) == Approx(0.002).epsilon(0.08));          // per axis
    CHECK(std::sqrt(da / double(3 * T)) * 180 / 3.14159265 == Approx(1.0).epsilon(0.08));  // RMS angle
  }
  SECTION("IMU bias, heading and gravity tilt: one constant per tracker") {
    TrackerPerturbation b;
    b.imu_bias = 0.2;
    const FrameTable n = perturbed(b);
    const Vec3 off = sample(n, 10).acc[0] - sample(clean, 10).acc[0];
    CHECK(off.norm() > 0.01);
    for (int64_t t = 0; t < T; t += 37) CHECK((sample(n, t).acc[0] - sample(clean, t).acc[0] - off).norm() < 1e-5);
    TrackerPerturbation h;
    h.imu_heading_deg = 20;
    const FrameTable nh = perturbed(h);
    for (int64_t t = 0; t < T; t += 37) {  // a turn about the vertical: vertical part and length kept
      const Vec3 a = sample(nh, t).acc[1], c = sample(clean, t).acc[1];
      CHECK(a.y() == Approx(c.y()).margin(1e-5));
      CHECK(a.norm() == Approx(c.norm()).margin(1e-5));
    }
    TrackerPerturbation g;
    g.gravity_tilt_deg = 2;
    const FrameTable ng = perturbed(g);
    // Gravity leaks in horizontally (the motion's own acceleration turns with the tilt too,
    // but averages out over the clip).
    Vec3 leak = Vec3::Zero();
    for (int64_t t = 0; t < T; ++t) leak += sample(ng, t).acc[0] - sample(clean, t).acc[0];
    leak /= double(T);
    CHECK(leak.norm() > 0.01);
    CHECK(std::abs(leak.y()) < 0.1 * leak.norm());
  }
  SECTION("latency: the accelerations of other frames") {
    TrackerPerturbation p;
    p.latency_frames = 3;
    for (uint64_t seed : {1, 2, 3, 4, 5}) {
      const FrameTable n = perturbed(p, seed);
      int found = -99;
      for (int s = -3; s <= 3 && found == -99; ++s) {
        bool all = true;
        for (int64_t t = 10; t < T - 10 && all; ++t) all = (sample(n, t).acc[0] - sample(clean, t + s).acc[0]).norm() < 1e-5;
        if (all) found = s;
      }
      CHECK(found != -99);
      // The poses are untouched.
      CHECK((sample(n, 40).pos[0] - sample(clean, 40).pos[0]).norm() < 1e-6);
    }
  }
  SECTION("wrist offset: the hands at a fixed point of the hand frame, the head untouched") {
    TrackerPerturbation p;
    p.wrist_offset = 0.08;
    const FrameTable n = perturbed(p);
    const Vec3 o = sample(clean, 0).rot[1].transpose() * (sample(n, 0).pos[1] - sample(clean, 0).pos[1]);
    CHECK(o.norm() > 1e-3);
    CHECK(o.norm() <= 0.08 + 1e-6);
    for (int64_t t = 0; t < T; t += 29) {
      const Vec3 ot = sample(clean, t).rot[1].transpose() * (sample(n, t).pos[1] - sample(clean, t).pos[1]);
      CHECK((ot - o).norm() < 1e-5);
      CHECK((sample(n, t).pos[0] - sample(clean, t).pos[0]).norm() < 1e-6);
    }
  }
  // Whatever the perturbation, the targets (the body's ground truth) are the clean ones.
  TrackerPerturbation all;
  all.pos_noise = 0.002, all.rot_noise_deg = 1, all.imu_noise = 0.3, all.imu_bias = 0.2, all.gravity_tilt_deg = 2;
  all.latency_frames = 2, all.wrist_offset = 0.08, all.imu_heading_deg = 10;
  const FrameTable n = perturbed(all);
  std::vector<float> y0(kWindow * kFullDim), y1(kWindow * kFullDim), x0(kWindow * kFeatureDim), x1(kWindow * kFeatureDim);
  const WindowFrames wf = reference_frames(clean, 50);
  window_targets(clean, 50, wf.proj, y0.data(), nullptr);
  window_targets(n, 50, wf.proj, y1.data(), nullptr);
  CHECK(y0 == y1);
  window_features(clean, 50, wf.proj, x0.data());
  window_features(n, 50, wf.proj, x1.data());
  CHECK(x0 != x1);
}

TEST_CASE("augment: specs parse, describe themselves, and bad ones are named", "[augment]") {
  const TrackerPerturbation p = parse_perturbation("pos_noise=0.002,latency_frames=2,imu_heading_deg=10");
  CHECK(p.pos_noise == 0.002);
  CHECK(p.latency_frames == 2);
  CHECK(p.imu_heading_deg == 10);
  CHECK(p.any());
  CHECK(p.describe() == "pos_noise 0.002 m, latency_frames 2 frames, imu_heading_deg 10 deg");
  CHECK(!parse_perturbation("").any());
  CHECK_THROWS_WITH(parse_perturbation("pos_nose=1"), Catch::Contains("'pos_nose' is not one of"));
  CHECK_THROWS_WITH(parse_perturbation("imu_bias=-1"), Catch::Contains("expected a number in [0, 100]"));
  // Bounded (a config from someone else's checkpoint cannot ask for absurd work).
  CHECK_THROWS_WITH(parse_perturbation("latency_frames=5000"), Catch::Contains("latency_frames = '5000': expected a number in [0, 1000]"));
  CHECK(parse_perturbation("latency_frames=1000").latency_frames == 1000);
  CHECK_THROWS_WITH(parse_perturbation("latency_frames=1.5"), Catch::Contains("whole number"));
  CHECK_THROWS_WITH(parse_perturbation("imu_bias"), Catch::Contains("key=value"));
}

TEST_CASE("augment: augmented batches are the same for any thread count, fresh per batch, and resume exactly", "[augment]") {
  WindowOptions wo;
  wo.stride = 5;
  wo.augment = parse_perturbation("pos_noise=0.002,imu_noise=0.3,imu_bias=0.2,latency_frames=2,wrist_offset=0.08");
  std::vector<Clip> clips{clip()};
  const WindowDataset ds(clips, wo);
  WindowOptions plain = wo;
  plain.augment = {};
  const WindowDataset clean(clips, plain);
  auto batch = [](const WindowDataset& d, int threads, int skip) {
    diva::nn::set_num_threads(threads);
    BatchSampler s(d, 8, 3);
    s.skip(skip);
    Batch b;
    s.next(b);
    return b;
  };
  const Batch a1 = batch(ds, 1, 0), a2 = batch(ds, 2, 0), c = batch(clean, 1, 0);
  CHECK(a1.x_proj.to_vector() == a2.x_proj.to_vector());
  CHECK(a1.x_proj.to_vector() != c.x_proj.to_vector());
  // Targets: the clean body, in the window's frame, which follows the (noisy) head tracker;
  // with the head's position and rotation untouched they are the clean batch's exactly.
  WindowOptions imu = wo;
  imu.augment = parse_perturbation("imu_noise=0.3,imu_bias=0.2,latency_frames=2,wrist_offset=0.08");
  const WindowDataset imu_ds(clips, imu);
  const Batch ai = batch(imu_ds, 1, 0);
  CHECK(ai.y_proj.to_vector() == c.y_proj.to_vector());
  CHECK(ai.x_proj.to_vector() != c.x_proj.to_vector());
  // The second batch of a run equals the first batch after skipping one (a resume).
  BatchSampler s(ds, 8, 3);
  Batch first, second;
  s.next(first);
  s.next(second);
  CHECK(batch(ds, 1, 1).x_proj.to_vector() == second.x_proj.to_vector());
  // Normalisation statistics come from clean windows: fill without a seed is clean.
  Batch nb;
  const int64_t idx[2] = {0, 3};
  ds.fill(idx, 2, nb);
  Batch cb;
  clean.fill(idx, 2, cb);
  CHECK(nb.x_proj.to_vector() == cb.x_proj.to_vector());
  diva::nn::set_num_threads(2);
}
