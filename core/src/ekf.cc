#include "ironcal/ekf.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ironcal/residuals.h"
#include "ironcal/rotation.h"
#include "ekf_internal.h"
#include "require.h"

namespace ironcal {
namespace {

using detail::det_w;
using detail::symmetrize;

void require(bool ok, const char* field, double value, const char* rule) {
  detail::require(ok, "EkfConfig", field, value, rule);
}

bool positive_finite(double v) { return std::isfinite(v) && v > 0.0; }
bool nonneg_finite(double v) { return std::isfinite(v) && v >= 0.0; }

// Cholesky factor L of S + r·I (S symmetric 3×3, lower triangle read),
// spelt out, with the inverse pivots; ok iff S + r·I is positive definite.
struct Chol3 {
  double l10, l20, l21, i00, i11, i22;
  bool ok;
  Chol3(const Mat3d& S, double r) {
    const double d0 = S(0, 0) + r;
    const double l00 = d0 > 0.0 ? std::sqrt(d0) : NAN;
    l10 = S(1, 0) / l00;
    l20 = S(2, 0) / l00;
    const double d1 = S(1, 1) + r - l10 * l10;
    const double l11 = d1 > 0.0 ? std::sqrt(d1) : NAN;
    l21 = (S(2, 1) - l20 * l10) / l11;
    const double d2 = S(2, 2) + r - l20 * l20 - l21 * l21;
    const double l22 = d2 > 0.0 ? std::sqrt(d2) : NAN;
    ok = std::isfinite(l00 + l11 + l22);
    i00 = 1.0 / l00;
    i11 = 1.0 / l11;
    i22 = 1.0 / l22;
  }
  Vec3d solve(const Vec3d& y) const {  // L⁻¹·y
    Vec3d z;
    z.x() = y.x() * i00;
    z.y() = (y.y() - l10 * z.x()) * i11;
    z.z() = (y.z() - l20 * z.x() - l21 * z.y()) * i22;
    return z;
  }
};

// The innovation of a reading Bp at (x, P): y = Bp − (W·Bc + V), P·Hᵀ and
// H·P·Hᵀ, with H = [W, J_Bp_w, I] taken apart: J_Bp_w has 9 non-zeros
// (mag_jacobians), so the dense products with H would cost several times
// as much. ekf_test pins the update built on it to the dense one.
struct Innovation {
  Vec3d y;
  Eigen::Matrix<double, kStateDim, 3> PHt;
  Mat3d S;  // H·P·Hᵀ, without the measurement noise
  Innovation(const StateVec& x, const StateCov& P, const Vec3d& Bp) {
    const Vec3d Bc = x.segment<3>(kIdxBc);
    const Vec6d w = x.segment<6>(kIdxW);
    const Mat3d W = soft_iron_matrix(w.data());
    y = Bp - predict_raw(w.data(), x.data() + kIdxV, Bc);
    // Column r of P·Hᵀ is Σ P_:,c·H(r, c) over the 7 non-zeros of H's row r,
    // one vectorised pass each. P's columns: Bc 0–2, W11 W22 W33 W12 W13 W23
    // 3–8, V 9–11.
    const auto c = [&P](int k) { return P.col(k); };
    PHt.col(0) = c(0) * W(0, 0) + c(1) * W(0, 1) + c(2) * W(0, 2) + c(3) * Bc.x() + c(6) * Bc.y() +
                 c(7) * Bc.z() + c(9);
    PHt.col(1) = c(0) * W(1, 0) + c(1) * W(1, 1) + c(2) * W(1, 2) + c(4) * Bc.y() + c(6) * Bc.x() +
                 c(8) * Bc.z() + c(10);
    PHt.col(2) = c(0) * W(2, 0) + c(1) * W(2, 1) + c(2) * W(2, 2) + c(5) * Bc.z() + c(7) * Bc.x() +
                 c(8) * Bc.y() + c(11);
    const auto Qw = PHt.middleRows<6>(kIdxW);
    S = W.lazyProduct(PHt.middleRows<3>(kIdxBc));
    S += PHt.middleRows<3>(kIdxV);
    S.row(0) += Qw.row(0) * Bc.x() + Qw.row(3) * Bc.y() + Qw.row(4) * Bc.z();
    S.row(1) += Qw.row(1) * Bc.y() + Qw.row(3) * Bc.x() + Qw.row(5) * Bc.z();
    S.row(2) += Qw.row(2) * Bc.z() + Qw.row(4) * Bc.x() + Qw.row(5) * Bc.y();
  }
};

// P ← P − M·Mᵀ in 2-column panels of the lower triangle, each from its
// diagonal down, mirrored to the upper triangle: 42 packets of two rows
// instead of the full product's 72. The mirror keeps P exactly symmetric
// (in a panel's 2×2 diagonal block both entries are the same products
// summed in the same order).
template <int J>
void downdate_lower(StateCov& P, const Eigen::Matrix<double, kStateDim, 3>& M) {
  constexpr int n = kStateDim - J;
  P.block<n, 2>(J, J).noalias() -= M.middleRows<n>(J).lazyProduct(M.middleRows<2>(J).transpose());
  if constexpr (n > 2) {
    P.block<2, n - 2>(J, J + 2) = P.block<n - 2, 2>(J + 2, J).transpose();
    downdate_lower<J + 2>(P, M);
  }
}

}  // namespace

const char* gauge_name(Gauge g) {
  return g == Gauge::kFieldStrength ? "field_strength" : "unit_determinant";
}

void EkfConfig::validate() const {
  require(positive_finite(sigma_m), "sigma_m", sigma_m, "> 0");
  require(nonneg_finite(gyro_noise), "gyro_noise", gyro_noise, ">= 0");
  require(nonneg_finite(attitude_noise), "attitude_noise", attitude_noise, ">= 0");
  require(nonneg_finite(rotation_scale_noise), "rotation_scale_noise", rotation_scale_noise,
          ">= 0");
  if (field_strength) {
    require(positive_finite(*field_strength), "field_strength", *field_strength, "> 0");
  }
  for (int i = 0; i < 6; ++i) require(std::isfinite(w0[i]), "w0", w0[i], "finite");
  require(std::abs(det_w(w0)) > 1e-6, "w0 (det W)", det_w(w0), "non-singular");
  for (int i = 0; i < 3; ++i) require(std::isfinite(V0[i]), "V0", V0[i], "finite");
  require(positive_finite(sigma_w0_diag), "sigma_w0_diag", sigma_w0_diag, "> 0");
  require(positive_finite(sigma_w0_offdiag), "sigma_w0_offdiag", sigma_w0_offdiag, "> 0");
  require(positive_finite(sigma_V0), "sigma_V0", sigma_V0, "> 0");
  if (w_random_walk) require(positive_finite(*w_random_walk), "w_random_walk", *w_random_walk, "> 0");
  if (V_random_walk) require(positive_finite(*V_random_walk), "V_random_walk", *V_random_walk, "> 0");
  if (chi2_gate) require(positive_finite(*chi2_gate), "chi2_gate", *chi2_gate, "> 0");
  require(nonneg_finite(full_weight_rate), "full_weight_rate", full_weight_rate, ">= 0 rad/s");
  if (init_window) require(positive_finite(*init_window), "init_window", *init_window, "> 0 s");
  require(init_solve_every >= 1, "init_solve_every", init_solve_every, ">= 1");
  require(positive_finite(init_sigma_V), "init_sigma_V", init_sigma_V, "> 0");
}

Mat3d EkfConfig::output_W(const Vec6d& w) const {
  const Mat3d W = soft_iron_matrix(w.data());
  return field_strength ? W : Mat3d(W / std::cbrt(W.determinant()));
}

MagEkf::MagEkf(const EkfConfig& config) : config_(config) {
  config_.validate();
  set_prior(config_.w0, config_.V0);
  config_prior_ = prior_;
}

void MagEkf::set_prior(const Vec6d& w0, const Vec3d& V0) {
  state_.w0 = w0;
  state_.V0 = V0;
  W0_ = config_.output_W(w0);
  prior_ = InverseModel(W0_, V0);
}

void MagEkf::set_state(const EkfState& s) {
  state_ = s;
  set_prior(s.w0, s.V0);
}

void MagEkf::reopen(const Vec6d& w0, const Vec3d& V0) {
  const StatusCounts counts = state_.stats;
  state_ = EkfState();
  state_.stats = counts;
  set_prior(w0, V0);
}

bool MagEkf::move_prior_V(const Vec3d& V0) {
  if (!V0.allFinite() || (state_.initialized && !(state_.in_init_window && !determined()))) return false;
  set_prior(state_.w0, V0);
  return true;
}

void MagEkf::initialize_from(const Vec3d& Bp, bool keep_wV) {
  StateVec& x = state_.x;
  StateCov& P = state_.P;
  if (!keep_wV) {
    x.setZero();
    P.setZero();
    x.segment<6>(kIdxW) = state_.w0;
    x.segment<3>(kIdxV) = state_.V0;
    for (int i = 0; i < 3; ++i) {
      P(kIdxW + i, kIdxW + i) = config_.sigma_w0_diag * config_.sigma_w0_diag;
      P(kIdxW + 3 + i, kIdxW + 3 + i) = config_.sigma_w0_offdiag * config_.sigma_w0_offdiag;
      P(kIdxV + i, kIdxV + i) = config_.sigma_V0 * config_.sigma_V0;
    }
  }
  // Bc = W⁻¹(Bp − V): first-order propagation of the (w, V) prior and the
  // reading's noise, which keeps Bc correlated with W and V. Without the
  // correlation the first updates would pull V and Bc apart.
  const InverseModel model(soft_iron_matrix(x.data() + kIdxW), x.segment<3>(kIdxV));
  const Vec3d Bc = model(Bp);
  const Eigen::Matrix<double, 3, 9> J_Bc_wV = model.jacobian_wV(Bc);
  const Mat3d& Winv = model.W_inv();
  const Eigen::Matrix<double, 9, 9> P_wV = P.bottomRightCorner<9, 9>();
  x.segment<3>(kIdxBc) = Bc;
  P.block<3, 9>(kIdxBc, kIdxW) = J_Bc_wV * P_wV;
  P.block<9, 3>(kIdxW, kIdxBc) = P.block<3, 9>(kIdxBc, kIdxW).transpose();
  P.block<3, 3>(kIdxBc, kIdxBc) = J_Bc_wV * P_wV * J_Bc_wV.transpose() +
                                  config_.sigma_m * config_.sigma_m * Winv * Winv.transpose();
  symmetrize(P);
  state_.initialized = true;
  state_.reopen_Bc = false;
  state_.out_model = SoftIronModel::kFull;
  state_.out_age = 0;
}

double MagEkf::rotation_variance(double angle2, double dt) const {
  const double an2 =
      config_.gyro_noise * config_.gyro_noise + config_.attitude_noise * config_.attitude_noise;
  return an2 * dt + config_.rotation_scale_noise * config_.rotation_scale_noise * angle2;
}

bool MagEkf::predict(const Mat3d& dR, double dt, double extra_var_theta) {
  if (!state_.initialized || state_.reopen_Bc) return true;
  if (!dR.allFinite() || !std::isfinite(dt) || dt < 0.0 || !std::isfinite(extra_var_theta) ||
      extra_var_theta < 0.0) {
    return false;
  }
  // The rotation vector of dR from its skew part, v = sin θ·axis, and θ/sin θ:
  // below 0.1 rad by the series of asin(s)/s (relative error < 1e-9, without
  // sqrt or atan2), beyond it by atan2, exact at every angle. θ² sets the
  // rotation noise; (θ/sin θ)·v/dt, averaged over kRateTimeConstant, is the
  // rate that weighs the next reading.
  const Vec3d v = 0.5 * Vec3d(dR(2, 1) - dR(1, 2), dR(0, 2) - dR(2, 0), dR(1, 0) - dR(0, 1));
  const double s2 = v.squaredNorm();
  double angle_over_s;
  if (s2 < 1e-2 && dR.trace() > 1.0) {
    angle_over_s = 1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * 5.0 / 112.0));
  } else {
    const double s = std::sqrt(s2);
    angle_over_s = s > 0.0 ? std::atan2(s, 0.5 * (dR.trace() - 1.0)) / s : 1.0;
  }
  const double var_theta = rotation_variance(angle_over_s * angle_over_s * s2, dt) + extra_var_theta;
  if (config_.full_weight_rate > 0.0 && dt > 0.0) {
    const double a = dt >= kRateTimeConstant ? 1.0 : dt / kRateTimeConstant;
    state_.rate += a * ((angle_over_s / dt) * v - state_.rate);
  }
  if (state_.in_init_window) {
    state_.window.C_now = dR * state_.window.C_now;
    state_.window.var_pending += var_theta;
    state_.window.duration += dt;
    // The state (the latest solve) is propagated like the recursion's: the
    // next reading's NIS is measured against it.
  }
  StateVec& x = state_.x;
  StateCov& P = state_.P;
  const Vec3d Bc = dR * x.segment<3>(kIdxBc);
  x.segment<3>(kIdxBc) = Bc;
  // P ← F·P·Fᵀ with F = blkdiag(dR, I9): the Bc columns become P_:,Bc·dRᵀ
  // (12-long columns: vectorised) and the Bc block dR·P_BcBc·dRᵀ; the Bc
  // rows mirror the columns, so P stays exactly symmetric.
  Eigen::Matrix<double, kStateDim, 3> cols;
  for (int r = 0; r < 3; ++r) cols.col(r) = P.col(0) * dR(r, 0) + P.col(1) * dR(r, 1) + P.col(2) * dR(r, 2);
  Mat3d P_bb = dR.lazyProduct(cols.topRows<3>());
  P_bb += var_theta * (Bc.squaredNorm() * Mat3d::Identity() - Bc * Bc.transpose());
  P.bottomLeftCorner<kStateDim - 3, 3>() = cols.bottomRows<kStateDim - 3>();
  P.topRightCorner<3, kStateDim - 3>() = cols.bottomRows<kStateDim - 3>().transpose();
  P.topLeftCorner<3, 3>() = 0.5 * (P_bb + P_bb.transpose());
  if (config_.w_random_walk) {
    const double q = *config_.w_random_walk * *config_.w_random_walk * dt;
    for (int i = 0; i < 6; ++i) P(kIdxW + i, kIdxW + i) += q;
  }
  if (config_.V_random_walk) {
    const double q = *config_.V_random_walk * *config_.V_random_walk * dt;
    for (int i = 0; i < 3; ++i) P(kIdxV + i, kIdxV + i) += q;
  }
  return true;
}

UpdateStatus MagEkf::update(const Vec3d& Bp) {
  UpdateStatus status = UpdateStatus::kUsed;
  if (!Bp.allFinite()) {
    status = UpdateStatus::kSkippedNonFinite;
  } else if (Bp.cwiseAbs().maxCoeff() > kMaxRawField) {
    status = UpdateStatus::kSkippedImplausible;  // found by fuzzing: 1e201 µT made P infinite
  } else if (!state_.initialized || state_.reopen_Bc) {
    const bool first = !state_.initialized;
    initialize_from(Bp, state_.initialized);
    status = UpdateStatus::kInitialized;
    if (first && config_.init_window) {
      state_.in_init_window = true;
      state_.window = EkfInitWindow();
      state_.window.theta = state_.x;
      state_.window.add(Bp, window_var_ref(), reading_weight());
    }
  } else if (state_.in_init_window) {
    // The window's readings are solved jointly, not gated; their NIS against
    // the latest solve tells the change detector of a change in the window
    // (a magnet attached at rest, before V is determined).
    const Innovation in(state_.x, state_.P, Bp);
    const Chol3 L(in.S, config_.sigma_m * config_.sigma_m);
    state_.last_nis = L.ok ? L.solve(in.y).squaredNorm() : std::numeric_limits<double>::quiet_NaN();
    state_.window.add(Bp, window_var_ref(), reading_weight());
    const bool last = state_.window.duration >= *config_.init_window;
    if ((state_.window.n % config_.init_solve_every == 0 || last) && !solve_init_window()) {
      status = UpdateStatus::kNumericalFailure;
    }
    if (last) {
      state_.in_init_window = false;  // the recursion takes over from here
      choose_output_model();
    }
  } else {
    StateVec& x = state_.x;
    StateCov& P = state_.P;
    const Innovation in(x, P, Bp);
    const Vec3d& y = in.y;
    const auto& PHt = in.PHt;
    const Mat3d& S = in.S;
    const double r = config_.sigma_m * config_.sigma_m;
    const double r_used = r / reading_weight();
    // S = L·Lᵀ (Cholesky, spelt out at 3×3), M = P·Hᵀ·L⁻ᵀ and z = L⁻¹·y give
    // the whole update: K·y = M·z, K·S·Kᵀ = M·Mᵀ, NIS = |z|², and no inverse
    // of S is formed. S is positive definite iff each pivot is.
    const Chol3 L(S, r_used);
    if (!L.ok) {
      status = UpdateStatus::kNumericalFailure;
    } else {
      const Vec3d z = L.solve(y);
      // The NIS, a disturbance test (gate, change detector), measures the
      // innovation against the reading's own noise σm², not the weighted
      // variance: a magnet attached at rest is as surprising as in motion.
      state_.last_nis = r_used == r ? z.squaredNorm() : Chol3(S, r).solve(y).squaredNorm();
      if (config_.chi2_gate && state_.last_nis > *config_.chi2_gate) {
        status = UpdateStatus::kGatedDisturbance;
      } else {
        Eigen::Matrix<double, kStateDim, 3> M;
        M.col(0) = PHt.col(0) * L.i00;
        M.col(1) = (PHt.col(1) - L.l10 * M.col(0)) * L.i11;
        M.col(2) = (PHt.col(2) - L.l20 * M.col(0) - L.l21 * M.col(1)) * L.i22;
        const StateVec x_new = x + M * z;
        // P − M·Mᵀ is the Joseph form's value for the optimal gain
        // ((I − KH)P(I − KH)ᵀ + K·R·Kᵀ = P − K·S·Kᵀ), at 12·12·3 products
        // instead of two 12³ ones.
        // M and x finite ⇒ the product is (P is finite already). A sum is
        // finite iff every term is (or it overflows: 1e308, a failure too).
        if (std::isfinite(M.sum() + x_new.sum())) {
          if (config_.field_strength) {  // only that gauge needs it
            // As a ratio to |Bc|: the internal scale drifts (held by the prior
            // alone), the ratio does not.
            const double m = InverseModel(soft_iron_matrix(x.data() + kIdxW), x.segment<3>(kIdxV))(Bp).norm() /
                             std::max(x.segment<3>(kIdxBc).norm(), 1e-12);
            state_.field_n = std::min<long>(state_.field_n + 1, 3000);
            state_.field_mean += (m - state_.field_mean) / static_cast<double>(state_.field_n);
          }
          x = x_new;
          downdate_lower<0>(P, M);
          if (++state_.out_age >= kOutputModelEvery) choose_output_model();
        } else {
          status = UpdateStatus::kNumericalFailure;  // state kept as predicted
        }
      }
    }
  }
  state_.stats.add(status);
  return status;
}

namespace {

// The output's soft-iron model (EkfConfig::soft_iron_model) on the estimate
// w, V with covariance rows Pw (w, V) and columns w, written to *m, *out_w,
// *out_V (those two only for a reduced model). The constraint a = A·w of
// soft_iron_model.h, its covariance S = A·P_ww·Aᵀ and P·Aᵀ, for the w and V
// rows only (the output needs no more), spelt out: this runs every
// kOutputModelEvery updates. An auto choice is of at least `least`'s
// parameters. Returns the model chosen: *m unless its constraint's
// covariance is singular (then *m is the full model).
SoftIronModel output_model(SoftIronModel config_model, SoftIronModel least, const Vec6d& w, const Vec3d& V,
                           const Eigen::Matrix<double, 9, 6>& Pw, SoftIronModel* model, Vec6d* out_w, Vec3d* out_V) {
  *model = SoftIronModel::kFull;
  if (config_model == SoftIronModel::kFull) return SoftIronModel::kFull;
  Eigen::Matrix<double, 9, 5> PAt;
  PAt.col(0) = Pw.col(0) - Pw.col(1);
  PAt.col(1) = Pw.col(1) - Pw.col(2);
  PAt.rightCols<3>() = Pw.rightCols<3>();
  Mat5d S;
  S.row(0) = PAt.row(0) - PAt.row(1);
  S.row(1) = PAt.row(1) - PAt.row(2);
  S.bottomRows<3>() = PAt.middleRows<3>(3);
  Vec5d a;
  a << w[0] - w[1], w[1] - w[2], w[3], w[4], w[5];
  SoftIronModel m = config_model;
  if (m == SoftIronModel::kAuto) {
    m = choose_soft_iron_model(a, S).model;
    if (soft_iron_parameters(m) < soft_iron_parameters(least)) m = least;
  }
  Eigen::Matrix<double, 9, 1> d;
  if (m == SoftIronModel::kScale) {
    const Eigen::LDLT<Mat5d> l(S);
    if (l.info() != Eigen::Success || !l.isPositive()) return m;
    d = PAt * l.solve(a);
  } else if (m == SoftIronModel::kDiagonal) {
    const Eigen::LDLT<Mat3d> l(S.bottomRightCorner<3, 3>());
    if (l.info() != Eigen::Success || !l.isPositive()) return m;
    d = PAt.rightCols<3>() * l.solve(a.tail<3>());
  } else {
    return m;
  }
  if (!d.allFinite()) return m;
  *model = m;
  *out_w = w - d.head<6>();
  *out_V = V - d.tail<3>();
  return m;
}

// A chosen model is the floor of the next choices (EkfState::out_least).
void keep_output_model(EkfState* s, SoftIronModel chosen) {
  if (soft_iron_parameters(chosen) > soft_iron_parameters(s->out_least)) s->out_least = chosen;
}

}  // namespace

PreparedCalibration MagEkf::prepare_calibration(const EkfConfig& config, const Mat3d& W, const Vec3d& V,
                                                const Eigen::Matrix<double, 9, 9>& cov_wV) {
  PreparedCalibration c;
  if (!W.allFinite() || !V.allFinite() || !cov_wV.allFinite()) return c;
  if (Eigen::LLT<Eigen::Matrix<double, 9, 9>>(cov_wV).info() != Eigen::Success) return c;
  c.lu.compute(W);
  if (!c.lu.isInvertible()) return c;
  c.w = soft_iron_params(W);
  c.V = V;
  c.cov = 0.5 * (cov_wV + cov_wV.transpose());
  c.chosen = output_model(config.soft_iron_model, SoftIronModel::kScale, c.w, c.V, c.cov.leftCols<6>(), &c.out_model,
                          &c.out_w, &c.out_V);
  if (c.chosen == SoftIronModel::kScale) {
    output_model(config.soft_iron_model, SoftIronModel::kDiagonal, c.w, c.V, c.cov.leftCols<6>(), &c.diag_model,
                 &c.diag_w, &c.diag_V);
  }
  c.ok = true;
  return c;
}

bool MagEkf::set_calibration(const Mat3d& W, const Vec3d& V, const Eigen::Matrix<double, 9, 9>& cov_wV) {
  return state_.initialized && set_calibration(prepare_calibration(config_, W, V, cov_wV));
}

bool MagEkf::set_calibration(const PreparedCalibration& c) {
  if (!state_.initialized || !c.ok) return false;
  StateVec& x = state_.x;
  const Vec3d Bp_pred =
      predict_raw(x.data() + kIdxW, x.data() + kIdxV, Vec3d(x.segment<3>(kIdxBc)));
  x.segment<6>(kIdxW) = c.w;
  x.segment<3>(kIdxV) = c.V;
  x.segment<3>(kIdxBc) = c.lu.solve(Bp_pred - c.V);
  state_.P.block<3, 9>(kIdxBc, kIdxW).setZero();
  state_.P.block<9, 3>(kIdxW, kIdxBc).setZero();
  state_.P.bottomRightCorner<9, 9>() = c.cov;
  state_.in_init_window = false;
  state_.reopen_Bc = false;
  state_.field_n = 0;  // another W, V: the mean of the readings' field starts again
  state_.out_age = 0;
  const bool fewer = soft_iron_parameters(c.chosen) < soft_iron_parameters(state_.out_least);
  const bool diag = fewer && state_.out_least == SoftIronModel::kDiagonal;
  state_.out_model = !fewer ? c.out_model : diag ? c.diag_model : SoftIronModel::kFull;
  if (state_.out_model != SoftIronModel::kFull) {
    state_.out_w = diag ? c.diag_w : c.out_w;
    state_.out_V = diag ? c.diag_V : c.out_V;
  }
  if (!fewer) keep_output_model(&state_, c.chosen);
  return true;
}

bool MagEkf::converged() const {
  return state_.initialized &&
         state_.P.diagonal().segment<3>(kIdxV).maxCoeff() < config_.init_sigma_V * config_.init_sigma_V;
}

bool MagEkf::determined() const {
  if (converged()) return true;
  if (!state_.initialized) return false;
  if (state_.in_init_window && state_.window.rotation_spread() < 10.0 * config_.sigma_m / 50.0) return false;
  const double var_V = state_.P.diagonal().segment<3>(kIdxV).maxCoeff();
  return var_V < (V() - state_.V0).squaredNorm() / 9.0;
}

void MagEkf::choose_output_model() {
  state_.out_age = 0;
  keep_output_model(&state_, output_model(config_.soft_iron_model, state_.out_least, state_.x.segment<6>(kIdxW),
                                          state_.x.segment<3>(kIdxV), state_.P.block<9, 6>(kIdxW, kIdxW),
                                          &state_.out_model, &state_.out_w, &state_.out_V));
}

GaugedEstimate MagEkf::model_estimate(SoftIronModelChoice* choice, double covariance_scale) const {
  GaugedEstimate e = estimate();
  SoftIronModelChoice c;
  c.model = config_.soft_iron_model;
  if (c.model == SoftIronModel::kAuto) {
    c = choose_soft_iron_model(Vec6d(e.x.segment<6>(kIdxW)),
                               Eigen::Matrix<double, 6, 6>(covariance_scale * e.P.block<6, 6>(kIdxW, kIdxW)));
  }
  if (c.model != SoftIronModel::kFull && !condition_on_soft_iron_model<kStateDim>(c.model, kIdxW, &e.x, &e.P)) {
    c.model = SoftIronModel::kFull;
    e = estimate();
  }
  if (c.model != SoftIronModel::kFull && !config_.field_strength) {
    // The det gauge held to first order by the conditioning: exactly again.
    const double k = std::cbrt(det_w(e.x.segment<6>(kIdxW)));
    if (k > 0.0) {
      e.x.segment<6>(kIdxW) /= k;
      e.x.segment<3>(kIdxBc) *= k;
    }
  }
  if (choice) *choice = c;
  return e;
}

Vec3d MagEkf::calibrate(const Vec3d& Bp) const {
  if (!determined()) return prior_(Bp);
  // W⁻¹(Bp − V) with the output W = W_int/s: s·adj(W_int)(Bp − V)/det W_int,
  // one determinant for both the inverse and the det gauge's s (this runs
  // for every reading: the field-range check).
  const bool reduced = state_.out_model != SoftIronModel::kFull;
  const Vec6d w = reduced ? state_.out_w : Vec6d(state_.x.segment<6>(kIdxW));
  const Vec6d g = detail::det_w_gradient(w);  // cofactors, off-diagonals doubled
  const double det = w[0] * g[0] + 0.5 * (w[3] * g[3] + w[4] * g[4]);
  if (!(det > 1e-300)) return InverseModel(W(), V())(Bp);
  const double s = config_.field_strength ? scale() : std::cbrt(det);
  const Vec3d u = Bp - (reduced ? state_.out_V : Vec3d(state_.x.segment<3>(kIdxV)));
  const Vec3d a(g[0] * u.x() + 0.5 * (g[3] * u.y() + g[4] * u.z()),
                g[1] * u.y() + 0.5 * (g[3] * u.x() + g[5] * u.z()),
                g[2] * u.z() + 0.5 * (g[4] * u.x() + g[5] * u.y()));
  return (s / det) * a;
}

Mat3d MagEkf::sigma_W() const {
  const Vec6d s = estimate().P.diagonal().segment<6>(kIdxW).cwiseMax(0.0).cwiseSqrt();
  return soft_iron_matrix(s.data());
}

Vec3d MagEkf::sigma_V() const {
  return state_.P.diagonal().segment<3>(kIdxV).cwiseMax(0.0).cwiseSqrt();
}

}  // namespace ironcal
