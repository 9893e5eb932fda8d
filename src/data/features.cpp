#include "data/features.h"

#include <cmath>
#include <cstring>

#include "model/networks.h"
#include "nn/error.h"
#include "nn/tape.h"

namespace diva::data {

using model::kNumSegments;
using model::kTrackerSegments;
namespace {
constexpr int J = kNumSegments;
}

Vec3 RefFrame::to_local(const Vec3& p) const { return dir_to_local(p - origin); }

Vec3 RefFrame::dir_to_local(const Vec3& v) const {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return Vec3(c * v.x() - s * v.z(), v.y(), s * v.x() + c * v.z());  // R_y(-yaw) v
}

FrameTable::FrameTable(const Clip& clip) : frames_(clip.frames), fps_(clip.fps) {
  DIVA_CHECK(clip.frames >= 1 && clip.fps > 0, "FrameTable: clip '", clip.name, "' has ", clip.frames,
             " frames at ", clip.fps, " Hz");
  int sensor[3];
  for (int k = 0; k < 3; ++k) {
    sensor[k] = clip.sensor_index(std::string(model::tracker_names()[k]));
    DIVA_CHECK(sensor[k] >= 0, "FrameTable: clip '", clip.name, "' has no ", model::tracker_names()[k],
               " sensor acceleration");
  }
  data_.assign(size_t(frames_) * kStride, 0.0f);
  category_ = clip.category;
  TrackerSample prev, cur;
  for (int64_t t = 0; t < frames_; ++t) {
    float* f = &data_[size_t(t) * kStride];
    for (int j = 0; j < J; ++j) {
      const Vec3 p = clip.pos(t, j);
      for (int d = 0; d < 3; ++d) f[kPos + j * 3 + d] = float(p[d]);
      model::matrix_to_6d(clip.rot(t, j), f + kRot + j * 6);
    }
    for (int k = 0; k < 3; ++k) {
      const int seg = kTrackerSegments[k];
      cur.pos[size_t(k)] = clip.pos(t, seg);
      cur.rot[size_t(k)] = clip.rot(t, seg);
      cur.acc[size_t(k)] = clip.acc(t, sensor[k]);
    }
    set_trackers(t, cur, t > 0 ? &prev : nullptr);
    f[kContacts] = clip.contacts[size_t(t) * 2];
    f[kContacts + 1] = clip.contacts[size_t(t) * 2 + 1];
    prev = cur;
  }
}

FrameTable::FrameTable(int64_t frames, double fps) : frames_(frames), fps_(fps) {
  DIVA_CHECK(frames >= 1 && fps > 0, "FrameTable: ", frames, " frames at ", fps, " Hz");
  data_.assign(size_t(frames_) * kStride, 0.0f);
  category_.assign(size_t(frames_), -1);
}

void FrameTable::set_trackers(int64_t t, const TrackerSample& cur, const TrackerSample* prev) {
  DIVA_CHECK(t >= 0 && t < frames_, "FrameTable::set_trackers: frame ", t, " outside ", frames_);
  float* f = &data_[size_t(t) * kStride];
  const double fps = fps_;
  for (int k = 0; k < 3; ++k) {
    const Vec3& p = cur.pos[size_t(k)];
    const Mat3& R = cur.rot[size_t(k)];
    for (int d = 0; d < 3; ++d) f[kTrkPos + k * 3 + d] = float(p[d]);
    model::matrix_to_6d(R, f + kTrkRot + k * 6);
    const Vec3 v = prev ? Vec3((p - prev->pos[size_t(k)]) * fps) : Vec3::Zero();
    const Mat3 dR = prev ? Mat3(prev->rot[size_t(k)].transpose() * R) : Mat3::Identity();
    for (int d = 0; d < 3; ++d) f[kTrkVel + k * 3 + d] = float(v[d]);
    model::matrix_to_6d(dR, f + kTrkDRot + k * 6);
    for (int d = 0; d < 3; ++d) f[kTrkAcc + k * 3 + d] = float(cur.acc[size_t(k)][d]);
  }
  const Vec3& head = cur.pos[0];
  const double yaw = model::yaw_of(cur.rot[0]);
  if (prev) {
    f[kHpVel + 0] = float((head.x() - prev->pos[0].x()) * fps);
    f[kHpVel + 1] = 0.0f;
    f[kHpVel + 2] = float((head.z() - prev->pos[0].z()) * fps);
  } else {
    f[kHpVel + 0] = f[kHpVel + 1] = f[kHpVel + 2] = 0.0f;
  }
  model::matrix_to_6d(model::rot_y(prev ? yaw - model::yaw_of(prev->rot[0]) : 0.0), f + kHpDRot);
  f[kHeadYaw] = float(std::sin(yaw));
  f[kHeadYaw + 1] = float(std::cos(yaw));
}

TrackerSample FrameTable::trackers(int64_t t) const {
  DIVA_CHECK(t >= 0 && t < frames_, "FrameTable::trackers: frame ", t, " outside ", frames_);
  const float* f = frame(t);
  TrackerSample s;
  for (int k = 0; k < 3; ++k) {
    s.pos[size_t(k)] = Vec3(f[kTrkPos + k * 3], f[kTrkPos + k * 3 + 1], f[kTrkPos + k * 3 + 2]);
    model::Vec6 d;
    for (int i = 0; i < 6; ++i) d[i] = f[kTrkRot + k * 6 + i];
    s.rot[size_t(k)] = model::sixd_to_matrix(d);
    s.acc[size_t(k)] = Vec3(f[kTrkAcc + k * 3], f[kTrkAcc + k * 3 + 1], f[kTrkAcc + k * 3 + 2]);
  }
  return s;
}

FrameTable::FrameTable(const FrameTable& src, int64_t begin, int64_t n) : frames_(n), fps_(src.fps_) {
  DIVA_CHECK(n >= 1 && begin >= 0 && begin + n <= src.frames_, "FrameTable: frames [", begin, ", ", begin + n,
             ") of a table of ", src.frames_);
  data_.assign(src.data_.begin() + begin * kStride, src.data_.begin() + (begin + n) * kStride);
  category_.assign(src.category_.begin() + begin, src.category_.begin() + begin + n);
}

void FrameTable::shift(int64_t n) {
  DIVA_CHECK(n >= 0 && n <= frames_, "FrameTable::shift: ", n, " of ", frames_, " frames");
  if (n == 0 || n == frames_) return;
  std::memmove(data_.data(), data_.data() + size_t(n) * kStride, size_t(frames_ - n) * kStride * sizeof(float));
  std::memmove(category_.data(), category_.data() + n, size_t(frames_ - n) * sizeof(int32_t));
}

WindowFrames reference_frames(const FrameTable& ft, int64_t start, const model::FeatureOptions& opt) {
  DIVA_CHECK(start >= 0 && start + kRawWindow <= ft.frames(), "reference_frames: window [", start, ", ",
             start + kRawWindow, ") outside the clip's ", ft.frames(), " frames");
  const float* mid = ft.frame(start + 1 + kMidFrame);
  const float* first = ft.frame(start + 1);
  const float* last = ft.frame(start + kWindow);
  const int h = FrameTable::kTrkPos;  // the head tracker, tracker 0
  WindowFrames w;
  w.proj.origin = Vec3(mid[h], 0.0, mid[h + 2]);
  w.proj.yaw = std::atan2(double(mid[FrameTable::kHeadYaw]), double(mid[FrameTable::kHeadYaw + 1]));
  w.traj.origin = w.proj.origin;
  const Vec3 d(double(last[h]) - first[h], 0.0, double(last[h + 2]) - first[h + 2]);
  const double n = d.norm(), eps = opt.traj_min_disp;
  const Vec3 fp = model::yaw_forward(w.proj.yaw);
  Vec3 v = d;
  if (opt.traj_fallback && n < eps) v += eps * (1 - n / eps) * (1 - n / eps) * fp;  // smooth fallback, see header
  w.traj.yaw = v.norm() > 1e-9 ? std::atan2(v.x(), v.z()) : w.proj.yaw;
  return w;
}

namespace {

// R_y(-yaw) applied to a direction stored as 3 floats, written to out.
inline void rot_dir(double c, double s, const float* v, float* out) {
  const double x = v[0], y = v[1], z = v[2];
  out[0] = float(c * x - s * z);
  out[1] = float(y);
  out[2] = float(s * x + c * z);
}
inline void rot_point(double c, double s, double ox, double oz, const float* p, float* out) {
  const double x = p[0] - ox, y = p[1], z = p[2] - oz;
  out[0] = float(c * x - s * z);
  out[1] = float(y);
  out[2] = float(s * x + c * z);
}

}  // namespace

void window_features(const FrameTable& ft, int64_t start, const RefFrame& ref, float* x, const model::FeatureOptions& opt) {
  const double c = std::cos(ref.yaw), s = std::sin(ref.yaw), ox = ref.origin.x(), oz = ref.origin.z();
  const float fps = float(ft.fps());
  for (int t = 0; t < kWindow; ++t) {
    const float* f = ft.frame(start + 1 + t);
    const float* f_prev = ft.frame(start + t);
    float* o = x + t * kFeatureDim;
    for (int k = 0; k < 3; ++k) {
      float* q = o + k * kTrackerDim;
      rot_point(c, s, ox, oz, f + FrameTable::kTrkPos + k * 3, q);
      rot_dir(c, s, f + FrameTable::kTrkRot + k * 6, q + 3);
      rot_dir(c, s, f + FrameTable::kTrkRot + k * 6 + 3, q + 6);
      rot_dir(c, s, f + FrameTable::kTrkVel + k * 3, q + 9);
      for (int d = 0; d < 6; ++d) q[12 + d] = f[FrameTable::kTrkDRot + k * 6 + d];
      switch (opt.accel) {
        case model::AccelSource::Imu: rot_dir(c, s, f + FrameTable::kTrkAcc + k * 3, q + 18); break;
        case model::AccelSource::FiniteDiff: {
          float a[3];
          for (int d = 0; d < 3; ++d)
            a[d] = (f[FrameTable::kTrkVel + k * 3 + d] - f_prev[FrameTable::kTrkVel + k * 3 + d]) * fps;
          rot_dir(c, s, a, q + 18);
          break;
        }
        case model::AccelSource::None: q[18] = q[19] = q[20] = 0.0f; break;
      }
    }
    float* hp = o + 3 * kTrackerDim;
    const float head_ground[3] = {f[FrameTable::kTrkPos], 0.0f, f[FrameTable::kTrkPos + 2]};
    rot_point(c, s, ox, oz, head_ground, hp);
    // Yaw of the projected head relative to the frame: alpha = psi - yaw.
    const double sp = f[FrameTable::kHeadYaw], cp = f[FrameTable::kHeadYaw + 1];
    const double ca = cp * c + sp * s, sa = sp * c - cp * s;
    hp[3] = float(ca), hp[4] = 0.0f, hp[5] = float(-sa);  // column 0 of R_y(alpha)
    hp[6] = 0.0f, hp[7] = 1.0f, hp[8] = 0.0f;            // column 1
    rot_dir(c, s, f + FrameTable::kHpVel, hp + 9);
    for (int d = 0; d < 6; ++d) hp[12 + d] = f[FrameTable::kHpDRot + d];
  }
}

void avatarposer_features(const FrameTable& ft, int64_t start, float* x) {
  DIVA_CHECK(start >= 0 && start + kRawWindow <= ft.frames(), "avatarposer_features: window [", start, ", ",
             start + kRawWindow, ") outside the clip's ", ft.frames(), " frames");
  const float dt = float(1.0 / ft.fps());
  for (int t = 0; t < kWindow; ++t) {
    const float* f = ft.frame(start + 1 + t);
    float* o = x + t * kAvatarPoserDim;
    for (int k = 0; k < 3; ++k) {
      for (int d = 0; d < 6; ++d) o[k * 6 + d] = f[FrameTable::kTrkRot + k * 6 + d];
      for (int d = 0; d < 6; ++d) o[18 + k * 6 + d] = f[FrameTable::kTrkDRot + k * 6 + d];
      for (int d = 0; d < 3; ++d) o[36 + k * 3 + d] = f[FrameTable::kTrkPos + k * 3 + d];
      for (int d = 0; d < 3; ++d) o[45 + k * 3 + d] = f[FrameTable::kTrkVel + k * 3 + d] * dt;  // m per frame
    }
  }
}

void window_targets(const FrameTable& ft, int64_t start, const RefFrame& ref, float* y, float* y_prev_lower) {
  const double c = std::cos(ref.yaw), s = std::sin(ref.yaw), ox = ref.origin.x(), oz = ref.origin.z();
  auto joint = [&](const float* f, int j, float* o) {
    rot_point(c, s, ox, oz, f + FrameTable::kPos + j * 3, o);
    rot_dir(c, s, f + FrameTable::kRot + j * 6, o + 3);
    rot_dir(c, s, f + FrameTable::kRot + j * 6 + 3, o + 6);
  };
  for (int t = 0; t < kWindow; ++t) {
    if (y) {
      const float* f = ft.frame(start + 1 + t);
      for (int j = 0; j < J; ++j) joint(f, j, y + t * kFullDim + j * kJointDim);
    }
    if (y_prev_lower) {
      const float* f = ft.frame(start + t);
      for (int j = model::kNumUpper; j < J; ++j)
        joint(f, j, y_prev_lower + t * kLowerDim + (j - model::kNumUpper) * kJointDim);
    }
  }
}

void window_contacts(const FrameTable& ft, int64_t start, float* contacts) {
  for (int t = 0; t < kWindow; ++t) {
    const float* f = ft.frame(start + 1 + t);
    contacts[t * 2] = f[FrameTable::kContacts];
    contacts[t * 2 + 1] = f[FrameTable::kContacts + 1];
  }
}

Mat3 traj_to_proj(const WindowFrames& w) { return model::rot_y(w.traj.yaw - w.proj.yaw); }

namespace {
inline void apply3(const Mat3& D, float* v) {
  const double x = v[0], y = v[1], z = v[2];
  v[0] = float(D(0, 0) * x + D(0, 1) * y + D(0, 2) * z);
  v[1] = float(D(1, 0) * x + D(1, 1) * y + D(1, 2) * z);
  v[2] = float(D(2, 0) * x + D(2, 1) * y + D(2, 2) * z);
}
}  // namespace

void targets_traj_to_proj(const Mat3& D, float* y, int T) {
  // Every joint block is three 3-vectors (position, column 0, column 1); all rotate.
  for (int i = 0; i < T * kFullDim; i += 3) apply3(D, y + i);
}

void features_traj_to_proj(const Mat3& D, float* x, int T) {
  for (int t = 0; t < T; ++t) {
    float* o = x + t * kFeatureDim;
    for (int k = 0; k < 3; ++k) {
      float* q = o + k * kTrackerDim;
      apply3(D, q), apply3(D, q + 3), apply3(D, q + 6), apply3(D, q + 9), apply3(D, q + 18);
    }
    float* hp = o + 3 * kTrackerDim;
    apply3(D, hp), apply3(D, hp + 3), apply3(D, hp + 6), apply3(D, hp + 9);
  }
}

void calibration_sample(const Clip& clip, float* x, float* y) {
  DIVA_CHECK(clip.has_calibration(), "calibration_sample: clip '", clip.name, "' has no calibration poses");
  for (int k = 0; k < kNumCalibrationPoses; ++k) {
    auto pos = [&](int j) {
      const double* p = &clip.calib_positions[(size_t(k) * J + j) * 3];
      return Vec3(p[0], p[1], p[2]);
    };
    auto rot = [&](int j) {
      const double* q = &clip.calib_orientations[(size_t(k) * J + j) * 4];
      return model::quat_to_matrix(Quat(q[0], q[1], q[2], q[3]));
    };
    // Each pose in its own ground-projected head frame (§3.3).
    RefFrame ref;
    const Vec3 head = pos(model::Head);
    ref.origin = Vec3(head.x(), 0, head.z());
    ref.yaw = model::yaw_of(rot(model::Head));
    const Mat3 Rt = ref.rotation().transpose();
    for (int i = 0; i < 3; ++i) {
      const int seg = kTrackerSegments[i];
      float* o = x + (k * 3 + i) * 9;
      const Vec3 p = ref.to_local(pos(seg));
      for (int d = 0; d < 3; ++d) o[d] = float(p[d]);
      model::matrix_to_6d(Mat3(Rt * rot(seg)), o + 3);
    }
  }
  for (int j = 1; j < J; ++j)
    for (int d = 0; d < 3; ++d) y[(j - 1) * 3 + d] = float(clip.offsets(j, d));
}

model::Offsets predict_skeleton(const model::CalibModel& calib, const Clip& clip) {
  DIVA_CHECK(clip.has_calibration(), "clip '", clip.name, "' has no calibration poses; DivaTrack* needs them");
  nn::Tensor x = nn::Tensor::empty({1, kNumCalibrationPoses, 3, 9});
  std::vector<float> y(size_t(kCalibJoints * 3));
  calibration_sample(clip, x.data<float>(), y.data());
  nn::NoGrad ng;
  nn::Tensor pred = calib.forward(x);
  model::Offsets off = model::Offsets::Zero();
  for (int j = 1; j < model::kNumSegments; ++j)
    for (int k = 0; k < 3; ++k) off(j, k) = pred.get((j - 1) * 3 + k);
  return off;
}

}  // namespace diva::data
