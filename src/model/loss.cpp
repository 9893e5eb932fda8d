#include "model/loss.h"

#include <functional>

#include "model/skeleton.h"
#include "nn/ops/elementwise.h"
#include "nn/ops/loss.h"
#include "nn/ops/matmul.h"
#include "nn/ops/reduce.h"
#include "nn/ops/rotation.h"
#include "nn/ops/shape.h"

namespace diva::model {

using nn::Tensor;
namespace ops = nn::ops;

double LossTerms::value(const std::string& name) const {
  for (const auto& [n, t] : terms)
    if (n == name) return t.item();
  DIVA_FAIL("LossTerms: no term named '", name, "'");
}

namespace {

// x: (B, T, C) -> (B, T - 1, C) frame-to-frame differences.
Tensor deltas(const Tensor& x) {
  const int64_t T = x.size(1);
  return ops::sub(ops::slice(x, 1, 1, T), ops::slice(x, 1, 0, T - 1));
}

Tensor vel_loss(const Tensor& pred, const Tensor& gt) { return ops::mse_loss(deltas(pred), deltas(gt)); }

// (23, 22) ancestor matrix: A[j][k - 1] = 1 when bone k (segment k's offset) lies on the
// path from the pelvis to segment j (k = j included).
Tensor ancestor_matrix(nn::DType dt) {
  Tensor A = Tensor::zeros({kNumSegments, kNumSegments - 1}, dt);
  const auto& parents = segment_parents();
  for (int j = 1; j < kNumSegments; ++j)
    for (int k = j; k > 0; k = parents[size_t(k)]) A.set(int64_t(j) * (kNumSegments - 1) + (k - 1), 1.0);
  return A;
}

}  // namespace

void split_full_pose(const Tensor& full, Tensor& rot, Tensor& root) {
  DIVA_CHECK(full.dim() == 3 && full.size(2) == kFullDim, "split_full_pose: ", full.shape(), " is not (B, T, 207)");
  const int64_t B = full.size(0), T = full.size(1);
  Tensor per = ops::reshape(full, {B, T, kNumSegments, 9});
  rot = ops::rot6d_to_matrix(ops::slice(per, 3, 3, 9));  // (B, T, 23, 3, 3)
  root = ops::slice(full, 2, 0, 3);                        // pelvis position
}

// rot (B, T, J, 3, 3), root (B, T, 3), offsets (B, J, 3) -> (B, T, J, 3)
Tensor fk_positions(const Tensor& rot, const Tensor& root, const Tensor& offsets) {
  const int64_t J = kNumSegments;
  DIVA_CHECK(rot.dim() == 5 && rot.size(2) == J && rot.size(3) == 3 && rot.size(4) == 3, "fk_positions: rot ",
             rot.shape(), " is not (B, T, 23, 3, 3)");
  const int64_t B = rot.size(0), T = rot.size(1);
  DIVA_CHECK(root.dim() == 3 && root.size(0) == B && root.size(1) == T && root.size(2) == 3, "fk_positions: root ",
             root.shape(), " is not (", B, ", ", T, ", 3)");
  DIVA_CHECK(offsets.dim() == 3 && offsets.size(0) == B && offsets.size(1) == J && offsets.size(2) == 3,
             "fk_positions: offsets ", offsets.shape(), " is not (", B, ", 23, 3)");
  const auto& parents = segment_parents();
  std::vector<int64_t> parent_of_bone;
  for (int j = 1; j < J; ++j) parent_of_bone.push_back(parents[size_t(j)]);
  Tensor Gp = ops::index_select(rot, 2, parent_of_bone);                               // (B, T, 22, 3, 3)
  Tensor off = ops::unsqueeze(ops::slice(offsets, 1, 1, J), 1);                        // (B, 1, 22, 3)
  Tensor bones = ops::rotmat_apply(Gp, off);                                           // (B, T, 22, 3)
  Tensor bt = ops::reshape(ops::transpose(bones, 2, 3), {B * T, 3, J - 1});            // (BT, 3, 22)
  Tensor sums = ops::matmul(bt, ancestor_matrix(rot.dtype()), false, true);            // (BT, 3, 23)
  Tensor rel = ops::transpose(ops::reshape(sums, {B, T, 3, J}), 2, 3);                 // (B, T, 23, 3)
  return ops::add(rel, ops::unsqueeze(root, 2));
}

namespace {

// AvatarPoser's own loss (its code: L1 of each, 0.02 x orientation + rotations + positions)
// on the last frame: the pelvis's global orientation in the world, the other segments'
// rotations relative to their parents, and every segment's position by forward
// kinematics from the pelvis at the origin (world orientation, the sample's skeleton).
void avatarposer_terms(const FModelOut& out, const LossTargets& t, const Tensor& full_gt,
                       const std::function<void(const char*, const Tensor&)>& add) {
  const int64_t B = full_gt.size(0), T = full_gt.size(1);
  DIVA_CHECK(t.proj_to_world.defined() && t.proj_to_world.dim() == 3 && t.proj_to_world.size(0) == B,
             "fmodel_loss (avatarposer): the targets need proj_to_world (B, 3, 3)");
  Tensor rot, root;
  split_full_pose(ops::slice(full_gt, 1, T - 1, T), rot, root);  // rot (B, 1, 23, 3, 3), in R_proj
  const Tensor P2W = ops::reshape(t.proj_to_world, {B, 1, 1, 3, 3});
  const Tensor gt_world = ops::rotmat_mul(P2W, rot);
  const auto& parents = segment_parents();
  std::vector<int64_t> parent_of_bone;
  for (int j = 1; j < kNumSegments; ++j) parent_of_bone.push_back(parents[size_t(j)]);
  const Tensor gt_local = ops::rotmat_mul(ops::rotmat_transpose(ops::index_select(rot, 2, parent_of_bone)),
                                          ops::slice(rot, 2, 1, kNumSegments));  // (B, 1, 22, 3, 3), any frame
  const Tensor gt_orient = ops::reshape(ops::matrix_to_rot6d(ops::slice(gt_world, 2, 0, 1)), {B, 6});
  const Tensor pred_world = ops::reshape(avatarposer_global_rotations(out.ap_orient, out.ap_local), {B, 1, kNumSegments, 3, 3});
  const Tensor origin = Tensor::zeros({B, 1, 3}, full_gt.dtype());
  add("ap_orient", ops::l1_loss(out.ap_orient, gt_orient));
  add("ap_local", ops::l1_loss(out.ap_local, ops::reshape(ops::matrix_to_rot6d(gt_local), {B, kNumSegments - 1, 6})));
  add("ap_fk", ops::l1_loss(fk_positions(pred_world, origin, t.offsets), fk_positions(gt_world, origin, t.offsets)));
}

}  // namespace

LossTerms fmodel_loss(const FModelOut& out, const LossTargets& t, const LossWeights& w) {
  LossTerms L;
  auto add = [&](const char* name, const Tensor& v) { L.terms.emplace_back(name, v); };
  const Tensor full_gt = ops::concat({t.upper_proj, t.lower_proj}, 2);
  const bool has_proj = out.proj.upper.defined(), has_traj = out.traj.upper.defined(), both = has_proj && has_traj;
  if (out.ap_orient.defined()) {
    avatarposer_terms(out, t, full_gt, add);
  } else if (!has_proj && !has_traj) {
    // The regression baseline: the full-body regression terms only.
    add("full", ops::l1_loss(out.full, full_gt));
    add("vel_full", vel_loss(out.full, full_gt));
  } else {
    // Eq. 1; a single-stream model (Table 5) has that stream's terms, and its output takes
    // the blend's place in the consistency term.
    if (has_proj) {
      add("upper_proj", ops::l1_loss(out.proj.upper, t.upper_proj));
      add("lower_proj", ops::l1_loss(out.proj.lower, t.lower_proj));
    }
    if (has_traj) {
      add("upper_traj", ops::l1_loss(out.traj.upper, t.upper_traj));
      add("lower_traj", ops::l1_loss(out.traj.lower, t.lower_traj));
    }
    if (both) add("full", ops::l1_loss(out.full, full_gt));
    if (has_proj) {
      add("vel_upper_proj", vel_loss(out.proj.upper, t.upper_proj));
      add("vel_lower_proj", vel_loss(out.proj.lower, t.lower_proj));
    }
    if (has_traj) {
      add("vel_upper_traj", vel_loss(out.traj.upper, t.upper_traj));
      add("vel_lower_traj", vel_loss(out.traj.lower, t.lower_traj));
    }
    if (both) add("vel_full", vel_loss(out.full, full_gt));
    if (has_proj) add("contact_proj", ops::bce_loss(out.proj.contact, t.contact));
    if (has_traj) add("contact_traj", ops::bce_loss(out.traj.contact, t.contact));
    if (both) add("contact_blend", ops::bce_loss(out.contact, t.contact));
    {
      // Foot velocity from FK of the output pose, weighted by its contact (EDGE).
      Tensor rot, root;
      split_full_pose(out.full, rot, root);
      Tensor feet = ops::index_select(fk_positions(rot, root, t.offsets), 2, {LeftFoot, RightFoot});  // (B, T, 2, 3)
      const int64_t T = feet.size(1);
      Tensor dv = ops::sub(ops::slice(feet, 1, 1, T), ops::slice(feet, 1, 0, T - 1));               // (B, T-1, 2, 3)
      Tensor c = ops::unsqueeze(ops::slice(out.contact, 1, 1, T), 3);                               // (B, T-1, 2, 1)
      add("consist", ops::mean(ops::square(ops::mul(dv, c))));
    }
    if (out.proj.mu.defined()) add("kl_proj", ops::kl_normal(out.proj.mu, out.proj.logvar));
    if (out.traj.mu.defined()) add("kl_traj", ops::kl_normal(out.traj.mu, out.traj.logvar));
  }

  auto weight = [&](const std::string& n) {
    if (n.rfind("vel_", 0) == 0) return w.vel;
    if (n.rfind("contact_", 0) == 0) return w.contact;
    if (n == "consist") return w.consist;
    if (n.rfind("kl_", 0) == 0) return w.kl;
    if (n == "ap_orient") return 0.02;  // AvatarPoser's own weights, not Eq. 1's
    return w.pose;
  };
  for (const auto& [n, v] : L.terms) {
    Tensor wv = ops::mul_scalar(v, weight(n));
    L.total = L.total.defined() ? ops::add(L.total, wv) : wv;
  }
  return L;
}

}  // namespace diva::model
