#pragma once
// The training objective of Eq. 1 (§3.8), every term kept separately for logging:
//   pose (L1):      upper_proj, lower_proj, upper_traj, lower_traj, full
//   velocity (L2):  vel_upper_proj, vel_lower_proj, vel_upper_traj, vel_lower_traj, vel_full
//   contact (BCE):  contact_proj, contact_traj, contact_blend
//   consistency:    consist   (foot velocity from FK, weighted by the blended contact)
//   KL:             kl_proj, kl_traj
// A single-stream model (Table 5) has its stream's terms, consist (on its own output) and
// its KL. The regression baseline (Arch::Regress) has only full and vel_full;
// Arch::AvatarPoser has AvatarPoser's own loss: ap_orient (x 0.02), ap_local, ap_fk (L1 of
// the pelvis's world orientation, the parent-relative rotations and the pelvis-relative FK
// positions of the last frame).
// L1 and L2 terms are means over their elements; a velocity term compares frame-to-frame
// differences; KL is the batch mean of each sample's summed KL.
#include <string>
#include <utility>
#include <vector>

#include "model/networks.h"

namespace diva::model {

struct LossWeights {
  double pose = 1.0, vel = 0.1, contact = 1e-3, consist = 1e-5, kl = 1e-3;  // §3.8
};

struct LossTargets {
  nn::Tensor upper_proj, lower_proj;  // (B, T, 135), (B, T, 72) in R_proj
  nn::Tensor upper_traj, lower_traj;  // the same in R_traj
  nn::Tensor contact;                 // (B, T, 2) 0/1, left foot, right foot
  nn::Tensor offsets;                 // (B, 23, 3) each sample's skeleton (for FK)
  nn::Tensor proj_to_world;           // (B, 3, 3) R_proj's axes in the world (Arch::AvatarPoser)
};

struct LossTerms {
  std::vector<std::pair<std::string, nn::Tensor>> terms;  // unweighted, in the order above
  nn::Tensor total;                                        // weighted sum (Eq. 1)
  double value(const std::string& name) const;
};

LossTerms fmodel_loss(const FModelOut& out, const LossTargets& t, const LossWeights& w);

// Differentiable FK: global rotations rot (B, T, 23, 3, 3), pelvis positions root (B, T, 3),
// offsets (B, 23, 3) -> segment positions (B, T, 23, 3): p_j = p_parent + G_parent offset_j,
// as one ancestor-matrix product over all bones.
nn::Tensor fk_positions(const nn::Tensor& rot, const nn::Tensor& root, const nn::Tensor& offsets);
// full (B, T, 207) -> global rotations (B, T, 23, 3, 3) and pelvis positions (B, T, 3).
void split_full_pose(const nn::Tensor& full, nn::Tensor& rot, nn::Tensor& root);

}  // namespace diva::model
