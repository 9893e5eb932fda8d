// The online protocol's window inputs (data/online.h): the same features, frames and
// rotation as training's batches, the feedback re-expressed exactly, the world pose.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>

#include "data/online.h"
#include "data/synth.h"
#include "data/windows.h"
#include "model/reconstruct.h"
#include "nn/error.h"

using namespace diva;
using namespace diva::data;

namespace {

const Clip& online_clip() {
  static const Clip c = [] {
    nn::Rng rng(5);
    GenClipOptions opt;
    opt.seconds = 2;
    return generate_clip(sample_subject("s04", rng), {Category::Walk, Category::LookAround}, 3, opt, "online");
  }();
  return c;
}

bool same(const float* a, const float* b, int64_t n) { return std::memcmp(a, b, size_t(n) * sizeof(float)) == 0; }

}  // namespace

TEST_CASE("online: re-expressing a lower body between frames is exact and invertible", "[online]") {
  RefFrame a, b;
  a.origin = Vec3(1.0, 0, -2.0);
  a.yaw = 0.7;
  b.origin = Vec3(-0.5, 0, 0.3);
  b.yaw = -2.1;
  std::vector<float> src(2 * 72), mid(2 * 72), back(2 * 72);
  nn::Rng rng(1);
  for (float& v : src) v = float(rng.normal());
  reexpress_lower(src.data(), a, b, mid.data(), 2);
  reexpress_lower(mid.data(), b, a, back.data(), 2);
  for (size_t i = 0; i < src.size(); ++i) CHECK(back[i] == Approx(src[i]).margin(1e-5));
  // A point: world = R_a p + o_a, and in b: R_b^T (world - o_b); a direction only rotates.
  const Vec3 p(src[0], src[1], src[2]), v(src[3], src[4], src[5]);
  const Vec3 q = model::rot_y(b.yaw).transpose() * (model::rot_y(a.yaw) * p + a.origin - b.origin);
  const Vec3 u = model::rot_y(b.yaw).transpose() * model::rot_y(a.yaw) * v;
  for (int k = 0; k < 3; ++k) {
    CHECK(mid[size_t(k)] == Approx(q[k]).margin(1e-5));
    CHECK(mid[size_t(3 + k)] == Approx(u[k]).margin(1e-5));
  }
}

TEST_CASE("online: a window's inputs are training's, its feedback re-expressed or zero", "[online]") {
  const Clip& clip = online_clip();
  const std::vector<Clip> clips = {clip};
  const WindowDataset ds(clips);
  const FrameTable& ft = ds.table(0);
  const int64_t starts[3] = {0, 7, 19};
  Batch b;
  std::vector<WindowRef> refs;
  for (int64_t s : starts) refs.push_back({0, s});
  ds.fill_refs(refs.data(), 3, b);

  // The feedback of window 1: a made-up prediction in the frames of the window before it.
  LowerFeedback fb;
  std::vector<float> lp(size_t(kWindow * kLowerDim)), lt(lp.size());
  nn::Rng rng(2);
  for (size_t i = 0; i < lp.size(); ++i) {
    lp[i] = float(rng.normal());
    lt[i] = float(rng.normal());
  }
  const WindowFrames before = reference_frames(ft, starts[1] - 1);
  fb.keep(lp.data(), lt.data(), before);
  LowerFeedback proj_only;
  proj_only.keep(lp.data(), nullptr, before);

  WindowInputs win;
  win.resize(3, true);
  win.set(0, ft, starts[0], ds.options().features, nullptr);
  win.set(1, ft, starts[1], ds.options().features, &fb);
  win.set(2, ft, starts[2], ds.options().features, &proj_only);
  REQUIRE(win.size() == 3);
  const int64_t X = kWindow * kFeatureDim, L = kWindow * kLowerDim;
  // Features, frames, rotations: the training batch's, bit for bit.
  CHECK(same(win.x_proj.data<float>(), b.x_proj.data<float>(), 3 * X));
  CHECK(same(win.x_traj.data<float>(), b.x_traj.data<float>(), 3 * X));
  CHECK(same(win.traj_to_proj.data<float>(), b.traj_to_proj.data<float>(), 27));
  CHECK(same(win.x_world.data<float>(), b.x_world.data<float>(), 3 * kWindow * kAvatarPoserDim));
  CHECK(same(win.proj_to_world.data<float>(), b.proj_to_world.data<float>(), 27));
  for (int i = 0; i < 3; ++i) {
    CHECK(win.frames[size_t(i)].proj.yaw == b.frames[size_t(i)].proj.yaw);
    CHECK(win.frames[size_t(i)].traj.yaw == b.frames[size_t(i)].traj.yaw);
    CHECK(win.frames[size_t(i)].proj.origin == b.frames[size_t(i)].proj.origin);
  }
  // No history: zeros. A history: re-expressed from its frames into this window's.
  for (int64_t k = 0; k < L; ++k) {
    REQUIRE(win.prev_lower_proj.data<float>()[k] == 0.f);
    REQUIRE(win.prev_lower_traj.data<float>()[k] == 0.f);
  }
  std::vector<float> want(static_cast<size_t>(L));
  reexpress_lower(lp.data(), before.proj, win.frames[1].proj, want.data(), kWindow);
  CHECK(same(win.prev_lower_proj.data<float>() + L, want.data(), L));
  reexpress_lower(lt.data(), before.traj, win.frames[1].traj, want.data(), kWindow);
  CHECK(same(win.prev_lower_traj.data<float>() + L, want.data(), L));
  // A stream without feedback (a single-stream model's other one) is fed zeros.
  reexpress_lower(lp.data(), before.proj, win.frames[2].proj, want.data(), kWindow);
  CHECK(same(win.prev_lower_proj.data<float>() + 2 * L, want.data(), L));
  for (int64_t k = 0; k < L; ++k) REQUIRE(win.prev_lower_traj.data<float>()[2 * L + k] == 0.f);

  // The model's inputs share these tensors; z = 0, or one draw per stream, R_proj's first.
  const model::FModelInputs in0 = win.model_inputs(false);
  CHECK(in0.proj.x.data<float>() == win.x_proj.data<float>());
  CHECK(in0.traj.prev_lower.data<float>() == win.prev_lower_traj.data<float>());
  CHECK((in0.proj.zero_z && in0.traj.zero_z && !in0.proj.use_contacts && !in0.proj.noise.eps.defined()));
  nn::Rng z(9), z2(9);
  const model::FModelInputs in1 = win.model_inputs(true, &z, 4);
  const nn::Tensor e1 = nn::randn({3, 4}, z2), e2 = nn::randn({3, 4}, z2);
  CHECK((!in1.proj.zero_z && in1.proj.use_contacts));
  CHECK(same(in1.proj.noise.eps.data<float>(), e1.data<float>(), 12));
  CHECK(same(in1.traj.noise.eps.data<float>(), e2.data<float>(), 12));

  // The world pose of the ground truth's last frame is the clip's.
  std::vector<float> y(size_t(kWindow * kFullDim));
  window_targets(ft, starts[1], win.frames[1].proj, y.data(), nullptr);
  const model::Pose w = win.world_pose(1, y.data() + (kWindow - 1) * kFullDim, clip.offsets);
  const int64_t f = starts[1] + kWindow;  // the raw frame of the window's last input frame
  for (int j = 0; j < model::kNumSegments; ++j)
    for (int k = 0; k < 3; ++k)
      CHECK(w.pos[size_t(j)][k] == Approx(clip.positions[size_t((f * model::kNumSegments + j) * 3 + k)]).margin(5e-4));

  // Bad windows are errors naming the window.
  CHECK_THROWS_WITH(win.set(3, ft, 0, ds.options().features, nullptr), Catch::Contains("window 3 of 3"));
  CHECK_THROWS_WITH(win.set(0, ft, clip.frames - kWindow, ds.options().features, nullptr), Catch::Contains("outside"));
}
