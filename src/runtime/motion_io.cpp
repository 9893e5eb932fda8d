#include "runtime/motion_io.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>

#include "data/derive.h"
#include "data/export.h"
#include "data/import.h"
#include "nn/error.h"
#include "nn/file_io.h"

namespace diva::runtime {

using model::Vec3;

namespace {

const char* const kDevicePrefix[3] = {"head", "lhand", "rhand"};

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> cells(1);
  for (char c : line) {
    if (c == ',') cells.emplace_back();
    else if (c != '\r' && c != '\n' && c != ' ' && c != '\t') cells.back().push_back(c);
  }
  return cells;
}

// A number, or NaN for an empty / "nan" cell; false when the cell is neither.
bool cell_value(const std::string& s, double& v) {
  if (s.empty() || s == "nan" || s == "NaN" || s == "NAN") {
    v = std::nan("");
    return true;
  }
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end && *end == '\0';
}

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

// The poses as a clip's motion channels (positions, orientations, contacts at 0.5).
data::Clip motion_clip(const PoseSequence& seq, const std::string& name) {
  data::Clip c;
  c.name = name;
  c.source = "divatrack";
  c.fps = seq.fps;
  c.subject_id = "tracked";
  c.offsets = seq.skeleton;
  const int64_t T = int64_t(seq.poses.size());
  c.resize(T, {data::required_sensors().begin(), data::required_sensors().end()});
  c.category_names = {"predicted"};
  for (int64_t t = 0; t < T; ++t) {
    const TrackerPose& p = seq.poses[size_t(t)];
    for (int j = 0; j < model::kNumSegments; ++j) {
      const JointTransform& jt = p.joint[j];
      c.set_pos(t, j, Vec3(jt.position[0], jt.position[1], jt.position[2]));
      c.set_quat(t, j, model::Quat(jt.rotation[0], jt.rotation[1], jt.rotation[2], jt.rotation[3]).normalized());
    }
    c.contacts[size_t(t) * 2] = p.contact[0] > 0.5 ? 1 : 0;
    c.contacts[size_t(t) * 2 + 1] = p.contact[1] > 0.5 ? 1 : 0;
  }
  return c;
}

}  // namespace

std::string tracker_csv_header() {
  std::string h = "time";
  for (const char* d : kDevicePrefix)
    for (const char* c : {"px", "py", "pz", "qw", "qx", "qy", "qz", "ax", "ay", "az"}) h += std::string(",") + d + "_" + c;
  return h;
}

bool parse_tracker_csv(const std::string& line, TrackerFrame& out, std::string* error) {
  if (error) error->clear();
  const std::vector<std::string> cells = split_csv(line);
  double t = 0;
  if (cells.size() == 1 && cells[0].empty()) {
    if (error) *error = "empty line";
    return false;
  }
  if (!cell_value(cells[0], t)) return false;  // a header
  if (int(cells.size()) != kTrackerCsvColumns) {
    if (error) *error = std::to_string(cells.size()) + " columns, expected " + std::to_string(kTrackerCsvColumns);
    return false;
  }
  out.time = t;
  for (int k = 0; k < 3; ++k) {
    double v[10];
    int blank = 0;
    for (int i = 0; i < 10; ++i) {
      const std::string& c = cells[size_t(1 + k * 10 + i)];
      if (!cell_value(c, v[i])) {
        if (error) *error = "column " + std::to_string(2 + k * 10 + i) + ": '" + c + "' is not a number";
        return false;
      }
      blank += std::isnan(v[i]) ? 1 : 0;
    }
    DeviceSample& d = out.device[k];
    for (int i = 0; i < 3; ++i) d.position[i] = v[i], d.acceleration[i] = v[7 + i];
    for (int i = 0; i < 4; ++i) d.rotation[i] = v[3 + i];
    // Any NaN makes the tracker hold the device; an all-blank device says so explicitly.
    d.valid = blank == 10 ? 0 : 1;
  }
  return true;
}

std::string format_tracker_csv(const TrackerFrame& f) {
  std::string s = num(f.time);
  for (const DeviceSample& d : f.device) {
    const bool ok = d.valid != 0;
    for (double v : d.position) s += "," + (ok ? num(v) : std::string());
    for (double v : d.rotation) s += "," + (ok ? num(v) : std::string());
    for (double v : d.acceleration) s += "," + (ok ? num(v) : std::string());
  }
  return s;
}

std::string pose_csv_header() {
  std::string h = "time,status,ticks";
  for (int j = 0; j < kTrackerJoints; ++j)
    for (const char* c : {"px", "py", "pz", "qw", "qx", "qy", "qz"}) h += std::string(",") + Tracker::joint_name(j) + "_" + c;
  return h + ",contact_left,contact_right";
}

std::string format_pose_csv(const TrackerPose& p) {
  std::string s = num(p.time) + "," + std::to_string(p.status) + "," + std::to_string(p.ticks);
  for (const JointTransform& j : p.joint) {
    for (double v : j.position) s += "," + num(v);
    for (double v : j.rotation) s += "," + num(v);
  }
  return s + "," + num(p.contact[0]) + "," + num(p.contact[1]);
}

std::vector<TrackerFrame> frames_from_clip(const data::Clip& clip) {
  int sensor[3];
  for (int k = 0; k < 3; ++k) {
    sensor[k] = clip.sensor_index(std::string(model::tracker_names()[size_t(k)]));
    DIVA_CHECK(sensor[k] >= 0, "clip '", clip.name, "' has no ", model::tracker_names()[size_t(k)], " sensor");
  }
  std::vector<TrackerFrame> out(size_t(clip.frames));
  for (int64_t t = 0; t < clip.frames; ++t) {
    TrackerFrame& f = out[size_t(t)];
    f.time = double(t) / clip.fps;
    for (int k = 0; k < 3; ++k) {
      const int seg = model::kTrackerSegments[size_t(k)];
      const Vec3 p = clip.pos(t, seg), a = clip.acc(t, sensor[k]);
      const model::Quat q = clip.quat(t, seg);
      for (int i = 0; i < 3; ++i) f.device[k].position[i] = p[i], f.device[k].acceleration[i] = a[i];
      for (int i = 0; i < 4; ++i) f.device[k].rotation[i] = q[i];
      f.device[k].valid = 1;
    }
  }
  return out;
}

void write_bvh(const std::string& path, const PoseSequence& seq) {
  DIVA_CHECK(!seq.poses.empty(), "write_bvh: ", path, ": no poses");
  DIVA_CHECK(seq.fps > 0, "write_bvh: ", path, ": frame rate ", seq.fps);
  data::write_bvh(path, motion_clip(seq, "bvh"));
}

data::Clip clip_from_poses(const PoseSequence& seq, const std::string& name) {
  DIVA_CHECK(!seq.poses.empty(), "clip_from_poses: no poses");
  data::Clip c = motion_clip(seq, name);
  data::derive_free_acc(c);
  c.contacts_derived = true;
  return c;
}

const std::vector<WindowTensor>& network_window_inputs() {
  using W = NetworkWindow;
  static const std::vector<WindowTensor> v = {{"x_proj", {W::kFrames, W::kFeatures}},
                                              {"x_traj", {W::kFrames, W::kFeatures}},
                                              {"prev_lower_proj", {W::kFrames, W::kLower}},
                                              {"prev_lower_traj", {W::kFrames, W::kLower}},
                                              {"traj_to_proj", {3, 3}}};
  return v;
}

const std::vector<WindowTensor>& network_window_outputs() {
  using W = NetworkWindow;
  static const std::vector<WindowTensor> v = {{"full", {W::kFull}},
                                              {"contact", {2}},
                                              {"lower_proj", {W::kFrames, W::kLower}},
                                              {"lower_traj", {W::kFrames, W::kLower}}};
  return v;
}

namespace {
void append(std::vector<float>& out, const float* p, size_t n) { out.insert(out.end(), p, p + n); }

// float32 little-endian bytes of values, whatever the host's byte order.
void append_le(std::string& out, const std::vector<float>& values) {
  for (float f : values) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    for (int k = 0; k < 4; ++k) out += char((u >> (8 * k)) & 0xff);
  }
}

std::string shapes_json(const std::vector<WindowTensor>& ts) {
  std::string s = "[";
  for (size_t i = 0; i < ts.size(); ++i) {
    s += std::string(i ? ", " : "") + "{\"name\": \"" + ts[i].name + "\", \"dims\": [";
    for (size_t k = 0; k < ts[i].dims.size(); ++k) s += (k ? ", " : "") + std::to_string(ts[i].dims[k]);
    s += "]}";
  }
  return s + "]";
}
}  // namespace

std::vector<float> window_inputs(const NetworkWindow& w) {
  std::vector<float> v;
  append(v, &w.x_proj[0][0], sizeof w.x_proj / sizeof(float));
  append(v, &w.x_traj[0][0], sizeof w.x_traj / sizeof(float));
  append(v, &w.prev_lower_proj[0][0], sizeof w.prev_lower_proj / sizeof(float));
  append(v, &w.prev_lower_traj[0][0], sizeof w.prev_lower_traj / sizeof(float));
  append(v, &w.traj_to_proj[0][0], 9);
  return v;
}

std::vector<float> window_outputs(const NetworkWindow& w) {
  std::vector<float> v;
  append(v, w.full, NetworkWindow::kFull);
  append(v, w.contact, 2);
  append(v, &w.lower_proj[0][0], sizeof w.lower_proj / sizeof(float));
  append(v, &w.lower_traj[0][0], sizeof w.lower_traj / sizeof(float));
  return v;
}

void write_network_windows(const std::string& dir, const std::vector<NetworkWindow>& windows) {
  DIVA_CHECK(!windows.empty(), dir, ": no network windows to write");
  for (size_t i = 0; i < windows.size(); ++i)
    DIVA_CHECK(!windows[i].sampled_z, dir, ": window ", i, " drew z (sample_z); the ONNX export computes z = 0");
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  DIVA_CHECK(!ec, dir, ": cannot create the folder: ", ec.message());
  std::string in, out;
  for (const NetworkWindow& w : windows) {
    append_le(in, window_inputs(w));
    append_le(out, window_outputs(w));
  }
  nn::write_file_atomically(dir + "/inputs.f32", in);
  nn::write_file_atomically(dir + "/outputs.f32", out);
  nn::write_file_atomically(dir + "/case.json", "{\"windows\": " + std::to_string(windows.size()) +
                                                    ",\n \"inputs\": " + shapes_json(network_window_inputs()) +
                                                    ",\n \"outputs\": " + shapes_json(network_window_outputs()) + "}\n");
}

}  // namespace diva::runtime
