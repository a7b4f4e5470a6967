// The magnetometer measurement model, written once (paper eq. 10 and 16):
// the prediction predict_raw, its Jacobians mag_jacobians, the inverse
// InverseModel (Bc = W⁻¹(Bp − V), with its Jacobian in w, V) and the residual
// functors. Built on them: the EKF's update (its hand-expanded P·Hᵀ pinned
// to the dense update with H() by ekf_test), its start-up window and
// initialisation, the quality report's heading error, every calibrated
// output, and the smoother's MagReadingCost (analytic, pinned to the
// templated MagReadingResidual by smoother_test). Tests prove the analytic
// Jacobian equal to the ceres::Jet one of MagResidual.
#pragma once

#include <Eigen/Geometry>
#include <Eigen/LU>

#include "ironcal/conventions.h"

namespace ironcal {

// The weight of a reading taken while the sensor turned at `rate` (rad/s):
// min(1, rate/full_weight_rate), at least kMinRotationWeight; 1 when
// full_weight_rate is 0 (off). Readings at one attitude repeat one error —
// the magnetometer's slow noise, the model's error there — that does not
// average out with time spent at that attitude, only over attitudes
// covered; so a rest weighs as about one attitude, not as its duration.
// The EKF (EkfConfig::full_weight_rate) and the smoother
// (SmootherSettings::full_weight_rate) weigh their readings by it.
inline constexpr double kMinRotationWeight = 1e-3;
inline double rotation_weight(double rate, double full_weight_rate) {
  if (!(full_weight_rate > 0.0)) return 1.0;
  const double w = rate / full_weight_rate;
  return w >= 1.0 ? 1.0 : (w > kMinRotationWeight ? w : kMinRotationWeight);
}

// Predicted raw reading Bp = W(w)·Bc + V (paper eq. 10). T: double or ceres::Jet.
template <typename T>
Vec3<T> predict_raw(const T* w, const T* V, const Vec3<T>& Bc) {
  return soft_iron_matrix(w) * Bc + Eigen::Map<const Vec3<T>>(V);
}

// The model inverted: the calibrated reading Bc = W⁻¹(Bp − V), the one place
// every estimator, metric and writer turns a raw reading into a field.
// Built once per (W, V): W⁻¹ is computed here, not per reading.
class InverseModel {
 public:
  InverseModel() : W_inv_(Mat3d::Identity()), V_(Vec3d::Zero()) {}  // W = I, V = 0
  InverseModel(const Mat3d& W, const Vec3d& V) : W_inv_(W.inverse()), V_(V) {}
  Vec3d operator()(const Vec3d& Bp) const { return W_inv_ * (Bp - V_); }
  const Mat3d& W_inv() const { return W_inv_; }
  // d Bc / d[w (6), V (3)] at a fixed reading, Bc the calibrated reading:
  // −W⁻¹·[J_Bp_w(Bc), I] (the model's Jacobians, mag_jacobians, below).
  Eigen::Matrix<double, 3, 9> jacobian_wV(const Vec3d& Bc) const;

 private:
  Mat3d W_inv_;
  Vec3d V_;
};

// r = (W·Bc + V − Bp) / σm: 3 values, unitless. Parameter blocks Bc (3, µT),
// w (6, [W11 W22 W33 W12 W13 W23]), V (3, µT).
struct MagResidual {
  Vec3d Bp;            // µT, one raw sample
  double inv_sigma_m;  // 1/µT

  template <typename T>
  bool operator()(const T* Bc, const T* w, const T* V, T* r) const {
    const Vec3<T> bc = Eigen::Map<const Vec3<T>>(Bc);
    const Vec3<T> pred = predict_raw(w, V, bc);
    Eigen::Map<Vec3<T>> res(r);
    res = (pred - Bp.cast<T>()) * T(inv_sigma_m);
    return true;
  }
};

// The same residual with Bc = R_esᵀ·m_e from an attitude and the earth
// field: parameter blocks q_es (4, Hamilton, scalar first [w x y z], as
// ceres::QuaternionManifold), m_e (3, µT, ENU), w (6), V (3).
struct MagAttitudeResidual {
  Vec3d Bp;
  double inv_sigma_m;

  template <typename T>
  bool operator()(const T* q_es, const T* m_e, const T* w, const T* V, T* r) const {
    const Eigen::Quaternion<T> q(q_es[0], q_es[1], q_es[2], q_es[3]);
    const Vec3<T> Bc = q.conjugate() * Eigen::Map<const Vec3<T>>(m_e);
    return MagResidual{Bp, inv_sigma_m}(Bc.data(), w, V, r);
  }
};

// Analytic Jacobians of predict_raw (paper eq. 16): the model is bilinear in
// (W, Bc), so J_Bp_Bc = W, J_Bp_V = I and J_Bp_w is linear in Bc.
struct MagJacobians {
  Mat3d J_Bp_Bc;                     // = W
  Eigen::Matrix<double, 3, 6> J_Bp_w;
  // H = [J_Bp_Bc, J_Bp_w, I3], the 3×12 measurement matrix in state order.
  Eigen::Matrix<double, 3, kStateDim> H() const;
};
MagJacobians mag_jacobians(const Vec3d& Bc, const Vec6d& w);

inline Eigen::Matrix<double, 3, 9> InverseModel::jacobian_wV(const Vec3d& Bc) const {
  Eigen::Matrix<double, 3, 9> J;
  J.leftCols<6>() = -W_inv_ * mag_jacobians(Bc, Vec6d::Zero()).J_Bp_w;  // J_Bp_w does not depend on w
  J.rightCols<3>() = -W_inv_;
  return J;
}

}  // namespace ironcal
