#include "data/online.h"

#include <algorithm>

#include "nn/error.h"

namespace diva::data {

void reexpress_lower(const float* src, const RefFrame& from, const RefFrame& to, float* dst, int T) {
  const Mat3 Rf = from.rotation();
  for (int t = 0; t < T; ++t)
    for (int j = 0; j < model::kNumLower; ++j) {
      const float* s = src + (t * model::kNumLower + j) * kJointDim;
      float* d = dst + (t * model::kNumLower + j) * kJointDim;
      const Vec3 p = to.to_local(Rf * Vec3(s[0], s[1], s[2]) + from.origin);
      for (int k = 0; k < 3; ++k) d[k] = float(p[k]);
      for (int c = 0; c < 2; ++c) {
        const Vec3 v = to.dir_to_local(Rf * Vec3(s[3 + 3 * c], s[4 + 3 * c], s[5 + 3 * c]));
        for (int k = 0; k < 3; ++k) d[3 + 3 * c + k] = float(v[k]);
      }
    }
}

model::Pose pose_to_world(const model::Pose& local, const RefFrame& f) {
  model::Pose w = local;
  const Mat3 R = f.rotation();
  for (int j = 0; j < model::kNumSegments; ++j) {
    w.pos[size_t(j)] = R * local.pos[size_t(j)] + f.origin;
    w.rot[size_t(j)] = R * local.rot[size_t(j)];
  }
  return w;
}

void LowerFeedback::keep(const float* lower_proj, const float* lower_traj, const WindowFrames& f) {
  const size_t n = size_t(kWindow * kLowerDim);
  if (lower_proj) proj.assign(lower_proj, lower_proj + n);
  else proj.clear();
  if (lower_traj) traj.assign(lower_traj, lower_traj + n);
  else traj.clear();
  frames = f;
}

namespace {
void ensure(nn::Tensor& t, const nn::Shape& s) {
  if (!t.defined() || t.shape() != s) t = nn::Tensor::zeros(s);
}
}  // namespace

void WindowInputs::resize(int64_t B, bool world_input) {
  DIVA_CHECK(B >= 1, "WindowInputs: ", B, " windows");
  ensure(x_proj, {B, kWindow, kFeatureDim});
  ensure(x_traj, {B, kWindow, kFeatureDim});
  ensure(prev_lower_proj, {B, kWindow, kLowerDim});
  ensure(prev_lower_traj, {B, kWindow, kLowerDim});
  ensure(traj_to_proj, {B, 3, 3});
  if (world_input) {
    ensure(x_world, {B, kWindow, kAvatarPoserDim});
    ensure(proj_to_world, {B, 3, 3});
  } else {
    x_world = proj_to_world = nn::Tensor();
  }
  frames.resize(size_t(B));
}

void WindowInputs::set(int64_t b, const FrameTable& ft, int64_t start, const model::FeatureOptions& opt,
                       const LowerFeedback* prev) {
  DIVA_CHECK(b >= 0 && b < size(), "WindowInputs::set: window ", b, " of ", size());
  DIVA_CHECK(start >= 0 && start + kRawWindow <= ft.frames(), "WindowInputs::set: window at ", start, " outside ",
             ft.frames(), " frames");
  const WindowFrames wf = reference_frames(ft, start, opt);
  frames[size_t(b)] = wf;
  window_features(ft, start, wf.proj, x_proj.data<float>() + b * kWindow * kFeatureDim, opt);
  window_features(ft, start, wf.traj, x_traj.data<float>() + b * kWindow * kFeatureDim, opt);
  const std::pair<const std::vector<float>*, float*> lower[2] = {
      {prev ? &prev->proj : nullptr, prev_lower_proj.data<float>() + b * kWindow * kLowerDim},
      {prev ? &prev->traj : nullptr, prev_lower_traj.data<float>() + b * kWindow * kLowerDim}};
  for (int k = 0; k < 2; ++k) {
    const auto& [src, dst] = lower[k];
    if (src && !src->empty()) {
      DIVA_CHECK(src->size() == size_t(kWindow * kLowerDim), "WindowInputs::set: feedback of ", src->size(),
                 " values, not ", kWindow, " x ", kLowerDim);
      reexpress_lower(src->data(), k == 0 ? prev->frames.proj : prev->frames.traj, k == 0 ? wf.proj : wf.traj, dst,
                      kWindow);
    } else {  // no history: as if all of it were dropped (§3.5)
      std::fill(dst, dst + kWindow * kLowerDim, 0.f);
    }
  }
  const Mat3 D = data::traj_to_proj(wf);
  float* dd = traj_to_proj.data<float>() + b * 9;
  for (int r = 0; r < 3; ++r)
    for (int k = 0; k < 3; ++k) dd[r * 3 + k] = float(D(r, k));
  if (x_world.defined()) {
    avatarposer_features(ft, start, x_world.data<float>() + b * kWindow * kAvatarPoserDim);
    const Mat3 P = wf.proj.rotation();
    float* pw = proj_to_world.data<float>() + b * 9;
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) pw[r * 3 + k] = float(P(r, k));
  }
}

model::FModelInputs WindowInputs::model_inputs(bool use_contacts, nn::Rng* z_rng, int64_t latent) const {
  model::FModelInputs in;
  in.proj.x = x_proj;
  in.traj.x = x_traj;
  in.proj.prev_lower = prev_lower_proj;
  in.traj.prev_lower = prev_lower_traj;
  in.proj.use_contacts = in.traj.use_contacts = use_contacts;
  in.proj.zero_z = in.traj.zero_z = z_rng == nullptr;
  if (z_rng) {
    DIVA_CHECK(latent >= 1, "WindowInputs::model_inputs: latent width ", latent);
    in.proj.noise.eps = nn::randn({size(), latent}, *z_rng);
    in.traj.noise.eps = nn::randn({size(), latent}, *z_rng);
  }
  in.traj_to_proj = traj_to_proj;
  in.x_world = x_world;
  in.proj_to_world = proj_to_world;
  return in;
}

model::Pose WindowInputs::world_pose(int64_t b, const float* full, const model::Offsets& skeleton, bool in_traj) const {
  DIVA_CHECK(b >= 0 && b < size(), "WindowInputs::world_pose: window ", b, " of ", size());
  const float* x = (in_traj ? x_traj : x_proj).data<float>() + (b * kWindow + kWindow - 1) * kFeatureDim;
  const WindowFrames& wf = frames[size_t(b)];
  return pose_to_world(model::reconstruct_pose(full, Vec3(x[0], x[1], x[2]), skeleton), in_traj ? wf.traj : wf.proj);
}

}  // namespace diva::data
