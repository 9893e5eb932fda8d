#include "data/compare.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "nn/error.h"

namespace diva::data {

using namespace model;
namespace {

constexpr double kDeg = 180.0 / 3.14159265358979323846;

double angle_deg(const Vec3& a, const Vec3& b) {
  const double n = a.norm() * b.norm();
  if (n < 1e-12) return 0;
  return std::acos(std::clamp(a.dot(b) / n, -1.0, 1.0)) * kDeg;
}

double horizontal(const Vec3& v) { return std::hypot(v.x(), v.z()); }

}  // namespace

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  const double r = std::clamp(p, 0.0, 100.0) / 100.0 * double(v.size() - 1);
  const size_t i = size_t(std::floor(r));
  const double w = r - double(i);
  return i + 1 < v.size() ? (1 - w) * v[i] + w * v[i + 1] : v[i];
}

double wasserstein1(std::vector<double> a, std::vector<double> b) {
  DIVA_CHECK(!a.empty() && !b.empty(), "wasserstein1: an empty sample");
  std::sort(a.begin(), a.end());
  std::sort(b.begin(), b.end());
  // The quantile functions on a common grid of K levels (exact when K is a multiple of both sizes).
  const size_t K = std::max<size_t>(std::max(a.size(), b.size()), 1000);
  double sum = 0;
  for (size_t k = 0; k < K; ++k) {
    const double u = (double(k) + 0.5) / double(K);
    sum += std::abs(a[std::min(a.size() - 1, size_t(u * double(a.size())))] -
                    b[std::min(b.size() - 1, size_t(u * double(b.size())))]);
  }
  return sum / double(K);
}

DatasetStats dataset_stats(const std::vector<const Clip*>& clips) {
  DatasetStats st;
  auto add = [&](const char* name, const char* unit) -> std::vector<double>& {
    st.quantities.push_back({name, unit, {}});
    return st.quantities.back().samples;
  };
  // Reserve the fixed order first; references stay valid after all push_backs.
  for (const auto& [n, u] : std::vector<std::pair<const char*, const char*>>{
           {"pelvis_speed", "m/s"}, {"head_speed", "m/s"}, {"acc_rms_head", "m/s^2"},
           {"acc_rms_left_hand", "m/s^2"}, {"acc_rms_right_hand", "m/s^2"}, {"step_frequency", "steps/s"},
           {"knee", "deg"}, {"elbow", "deg"}, {"hip", "deg"}, {"shoulder", "deg"}, {"trunk_lean", "deg"},
           {"contact_ratio", "-"}})
    add(n, u);
  auto q = [&](int i) -> std::vector<double>& { return st.quantities[size_t(i)].samples; };
  for (const Clip* cp : clips) {
    const Clip& c = *cp;
    ++st.clips;
    st.seconds += clip_duration(c);
    const int64_t T = c.frames;
    const int64_t h = std::max<int64_t>(1, std::llround(0.05 * c.fps));  // +-0.05 s
    for (int64_t t = h; t + h < T; ++t) {
      const double dt = double(2 * h) / c.fps;
      q(0).push_back(horizontal(c.pos(t + h, Pelvis) - c.pos(t - h, Pelvis)) / dt);
      q(1).push_back(horizontal(c.pos(t + h, Head) - c.pos(t - h, Head)) / dt);
    }
    const int64_t w1 = std::max<int64_t>(1, std::llround(c.fps));  // 1 s windows
    for (int k = 0; k < 3; ++k) {
      const int s = c.sensor_index(std::string(tracker_names()[size_t(k)]));
      if (s < 0) continue;
      for (int64_t a = 0; a + w1 <= T; a += w1) {
        double sum = 0;
        for (int64_t t = a; t < a + w1; ++t) sum += c.acc(t, s).squaredNorm();
        q(2 + k).push_back(std::sqrt(sum / double(w1)));
      }
    }
    const int64_t w2 = 2 * w1;
    for (int64_t a = 0; a + w2 <= T; a += w2) {
      const double speed = horizontal(c.pos(a + w2 - 1, Pelvis) - c.pos(a, Pelvis)) / (double(w2 - 1) / c.fps);
      if (speed < 0.3) continue;
      int onsets = 0;
      for (int64_t t = std::max<int64_t>(a, 1); t < a + w2; ++t)
        for (int f = 0; f < 2; ++f) onsets += c.contacts[size_t(t) * 2 + f] && !c.contacts[size_t(t - 1) * 2 + f];
      q(5).push_back(double(onsets) / (double(w2) / c.fps));
    }
    for (int64_t t = 0; t < T; ++t) {
      for (int side = 0; side < 2; ++side) {
        const int ul = side ? LeftUpperLeg : RightUpperLeg, ua = side ? LeftUpperArm : RightUpperArm;
        // Joint centres are the segment origins: knee = LowerLeg, ankle = Foot, elbow = ForeArm.
        q(6).push_back(180.0 - angle_deg(c.pos(t, ul + 1) - c.pos(t, ul), c.pos(t, ul + 2) - c.pos(t, ul + 1)));
        q(7).push_back(180.0 - angle_deg(c.pos(t, ua + 1) - c.pos(t, ua), c.pos(t, ua + 2) - c.pos(t, ua + 1)));
        const Vec3 trunk = c.pos(t, Neck) - c.pos(t, Pelvis);
        q(8).push_back(angle_deg(trunk, c.pos(t, ul + 1) - c.pos(t, ul)));
        q(9).push_back(angle_deg(-trunk, c.pos(t, ua + 1) - c.pos(t, ua)));
      }
      q(10).push_back(angle_deg(c.pos(t, Neck) - c.pos(t, Pelvis), Vec3::UnitY()));
    }
    for (int64_t a = 0; a + w1 <= T; a += w1) {
      double in = 0;
      for (int64_t t = a; t < a + w1; ++t) in += c.contacts[size_t(t) * 2] + c.contacts[size_t(t) * 2 + 1];
      q(11).push_back(in / double(2 * w1));
    }
  }
  return st;
}

Comparison compare_datasets(const DatasetStats& a, const DatasetStats& b) {
  DIVA_CHECK(a.quantities.size() == b.quantities.size(), "compare_datasets: different quantities");
  Comparison c;
  int n = 0;
  for (size_t i = 0; i < a.quantities.size(); ++i) {
    const auto& qa = a.quantities[i];
    const auto& qb = b.quantities[i];
    ComparisonRow r;
    r.name = qa.name, r.unit = qa.unit;
    const double ps[3] = {5, 50, 95};
    for (int k = 0; k < 3; ++k) r.a[k] = percentile(qa.samples, ps[k]), r.b[k] = percentile(qb.samples, ps[k]);
    r.empty = qa.samples.empty() || qb.samples.empty();
    if (!r.empty) {
      r.w1 = wasserstein1(qa.samples, qb.samples);
      double m = 0, m2 = 0;
      for (const auto* v : {&qa.samples, &qb.samples})
        for (double x : *v) m += x, m2 += x * x;
      const double cnt = double(qa.samples.size() + qb.samples.size());
      const double sd = std::sqrt(std::max(m2 / cnt - (m / cnt) * (m / cnt), 0.0));
      r.w1_rel = sd > 1e-12 ? r.w1 / sd : 0.0;
      c.mean_w1_rel += r.w1_rel;
      ++n;
    }
    c.rows.push_back(r);
  }
  if (n) c.mean_w1_rel /= n;
  return c;
}

std::string format_comparison(const Comparison& c, const std::string& na, const std::string& nb, const DatasetStats& a,
                              const DatasetStats& b) {
  std::ostringstream o;
  char buf[256];
  std::snprintf(buf, sizeof buf, "A: %s (%d clips, %.1f min)\nB: %s (%d clips, %.1f min)\n", na.c_str(), a.clips,
                a.seconds / 60, nb.c_str(), b.clips, b.seconds / 60);
  o << buf;
  std::snprintf(buf, sizeof buf, "%-20s %-8s %26s %26s %9s %7s\n", "quantity", "unit", "A: p5 / p50 / p95",
                "B: p5 / p50 / p95", "W1", "W1/sd");
  o << buf;
  for (const ComparisonRow& r : c.rows) {
    if (r.empty) {
      std::snprintf(buf, sizeof buf, "%-20s %-8s %26s %26s %9s %7s\n", r.name.c_str(), r.unit.c_str(),
                    std::isnan(r.a[1]) ? "(no sample)" : "", std::isnan(r.b[1]) ? "(no sample)" : "", "-", "-");
    } else {
      char sa[40], sb[40];
      std::snprintf(sa, sizeof sa, "%7.2f / %7.2f / %7.2f", r.a[0], r.a[1], r.a[2]);
      std::snprintf(sb, sizeof sb, "%7.2f / %7.2f / %7.2f", r.b[0], r.b[1], r.b[2]);
      std::snprintf(buf, sizeof buf, "%-20s %-8s %26s %26s %9.3f %7.2f\n", r.name.c_str(), r.unit.c_str(), sa, sb, r.w1,
                    r.w1_rel);
    }
    o << buf;
  }
  std::snprintf(buf, sizeof buf, "mean W1/sd over the quantities: %.2f (0: the same distributions)\n", c.mean_w1_rel);
  o << buf;
  return o.str();
}

}  // namespace diva::data
