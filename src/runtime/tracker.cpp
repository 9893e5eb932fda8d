#include "runtime/tracker.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <exception>
#include <utility>
#include <vector>

#include "data/features.h"
#include "data/online.h"
#include "data/resample.h"
#include "data/synth.h"
#include "model/model_file.h"
#include "model/reconstruct.h"
#include "nn/checkpoint.h"
#include "nn/gemm.h"
#include "nn/hdf5.h"
#include "nn/kernels/kernels.h"
#include "nn/rng.h"

namespace diva {

using data::kFeatureDim;
using data::kLowerDim;
using data::kRawWindow;
using data::kWindow;
using model::Mat3;
using model::Quat;
using model::Vec3;
using nn::Tensor;

namespace {

constexpr double kMaxPosition = 1000.0;  // m: beyond this a sample is a glitch, not a person
constexpr double kMaxAcceleration = 1000.0;  // m/s^2 (~100 g)
constexpr double kSnap = 0.01;  // of a period: a tick this close to a sample takes the sample
constexpr int kRateWindow = 8;          // intervals whose median is the input's period
constexpr double kRateTolerance = 0.05;  // of the model's period

constexpr double kUnitTolerance = 0.05;  // |q| within 5 % of 1: normalised; beyond: held

bool finite3(const double* v) { return std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]); }

// Each component within `bound` (false for NaN), then the norm: squares of components
// bounded this way cannot overflow, where (1e200, 0, 0)'s norm would.
bool within(const double* v, double bound) {
  for (int i = 0; i < 3; ++i)
    if (!(std::abs(v[i]) <= bound)) return false;
  return std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) <= bound;
}

enum class SampleCheck { kOk, kUnusable, kRotationNotUnit };

SampleCheck check_sample(const DeviceSample& d) {
  if (!d.valid || !within(d.position, kMaxPosition) || !within(d.acceleration, kMaxAcceleration))
    return SampleCheck::kUnusable;
  for (double c : d.rotation)
    if (!std::isfinite(c)) return SampleCheck::kUnusable;
  for (double c : d.rotation)
    if (std::abs(c) > 1 + kUnitTolerance) return SampleCheck::kRotationNotUnit;  // its norm is too
  double q = 0;
  for (double c : d.rotation) q += c * c;
  // quat_to_matrix normalises; a quaternion far from unit length is a glitch, not a rotation.
  return std::abs(std::sqrt(q) - 1) <= kUnitTolerance ? SampleCheck::kOk : SampleCheck::kRotationNotUnit;
}

bool usable(const DeviceSample& d) { return check_sample(d) == SampleCheck::kOk; }


// The bounds keep one push's work bounded: at most fps x max_gap ticks (10^4) enter the
// window, at most 64 of them run the network.
void check_options(const TrackerOptions& o) {
  DIVA_CHECK(std::isfinite(o.fps) && o.fps >= 0 && o.fps <= 1000, "Tracker: fps ", o.fps,
             " must be the model's rate in (0, 1000], or 0: the checkpoint's training rate");
  DIVA_CHECK(std::isfinite(o.max_gap) && o.max_gap > 0 && o.max_gap <= 10, "Tracker: max_gap ", o.max_gap,
             " s must be in (0, 10]");
  DIVA_CHECK(o.threads >= 0 && o.threads <= 1024, "Tracker: threads ", o.threads, " must be in [0, 1024]");
  DIVA_CHECK(o.max_forwards_per_push >= 1 && o.max_forwards_per_push <= 64, "Tracker: max_forwards_per_push ",
             o.max_forwards_per_push, " must be in [1, 64]");
}

}  // namespace

struct Tracker::Impl {
  TrackerOptions opt;
  std::string source;
  model::LoadedFModel lm;
  bool use_contacts = true;
  model::FeatureOptions features;  // the checkpoint's acceleration source
  model::Offsets skeleton = data::default_skeleton();
  model::Positions neutral;  // the skeleton in its neutral pose (model::i_pose), pelvis at the origin

  // The window: 30 raw frames, the newest last. Its tracker slots are filled by the data
  // layer's FrameTable::set_trackers, so the features are those of training.
  data::FrameTable table{kRawWindow, 60.0};
  bool started = false;
  int64_t real_frames = 0;       // ticks since (re)start; < 30: padded start-up frames remain
  data::TrackerSample tick_prev;  // the newest tick's sample (velocities of the next one)
  // Input clock.
  double last_time = 0;
  data::TrackerSample last_in;   // the last accepted input sample (after holding)
  double anchor = 0;             // tick k is at anchor + k / fps
  int64_t next_tick = 0;
  // Held device poses.
  std::array<bool, 3> seen{};
  data::TrackerSample last_good;

  // Lower-body feedback (§3.5): the previous window's prediction and its frames.
  data::LowerFeedback prev;
  bool has_prev = false;
  nn::Rng zrng;

  data::WindowInputs win;    // the newest window's network inputs (batch 1), reused every tick
  model::FModelOut fwd;      // the network's outputs of the newest tick (model::FModel::forward_last_frame)
  std::unique_ptr<NetworkWindow> window;  // with opt.keep_window: its inputs and outputs
  TrackerPose pose;          // returned by reference
  bool has_pose = false;

  void init(model::LoadedFModel loaded, const TrackerOptions& o, std::string src) {
    check_options(o);
    opt = o;
    source = std::move(src);
    lm = std::move(loaded);
    DIVA_CHECK(lm.model->options.frames == kWindow, source, ": the model's window is ", lm.model->options.frames,
               " frames; the runtime provides ", kWindow);
    DIVA_CHECK(!lm.model->is_baseline(), source, ": model.arch is ", model::arch_name(lm.model->options.arch),
               "; the runtime runs DivaTrack models (evaluate the baseline with divaeval)");
    DIVA_CHECK(lm.model->blend, source, ": model.streams is ", model::streams_name(lm.model->options.streams),
               "; the runtime runs two-stream DivaTrack models (evaluate a single stream with divaeval)");
    DIVA_CHECK(lm.fps <= 1000, source, ": the model was trained at ", lm.fps, " Hz; the runtime runs models of at most 1000 Hz");
    DIVA_CHECK(opt.fps == 0 || std::abs(opt.fps - lm.fps) < 1e-6 * lm.fps, source, ": the model was trained at ", lm.fps,
               " Hz; TrackerOptions::fps = ", opt.fps, " (leave it 0; input at other rates needs resample = true)");
    opt.fps = lm.fps;
    model::check_model_convention(lm.body_convention, source);
    use_contacts = lm.config.use_contacts;
    features = lm.config.features;
    table = data::FrameTable(kRawWindow, opt.fps);
    win.resize(1);
    set_skeleton(data::default_skeleton());
    reset();
  }

  void set_skeleton(const model::Offsets& off) {
    for (int j = 0; j < model::kNumSegments; ++j)
      for (int k = 0; k < 3; ++k)
        DIVA_CHECK(std::isfinite(off(j, k)) && std::abs(off(j, k)) < 10.0, "Tracker: skeleton offset (", j, ", ", k,
                   ") = ", off(j, k), " m is not a bone");
    skeleton = off;
    skeleton.row(0).setZero();
    neutral = model::positions_from_global(Vec3::Zero(), model::i_pose(), skeleton);
  }

  // The input's rate (resample off): intervals between consecutive pushes.
  double prev_push = std::nan("");
  std::array<double, kRateWindow> gaps{};
  int n_gaps = 0;

  bool rate_ok(double t) {
    if (opt.resample) return true;
    if (std::isfinite(prev_push) && t > prev_push) gaps[size_t(n_gaps++ % kRateWindow)] = t - prev_push;
    prev_push = t;
    const int n = std::min(n_gaps, kRateWindow);
    if (n < 4) return true;
    std::array<double, kRateWindow> g = gaps;
    std::nth_element(g.begin(), g.begin() + n / 2, g.begin() + n);
    const double period = 1.0 / opt.fps;
    return std::abs(g[size_t(n / 2)] - period) <= kRateTolerance * period;
  }

  void reset() {
    prev_push = std::nan("");
    n_gaps = 0;
    started = false;
    real_frames = 0;
    seen = {};
    has_prev = false;
    has_pose = false;
    zrng.reseed(opt.seed);
    window.reset();
    pose = TrackerPose{};
  }

  // The device samples of a frame, unusable ones replaced by the held pose.
  data::TrackerSample accept(const TrackerFrame& f, uint32_t& status) {
    data::TrackerSample s;
    for (int k = 0; k < 3; ++k) {
      const DeviceSample& d = f.device[k];
      const size_t i = size_t(k);
      const SampleCheck c = check_sample(d);
      if (c == SampleCheck::kRotationNotUnit) status |= kRotationNotUnit;
      if (c == SampleCheck::kOk) {
        s.pos[i] = Vec3(d.position[0], d.position[1], d.position[2]);
        s.rot[i] = model::quat_to_matrix(Quat(d.rotation[0], d.rotation[1], d.rotation[2], d.rotation[3]));
        s.acc[i] = Vec3(d.acceleration[0], d.acceleration[1], d.acceleration[2]);
        last_good.pos[i] = s.pos[i];
        last_good.rot[i] = s.rot[i];
        seen[i] = true;
        continue;
      }
      status |= kHeldHead << k;
      s.acc[i] = Vec3::Zero();  // a held device does not accelerate
      if (seen[i]) {
        s.pos[i] = last_good.pos[i];
        s.rot[i] = last_good.rot[i];
      }
    }
    // A hand never seen hangs beside the head as in the neutral pose, turned with its yaw.
    if (seen[0])
      for (int k = 1; k < 3; ++k)
        if (!seen[size_t(k)]) {
          const Mat3 R = model::rot_y(model::yaw_of(s.rot[0]));
          s.pos[size_t(k)] = s.pos[0] + R * (neutral[size_t(model::kTrackerSegments[size_t(k)])] - neutral[model::Head]);
          s.rot[size_t(k)] = R * model::i_pose()[size_t(model::kTrackerSegments[size_t(k)])];
        }
    return s;
  }

  // Starts (or restarts) the history at this sample: 29 still frames of it before it.
  void start(const data::TrackerSample& s, double t) {
    data::TrackerSample pad = s;
    for (auto& a : pad.acc) a.setZero();
    for (int64_t r = 0; r + 1 < kRawWindow; ++r) table.set_trackers(r, pad, r ? &pad : nullptr);
    table.set_trackers(kRawWindow - 1, s, &pad);
    tick_prev = s;
    real_frames = 1;
    has_prev = false;
    started = true;
    anchor = t;
    next_tick = 1;
    last_time = t;
    last_in = s;
  }

  void append(const data::TrackerSample& s) {
    table.shift(1);
    table.set_trackers(kRawWindow - 1, s, &tick_prev);
    tick_prev = s;
    ++real_frames;
  }

  data::TrackerSample interpolate(const data::TrackerSample& a, const data::TrackerSample& b, double w) const {
    data::TrackerSample s;
    for (size_t k = 0; k < 3; ++k) {
      s.pos[k] = (1 - w) * a.pos[k] + w * b.pos[k];
      s.acc[k] = (1 - w) * a.acc[k] + w * b.acc[k];
      s.rot[k] = model::quat_to_matrix(data::slerp(model::matrix_to_quat(a.rot[k]), model::matrix_to_quat(b.rot[k]), w));
    }
    return s;
  }

  // The network on the current window; false when its output cannot be used.
  bool run_window(double tick_time) {
    model::FModel& m = *lm.model;
    if (real_frames == kRawWindow) has_prev = false;  // the protocol's first window (evaluate_online)
    const bool warm = real_frames < kRawWindow;
    win.set(0, table, 0, features, has_prev ? &prev : nullptr);
    // Start-up windows are not the protocol's: they take the mean (z = 0) and draw nothing,
    // so seeded draws line up with evaluate_online's from the first real window on.
    const bool draw = opt.sample_z && !warm;
    const model::FModelInputs in = win.model_inputs(use_contacts, draw ? &zrng : nullptr, m.options.latent);
    // The two P-Models, then the B-Model's two decoders, on two threads when asked (they
    // share nothing, §3.7, so at batch 1 this beats splitting each small product); else
    // threaded products.
    fwd = m.forward_last_frame(in, opt.threads >= 2 && opt.parallel_streams);
    if (opt.keep_window) keep(tick_time, draw);

    const float* full = fwd.full.data<float>();
    const float* cb = fwd.contact.data<float>();
    const float* lower_p = fwd.proj.lower.data<float>();
    const float* lower_t = fwd.traj.lower.data<float>();
    auto finite = [](const float* p, int n) {
      for (int i = 0; i < n; ++i)
        if (!std::isfinite(p[i])) return false;
      return true;
    };
    if (!finite(full, data::kFullDim) || !finite(cb, 2) || !finite(lower_p, kWindow * kLowerDim) ||
        !finite(lower_t, kWindow * kLowerDim))
      return false;
    const model::Pose pw = win.world_pose(0, full, skeleton);
    TrackerPose p;
    p.time = tick_time;
    for (int j = 0; j < model::kNumSegments; ++j) {
      const Vec3& pos = pw.pos[size_t(j)];
      const Quat q = model::matrix_to_quat(pw.rot[size_t(j)]);
      for (int k = 0; k < 3; ++k) p.joint[j].position[k] = pos[k];
      for (int k = 0; k < 4; ++k) p.joint[j].rotation[k] = q[k];
      if (!finite3(p.joint[j].position) || !std::isfinite(q.sum())) return false;
    }
    p.contact[0] = cb[0];
    p.contact[1] = cb[1];
    prev.keep(lower_p, lower_t, win.frames[0]);
    has_prev = true;
    p.status = warm ? uint32_t(kWarmingUp) : 0u;
    pose = p;
    has_pose = true;
    return true;
  }

  void keep(double tick_time, bool sampled_z) {
    static_assert(NetworkWindow::kFrames == kWindow && NetworkWindow::kFeatures == kFeatureDim &&
                      NetworkWindow::kLower == kLowerDim && NetworkWindow::kFull == data::kFullDim,
                  "NetworkWindow's sizes are the network's");
    if (!window) window = std::make_unique<NetworkWindow>();
    NetworkWindow& w = *window;
    auto copy = [](const Tensor& t, float* dst) { std::copy(t.data<float>(), t.data<float>() + t.numel(), dst); };
    copy(win.x_proj, &w.x_proj[0][0]);
    copy(win.x_traj, &w.x_traj[0][0]);
    copy(win.prev_lower_proj, &w.prev_lower_proj[0][0]);
    copy(win.prev_lower_traj, &w.prev_lower_traj[0][0]);
    copy(win.traj_to_proj, &w.traj_to_proj[0][0]);
    copy(fwd.full, w.full);
    copy(fwd.contact, w.contact);
    copy(fwd.proj.lower, &w.lower_proj[0][0]);
    copy(fwd.traj.lower, &w.lower_traj[0][0]);
    w.sampled_z = sampled_z;
    w.time = tick_time;
  }

  // The skeleton standing at the origin (no head seen), or under the head when there is one.
  void neutral_pose(const Vec3* head, double t) {
    Vec3 root(0, 0, 0);
    if (head) {
      root = *head - neutral[model::Head];
    } else {
      double lowest = 0;
      for (const Vec3& p : neutral) lowest = std::min(lowest, p.y());
      root.y() = -lowest;
    }
    pose.time = t;
    for (int j = 0; j < model::kNumSegments; ++j) {
      for (int k = 0; k < 3; ++k) pose.joint[j].position[k] = neutral[size_t(j)][k] + root[k];
      const Quat q = model::matrix_to_quat(model::i_pose()[size_t(j)]);
      for (int k = 0; k < 4; ++k) pose.joint[j].rotation[k] = q[k];
    }
    pose.contact[0] = pose.contact[1] = 0;
  }

  const TrackerPose& push(const TrackerFrame& f) {
    uint32_t status = 0;
    if (!std::isfinite(f.time)) return repeat(kIgnored);
    if (!rate_ok(f.time)) return repeat(kRateMismatch);
    const data::TrackerSample s = accept(f, status);
    if (!seen[0]) {
      neutral_pose(nullptr, f.time);
      pose.status = status | kNoTracking;
      pose.ticks = 0;
      has_pose = false;
      return pose;
    }
    const double period = 1.0 / opt.fps, tol = kSnap * period;
    // The ticks this frame reaches, and where each lies between the last sample and this one.
    int ticks = 0;
    int64_t first_tick = 0;
    const bool in_range = std::abs(f.time) <= kTrackerMaxTime;
    if (!started || !in_range || f.time < last_time - 1e-9 || f.time - last_time > opt.max_gap) {
      if (started) status |= kRestarted;
      start(s, f.time);
      ticks = -1;  // the start tick is this sample; the window is already filled
    } else {
      // Relative to the anchor, so the clock keeps its resolution however large the
      // timestamps (within kTrackerMaxTime); at most max_gap x fps ticks.
      first_tick = next_tick;
      const double since = f.time - anchor;
      while (double(next_tick) * period <= since + tol) ++next_tick;
      ticks = int(next_tick - first_tick);
    }
    bool ok = true;
    if (ticks == -1) {
      ok = run_guarded(f.time);
      ticks = 1;
    } else if (ticks > 0) {
      for (int64_t k = first_tick; k < next_tick; ++k) {
        const double tau = anchor + double(k) * period;
        const double w = std::abs(tau - f.time) <= tol ? 1.0 : std::clamp((tau - last_time) / (f.time - last_time), 0.0, 1.0);
        append(w == 1.0 ? s : interpolate(last_in, s, w));
        if (next_tick - k > opt.max_forwards_per_push) {
          has_prev = false;  // the feedback would skip ticks: restart it (§3.5's dropout)
          continue;
        }
        ok = run_guarded(tau);
      }
    }
    last_time = f.time;
    last_in = s;
    if (ticks == 0) return repeat(status);
    if (!ok) {
      has_prev = false;
      if (!has_pose) neutral_pose(&s.pos[0], f.time);
      status |= kModelFallback;
    }
    pose.status = (ok ? (pose.status & kWarmingUp) : (real_frames < kRawWindow ? uint32_t(kWarmingUp) : 0u)) | status;
    pose.ticks = ticks;
    return pose;
  }

  bool run_guarded(double t) {
    try {
      return run_window(t);
    } catch (const std::exception&) {
      return false;  // e.g. degenerate 6D columns from a diverged model: never crash live
    }
  }

  const TrackerPose& repeat(uint32_t status) {
    if (!has_pose) neutral_pose(seen[0] ? &last_good.pos[0] : nullptr, pose.time);
    pose.status = (pose.status & (kWarmingUp | kNoTracking)) | status | kRepeated;
    pose.ticks = 0;
    return pose;
  }
};

Tracker::Tracker(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Tracker::Tracker(Tracker&&) noexcept = default;
Tracker& Tracker::operator=(Tracker&&) noexcept = default;
Tracker::~Tracker() = default;

Tracker Tracker::from_file(const std::string& checkpoint, const TrackerOptions& opt) {
  auto impl = std::make_unique<Impl>();
  impl->init(model::load_fmodel(h5::File::open(checkpoint)), opt, checkpoint);
  return Tracker(std::move(impl));
}

Tracker Tracker::from_memory(const void* data, size_t size, const TrackerOptions& opt, const std::string& name) {
  auto impl = std::make_unique<Impl>();
  impl->init(model::load_fmodel(h5::File::open_image(data, size, name)), opt, name);
  return Tracker(std::move(impl));
}

namespace {
model::Offsets calibrated(const CalibrationPoses& poses, const model::CalibModel& calib) {
  // The poses as a clip's calibration block, so the calibration model sees exactly the
  // inputs it was trained on (data::calibration_sample via data::predict_skeleton).
  data::Clip c;
  c.name = "calibration";
  const int J = model::kNumSegments;
  c.calib_positions.assign(size_t(data::kNumCalibrationPoses * J * 3), 0.0);
  c.calib_orientations.assign(size_t(data::kNumCalibrationPoses * J * 4), 0.0);
  for (int p = 0; p < data::kNumCalibrationPoses; ++p)
    for (int k = 0; k < 3; ++k) {
      const DeviceSample& d = poses.pose[p][k];
      DIVA_CHECK(usable(d), "calibrate: pose ", p, " (", data::calibration_pose_names()[size_t(p)], "), ",
                 model::tracker_names()[size_t(k)], ": missing, non-finite or out-of-bounds sample, or a quaternion "
                 "more than 5 % from unit length");
      const int seg = model::kTrackerSegments[size_t(k)];
      for (int i = 0; i < 3; ++i) c.calib_positions[size_t((p * J + seg) * 3 + i)] = d.position[i];
      for (int i = 0; i < 4; ++i) c.calib_orientations[size_t((p * J + seg) * 4 + i)] = d.rotation[i];
    }
  return data::predict_skeleton(calib, c);
}
}  // namespace

void Tracker::calibrate(const CalibrationPoses& poses, const std::string& calib_checkpoint) {
  impl_->set_skeleton(calibrated(poses, *model::load_calib(h5::File::open(calib_checkpoint)).model));
}

void Tracker::calibrate(const CalibrationPoses& poses, const void* image, size_t size, const std::string& name) {
  impl_->set_skeleton(calibrated(poses, *model::load_calib(h5::File::open_image(image, size, name)).model));
}

void Tracker::set_skeleton(const double offsets[kTrackerJoints][3]) {
  model::Offsets o;
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) o(j, k) = offsets[j][k];
  impl_->set_skeleton(o);
}

void Tracker::skeleton(double offsets[kTrackerJoints][3]) const {
  for (int j = 0; j < kTrackerJoints; ++j)
    for (int k = 0; k < 3; ++k) offsets[j][k] = impl_->skeleton(j, k);
}

const TrackerPose& Tracker::push(const TrackerFrame& frame) {
  // The push's products and loops on opt.threads threads: the calling thread's setting for
  // this call alone, put back on return; nothing of the process, nor of another thread.
  const nn::ThreadScope threads(impl_->opt.threads);
  try {
    return impl_->push(frame);
  } catch (const std::exception&) {
    // Only resource exhaustion gets here (bad input is handled above): keep going.
    impl_->has_prev = false;
    return impl_->repeat(kModelFallback);
  }
}

void Tracker::reset() { impl_->reset(); }

const NetworkWindow* Tracker::last_window() const { return impl_->window.get(); }

TrackerInfo Tracker::info() const {
  TrackerInfo i;
  i.source = impl_->source;
  i.config_name = impl_->lm.config.name;
  i.step = impl_->lm.step;
  i.parameters = impl_->lm.model->num_parameters();
  i.dim = impl_->lm.model->options.dim;
  i.layers = impl_->lm.model->options.layers;
  i.heads = impl_->lm.model->options.heads;
  i.kernels = nn::kernels::info();
  i.fps = impl_->opt.fps;
  return i;
}

const TrackerOptions& Tracker::options() const { return impl_->opt; }

const char* Tracker::joint_name(int j) {
  if (j < 0 || j >= kTrackerJoints) return "";
  return model::segment_names()[size_t(j)].data();
}

}  // namespace diva
