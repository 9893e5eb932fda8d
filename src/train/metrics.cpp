#include "train/metrics.h"

#include <cmath>
#include <cstdio>

namespace diva::train {

using model::kNumSegments;
using model::kNumUpper;

std::vector<std::pair<std::string, double>> Metrics::named() const {
  return {{"MPPE", mppe},   {"MPRE", mpre},   {"MJPE", mjpe},   {"MJRE", mjre},
          {"ContAcc", contact_acc}, {"ContPrior", contact_prior}, {"MUJPE", mujpe}, {"MUJRE", mujre}, {"MLJPE", mljpe},
          {"MLJRE", mljre}, {"MPJVE", mpjve}, {"Jitter", jitter}, {"JitterGT", jitter_gt}};
}

std::string format_metric(double v) {
  if (!std::isfinite(v)) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f", v);
  return buf;
}

std::string format_number(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

void MetricAccumulator::begin_sequence(int seq) { hist_.erase(seq); }

void MetricAccumulator::Sums::finish(Metrics& m) const {
  const double f = double(std::max<int64_t>(frames, 1));
  m.frames = frames;
  m.mppe = pel_p / f;
  m.mpre = pel_r / f;
  m.mjpe = j_p / (f * (kNumSegments - 1));
  m.mjre = j_r / (f * (kNumSegments - 1));
  m.mujpe = u_p / (f * (kNumUpper - 1));
  m.mujre = u_r / (f * (kNumUpper - 1));
  m.mljpe = l_p / (f * model::kNumLower);
  m.mljre = l_r / (f * model::kNumLower);
  m.contact_acc = contact_n > 0 ? 100.0 * contact_ok / contact_n : NAN;  // no contacts predicted
  m.contact_prior = prior_n > 0 ? 100.0 * prior_ok / prior_n : NAN;      // no labels given
  m.mpjve = vel_n ? vel / double(vel_n * kNumSegments) : 0.0;
  m.jitter = jit_n ? jit / double(jit_n * kNumSegments) : 0.0;
  m.jitter_gt = jit_n ? jit_gt / double(jit_n * kNumSegments) : 0.0;
}

void MetricAccumulator::add_to(Sums& s, const model::Pose& pred, const model::Pose& gt, const float* cp,
                               const float* cg) {
  constexpr double kCm = 100.0, kDeg = 180.0 / M_PI;
  ++s.frames;
  for (int j = 0; j < kNumSegments; ++j) {
    const double pe = (pred.pos[size_t(j)] - gt.pos[size_t(j)]).norm() * kCm;
    const double re = model::rotation_angle_between(pred.rot[size_t(j)], gt.rot[size_t(j)]) * kDeg;
    if (j == model::Pelvis) {
      s.pel_p += pe;
      s.pel_r += re;
      continue;
    }
    s.j_p += pe;
    s.j_r += re;
    if (j < kNumUpper) {
      s.u_p += pe;
      s.u_r += re;
    } else {
      s.l_p += pe;
      s.l_r += re;
    }
  }
  if (cp && cg)
    for (int k = 0; k < 2; ++k) {
      s.contact_ok += ((cp[k] > 0.5f) == (cg[k] > 0.5f)) ? 1.0 : 0.0;
      s.contact_n += 1.0;
    }
  if (cg)
    for (int k = 0; k < 2; ++k) {  // "always in contact"
      s.prior_ok += cg[k] > 0.5f ? 1.0 : 0.0;
      s.prior_n += 1.0;
    }
}

void MetricAccumulator::add(const model::Pose& pred, const model::Pose& gt, const float* cp, const float* cg,
                            int category, int seq) {
  add_to(all_, pred, gt, cp, cg);
  Sums* cs = category >= 0 ? &cat_[category] : nullptr;
  if (cs) add_to(*cs, pred, gt, cp, cg);
  for (int j = 0; j < kNumSegments; ++j) {
    seg_p_[size_t(j)] += (pred.pos[size_t(j)] - gt.pos[size_t(j)]).norm() * 100.0;
    seg_r_[size_t(j)] += model::rotation_angle_between(pred.rot[size_t(j)], gt.rot[size_t(j)]) * 180.0 / M_PI;
  }
  History& h = hist_[seq];
  h.pred.push_back(pred.pos);
  h.gt.push_back(gt.pos);
  if (h.pred.size() > 4) {
    h.pred.erase(h.pred.begin());
    h.gt.erase(h.gt.begin());
  }
  const std::vector<model::Positions>& hist_pred_ = h.pred;
  const std::vector<model::Positions>& hist_gt_ = h.gt;
  const size_t n = hist_pred_.size();
  auto for_sums = [&](auto&& f) {
    f(all_);
    if (cs) f(*cs);
  };
  if (n >= 2) {
    double v = 0;
    for (int j = 0; j < kNumSegments; ++j) {
      const model::Vec3 vp = (hist_pred_[n - 1][size_t(j)] - hist_pred_[n - 2][size_t(j)]) * fps_;
      const model::Vec3 vg = (hist_gt_[n - 1][size_t(j)] - hist_gt_[n - 2][size_t(j)]) * fps_;
      v += (vp - vg).norm() * 100.0;
    }
    for_sums([&](Sums& s) {
      s.vel += v;
      ++s.vel_n;
    });
  }
  if (n >= 4) {
    double jp = 0, jg = 0;
    const double f3 = fps_ * fps_ * fps_ / 100.0;  // 10^2 m/s^3
    for (int j = 0; j < kNumSegments; ++j) {
      // The third difference as differences of differences: exactly zero for a joint that
      // holds still (p - 3p + 3p - p is not, in floating point).
      auto jerk = [&](const std::vector<model::Positions>& h) {
        const model::Vec3 d1 = h[n - 1][size_t(j)] - h[n - 2][size_t(j)], d2 = h[n - 2][size_t(j)] - h[n - 3][size_t(j)],
                          d3 = h[n - 3][size_t(j)] - h[n - 4][size_t(j)];
        return ((d1 - d2) - (d2 - d3)).norm() * f3;
      };
      jp += jerk(hist_pred_);
      jg += jerk(hist_gt_);
    }
    for_sums([&](Sums& s) {
      s.jit += jp;
      s.jit_gt += jg;
      ++s.jit_n;
    });
  }
}

Metrics MetricAccumulator::result() const {
  Metrics m;
  all_.finish(m);
  return m;
}

std::map<int, Metrics> MetricAccumulator::by_category() const {
  std::map<int, Metrics> out;
  for (const auto& [c, s] : cat_) s.finish(out[c]);
  return out;
}

std::vector<std::pair<double, double>> MetricAccumulator::by_segment() const {
  std::vector<std::pair<double, double>> out;
  const double f = double(std::max<int64_t>(all_.frames, 1));
  for (int j = 0; j < kNumSegments; ++j) out.emplace_back(seg_p_[size_t(j)] / f, seg_r_[size_t(j)] / f);
  return out;
}

}  // namespace diva::train
