// ironcal conventions, written once. Every other header refers here.
//
// Frames
//   e  earth frame, East-North-Up (ENU). Gravity points along -z_e; an
//      accelerometer at rest reads about +g along +z_e ("up").
//   s  sensor (body) frame of the IMU and magnetometer (assumed co-aligned).
//   R_ab rotates vectors from frame b into frame a: v_a = R_ab * v_b.
//   The attitude is R_es (sensor to earth, "body to world"), as the BROAD
//   logs' reference orientation. q_es is its Hamilton unit quaternion.
//
// Measurement model (Li et al. 2020, eq. 9-10)
//   Bc = R_es^T * m_e        earth field in the sensor frame (µT)
//   Bp = W * Bc + V          raw magnetometer reading (µT)
//   Bc = W^-1 * (Bp - V)     calibrated reading
//   W symmetric (soft iron), V hard iron (µT).
//
// W's six parameters are always ordered [W11 W22 W33 W12 W13 W23]; build the
// matrix only through soft_iron_matrix() / soft_iron_params().
//
// Quaternions: Hamilton, scalar first [w, x, y, z] in arrays, files and NumPy.
// Eigen stores x, y, z, w internally: convert only through quat_from_wxyz() and
// quat_to_wxyz() (rotation.h).
//
// Units inside the library: s, rad/s, m/s^2, µT. tools/ converts foreign logs.
#pragma once

#include <Eigen/Core>

namespace ironcal {

template <typename T>
using Vec3 = Eigen::Matrix<T, 3, 1>;
template <typename T>
using Mat3 = Eigen::Matrix<T, 3, 3>;
using Vec3d = Vec3<double>;
using Mat3d = Mat3<double>;
using Vec6d = Eigen::Matrix<double, 6, 1>;

// Standard gravity (m/s^2), ISO 80000-3; the adaptive gain compares |a| with it.
constexpr double kGravity = 9.80665;

// Index of each state block in the 12-state EKF (paper eq. 11):
// x = [Bc (3), W11 W22 W33 W12 W13 W23 (6), V (3)].
constexpr int kStateDim = 12;
constexpr int kIdxBc = 0;
constexpr int kIdxW = 3;
constexpr int kIdxV = 9;

// W from its six parameters [W11 W22 W33 W12 W13 W23]. T: double or ceres::Jet.
template <typename T>
Mat3<T> soft_iron_matrix(const T* w) {
  Mat3<T> W;
  W << w[0], w[3], w[4],
       w[3], w[1], w[5],
       w[4], w[5], w[2];
  return W;
}

// The six parameters of a symmetric W (the upper triangle is read).
inline Vec6d soft_iron_params(const Mat3d& W) {
  Vec6d w;
  w << W(0, 0), W(1, 1), W(2, 2), W(0, 1), W(0, 2), W(1, 2);
  return w;
}

}  // namespace ironcal
