#include "data/gait_quality.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "model/rotation.h"

namespace diva::data {

using namespace model;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = 180.0 / kPi;

double wrap(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}

// Centered moving average over `w` frames (edges use what exists).
std::vector<double> moving_average(const std::vector<double>& x, int64_t w) {
  const int64_t n = int64_t(x.size());
  std::vector<double> pre(size_t(n) + 1, 0.0), out(size_t(n), 0.0);
  for (int64_t i = 0; i < n; ++i) pre[size_t(i) + 1] = pre[size_t(i)] + x[size_t(i)];
  for (int64_t i = 0; i < n; ++i) {
    const int64_t a = std::max<int64_t>(0, i - w / 2), b = std::min<int64_t>(n, i + w / 2 + 1);
    out[size_t(i)] = (pre[size_t(b)] - pre[size_t(a)]) / double(b - a);
  }
  return out;
}
std::vector<double> high_pass(const std::vector<double>& x, int64_t w) {
  const auto lo = moving_average(x, w);
  std::vector<double> out(x.size());
  for (size_t i = 0; i < x.size(); ++i) out[i] = x[i] - lo[i];
  return out;
}
double stddev(const std::vector<double>& x) {
  if (x.size() < 2) return 0;
  double m = 0, v = 0;
  for (double a : x) m += a;
  m /= double(x.size());
  for (double a : x) v += (a - m) * (a - m);
  return std::sqrt(v / double(x.size()));
}
double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  const size_t n = a.size();
  double ma = 0, mb = 0;
  for (size_t i = 0; i < n; ++i) ma += a[i], mb += b[i];
  ma /= double(n), mb /= double(n);
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < n; ++i) {
    sab += (a[i] - ma) * (b[i] - mb), saa += (a[i] - ma) * (a[i] - ma), sbb += (b[i] - mb) * (b[i] - mb);
  }
  return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
}

// A run of frames of one category, trimmed by 0.5 s at both ends (the crossfades).
struct Segment {
  int64_t a, b;  // [a, b)
  std::string cat;
};
std::vector<Segment> segments(const Clip& c) {
  std::vector<Segment> out;
  const int64_t trim = int64_t(std::lround(0.5 * c.fps));
  for (int64_t t = 0; t < c.frames;) {
    int64_t u = t;
    while (u < c.frames && c.category[size_t(u)] == c.category[size_t(t)]) ++u;
    const int32_t k = c.category[size_t(t)];
    const std::string name = k >= 0 && size_t(k) < c.category_names.size() ? c.category_names[size_t(k)] : "";
    if (u - t - 2 * trim >= int64_t(std::lround(1.5 * c.fps))) out.push_back({t + trim, u - trim, name});
    t = u;
  }
  return out;
}

const std::set<std::string>& locomotion() {
  static const std::set<std::string> s = {"walk", "jog", "run", "walk_backward", "side_step", "pace_change",
                                          "crouch_walk"};
  return s;
}

// The pelvis heading frame at a frame: forward and left on the ground.
void heading(const Clip& c, int64_t t, Vec3& fwd, Vec3& left) {
  fwd = yaw_forward(yaw_of(c.rot(t, Pelvis)));
  left = Vec3(fwd.z(), 0, -fwd.x());
}

struct Accum {
  double sum = 0, worst = 0;
  int64_t n = 0;
  bool worst_is_max = true;
  std::string where;  // the worst segment: clip, category, first frame
  void add(double v, const Clip& c, const Segment& sg) {
    if (n == 0 || (worst_is_max ? v > worst : v < worst))
      worst = v, where = c.name + " " + sg.cat + " from frame " + std::to_string(sg.a);
    sum += v, ++n;
  }
  double mean() const { return n ? sum / double(n) : 0.0; }
};

}  // namespace

std::vector<GaitCheck> gait_quality(const std::vector<const Clip*>& clips) {
  Accum anti, sway;
  sway.worst_is_max = false;
  int64_t strikes = 0, strikes_ok = 0;
  double kick_ss = 0, idle_ss = 0;
  int64_t kick_n = 0, idle_n = 0;
  std::vector<double> walk_yaw;
  double max_yaw_rate = 0;
  int64_t yaw_rate_n = 0;
  double jump_peak = 0;
  int64_t jump_n = 0;
  double peak[3] = {0, 0, 0};
  int64_t peak_n[3] = {0, 0, 0};
  std::string peak_cat[3];  // the category of each tracker's peak

  for (const Clip* cp : clips) {
    const Clip& c = *cp;
    const int64_t T = c.frames;
    if (T < 3) continue;
    const int64_t sec = std::max<int64_t>(3, std::lround(c.fps));
    const int hs = c.sensor_index("Head");
    // The head's free acceleration high-passed (minus a 5-frame average at 60 Hz, as
    // clip_quality's strike measure): what remains is the strike transients.
    std::vector<Vec3> head_hp;
    if (hs >= 0) {
      const int64_t box = std::max<int64_t>(3, std::lround(5 * c.fps / 60.0) | 1);
      std::vector<double> ax[3];
      for (int d = 0; d < 3; ++d) {
        ax[d].resize(size_t(T));
        for (int64_t t = 0; t < T; ++t) ax[d][size_t(t)] = c.acc(t, hs)[d];
        ax[d] = high_pass(ax[d], box);
      }
      head_hp.resize(size_t(T));
      for (int64_t t = 0; t < T; ++t) head_hp[size_t(t)] = Vec3(ax[0][size_t(t)], ax[1][size_t(t)], ax[2][size_t(t)]);
    }
    for (const Segment& sg : segments(c)) {
      const int64_t n = sg.b - sg.a;
      Vec3 f, l;
      if (locomotion().count(sg.cat)) {
        // Arm/leg anti-phase: L-R wrist vs L-R ankle forward displacement, high-passed over
        // 1 s (removes slow gestures and turns, keeps the stride).
        const size_t ns = static_cast<size_t>(n);
        std::vector<double> hand(ns), foot(ns), stance(ns);
        for (int64_t t = sg.a; t < sg.b; ++t) {
          heading(c, t, f, l);
          hand[size_t(t - sg.a)] = (c.pos(t, LeftHand) - c.pos(t, RightHand)).dot(f);
          foot[size_t(t - sg.a)] = (c.pos(t, LeftFoot) - c.pos(t, RightFoot)).dot(f);
          stance[size_t(t - sg.a)] = double(c.contacts[size_t(t) * 2]) - double(c.contacts[size_t(t) * 2 + 1]);
        }
        hand = high_pass(hand, sec), foot = high_pass(foot, sec);
        // Steps forward or backward (not side steps or stepping in place): feet 5 cm apart.
        // Side steps move the pelvis toward the leading foot whichever foot is down, so the
        // sway check also needs forward or backward steps.
        const bool stepping = stddev(foot) > 0.05;
        if (stepping) anti.add(correlation(hand, foot), c, sg);
        // Pelvis sway: lateral pelvis offset (from its 1 s average) vs stance side.
        std::vector<double> lat_hp(ns);
        {
          // High-pass the world position before projecting, so a turn is no sway.
          std::vector<double> px(ns), pz(ns);
          for (int64_t t = sg.a; t < sg.b; ++t) px[size_t(t - sg.a)] = c.pos(t, Pelvis).x(), pz[size_t(t - sg.a)] = c.pos(t, Pelvis).z();
          px = high_pass(px, sec), pz = high_pass(pz, sec);
          for (int64_t t = sg.a; t < sg.b; ++t) {
            heading(c, t, f, l);
            lat_hp[size_t(t - sg.a)] = px[size_t(t - sg.a)] * l.x() + pz[size_t(t - sg.a)] * l.z();
          }
        }
        if (stepping && stddev(stance) > 0.3) sway.add(correlation(lat_hp, stance), c, sg);
        // Strike transients: the head's high-passed acceleration right after a single-foot
        // strike, its lateral sign against the striking side.
        if (hs >= 0)
          for (int64_t t = std::max<int64_t>(sg.a, 1); t < sg.b; ++t)
            for (int ft = 0; ft < 2; ++ft) {
              const bool rise = c.contacts[size_t(t) * 2 + ft] && !c.contacts[size_t(t - 1) * 2 + ft];
              const bool other = c.contacts[size_t(t) * 2 + 1 - ft] && !c.contacts[size_t(t - 1) * 2 + 1 - ft];
              if (!rise || other) continue;
              // The jolt's lateral part, signed by its vertical part (a heel strike jolts
              // the head up): the lateral-vertical covariance over the strike's frames.
              heading(c, t, f, l);
              double side = 0;
              for (int64_t u = std::max<int64_t>(0, t - 1); u <= std::min<int64_t>(T - 1, t + 3); ++u)
                side += head_hp[size_t(u)].dot(l) * head_hp[size_t(u)].y();
              ++strikes;
              if ((ft == 0 && side > 0) || (ft == 1 && side < 0)) ++strikes_ok;
            }
      }
      // Upper-body motion: wrists relative to the pelvis, in its heading frame.
      const bool kick = sg.cat == "kick" || sg.cat == "knee_lift", idle = sg.cat == "idle";
      if (kick || idle)
        for (int64_t t = sg.a; t + 1 < sg.b; ++t) {
          const Mat3 R0 = rot_y(yaw_of(c.rot(t, Pelvis))), R1 = rot_y(yaw_of(c.rot(t + 1, Pelvis)));
          for (int w : {LeftHand, RightHand}) {
            const Vec3 r0 = R0.transpose() * (c.pos(t, w) - c.pos(t, Pelvis));
            const Vec3 r1 = R1.transpose() * (c.pos(t + 1, w) - c.pos(t + 1, Pelvis));
            const double v2 = (r1 - r0).squaredNorm() * c.fps * c.fps;
            if (kick) kick_ss += v2, ++kick_n;
            else idle_ss += v2, ++idle_n;
          }
        }
      if (sg.cat == "walk")
        for (int64_t t = sg.a; t < sg.b; ++t)
          walk_yaw.push_back(std::abs(wrap(yaw_of(c.rot(t, Head)) - yaw_of(c.rot(t, Pelvis)))) * kDeg);
      if (sg.cat == "jump" && hs >= 0)
        for (int64_t t = sg.a; t < sg.b; ++t) jump_peak = std::max(jump_peak, c.acc(t, hs).norm()), ++jump_n;
    }
    for (int64_t t = 1; t + 1 < T; ++t) {
      const double d = wrap(yaw_of(c.rot(t + 1, Head)) - yaw_of(c.rot(t - 1, Head)));
      max_yaw_rate = std::max(max_yaw_rate, std::abs(d) * c.fps / 2 * kDeg), ++yaw_rate_n;
    }
    for (int k = 0; k < 3; ++k) {
      const int s = c.sensor_index(std::string(tracker_names()[k]));
      if (s < 0) continue;
      for (int64_t t = 0; t < T; ++t, ++peak_n[k]) {
        const double a = c.acc(t, s).norm();
        if (a <= peak[k]) continue;
        peak[k] = a;
        const int32_t cat = c.category[size_t(t)];
        peak_cat[k] = cat >= 0 && size_t(cat) < c.category_names.size() ? c.category_names[size_t(cat)] : "?";
      }
    }
  }

  std::vector<GaitCheck> out;
  auto add = [&](const char* name, const std::string& what, double v, double thr, bool at_most, int64_t n) {
    GaitCheck g;
    g.name = name, g.what = what, g.value = v, g.threshold = thr, g.at_most = at_most, g.count = n;
    out.push_back(g);
  };
  add("arm_leg_antiphase_mean",
      "mean over locomotion segments of corr(L-R wrist, L-R ankle forward offset), 1 s high-pass", anti.mean(),
      -0.5, true, anti.n);
  add("arm_leg_antiphase_worst", "largest (least contralateral) segment's correlation of the same (" + anti.where + ")", anti.worst, -0.2,
      true, anti.n);
  add("sway_stance_mean", "mean over forward/backward locomotion segments of corr(pelvis lateral offset, stance side L=+1 R=-1)",
      sway.mean(), 0.4, false, sway.n);
  add("sway_stance_worst", "smallest segment's correlation of the same (" + sway.where + ")", sway.worst, 0.1, false, sway.n);
  add("strike_lateral_side",
      "fraction of single-foot locomotion strikes whose head transient points laterally toward the striking foot",
      strikes ? double(strikes_ok) / double(strikes) : 0.0, 0.8, false, strikes);
  const double idle_rms = idle_n ? std::sqrt(idle_ss / double(idle_n)) : 0.0;
  char buf[64];
  std::snprintf(buf, sizeof buf, " (idle %.3f)", idle_rms);
  add("kick_counter_motion",
      std::string("RMS speed (m/s) of the wrists relative to the pelvis in kicks and knee lifts") + (idle_n ? buf : ""),
      kick_n ? std::sqrt(kick_ss / double(kick_n)) : 0.0, 0.25, false, kick_n);
  double p95 = 0;
  if (!walk_yaw.empty()) {
    std::sort(walk_yaw.begin(), walk_yaw.end());
    p95 = walk_yaw[size_t(std::floor(0.95 * double(walk_yaw.size() - 1)))];
  }
  add("head_yaw_walk_p95", "95th percentile of |head yaw - pelvis yaw| (deg) over walk frames", p95, 40.0, false,
      int64_t(walk_yaw.size()));
  add("head_yaw_rate_max", "largest head yaw rate (deg/s), all frames", max_yaw_rate, 600.0, true, yaw_rate_n);
  add("jump_head_acc_peak", "peak head free acceleration (m/s^2) in jumps", jump_peak, 40.0, true, jump_n);
  add("jump_head_acc_min", "the same peak, at least a real flight and landing (m/s^2)", jump_peak, 10.0, false, jump_n);
  add("head_acc_peak", "peak head free acceleration (m/s^2), all frames (in " + peak_cat[0] + ")", peak[0], 60.0, true,
      peak_n[0]);
  const int hand = peak[1] >= peak[2] ? 1 : 2;
  add("hand_acc_peak", "peak wrist free acceleration (m/s^2), all frames (in " + peak_cat[hand] + ")", peak[hand], 120.0,
      true, peak_n[1] + peak_n[2]);
  return out;
}

bool gait_quality_passes(const std::vector<GaitCheck>& checks) {
  for (const auto& g : checks)
    if (!g.pass()) return false;
  return true;
}

std::string format_gait_quality(const std::vector<GaitCheck>& checks) {
  std::ostringstream o;
  char line[512];
  std::snprintf(line, sizeof line, "%-24s %10s %12s %8s  %s\n", "check", "value", "threshold", "n", "result");
  o << line;
  for (const auto& g : checks) {
    std::snprintf(line, sizeof line, "%-24s %10.3f %3s %8.3f %8lld  %-4s  %s\n", g.name.c_str(), g.value,
                  g.at_most ? "<=" : ">=", g.threshold, static_cast<long long>(g.count),
                  !g.applies() ? "n/a" : g.pass() ? "PASS" : "FAIL", g.what.c_str());
    o << line;
  }
  return o.str();
}

}  // namespace diva::data
