// SO(3) and quaternion helpers on Eigen. Conventions: conventions.h.
#pragma once

#include <Eigen/Geometry>

#include "ironcal/conventions.h"

namespace ironcal {

// Skew-symmetric matrix: skew(a) * b = a x b.
Mat3d skew(const Vec3d& a);

// The coefficients shared by Exp(φ) and its right Jacobian, θ = |φ|:
//   Exp(φ) = I + a·[φ]× + b·[φ]×²,  Jr(φ) = I − b·[φ]× + c·[φ]×²,
//   a = sin θ/θ, b = (1 − cos θ)/θ², c = (θ − sin θ)/θ³,
// below 0.1 rad by their Taylor series (truncation below 1e-17 relative; no
// sqrt, sin or cos, and no cancellation in c); theta2 = θ².
struct So3Coefficients {
  double a, b, c;
  explicit So3Coefficients(double theta2);
};

// Exponential map so(3) -> SO(3): rotation by |phi| rad about phi/|phi|
// (Rodrigues, exact at phi = 0). The second form reuses coefficients
// computed for phi.
Mat3d so3_exp(const Vec3d& phi);
Mat3d so3_exp(const Vec3d& phi, const So3Coefficients& k);
// Right Jacobian of SO(3): Exp(φ + dφ) ≈ Exp(φ)·Exp(Jr(φ)·dφ).
Mat3d so3_right_jacobian(const Vec3d& phi, const So3Coefficients& k);
// Logarithm SO(3) -> so(3), |result| in [0, pi]. Stable near 0 and near pi.
// R must be a rotation matrix (orthonormal, det +1).
Vec3d so3_log(const Mat3d& R);

// Quaternion versions, q = exp(phi/2). quat_exp(0) = identity.
Eigen::Quaterniond quat_exp(const Vec3d& phi);
// Rotation vector of q, |result| in [0, pi] (q and -q give the same result).
Vec3d quat_log(const Eigen::Quaterniond& q);

// Scalar-first [w, x, y, z] <-> Eigen (stored x, y, z, w). The only crossing.
Eigen::Quaterniond quat_from_wxyz(const Eigen::Vector4d& wxyz);
Eigen::Vector4d quat_to_wxyz(const Eigen::Quaterniond& q);
// [w x y z] as a unit quaternion: normalised, except when already unit to
// 1e-12 (then kept bit for bit, so that a log read, handed on and read
// again keeps the same attitudes).
Eigen::Quaterniond unit_quat_from_wxyz(double w, double x, double y, double z);

// Angle (rad) between two attitudes, in [0, pi].
double rotation_angle_between(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);

// Attitude R_es whose "up" axis in the sensor frame is the measured
// accelerometer direction, with zero yaw about up (heading is not observable
// from gravity). acc must be finite and non-zero.
Eigen::Quaterniond attitude_from_gravity(const Vec3d& acc);

}  // namespace ironcal
