#include "ironcal/smoother/factors.h"

#include <algorithm>
#include <cmath>

#include <ceres/manifold.h>

#include "ironcal/rotation.h"

namespace ironcal::smoother {
namespace {

// What the readings of one keyframe share at a point: R_kᵀ, and the
// attitude Jacobian's keyframe factor K_q = 2·R_kᵀ·[m_e]×·PJᵀ.
// With tangent, K_q's first three columns are the derivative in δ itself
// (2·R_kᵀ·[m_e]×) and its fourth is zero.
struct KeyframeTerms {
  Mat3d Rk_t;
  Eigen::Matrix<double, 3, 4> K_q;
  Eigen::Matrix<double, 4, 3, Eigen::RowMajor> PJ;
  KeyframeTerms(const double* q, const double* m_e, bool jacobian, bool tangent = false) {
    Rk_t = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix().transpose();
    if (!jacobian) return;
    // dBc/dθ = R_measᵀ·[m_e]× for a rotation Exp(θ) of R_k on the left.
    // ceres::QuaternionManifold's δ is half that rotation (Plus(q, δ) =
    // [cos|δ|, sin|δ|·δ/|δ|]·q) and its PlusJacobian PJ has PJᵀ·PJ = I, so
    // the ambient Jacobian J_q = 2·J_θ·PJᵀ gives J_q·PJ = J_δ.
    ceres::QuaternionManifold().PlusJacobian(q, PJ.data());
    const Mat3d K_delta = 2.0 * Rk_t * skew(Eigen::Map<const Vec3d>(m_e));
    if (tangent) {
      K_q << K_delta, Vec3d::Zero();
    } else {
      K_q = K_delta * PJ.transpose();
    }
  }
};

// One reading's Jacobian blocks [J_q J_m J_w J_V J_b J_δ] side by side.
constexpr int kBlockSizes[6] = {4, 3, 6, 3, 3, 1};
constexpr int kBlockAt[6] = {0, 4, 7, 13, 16, 19};
constexpr int kCols = 20;
using ReadingJacobian = Eigen::Matrix<double, 3, kCols, Eigen::RowMajor>;

// One reading's residual r and, when J is given, the Jacobian blocks b with
// want[b] into J (MagReadingCost's, and each of KeyframeMagCost's
// readings); A_t = ΔR̄_kjᵀ.
void evaluate_reading(const MagReadingResidual& f, const Mat3d& A_t, const KeyframeTerms& kt, double const* const* p,
                      Vec3d* r, ReadingJacobian* J, const bool* want) {
  const Eigen::Map<const Vec3d> m_e(p[1]);
  const double* w = p[2];
  const Eigen::Map<const Vec3d> b(p[4]);
  const double dt = p[5][0];
  // R_meas = R_k·A·B(b)·C(b, δ): keyframe, preintegrated gyro, bias correction, offset.
  const Vec3d phi_B = f.J_b * b;
  const Vec3d omega = f.gyr - b;
  const Vec3d phi_C = -omega * dt;
  const So3Coefficients k_B(phi_B.squaredNorm()), k_C(phi_C.squaredNorm());
  const Mat3d B = so3_exp(phi_B, k_B), C = so3_exp(phi_C, k_C);
  const Vec3d u = A_t * (kt.Rk_t * m_e);
  const Vec3d v = B.transpose() * u;
  const Vec3d Bc = C.transpose() * v;
  // The model and its Jacobians from residuals.h (J_Bp_Bc = W).
  const MagJacobians mj = mag_jacobians(Bc, Eigen::Map<const Vec6d>(w));
  const double s = f.mag.inv_sigma_m;
  *r = (predict_raw(w, p[3], Bc) - f.mag.Bp) * s;
  if (!J) return;
  const Mat3d Ws = mj.J_Bp_Bc * s;
  const Mat3d WM = Ws * (C.transpose() * B.transpose() * A_t);  // Ws·R_measᵀ·R_k
  if (want[0]) J->middleCols<4>(kBlockAt[0]) = WM * kt.K_q;
  if (want[1]) J->middleCols<3>(kBlockAt[1]) = WM * kt.Rk_t;
  if (want[2]) J->middleCols<6>(kBlockAt[2]) = s * mj.J_Bp_w;
  if (want[3]) J->middleCols<3>(kBlockAt[3]) = s * Mat3d::Identity();
  if (want[4] || want[5]) {
    const Mat3d Jr_C = so3_right_jacobian(phi_C, k_C);
    if (want[4]) {
      const Mat3d dBc_db =
          C.transpose() * skew(v) * so3_right_jacobian(phi_B, k_B) * f.J_b + dt * skew(Bc) * Jr_C;
      J->middleCols<3>(kBlockAt[4]) = Ws * dBc_db;
    }
    if (want[5]) J->col(kBlockAt[5]) = -Ws * (skew(Bc) * (Jr_C * omega));
  }
}

// Row-block i of a parameter block's Jacobian (3 rows per reading) from J.
template <int B>
void put_block(double** jac, std::size_t i, const ReadingJacobian& J) {
  if (!jac[B]) return;
  constexpr int n = kBlockSizes[B];
  Eigen::Map<Eigen::Matrix<double, 3, n, n == 1 ? Eigen::ColMajor : Eigen::RowMajor>>(jac[B] + 3 * n * i) =
      J.middleCols<n>(kBlockAt[B]);
}
void put_blocks(double** jac, std::size_t i, const ReadingJacobian& J) {
  put_block<0>(jac, i, J);
  put_block<1>(jac, i, J);
  put_block<2>(jac, i, J);
  put_block<3>(jac, i, J);
  put_block<4>(jac, i, J);
  put_block<5>(jac, i, J);
}

Mat3d dq_transposed(const MagReadingResidual& f) {
  return Eigen::Quaterniond(f.dq[0], f.dq[1], f.dq[2], f.dq[3]).toRotationMatrix().transpose();
}

}  // namespace

bool MagReadingCost::Evaluate(double const* const* p, double* residuals, double** jac) const {
  bool want[6] = {};
  for (int b = 0; b < 6; ++b) want[b] = jac && jac[b];
  ReadingJacobian J = ReadingJacobian::Zero();
  Vec3d r;
  evaluate_reading(f_, dq_transposed(f_), KeyframeTerms(p[0], p[1], want[0]), p, &r, jac ? &J : nullptr, want);
  Eigen::Map<Vec3d> out(residuals);
  out = r;
  if (jac) put_blocks(jac, 0, J);
  return true;
}

namespace {

// The loss applied to one reading's r and J (when given), in the
// linearisation mode (factors.h).
void robustify(const ceres::LossFunction& loss, RobustLinearisation mode, Vec3d* r, ReadingJacobian* J) {
  Vec3d& rv = *r;
  const double s = rv.squaredNorm();
  double rho[3];
  loss.Evaluate(s, rho);
  if (mode == RobustLinearisation::kExactCost) {
    // r̃ = k·r, k = √(ρ/s) (→ √ρ'(0) as s → 0); J̃ = k·J + r·(2·dk/ds)·rᵀJ.
    const double k = s > 1e-300 ? std::sqrt(rho[0] / s) : std::sqrt(rho[1]);
    if (J) {
      const double dk = s > 1e-12 ? (rho[1] * s - rho[0]) / (2.0 * s * s * k) : 0.0;
      const Eigen::Matrix<double, 1, kCols> rJ = rv.transpose() * *J;
      *J = k * *J + (2.0 * dk) * rv * rJ;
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
    if (J) {
      const Eigen::Matrix<double, 1, kCols> rJ = rv.transpose() * *J;
      *J = sqrt_rho1 * (*J - alpha_sq_norm * rv * rJ);
    }
    rv *= scale;
  }
}

// A keyframe's readings in rows of at most 20: the 19 tangent columns and
// the residual (KeyframeMagCost::Evaluate).
constexpr int kCompressedRows = kCols;
using Gram = Eigen::Matrix<double, kCols, kCols>;

// M with MᵀM = G for a positive semidefinite G (rows of zeros past its
// rank): Cholesky with diagonal pivoting, stopped where what remains of the
// diagonal is below 1e-14 of G's largest entry (what is left out is below
// that too). (Eigen's pivoted LDLT, tried first, gave factors that did
// not reproduce the rank-deficient Grams of real keyframes.)
void gram_factor(Gram S, Eigen::Matrix<double, kCompressedRows, kCols>* M) {
  M->setZero();
  const double tol = 1e-14 * S.diagonal().maxCoeff();
  for (int k = 0; k < kCompressedRows; ++k) {
    Eigen::Index p = 0;
    const double d = S.diagonal().maxCoeff(&p);
    if (!(d > tol)) break;
    const Eigen::Matrix<double, 1, kCols> row = S.row(p) / std::sqrt(d);
    M->row(k) = row;
    S.noalias() -= row.transpose().lazyProduct(row);
  }
}

}  // namespace

KeyframeMagCost::KeyframeMagCost(std::vector<MagReadingResidual> readings, const ceres::LossFunction* loss,
                                 const RobustLinearisation* mode)
    : readings_(std::move(readings)), loss_(loss), mode_(mode) {
  A_t_.reserve(readings_.size());
  for (const MagReadingResidual& f : readings_) A_t_.push_back(dq_transposed(f));
  const int rows = 3 * static_cast<int>(readings_.size());
  compressed_ = rows > kCompressedRows;
  set_num_residuals(compressed_ ? kCompressedRows : rows);
  for (int size : {4, 3, 6, 3, 3, 1}) mutable_parameter_block_sizes()->push_back(size);
}

bool KeyframeMagCost::Evaluate(double const* const* p, double* residuals, double** jac) const {
  bool want[6] = {};
  for (int b = 0; b < 6; ++b) want[b] = jac && jac[b];
  // Blocks not wanted stay zero: the loss's corrections act column by
  // column, so they never enter the wanted ones.
  ReadingJacobian Jr = ReadingJacobian::Zero();
  const KeyframeTerms kt(p[0], p[1], want[0], /*tangent=*/compressed_);
  if (!compressed_) {
    for (std::size_t i = 0; i < readings_.size(); ++i) {
      Vec3d rv;
      evaluate_reading(readings_[i], A_t_[i], kt, p, &rv, jac ? &Jr : nullptr, want);
      if (loss_) robustify(*loss_, *mode_, &rv, jac ? &Jr : nullptr);
      Eigen::Map<Vec3d>(residuals + 3 * i) = rv;
      if (jac) put_blocks(jac, i, Jr);
    }
    return true;
  }
  // Compressed: G = AᵀA over the readings' rows A = [J_δ r J_m J_w J_V J_b
  // J_δt] (the attitude in its tangent, the residual in the attitude's
  // spare ambient column), then any M with MᵀM = G (gram_factor) gives
  // the rows returned, the residual M's column 3. Their
  // ½|r|², Jᵀr and JᵀJ are the stacked readings' — all a Gauss-Newton or
  // Levenberg-Marquardt step, a covariance or a marginalisation uses.
  // Without Jacobians only the cost is asked for: |r| in the first row.
  if (!jac) {
    double ss = 0.0;
    for (std::size_t i = 0; i < readings_.size(); ++i) {
      Vec3d rv;
      evaluate_reading(readings_[i], A_t_[i], kt, p, &rv, nullptr, want);
      if (loss_) robustify(*loss_, *mode_, &rv, nullptr);
      ss += rv.squaredNorm();
    }
    Eigen::Map<Eigen::Matrix<double, kCompressedRows, 1>> out(residuals);
    out.setZero();
    out[0] = std::sqrt(ss);
    return true;
  }
  Gram G = Gram::Zero();
  for (std::size_t i = 0; i < readings_.size(); ++i) {
    Vec3d rv;
    evaluate_reading(readings_[i], A_t_[i], kt, p, &rv, &Jr, want);
    if (loss_) robustify(*loss_, *mode_, &rv, &Jr);
    Jr.col(3) = rv;
    G.noalias() += Jr.transpose().lazyProduct(Jr);
  }
  // A non-finite reading would end the factor at its first row and return
  // zeros; Ceres is told that the evaluation failed instead.
  if (!G.allFinite()) return false;
  Eigen::Matrix<double, kCompressedRows, kCols> M;
  gram_factor(G, &M);
  Eigen::Map<Eigen::Matrix<double, kCompressedRows, 1>> r_out(residuals);
  r_out = M.col(3);
  if (jac[0]) {
    Eigen::Map<Eigen::Matrix<double, kCompressedRows, 4, Eigen::RowMajor>> J_q(jac[0]);
    J_q = M.leftCols<3>() * kt.PJ.transpose();
  }
  for (int b = 1; b < 6; ++b) {
    if (!jac[b]) continue;
    const int n = kBlockSizes[b];
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(jac[b], kCompressedRows, n) =
        M.middleCols(kBlockAt[b], n);
  }
  return true;
}

}  // namespace ironcal::smoother
