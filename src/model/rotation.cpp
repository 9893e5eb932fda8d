#include "model/rotation.h"

#include <algorithm>
#include <cmath>

#include "nn/error.h"

namespace diva::model {

Mat3 quat_to_matrix(const Quat& q_in) {
  const double n = q_in.norm();
  DIVA_CHECK(n > 1e-12 && std::isfinite(n), "quat_to_matrix: zero or non-finite quaternion");
  const Quat q = q_in / n;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  Mat3 R;
  R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
  return R;
}

Quat matrix_to_quat(const Mat3& R) {
  // Shepperd: pick the largest of (w, x, y, z)^2 to divide by, so nothing cancels.
  const double tr = R.trace();
  Quat q;
  if (tr >= R(0, 0) && tr >= R(1, 1) && tr >= R(2, 2)) {
    const double s = std::sqrt(1.0 + tr) * 2;  // 4w
    q << 0.25 * s, (R(2, 1) - R(1, 2)) / s, (R(0, 2) - R(2, 0)) / s, (R(1, 0) - R(0, 1)) / s;
  } else if (R(0, 0) >= R(1, 1) && R(0, 0) >= R(2, 2)) {
    const double s = std::sqrt(1.0 + R(0, 0) - R(1, 1) - R(2, 2)) * 2;  // 4x
    q << (R(2, 1) - R(1, 2)) / s, 0.25 * s, (R(0, 1) + R(1, 0)) / s, (R(0, 2) + R(2, 0)) / s;
  } else if (R(1, 1) >= R(2, 2)) {
    const double s = std::sqrt(1.0 + R(1, 1) - R(0, 0) - R(2, 2)) * 2;  // 4y
    q << (R(0, 2) - R(2, 0)) / s, (R(0, 1) + R(1, 0)) / s, 0.25 * s, (R(1, 2) + R(2, 1)) / s;
  } else {
    const double s = std::sqrt(1.0 + R(2, 2) - R(0, 0) - R(1, 1)) * 2;  // 4z
    q << (R(1, 0) - R(0, 1)) / s, (R(0, 2) + R(2, 0)) / s, (R(1, 2) + R(2, 1)) / s, 0.25 * s;
  }
  if (q[0] < 0) q = -q;
  return q / q.norm();
}

Quat quat_multiply(const Quat& a, const Quat& b) {
  const double aw = a[0], ax = a[1], ay = a[2], az = a[3];
  const double bw = b[0], bx = b[1], by = b[2], bz = b[3];
  return Quat(aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
              aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw);
}

Quat quat_conjugate(const Quat& q) { return Quat(q[0], -q[1], -q[2], -q[3]); }

Vec6 matrix_to_6d(const Mat3& R) {
  Vec6 d;
  d << R(0, 0), R(1, 0), R(2, 0), R(0, 1), R(1, 1), R(2, 1);
  return d;
}

void matrix_to_6d(const Mat3& R, double* o) {
  o[0] = R(0, 0), o[1] = R(1, 0), o[2] = R(2, 0);
  o[3] = R(0, 1), o[4] = R(1, 1), o[5] = R(2, 1);
}

void matrix_to_6d(const Mat3& R, float* o) {
  o[0] = float(R(0, 0)), o[1] = float(R(1, 0)), o[2] = float(R(2, 0));
  o[3] = float(R(0, 1)), o[4] = float(R(1, 1)), o[5] = float(R(2, 1));
}

Mat3 sixd_to_matrix(const Vec6& d) {
  const Vec3 a1 = d.head<3>(), a2 = d.tail<3>();
  const double n1 = a1.norm();
  DIVA_CHECK(n1 > 1e-12 && std::isfinite(n1), "sixd_to_matrix: first column is zero or not finite");
  const Vec3 b1 = a1 / n1;
  const Vec3 u2 = a2 - b1.dot(a2) * b1;
  const double n2 = u2.norm();
  DIVA_CHECK(n2 > 1e-12 && std::isfinite(n2), "sixd_to_matrix: the two columns are parallel or zero");
  const Vec3 b2 = u2 / n2;
  Mat3 R;
  R.col(0) = b1;
  R.col(1) = b2;
  R.col(2) = b1.cross(b2);
  return R;
}

Mat3 axis_angle(const Vec3& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis.normalized()).toRotationMatrix();
}
Mat3 rot_x(double a) { return axis_angle(Vec3::UnitX(), a); }
Mat3 rot_y(double a) { return axis_angle(Vec3::UnitY(), a); }
Mat3 rot_z(double a) { return axis_angle(Vec3::UnitZ(), a); }

double rotation_angle_between(const Mat3& A, const Mat3& B) {
  const double c = std::clamp(((A.transpose() * B).trace() - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c);
}

double yaw_of(const Mat3& R) {
  const Quat q = matrix_to_quat(R);
  // Twist about Y: the quaternion (w, 0, y, 0) renormalised; its angle is 2 atan2(y, w).
  if (q[0] * q[0] + q[2] * q[2] < 1e-18) return 0.0;
  return 2.0 * std::atan2(q[2], q[0]);
}

Vec3 yaw_forward(double yaw) { return Vec3(std::sin(yaw), 0.0, std::cos(yaw)); }

Vec3 xsens_to_yup(const Vec3& v) { return Vec3(v.y(), v.z(), v.x()); }
Vec3 yup_to_xsens(const Vec3& v) { return Vec3(v.z(), v.x(), v.y()); }
Quat xsens_to_yup(const Quat& q) { return Quat(q[0], q[2], q[3], q[1]); }
Quat yup_to_xsens(const Quat& q) { return Quat(q[0], q[3], q[1], q[2]); }

Mat3 xsens_to_yup_matrix() {
  Mat3 C;
  C << 0, 1, 0, 0, 0, 1, 1, 0, 0;
  return C;
}

}  // namespace diva::model
