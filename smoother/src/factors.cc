#include "ironcal/smoother/factors.h"

#include <cmath>

#include <ceres/manifold.h>

#include "ironcal/rotation.h"

namespace ironcal::smoother {
namespace {

// Right Jacobian of SO(3): Exp(φ + dφ) ≈ Exp(φ)·Exp(Jr(φ)·dφ).
Mat3d right_jacobian(const Vec3d& phi) {
  const double th = phi.norm();
  const Mat3d K = skew(phi);
  if (th < 1e-5) return Mat3d::Identity() - 0.5 * K + K * K / 6.0;
  return Mat3d::Identity() - (1.0 - std::cos(th)) / (th * th) * K + (th - std::sin(th)) / (th * th * th) * K * K;
}

}  // namespace

bool MagReadingCost::Evaluate(double const* const* p, double* residuals, double** jac) const {
  const double* q = p[0];
  const Eigen::Map<const Vec3d> m_e(p[1]);
  const double* w = p[2];
  const Eigen::Map<const Vec3d> b(p[4]);
  const double dt = p[5][0];
  // R_meas = R_k·A·B(b)·C(b, δ): keyframe, preintegrated gyro, bias correction, offset.
  const Eigen::Quaterniond qk = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
  const Mat3d Rk = qk.toRotationMatrix();
  const Mat3d A = Eigen::Quaterniond(f_.dq[0], f_.dq[1], f_.dq[2], f_.dq[3]).toRotationMatrix();
  const Vec3d phi_B = f_.J_b * b;
  const Vec3d omega = f_.gyr - b;
  const Vec3d phi_C = -omega * dt;
  const Mat3d B = so3_exp(phi_B), C = so3_exp(phi_C);
  const Vec3d u = A.transpose() * (Rk.transpose() * m_e);
  const Vec3d v = B.transpose() * u;
  const Vec3d Bc = C.transpose() * v;
  // The model and its Jacobians from residuals.h (J_Bp_Bc = W).
  const MagJacobians J = mag_jacobians(Bc, Eigen::Map<const Vec6d>(w));
  const double s = f_.mag.inv_sigma_m;
  Eigen::Map<Vec3d> r(residuals);
  r = (predict_raw(w, p[3], Bc) - f_.mag.Bp) * s;
  if (!jac) return true;
  const Mat3d Ws = J.J_Bp_Bc * s;
  const Mat3d Rmeas_t = (Rk * A * B * C).transpose();
  if (jac[0]) {
    // dBc/dθ = R_measᵀ·[m_e]× for a rotation Exp(θ) of R_k on the left.
    // ceres::QuaternionManifold's δ is half that rotation (Plus(q, δ) =
    // [cos|δ|, sin|δ|·δ/|δ|]·q) and its PlusJacobian PJ has PJᵀ·PJ = I, so
    // the ambient Jacobian J_q = 2·J_θ·PJᵀ gives J_q·PJ = J_δ.
    const Mat3d J_theta = Ws * Rmeas_t * skew(m_e);
    double pj[12];
    ceres::QuaternionManifold().PlusJacobian(q, pj);
    const Eigen::Map<const Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> PJ(pj);
    Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> J_q(jac[0]);
    J_q = 2.0 * J_theta * PJ.transpose();
  }
  if (jac[1]) {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_m(jac[1]);
    J_m = Ws * Rmeas_t;
  }
  if (jac[2]) {
    Eigen::Map<Eigen::Matrix<double, 3, 6, Eigen::RowMajor>> J_w(jac[2]);
    J_w = s * J.J_Bp_w;
  }
  if (jac[3]) {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_V(jac[3]);
    J_V = s * Mat3d::Identity();
  }
  if (jac[4] || jac[5]) {
    const Mat3d Jr_C = right_jacobian(phi_C);
    if (jac[4]) {
      const Mat3d dBc_db = C.transpose() * skew(v) * right_jacobian(phi_B) * f_.J_b + dt * skew(Bc) * Jr_C;
      Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_b(jac[4]);
      J_b = Ws * dBc_db;
    }
    if (jac[5]) {
      Eigen::Map<Vec3d> J_dt(jac[5]);
      J_dt = -Ws * (skew(Bc) * (Jr_C * omega));
    }
  }
  return true;
}

}  // namespace ironcal::smoother
