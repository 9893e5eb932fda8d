// diva::Tracker: the online protocol's results, the same features as training, start-up,
// held samples, time jumps, resampling, fuzzed input, embedded weights, calibration.
#include <catch2/catch.hpp>

#include <hdf5.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <tuple>

#include "data/features.h"
#include "data/synth.h"
#include "model/model_file.h"
#include "model/reconstruct.h"
#include "nn/checkpoint.h"
#include "nn/hdf5.h"
#include "runtime/motion_io.h"
#include "runtime/runtime_fixtures.h"
#include "train/config.h"
#include "train/evaluate.h"
#include "train/report.h"

using namespace diva;
using diva::test::runtime_clip;
using diva::test::untrained_checkpoint;

namespace {

struct RefFrame {
  model::Pose world;
  float contact[2];
};

// An untrained checkpoint with another B-Model form (model.blend). The residual form has
// the paper's weights (the loaders build the model from the config text, so that is all
// that changes); the weights form has its own, from a fresh model of the same config.
std::string blend_checkpoint(model::BlendForm form) {
  model::LoadedFModel lm = model::load_fmodel(untrained_checkpoint());
  train::TrainConfig cfg = train::TrainConfig::from_checkpoint(untrained_checkpoint());
  cfg.model.net.blend = form;
  const std::filesystem::path dir = std::filesystem::path(DIVA_BINARY_DIR) / "test_tmp";
  std::filesystem::create_directories(dir);
  const std::string p = (dir / (std::string("untrained_") + model::blend_form_name(form) + ".h5")).string();
  nn::CheckpointInfo info;
  info.config = cfg.to_toml();
  info.step = lm.step;
  if (form == model::BlendForm::Weights) {
    nn::Rng rng(5);
    model::FModel m(cfg.model.net, rng);
    std::map<std::string, nn::Tensor> dst;
    for (const auto& [n, t] : m.state()) dst[n] = t;
    for (const auto& [n, t] : lm.model->state())  // the P-Models and the normalisation
      if (n.rfind("blend.", 0) != 0) dst.at(n).copy_from(t);
    nn::save_checkpoint(p, m, nullptr, info, [&](h5::File& f) { model::write_training_meta(f, lm.fps); });
  } else {
    nn::save_checkpoint(p, *lm.model, nullptr, info, [&](h5::File& f) { model::write_training_meta(f, lm.fps); });
  }
  return p;
}
std::string residual_checkpoint() {
  static const std::string path = blend_checkpoint(model::BlendForm::Residual);
  return path;
}
std::string weights_checkpoint() {
  static const std::string path = blend_checkpoint(model::BlendForm::Weights);
  return path;
}

// evaluate_online's world-space pose of every predicted frame of one clip.
std::vector<RefFrame> reference(const data::Clip& clip, bool sample_z, uint64_t seed,
                                const std::string& checkpoint = untrained_checkpoint()) {
  model::LoadedFModel lm = model::load_fmodel(checkpoint);
  std::vector<RefFrame> out(size_t(clip.frames));
  train::OnlineOptions oo;
  oo.sample_z = sample_z;
  oo.seed = seed;
  oo.on_frame = [&](int, int64_t frame, const model::Pose& world, const float* c) {
    out[size_t(frame)].world = world;
    out[size_t(frame)].contact[0] = c[0];
    out[size_t(frame)].contact[1] = c[1];
  };
  train::evaluate_online(*lm.model, {&clip}, oo);
  return out;
}

// Largest differences of a tracker run to the reference over frames 29 .. end: positions,
// the quaternions of the reference's rotations (the tracker returns those), contacts.
struct Diff {
  double pos = 0, rot = 0, contact = 0;
};
Diff compare(const std::vector<TrackerPose>& got, const std::vector<RefFrame>& ref) {
  Diff d;
  for (size_t t = data::kWindow; t < got.size(); ++t) {
    for (int j = 0; j < model::kNumSegments; ++j) {
      const JointTransform& g = got[t].joint[j];
      const model::Vec3& p = ref[t].world.pos[size_t(j)];
      for (int k = 0; k < 3; ++k) d.pos = std::max(d.pos, std::abs(g.position[k] - p[k]));
      const model::Quat q = model::matrix_to_quat(ref[t].world.rot[size_t(j)]);
      for (int k = 0; k < 4; ++k) d.rot = std::max(d.rot, std::abs(g.rotation[k] - q[k]));
    }
    for (int k = 0; k < 2; ++k) d.contact = std::max(d.contact, std::abs(got[t].contact[k] - double(ref[t].contact[k])));
  }
  return d;
}

std::vector<TrackerPose> run(Tracker& tr, const std::vector<TrackerFrame>& frames) {
  std::vector<TrackerPose> out;
  for (const TrackerFrame& f : frames) out.push_back(tr.push(f));
  return out;
}

Tracker make(const TrackerOptions& o = {}, const std::string& checkpoint = untrained_checkpoint()) {
  Tracker t = Tracker::from_file(checkpoint, o);
  double off[kTrackerJoints][3];
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) off[j][k] = runtime_clip().offsets(j, k);
  t.set_skeleton(off);  // evaluate_online reconstructs with the clip's own skeleton
  return t;
}

bool same_pose(const TrackerPose& a, const TrackerPose& b) {
  return std::memcmp(a.joint, b.joint, sizeof a.joint) == 0 && a.contact[0] == b.contact[0] &&
         a.contact[1] == b.contact[1];
}

}  // namespace

TEST_CASE("runtime: tracker-only frame tables give the training features bit for bit", "[runtime]") {
  const data::Clip& clip = runtime_clip();
  const data::FrameTable full(clip);
  data::FrameTable win(data::kRawWindow, clip.fps);
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(clip);
  data::TrackerSample prev, cur;
  std::vector<float> a(data::kWindow * data::kFeatureDim), b(a.size());
  int compared = 0;
  for (int64_t t = 0; t < clip.frames; ++t) {
    for (int k = 0; k < 3; ++k) {
      const DeviceSample& d = frames[size_t(t)].device[k];
      cur.pos[size_t(k)] = model::Vec3(d.position[0], d.position[1], d.position[2]);
      cur.rot[size_t(k)] = model::quat_to_matrix(model::Quat(d.rotation[0], d.rotation[1], d.rotation[2], d.rotation[3]));
      cur.acc[size_t(k)] = model::Vec3(d.acceleration[0], d.acceleration[1], d.acceleration[2]);
    }
    const int64_t row = std::min<int64_t>(t, data::kRawWindow - 1);
    if (t >= data::kRawWindow) win.shift(1);
    win.set_trackers(row, cur, t > 0 ? &prev : nullptr);
    prev = cur;
    if (t + 1 < data::kRawWindow) continue;
    const int64_t s = t + 1 - data::kRawWindow;
    const data::WindowFrames fa = data::reference_frames(full, s), fb = data::reference_frames(win, 0);
    REQUIRE(fa.proj.yaw == fb.proj.yaw);
    REQUIRE(fa.traj.yaw == fb.traj.yaw);
    REQUIRE(fa.proj.origin == fb.proj.origin);
    for (const auto& [ra, rb] : {std::pair(fa.proj, fb.proj), std::pair(fa.traj, fb.traj)}) {
      data::window_features(full, s, ra, a.data());
      data::window_features(win, 0, rb, b.data());
      REQUIRE(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
    }
    ++compared;
  }
  CHECK(compared == clip.frames - data::kRawWindow + 1);
}

TEST_CASE("runtime: push equals evaluate_online on the same clip, bit for bit (z = 0 and seeded z, 1 and 2 threads)", "[runtime]") {
  const data::Clip& clip = runtime_clip();
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(clip);
  // The variants are really built.
  REQUIRE(model::load_fmodel(residual_checkpoint()).model->blend->form == model::BlendForm::Residual);
  REQUIRE(model::load_fmodel(weights_checkpoint()).model->blend->form == model::BlendForm::Weights);
  for (const std::string& ckpt : {untrained_checkpoint(), residual_checkpoint(), weights_checkpoint()})
  for (const bool sample_z : {false, true}) {
    if (sample_z && ckpt == weights_checkpoint()) continue;  // z reaches the B-Model as in the other forms
    const std::vector<RefFrame> ref = reference(clip, sample_z, 7, ckpt);
    for (const int threads : {1, 2}) {
      TrackerOptions o;
      o.sample_z = sample_z;
      o.seed = 7;
      o.threads = threads;
      Tracker tr = make(o, ckpt);
      const std::vector<TrackerPose> got = run(tr, frames);
      const Diff d = compare(got, ref);
      INFO(ckpt << ", sample_z " << sample_z << " threads " << threads << ": max |dp| " << d.pos << " m, |dR| " << d.rot
                << ", |dc| " << d.contact);
      // One model step (FModel::forward_last_frame) on one window's inputs
      // (data::WindowInputs), then one reconstruction: the same numbers, bit for bit.
      CHECK(d.pos == 0);
      CHECK(d.rot == 0);
      CHECK(d.contact == 0);
      for (size_t t = 0; t < got.size(); ++t) {
        REQUIRE(got[t].ticks == 1);
        REQUIRE(bool(got[t].status & kWarmingUp) == (t < size_t(data::kWindow)));
        REQUIRE((got[t].status & ~uint32_t(kWarmingUp)) == 0);
      }
    }
  }
}

TEST_CASE("runtime: start-up poses are sane: finite, head at the tracker, bones of the skeleton", "[runtime]") {
  const data::Clip& clip = runtime_clip();
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(clip);
  Tracker tr = make();
  for (int t = 0; t < 40; ++t) {
    const TrackerPose& p = tr.push(frames[size_t(t)]);
    INFO("frame " << t);
    REQUIRE(diva::test::pose_finite(p));
    REQUIRE(p.ticks == 1);
    CHECK(p.time == Approx(frames[size_t(t)].time));
    for (int k = 0; k < 3; ++k)
      CHECK(p.joint[model::Head].position[k] == Approx(frames[size_t(t)].device[0].position[k]).margin(1e-4));
    for (int j = 1; j < model::kNumSegments; ++j) {
      const int par = model::segment_parents()[size_t(j)];
      double l = 0;
      for (int k = 0; k < 3; ++k) l += std::pow(p.joint[j].position[k] - p.joint[par].position[k], 2);
      CHECK(std::sqrt(l) == Approx(clip.offsets.row(j).norm()).margin(1e-5));
      CHECK(diva::test::quat_norm(p.joint[j]) == Approx(1.0).margin(1e-9));
    }
  }
}

TEST_CASE("runtime: a new Tracker's skeleton is data::default_skeleton()", "[runtime]") {
  const Tracker tr = Tracker::from_file(untrained_checkpoint());
  double got[kTrackerJoints][3];
  tr.skeleton(got);
  const model::Offsets want = data::default_skeleton();
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) CHECK(got[j][k] == want(j, k));
}

TEST_CASE("runtime: missing devices are held, the head never leaves its last good place", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  Tracker tr = make();
  for (int t = 0; t < 50; ++t) tr.push(frames[size_t(t)]);
  TrackerFrame f = frames[50];
  f.device[1].valid = 0;                 // left hand dropped
  f.device[2].position[1] = std::nan("");  // right hand NaN
  f.device[0].rotation[0] = f.device[0].rotation[1] = f.device[0].rotation[2] = f.device[0].rotation[3] = 0;  // head: zero quaternion
  const TrackerPose p = tr.push(f);
  CHECK((p.status & (kHeldHead | kHeldLeftHand | kHeldRightHand)) == (kHeldHead | kHeldLeftHand | kHeldRightHand));
  CHECK(diva::test::pose_finite(p));
  for (int k = 0; k < 3; ++k) CHECK(p.joint[model::Head].position[k] == Approx(frames[49].device[0].position[k]).margin(1e-4));
  // Back to good samples: no flags left.
  const TrackerPose q = tr.push(frames[51]);
  CHECK((q.status & ~uint32_t(kWarmingUp)) == 0);
  for (int k = 0; k < 3; ++k) CHECK(q.joint[model::Head].position[k] == Approx(frames[51].device[0].position[k]).margin(1e-4));

  // No head at all yet: the neutral pose standing at the origin, flagged.
  Tracker fresh = make();
  TrackerFrame nohead = frames[0];
  nohead.device[0].valid = 0;
  const TrackerPose n = fresh.push(nohead);
  CHECK((n.status & kNoTracking) != 0);
  CHECK(diva::test::pose_finite(n));
  double lowest = 1e9;
  for (const JointTransform& j : n.joint) lowest = std::min(lowest, j.position[1]);
  CHECK(lowest == Approx(0.0).margin(1e-9));
  // Hands never seen: placed beside the head, the pose is finite.
  TrackerFrame nohands = frames[0];
  nohands.device[1].valid = nohands.device[2].valid = 0;
  const TrackerPose h = fresh.push(nohands);
  CHECK((h.status & kNoTracking) == 0);
  CHECK(diva::test::pose_finite(h));
}

TEST_CASE("runtime: a time jump restarts the history exactly like a fresh tracker", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  const size_t half = 100;
  std::vector<TrackerFrame> second(frames.begin() + long(half), frames.end());
  for (TrackerFrame& f : second) f.time += 10.0;  // ten seconds later
  Tracker a = make();
  for (size_t t = 0; t < half; ++t) a.push(frames[t]);
  Tracker b = make();
  for (size_t t = 0; t < second.size(); ++t) {
    const TrackerPose pa = a.push(second[t]);
    const TrackerPose pb = b.push(second[t]);
    INFO("frame " << t);
    REQUIRE(same_pose(pa, pb));
    CHECK(bool(pa.status & kRestarted) == (t == 0));
  }
  // Backwards in time restarts too; reset() is a restart without the flag.
  const TrackerPose back = a.push(frames[5]);
  CHECK((back.status & kRestarted) != 0);
  CHECK((back.status & kWarmingUp) != 0);
  a.reset();
  b.reset();
  CHECK(same_pose(a.push(frames[3]), b.push(frames[3])));
  CHECK((a.push(frames[4]).status & kRestarted) == 0);
}

TEST_CASE("runtime: other input rates are resampled onto the model's clock when asked", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  Tracker base = make();
  const std::vector<TrackerPose> ref = run(base, frames);
  TrackerOptions resampling;
  resampling.resample = true;

  SECTION("120 Hz: every other push reaches a tick, and the ticks see the 60 Hz samples exactly") {
    Tracker tr = make(resampling);
    for (size_t t = 0; t + 1 < frames.size(); ++t) {
      const TrackerPose p = tr.push(frames[t]);
      REQUIRE(same_pose(p, ref[t]));
      REQUIRE(p.ticks == 1);
      TrackerFrame mid = frames[t];  // halfway to the next frame
      mid.time = 0.5 * (frames[t].time + frames[t + 1].time);
      for (int k = 0; k < 3; ++k)
        for (int i = 0; i < 3; ++i) mid.device[k].position[i] = 0.5 * (frames[t].device[k].position[i] + frames[t + 1].device[k].position[i]);
      const TrackerPose q = tr.push(mid);
      REQUIRE(q.ticks == 0);
      REQUIRE((q.status & kRepeated) != 0);
      REQUIRE(same_pose(q, ref[t]));
    }
  }
  SECTION("30 Hz: two ticks a push, the skipped one interpolated") {
    Tracker tr = make(resampling);
    for (size_t t = 0; t < frames.size(); t += 2) {
      const TrackerPose p = tr.push(frames[t]);
      REQUIRE(p.ticks == (t == 0 ? 1 : 2));
      REQUIRE(diva::test::pose_finite(p));
      REQUIRE(p.time == Approx(frames[t].time));
      REQUIRE((p.status & (kRestarted | kRepeated)) == 0);
    }
  }
  SECTION("a dropped frame at 60 Hz is filled in, a gap beyond max_gap restarts") {
    Tracker tr = make();
    for (size_t t = 0; t < 60; ++t) tr.push(frames[t]);
    const TrackerPose p = tr.push(frames[61]);
    CHECK(p.ticks == 2);
    CHECK((p.status & kRestarted) == 0);
    const TrackerPose q = tr.push(frames[61 + 20]);  // 0.33 s > max_gap 0.25 s
    CHECK((q.status & kRestarted) != 0);
    CHECK(q.ticks == 1);
  }
  SECTION("input at 50 Hz with jitter gives finite poses at the model's ticks") {
    Tracker tr = make(resampling);
    nn::Rng rng(3);
    int ticks = 0;
    for (size_t t = 0; t < 150; ++t) {
      TrackerFrame f = frames[t];
      f.time = double(t) / 50.0 + 0.002 * (rng.uniform() - 0.5);
      const TrackerPose p = tr.push(f);
      REQUIRE(diva::test::pose_finite(p));
      REQUIRE((p.status & kRestarted) == 0);
      ticks += p.ticks;
    }
    // 150 frames at 50 Hz span 2.98 s: 60 Hz ticks from 0 to 2.98 s.
    CHECK(std::abs(ticks - 179) <= 1);
  }
  SECTION("without resample, 30 Hz input is refused once its rate is known; 60 Hz with jitter and drops is not") {
    Tracker tr = make();
    uint32_t flags = 0;
    int refused = 0;
    for (size_t t = 0; t < frames.size(); t += 2) {
      const TrackerPose p = tr.push(frames[t]);
      flags |= p.status;
      if (p.status & kRateMismatch) {
        ++refused;
        REQUIRE(p.ticks == 0);
        REQUIRE((p.status & kRepeated) != 0);
      }
    }
    CHECK(refused >= int(frames.size() / 2) - 5);  // all but the first pushes, before 4 intervals are known
    CHECK((flags & kRateMismatch) != 0);
    Tracker ok = make();
    nn::Rng rng(5);
    for (size_t t = 0; t < frames.size(); ++t) {
      if (t % 17 == 5) continue;  // a dropped frame now and then
      TrackerFrame f = frames[t];
      f.time += 0.002 * (rng.uniform() - 0.5);  // +-1 ms of timestamp jitter
      REQUIRE((ok.push(f).status & kRateMismatch) == 0);
    }
  }
}

TEST_CASE("runtime: fuzzed input never gives a NaN or an exception", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  nn::Rng rng(99);
  for (const int threads : {1, 2}) {
    TrackerOptions o;
    o.threads = threads;
    o.sample_z = threads == 2;
    Tracker tr = make(o);
    double time = 0;
    uint32_t seen = 0;
    for (int i = 0; i < 400; ++i) {
      TrackerFrame f = frames[size_t(i) % frames.size()];
      time += 1.0 / 60.0;
      const double r = rng.uniform();
      if (r < 0.03) time -= 0.5;              // backwards
      else if (r < 0.06) time += 2.0;         // forwards jump
      else if (r < 0.09) time += 0.0;         // (duplicate below)
      f.time = r < 0.02 ? std::nan("") : (r > 0.06 && r < 0.09 ? time - 1.0 / 60.0 : time);
      for (int k = 0; k < 3; ++k) {
        DeviceSample& d = f.device[k];
        const double u = rng.uniform();
        if (u < 0.05) d.valid = 0;
        else if (u < 0.10) d.position[int(rng.uniform() * 3) % 3] = std::nan("");
        else if (u < 0.13) d.rotation[0] = d.rotation[1] = d.rotation[2] = d.rotation[3] = 0;
        else if (u < 0.16) d.acceleration[1] = 1e30;
        else if (u < 0.18) d.position[0] = -1e300;
        else if (u < 0.20) d.rotation[2] = std::numeric_limits<double>::infinity();
        else if (u < 0.25) d.rotation[0] *= 3.0;  // far from unit length: held
      }
      const TrackerPose& p = tr.push(f);
      INFO("push " << i << " status " << p.status);
      REQUIRE(diva::test::pose_finite(p));
      for (const JointTransform& j : p.joint) REQUIRE(diva::test::quat_norm(j) == Approx(1.0).margin(1e-6));
      REQUIRE(p.contact[0] >= 0.0);
      REQUIRE(p.contact[0] <= 1.0);
      seen |= p.status;
    }
    // The fuzz reached every kind of imperfect input.
    for (const uint32_t flag : {uint32_t(kHeldHead), uint32_t(kRotationNotUnit), uint32_t(kHeldLeftHand), uint32_t(kHeldRightHand),
                                uint32_t(kRestarted), uint32_t(kRepeated), uint32_t(kIgnored), uint32_t(kWarmingUp)})
      CHECK((seen & flag) != 0);
  }
}

// Issue 18: (1e200, 0, 0, 0) passed the old checks (its norm overflows to inf > 1e-6) and
// pushed the model into fallback; quaternions scaled by 1e-4 .. 1e4 were taken as they
// were. Both are held now, flagged kHeld* and kRotationNotUnit; so are positions and
// accelerations whose norm would overflow.
TEST_CASE("runtime: huge, tiny and far-from-unit quaternions are held, overflow-safe", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  Tracker tr = make();
  for (int t = 0; t < 40; ++t) tr.push(frames[size_t(t)]);
  int t = 40;
  for (const double scale : {1e200, 1e4, 3.0, 1.2, 0.8, 1e-4, 1e-200}) {
    TrackerFrame f = frames[size_t(t++)];
    for (double& c : f.device[0].rotation) c *= scale;
    const TrackerPose p = tr.push(f);
    INFO("head quaternion scaled by " << scale << ", status " << p.status);
    CHECK((p.status & kHeldHead) != 0);
    CHECK((p.status & kRotationNotUnit) != 0);
    CHECK((p.status & kModelFallback) == 0);
    CHECK(diva::test::pose_finite(p));
    for (int k = 0; k < 3; ++k) CHECK(p.joint[model::Head].position[k] == Approx(frames[39].device[0].position[k]).margin(1e-4));
  }
  // Within 5 % of unit length: normalised and used.
  for (const double scale : {1.04, 0.96}) {
    TrackerFrame f = frames[size_t(t++)];
    for (double& c : f.device[1].rotation) c *= scale;
    const TrackerPose p = tr.push(f);
    INFO("left-hand quaternion scaled by " << scale);
    CHECK((p.status & (kHeldLeftHand | kRotationNotUnit | kModelFallback)) == 0);
  }
  // Positions and accelerations whose squared norm overflows are held too.
  TrackerFrame f = frames[size_t(t++)];
  f.device[2].position[0] = 1e200;
  f.device[1].acceleration[2] = -1e300;
  const TrackerPose p = tr.push(f);
  CHECK((p.status & (kHeldLeftHand | kHeldRightHand)) == (kHeldLeftHand | kHeldRightHand));
  CHECK((p.status & (kRotationNotUnit | kModelFallback)) == 0);
  CHECK(diva::test::pose_finite(p));
}

// Issue 18: at 1e17 s consecutive frames 1/60 s apart round to the same double (the
// spacing of doubles there is 16 s), so every push came back kRepeated, forever. Beyond
// the stated range the history restarts at every frame (a fresh start-up pose each time).
TEST_CASE("runtime: timestamps past the stated range restart instead of repeating", "[runtime]") {
  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  for (const double origin : {1e17, -1e17, 2 * kTrackerMaxTime}) {
    Tracker tr = make();
    for (int t = 0; t < 40; ++t) {
      TrackerFrame f = frames[size_t(t)];
      f.time = origin + f.time;
      const TrackerPose p = tr.push(f);
      INFO("origin " << origin << ", frame " << t << ", status " << p.status);
      CHECK((p.status & kRepeated) == 0);
      CHECK(p.ticks == 1);
      CHECK(bool(p.status & kRestarted) == (t > 0));
      CHECK(diva::test::pose_finite(p));
      for (int k = 0; k < 3; ++k) CHECK(p.joint[model::Head].position[k] == Approx(f.device[0].position[k]).margin(1e-4));
    }
  }
  // Inside the range (Unix time in seconds, say) the clock runs as anywhere else.
  Tracker a = make(), b = make();
  for (int t = 0; t < 60; ++t) {
    TrackerFrame f = frames[size_t(t)];
    const TrackerPose pa = a.push(f);
    f.time += 1.7e9;
    const TrackerPose pb = b.push(f);
    INFO("frame " << t);
    CHECK(pb.ticks == pa.ticks);
    CHECK(pb.status == pa.status);
  }
}

TEST_CASE("runtime: embedded weights give the same tracker as the checkpoint file, bit for bit", "[runtime]") {
  const EmbeddedWeights w = embedded_weights();
  std::ifstream f(diva::test::embedded_checkpoint_file(), std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  REQUIRE(bytes.size() == w.size);
  REQUIRE(std::memcmp(bytes.data(), w.data, w.size) == 0);
  CHECK(std::string(w.name) == "untrained_ci.h5");

  const std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  TrackerOptions o;
  o.sample_z = true;
  Tracker a = Tracker::from_memory(w.data, w.size, o);
  Tracker b = Tracker::from_file(untrained_checkpoint(), o);
  CHECK(a.info().untrained());
  CHECK(a.info().parameters == b.info().parameters);
  CHECK(a.info().config_name == "ci");
  for (size_t t = 0; t < 80; ++t) REQUIRE(same_pose(a.push(frames[t]), b.push(frames[t])));
}

TEST_CASE("runtime: calibration predicts the skeleton data::predict_skeleton does", "[runtime]") {
  const data::Clip& clip = runtime_clip();
  REQUIRE(clip.has_calibration());
  CalibrationPoses poses;
  const int J = model::kNumSegments;
  for (int i = 0; i < 6; ++i)
    for (int k = 0; k < 3; ++k) {
      const int seg = model::kTrackerSegments[size_t(k)];
      for (int d = 0; d < 3; ++d) poses.pose[i][k].position[d] = clip.calib_positions[size_t((i * J + seg) * 3 + d)];
      for (int d = 0; d < 4; ++d) poses.pose[i][k].rotation[d] = clip.calib_orientations[size_t((i * J + seg) * 4 + d)];
    }
  const model::LoadedCalib lc = model::load_calib(diva::test::untrained_calib());
  const model::Offsets want = data::predict_skeleton(*lc.model, clip);
  Tracker tr = make();
  tr.calibrate(poses, diva::test::untrained_calib());
  double got[kTrackerJoints][3];
  tr.skeleton(got);
  for (int j = 1; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) REQUIRE(got[j][k] == want(j, k));
  // From an image: the same.
  std::ifstream f(diva::test::untrained_calib(), std::ios::binary);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  Tracker tr2 = make();
  tr2.calibrate(poses, bytes.data(), bytes.size());
  double got2[kTrackerJoints][3];
  tr2.skeleton(got2);
  CHECK(std::memcmp(got, got2, sizeof got) == 0);
  // Bad poses and wrong checkpoints are errors that say why.
  CalibrationPoses bad = poses;
  bad.pose[2][1].position[0] = std::nan("");
  CHECK_THROWS_WITH(tr.calibrate(bad, diva::test::untrained_calib()), Catch::Contains("i_pose"));
  CHECK_THROWS_WITH(tr.calibrate(poses, untrained_checkpoint()), Catch::Contains("not a calibration-model"));
}

TEST_CASE("runtime: bad checkpoints, images, options and skeletons are clear errors", "[runtime]") {
  CHECK_THROWS_WITH(Tracker::from_file("/nonexistent/model.h5"), Catch::Contains("no such file"));
  const char junk[] = "definitely not HDF5";
  CHECK_THROWS_WITH(Tracker::from_memory(junk, sizeof junk), Catch::Contains("not an HDF5 file image"));
  CHECK_THROWS_WITH(Tracker::from_file(diva::test::untrained_calib()), Catch::Contains("not an F-Model"));
  for (const auto& [arch, streams, says] :
       {std::tuple{model::Arch::Regress, model::Streams::Both, "model.arch is regress"},
        std::tuple{model::Arch::AvatarPoser, model::Streams::Both, "model.arch is avatarposer"},
        std::tuple{model::Arch::DivaTrack, model::Streams::Proj, "model.streams is proj"}}) {
    // The baselines and single streams are for divaeval only: the runtime names the reason.
    train::TrainConfig cfg = train::TrainConfig::load(std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml");
    cfg.model.net.arch = arch;
    cfg.model.net.streams = streams;
    nn::Rng rng(1);
    model::FModel m(cfg.model.net, rng);
    nn::CheckpointInfo info;
    info.config = cfg.to_toml();
    const std::string path = (std::filesystem::temp_directory_path() / "diva_runtime_baseline.h5").string();
    nn::save_checkpoint(path, m, nullptr, info);
    CHECK_THROWS_WITH(Tracker::from_file(path), Catch::Contains(says));
    std::filesystem::remove(path);
  }
  {
    // Damaged or hostile checkpoints (issue 18), each a copy of the untrained one changed
    // with the raw HDF5 API: a NaN weight, a zero input std, a hard-link cycle, and a
    // stored config whose model would need far more than the file holds.
    const std::string path = (std::filesystem::temp_directory_path() / "diva_runtime_tampered.h5").string();
    auto tampered = [&](const std::function<void(hid_t)>& change) {
      std::filesystem::copy_file(untrained_checkpoint(), path, std::filesystem::copy_options::overwrite_existing);
      const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
      REQUIRE(f >= 0);
      change(f);
      H5Fclose(f);
      return path;
    };
    auto overwrite = [](hid_t f, const char* name, float value) {
      const hid_t ds = H5Dopen2(f, name, H5P_DEFAULT);
      REQUIRE(ds >= 0);
      const hid_t space = H5Dget_space(ds);
      std::vector<float> v(size_t(H5Sget_simple_extent_npoints(space)));
      H5Dread(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
      v[0] = value;
      H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
      H5Sclose(space);
      H5Dclose(ds);
    };
    CHECK_THROWS_WITH(Tracker::from_file(tampered([&](hid_t f) { overwrite(f, "/model/blend/encoder/layers/0/linear1/weight", NAN); })),
                      Catch::Contains("model/blend/encoder/layers/0/linear1/weight holds a NaN or Inf at element 0"));
    CHECK_THROWS_WITH(Tracker::from_file(tampered([&](hid_t f) { overwrite(f, "/model/std_traj", 0.f); })),
                      Catch::Contains("stored input statistics are unusable"));
    CHECK_THROWS_WITH(Tracker::from_file(tampered([](hid_t f) {
                        H5Lcreate_hard(f, "/model/proj", f, "/model/proj/uc/loop", H5P_DEFAULT, H5P_DEFAULT);
                      })),
                      Catch::Contains("/model/proj/uc/loop links to the object already reached as /model/proj"));
    CHECK_THROWS_WITH(Tracker::from_file(tampered([](hid_t f) {
                        const std::string text = "name = \"huge\"\n[model]\ndim = 65536\nheads = 8\nlayers = 1024\n";
                        H5Adelete(f, "config");
                        const hid_t type = H5Tcopy(H5T_C_S1);
                        H5Tset_size(type, text.size());
                        const hid_t space = H5Screate(H5S_SCALAR);
                        const hid_t a = H5Acreate2(f, "config", type, space, H5P_DEFAULT, H5P_DEFAULT);
                        H5Awrite(a, type, text.data());
                        H5Aclose(a), H5Sclose(space), H5Tclose(type);
                      })),
                      Catch::Contains("parameters, more than the"));
    std::filesystem::remove(path);
  }
  {
    // A model of the old body convention (arms-down frames; any checkpoint written before
    // the convention was recorded) does not fit today's trackers: refused, naming why.
    model::LoadedFModel lm = model::load_fmodel(untrained_checkpoint());
    CHECK(lm.body_convention == model::kBodyConvention);
    nn::CheckpointInfo info;
    info.config = train::TrainConfig::from_checkpoint(untrained_checkpoint()).to_toml();
    const std::string path = (std::filesystem::temp_directory_path() / "diva_runtime_convention1.h5").string();
    nn::save_checkpoint(path, *lm.model, nullptr, info, [&](h5::File& f) { model::write_training_meta(f, 60, 1); });
    CHECK_THROWS_WITH(Tracker::from_file(path), Catch::Contains("trained in body convention 1"));
    nn::save_checkpoint(path, *lm.model, nullptr, info);  // no /train attributes at all
    CHECK_THROWS_WITH(Tracker::from_file(path), Catch::Contains("retrain it"));
    std::filesystem::remove(path);
  }
  TrackerOptions o;
  o.fps = -1;
  CHECK_THROWS_WITH(Tracker::from_file(untrained_checkpoint(), o), Catch::Contains("fps"));
  // One push's work is bounded: at most fps x max_gap ticks, 64 forwards.
  o = TrackerOptions{};
  o.fps = 5000;
  CHECK_THROWS_WITH(Tracker::from_file(untrained_checkpoint(), o), Catch::Contains("fps 5000 must be the model's rate in (0, 1000]"));
  o = TrackerOptions{};
  o.max_gap = 1e6;
  CHECK_THROWS_WITH(Tracker::from_file(untrained_checkpoint(), o), Catch::Contains("max_gap"));
  o = TrackerOptions{};
  o.max_forwards_per_push = 1000;
  CHECK_THROWS_WITH(Tracker::from_file(untrained_checkpoint(), o), Catch::Contains("max_forwards_per_push"));
  o = TrackerOptions{};
  o.fps = 30;  // the checkpoint records its training rate, 60 Hz
  CHECK_THROWS_WITH(Tracker::from_file(untrained_checkpoint(), o), Catch::Contains("trained at 60 Hz"));
  o.fps = 60;
  CHECK(Tracker::from_file(untrained_checkpoint(), o).info().fps == 60.0);
  Tracker tr = make();
  double off[kTrackerJoints][3] = {};
  off[3][1] = std::nan("");
  CHECK_THROWS_WITH(tr.set_skeleton(off), Catch::Contains("skeleton offset"));
  CHECK(std::string(Tracker::joint_name(0)) == "Pelvis");
  CHECK(std::string(Tracker::joint_name(22)) == "LeftToe");
  CHECK(std::string(Tracker::joint_name(23)).empty());
}

// Needs a trained model, so it is hidden from the default run: give the checkpoint in
// DIVA_TRAINED_CHECKPOINT and the tag, e.g.
//   DIVA_TRAINED_CHECKPOINT=runs/quick/best.h5 test_runtime "[trained]"
TEST_CASE("runtime: with a trained model, imperfect input still gives standing poses", "[.trained]") {
  const char* path = std::getenv("DIVA_TRAINED_CHECKPOINT");
  REQUIRE(path != nullptr);  // this test is only run on purpose
  Tracker tr = Tracker::from_file(path);
  double off[kTrackerJoints][3];
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) off[j][k] = runtime_clip().offsets(j, k);
  tr.set_skeleton(off);
  std::vector<TrackerFrame> frames = runtime::frames_from_clip(runtime_clip());
  nn::Rng rng(4);
  std::vector<double> lowest;
  for (size_t t = 0; t < frames.size(); ++t) {
    TrackerFrame f = frames[t];
    if (t == 120) f.time += 1.0;  // a jump: restart
    if (t > 120) f.time += 1.0;
    for (int k = 0; k < 3; ++k)
      if (rng.uniform() < (k == 0 ? 0.03 : 0.1)) f.device[k].position[k % 3] = std::nan("");
    const TrackerPose& p = tr.push(f);
    REQUIRE(diva::test::pose_finite(p));
    double low = 1e9;
    for (int j : {model::LeftFoot, model::RightFoot, model::LeftToe, model::RightToe}) low = std::min(low, p.joint[j].position[1]);
    lowest.push_back(low);
  }
  std::sort(lowest.begin(), lowest.end());
  const double median = lowest[lowest.size() / 2];
  INFO("lowest foot point: median " << median << " m, 5 % " << lowest[lowest.size() / 20] << " m");
  CHECK(median > -0.05);
  CHECK(median < 0.10);
}
