// BVH import (Xsens MVN naming, cm, Y up): a hierarchy of 23 joints that map one to one
// onto the segments. Rotations follow each joint's CHANNELS order, R = R_c1 R_c2 R_c3.
#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <fstream>
#include <sstream>

#include "data/derive.h"
#include "data/import.h"
#include "nn/error.h"

namespace diva::data {

using model::kNumSegments;

const std::vector<std::string>& bvh_joint_names() {
  static const std::vector<std::string> n = {
      "Hips", "Chest", "Chest2", "Chest3", "Chest4", "Neck", "Head",
      "RightCollar", "RightShoulder", "RightElbow", "RightWrist",
      "LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist",
      "RightHip", "RightKnee", "RightAnkle", "RightToe",
      "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"};
  return n;
}

namespace {

struct BvhJoint {
  std::string name;
  int parent = -1;
  Vec3 offset = Vec3::Zero();
  std::vector<std::string> channels;
  int first_channel = 0;
  bool has_channels = false;  // one CHANNELS line per joint: its values are contiguous in a frame
  bool end_site = false;
};

// Token reader that knows the line for error messages.
struct Tokens {
  std::istream& in;
  std::string path;
  int line = 1;
  std::string next() {
    std::string t;
    int ch;
    while ((ch = in.get()) != EOF && std::isspace(ch))
      if (ch == '\n') ++line;
    if (ch == EOF) return t;
    t.push_back(char(ch));
    while ((ch = in.peek()) != EOF && !std::isspace(ch)) t.push_back(char(in.get()));
    return t;
  }
  std::string expect_any() {
    std::string t = next();
    DIVA_CHECK(!t.empty(), "import_bvh: ", path, ": unexpected end of file at line ", line);
    return t;
  }
  void expect(const std::string& want) {
    const std::string t = next();
    DIVA_CHECK(t == want, "import_bvh: ", path, ": line ", line, ": expected '", want, "', found '", t, "'");
  }
  double number() {
    const std::string t = expect_any();
    char* end = nullptr;
    const double v = std::strtod(t.c_str(), &end);
    DIVA_CHECK(end && *end == '\0' && std::isfinite(v), "import_bvh: ", path, ": line ", line, ": '", t,
               "' is not a number");
    return v;
  }
};

// The rotation taking unit a onto unit b about a x b (any perpendicular axis for opposites).
Mat3 rotation_between(const Vec3& a, const Vec3& b) {
  const Vec3 ax = a.cross(b);
  const double c = std::clamp(a.dot(b), -1.0, 1.0);
  if (ax.norm() < 1e-9) {
    if (c > 0) return Mat3::Identity();
    const Vec3 p = std::abs(a.x()) < 0.9 ? Vec3(a.cross(Vec3::UnitX())) : Vec3(a.cross(Vec3::UnitY()));
    return model::axis_angle(p.normalized(), 3.14159265358979323846);
  }
  return model::axis_angle(ax.normalized(), std::acos(c));
}

// Per segment, C with C o_child along the convention's direction of its child's bone. In
// MVN v4's T-pose the spine, the arms and the legs are straight along the axes, so their
// frames are turned whenever the rest offset is off that axis (by more than 0.5 degrees:
// an A-pose or arms-down rest, a leaning spine); the foot only when its toe is further off
// than the convention allows (toes point forward and down by the subject's anatomy). The
// pelvis and the shoulders keep the file's frames; leaves take their parent's.
std::array<Mat3, kNumSegments> rest_frames(const model::Offsets& off) {
  using namespace model;
  constexpr double kDeg = 3.14159265358979323846 / 180.0;
  auto child_of = [](int j) -> int {
    switch (j) {
      case L5: return L3;
      case L3: return T12;
      case T12: return T8;
      case T8: return Neck;
      case Neck: return Head;
      case RightUpperArm: return RightForeArm;
      case RightForeArm: return RightHand;
      case LeftUpperArm: return LeftForeArm;
      case LeftForeArm: return LeftHand;
      case RightUpperLeg: return RightLowerLeg;
      case RightLowerLeg: return RightFoot;
      case RightFoot: return RightToe;
      case LeftUpperLeg: return LeftLowerLeg;
      case LeftLowerLeg: return LeftFoot;
      case LeftFoot: return LeftToe;
      default: return -1;
    }
  };
  std::array<Mat3, kNumSegments> C;
  for (int j = 0; j < kNumSegments; ++j) {
    C[size_t(j)] = Mat3::Identity();
    if (j == Head || j == RightHand || j == LeftHand || j == RightToe || j == LeftToe) {
      C[size_t(j)] = C[size_t(segment_parents()[size_t(j)])];
      continue;
    }
    const int k = child_of(j);
    if (k < 0 || off.row(k).norm() < 1e-6) continue;
    const BoneDirection b = convention_bone_direction(k);
    const Vec3 o = off.row(k).transpose().normalized();
    const double angle = std::acos(std::clamp(o.dot(b.dir), -1.0, 1.0));
    const bool foot = j == RightFoot || j == LeftFoot;
    if (angle > (foot ? b.tolerance_deg : 0.5) * kDeg) C[size_t(j)] = rotation_between(o, b.dir);
  }
  return C;
}

Mat3 channel_rotation(const std::string& ch, double deg) {
  const double a = deg * 3.14159265358979323846 / 180.0;
  if (ch == "Xrotation") return model::rot_x(a);
  if (ch == "Yrotation") return model::rot_y(a);
  return model::rot_z(a);
}

}  // namespace

Clip import_bvh(const std::string& path, const ImportOptions& opt, ImportReport* report) {
  std::ifstream in(path);
  DIVA_CHECK(in.good(), "import_bvh: cannot open ", path);
  Tokens tk{in, path};
  tk.expect("HIERARCHY");
  std::vector<BvhJoint> joints;
  std::vector<int> stack;
  int channels = 0;
  for (std::string t = tk.expect_any(); t != "MOTION"; t = tk.expect_any()) {
    if (t == "ROOT" || t == "JOINT") {
      BvhJoint j;
      j.name = tk.expect_any();
      j.parent = stack.empty() ? -1 : stack.back();
      DIVA_CHECK(t == "JOINT" || joints.empty(), "import_bvh: ", path, ": line ", tk.line, ": a second ROOT");
      joints.push_back(j);
      tk.expect("{");
      stack.push_back(int(joints.size()) - 1);
    } else if (t == "End") {
      tk.expect("Site");
      BvhJoint j;
      j.name = "End Site";
      j.parent = stack.empty() ? -1 : stack.back();
      j.end_site = true;
      joints.push_back(j);
      tk.expect("{");
      stack.push_back(int(joints.size()) - 1);
    } else if (t == "OFFSET") {
      DIVA_CHECK(!stack.empty(), "import_bvh: ", path, ": line ", tk.line, ": OFFSET outside a joint");
      Vec3& o = joints[size_t(stack.back())].offset;
      for (int d = 0; d < 3; ++d) o[d] = tk.number();
    } else if (t == "CHANNELS") {
      DIVA_CHECK(!stack.empty(), "import_bvh: ", path, ": line ", tk.line, ": CHANNELS outside a joint");
      const double count = tk.number();  // checked before the cast: a huge count is no int
      DIVA_CHECK(count >= 0 && count <= 6 && count == std::floor(count), "import_bvh: ", path, ": line ", tk.line, ": ",
                 count, " channels, expected 0..6");
      const int n = int(count);
      BvhJoint& j = joints[size_t(stack.back())];
      // Found by fuzz_bvh: a second CHANNELS line moved the joint's first channel past its
      // earlier ones, and a frame was read beyond its values (heap overflow).
      DIVA_CHECK(!j.has_channels, "import_bvh: ", path, ": line ", tk.line, ": joint '", j.name,
                 "' has a second CHANNELS line, expected one");
      j.has_channels = true;
      j.first_channel = channels;
      for (int i = 0; i < n; ++i) {
        const std::string c = tk.expect_any();
        DIVA_CHECK(c == "Xposition" || c == "Yposition" || c == "Zposition" || c == "Xrotation" ||
                       c == "Yrotation" || c == "Zrotation",
                   "import_bvh: ", path, ": line ", tk.line, ": unknown channel '", c, "'");
        j.channels.push_back(c);
      }
      channels += n;
    } else if (t == "}") {
      DIVA_CHECK(!stack.empty(), "import_bvh: ", path, ": line ", tk.line, ": unbalanced '}'");
      stack.pop_back();
    } else {
      DIVA_FAIL("import_bvh: ", path, ": line ", tk.line, ": unexpected '", t, "' in HIERARCHY");
    }
  }
  DIVA_CHECK(stack.empty(), "import_bvh: ", path, ": HIERARCHY ends with unclosed joints");
  // Map the 23 named joints onto the segments; end sites are ignored.
  std::vector<int> seg_of(joints.size(), -1), joint_of(kNumSegments, -1);
  const auto& names = bvh_joint_names();
  for (size_t i = 0; i < joints.size(); ++i) {
    if (joints[i].end_site) continue;
    const auto it = std::find(names.begin(), names.end(), joints[i].name);
    DIVA_CHECK(it != names.end(), "import_bvh: ", path, ": joint '", joints[i].name,
               "' is not in the Xsens BVH naming (Hips, Chest, ... LeftToe)");
    const int s = int(it - names.begin());
    DIVA_CHECK(joint_of[size_t(s)] < 0, "import_bvh: ", path, ": joint '", joints[i].name, "' appears twice");
    joint_of[size_t(s)] = int(i), seg_of[i] = s;
  }
  for (int s = 0; s < kNumSegments; ++s) {
    DIVA_CHECK(joint_of[size_t(s)] >= 0, "import_bvh: ", path, ": joint '", names[size_t(s)], "' is missing");
    const int pj = joints[size_t(joint_of[size_t(s)])].parent;
    const int want = model::segment_parents()[size_t(s)];
    DIVA_CHECK((pj < 0 && want < 0) || (pj >= 0 && seg_of[size_t(pj)] == want), "import_bvh: ", path, ": joint '",
               names[size_t(s)], "' has parent '", pj < 0 ? std::string("none") : joints[size_t(pj)].name,
               "', expected '", want < 0 ? std::string("none") : names[size_t(want)], "'");
  }
  tk.expect("Frames:");
  const double nf = tk.number();
  DIVA_CHECK(nf >= 2 && nf < 1e8 && nf == std::floor(nf), "import_bvh: ", path, ": Frames: ", nf, ", expected >= 2");
  tk.expect("Frame");
  tk.expect("Time:");
  const double dt = tk.number();
  DIVA_CHECK(dt > 0 && dt < 1, "import_bvh: ", path, ": Frame Time ", dt, " s, expected (0, 1)");
  const int64_t T = int64_t(nf);

  Clip c;
  c.name = path.substr(path.find_last_of('/') + 1);
  c.source = "bvh";
  c.fps = 1.0 / dt;
  c.subject_id = opt.subject_id.empty() ? "unknown" : opt.subject_id;
  c.subject_height = opt.subject_height;
  c.resize(T, {"Head", "LeftHand", "RightHand"});
  c.category_names = {opt.category};
  for (int s = 0; s < kNumSegments; ++s)
    c.offsets.row(s) = s == 0 ? Vec3(Vec3::Zero()) : Vec3(joints[size_t(joint_of[size_t(s)])].offset / 100.0);
  // The rest pose (identity rotations) of a BVH is its OFFSETs. Where it is not the MVN v4
  // T-pose (an arms-down rest, say), each segment frame is turned so that its child's rest
  // offset points where the convention's does: R_v4 = R_file C^T, offsets C o (the
  // positions stay what the file says). Segments without a child turn with their parent.
  const std::array<Mat3, kNumSegments> C = rest_frames(c.offsets);
  std::string turned;
  for (int s = 0; s < kNumSegments; ++s)
    if (!C[size_t(s)].isIdentity(1e-12)) turned += (turned.empty() ? "" : ", ") + std::string(model::segment_names()[size_t(s)]);
  for (int s = 1; s < kNumSegments; ++s)
    c.offsets.row(s) = (C[size_t(model::segment_parents()[size_t(s)])] * c.offsets.row(s).transpose()).transpose();
  std::vector<double> row(static_cast<size_t>(channels));
  model::Rotations G;
  for (int64_t t = 0; t < T; ++t) {
    for (int i = 0; i < channels; ++i) row[size_t(i)] = tk.number();
    Vec3 root = Vec3::Zero();
    for (int s = 0; s < kNumSegments; ++s) {
      const BvhJoint& j = joints[size_t(joint_of[size_t(s)])];
      Mat3 L = Mat3::Identity();
      Vec3 trans = j.offset;
      for (size_t k = 0; k < j.channels.size(); ++k) {
        const std::string& ch = j.channels[k];
        const double v = row[size_t(j.first_channel) + k];
        if (ch[1] == 'p') trans[ch[0] - 'X'] = v;  // a position channel replaces the offset
        else L = L * channel_rotation(ch, v);
      }
      const int par = model::segment_parents()[size_t(s)];
      G[size_t(s)] = par < 0 ? L : Mat3(G[size_t(par)] * L);
      if (s == 0) root = trans / 100.0;
    }
    for (int s = 0; s < kNumSegments; ++s) G[size_t(s)] = G[size_t(s)] * C[size_t(s)].transpose();
    const model::Positions P = model::positions_from_global(root, G, c.offsets);
    for (int s = 0; s < kNumSegments; ++s) {
      c.set_pos(t, s, P[size_t(s)]);
      c.set_quat(t, s, model::matrix_to_quat(G[size_t(s)]));
    }
  }
  ImportReport rep;
  rep.notes.push_back("BVH has no IMU data or contact labels: both are derived");
  if (!turned.empty())
    rep.notes.push_back("the BVH rest pose is not the MVN v4 T-pose: the frames of " + turned +
                        " turned onto the convention's (docs/FORMAT.md) from their rest offsets");
  finish_import(c, false, false, opt, rep, "import_bvh " + path);
  if (report) *report = rep;
  return c;
}

}  // namespace diva::data
