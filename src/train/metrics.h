#pragma once
// The paper's evaluation metrics (§4; docs/METRICS.md defines each exactly). Positions in
// cm, rotations in degrees, velocities in cm/s, jitter in 10^2 m/s^3 (AvatarPoser's unit).
//   MPPE / MPRE     pelvis position / rotation error
//   MJPE / MJRE     the 22 other segments
//   MUJPE / MUJRE   upper body without the pelvis (14 segments: L5 .. LeftHand)
//   MLJPE / MLJRE   lower body (8 segments)
//   contact_acc     % of (frame, foot) where (p > 0.5) equals the label; NaN when no
//                   contacts were predicted (mean pose, the baselines)
//   contact_prior   the same for the trivial prior "always in contact" (% of (frame, foot)
//                   labelled in contact): the floor a contact accuracy must beat; NaN when
//                   no labels were given
//   MPJVE           all 23 segments, |v_pred - v_gt| with v = finite difference x fps
//   jitter          all 23 segments, mean |third difference| x fps^3 of the prediction
//                   (jitter_gt: the same of the ground truth, for reference)
// Errors are averaged over every (frame, segment) pair of a set, then over nothing else:
// a clip with more frames weighs more, as in the paper's per-frame tables.
#include <map>
#include <string>
#include <vector>

#include "model/reconstruct.h"

namespace diva::train {

// A metric value as printed in tables and logs: "%.2f", or "-" when it is undefined
// (NaN: contact accuracy of a model that predicts no contacts).
std::string format_metric(double v);
// v through one printf conversion (f: e.g. "%.4f"), for log lines.
std::string format_number(const char* f, double v);

struct Metrics {
  double mppe = 0, mpre = 0, mjpe = 0, mjre = 0, mujpe = 0, mujre = 0, mljpe = 0, mljre = 0;
  double contact_acc = 0, contact_prior = 0, mpjve = 0, jitter = 0, jitter_gt = 0;
  int64_t frames = 0;
  // (name, value) in table order.
  std::vector<std::pair<std::string, double>> named() const;
};

// Accumulates per-frame errors overall, per category and per segment. Velocity and jitter
// need the frames before: each sequence (clip) keeps its own history, so frames of several
// clips may arrive interleaved.
class MetricAccumulator {
 public:
  explicit MetricAccumulator(double fps) : fps_(fps) {}
  // Starts sequence `seq` afresh: its velocity/jitter history is cleared.
  void begin_sequence(int seq = 0);
  // contact_pred: 2 probabilities, contact_gt: 2 labels (either may be null); category < 0:
  // none; seq: the sequence the frame belongs to, frames of a sequence in time order.
  void add(const model::Pose& pred, const model::Pose& gt, const float* contact_pred, const float* contact_gt,
           int category = -1, int seq = 0);
  Metrics result() const;
  std::map<int, Metrics> by_category() const;
  // Mean position (cm) and rotation (deg) error of each segment.
  std::vector<std::pair<double, double>> by_segment() const;

 private:
  struct Sums {
    double pel_p = 0, pel_r = 0, j_p = 0, j_r = 0, u_p = 0, u_r = 0, l_p = 0, l_r = 0;
    double contact_ok = 0, contact_n = 0, prior_ok = 0, prior_n = 0, vel = 0, jit = 0, jit_gt = 0;
    int64_t frames = 0, vel_n = 0, jit_n = 0;
    void finish(Metrics& m) const;
  };
  void add_to(Sums& s, const model::Pose& pred, const model::Pose& gt, const float* cp, const float* cg);
  double fps_;
  Sums all_;
  std::map<int, Sums> cat_;
  std::vector<double> seg_p_ = std::vector<double>(model::kNumSegments, 0.0);
  std::vector<double> seg_r_ = std::vector<double>(model::kNumSegments, 0.0);
  struct History {
    std::vector<model::Positions> pred, gt;  // the last four frames
  };
  std::map<int, History> hist_;
};

}  // namespace diva::train
