#include "data/synth.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <type_traits>

#include <omp.h>
#include <unistd.h>

#include "nn/error.h"
#include "nn/hdf5.h"

namespace diva::data {

using namespace model;
namespace {
constexpr int J = kNumSegments;
constexpr double kPi = 3.14159265358979323846;
double smooth(double x) {  // smoothstep on [0, 1], clamped
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}
// 1 inside [a, b], 0 outside, with smooth ramps of width r.
double window(double t, double a, double b, double r) {
  return smooth((t - a) / r) * (1.0 - smooth((t - b) / r));
}
double wrap_angle(double a) {
  while (a > kPi) a -= 2 * kPi;
  while (a < -kPi) a += 2 * kPi;
  return a;
}
}  // namespace

const std::vector<std::string>& category_names() {
  static const std::vector<std::string> n = {
      "idle", "look_around", "stretch_arms", "twist_torso", "lean_upper_body", "gestures",
      "walk", "jog", "run", "walk_backward", "side_step", "pace_change", "crouch_walk",
      "squat", "lunge", "kick", "knee_lift", "jumping_jack", "turn_in_place", "walk_in_place",
      "jump", "sit"};
  return n;
}

// ---------------------------------------------------------------------------------------
// Subjects

double sample_height_cm(nn::Rng& rng) {
  for (;;) {
    const double h = kMeanHeightCm + 8.98 * rng.normal();
    if (h >= 159.0 && h <= 192.0) return h;
  }
}

Subject make_subject(const std::string& id, double H, double leg, double arm, double shoulder,
                     double hip, double foot) {
  // Segment lengths as fractions of height (Drillis & Contini anthropometry), scaled by the
  // proportion factors. The spine absorbs the leg factor so the stature stays H exactly.
  Subject s;
  s.id = id, s.height = H, s.leg = leg, s.arm = arm, s.shoulder = shoulder, s.hip = hip, s.foot = foot;
  const double ankle = 0.039 * H, shin = 0.246 * H * leg, thigh = 0.245 * H * leg;
  const double pelvis_y = ankle + shin + thigh;
  const double neck_y = 0.82 * H, head_off = 0.06 * H;  // head top is 0.12 H above the head origin
  const double spine = neck_y - pelvis_y;
  const double upper = 0.186 * H * arm, fore = 0.146 * H * arm;
  const double half_shoulder = 0.12 * H * shoulder, half_hip = 0.052 * H * hip;
  s.ankle_height = ankle;
  s.heel_back = 0.045 * H / 1.74 * foot;
  s.toe_front = 0.215 * H / 1.74 * foot;
  Offsets& o = s.offsets;
  o.setZero();
  o.row(L5) << 0, 0.18 * spine, 0;
  o.row(L3) << 0, 0.20 * spine, 0;
  o.row(T12) << 0, 0.20 * spine, 0;
  o.row(T8) << 0, 0.22 * spine, 0;
  o.row(Neck) << 0, 0.20 * spine, 0;
  o.row(Head) << 0, head_off, 0;
  const double t8_y = pelvis_y + 0.80 * spine;
  const double sh_y = 0.818 * H - t8_y;  // shoulder joints at 0.818 H
  for (int side : {-1, 1}) {  // -1 right (our -X), +1 left
    const int sh = side < 0 ? RightShoulder : LeftShoulder;
    o.row(sh) << side * 0.02 * H, sh_y - 0.016 * H, 0.0;
    o.row(sh + 1) << side * (half_shoulder - 0.02 * H), 0.016 * H, 0.0;  // upper arm
    o.row(sh + 2) << side * upper, 0, 0;  // fore arm: the arms are horizontal in the T-pose (MVN v4)
    o.row(sh + 3) << side * fore, 0, 0;   // hand (wrist)
    const int ul = side < 0 ? RightUpperLeg : LeftUpperLeg;
    o.row(ul) << side * half_hip, 0, 0;
    o.row(ul + 1) << 0, -thigh, 0;  // lower leg (knee); exactly vertical, as the leg IK assumes
    o.row(ul + 2) << 0, -shin, 0;   // foot (ankle)
    o.row(ul + 3) << 0, -(ankle - 0.018 * H / 1.74), 0.145 * H / 1.74 * foot;  // toe (ball)
  }
  return s;
}

Subject sample_subject(const std::string& id, nn::Rng& rng) {
  const double H = sample_height_cm(rng) / 100.0;
  auto f = [&](double sd) { return std::clamp(1.0 + sd * rng.normal(), 1 - 3 * sd, 1 + 3 * sd); };
  const double leg = f(0.035), arm = f(0.035), shoulder = f(0.06), hip = f(0.06), foot = f(0.04);
  return make_subject(id, H, leg, arm, shoulder, hip, foot);
}

model::Offsets default_skeleton() { return make_subject("default", kMeanHeightCm / 100, 1, 1, 1, 1, 1).offsets; }

// ---------------------------------------------------------------------------------------
// Motion parameters. Everything continuous lives in Params so transitions are a crossfade.

namespace {

struct Arm {
  double flex = 0.05, abd = 0.08, twist = 0, elbow = 0.15;  // radians
};

struct Params {
  double v_fwd = 0, v_side = 0, yaw_rate = 0;  // path velocity in the body frame, m/s, rad/s
  double step_freq = 0;  // steps per second; < kMinStep means standing
  double duty = 0.62;    // stance fraction of one foot's cycle
  double lift = 0.08;    // swing clearance, m
  double impact = 3.0;   // heel-strike transient at the head, m/s^2
  double drop = 0, fwd = 0;  // pelvis lowered / moved forward from the feet, m
  double bounce = 0;         // pelvis vertical oscillation at the step rate, m
  double sway = 0.01;        // pelvis lateral sway, m
  double spine_pitch = 0, spine_roll = 0, spine_yaw = 0;  // total bend, rad (+pitch = forward)
  double head_yaw = 0, head_pitch = 0;
  double arm_swing = 0;  // rad, counter-phase with the legs
  double width = 1.0;    // stance width scale
  Arm left, right;
  double hip_rot = 0.12;  // pelvis yaw amplitude in gait, rad (the forward leg's hip leads)
  double arm_lag = 0;     // arm swing lag behind the legs, rad of stride
  double look = 0;        // how much the clip's gaze shifts (looking around) apply, 0..1
  double gait_dir = 1;    // -1 walking backward: the landing foot is behind, and arms and
                          // hips stay contralateral to the legs (crossfades pass through 0)
};
static_assert(std::is_standard_layout_v<Params> && sizeof(Params) % sizeof(double) == 0);
constexpr int kParamCount = int(sizeof(Params) / sizeof(double));
constexpr double kMinStep = 0.3;

Params blend(const Params& a, const Params& b, double w) {
  // Params is a plain aggregate of doubles: blend it field by field through a copy.
  double va[kParamCount], vb[kParamCount];
  std::memcpy(va, &a, sizeof a);
  std::memcpy(vb, &b, sizeof b);
  for (int i = 0; i < kParamCount; ++i) va[i] = (1 - w) * va[i] + w * vb[i];
  Params r;
  std::memcpy(&r, va, sizeof r);
  return r;
}

// A smooth pseudo-random signal in about [-1, 1]: three incommensurate sines.
struct Wiggle {
  double f[3], ph[3];
  Wiggle() = default;
  Wiggle(nn::Rng& rng, double lo_hz, double hi_hz) {
    for (int i = 0; i < 3; ++i) f[i] = rng.uniform(lo_hz, hi_hz), ph[i] = rng.uniform(0, 2 * kPi);
  }
  double operator()(double t) const {
    return (std::sin(2 * kPi * f[0] * t + ph[0]) + 0.6 * std::sin(2 * kPi * f[1] * t + ph[1]) +
            0.3 * std::sin(2 * kPi * f[2] * t + ph[2])) / 1.9;
  }
};

// A foot swing requested by an activity (kick, lunge, jump...), in the activity's time.
struct FootEvent {
  int feet = 1;  // bit 0 left, bit 1 right
  double t0 = 0, dur = 0.5;
  double lift = 0.08, reach = 0;  // clearance and extra forward excursion at mid-swing, m
  double land_side = 0, land_fwd = 0;  // landing offset from the home stance, body frame, m
  double pelvis_lift = 0;  // the pelvis rises with the feet (flight phase of a jump)
  double impact = 3.0;
  double pitch = 0.2;  // toe-off / heel-strike foot pitch amplitude, rad
};

struct Activity {
  Category cat;
  double duration;
  std::function<Params(double)> params;
  std::vector<FootEvent> events;
};

Params walk_params(double v, double freq, double duty, double lift, double bounce, double swing,
                   double impact) {
  Params p;
  p.v_fwd = v, p.step_freq = freq, p.duty = duty, p.lift = lift, p.bounce = bounce;
  // Knees stay flexed in gait (mid-stance flexion grows with speed), so straight-leg
  // reach only binds near double support.
  p.drop = 0.03 + 0.012 * std::abs(v);
  p.arm_swing = swing, p.impact = impact;
  // Lateral sway over the stance foot, 1.2-2.2 cm (times the subject's 0.7-1.5): widest in
  // slow walking, smaller when running.
  p.sway = 0.012 + 0.01 * std::clamp(duty - 0.35, 0.0, 0.3) / 0.3;
  return p;
}

// Free upper-body motion (Table 1 "with free upper-body motions"): drinking, waving,
// airplane arms, clapping all become smooth arm trajectories.
void free_upper(Params& p, double t, const Wiggle* w, double amount) {
  p.left.flex += amount * (0.8 + 0.8 * w[0](t));
  p.left.abd += amount * (0.4 + 0.4 * w[1](t));
  p.left.elbow += amount * (0.9 + 0.8 * w[2](t));
  p.right.flex += amount * (0.8 + 0.8 * w[3](t));
  p.right.abd += amount * (0.4 + 0.4 * w[4](t));
  p.right.elbow += amount * (0.9 + 0.8 * w[5](t));
  p.arm_swing *= 1 - 0.5 * amount;  // a gesturing arm still swings some with the gait
}

Activity make_activity(Category cat, nn::Rng& rng) {
  Activity a;
  a.cat = cat;
  a.duration = rng.uniform(5.0, 9.0);
  const double D = a.duration;
  Wiggle w[8];
  for (auto& x : w) x = Wiggle(rng, 0.15, 0.9);
  const bool free_arms = rng.bernoulli(0.35);
  const double turn = rng.uniform(0.1, 0.5) * (rng.bernoulli(0.5) ? 1 : -1);
  switch (cat) {
    case Category::Idle:
      a.params = [=](double t) {
        Params p;
        p.sway = 0.02, p.head_yaw = 0.2 * w[0](t), p.head_pitch = 0.1 * w[1](t);
        p.spine_roll = 0.05 * w[2](t), p.spine_pitch = 0.04 * w[3](t);
        p.left.flex = 0.1 * w[4](t), p.right.flex = 0.1 * w[5](t);
        return p;
      };
      break;
    case Category::LookAround:
      a.params = [=](double t) {
        Params p;
        p.head_yaw = 1.0 * w[0](t), p.head_pitch = 0.35 * w[1](t);
        p.spine_yaw = 0.35 * w[0](t), p.spine_roll = 0.05 * w[2](t);
        return p;
      };
      break;
    case Category::StretchArms:
      a.params = [=](double t) {
        Params p;
        const double s = 0.5 + 0.5 * w[0](t);
        p.left.flex = 2.6 * s * (0.6 + 0.4 * w[1](t)), p.right.flex = 2.6 * s * (0.6 + 0.4 * w[2](t));
        p.left.abd = 0.5 + 0.4 * w[3](t), p.right.abd = 0.5 + 0.4 * w[4](t);
        p.spine_roll = 0.2 * w[5](t), p.head_pitch = -0.2 * s, p.head_yaw = 0.4 * w[6](t);
        return p;
      };
      break;
    case Category::TwistTorso: {
      const bool hula = rng.bernoulli(0.4);
      const double f = rng.uniform(0.4, 0.9);
      a.params = [=](double t) {
        Params p;
        p.spine_yaw = (hula ? 0.15 : 0.7) * std::sin(2 * kPi * f * t);
        p.left.abd = p.right.abd = 0.6, p.left.elbow = p.right.elbow = 1.4;
        if (hula) {  // hula hoop: the pelvis circles over the feet
          p.sway = 0.0;
          p.fwd = 0.06 * std::cos(2 * kPi * 1.2 * t);
          p.spine_roll = 0.12 * std::sin(2 * kPi * 1.2 * t);
        }
        return p;
      };
      break;
    }
    case Category::LeanUpperBody: {
      const double depth = rng.uniform(0.6, 1.5);  // 1.5 rad reaches the toes
      const double side = rng.uniform(-0.35, 0.35), f = rng.uniform(0.15, 0.3);
      a.params = [=](double t) {
        Params p;
        const double s = 0.5 - 0.5 * std::cos(2 * kPi * f * t);
        p.spine_pitch = depth * s, p.spine_roll = side * std::sin(2 * kPi * f * 0.5 * t);
        p.fwd = -0.12 * s * depth;  // hips move back to balance
        p.left.flex = p.right.flex = 1.2 * s * depth / 1.5;
        return p;
      };
      break;
    }
    case Category::Gestures:
      a.params = [=](double t) {
        Params p;
        p.left.flex = 0.5 + 0.35 * w[0](t), p.left.elbow = 1.2 + 0.5 * w[1](t), p.left.abd = 0.2 + 0.15 * w[2](t);
        p.right.flex = 0.5 + 0.35 * w[3](t), p.right.elbow = 1.2 + 0.5 * w[4](t);
        p.right.abd = 0.2 + 0.15 * w[5](t), p.head_yaw = 0.3 * w[6](t), p.head_pitch = 0.1 * w[7](t);
        return p;
      };
      break;
    case Category::Walk:
    case Category::Jog:
    case Category::Run:
    case Category::CrouchWalk: {
      double v, f, duty, lift, bounce, swing, impact;
      if (cat == Category::Walk)
        v = rng.uniform(0.7, 1.6), f = 1.55 + 0.35 * v, duty = 0.62, lift = 0.07, bounce = 0.02, swing = 0.35, impact = 4.5;
      else if (cat == Category::Jog)
        v = rng.uniform(1.9, 2.7), f = 2.55 + 0.1 * v, duty = 0.42, lift = 0.11, bounce = 0.035, swing = 0.5, impact = 8;
      else if (cat == Category::Run)
        v = rng.uniform(2.8, 3.5), f = 2.8 + 0.08 * v, duty = 0.37, lift = 0.14, bounce = 0.045, swing = 0.6, impact = 11;
      else
        v = rng.uniform(0.4, 0.8), f = 1.5, duty = 0.66, lift = 0.07, bounce = 0.01, swing = 0.3, impact = 3.5;
      const bool crouch = cat == Category::CrouchWalk;
      const bool running = cat == Category::Jog || cat == Category::Run;
      a.params = [=](double t) {
        Params p = walk_params(v * (1 + 0.08 * w[0](t)), f, duty, lift, bounce, swing, impact);
        p.yaw_rate = turn * w[1](t) * 1.5;
        p.head_yaw = 0.15 * w[2](t);
        p.look = cat == Category::Walk ? 1.0 : 0.5;
        if (running) p.left.elbow = p.right.elbow = 1.4, p.spine_pitch = 0.12;
        if (crouch) p.drop = 0.28, p.spine_pitch = 0.5, p.left.flex = p.right.flex = 0.3;
        // Crouched or running, free arm motion is smaller and the gait swing stays.
        if (free_arms) free_upper(p, t, w + 2, crouch || running ? 0.4 : 0.8);
        return p;
      };
      break;
    }
    case Category::WalkBackward: {
      const double v = rng.uniform(0.5, 1.0);
      a.params = [=](double t) {
        Params p = walk_params(-v, 1.75, 0.64, 0.06, 0.015, 0.28, 3.5);
        p.gait_dir = -1;
        p.yaw_rate = 0.5 * turn * w[0](t), p.head_yaw = 0.3 * w[1](t), p.look = 0.4;
        if (free_arms) free_upper(p, t, w + 2, 0.4);
        return p;
      };
      break;
    }
    case Category::SideStep: {
      const double v = rng.uniform(0.4, 0.8), f = rng.uniform(0.12, 0.25);
      a.params = [=](double t) {
        Params p = walk_params(0, 1.7, 0.66, 0.06, 0.01, 0.05, 3.5);
        p.v_side = v * std::cos(2 * kPi * f * t), p.head_yaw = 0.3 * w[0](t), p.look = 0.5;
        p.width = 1.3;
        return p;
      };
      break;
    }
    case Category::PaceChange: {
      const double f = rng.uniform(0.12, 0.25);
      a.params = [=](double t) {
        // Walk -> jog -> walk: speed, cadence and duty all follow the pace.
        const double s = 0.5 - 0.5 * std::cos(2 * kPi * f * t);
        const double v = 0.9 + 1.7 * s;
        Params p = walk_params(v, 1.8 + 0.8 * s, 0.62 - 0.2 * s, 0.07 + 0.04 * s, 0.02 + 0.015 * s,
                               0.35 + 0.15 * s, 4.5 + 3.5 * s);
        p.left.elbow = p.right.elbow = 0.15 + 1.2 * s;
        p.yaw_rate = turn * w[0](t), p.look = 0.8;
        return p;
      };
      break;
    }
    case Category::Squat: {
      const double depth = rng.uniform(0.25, 0.42), f = rng.uniform(0.25, 0.4);
      a.params = [=](double t) {
        Params p;
        const double s = 0.5 - 0.5 * std::cos(2 * kPi * f * t);
        p.drop = depth * s, p.fwd = -0.18 * s, p.spine_pitch = 0.55 * s, p.width = 1.35;
        p.left.flex = p.right.flex = 1.4 * s;
        return p;
      };
      break;
    }
    case Category::Lunge: {
      const int foot = rng.bernoulli(0.5) ? 1 : 2;
      const double len = rng.uniform(0.5, 0.65);
      FootEvent out, back;
      out.feet = back.feet = foot;
      out.t0 = 1.0, out.dur = 0.6, out.land_fwd = len, out.lift = 0.06, out.impact = 4;
      back.t0 = D - 2.0, back.dur = 0.6, back.land_fwd = 0, back.lift = 0.06, back.impact = 2;
      a.events = {out, back};
      const double down0 = 1.7, down1 = D - 2.3;
      a.params = [=](double t) {
        Params p;
        const double s = window(t, down0, down1, 0.6);
        const double forward = window(t, 1.3, D - 1.5, 0.4);
        p.drop = 0.28 * s, p.fwd = 0.5 * len * forward, p.spine_pitch = 0.1 * s;
        p.left.abd = p.right.abd = 0.3 * s;
        return p;
      };
      break;
    }
    case Category::Kick:
    case Category::KneeLift: {
      const bool kick = cat == Category::Kick;
      double t = 0.8;
      int foot = rng.bernoulli(0.5) ? 1 : 2;
      while (t + 1.6 < D) {
        FootEvent e;
        e.feet = foot, e.t0 = t, e.dur = kick ? rng.uniform(0.6, 0.8) : rng.uniform(0.9, 1.2);
        e.lift = kick ? rng.uniform(0.25, 0.45) : rng.uniform(0.28, 0.4);
        e.reach = kick ? rng.uniform(0.35, 0.5) : 0.12;
        e.impact = kick ? 4 : 3, e.pitch = kick ? -0.4 : 0.3;
        a.events.push_back(e);
        t += e.dur + rng.uniform(0.5, 1.0);
        foot = 3 - foot;
      }
      const std::vector<FootEvent> ev = a.events;
      const double arm = rng.uniform(0.5, 0.9), lean = rng.uniform(0.6, 1.2);
      a.params = [=](double tt) {
        Params p;
        p.spine_pitch = kick ? -0.12 : 0.0;
        p.left.abd = p.right.abd = kick ? 0.5 : 0.2;
        p.left.elbow = p.right.elbow = kick ? 1.2 : 0.4;
        p.head_pitch = 0.1 * w[0](tt);
        // Counter-motion: the arm opposite the moving leg swings forward, the other back;
        // the trunk leans back and toward the stance foot and turns against the leg.
        for (const FootEvent& e : ev) {
          const double u = (tt - e.t0 + 0.1) / (e.dur + 0.2);
          if (u <= 0 || u >= 1) continue;
          const double s = std::sin(kPi * u) * std::sin(kPi * u);
          const double side = e.feet == 1 ? 1.0 : -1.0;  // +1: the left leg moves
          Arm& contra = side > 0 ? p.right : p.left;
          Arm& ipsi = side > 0 ? p.left : p.right;
          contra.flex += arm * s * (kick ? 0.8 : 0.6), contra.elbow += 0.3 * s;
          ipsi.flex -= arm * s * 0.4;
          p.spine_pitch -= lean * s * (kick ? 0.15 : 0.08);
          p.spine_roll += side * lean * 0.1 * s;
          p.spine_yaw += side * lean * 0.2 * s;
        }
        return p;
      };
      break;
    }
    case Category::JumpingJack: {
      const double period = rng.uniform(1.0, 1.4);
      std::vector<double> starts;
      for (double t = 0.8; t + period + 0.8 < D; t += period) starts.push_back(t);
      for (double t0 : starts) {
        FootEvent out, in;
        out.feet = in.feet = 3;
        out.t0 = t0, out.dur = 0.3, out.lift = 0.07, out.land_side = 0.22, out.pelvis_lift = 0.07;
        in.t0 = t0 + period / 2, in.dur = 0.3, in.lift = 0.07, in.land_side = 0, in.pelvis_lift = 0.07;
        out.impact = in.impact = 7, out.pitch = in.pitch = 0.1;
        a.events.push_back(out);
        a.events.push_back(in);
      }
      const double first = starts.empty() ? 0 : starts.front(), last = starts.empty() ? 0 : starts.back() + period;
      a.params = [=](double t) {
        Params p;
        const double on = window(t, first, last, 0.3);
        const double ph = (t - first) / period;
        const double up = on * (0.5 - 0.5 * std::cos(2 * kPi * ph));
        p.left.abd = p.right.abd = 0.1 + 2.7 * up;
        p.drop = 0.03 * on;
        return p;
      };
      break;
    }
    case Category::TurnInPlace: {
      const double rate = rng.uniform(0.8, 1.5) * (rng.bernoulli(0.5) ? 1 : -1);
      a.params = [=](double t) {
        Params p = walk_params(0, 1.6, 0.66, 0.05, 0.01, 0.1, 3);
        p.yaw_rate = rate * window(t, 0.8, D - 1.6, 0.5);
        p.step_freq = 1.6 * window(t, 0.6, D - 1.2, 0.3);
        return p;
      };
      break;
    }
    case Category::WalkInPlace: {
      const bool run = rng.bernoulli(0.4);
      a.params = [=](double t) {
        Params p = run ? walk_params(0, 2.8, 0.42, 0.16, 0.03, 0.5, 8) : walk_params(0, 1.8, 0.6, 0.13, 0.01, 0.3, 4.5);
        p.step_freq *= window(t, 0.5, D - 1.0, 0.2);
        if (run) p.left.elbow = p.right.elbow = 1.4;
        return p;
      };
      break;
    }
    case Category::Jump: {
      std::vector<double> takeoffs;
      for (double t = 1.2; t + 2.0 < D; t += rng.uniform(2.0, 2.8)) takeoffs.push_back(t);
      // Flight of a ballistic apex: the pelvis's sin^2 rise of height L over the swing's D
      // seconds peaks at 2 pi^2 L / D^2, which for L = k g D^2 / 8 is 2.47 k g: k <= 0.85
      // keeps take-off, apex and landing within about 2 g. The crouch before take-off rises
      // until the feet leave and the landing crouch starts as they land, so their own
      // acceleration partly cancels the flight's at both ends.
      std::vector<double> durs;
      for (double t0 : takeoffs) {
        FootEvent e;
        e.feet = 3, e.t0 = t0, e.dur = rng.uniform(0.45, 0.6);
        e.lift = rng.uniform(0.6, 0.85) * 9.81 * e.dur * e.dur / 8;
        e.pelvis_lift = e.lift, e.land_fwd = 0, e.impact = 5, e.pitch = 0.3;
        a.events.push_back(e);
        durs.push_back(e.dur);
      }
      a.params = [=](double t) {
        Params p;
        double crouch = 0;
        for (size_t j = 0; j < takeoffs.size(); ++j) {
          const double t0 = takeoffs[j], t1 = t0 + durs[j];
          crouch += window(t, t0 - 0.75, t0 - 0.3, 0.3) + window(t, t1, t1 + 0.45, 0.3);
        }
        p.drop = 0.16 * std::min(crouch, 1.0);
        p.spine_pitch = 0.35 * std::min(crouch, 1.0);
        p.left.flex = p.right.flex = -0.5 * std::min(crouch, 1.0);
        return p;
      };
      break;
    }
    case Category::Sit: {
      a.duration = rng.uniform(8.0, 12.0);
      const double Dd = a.duration;
      const double chair = rng.uniform(0.40, 0.50), back = rng.uniform(0.22, 0.32);
      const bool busy = rng.bernoulli(0.6);  // free upper-body motion while sitting
      a.params = [=](double t) {
        Params p;
        const double s = window(t, 1.0, Dd - 2.5, 1.3);
        // Seat height plus ~8 cm to the hip joints, from a nominal 0.93 m standing pelvis.
        p.drop = (0.85 - chair) * s, p.fwd = -back * s;
        const double moving = window(t, 0.8, 2.4, 0.4) + window(t, Dd - 3.9, Dd - 2.3, 0.4);
        p.spine_pitch = 0.5 * std::min(moving, 1.0) - 0.08 * s;
        p.left.flex = p.right.flex = 0.3 * s, p.left.elbow = p.right.elbow = 0.6 * s;
        if (busy) free_upper(p, t, w, 0.9 * window(t, 2.6, Dd - 4.0, 0.5));
        p.head_yaw = 0.3 * w[6](t) * s;
        return p;
      };
      break;
    }
    case Category::Count:
      DIVA_FAIL("make_activity: invalid category");
  }
  return a;
}

// ---------------------------------------------------------------------------------------
// The clip timeline: activities back to back, crossfaded over kBlend seconds.

constexpr double kBlend = 0.8;

struct Timeline {
  std::vector<Activity> acts;
  std::vector<double> start;  // absolute start time of each activity
  double end = 0;

  int index_at(double t) const {
    int i = int(std::upper_bound(start.begin(), start.end(), t) - start.begin()) - 1;
    return std::clamp(i, 0, int(acts.size()) - 1);
  }
  Params at(double t) const {
    // Before 0 the first activity continues (a clamp would put a velocity kink, and an
    // acceleration spike, into the first frame).
    t = std::min(t, end);
    const int i = index_at(t);
    const double lt = t - start[i];
    Params p = acts[i].params(lt);
    // Blend into the next activity over the last half-blend, from the previous over the first.
    if (i + 1 < int(acts.size()) && lt > acts[i].duration - kBlend / 2) {
      const double w = smooth((lt - (acts[i].duration - kBlend / 2)) / kBlend);
      p = blend(p, acts[i + 1].params(0.0), w);
    }
    if (i > 0 && lt < kBlend / 2) {
      const double w = smooth((lt + kBlend / 2) / kBlend);
      p = blend(acts[i - 1].params(acts[i - 1].duration), p, w);
    }
    return p;
  }
};

// A foot's pose on the ground: ankle position (x, z; y is the ankle height) and yaw.
struct FootPose {
  double x = 0, z = 0, yaw = 0;
};

struct Swing {
  double t0, t1;
  FootPose from, to;
  double lift, reach, pitch, impact, pelvis_lift;
};

// The subject's pose generator: from parameters and foot states to 23 global transforms.
class Poser {
 public:
  explicit Poser(const Subject& s) : s_(s) {
    stand_y_ = -s.offsets(RightLowerLeg, 1) - s.offsets(RightFoot, 1) + s.ankle_height;
    leg_len_ = -s.offsets(RightLowerLeg, 1) - s.offsets(RightFoot, 1);
  }
  double stand_height() const { return stand_y_; }
  double half_hip() const { return std::abs(s_.offsets(LeftUpperLeg, 0)); }

  struct FootState {
    Vec3 ankle;         // world
    Mat3 rot;           // global foot orientation
    double slack = 0;   // how much this foot may be out of reach (m): 0 when planted
  };

  // root_xz: pelvis ground position; yaw: body heading; phase: gait phase in steps.
  // The pelvis orientation and ground position for these parameters.
  void pelvis_frame(const Params& p, const Vec3& path, double yaw, double phase, Mat3& R, Vec3& pel,
                    double& hip_yaw) const {
    const Mat3 Ryaw = rot_y(yaw);
    // Sway and hip rotation follow the gait phase (one stride = two steps), which the foot
    // plan sets: an even integer at each left strike, odd at each right one. The pelvis is
    // over the left foot in its mid-stance (phase 0.5) and turns so the hip of the forward
    // leg leads (left hip forward, negative yaw, at a left strike).
    const double stride = kPi * phase;
    // The hips turn in with the stepping: a smooth gate on the cadence, no step in the yaw.
    hip_yaw = -p.hip_rot * p.gait_dir * std::cos(stride) * std::min(1.0, p.arm_swing * 3) *
              smooth((p.step_freq - kMinStep) / 0.5);
    R = Ryaw * rot_y(hip_yaw) * rot_x(0.45 * p.spine_pitch) * rot_z(0.3 * p.spine_roll);
    pel = path + Ryaw * Vec3(p.sway * std::sin(stride), 0, p.fwd);
  }

  // Highest pelvis height at which both legs reach their ankles. A swinging foot's
  // constraint fades out after lift-off and back in before landing (its slack); mid-swing
  // the leg may fall short of the planned foot, which costs nothing in the air.
  double reach_limit(const Params& p, const Vec3& path, double yaw, double phase, const FootState feet[2]) const {
    Mat3 R;
    Vec3 pel;
    double hip_yaw;
    pelvis_frame(p, path, yaw, phase, R, pel, hip_yaw);
    double limit = 1e9;
    for (int f = 0; f < 2; ++f) {
      const int hip = f == 0 ? LeftUpperLeg : RightUpperLeg;
      const Vec3 h = R * s_.offsets.row(hip).transpose();
      const double dx = pel.x() + h.x() - feet[f].ankle.x(), dz = pel.z() + h.z() - feet[f].ankle.z();
      const double L = 0.995 * leg_len_;
      const double dh2 = std::min(dx * dx + dz * dz, 0.98 * L * L);
      limit = std::min(limit, feet[f].ankle.y() + std::sqrt(L * L - dh2) - h.y() + feet[f].slack);
    }
    return limit;
  }

  // The full pose; `limit` is the (time-smoothed) reach limit of the pelvis height.
  void pose(const Params& p, const Vec3& path, double yaw, double phase, double pelvis_lift, double limit,
            const FootState feet[2], Rotations& G, Positions& P) const {
    const Mat3 Ryaw = rot_y(yaw);
    const double stride = kPi * phase;
    double hip_yaw;
    Vec3 pel;
    pelvis_frame(p, path, yaw, phase, G[Pelvis], pel, hip_yaw);
    const double pelvis_pitch = 0.45 * p.spine_pitch;
    // Standing knees are slightly soft (2 cm below full reach), as people stand.
    // Bob: lowest at double support in walking; in running (duty < 0.5) at mid-stance.
    const double low = p.duty * smooth((0.55 - p.duty) / 0.1);
    const double want_y = stand_y_ - 0.02 - p.drop - p.bounce * std::cos(2 * kPi * (phase - low)) + pelvis_lift;
    const double k = 0.02;  // soft-min width: no kink where the reach limit takes over
    const double m = std::min(want_y, limit);
    pel.y() = m - k * std::log(std::exp((m - want_y) / k) + std::exp((m - limit) / k));
    P[Pelvis] = pel;

    // Spine: the remaining bend spread over L5..T8, counter-twist against the hips.
    const double sp = (p.spine_pitch - pelvis_pitch) / 4, sr = 0.7 * p.spine_roll / 4;
    const double sy = (p.spine_yaw - 1.3 * hip_yaw) / 4;
    const Mat3 Lspine = rot_y(sy) * rot_x(sp) * rot_z(sr);
    G[L5] = G[Pelvis] * Lspine;
    G[L3] = G[L5] * Lspine;
    G[T12] = G[L3] * Lspine;
    G[T8] = G[T12] * Lspine;
    G[Neck] = G[T8] * rot_y(0.4 * p.head_yaw) * rot_x(0.4 * p.head_pitch);
    G[Head] = G[Neck] * rot_y(0.6 * p.head_yaw) * rot_x(0.6 * p.head_pitch);
    // Arms: abduction about the forward axis, flexion about the left axis, twist about
    // the bone; positive twist is external rotation on both sides. Swing opposes the legs:
    // the left arm is back at a left strike (even phase), forward at a right one.
    // The angles turn the hanging arm (the I-pose, model::i_pose()), so each arm segment's
    // rotation ends in its I-pose rotation: abduction by pi/2 gives the T-pose, identity.
    const Rotations& rest = i_pose();
    for (int side = 0; side < 2; ++side) {  // 0 left, 1 right
      const Arm& a = side == 0 ? p.left : p.right;
      const double sgn = side == 0 ? 1.0 : -1.0;
      const double swing = -p.arm_swing * p.gait_dir * std::cos(stride - p.arm_lag) * (side == 0 ? 1.0 : -1.0);
      const int sh = side == 0 ? LeftShoulder : RightShoulder;
      G[sh] = G[T8] * rot_z(sgn * 0.08 * std::clamp(a.abd - 1.5, 0.0, 1.5));
      const Mat3 upper = G[sh] * rot_z(sgn * a.abd) * rot_x(-(a.flex + swing)) * rot_y(-sgn * a.twist);
      const Mat3 fore = upper * rot_x(-std::max(a.elbow + 0.25 * (swing + std::hypot(swing, 0.05)), 0.0));
      G[sh + 1] = upper * rest[sh + 1];
      G[sh + 2] = fore * rest[sh + 2];
      G[sh + 3] = fore * rest[sh + 3];
    }
    // Legs: analytic two-bone IK to the planned ankles, knee towards the foot's forward.
    Positions tmp;
    for (int f = 0; f < 2; ++f) {
      const int hip = f == 0 ? LeftUpperLeg : RightUpperLeg;
      const Vec3 H = pel + G[Pelvis] * s_.offsets.row(hip).transpose();
      const double l1 = -s_.offsets(hip + 1, 1), l2 = -s_.offsets(hip + 2, 1);
      Vec3 d = feet[f].ankle - H;
      double dn = d.norm();
      const Vec3 u = d / dn;
      dn = std::clamp(dn, std::abs(l1 - l2) + 1e-4, (l1 + l2) * (1 - 1e-6));
      const double a = (l1 * l1 - l2 * l2 + dn * dn) / (2 * dn);
      const double h = std::sqrt(std::max(l1 * l1 - a * a, 0.0));
      // Knee direction: the foot's forward, plus some of the vertical so a leg kicked out
      // horizontally (where the forward is along the bone) still has a well-defined knee.
      // In the sagittal plane both projections point the same way, so the sum never
      // vanishes while the ankle is below the hip.
      Vec3 fwd = feet[f].rot.col(2);
      fwd.y() = 0;
      fwd.normalize();
      const Vec3 up = Vec3::UnitY();
      Vec3 pole = (fwd - fwd.dot(u) * u) + 0.3 * (up - up.dot(u) * u);
      if (pole.norm() < 1e-6) pole = Ryaw.col(2) - Ryaw.col(2).dot(u) * u;
      pole.normalize();
      const Vec3 K = H + a * u + h * pole;
      const Vec3 A = H + dn * u;
      const Vec3 x = pole.cross(u).normalized();
      Mat3 thigh, shin;
      thigh.col(0) = x, thigh.col(1) = -(K - H).normalized(), thigh.col(2) = x.cross(thigh.col(1));
      shin.col(0) = x, shin.col(1) = -(A - K).normalized(), shin.col(2) = x.cross(shin.col(1));
      G[hip] = thigh;
      G[hip + 1] = shin;
      G[hip + 2] = feet[f].rot;
      G[hip + 3] = feet[f].rot;
    }
    P = positions_from_global(pel, G, s_.offsets);
  }

  const Subject& subject() const { return s_; }

 private:
  const Subject& s_;
  double stand_y_ = 0, leg_len_ = 0;
};

Quat to_quat(const Mat3& R) { return matrix_to_quat(R); }

// Transient of one foot strike at the IMU, per unit amplitude: h = g'' for the displacement
// g(t) = e^{-t/tau} (1 - cos wt) / w^2. g starts and ends at rest, so h has zero mean and
// zero first moment: the transient adds high-frequency energy (the "impact" of §4.4) but
// no drift, and the acceleration still matches second differences of position at low
// frequency. h(0) = 1: the jolt arrives at full strength at the strike.
double strike_transient(double t, double w, double tau) {
  if (t < 0) return 0.0;
  const double e = std::exp(-t / tau), c = std::cos(w * t), s = std::sin(w * t);
  const double wt = w * tau;
  return e * (c - 2 * s / wt + (1 - c) / (wt * wt));
}

// The subject's gait style, the same in every clip of the subject: how much the arms
// swing, the pelvis sways and turns, how far the arms lag, and how often and how far the
// head looks around while walking. Seeded by the subject id (FNV-1a), not the clip.
struct GaitStyle {
  double arm = 1, sway = 1, hip = 1, bob = 1, lag = 0, look_gap = 2.5, look_amp = 1.2;
};
GaitStyle gait_style(const Subject& s) {
  uint64_t h = 1469598103934665603ull;
  for (unsigned char ch : s.id) h = (h ^ ch) * 1099511628211ull;
  nn::Rng r(h);
  GaitStyle g;
  g.arm = r.uniform(0.7, 1.35), g.sway = r.uniform(0.7, 1.5), g.hip = r.uniform(0.6, 1.4);
  g.bob = r.uniform(0.8, 1.25), g.lag = r.uniform(0.0, 0.35);
  g.look_gap = r.uniform(1.5, 4.0), g.look_amp = r.uniform(0.95, 1.5);  // rad: 54-86 degrees
  return g;
}

// Locks the gait to the foot plan and adds the subject's style and gaze. The phase (in
// steps) is an even integer at every left landing and odd at every right one (a landing of
// both feet keeps the parity; the same foot twice advances two), monotone cubic between
// landings (C1: no velocity step in arms or pelvis) and held through pauses longer than a
// step. Gaze: occasional smooth head turns to +-(0.35..1) look_amp and back, at most
// 3 rad/s, applied where an activity's `look` says (walking 1).
template <class FineTime>
void lock_to_feet(const Subject& subj, const std::vector<Swing> swings[2], const FineTime& fine_time, nn::Rng& rng,
                  std::vector<Params>& par, std::vector<double>& phase) {
  const int64_t NF = int64_t(par.size());
  std::vector<std::pair<double, int>> land;  // (time, foot: 0 left, 1 right, 2 both)
  for (int f = 0; f < 2; ++f)
    for (const Swing& s : swings[f]) land.push_back({s.t1, f});
  std::sort(land.begin(), land.end());
  std::vector<double> kt, kn;  // knots: time, phase
  for (size_t i = 0; i < land.size(); ++i) {
    int foot = land[i].second;
    if (i + 1 < land.size() && land[i + 1].first - land[i].first < 0.03 && land[i + 1].second != foot) foot = 2, ++i;
    double n = 0;
    if (!kn.empty()) {
      const int parity = int(std::llround(kn.back())) & 1;
      const int want = foot == 2 ? parity : foot;
      n = kn.back() + (parity == want ? 2 : 1);
    } else {
      n = foot == 2 ? 0 : foot;
    }
    // A pause longer than a step: hold the phase, then move over the last 0.4 s per step.
    if (!kt.empty() && land[i].first - kt.back() > 0.9) {
      const double d = std::min(0.4 * (n - kn.back()), 0.8 * (land[i].first - kt.back()));
      kt.push_back(land[i].first - d), kn.push_back(kn.back());
    }
    kt.push_back(land[i].first), kn.push_back(n);
  }
  const size_t K = kt.size();
  std::vector<double> slope(K, 0.0);  // Fritsch-Butland: harmonic mean of the secants, 0 at a flat one
  for (size_t k = 0; k < K; ++k) {
    const double a = k > 0 ? (kn[k] - kn[k - 1]) / (kt[k] - kt[k - 1]) : -1;
    const double b = k + 1 < K ? (kn[k + 1] - kn[k]) / (kt[k + 1] - kt[k]) : -1;
    if (a > 0 && b > 0) slope[k] = 2 * a * b / (a + b);
    else if (a < 0 && b > 0 && kt[k + 1] - kt[k] < 0.9) slope[k] = b;  // ends: continue the gait
    else if (b < 0 && a > 0 && kt[k] - kt[k - 1] < 0.9) slope[k] = a;
  }
  const GaitStyle st = gait_style(subj);
  // Gaze shifts over the whole clip: (start, duration, from, to).
  struct Shift { double t0, d, from, to; };
  std::vector<Shift> gaze;
  {
    double t = fine_time(0), cur = 0;
    const double end = fine_time(NF - 1);
    while (t < end) {
      t += rng.uniform(0.4, 2 * st.look_gap);
      const double to = cur != 0 && rng.bernoulli(0.6)
                            ? 0.0
                            : (rng.bernoulli(0.5) ? 1 : -1) * rng.uniform(0.35, 1.0) * st.look_amp;
      const double d = std::max(0.35, 1.5 * std::abs(to - cur) / 3.0);  // smoothstep peak rate 1.5 |to-from| / d
      gaze.push_back({t, d, cur, to});
      t += d, cur = to;
    }
  }
  size_t k = 0, g = 0;
  for (int64_t i = 0; i < NF; ++i) {
    const double t = fine_time(i);
    double ph = 0;
    if (K == 0) {
      ph = 0;
    } else if (t <= kt[0]) {
      ph = kn[0] + slope[0] * (t - kt[0]);
    } else if (t >= kt[K - 1]) {
      ph = kn[K - 1] + slope[K - 1] * (t - kt[K - 1]);
    } else {
      while (k + 2 < K && kt[k + 1] <= t) ++k;
      const double h = kt[k + 1] - kt[k], u = (t - kt[k]) / h, u2 = u * u, u3 = u2 * u;
      ph = (2 * u3 - 3 * u2 + 1) * kn[k] + (u3 - 2 * u2 + u) * h * slope[k] + (-2 * u3 + 3 * u2) * kn[k + 1] +
           (u3 - u2) * h * slope[k + 1];
    }
    phase[size_t(i)] = ph;
    while (g + 1 < gaze.size() && gaze[g + 1].t0 <= t) ++g;
    double look = 0;
    if (!gaze.empty() && t >= gaze[0].t0) {
      const Shift& s = gaze[g];
      look = s.from + (s.to - s.from) * smooth((t - s.t0) / s.d);
    }
    Params& p = par[size_t(i)];
    p.arm_swing *= st.arm, p.sway *= st.sway, p.hip_rot *= st.hip, p.bounce *= st.bob, p.arm_lag = st.lag;
    p.head_yaw += 0.8 * p.look * look, p.spine_yaw += 0.2 * p.look * look;
  }
}

}  // namespace

// ---------------------------------------------------------------------------------------
// Clips

Clip generate_clip(const Subject& subj, const std::vector<Category>& plan, uint64_t seed,
                   const GenClipOptions& opt, const std::string& name) {
  DIVA_CHECK(!plan.empty(), "generate_clip: empty category plan");
  DIVA_CHECK(opt.fps > 0 && opt.seconds > 0 && opt.oversample >= 2 && opt.oversample % 2 == 0,
             "generate_clip: need fps > 0, seconds > 0 and an even oversample >= 2, got ", opt.fps, ", ",
             opt.seconds, ", ", opt.oversample);
  nn::Rng rng(seed);
  Timeline tl;
  double t = 0;
  for (size_t i = 0; t < opt.seconds; ++i) {
    tl.acts.push_back(make_activity(plan[i % plan.size()], rng));
    tl.start.push_back(t);
    t += tl.acts.back().duration;
  }
  tl.end = t;

  const int K = opt.oversample;
  const double dtf = 1.0 / (opt.fps * K);
  const int64_t T = std::max<int64_t>(2, int64_t(std::floor(opt.seconds * opt.fps)));
  const int64_t M = K + 2;            // fine samples simulated before frame 0 and after T-1
  const int64_t NF = (T - 1) * K + 1 + 2 * M;
  auto fine_time = [&](int64_t i) { return double(i - M) * dtf; };

  // Pass 1: parameters, path (pelvis ground point and heading) and gait phase.
  std::vector<Params> par(NF);
  std::vector<Vec3> path(NF);
  std::vector<double> yaw(NF), phase(NF);
  const double yaw0 = rng.uniform(-kPi, kPi);
  Vec3 pos(rng.uniform(-2, 2), 0, rng.uniform(-2, 2));
  double yw = yaw0, ph = 0;
  for (int64_t i = 0; i < NF; ++i) {
    par[i] = tl.at(fine_time(i));
    const Params& p = par[i];
    path[i] = pos, yaw[i] = yw, phase[i] = ph;
    pos += rot_y(yw) * Vec3(p.v_side, 0, p.v_fwd) * dtf;
    yw += p.yaw_rate * dtf;
    if (p.step_freq > kMinStep) ph += p.step_freq * dtf;
  }
  auto idx = [&](double tt) { return std::clamp<int64_t>(int64_t(std::llround(tt / dtf)) + M, 0, NF - 1); };
  Poser poser(subj);
  const double hw = poser.half_hip();
  const double leg_len = -subj.offsets(RightLowerLeg, 1) - subj.offsets(RightFoot, 1);
  auto home = [&](int f, double tt) {  // f: 0 left, 1 right
    const int64_t i = idx(tt);
    const Vec3 h = path[i] + rot_y(yaw[i]) * Vec3((f == 0 ? 1 : -1) * hw * 1.1 * par[i].width, 0, 0);
    return FootPose{h.x(), h.z(), yaw[i] + (f == 0 ? 0.08 : -0.08)};
  };

  // Pass 2: the foot plan. Gait steps alternate while stepping; activity events add
  // kicks, lunges and jumps; settle steps fix feet that the body has left behind.
  std::vector<Swing> swings[2];
  const double t_begin = fine_time(0), t_end = fine_time(NF - 1);
  int next = rng.bernoulli(0.5) ? 0 : 1;
  for (double tt = t_begin; tt < t_end;) {
    const Params& p = par[idx(tt)];
    if (p.step_freq <= kMinStep) {
      tt += 0.02;
      continue;
    }
    // Cadence and stance adapt to the speed so a planted foot always stays within reach:
    // at most 1.3 leg lengths of travel per step and 1.2 during a stance. This matters in
    // crossfades, where speed and cadence ramp together and would otherwise leave a foot
    // behind; steady gaits already satisfy it.
    double speed = 0;  // the fastest the body goes during this step (look ahead)
    for (double la = 0; la <= 0.75; la += 0.125) {
      const Params& q = par[idx(tt + la)];
      speed = std::max(speed, std::hypot(q.v_fwd, q.v_side));
    }
    const double f = std::max({p.step_freq, 1.4, speed / (1.3 * leg_len)});
    const double duty = std::min(p.duty, 1.2 * leg_len * f / (2 * std::max(speed, 1e-6)));
    const double dur = 2 * (1 - duty) / f;
    const double land = tt + dur;
    Swing s{tt, land, {}, home(next, land + duty / f), p.lift, 0, 0.25 + 0.4 * (0.62 - duty), p.impact, 0};
    swings[next].push_back(s);
    next = 1 - next;
    tt += 1.0 / f;
  }
  for (size_t a = 0; a < tl.acts.size(); ++a)
    for (const FootEvent& e : tl.acts[a].events) {
      const double t0 = tl.start[a] + e.t0, t1 = t0 + e.dur;
      for (int f = 0; f < 2; ++f) {
        if (!(e.feet & (1 << f))) continue;
        FootPose to = home(f, t1);
        const int64_t i1 = idx(t1);
        const Vec3 off = rot_y(yaw[i1]) * Vec3((f == 0 ? 1 : -1) * e.land_side, 0, e.land_fwd);
        to.x += off.x(), to.z += off.z();
        swings[f].push_back(Swing{t0, t1, {}, to, e.lift, e.reach, e.pitch, e.impact, e.pelvis_lift});
      }
    }
  // A foot swings once at a time: where a crossfade lets a gait step run into an
  // activity's own foot event, the later swing is dropped.
  for (auto& sw : swings) {
    std::sort(sw.begin(), sw.end(), [](const Swing& a, const Swing& b) { return a.t0 < b.t0; });
    std::vector<Swing> kept;
    for (const Swing& s : sw)
      if (kept.empty() || s.t0 >= kept.back().t1 + 0.05) kept.push_back(s);
    sw.swap(kept);
  }
  // Settle steps while standing: a foot more than 12 cm or 0.35 rad from its home is moved.
  {
    auto initial = [&](int f) {
      return swings[f].empty() ? home(f, t_begin) : home(f, 0.5 * (t_begin + swings[f][0].t0));
    };
    FootPose planted[2] = {initial(0), initial(1)};
    size_t k[2] = {0, 0};
    double busy_until = t_begin;
    for (double tt = t_begin; tt < t_end - 0.6; tt += 0.05) {
      for (int f = 0; f < 2; ++f)
        while (k[f] < swings[f].size() && swings[f][k[f]].t1 <= tt) {
          planted[f] = swings[f][k[f]].to;
          busy_until = std::max(busy_until, swings[f][k[f]].t1);
          ++k[f];
        }
      const double dur = 0.45;
      bool can_step = tt >= busy_until && par[idx(tt)].step_freq <= kMinStep;
      for (int f = 0; f < 2 && can_step; ++f) {
        if (k[f] < swings[f].size() && swings[f][k[f]].t0 < tt + dur + 0.3) can_step = false;
        if (k[f] < swings[f].size() && swings[f][k[f]].t0 <= tt) can_step = false;
      }
      if (!can_step) continue;
      for (int f = 0; f < 2; ++f) {
        const FootPose h = home(f, tt + dur);
        const double d = std::hypot(h.x - planted[f].x, h.z - planted[f].z);
        if (d > 0.12 || std::abs(wrap_angle(h.yaw - planted[f].yaw)) > 0.35) {
          const Swing s{tt, tt + dur, {}, h, 0.05, 0, 0.1, 2.5, 0};
          swings[f].insert(swings[f].begin() + k[f], s);
          busy_until = tt + dur + 0.1;
          break;  // one foot at a time
        }
      }
    }
  }
  // Swing start poses follow from the previous landing. Before its first swing a foot
  // stands where the body is halfway to that swing, so a clip that starts mid-stride
  // keeps it within reach.
  for (int f = 0; f < 2; ++f) {
    FootPose cur = swings[f].empty() ? home(f, t_begin) : home(f, 0.5 * (t_begin + swings[f][0].t0));
    for (Swing& s : swings[f]) {
      s.from = cur;
      s.to.yaw = s.from.yaw + wrap_angle(s.to.yaw - s.from.yaw);
      cur = s.to;
    }
  }
  lock_to_feet(subj, swings, fine_time, rng, par, phase);

  // Pass 3: the pose at the fine rate; keep every K-th for the clip, and the sensor
  // trajectories at the fine rate for the accelerometers.
  const std::vector<std::string> sensors = {"Head", "LeftHand", "RightHand"};
  const int sensor_seg[3] = {Head, LeftHand, RightHand};
  Clip c;
  c.name = name;
  c.source = "synthetic";
  c.fps = opt.fps;
  c.subject_id = subj.id;
  c.subject_height = subj.height;
  c.offsets = subj.offsets;
  c.resize(T, sensors);
  c.heel_toe.assign(size_t(T) * 4, 0);
  c.category_names = category_names();
  std::vector<Vec3> fine_pos(size_t(NF) * 3);
  std::vector<double> strike_times[2];
  std::vector<double> strike_amp[2];
  size_t k[2] = {0, 0};
  const double ankle_h = subj.ankle_height;
  // 3a: feet and the pelvis reach limit at every fine step.
  struct FineFeet {
    Poser::FootState feet[2];
    bool contact[2];
    double pelvis_lift;
  };
  std::vector<FineFeet> ff(NF);
  std::vector<double> limit(NF);
  for (int64_t i = 0; i < NF; ++i) {
    const double tt = fine_time(i);
    Poser::FootState* feet = ff[i].feet;
    bool* contact = ff[i].contact;
    double pelvis_lift = 0;
    for (int f = 0; f < 2; ++f) {
      while (k[f] < swings[f].size() && swings[f][k[f]].t1 <= tt) ++k[f];
      const Swing* s = k[f] < swings[f].size() && swings[f][k[f]].t0 <= tt ? &swings[f][k[f]] : nullptr;
      FootPose fp;
      double y = ankle_h, pitch = 0;
      if (s) {
        // sin^2 bumps start and end with zero velocity, so lift-off and landing add no
        // kink to the body's motion: impacts are the strike transients' job.
        const double u = (tt - s->t0) / (s->t1 - s->t0), e = smooth(u);
        const double bump = std::sin(kPi * u) * std::sin(kPi * u);
        fp.x = s->from.x + e * (s->to.x - s->from.x);
        fp.z = s->from.z + e * (s->to.z - s->from.z);
        fp.yaw = s->from.yaw + e * (s->to.yaw - s->from.yaw);
        const Vec3 fw = yaw_forward(fp.yaw);
        fp.x += s->reach * bump * fw.x(), fp.z += s->reach * bump * fw.z();
        y += s->lift * bump;
        pitch = s->pitch * std::sin(2 * kPi * u);
        pelvis_lift = std::max(pelvis_lift, s->pelvis_lift * bump);
        contact[f] = false;
      } else {
        fp = k[f] > 0 ? swings[f][k[f] - 1].to : (swings[f].empty() ? home(f, t_begin) : swings[f][0].from);
        contact[f] = true;
      }
      const Mat3 R = rot_y(fp.yaw) * rot_x(pitch);
      // No-penetration guard: heel and toe tip stay on or above the ground.
      const Vec3 heel = R * Vec3(0, -ankle_h, -subj.heel_back), toe = R * Vec3(0, -ankle_h, subj.toe_front);
      y = std::max(y, ankle_h - (ankle_h + std::min(heel.y(), toe.y())));
      feet[f].ankle = Vec3(fp.x, y, fp.z);
      feet[f].rot = R;
      const double su = s ? std::sin(kPi * (tt - s->t0) / (s->t1 - s->t0)) : 0.0;
      feet[f].slack = 0.5 * su * su;
    }
    ff[i].pelvis_lift = pelvis_lift;
    limit[i] = poser.reach_limit(par[i], path[i], yaw[i], phase[i], feet);
  }
  // Smooth the limit in time without ever exceeding it: a moving minimum over w1 + w2 + w3
  // followed by moving averages over w1, w2 and w3 (the averages only mix minima whose
  // windows contain the sample, so the result stays below the limit). The pelvis then
  // anticipates a landing instead of being yanked down at it.
  {
    const int64_t w1 = std::max<int64_t>(1, int64_t(0.16 / dtf)), w2 = std::max<int64_t>(1, int64_t(0.12 / dtf));
    const int64_t w3 = std::max<int64_t>(1, int64_t(0.08 / dtf));
    const int64_t r = (w1 + w2 + w3) / 2 + 2;
    std::vector<double> mn(NF), tmp(NF);
    std::deque<int64_t> q;  // monotone queue for the sliding minimum
    for (int64_t i = 0, j = 0; i < NF; ++i) {
      for (; j < std::min(NF, i + r + 1); ++j) {
        while (!q.empty() && limit[q.back()] >= limit[j]) q.pop_back();
        q.push_back(j);
      }
      while (q.front() < i - r) q.pop_front();
      mn[i] = limit[q.front()];
    }
    auto average = [&](const std::vector<double>& in, std::vector<double>& out, int64_t w) {
      const int64_t h = w / 2;
      double acc = 0;
      int64_t a = 0, b = -1;
      for (int64_t i = 0; i < NF; ++i) {
        const int64_t lo = std::max<int64_t>(0, i - h), hi = std::min<int64_t>(NF - 1, i + h);
        while (b < hi) acc += in[++b];
        while (a < lo) acc -= in[a++];
        out[i] = acc / double(b - a + 1);
      }
    };
    // Three boxes make a smooth (quadratic-spline) kernel: continuous acceleration.
    average(mn, tmp, w1);
    average(tmp, mn, w2);
    average(mn, limit, w3);
  }
  // 3b: the poses.
  Rotations G;
  Positions P;
  for (int64_t i = 0; i < NF; ++i) {
    const double tt = fine_time(i);
    const Poser::FootState* feet = ff[i].feet;
    const bool* contact = ff[i].contact;
    poser.pose(par[i], path[i], yaw[i], phase[i], ff[i].pelvis_lift, limit[i], feet, G, P);
    for (int s = 0; s < 3; ++s) fine_pos[size_t(i) * 3 + s] = P[sensor_seg[s]];
    const int64_t rel = i - M;
    if (rel >= 0 && rel % K == 0 && rel / K < T) {
      const int64_t fr = rel / K;
      for (int j = 0; j < J; ++j) {
        c.set_pos(fr, j, P[j]);
        c.set_quat(fr, j, to_quat(G[j]));
      }
      for (int f = 0; f < 2; ++f) {
        c.contacts[size_t(fr) * 2 + f] = contact[f];
        c.heel_toe[size_t(fr) * 4 + 2 * f] = c.heel_toe[size_t(fr) * 4 + 2 * f + 1] = contact[f];
      }
      c.category[fr] = int32_t(tl.acts[tl.index_at(std::clamp(tt, 0.0, tl.end))].cat);
    }
  }
  for (int f = 0; f < 2; ++f)
    for (const Swing& s : swings[f]) strike_times[f].push_back(s.t1), strike_amp[f].push_back(s.impact);

  // Accelerometers: the true acceleration at the fine rate (second differences), plus a
  // transient per foot strike, averaged over each output interval as an IMU's
  // delta-velocity output is, plus white noise.
  std::vector<Vec3> fine_acc(size_t(NF) * 3, Vec3::Zero());
  for (int64_t i = 1; i + 1 < NF; ++i)
    for (int s = 0; s < 3; ++s)
      fine_acc[size_t(i) * 3 + s] =
          (fine_pos[size_t(i + 1) * 3 + s] - 2 * fine_pos[size_t(i) * 3 + s] + fine_pos[size_t(i - 1) * 3 + s]) /
          (dtf * dtf);
  for (int f = 0; f < 2 && opt.impacts; ++f)
    for (size_t e = 0; e < strike_times[f].size(); ++e) {
      const double ts = strike_times[f][e];
      const double A = strike_amp[f][e] * rng.uniform(0.7, 1.3);
      const double w = 2 * kPi * rng.uniform(12.0, 20.0), tau = rng.uniform(0.02, 0.04);
      // In the body frame at the strike: up, toward the striking (now stance) foot's side
      // (+X is left) and back (the heel brakes the forward motion). Two feet landing
      // together cancel sideways and add up.
      const Mat3 Rs = rot_y(yaw[size_t(idx(ts))]);
      const double side = f == 0 ? 1.0 : -1.0;
      Vec3 dir[3];
      dir[0] = Rs * Vec3(side * (0.35 + 0.08 * rng.normal()), 1.0, -0.15 + 0.1 * rng.normal()).normalized();
      for (int s = 1; s < 3; ++s)
        dir[s] = 0.5 * (Rs * Vec3(side * 0.3 + 0.2 * rng.normal(), 1.0, 0.25 * rng.normal()).normalized());
      const int64_t i0 = idx(ts), i1 = std::min<int64_t>(NF, i0 + int64_t(10 * tau / dtf) + 1);
      for (int64_t i = i0; i < i1; ++i) {
        const double h = A * strike_transient(fine_time(i) - ts, w, tau);
        for (int s = 0; s < 3; ++s) fine_acc[size_t(i) * 3 + s] += h * dir[s];
      }
    }
  for (int64_t fr = 0; fr < T; ++fr) {
    const int64_t ic = M + fr * K;
    for (int s = 0; s < 3; ++s) {
      Vec3 sum = Vec3::Zero();
      for (int64_t i = ic - K / 2; i < ic + K / 2; ++i) sum += fine_acc[size_t(i) * 3 + s];
      const Vec3 noise(rng.normal(), rng.normal(), rng.normal());
      c.set_acc(fr, s, sum / K + opt.acc_noise * noise);
    }
  }

  if (opt.calibration) calibration_poses(subj, rng, rng.uniform(-kPi, kPi), Vec3(rng.uniform(-1, 1), 0, rng.uniform(-1, 1)),
                                         c.calib_positions, c.calib_orientations);
  return c;
}

void calibration_poses(const Subject& subj, nn::Rng& rng, double yaw, const Vec3& origin,
                       std::vector<double>& positions, std::vector<double>& orientations) {
  Poser poser(subj);
  positions.assign(size_t(kNumCalibrationPoses) * J * 3, 0.0);
  orientations.assign(size_t(kNumCalibrationPoses) * J * 4, 0.0);
  auto jit = [&](double sd) { return sd * rng.normal(); };
  for (int k = 0; k < kNumCalibrationPoses; ++k) {
    Params p;
    p.sway = 0;
    Arm arm;
    switch (k) {
      case 0: arm.abd = kPi / 2, arm.elbow = 0; break;                                   // T-pose
      case 1: arm.abd = kPi / 4, arm.elbow = 0; break;                                   // A-pose
      case 2: arm.abd = 0.05, arm.elbow = 0; break;                                      // I-pose
      case 3: arm.abd = kPi / 2, arm.twist = kPi / 2, arm.elbow = kPi / 2; break;        // elbows up
      case 4: arm.abd = kPi / 2, arm.twist = -kPi / 2, arm.elbow = kPi / 2; break;       // elbows down
      default: arm.abd = 0.05, arm.elbow = 0.1, p.spine_pitch = kPi / 2, p.fwd = -0.12;  // 90 degree bow
    }
    p.left = p.right = arm;
    p.left.abd += jit(0.05), p.right.abd += jit(0.05), p.left.elbow += jit(0.05), p.right.elbow += jit(0.05);
    p.spine_pitch += jit(0.03), p.head_yaw = jit(0.05), p.head_pitch = jit(0.05);
    const double y = yaw + jit(0.05);
    Poser::FootState feet[2];
    for (int f = 0; f < 2; ++f) {
      const Vec3 h = origin + rot_y(y) * Vec3((f == 0 ? 1 : -1) * poser.half_hip() * 1.1, 0, 0);
      feet[f].ankle = Vec3(h.x(), subj.ankle_height, h.z());
      feet[f].rot = rot_y(y + (f == 0 ? 0.08 : -0.08));
    }
    Rotations G;
    Positions P;
    poser.pose(p, origin, y, 0.0, 0.0, poser.reach_limit(p, origin, y, 0.0, feet), feet, G, P);
    for (int j = 0; j < J; ++j) {
      const Quat q = to_quat(G[j]);
      for (int d = 0; d < 3; ++d) positions[(size_t(k) * J + j) * 3 + d] = P[j][d];
      for (int d = 0; d < 4; ++d) orientations[(size_t(k) * J + j) * 4 + d] = q[d];
    }
  }
}

// ---------------------------------------------------------------------------------------
// Datasets

void write_manifest(const std::string& path, const std::vector<ManifestEntry>& entries) {
  h5::remove_stale_temporaries(path);
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp);
    DIVA_CHECK(out.good(), "write_manifest: cannot write ", tmp);
    out << "file\tsubject\tsplit\theight_m\tframes\tfps\tcategories\n";
    for (const auto& e : entries) {
      out << e.file << '\t' << e.subject << '\t' << e.split << '\t' << e.height_m << '\t' << e.frames << '\t'
          << e.fps << '\t';
      for (size_t i = 0; i < e.categories.size(); ++i) out << (i ? "," : "") << e.categories[i];
      out << '\n';
    }
    DIVA_CHECK(out.good(), "write_manifest: write failed for ", tmp);
  }
  std::filesystem::rename(tmp, path);
}

std::vector<ManifestEntry> read_manifest(const std::string& path) {
  std::ifstream in(path);
  DIVA_CHECK(in.good(), "read_manifest: cannot open ", path);
  std::string line;
  std::getline(in, line);
  DIVA_CHECK(line.rfind("file\tsubject\tsplit", 0) == 0, "read_manifest: ", path,
             ": first line is not the manifest header 'file<TAB>subject<TAB>split...'");
  std::vector<ManifestEntry> out;
  int lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string x;
    while (std::getline(ss, x, '\t')) f.push_back(x);
    DIVA_CHECK(f.size() >= 6, "read_manifest: ", path, ":", lineno, ": expected 7 tab-separated fields, got ", f.size());
    ManifestEntry e;
    e.file = f[0], e.subject = f[1], e.split = f[2];
    DIVA_CHECK(e.split == "train" || e.split == "val" || e.split == "test", "read_manifest: ", path, ":", lineno,
               ": split '", e.split, "', expected train, val or test");
    try {
      e.height_m = std::stod(f[3]), e.frames = std::stoll(f[4]), e.fps = std::stod(f[5]);
    } catch (const std::exception&) {
      DIVA_FAIL("read_manifest: ", path, ":", lineno, ": height, frames or fps is not a number");
    }
    if (f.size() > 6) {
      std::stringstream cs(f[6]);
      while (std::getline(cs, x, ',')) e.categories.push_back(x);
    }
    out.push_back(e);
  }
  return out;
}

std::vector<ManifestEntry> build_manifest(const std::string& dir, const std::vector<std::string>& test_subjects,
                                          const std::vector<std::string>& val_subjects) {
  namespace fs = std::filesystem;
  DIVA_CHECK(fs::is_directory(dir), "build_manifest: ", dir, " is not a directory");
  for (const std::string& t : test_subjects)
    DIVA_CHECK(std::find(val_subjects.begin(), val_subjects.end(), t) == val_subjects.end(), "build_manifest: subject '",
               t, "' is listed for both test and validation");
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file() && e.path().extension() == ".h5") files.push_back(e.path().filename().string());
  std::sort(files.begin(), files.end());
  DIVA_CHECK(!files.empty(), "build_manifest: ", dir, " has no .h5 clip files");
  std::vector<ManifestEntry> out;
  std::set<std::string> seen;
  for (const std::string& f : files) {
    const Clip c = read_clip((fs::path(dir) / f).string());
    DIVA_CHECK(!c.subject_id.empty(), "build_manifest: ", (fs::path(dir) / f).string(),
               ": the clip has no subject id (convert it with divadata convert --subject ID)");
    ManifestEntry e;
    e.file = f;
    e.subject = c.subject_id;
    auto in = [&](const std::vector<std::string>& v) { return std::find(v.begin(), v.end(), c.subject_id) != v.end(); };
    e.split = in(test_subjects) ? "test" : in(val_subjects) ? "val" : "train";
    e.partial_body = c.partial_body;
    e.height_m = c.subject_height;
    e.frames = c.frames;
    e.fps = c.fps;
    std::vector<bool> present(c.category_names.size(), false);  // the categories the clip's frames use
    for (int32_t k : c.category)
      if (k >= 0 && size_t(k) < present.size()) present[size_t(k)] = true;
    for (size_t k = 0; k < present.size(); ++k)
      if (present[k]) e.categories.push_back(c.category_names[k]);
    seen.insert(c.subject_id);
    out.push_back(e);
  }
  for (const auto* list : {&test_subjects, &val_subjects})
    for (const std::string& t : *list)
      DIVA_CHECK(seen.count(t), "build_manifest: subject '", t, "' has no clip in ", dir);
  write_manifest((fs::path(dir) / "manifest.tsv").string(), out);
  return out;
}

std::string generator_stamp(const GenOptions& opt) {
  std::ostringstream s;
  s.precision(12);
  s << "seed = " << opt.seed << "\nsubjects = " << opt.subjects << "\ntest_subjects = " << opt.test_subjects
    << "\nval_subjects = " << opt.val_subjects << "\nhours = " << opt.hours << "\nclip_seconds = " << opt.clip_seconds
    << "\nfps = " << opt.clip.fps << "\nacc_noise = " << opt.clip.acc_noise
    << "\ncalibration = " << (opt.clip.calibration ? "true" : "false") << "\nclip_format = " << kClipFormatVersion
    << "\nbody_convention = " << kBodyConvention
    << "\n";
  return s.str();
}

std::vector<std::string> generator_mismatches(const std::string& dir, const GenOptions& opt) {
  const std::string path = (std::filesystem::path(dir) / "generator.txt").string();
  std::ifstream in(path);
  DIVA_CHECK(in.good(), "generator_mismatches: ", path, " is missing");
  auto parse = [](std::istream& is) {
    std::map<std::string, std::string> kv;
    std::string line;
    while (std::getline(is, line)) {
      const size_t eq = line.find(" = ");
      if (eq != std::string::npos) kv[line.substr(0, eq)] = line.substr(eq + 3);
    }
    return kv;
  };
  std::istringstream want_text(generator_stamp(opt));
  const auto have = parse(in), want = parse(want_text);
  std::vector<std::string> diff;
  for (const auto& [k, v] : want) {
    const auto it = have.find(k);
    const std::string h = it == have.end() ? "nothing" : it->second;
    if (h != v) diff.push_back(k + ": the folder has " + h + ", asked for " + v);
  }
  return diff;
}

GenSummary generate_dataset(const std::string& dir, const GenOptions& opt) {
  DIVA_CHECK(opt.subjects >= 1 && opt.test_subjects >= 0 && opt.val_subjects >= 0 &&
                 opt.test_subjects + opt.val_subjects < opt.subjects,
             "generate_dataset: need more subjects (", opt.subjects, ") than test (", opt.test_subjects,
             ") + validation (", opt.val_subjects, ") subjects");
  DIVA_CHECK(opt.hours > 0 && opt.clip_seconds >= 2, "generate_dataset: hours must be > 0 and clip_seconds >= 2");
  const auto t0 = std::chrono::steady_clock::now();
  std::filesystem::create_directories(dir);
  nn::Rng rng(opt.seed);
  std::vector<Subject> subjects;
  std::vector<std::string> split;
  for (int s = 0; s < opt.subjects; ++s) {
    char id[16];
    std::snprintf(id, sizeof id, "s%02d", s);
    nn::Rng srng = rng.split();
    subjects.push_back(sample_subject(id, srng));
    // The last subjects are held out: test first from the end, then validation.
    split.push_back(s >= opt.subjects - opt.test_subjects ? "test"
                    : s >= opt.subjects - opt.test_subjects - opt.val_subjects ? "val" : "train");
  }
  const int n_clips = std::max(1, int(std::ceil(opt.hours * 3600.0 / opt.clip_seconds)));
  // Categories are dealt round-robin from a per-dataset shuffled deck, so every category
  // appears even in a small dataset and every subject sees many of them.
  std::vector<int> deck(kNumCategories);
  for (int i = 0; i < kNumCategories; ++i) deck[i] = i;
  for (int i = kNumCategories - 1; i > 0; --i) std::swap(deck[i], deck[rng.randint(i + 1)]);
  const int per_clip = std::max(1, int(std::ceil(opt.clip_seconds / 7.0)));
  std::vector<std::vector<Category>> plans(n_clips);
  std::vector<uint64_t> seeds(n_clips);
  for (int c = 0; c < n_clips; ++c) {
    for (int a = 0; a < per_clip; ++a) plans[c].push_back(Category(deck[(c * per_clip + a) % kNumCategories]));
    seeds[c] = rng.next_u64();
  }
  GenSummary sum;
  sum.clips.resize(n_clips);
  GenClipOptions copt = opt.clip;
  copt.seconds = opt.clip_seconds;
  // Clips are generated in parallel in batches and written by this thread alone: HDF5
  // calls stay on one thread (Debian's HDF5 keeps per-thread error state, and the library
  // is not to be used concurrently), and memory holds one batch of clips at a time.
  std::string error;
  const int batch = 2 * std::max(1, omp_get_max_threads());
  for (int b0 = 0; b0 < n_clips && error.empty(); b0 += batch) {
    const int b1 = std::min(n_clips, b0 + batch);
    std::vector<Clip> made(size_t(b1 - b0));
#pragma omp parallel for schedule(dynamic, 1)
    for (int c = b0; c < b1; ++c) {
      try {
        char name[32];
        std::snprintf(name, sizeof name, "clip_%04d", c);
        made[size_t(c - b0)] = generate_clip(subjects[size_t(c % opt.subjects)], plans[size_t(c)], seeds[size_t(c)], copt, name);
      } catch (const std::exception& ex) {
#pragma omp critical(diva_gen_error)
        if (error.empty()) error = ex.what();
      }
    }
    if (!error.empty()) break;
    for (int c = b0; c < b1; ++c) {
      const Clip& clip = made[size_t(c - b0)];
      const int s = c % opt.subjects;
      ManifestEntry e;
      e.file = clip.name + ".h5";
      e.subject = subjects[size_t(s)].id, e.split = split[size_t(s)], e.height_m = subjects[size_t(s)].height;
      e.frames = clip.frames, e.fps = clip.fps;
      std::vector<bool> seen(kNumCategories, false);
      for (int32_t k : clip.category) seen[size_t(k)] = true;
      for (int k = 0; k < kNumCategories; ++k)
        if (seen[size_t(k)]) e.categories.push_back(category_names()[size_t(k)]);
      write_clip((std::filesystem::path(dir) / e.file).string(), clip);
      sum.clips[size_t(c)] = e;
    }
  }
  DIVA_CHECK(error.empty(), "generate_dataset: ", error);
  {  // before the manifest, which marks the dataset complete
    const std::string stamp = (std::filesystem::path(dir) / "generator.txt").string();
    std::ofstream out(stamp);
    out << generator_stamp(opt);
    DIVA_CHECK(out.good(), "generate_dataset: cannot write ", stamp);
  }
  write_manifest((std::filesystem::path(dir) / "manifest.tsv").string(), sum.clips);
  for (const auto& e : sum.clips) sum.seconds_of_motion += double(e.frames) / e.fps;
  sum.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return sum;
}

}  // namespace diva::data
