#include "model/skeleton.h"

#include <algorithm>
#include <cmath>

namespace diva::model {

namespace {
constexpr double kHalfPi = 1.57079632679489661923;
}  // namespace

const std::array<std::string_view, kNumSegments>& segment_names() {
  static const std::array<std::string_view, kNumSegments> names = {
      "Pelvis",        "L5",           "L3",           "T12",          "T8",
      "Neck",          "Head",         "RightShoulder", "RightUpperArm", "RightForeArm",
      "RightHand",     "LeftShoulder", "LeftUpperArm", "LeftForeArm",  "LeftHand",
      "RightUpperLeg", "RightLowerLeg", "RightFoot",   "RightToe",     "LeftUpperLeg",
      "LeftLowerLeg",  "LeftFoot",     "LeftToe"};
  return names;
}

const std::array<int, kNumSegments>& segment_parents() {
  // Shoulders hang off T8 and the legs off the pelvis, as in MVN.
  static const std::array<int, kNumSegments> parents = {
      -1, Pelvis, L5, L3, T12, T8, Neck,
      T8, RightShoulder, RightUpperArm, RightForeArm,
      T8, LeftShoulder, LeftUpperArm, LeftForeArm,
      Pelvis, RightUpperLeg, RightLowerLeg, RightFoot,
      Pelvis, LeftUpperLeg, LeftLowerLeg, LeftFoot};
  return parents;
}

int segment_index(std::string_view name) {
  const auto& n = segment_names();
  for (int j = 0; j < kNumSegments; ++j)
    if (n[j] == name) return j;
  return -1;
}

const std::array<std::string_view, kNumTrackers>& tracker_names() {
  static const std::array<std::string_view, kNumTrackers> names = {"Head", "LeftHand", "RightHand"};
  return names;
}

Rotations local_to_global(const Rotations& local) {
  const auto& par = segment_parents();
  Rotations g;
  for (int j = 0; j < kNumSegments; ++j) g[j] = par[j] < 0 ? local[j] : Mat3(g[par[j]] * local[j]);
  return g;
}

Rotations global_to_local(const Rotations& global) {
  const auto& par = segment_parents();
  Rotations l;
  for (int j = 0; j < kNumSegments; ++j)
    l[j] = par[j] < 0 ? global[j] : Mat3(global[par[j]].transpose() * global[j]);
  return l;
}

Positions positions_from_global(const Vec3& root, const Rotations& global, const Offsets& offsets) {
  const auto& par = segment_parents();
  Positions p;
  p[0] = root;
  for (int j = 1; j < kNumSegments; ++j)
    p[j] = p[par[j]] + global[par[j]] * offsets.row(j).transpose();
  return p;
}

void forward_kinematics(const Vec3& root, const Rotations& local, const Offsets& offsets,
                        Rotations& global_out, Positions& pos_out) {
  global_out = local_to_global(local);
  pos_out = positions_from_global(root, global_out, offsets);
}

Offsets offsets_from_pose(const Positions& pos, const Rotations& global) {
  const auto& par = segment_parents();
  Offsets o = Offsets::Zero();
  for (int j = 1; j < kNumSegments; ++j)
    o.row(j) = (global[par[j]].transpose() * (pos[j] - pos[par[j]])).transpose();
  return o;
}

std::array<double, kNumSegments> bone_lengths(const Offsets& offsets) {
  std::array<double, kNumSegments> l{};
  for (int j = 0; j < kNumSegments; ++j) l[j] = offsets.row(j).norm();
  return l;
}

Mat3 mvn_v3_frame(int j) {
  // Right arm: -90 degrees about Xsens x (forward), our z; the left arm mirrors it.
  if (j >= RightUpperArm && j <= RightHand) return rot_z(-kHalfPi);
  if (j >= LeftUpperArm && j <= LeftHand) return rot_z(kHalfPi);
  return Mat3::Identity();
}

const Rotations& i_pose() {
  static const Rotations r = [] {
    Rotations g;
    for (int j = 0; j < kNumSegments; ++j) g[size_t(j)] = mvn_v3_frame(j).transpose();
    return g;
  }();
  return r;
}

BoneDirection convention_bone_direction(int j) {
  const Vec3 up = Vec3::UnitY(), down = -Vec3::UnitY(), left = Vec3::UnitX(), fwd = Vec3::UnitZ();
  switch (j) {
    case L5: case L3: case T12: case T8: case Neck: case Head: return {up, 40};
    case RightShoulder: case LeftShoulder: return {Vec3::Zero(), 180};
    case RightUpperArm: case RightForeArm: case RightHand: return {-left, 40};
    case LeftUpperArm: case LeftForeArm: case LeftHand: return {left, 40};
    case RightUpperLeg: return {-left, 50};  // the hip: out from the pelvis, a little down
    case LeftUpperLeg: return {left, 50};
    case RightLowerLeg: case RightFoot: case LeftLowerLeg: case LeftFoot: return {down, 30};
    case RightToe: case LeftToe: return {fwd, 60};  // forward of and below the ankle
    default: return {Vec3::Zero(), 180};
  }
}

ConventionCheck check_convention(const Offsets& o) {
  ConventionCheck c;
  double worst = -1;
  for (int j = 1; j < kNumSegments; ++j) {
    const BoneDirection b = convention_bone_direction(j);
    const Vec3 v = o.row(j).transpose();
    if (b.dir.squaredNorm() == 0 || v.norm() < 1e-6) continue;
    const double a = std::acos(std::clamp(v.normalized().dot(b.dir), -1.0, 1.0)) * 180.0 / 3.14159265358979323846;
    if (a / b.tolerance_deg > worst) {
      worst = a / b.tolerance_deg;
      c.segment = j, c.angle_deg = a, c.tolerance_deg = b.tolerance_deg;
    }
  }
  c.ok = worst <= 1.0;
  return c;
}

}  // namespace diva::model
