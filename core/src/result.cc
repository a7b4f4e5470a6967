// The common end of every whole-log method: metrics, the do-no-harm check,
// the output invariant and the verdict (calibrate.h: new_result,
// finish_result, estimate_problem, mark_not_usable).
#include "ironcal/calibrate.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ironcal/metrics.h"
#include "ironcal/residuals.h"

namespace ironcal {
namespace {

// The final estimate is usable when W is a plausible soft-iron matrix:
// positive definite and not so ill-conditioned that W⁻¹ amplifies noise.
bool plausible_W(const Mat3d& W, std::string* why) {
  if (!W.allFinite()) {
    *why = "W is not finite";
    return false;
  }
  const Vec3d ev = Eigen::SelfAdjointEigenSolver<Mat3d>(W).eigenvalues();
  if (ev.minCoeff() <= 0.0) {
    *why = "W is not positive definite (eigenvalue " + std::to_string(ev.minCoeff()) + ")";
    return false;
  }
  if (ev.maxCoeff() / ev.minCoeff() > 10.0) {
    *why = "W is implausibly anisotropic (condition number " +
           std::to_string(ev.maxCoeff() / ev.minCoeff()) + " > 10)";
    return false;
  }
  return true;
}

}  // namespace

CalibrationResult new_result(const SensorLog& log, Method method,
                             const std::optional<double>& field_strength) {
  const std::size_t n = log.size();
  CalibrationResult r;
  r.method = method;
  r.cal.assign(n, Vec3d::Zero());
  r.has_cal.assign(n, 0);
  r.mag_status.assign(n, UpdateStatus::kAbsent);
  r.imu_status.assign(n, UpdateStatus::kAbsent);
  r.gauge = field_strength ? Gauge::kFieldStrength : Gauge::kUnitDeterminant;
  return r;
}

void finish_result(const SensorLog& log, const CalibrationOptions& options, CalibrationResult* rp) {
  CalibrationResult& r = *rp;
  const std::optional<double> F_given = options.config.ekf.field_strength;
  r.mag_time_offset_given = !options.estimate_time_offset;
  r.mag_time_offset_estimated = r.mag_time_offset_estimated || !r.time_offset_scores.empty();
  // Distinct readings (screened) used for the metrics, with their row.
  // acc, gyr: the latest IMU sample at or before the row.
  // The rows come from the same screen for every method (not from the
  // method's own statuses), so the raw figures are the log's, whatever the
  // method and the estimate.
  std::vector<std::size_t> rows;
  std::vector<Vec3d> Bp, acc, gyr;
  Vec3d last_acc = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN()), last_gyr = last_acc;
  MagScreen screen(options.config.skip_repeated_mag);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) {
      last_acc = log.acc[i];
      last_gyr = log.gyr[i];
    }
    if (log.has_mag[i] && screen.screen(log.t[i], log.mag[i]) == UpdateStatus::kUsed) {
      rows.push_back(i);
      Bp.push_back(log.mag[i]);
      acc.push_back(last_acc);
      gyr.push_back(last_gyr);
    }
  }
  // Raw: against the given field strength, else the mean raw |Bp|, over the whole log.
  {
    double F_raw = F_given ? *F_given : 0.0;
    if (!F_given && !Bp.empty()) {
      for (const auto& b : Bp) F_raw += b.norm();
      F_raw /= static_cast<double>(Bp.size());
    }
    r.rms_before = distance_stats(Bp, F_raw).rms;
  }
  // RMS angle of the world-frame field (reference attitude) of readings
  // v[k] taken at rows[k]; unset without a reference.
  auto world_rms = [&](const std::vector<Vec3d>& v) -> std::optional<double> {
    std::vector<Vec3d> with_ref;
    std::vector<Eigen::Quaterniond> q_ref;
    for (std::size_t k = 0; k < rows.size(); ++k) {
      if (!log.has_ref[rows[k]]) continue;
      with_ref.push_back(v[k]);
      q_ref.push_back(log.ref_q_es[rows[k]]);
    }
    if (q_ref.empty()) return std::nullopt;
    return world_field_stats(with_ref, q_ref).rms_angle;
  };
  r.world_rms_angle_raw = world_rms(Bp);
  // The final calibration is judged on the readings it describes
  // (t_judged_from: online methods, since it first stood on the data after
  // the last re-opening), when there are enough of them.
  {
    std::size_t k = 0;
    while (k < rows.size() && log.t[rows[k]] < r.t_judged_from) ++k;
    if (rows.size() - k >= 100) {
      rows.erase(rows.begin(), rows.begin() + static_cast<long>(k));
      Bp.erase(Bp.begin(), Bp.begin() + static_cast<long>(k));
      acc.erase(acc.begin(), acc.begin() + static_cast<long>(k));
      gyr.erase(gyr.begin(), gyr.begin() + static_cast<long>(k));
    }
  }
  // Field strength of a calibration: given, or the mean |Bc| (det W = 1 gauge).
  auto sphere_rms = [&](const Mat3d& W, const Vec3d& V, double* F_out) {
    const std::vector<Vec3d> Bc = apply_calibration(W, V, Bp);
    double F = F_given ? *F_given : 0.0;
    if (!F_given && !Bc.empty()) {
      for (const auto& b : Bc) F += b.norm();
      F /= static_cast<double>(Bc.size());
    }
    if (F_out) *F_out = F;
    return distance_stats(Bc, F).rms;
  };
  const EkfConfig& e = options.config.ekf;
  // The prior in the result's gauge: det W = 1, or scaled to the given field.
  double F0;
  const Mat3d W0g = e.output_W(e.w0);
  r.rms_prior = sphere_rms(W0g, e.V0, &F0);
  // One output invariant for every method: an estimate that is not finite,
  // not a plausible soft-iron matrix, not an earth field, or whose residual
  // exceeds 10 % of the field is never reported as the calibration. The
  // prior takes its place with the prior's own σ; the estimate is kept
  // under rejected_W / rejected_V.
  std::string why_W;
  const bool finite = plausible_W(r.W, &why_W) && r.V.allFinite();
  r.rms_after = finite ? sphere_rms(r.W, r.V, &r.field_strength) : NAN;
  // Undetermined parameters that nothing holds: V (the EKF's prior holds W
  // near W0), or any parameter of the ellipsoid fit, which has no prior.
  std::string unheld;
  for (const std::string& name : r.undetermined) {
    if (r.method == Method::kEllipsoid || name.rfind("V_", 0) == 0) unheld += (unheld.empty() ? "" : " ") + name;
  }
  const std::string rejected_why = estimate_problem(r.W, r.V, r.field_strength, r.rms_after, unheld, options.config);
  const bool online = r.method != Method::kEllipsoid;
  const bool harm = rejected_why.empty() && online && r.rms_after > 1.1 * r.rms_prior &&
                    r.rms_after > r.rms_prior + 0.1;
  if (!rejected_why.empty() || harm) {
    r.fell_back_to_prior = harm;
    r.rejected_W = r.W;
    r.rejected_V = r.V;
    r.W = W0g;
    r.V = e.V0;
    r.field_strength = F0;
    r.rms_after = r.rms_prior;
    // The prior's own σ (an ellipsoid fit, which has none, reports none).
    if (online) {
      Vec6d sw;
      sw << Vec3d::Constant(e.sigma_w0_diag), Vec3d::Constant(e.sigma_w0_offdiag);
      r.sigma_W = soft_iron_matrix(sw.data());
      r.sigma_V = Vec3d::Constant(e.sigma_V0);
      CovWV cov = CovWV::Zero();
      for (int i = 0; i < 6; ++i) cov(i, i) = sw[i] * sw[i];
      for (int i = 6; i < 9; ++i) cov(i, i) = e.sigma_V0 * e.sigma_V0;
      r.cov_wV = cov;
      r.covariance.reset();
    } else {
      r.sigma_W.reset();
      r.sigma_V.reset();
      r.cov_wV.reset();
      r.covariance.reset();
    }
    r.sigma_mag_time_offset.reset();
    r.undetermined.clear();
    // Methods whose per-row output is the final estimate's: the prior's now.
    if (r.method == Method::kEllipsoid || r.method == Method::kBatch) {
      const InverseModel prior(W0g, e.V0);
      for (std::size_t i = 0; i < log.size(); ++i) {
        if (r.has_cal[i]) r.cal[i] = prior(log.mag[i]);
      }
    }
  }
  const std::vector<Vec3d> Bc = apply_calibration(r.W, r.V, Bp);
  {
    std::vector<double> e(Bc.size());
    for (std::size_t k = 0; k < Bc.size(); ++k) e[k] = Bc[k].norm() - r.field_strength;
    r.residual_variance = long_run_variance_ratio(e);
    const double ratio = r.residual_variance.ratio;
    // The prior's σ, where it replaced the estimate, is not the data's: not scaled.
    r.sigma_inflation = options.inflate_sigma && ratio > 1.0 && !r.rejected_W ? std::sqrt(ratio) : 1.0;
    const double k = r.sigma_inflation, k2 = k * k;
    if (r.sigma_W) *r.sigma_W *= k;
    if (r.sigma_V) *r.sigma_V *= k;
    if (r.covariance) *r.covariance *= k2;
    if (r.cov_wV) *r.cov_wV *= k2;
    if (r.sigma_mag_time_offset) *r.sigma_mag_time_offset *= k;
    if (r.sigma_gyro_bias) *r.sigma_gyro_bias *= k;
    for (CalibrationResult::LogPart& p : r.joint_logs) {
      if (p.sigma_mag_time_offset) *p.sigma_mag_time_offset *= k;
      if (p.sigma_gyro_bias) *p.sigma_gyro_bias *= k;
    }
  }

  r.world_rms_angle_after = world_rms(Bc);

  // A rejected estimate, for whatever reason, is not a usable calibration:
  // the prior that stands in its place is no calibration either.
  r.usable = rejected_why.empty() && !r.fell_back_to_prior;
  if (!rejected_why.empty()) {
    r.message = "the estimate is not usable: " + rejected_why + "; the prior W0, V0 is returned";
  } else if (r.fell_back_to_prior) {
    r.message = "the estimate made |Bc| less constant than the prior (RMS " +
                std::to_string(distance_stats(apply_calibration(*r.rejected_W, *r.rejected_V, Bp),
                                              r.field_strength).rms) +
                " vs " + std::to_string(r.rms_prior) +
                " uT): the data do not support it; the prior W0, V0 is returned";
  } else if (!r.undetermined.empty()) {
    r.message = "the data did not determine:";
    for (const auto& s : r.undetermined) r.message += " " + s;
    r.message += " (their σ stayed above half the prior's; they remain near the prior)";
  }

  // The quality report: the covariance describes the estimate, so it is left
  // out when the prior replaced it.
  r.quality = assess_quality(Bc, acc, gyr, r.field_strength, r.W,
                             r.rejected_W ? std::nullopt : r.cov_wV);
  auto& reasons = r.quality.reasons;
  if (r.usable && !r.message.empty() && !r.undetermined.empty()) {
    reasons.insert(reasons.begin(), r.message);
  }
  if (!r.usable) {
    r.quality.verdict = "not usable";
    reasons.insert(reasons.begin(), r.message);
  } else {
    r.quality.verdict = reasons.empty() ? "good" : "limited";
  }
}

std::string estimate_problem(const Mat3d& W, const Vec3d& V, double field_strength, double rms_residual,
                             const std::string& unheld, const CalibratorConfig& config) {
  std::string why;
  if (!plausible_W(W, &why)) return why;
  if (!V.allFinite() || V.cwiseAbs().maxCoeff() > kMaxRawField) return "V is not finite or beyond 0.1 T";
  if (!unheld.empty()) return "the data did not determine " + unheld + " (too little rotation)";
  if (!(field_strength >= config.field_min && field_strength <= config.field_max)) {
    return "the field strength " + std::to_string(field_strength) + " uT is no earth field (outside " +
           std::to_string(config.field_min) + "-" + std::to_string(config.field_max) + " uT)";
  }
  if (!(rms_residual <= 0.1 * field_strength)) {
    return "the RMS residual " + std::to_string(rms_residual) + " uT is beyond 10 % of the field (" +
           std::to_string(field_strength) + " uT)";
  }
  return "";
}

void mark_not_usable(CalibrationResult* r, const std::string& why) {
  r->usable = false;
  r->message = why;
  r->quality.verdict = "not usable";
  r->quality.reasons = {why};
}

void report_prior(const SensorLog& log, const CalibrationOptions& options, const std::string& why,
                  CalibrationResult* r) {
  const EkfConfig& e = options.config.ekf;
  r->W = e.output_W(e.w0);
  r->V = e.V0;
  finish_result(log, options, r);
  mark_not_usable(r, why);
}

}  // namespace ironcal
