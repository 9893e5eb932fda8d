#pragma once
// A motion clip in memory, and its HDF5 file (one clip per file; schema in docs/FORMAT.md).
//
// Everything is in our world frame (Y up, metres, ground at y = 0; model/rotation.h).
// Shapes: T frames, J = 23 segments, S sensors. Arrays are flat, row-major, outermost
// first, in double precision in memory (features difference positions at 60 Hz, where
// float32 rounding would already show at 1e-5); the file stores float32.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "model/skeleton.h"

namespace diva::data {

using model::Mat3;
using model::Quat;
using model::Vec3;

inline constexpr const char* kClipFormatName = "divatrack-clip";
// Versions (docs/FORMAT.md, "Versions"); write_clip writes the newest, read_clip reads
// kClipOldestReadable .. kClipFormatVersion and refuses others naming the version.
//   1  names as variable-length strings, HDF5 1.6 file format: refused (reading those
//      strings goes through libhdf5's global heap, which damaged files crash).
//   2  names as fixed-length strings, HDF5 1.8 file format (checksummed metadata).
// A new version adds a line here and a case to read_clip (what it reads differently, and
// the default an older file gets for anything new).
inline constexpr int64_t kClipFormatVersion = 2;
inline constexpr int64_t kClipOldestReadable = 2;
// Bounds on what a clip file may declare, checked before anything is allocated.
inline constexpr int64_t kMaxClipFrames = int64_t(1) << 28;  // 52 days at 60 Hz
inline constexpr int64_t kMaxCategories = 4096;
inline constexpr int kNumCalibrationPoses = 6;
// Fig. 4 order: T-pose, A-pose, I-pose, elbows bent up, elbows bent down, 90 degree bow.
const std::array<std::string, kNumCalibrationPoses>& calibration_pose_names();
// Sensors every clip must carry (the three trackers, §3.1).
const std::array<std::string, 3>& required_sensors();
// The raw heel/toe contact channels, in MVNX <footContactDefinition> order.
const std::array<std::string, 4>& heel_toe_names();

struct Clip {
  std::string name;               // e.g. "s03_c0012"
  std::string source = "synthetic";  // synthetic | mvnx | bvh
  double fps = 60.0;
  int64_t frames = 0;

  std::string subject_id;
  double subject_height = 0.0;    // metres; 0 when unknown
  model::Offsets offsets = model::Offsets::Zero();  // (J, 3), metres, parent frame

  std::vector<double> positions;     // (T, J, 3) segment origins, world
  std::vector<double> orientations;  // (T, J, 4) quaternion w, x, y, z, body -> world

  std::vector<std::string> sensors;  // S segment names carrying an IMU
  std::vector<double> free_acc;      // (T, S, 3) m/s^2, world frame, gravity removed

  std::vector<uint8_t> contacts;     // (T, 2) left foot, right foot: 1 = in contact
  std::vector<uint8_t> heel_toe;     // (T, 4) heel_toe_names() order; empty when unknown

  // The six calibration poses of the subject (§3.3), empty when unknown.
  std::vector<double> calib_positions;     // (6, J, 3)
  std::vector<double> calib_orientations;  // (6, J, 4)

  std::vector<std::string> category_names;  // K motion categories present in the clip
  std::vector<int32_t> category;            // (T,) index into category_names

  // Channels not measured but derived (and by what), so no one mistakes them for sensor data.
  bool acc_derived = false;
  bool contacts_derived = false;
  // Imported from a partial MVN configuration (UpperBody / LowerBody) with --allow-partial:
  // the missing half of the body is MVN's guess, not ground truth.
  bool partial_body = false;

  // Allocates every per-frame array for T frames and the given sensors (zero-filled).
  void resize(int64_t T, const std::vector<std::string>& sensor_names);
  bool has_calibration() const { return !calib_positions.empty(); }
  int sensor_index(const std::string& segment) const;  // -1 when absent

  Vec3 pos(int64_t t, int j) const {
    const double* p = &positions[(t * model::kNumSegments + j) * 3];
    return Vec3(p[0], p[1], p[2]);
  }
  Quat quat(int64_t t, int j) const {
    const double* q = &orientations[(t * model::kNumSegments + j) * 4];
    return Quat(q[0], q[1], q[2], q[3]);
  }
  Mat3 rot(int64_t t, int j) const { return model::quat_to_matrix(quat(t, j)); }
  Vec3 acc(int64_t t, int s) const {
    const double* a = &free_acc[(t * int64_t(sensors.size()) + s) * 3];
    return Vec3(a[0], a[1], a[2]);
  }
  void set_pos(int64_t t, int j, const Vec3& v);
  void set_quat(int64_t t, int j, const Quat& q);
  void set_acc(int64_t t, int s, const Vec3& a);
};

// Checks every invariant of a clip (shapes agree with the frame count, unit quaternions,
// finite values, positive frame rate, metres not centimetres, required sensors, 0/1
// contacts, category indices in range). Throws diva::Error naming `where` and the field.
void validate_clip(const Clip& clip, const std::string& where);

// Writes atomically (temp file + rename); validates first, so no invalid clip reaches disk.
// Every clip is in the current body convention (model::kBodyConvention, recorded as the
// root attribute body_convention).
void write_clip(const std::string& path, const Clip& clip);
struct ReadOptions {
  // A clip of an older body convention (no body_convention attribute: 1) is refused with
  // a message, or re-expressed in the current one (migrate_clip) when this is set.
  bool migrate = false;
};
// Reads and validates; every problem is one diva::Error naming the file and the dataset.
Clip read_clip(const std::string& path, const ReadOptions& opt = {});

// Re-expresses a clip written in body convention `from` in the current one, in place
// (src/data/convention.cpp), and says what it did. Convention 1 clips come in two kinds:
// generated ones, whose arm frames hung the arms down at identity (their orientations and
// arm offsets are turned into MVN v4's), and clips converted from MVN v4 files or T-pose
// BVH, already in v4's frames (only their stamp changes). Which one a clip is, its
// offsets tell; a clip that follows neither is refused (re-convert it from its source).
std::string migrate_clip(Clip& clip, int from);

// Re-expresses a whole clip under a rigid motion about the vertical: p -> R p + t with R
// a yaw rotation and t horizontal (used for augmentation and invariance tests).
void transform_clip(Clip& clip, double yaw, const Vec3& translation);
// Duration in seconds.
inline double clip_duration(const Clip& c) { return c.fps > 0 ? double(c.frames) / c.fps : 0.0; }

}  // namespace diva::data
