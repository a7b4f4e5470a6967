// Cost functors of the smoother. Attitudes are q_es blocks, Hamilton, scalar
// first [w x y z], on ceres::QuaternionManifold (left perturbation:
// Plus(q, δ) = Exp(δ)·q, a perturbation in the earth frame). The
// magnetometer residual is core's MagAttitudeResidual (residuals.h) at the
// reading's own attitude; MagReadingCost evaluates it with analytic
// Jacobians built on core's predict_raw and mag_jacobians. The functors here
// add the gyro, the accelerometer, the time offset and the gauges
// (factors_test: zero at truth, first order, Jacobians).
#pragma once

#include <ceres/rotation.h>
#include <ceres/loss_function.h>
#include <ceres/sized_cost_function.h>

#include <vector>

#include <Eigen/Core>

#include "ironcal/conventions.h"
#include "ironcal/residuals.h"

namespace ironcal::smoother {

// q = a ⊗ b, scalar first (T: double or Jet).
template <typename T>
void quat_mul(const T* a, const T* b, T* ab) {
  ceres::QuaternionProduct(a, b, ab);
}
template <typename T>
void quat_conj(const T* q, T* c) {
  c[0] = q[0];
  c[1] = -q[1];
  c[2] = -q[2];
  c[3] = -q[3];
}

// Magnetometer residual of a reading taken between keyframe k and the next,
// at the time it was taken. The reading stamped t_j was taken at t_j − δ;
// the attitude then was
//   q_k ⊗ ΔR_kj(b) ⊗ Exp(−(ω_j − b)·δ),  ΔR_kj(b) = ΔR̄_kj·Exp(J_b·b)
// (ΔR̄_kj: gyro preintegrated from the keyframe to t_j with zero bias; ω_j
// the raw gyro at t_j). For the keyframe's own reading ΔR̄ = I, J_b = 0.
// Blocks: q_k (4), m_e (3), w (6), V (3), gyro bias b (3), time offset δ (1, s).
struct MagReadingResidual {
  MagAttitudeResidual mag;
  Vec3d gyr;                                       // rad/s
  Eigen::Vector4d dq = Eigen::Vector4d(1, 0, 0, 0);  // ΔR̄_kj, [w x y z]
  Mat3d J_b = Mat3d::Zero();

  template <typename T>
  bool operator()(const T* q_k, const T* m_e, const T* w, const T* V, const T* b, const T* dt,
                  T* r) const {
    T corr[3], dq_corr[4], dq_bar[4], dq_kj[4], q_j[4], phi[3], dq_off[4], q_meas[4];
    for (int i = 0; i < 3; ++i) {
      corr[i] = T(J_b(i, 0)) * b[0] + T(J_b(i, 1)) * b[1] + T(J_b(i, 2)) * b[2];
      phi[i] = -(T(gyr[i]) - b[i]) * dt[0];
    }
    for (int i = 0; i < 4; ++i) dq_bar[i] = T(dq[i]);
    ceres::AngleAxisToQuaternion(corr, dq_corr);
    quat_mul(dq_bar, dq_corr, dq_kj);
    quat_mul(q_k, dq_kj, q_j);
    ceres::AngleAxisToQuaternion(phi, dq_off);
    quat_mul(q_j, dq_off, q_meas);
    return mag(q_meas, m_e, w, V, r);
  }
};

// MagReadingResidual with analytic Jacobians (what the solvers use; the
// templated functor above stays as the definition it is tested against,
// tests/cpp/smoother_test.cc). Same blocks and residual; the q_k Jacobian is
// given in the ambient 4-vector such that, times the manifold's
// PlusJacobian, it is the derivative in the left perturbation δ.
class MagReadingCost : public ceres::SizedCostFunction<3, 4, 3, 6, 3, 3, 1> {
 public:
  explicit MagReadingCost(const MagReadingResidual& f) : f_(f) {}
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;

 private:
  MagReadingResidual f_;
};

// The magnetometer readings of one keyframe (its own and those attached to
// it) as one residual block, same blocks as MagReadingCost. One block per
// keyframe instead of one per reading: Ceres' cost per block (evaluation,
// Jacobian layout, JᵀJ terms) is most of a batch solve with all readings
// attached. Up to 6 readings: 3 rows per reading, in order, each
// MagReadingCost's. More (a 286 Hz log's keyframe at 20 Hz has 14): 20
// rows whose ½|r|², Jᵀr and JᵀJ are those of the readings' rows stacked
// (a factor of the Gram of [J r]; without Jacobians, |r| in the first row
// and zeros), which is all a Levenberg-Marquardt step, the covariance and
// the window's marginalisation use: Ceres' work per Jacobian entry then
// scales with 20 rows, not 3 per reading. A row of it is not one reading's.
//
// The robust loss acts on each reading's squared residual s, inside the
// block (a loss given to Ceres would act on the block's sum), in one of two
// linearisations of the same cost ½·Σρ(s):
// - kExactCost (the solve): each reading's rows are √(ρ(s)/s)·r with their
//   exact Jacobian, so Ceres' ½|r|² is ½·Σρ(s) and its gradient Σρ'·Jᵀr;
// - kInformation (covariance, marginalisation): ceres::Corrector's rows,
//   √ρ'·r and √ρ'·(I − α·r̂r̂ᵀ)·J, whose JᵀJ is the robust cost's
//   Gauss-Newton information, as ceres::Problem::Evaluate gives with a loss.
enum class RobustLinearisation { kExactCost, kInformation };

class KeyframeMagCost : public ceres::CostFunction {
 public:
  // loss: null for none; both it and *mode outlive the cost (mode is read
  // at each Evaluate).
  KeyframeMagCost(std::vector<MagReadingResidual> readings, const ceres::LossFunction* loss,
                  const RobustLinearisation* mode);
  bool Evaluate(double const* const* parameters, double* residuals, double** jacobians) const override;
  std::size_t readings() const { return readings_.size(); }

 private:
  std::vector<MagReadingResidual> readings_;
  std::vector<Mat3d, Eigen::aligned_allocator<Mat3d>> A_t_;  // each reading's ΔR̄ᵀ
  const ceres::LossFunction* loss_;
  const RobustLinearisation* mode_;
  bool compressed_;  // more than 20 rows: returned as 20 with the same ½|r|², Jᵀr, JᵀJ
};

// Gyro residual between consecutive keyframes k, k+1 (3 values):
//   r = Log(ΔR(b)ᵀ · R_kᵀ·R_{k+1}) / σθ,  ΔR(b) = ΔR̄·Exp(J_b·(b − b̄)),
// ΔR̄ the gyro preintegrated with the bias b̄ and J_b its bias Jacobian
// (first order, as in IMU preintegration). Blocks q_k, q_{k+1} (4), b (3).
struct GyroResidual {
  Eigen::Vector4d dq_bar;  // ΔR̄ as a quaternion [w x y z]
  Mat3d J_b;
  Vec3d b_bar;             // rad/s
  double inv_sigma;        // 1/rad

  template <typename T>
  bool operator()(const T* q0, const T* q1, const T* b, T* r) const {
    T db[3], corr[3], dq_corr[4], dq_pred[4], dq_bar_t[4];
    for (int i = 0; i < 3; ++i) db[i] = b[i] - T(b_bar[i]);
    for (int i = 0; i < 3; ++i) {
      corr[i] = T(J_b(i, 0)) * db[0] + T(J_b(i, 1)) * db[1] + T(J_b(i, 2)) * db[2];
    }
    ceres::AngleAxisToQuaternion(corr, dq_corr);
    for (int i = 0; i < 4; ++i) dq_bar_t[i] = T(dq_bar[i]);
    quat_mul(dq_bar_t, dq_corr, dq_pred);
    T q0c[4], rel[4], pred_c[4], err[4];
    quat_conj(q0, q0c);
    quat_mul(q0c, q1, rel);  // R_kᵀ·R_{k+1}
    quat_conj(dq_pred, pred_c);
    quat_mul(pred_c, rel, err);
    ceres::QuaternionToAngleAxis(err, r);
    for (int i = 0; i < 3; ++i) r[i] *= T(inv_sigma);
    return true;
  }
};

// Gravity direction (3 values): measured up a/|a| against R_esᵀ·z_e,
// divided by σ/weight, weight = exp(−2|1 − |a|/g|) as the improved filter's
// adaptive gain, so samples with linear acceleration count little. Block q_es.
struct GravityResidual {
  Vec3d up_meas;       // unit, sensor frame
  double inv_sigma;    // weight / σ (1/rad)

  template <typename T>
  bool operator()(const T* q_es, T* r) const {
    // R_esᵀ·z_e: the third row of R_es = ...; via the conjugate rotation.
    T qc[4];
    quat_conj(q_es, qc);
    const T z[3] = {T(0), T(0), T(1)};
    T up[3];
    ceres::UnitQuaternionRotatePoint(qc, z, up);
    for (int i = 0; i < 3; ++i) r[i] = (up[i] - T(up_meas[i])) * T(inv_sigma);
    return true;
  }
};

// Gauges, as stiff residuals (σ = 1e-3 of the unit):
//   heading: the east component of m_e is zero (world y axis = magnetic north);
//   scale:   |m_e| = field_strength, or det W = 1 when no field strength is given.
struct HeadingGauge {
  template <typename T>
  bool operator()(const T* m_e, T* r) const {
    r[0] = m_e[0] * T(1e3);
    return true;
  }
};
struct FieldStrengthGauge {
  double F;
  template <typename T>
  bool operator()(const T* m_e, T* r) const {
    using std::sqrt;
    r[0] = (sqrt(m_e[0] * m_e[0] + m_e[1] * m_e[1] + m_e[2] * m_e[2]) - T(F)) * T(1e3 / F);
    return true;
  }
};
struct UnitDeterminantGauge {
  template <typename T>
  bool operator()(const T* w, T* r) const {
    r[0] = (soft_iron_matrix(w).determinant() - T(1)) * T(1e3);
    return true;
  }
};

// A soft-iron model with fewer parameters than the symmetric W, held by a
// stiff residual (σ 1e-4, like the det gauge's): diagonal, W12 = W13 = W23 = 0;
// scale, also W11 = W22 = W33 (W = s·I).
struct SoftIronModelConstraint {
  bool scale = false;  // false: diagonal
  template <typename T>
  bool operator()(const T* w, T* r) const {
    for (int i = 0; i < 3; ++i) r[i] = w[3 + i] * T(1e4);
    r[3] = scale ? (w[0] - w[1]) * T(1e4) : T(0);
    r[4] = scale ? (w[1] - w[2]) * T(1e4) : T(0);
    return true;
  }
};

// Gaussian prior on a Euclidean block: r = (x − mean)/σ elementwise.
template <int N>
struct DiagonalPrior {
  Eigen::Matrix<double, N, 1> mean, inv_sigma;
  template <typename T>
  bool operator()(const T* x, T* r) const {
    for (int i = 0; i < N; ++i) r[i] = (x[i] - T(mean[i])) * T(inv_sigma[i]);
    return true;
  }
};

// A Gaussian prior with a full covariance: r = L⁻¹·(x − mean), Σ = L·Lᵀ.
template <int N>
struct GaussianPrior {
  Eigen::Matrix<double, N, 1> mean;
  Eigen::Matrix<double, N, N> sqrt_info;  // L⁻¹
  template <typename T>
  bool operator()(const T* x, T* r) const {
    for (int i = 0; i < N; ++i) {
      r[i] = T(0.0);
      for (int j = 0; j < N; ++j) r[i] += T(sqrt_info(i, j)) * (x[j] - T(mean[j]));
    }
    return true;
  }
};

}  // namespace ironcal::smoother
