// Rotations, the 6D convention, the Xsens frame conversion, skeleton and FK (issue 3 §2).
#include <catch2/catch.hpp>

#include <cmath>

#include "model/rotation.h"
#include "model/skeleton.h"
#include "nn/error.h"
#include "nn/rng.h"

using namespace diva::model;

namespace {
constexpr double kPi = 3.14159265358979323846;
Mat3 random_rotation(diva::nn::Rng& rng) {
  Quat q(rng.normal(), rng.normal(), rng.normal(), rng.normal());
  return quat_to_matrix(q);
}
}  // namespace

TEST_CASE("rotation: closed-form elementary rotations", "[rotation]") {
  // 90 degrees about X takes +Y to +Z; about Y takes +Z to +X; about Z takes +X to +Y.
  CHECK((rot_x(kPi / 2) * Vec3::UnitY() - Vec3::UnitZ()).norm() < 1e-12);
  CHECK((rot_y(kPi / 2) * Vec3::UnitZ() - Vec3::UnitX()).norm() < 1e-12);
  CHECK((rot_z(kPi / 2) * Vec3::UnitX() - Vec3::UnitY()).norm() < 1e-12);
  // The quaternion of a half-angle about Z: (cos 45, 0, 0, sin 45).
  const Quat q(std::cos(kPi / 4), 0, 0, std::sin(kPi / 4));
  CHECK((quat_to_matrix(q) - rot_z(kPi / 2)).norm() < 1e-12);
}

TEST_CASE("rotation: quaternion <-> matrix round trips, including 180 degrees", "[rotation]") {
  diva::nn::Rng rng(1);
  for (int i = 0; i < 200; ++i) {
    const Mat3 R = random_rotation(rng);
    CHECK((quat_to_matrix(matrix_to_quat(R)) - R).norm() < 1e-12);
  }
  for (const Mat3& R : {rot_x(kPi), rot_y(kPi), rot_z(kPi), Mat3(axis_angle(Vec3(1, 1, 0), kPi))})
    CHECK((quat_to_matrix(matrix_to_quat(R)) - R).norm() < 1e-12);
  // Hamilton product composes like matrices.
  const Mat3 A = random_rotation(rng), B = random_rotation(rng);
  CHECK((quat_to_matrix(quat_multiply(matrix_to_quat(A), matrix_to_quat(B))) - A * B).norm() < 1e-12);
}

TEST_CASE("rotation: 6D is the first two columns, Gram-Schmidt back", "[rotation]") {
  const Mat3 R = rot_z(0.3) * rot_x(-1.1);
  const Vec6 d = matrix_to_6d(R);
  CHECK(d[0] == R(0, 0));
  CHECK(d[1] == R(1, 0));
  CHECK(d[2] == R(2, 0));
  CHECK(d[3] == R(0, 1));
  CHECK(d[4] == R(1, 1));
  CHECK(d[5] == R(2, 1));
  CHECK((sixd_to_matrix(d) - R).norm() < 1e-12);
  // Non-orthonormal input: b1 = normalize(a1), b2 = normalize(a2 - (b1.a2) b1), b3 = b1 x b2.
  Vec6 e;
  e << 2, 0, 0, 1, 3, 0;
  const Mat3 G = sixd_to_matrix(e);
  CHECK((G.col(0) - Vec3::UnitX()).norm() < 1e-12);
  CHECK((G.col(1) - Vec3::UnitY()).norm() < 1e-12);
  CHECK((G.col(2) - Vec3::UnitZ()).norm() < 1e-12);
  Vec6 bad;
  bad << 1, 0, 0, 2, 0, 0;
  CHECK_THROWS_AS(sixd_to_matrix(bad), diva::Error);
}

TEST_CASE("rotation: Xsens Z-up to our Y-up", "[rotation]") {
  // Xsens: X forward, Y left, Z up. Ours: Z forward, X left, Y up.
  CHECK((xsens_to_yup(Vec3(1, 0, 0)) - Vec3(0, 0, 1)).norm() == 0);
  CHECK((xsens_to_yup(Vec3(0, 1, 0)) - Vec3(1, 0, 0)).norm() == 0);
  CHECK((xsens_to_yup(Vec3(0, 0, 1)) - Vec3(0, 1, 0)).norm() == 0);
  CHECK(xsens_to_yup_matrix().determinant() == Approx(1.0));  // a rotation: handedness kept
  diva::nn::Rng rng(2);
  for (int i = 0; i < 50; ++i) {
    const Mat3 R = random_rotation(rng);
    const Quat q = matrix_to_quat(R);
    const Mat3 C = xsens_to_yup_matrix();
    CHECK((quat_to_matrix(xsens_to_yup(q)) - C * R * C.transpose()).norm() < 1e-12);
    CHECK((yup_to_xsens(xsens_to_yup(q)) - q).norm() == 0);
    const Vec3 v(rng.normal(), rng.normal(), rng.normal());
    CHECK((xsens_to_yup(Vec3(R * v)) - quat_to_matrix(xsens_to_yup(q)) * xsens_to_yup(v)).norm() < 1e-12);
  }
  // An Xsens yaw of 90 degrees about its Z (up) is a yaw of 90 degrees about our Y.
  const Quat qz(std::cos(kPi / 4), 0, 0, std::sin(kPi / 4));
  CHECK(yaw_of(quat_to_matrix(xsens_to_yup(qz))) == Approx(kPi / 2));
}

TEST_CASE("rotation: yaw is defined for a pitched head", "[rotation]") {
  CHECK(yaw_of(rot_y(0.7)) == Approx(0.7));
  CHECK(yaw_of(rot_y(0.7) * rot_x(kPi / 2)) == Approx(0.7));  // looking straight down
  CHECK(yaw_of(rot_y(-2.0) * rot_x(0.4) * rot_z(0.2)) == Approx(-2.0).margin(0.15));
  CHECK((yaw_forward(0.7) - rot_y(0.7) * Vec3::UnitZ()).norm() < 1e-12);
}

TEST_CASE("skeleton: order, parents, split and trackers", "[skeleton]") {
  CHECK(segment_names().size() == 23);
  CHECK(segment_names()[0] == "Pelvis");
  CHECK(segment_names()[14] == "LeftHand");
  CHECK(segment_names()[22] == "LeftToe");
  for (int j = 1; j < kNumSegments; ++j) CHECK(segment_parents()[j] < j);
  CHECK(segment_parents()[RightShoulder] == T8);
  CHECK(segment_parents()[LeftUpperLeg] == Pelvis);
  CHECK(is_upper(LeftHand));
  CHECK(!is_upper(RightUpperLeg));
  CHECK(kTrackerSegments[0] == Head);
  CHECK(kTrackerSegments[1] == LeftHand);
  CHECK(kTrackerSegments[2] == RightHand);
  CHECK(segment_index("RightToe") == RightToe);
  CHECK(segment_index("Nose") == -1);
}

TEST_CASE("skeleton: FK closed form and global/local round trips", "[skeleton]") {
  Offsets off = Offsets::Zero();
  off.row(L5) << 0, 0.1, 0;
  off.row(RightUpperLeg) << -0.1, 0, 0;
  off.row(RightLowerLeg) << 0, -0.4, 0;
  off.row(RightFoot) << 0, -0.4, 0;
  Rotations local;
  for (auto& R : local) R = Mat3::Identity();
  // Hip flexed 90 degrees forward: the thigh points along +Z, the knee bent back 90 so the
  // shin points down again.
  local[RightUpperLeg] = rot_x(-kPi / 2);
  local[RightLowerLeg] = rot_x(kPi / 2);
  Rotations G;
  Positions P;
  forward_kinematics(Vec3(0, 1, 0), local, off, G, P);
  CHECK((P[RightUpperLeg] - Vec3(-0.1, 1, 0)).norm() < 1e-12);
  CHECK((P[RightLowerLeg] - Vec3(-0.1, 1, 0.4)).norm() < 1e-12);
  CHECK((P[RightFoot] - Vec3(-0.1, 0.6, 0.4)).norm() < 1e-12);
  diva::nn::Rng rng(3);
  for (auto& R : local) R = random_rotation(rng);
  forward_kinematics(Vec3(0.3, 0.9, -1), local, off, G, P);
  const Rotations back = global_to_local(G);
  for (int j = 0; j < kNumSegments; ++j) CHECK((back[j] - local[j]).norm() < 1e-12);
  const Offsets rec = offsets_from_pose(P, G);
  CHECK((rec - off).norm() < 1e-12);
  CHECK(bone_lengths(off)[RightFoot] == Approx(0.4));
}
