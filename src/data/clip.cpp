#include "data/clip.h"

#include <cmath>
#include <sstream>

#include "nn/error.h"
#include "nn/hdf5.h"

namespace diva::data {

using model::kNumSegments;
constexpr int J = kNumSegments;

const std::array<std::string, kNumCalibrationPoses>& calibration_pose_names() {
  static const std::array<std::string, kNumCalibrationPoses> n = {
      "t_pose", "a_pose", "i_pose", "elbows_bent_up", "elbows_bent_down", "bow_90"};
  return n;
}

const std::array<std::string, 3>& required_sensors() {
  static const std::array<std::string, 3> n = {"Head", "LeftHand", "RightHand"};
  return n;
}

const std::array<std::string, 4>& heel_toe_names() {
  static const std::array<std::string, 4> n = {"LeftFoot_Heel", "LeftFoot_Toe", "RightFoot_Heel",
                                               "RightFoot_Toe"};
  return n;
}

void Clip::resize(int64_t T, const std::vector<std::string>& sensor_names) {
  DIVA_CHECK(T >= 0, "Clip::resize: negative frame count ", T);
  frames = T;
  sensors = sensor_names;
  positions.assign(size_t(T) * J * 3, 0.0);
  orientations.assign(size_t(T) * J * 4, 0.0);
  for (int64_t i = 0; i < T * J; ++i) orientations[size_t(i) * 4] = 1.0;
  free_acc.assign(size_t(T) * sensors.size() * 3, 0.0);
  contacts.assign(size_t(T) * 2, 0);
  category.assign(size_t(T), 0);
  heel_toe.clear();
}

int Clip::sensor_index(const std::string& segment) const {
  for (size_t s = 0; s < sensors.size(); ++s)
    if (sensors[s] == segment) return int(s);
  return -1;
}

void Clip::set_pos(int64_t t, int j, const Vec3& v) {
  double* p = &positions[size_t(t * J + j) * 3];
  p[0] = v.x(), p[1] = v.y(), p[2] = v.z();
}
void Clip::set_quat(int64_t t, int j, const Quat& q) {
  double* p = &orientations[size_t(t * J + j) * 4];
  for (int k = 0; k < 4; ++k) p[k] = q[k];
}
void Clip::set_acc(int64_t t, int s, const Vec3& a) {
  double* p = &free_acc[size_t(t * int64_t(sensors.size()) + s) * 3];
  p[0] = a.x(), p[1] = a.y(), p[2] = a.z();
}

namespace {

// First non-finite element, or -1.
int64_t first_non_finite(const std::vector<double>& v) {
  for (size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i])) return int64_t(i);
  return -1;
}

void check_size(const std::string& where, const char* field, size_t got, int64_t expect,
                const char* shape) {
  DIVA_CHECK(int64_t(got) == expect, where, ": ", field, " has ", got, " values, expected ",
             expect, " = ", shape);
}

void check_finite(const std::string& where, const char* field, const std::vector<double>& v,
                  int64_t per_frame) {
  const int64_t i = first_non_finite(v);
  DIVA_CHECK(i < 0, where, ": ", field, " holds a NaN or Inf at frame ", i / std::max<int64_t>(per_frame, 1),
             " (flat index ", i, ")");
}

void check_quats(const std::string& where, const char* field, const std::vector<double>& q) {
  for (size_t i = 0; i + 3 < q.size(); i += 4) {
    const double n = std::sqrt(q[i] * q[i] + q[i + 1] * q[i + 1] + q[i + 2] * q[i + 2] + q[i + 3] * q[i + 3]);
    // float32 storage keeps |q| within ~1e-7 of 1; 1e-3 catches real corruption only.
    DIVA_CHECK(std::abs(n - 1.0) < 1e-3, where, ": ", field, " quaternion ", i / 4, " (frame ",
               i / 4 / J, ", segment ", model::segment_names()[(i / 4) % J], ") has norm ", n,
               ", expected unit length");
  }
}

}  // namespace

void validate_clip(const Clip& c, const std::string& where) {
  DIVA_CHECK(std::isfinite(c.fps) && c.fps > 0 && c.fps <= 10000, where, ": frame rate ", c.fps,
             " Hz, expected a positive rate (<= 10 kHz)");
  DIVA_CHECK(c.frames >= 1, where, ": clip has ", c.frames, " frames, expected at least 1");
  const int64_t T = c.frames, S = int64_t(c.sensors.size());
  check_size(where, "positions", c.positions.size(), T * J * 3, "(T, 23, 3)");
  check_size(where, "orientations", c.orientations.size(), T * J * 4, "(T, 23, 4)");
  check_size(where, "free_acceleration", c.free_acc.size(), T * S * 3, "(T, S, 3)");
  check_size(where, "contacts", c.contacts.size(), T * 2, "(T, 2)");
  if (!c.heel_toe.empty()) check_size(where, "heel_toe", c.heel_toe.size(), T * 4, "(T, 4)");
  check_size(where, "category", c.category.size(), T, "(T,)");
  check_finite(where, "positions", c.positions, J * 3);
  check_finite(where, "orientations", c.orientations, J * 4);
  check_finite(where, "free_acceleration", c.free_acc, S * 3);
  check_quats(where, "orientations", c.orientations);
  for (const auto& s : required_sensors())
    DIVA_CHECK(c.sensor_index(s) >= 0, where, ": sensor ", s,
               " is missing; every clip needs Head, LeftHand and RightHand accelerations");
  for (size_t i = 0; i < c.sensors.size(); ++i) {
    DIVA_CHECK(model::segment_index(c.sensors[i]) >= 0, where, ": sensor '", c.sensors[i], "' is not an Xsens segment name");
    for (size_t k = 0; k < i; ++k)
      DIVA_CHECK(c.sensors[k] != c.sensors[i], where, ": sensor '", c.sensors[i], "' is listed twice");
  }
  DIVA_CHECK(int64_t(c.category_names.size()) <= kMaxCategories, where, ": ", c.category_names.size(),
             " motion categories, at most ", kMaxCategories);
  for (size_t i = 0; i < c.contacts.size(); ++i)
    DIVA_CHECK(c.contacts[i] <= 1, where, ": contacts[", i, "] = ", int(c.contacts[i]), ", expected 0 or 1");
  for (size_t i = 0; i < c.heel_toe.size(); ++i)
    DIVA_CHECK(c.heel_toe[i] <= 1, where, ": heel_toe[", i, "] = ", int(c.heel_toe[i]), ", expected 0 or 1");
  DIVA_CHECK(!c.category_names.empty(), where, ": no motion category names");
  for (size_t i = 0; i < c.category.size(); ++i)
    DIVA_CHECK(c.category[i] >= 0 && c.category[i] < int32_t(c.category_names.size()), where,
               ": category[", i, "] = ", c.category[i], " outside [0, ", c.category_names.size(), ")");
  // Units: an adult's bones are all shorter than 1 m and the skeleton is not degenerate.
  // Centimetres (a common export mistake) fail here instead of training on nonsense.
  for (int j = 0; j < J; ++j) {
    const double l = c.offsets.row(j).norm();
    DIVA_CHECK(std::isfinite(l) && l < 1.0, where, ": offset of ", model::segment_names()[j],
               " is ", l, " m long, expected metres (< 1 m)");
  }
  DIVA_CHECK(c.offsets.row(model::RightUpperLeg).norm() > 1e-3 && c.offsets.row(model::Head).norm() > 1e-3,
             where, ": skeleton offsets are zero, expected the subject's bone offsets");
  {
    const model::ConventionCheck cc = model::check_convention(c.offsets);
    DIVA_CHECK(cc.ok, where, ": the offset of ", model::segment_names()[size_t(cc.segment)], " points ", cc.angle_deg,
               " degrees from its direction in the MVN v4 T-pose (at most ", cc.tolerance_deg,
               "): the orientations are not in the body convention of docs/FORMAT.md (identity = T-pose)");
  }
  DIVA_CHECK(c.subject_height == 0.0 || (c.subject_height > 0.5 && c.subject_height < 2.6), where,
             ": subject height ", c.subject_height, " m, expected metres in (0.5, 2.6) or 0 when unknown");
  double max_abs = 0;
  for (double v : c.positions) max_abs = std::max(max_abs, std::abs(v));
  DIVA_CHECK(max_abs < 1e4, where, ": positions reach ", max_abs, " m, expected metres");
  if (!c.calib_positions.empty() || !c.calib_orientations.empty()) {
    check_size(where, "calibration positions", c.calib_positions.size(), kNumCalibrationPoses * J * 3, "(6, 23, 3)");
    check_size(where, "calibration orientations", c.calib_orientations.size(), kNumCalibrationPoses * J * 4,
               "(6, 23, 4)");
    check_finite(where, "calibration positions", c.calib_positions, J * 3);
    check_quats(where, "calibration orientations", c.calib_orientations);
  }
}

namespace {

std::vector<float> to_f32(const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); }

}  // namespace

void write_clip(const std::string& path, const Clip& c) {
  validate_clip(c, "write_clip " + path);
  h5::write_atomically(path, [&](h5::File& f) {
    const int64_t T = c.frames, S = int64_t(c.sensors.size());
    f.set_attr("/", "format", std::string(kClipFormatName));
    f.set_attr("/", "format_version", kClipFormatVersion);
    f.set_attr("/", "name", c.name);
    f.set_attr("/", "source", c.source);
    f.set_attr("/", "fps", c.fps);
    f.set_attr("/", "frames", T);
    f.set_attr("/", "subject_id", c.subject_id);
    f.set_attr("/", "subject_height_m", c.subject_height);
    f.set_attr("/", "acc_derived", int64_t(c.acc_derived));
    f.set_attr("/", "contacts_derived", int64_t(c.contacts_derived));
    f.set_attr("/", "partial_body", int64_t(c.partial_body));
    f.set_attr("/", "body_convention", int64_t(model::kBodyConvention));
    f.set_attr("/", "units", std::string("m, m/s^2, quaternion w,x,y,z body->world, Y up"));

    std::vector<std::string> names(model::segment_names().begin(), model::segment_names().end());
    std::vector<int32_t> parents(model::segment_parents().begin(), model::segment_parents().end());
    f.write_strings("skeleton/segment_names", names);
    f.write("skeleton/parents", parents.data(), {J});
    f.write("skeleton/offsets", c.offsets.data(), {J, 3});

    f.write("motion/positions", to_f32(c.positions).data(), {T, J, 3});
    f.write("motion/orientations", to_f32(c.orientations).data(), {T, J, 4});
    f.write_strings("imu/sensor_names", c.sensors);
    f.write("imu/free_acceleration", to_f32(c.free_acc).data(), {T, S, 3});
    f.write("contacts/feet", c.contacts.data(), {T, 2});
    if (!c.heel_toe.empty()) {
      f.write("contacts/heel_toe", c.heel_toe.data(), {T, 4});
      std::vector<std::string> ht(heel_toe_names().begin(), heel_toe_names().end());
      f.write_strings("contacts/heel_toe_names", ht);
    }
    f.write("labels/category", c.category.data(), {T});
    f.write_strings("labels/category_names", c.category_names);
    if (c.has_calibration()) {
      f.write("calibration/positions", to_f32(c.calib_positions).data(), {kNumCalibrationPoses, J, 3});
      f.write("calibration/orientations", to_f32(c.calib_orientations).data(), {kNumCalibrationPoses, J, 4});
      std::vector<std::string> pn(calibration_pose_names().begin(), calibration_pose_names().end());
      f.write_strings("calibration/pose_names", pn);
    }
  });
}

Clip read_clip(const std::string& path, const ReadOptions& opt) {
  h5::File f = h5::File::open(path);
  const std::string where = "clip " + path;
  DIVA_CHECK(f.has_attr("/", "format") && f.attr_string("/", "format") == kClipFormatName, where,
             ": not a ", kClipFormatName, " file (attribute /format missing or different)");
  DIVA_CHECK(f.has_attr("/", "format_version"), where, ": attribute /format_version missing");
  const int64_t version = f.attr_int("/", "format_version");
  DIVA_CHECK(version != 1, where, ": clip format version 1 stores its names as variable-length strings, which this "
             "build does not read (damaged files crash libhdf5 there); write the clip again with this build: "
             "divadata convert for a recording, or delete a generated dataset's folder to regenerate it");
  DIVA_CHECK(version >= kClipOldestReadable && version <= kClipFormatVersion, where, ": clip format version ", version,
             ", this build reads versions ", kClipOldestReadable, " to ", kClipFormatVersion);
  DIVA_CHECK(f.superblock_version() >= 2, where, ": clip format version ", version,
             " is written in HDF5's 1.8 format (checksummed metadata), but the file has superblock version ",
             f.superblock_version(), " (not written by write_clip)");
  for (const char* a : {"fps", "frames", "source", "subject_id", "subject_height_m", "name"})
    DIVA_CHECK(f.has_attr("/", a), where, ": attribute /", a, " missing");

  Clip c;
  c.name = f.attr_string("/", "name");
  c.source = f.attr_string("/", "source");
  c.fps = f.attr_double("/", "fps");
  c.frames = f.attr_int("/", "frames");
  c.subject_id = f.attr_string("/", "subject_id");
  c.subject_height = f.attr_double("/", "subject_height_m");
  c.acc_derived = f.has_attr("/", "acc_derived") && f.attr_int("/", "acc_derived") != 0;
  c.contacts_derived = f.has_attr("/", "contacts_derived") && f.attr_int("/", "contacts_derived") != 0;
  c.partial_body = f.has_attr("/", "partial_body") && f.attr_int("/", "partial_body") != 0;
  DIVA_CHECK(c.frames >= 1 && c.frames <= kMaxClipFrames, where, ": attribute /frames = ", c.frames,
             ", expected a frame count in [1, ", kMaxClipFrames, "]");
  const int64_t T = c.frames;

  // Every read below names its full shape (S from the sensor names, at most one per
  // segment), so the file cannot make the reader allocate more than the schema allows.
  const auto names = f.read_strings("skeleton/segment_names", J);
  DIVA_CHECK(names.size() == size_t(J), where, ": /skeleton/segment_names has ", names.size(),
             " names, expected the 23 Xsens segments");
  for (int j = 0; j < J; ++j)
    DIVA_CHECK(names[j] == model::segment_names()[j], where, ": /skeleton/segment_names[", j, "] is '",
               names[j], "', expected '", model::segment_names()[j], "' (the 23 Xsens names in order)");
  const auto parents = f.read<int32_t>("skeleton/parents", {J});
  for (int j = 0; j < J; ++j)
    DIVA_CHECK(parents[j] == model::segment_parents()[j], where, ": /skeleton/parents[", j, "] = ",
               parents[j], ", expected ", model::segment_parents()[j]);
  const auto off = f.read<double>("skeleton/offsets", {J, 3});
  for (int j = 0; j < J; ++j)
    for (int k = 0; k < 3; ++k) c.offsets(j, k) = off[j * 3 + k];

  c.sensors = f.read_strings("imu/sensor_names", J);
  const int64_t S = int64_t(c.sensors.size());
  c.positions = f.read<double>("motion/positions", {T, J, 3});
  c.orientations = f.read<double>("motion/orientations", {T, J, 4});
  c.free_acc = f.read<double>("imu/free_acceleration", {T, S, 3});
  c.contacts = f.read<uint8_t>("contacts/feet", {T, 2});
  if (f.exists("contacts/heel_toe")) c.heel_toe = f.read<uint8_t>("contacts/heel_toe", {T, 4});
  c.category = f.read<int32_t>("labels/category", {T});
  c.category_names = f.read_strings("labels/category_names", kMaxCategories);
  if (f.exists("calibration")) {
    c.calib_positions = f.read<double>("calibration/positions", {kNumCalibrationPoses, J, 3});
    c.calib_orientations = f.read<double>("calibration/orientations", {kNumCalibrationPoses, J, 4});
  }
  const int64_t convention = f.has_attr("/", "body_convention") ? f.attr_int("/", "body_convention") : 1;
  DIVA_CHECK(convention <= model::kBodyConvention, where, ": body_convention ", convention, ", this build knows up to ",
             model::kBodyConvention);
  if (convention != model::kBodyConvention) {
    DIVA_CHECK(opt.migrate, where, ": written in body convention ", convention, " (before MVN v4 segment frames, "
               "docs/FORMAT.md); migrate it with divadata migrate, regenerate it (divadata gen) or re-convert it");
    migrate_clip(c, int(convention));
  }
  validate_clip(c, where);
  return c;
}

void transform_clip(Clip& c, double yaw, const Vec3& t) {
  DIVA_CHECK(std::abs(t.y()) < 1e-12, "transform_clip: translation must be horizontal, got y = ", t.y());
  const Mat3 R = model::rot_y(yaw);
  const Quat qy(std::cos(yaw / 2), 0, std::sin(yaw / 2), 0);
  auto move = [&](std::vector<double>& pos, std::vector<double>& ori) {
    for (size_t i = 0; i + 2 < pos.size(); i += 3) {
      const Vec3 p = R * Vec3(pos[i], pos[i + 1], pos[i + 2]) + t;
      pos[i] = p.x(), pos[i + 1] = p.y(), pos[i + 2] = p.z();
    }
    for (size_t i = 0; i + 3 < ori.size(); i += 4) {
      const Quat q = model::quat_multiply(qy, Quat(ori[i], ori[i + 1], ori[i + 2], ori[i + 3]));
      for (int k = 0; k < 4; ++k) ori[i + k] = q[k];
    }
  };
  move(c.positions, c.orientations);
  move(c.calib_positions, c.calib_orientations);
  for (size_t i = 0; i + 2 < c.free_acc.size(); i += 3) {
    const Vec3 a = R * Vec3(c.free_acc[i], c.free_acc[i + 1], c.free_acc[i + 2]);
    c.free_acc[i] = a.x(), c.free_acc[i + 1] = a.y(), c.free_acc[i + 2] = a.z();
  }
}

}  // namespace diva::data
