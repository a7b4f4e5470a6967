#include "ironcal/rotation.h"

#include <cmath>

namespace ironcal {

Mat3d skew(const Vec3d& a) {
  Mat3d S;
  S << 0.0, -a.z(), a.y(),
       a.z(), 0.0, -a.x(),
       -a.y(), a.x(), 0.0;
  return S;
}

So3Coefficients::So3Coefficients(double t) {
  if (t < 1e-2) {
    a = 1.0 - t * (1.0 / 6.0 - t * (1.0 / 120.0 - t * (1.0 / 5040.0 - t / 362880.0)));
    b = 0.5 - t * (1.0 / 24.0 - t * (1.0 / 720.0 - t * (1.0 / 40320.0 - t / 3628800.0)));
    c = 1.0 / 6.0 - t * (1.0 / 120.0 - t * (1.0 / 5040.0 - t * (1.0 / 362880.0 - t / 39916800.0)));
  } else {
    const double theta = std::sqrt(t);
    const double s = std::sin(theta);
    a = s / theta;
    b = (1.0 - std::cos(theta)) / t;
    c = (theta - s) / (t * theta);
  }
}

// [φ]×² = φ·φᵀ − θ²·I: the matrices below without a 3×3 product.
Mat3d so3_exp(const Vec3d& phi, const So3Coefficients& k) {
  Mat3d R = k.b * phi * phi.transpose() + k.a * skew(phi);
  R.diagonal().array() += 1.0 - k.b * phi.squaredNorm();
  return R;
}

Mat3d so3_exp(const Vec3d& phi) { return so3_exp(phi, So3Coefficients(phi.squaredNorm())); }

Mat3d so3_right_jacobian(const Vec3d& phi, const So3Coefficients& k) {
  Mat3d J = k.c * phi * phi.transpose() - k.b * skew(phi);
  J.diagonal().array() += 1.0 - k.c * phi.squaredNorm();
  return J;
}

Vec3d so3_log(const Mat3d& R) {
  // Through the quaternion: atan2-based, so accurate at both 0 and pi, where
  // acos((tr R - 1)/2) loses all precision.
  return quat_log(Eigen::Quaterniond(R));
}

Eigen::Quaterniond quat_exp(const Vec3d& phi) {
  const double theta2 = phi.squaredNorm();
  const double h2 = 0.25 * theta2;  // (θ/2)²
  double c, k;                      // cos(θ/2), sin(θ/2)/θ
  if (h2 < 2.5e-3) {
    // θ < 0.1 rad, one filter step: Taylor series to (θ/2)⁸, truncation below
    // 1e-19, and no sqrt, sin or cos (this runs twice per sample).
    c = 1.0 - h2 * (0.5 - h2 * (1.0 / 24.0 - h2 * (1.0 / 720.0 - h2 / 40320.0)));
    k = 0.5 * (1.0 - h2 * (1.0 / 6.0 - h2 * (1.0 / 120.0 - h2 * (1.0 / 5040.0 - h2 / 362880.0))));
  } else {
    const double theta = std::sqrt(theta2);
    c = std::cos(0.5 * theta);
    k = std::sin(0.5 * theta) / theta;
  }
  // c² + (kθ)² = 1 to rounding: unit without normalising.
  return Eigen::Quaterniond(c, k * phi.x(), k * phi.y(), k * phi.z());
}

Vec3d quat_log(const Eigen::Quaterniond& q_in) {
  Eigen::Quaterniond q = q_in.normalized();
  if (q.w() < 0.0) q.coeffs() = -q.coeffs();  // shortest rotation, angle <= pi
  const Vec3d v = q.vec();
  const double s = v.norm();
  if (s < 1e-12) return 2.0 * v / q.w();  // 2*atan2(s,w)/s -> 2/w
  return 2.0 * std::atan2(s, q.w()) / s * v;
}

Eigen::Quaterniond quat_from_wxyz(const Eigen::Vector4d& wxyz) {
  return Eigen::Quaterniond(wxyz[0], wxyz[1], wxyz[2], wxyz[3]);
}

Eigen::Vector4d quat_to_wxyz(const Eigen::Quaterniond& q) {
  return Eigen::Vector4d(q.w(), q.x(), q.y(), q.z());
}

double rotation_angle_between(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return quat_log(a.conjugate() * b).norm();
}

Eigen::Quaterniond attitude_from_gravity(const Vec3d& acc) {
  // R_es maps the sensor's measured up (acc/|acc|) onto z_e. The shortest such
  // rotation has no component about up, i.e. zero yaw in that sense.
  const Vec3d up_s = acc.normalized();
  Eigen::Quaterniond q_es = Eigen::Quaterniond::FromTwoVectors(up_s, Vec3d::UnitZ());
  return q_es.normalized();
}

Eigen::Quaterniond unit_quat_from_wxyz(double w, double x, double y, double z) {
  const Eigen::Quaterniond q(w, x, y, z);
  return std::abs(q.squaredNorm() - 1.0) <= 1e-12 ? q : q.normalized();
}

}  // namespace ironcal
