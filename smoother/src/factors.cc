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

// What the readings of one keyframe share at a point: R_kᵀ, and the
// attitude Jacobian's keyframe factor K_q = 2·R_kᵀ·[m_e]×·PJᵀ.
struct KeyframeTerms {
  Mat3d Rk_t;
  Eigen::Matrix<double, 3, 4> K_q;
  KeyframeTerms(const double* q, const double* m_e, bool jacobian) {
    Rk_t = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix().transpose();
    if (!jacobian) return;
    // dBc/dθ = R_measᵀ·[m_e]× for a rotation Exp(θ) of R_k on the left.
    // ceres::QuaternionManifold's δ is half that rotation (Plus(q, δ) =
    // [cos|δ|, sin|δ|·δ/|δ|]·q) and its PlusJacobian PJ has PJᵀ·PJ = I, so
    // the ambient Jacobian J_q = 2·J_θ·PJᵀ gives J_q·PJ = J_δ.
    double pj[12];
    ceres::QuaternionManifold().PlusJacobian(q, pj);
    const Eigen::Map<const Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> PJ(pj);
    K_q = 2.0 * Rk_t * skew(Eigen::Map<const Vec3d>(m_e)) * PJ.transpose();
  }
};

// One reading's residual and Jacobians (MagReadingCost's, and each of
// KeyframeMagCost's readings); A_t = ΔR̄_kjᵀ.
bool evaluate_reading(const MagReadingResidual& f, const Mat3d& A_t, const KeyframeTerms& kt, double const* const* p,
                      double* residuals, double** jac) {
  const Eigen::Map<const Vec3d> m_e(p[1]);
  const double* w = p[2];
  const Eigen::Map<const Vec3d> b(p[4]);
  const double dt = p[5][0];
  // R_meas = R_k·A·B(b)·C(b, δ): keyframe, preintegrated gyro, bias correction, offset.
  const Vec3d phi_B = f.J_b * b;
  const Vec3d omega = f.gyr - b;
  const Vec3d phi_C = -omega * dt;
  const Mat3d B = so3_exp(phi_B), C = so3_exp(phi_C);
  const Vec3d u = A_t * (kt.Rk_t * m_e);
  const Vec3d v = B.transpose() * u;
  const Vec3d Bc = C.transpose() * v;
  // The model and its Jacobians from residuals.h (J_Bp_Bc = W).
  const MagJacobians J = mag_jacobians(Bc, Eigen::Map<const Vec6d>(w));
  const double s = f.mag.inv_sigma_m;
  Eigen::Map<Vec3d> r(residuals);
  r = (predict_raw(w, p[3], Bc) - f.mag.Bp) * s;
  if (!jac) return true;
  const Mat3d Ws = J.J_Bp_Bc * s;
  const Mat3d WM = Ws * (C.transpose() * B.transpose() * A_t);  // Ws·R_measᵀ·R_k
  if (jac[0]) {
    Eigen::Map<Eigen::Matrix<double, 3, 4, Eigen::RowMajor>> J_q(jac[0]);
    J_q = WM * kt.K_q;
  }
  if (jac[1]) {
    Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>> J_m(jac[1]);
    J_m = WM * kt.Rk_t;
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
      const Mat3d dBc_db = C.transpose() * skew(v) * right_jacobian(phi_B) * f.J_b + dt * skew(Bc) * Jr_C;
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

Mat3d dq_transposed(const MagReadingResidual& f) {
  return Eigen::Quaterniond(f.dq[0], f.dq[1], f.dq[2], f.dq[3]).toRotationMatrix().transpose();
}

}  // namespace

bool MagReadingCost::Evaluate(double const* const* p, double* residuals, double** jac) const {
  return evaluate_reading(f_, dq_transposed(f_), KeyframeTerms(p[0], p[1], jac && jac[0]), p, residuals, jac);
}

KeyframeMagCost::KeyframeMagCost(std::vector<MagReadingResidual> readings, const ceres::LossFunction* loss,
                                 const RobustLinearisation* mode)
    : readings_(std::move(readings)), loss_(loss), mode_(mode) {
  A_t_.reserve(readings_.size());
  for (const MagReadingResidual& f : readings_) A_t_.push_back(dq_transposed(f));
  set_num_residuals(3 * static_cast<int>(readings_.size()));
  for (int size : {4, 3, 6, 3, 3, 1}) mutable_parameter_block_sizes()->push_back(size);
}

bool KeyframeMagCost::Evaluate(double const* const* p, double* residuals, double** jac) const {
  constexpr int kSizes[6] = {4, 3, 6, 3, 3, 1};
  constexpr int kCols = 20;  // the blocks side by side, for one reading
  double r[3], J[3 * kCols] = {};
  double Jblock[6][3 * 6];
  double* Jptr[6];
  for (int b = 0; b < 6; ++b) Jptr[b] = jac && jac[b] ? Jblock[b] : nullptr;
  const KeyframeTerms kt(p[0], p[1], jac && jac[0]);
  for (std::size_t i = 0; i < readings_.size(); ++i) {
    if (!evaluate_reading(readings_[i], A_t_[i], kt, p, r, jac ? Jptr : nullptr)) return false;
    // The reading's rows [J_q J_m J_w J_V J_b J_δ] as one 3 × 20 row-major matrix.
    Eigen::Map<Eigen::Matrix<double, 3, kCols, Eigen::RowMajor>> Jr(J);
    if (jac) {
      for (int b = 0, at = 0; b < 6; at += kSizes[b++]) {
        if (!Jptr[b]) continue;
        Jr.middleCols(at, kSizes[b]) =
            Eigen::Map<const Eigen::Matrix<double, 3, Eigen::Dynamic, Eigen::RowMajor>>(Jptr[b], 3, kSizes[b]);
      }
    }
    Eigen::Map<Vec3d> rv(r);
    if (loss_) {
      const double s = rv.squaredNorm();
      double rho[3];
      loss_->Evaluate(s, rho);
      if (*mode_ == RobustLinearisation::kExactCost) {
        // r̃ = k·r, k = √(ρ/s) (→ √ρ'(0) as s → 0); J̃ = k·J + r·(2·dk/ds)·rᵀJ.
        const double k = s > 1e-300 ? std::sqrt(rho[0] / s) : std::sqrt(rho[1]);
        if (jac) {
          const double dk = s > 1e-12 ? (rho[1] * s - rho[0]) / (2.0 * s * s * k) : 0.0;
          const Eigen::Matrix<double, 1, kCols> rJ = rv.transpose() * Jr;
          Jr = k * Jr + (2.0 * dk) * rv * rJ;
        }
        rv *= k;
      } else {
        // ceres::Corrector (internal/ceres/corrector.cc), per reading.
        const double sqrt_rho1 = std::sqrt(rho[1]);
        double scale = sqrt_rho1, alpha_sq_norm = 0.0;
        if (s > 0.0 && rho[2] > 0.0) {
          const double alpha = 1.0 - std::sqrt(1.0 + 2.0 * s * rho[2] / rho[1]);
          scale = sqrt_rho1 / (1.0 - alpha);
          alpha_sq_norm = alpha / s;
        }
        if (jac) {
          const Eigen::Matrix<double, 1, kCols> rJ = rv.transpose() * Jr;
          Jr = sqrt_rho1 * (Jr - alpha_sq_norm * rv * rJ);
        }
        rv *= scale;
      }
    }
    for (int k = 0; k < 3; ++k) residuals[3 * i + static_cast<std::size_t>(k)] = r[k];
    if (!jac) continue;
    for (int b = 0, at = 0; b < 6; at += kSizes[b++]) {
      if (!jac[b]) continue;
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> out(
          jac[b] + 3 * i * static_cast<std::size_t>(kSizes[b]), 3, kSizes[b]);
      out = Jr.middleCols(at, kSizes[b]);
    }
  }
  return true;
}

}  // namespace ironcal::smoother
