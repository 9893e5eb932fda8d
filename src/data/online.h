#pragma once
// The network inputs of the online protocol's windows (§3.5, §4; DESIGN.md §8), built in
// one place for diva::Tracker, train::evaluate_online and the trainer's rollout of the
// previous lower body (cvae.prev_rollout). A window is the raw frames [start, start + 30)
// of a frame history (a clip's FrameTable, or the runtime's sliding one); its inputs are
// the features in R_proj and R_traj, the lower bodies the window before predicted
// re-expressed in this window's frames (the feedback, §3.5; zeros when there is none, as
// if all of it were dropped), and the rotation R_traj -> R_proj the B-Model needs (§3.7).
//
// Shapes: B windows, T = 29 input frames.
#include <cstdint>
#include <vector>

#include "data/features.h"
#include "model/networks.h"
#include "model/reconstruct.h"
#include "nn/rng.h"
#include "nn/tensor.h"

namespace diva::data {

// Re-expresses T frames of lower body (8 x [p 3, c0 3, c1 3]) from frame `from` into `to`.
void reexpress_lower(const float* src, const RefFrame& from, const RefFrame& to, float* dst, int T);

// A pose in `f` placed in the world: positions R p + origin, rotations R Q.
model::Pose pose_to_world(const model::Pose& local, const RefFrame& f);

// What one window feeds the next (§3.5): the lower body it predicted per stream, (T, 72)
// in that window's frames. A stream left empty is fed zeros.
struct LowerFeedback {
  std::vector<float> proj, traj;  // (T, 72) in frames.proj, frames.traj; or empty
  WindowFrames frames;
  // Keeps a prediction: each pointer (T, 72) or null (that stream is not held).
  void keep(const float* lower_proj, const float* lower_traj, const WindowFrames& f);
};

// The inputs of B windows, the tensors reused while B stays the same.
class WindowInputs {
 public:
  // B windows; `world_input`: also AvatarPoser's input (x_world, proj_to_world).
  void resize(int64_t B, bool world_input = false);
  int64_t size() const { return int64_t(frames.size()); }

  // Window b: raw frames [start, start + 30) of `ft`, its feedback from `prev` (null: no
  // history, zeros). The features as training computes them with `opt`.
  void set(int64_t b, const FrameTable& ft, int64_t start, const model::FeatureOptions& opt, const LowerFeedback* prev);

  // The F-Model's inputs (raw features: FModel normalises them). z = 0, or with `z_rng`
  // drawn N(0, I), one (B, latent) draw per stream, R_proj's first. use_contacts: false
  // feeds the L-Models zero contacts (Table 6). Shares the tensors (no copy).
  model::FModelInputs model_inputs(bool use_contacts, nn::Rng* z_rng = nullptr, int64_t latent = 0) const;

  // Window b's newest frame in the world (§3.7): `full` (207 values in the window's R_proj,
  // or R_traj with in_traj) reconstructed under the tracked head of its last input frame
  // with `skeleton`, then placed by that frame.
  model::Pose world_pose(int64_t b, const float* full, const model::Offsets& skeleton, bool in_traj = false) const;

  nn::Tensor x_proj, x_traj;                    // (B, T, 81) features in R_proj, R_traj
  nn::Tensor prev_lower_proj, prev_lower_traj;  // (B, T, 72) the feedback in this window's frames
  nn::Tensor traj_to_proj;                      // (B, 3, 3) v_proj = D v_traj
  nn::Tensor x_world, proj_to_world;            // world_input: (B, T, 54), (B, 3, 3) v_world = P v_proj
  std::vector<WindowFrames> frames;             // (B) the windows' reference frames
};

}  // namespace diva::data
