#pragma once
// Rotations, in one place for the whole project (non-autograd, Eigen, double precision).
//
// Conventions, fixed project-wide:
// - Quaternions are stored (w, x, y, z), scalar first, as Xsens MVNX writes them, and
//   rotate body -> global (v_global = q * v_body * q^-1).
// - Rotation matrices act on column vectors: v_global = R * v_body.
// - The 6D representation (Zhou et al. 2019, used by the paper §3.1) is the first two
//   COLUMNS of R, stored [c0.x, c0.y, c0.z, c1.x, c1.y, c1.z]. Back to a matrix by
//   Gram-Schmidt: b1 = normalize(a1), b2 = normalize(a2 - (b1.a2) b1), b3 = b1 x b2.
// - World frame: right-handed, Y up, metres, ground at y = 0; X is the body's left and Z
//   its forward when facing +Z. Xsens MVN's frame is Z up, X forward, Y left; the
//   conversion is the cyclic axis permutation (x, y, z)_ours = (y, z, x)_xsens, a proper
//   rotation, so handedness is kept.
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace diva::model {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Quat = Eigen::Vector4d;  // (w, x, y, z)
using Vec6 = Eigen::Matrix<double, 6, 1>;

// Quaternion (w, x, y, z) -> rotation matrix. The quaternion is normalised first.
Mat3 quat_to_matrix(const Quat& q);
// Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0 (Shepperd's method: stable
// for every rotation, including 180 degrees).
Quat matrix_to_quat(const Mat3& R);
// Hamilton product a * b (apply b first, then a), both (w, x, y, z).
Quat quat_multiply(const Quat& a, const Quat& b);
Quat quat_conjugate(const Quat& q);

// R -> 6D (its first two columns).
Vec6 matrix_to_6d(const Mat3& R);
// 6D -> R by Gram-Schmidt. Throws diva::Error when the columns are (near) zero or parallel.
Mat3 sixd_to_matrix(const Vec6& d);
// Pointer forms used in hot loops: six values in, nine out (row-major R) and back.
void matrix_to_6d(const Mat3& R, double* out6);
void matrix_to_6d(const Mat3& R, float* out6);

// Axis-angle (unit axis, radians) and elementary rotations.
Mat3 axis_angle(const Vec3& axis, double angle);
Mat3 rot_x(double a);
Mat3 rot_y(double a);
Mat3 rot_z(double a);
// Geodesic angle between two rotations, radians in [0, pi].
double rotation_angle_between(const Mat3& A, const Mat3& B);

// Yaw (heading) about +Y: the twist part of the swing-twist decomposition of R about the
// vertical. Unlike projecting the forward axis on the ground this stays defined when the
// head pitches 90 degrees (bow pose); it is undefined only for a half-turn about a
// horizontal axis, where we return yaw 0.
double yaw_of(const Mat3& R);
// Unit forward (+Z) direction on the ground for a yaw angle: (sin y, 0, cos y).
Vec3 yaw_forward(double yaw);

// Xsens Z-up (X forward, Y left) <-> ours (Y up, Z forward, X left).
Vec3 xsens_to_yup(const Vec3& v);
Vec3 yup_to_xsens(const Vec3& v);
// Orientation conversion: R_ours = C R_xsens C^T, i.e. the quaternion's vector part is
// permuted like a vector, so body axes are permuted the same way as world axes.
Quat xsens_to_yup(const Quat& q);
Quat yup_to_xsens(const Quat& q);
Mat3 xsens_to_yup_matrix();  // C, with v_ours = C v_xsens

}  // namespace diva::model
