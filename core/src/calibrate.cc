#include "ironcal/calibrate.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ironcal/ellipsoid_fit.h"
#include "ironcal/metrics.h"
#include "ironcal/online_run.h"
#include "ironcal/residuals.h"

namespace ironcal {
namespace {

const char* const kStateNames[kStateDim] = {"Bc_x", "Bc_y", "Bc_z", "W11", "W22", "W33",
                                            "W12",  "W13",  "W23",  "V_x", "V_y", "V_z"};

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

// One pass of the online pipeline over the log: per-row outputs and counts
// into r, the final EKF (nullopt if no reading entered it) and the score
// for the time-offset search: mean NIS of the recursive updates, each
// capped at 25.
// progress(fraction of this pass) is called every 1 % of the rows.
std::optional<MagEkf> online_pass(const SensorLog& log, const CalibrationOptions& options, bool record,
                                  CalibrationResult* r, double* score,
                                  const std::function<void(double)>& progress) {
  OnlineRun run(options);
  if (record) {
    CalibrationResult::History h;
    const Vec6d nan6 = Vec6d::Constant(std::numeric_limits<double>::quiet_NaN());
    const Vec3d nan3 = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());
    h.w.assign(log.size(), nan6);
    h.sigma_w.assign(log.size(), nan6);
    h.V.assign(log.size(), nan3);
    h.sigma_V.assign(log.size(), nan3);
    r->history = std::move(h);
  }
  const std::size_t step = std::max<std::size_t>(1, log.size() / 100);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (progress && i % step == 0) progress(static_cast<double>(i) / static_cast<double>(log.size()));
    const bool imu = log.has_imu[i] != 0;
    const OnlineRun::Row row = run.add(log.t[i], imu ? &log.gyr[i] : nullptr, imu ? &log.acc[i] : nullptr,
                                       log.has_mag[i] ? &log.mag[i] : nullptr);
    r->imu_status[i] = row.imu;
    r->mag_status[i] = row.mag;
    if (!row.has_cal) continue;
    r->cal[i] = row.cal;
    r->has_cal[i] = 1;
    if (record) {
      const GaugedEstimate g = run.calibrator().ekf().estimate();
      r->history->w[i] = g.x.segment<6>(kIdxW);
      r->history->V[i] = g.x.segment<3>(kIdxV);
      r->history->sigma_w[i] = g.P.diagonal().segment<6>(kIdxW).cwiseMax(0.0).cwiseSqrt();
      r->history->sigma_V[i] = g.P.diagonal().segment<3>(kIdxV).cwiseMax(0.0).cwiseSqrt();
    }
  }
  r->change_events = run.change_events();
  r->t_judged_from = run.t_judged_from();
  r->mag_counts = run.calibrator().mag_stats();
  r->imu_counts = run.calibrator().filter().stats();
  *score = run.score();
  if (!run.calibrator().ekf().initialized()) return std::nullopt;
  return run.calibrator().ekf();
}

// The |Bc| = F gauge of a whole-log EKF result, held over the readings the
// EKF used (from t_judged_from) rather than at the last epoch: the
// EKF's additive updates lengthen Bc a little with every tangential
// correction, so |Bc| at the end runs 0.3 % long (10 simulated minutes),
// and W, scaled by it, as much. W ← c·W with c = mean |W⁻¹(Bp − V)| / F,
// σ and covariance mapped alike (Bc by 1/c). V is unchanged.
void apply_field_strength_over_readings(const SensorLog& log, double F, CalibrationResult* r) {
  const double t_from = r->t_judged_from;
  const InverseModel model(r->W, r->V);
  double sum = 0.0;
  std::size_t n = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (r->mag_status[i] != UpdateStatus::kUsed || log.t[i] < t_from) continue;
    sum += model(log.mag[i]).norm();
    ++n;
  }
  if (n < 100 || !std::isfinite(sum)) return;
  const double c = sum / static_cast<double>(n) / F;
  if (!(c > 0.5 && c < 2.0)) return;  // implausible: the invariant will judge the estimate as it is
  r->W *= c;
  if (r->sigma_W) *r->sigma_W *= c;
  if (r->covariance) {
    StateVec d = StateVec::Ones();
    d.segment<3>(kIdxBc).setConstant(1.0 / c);
    d.segment<6>(kIdxW).setConstant(c);
    *r->covariance = d.asDiagonal() * *r->covariance * d.asDiagonal();
  }
}

}  // namespace

const char* method_name(Method m) {
  switch (m) {
    case Method::kEkf: return "ekf";
    case Method::kGyroEkf: return "gyro-ekf";
    case Method::kEllipsoid: return "ellipsoid";
    case Method::kSmoother: return "smoother";
    case Method::kBatch: return "batch";
  }
  return "unknown";
}

Method method_from_name(const std::string& name) {
  for (Method m : {Method::kEkf, Method::kGyroEkf, Method::kEllipsoid, Method::kSmoother, Method::kBatch}) {
    if (name == method_name(m)) return m;
  }
  throw std::invalid_argument("unknown method '" + name +
                              "' (expected ekf, gyro-ekf, ellipsoid, smoother or batch)");
}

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
  const Mat3d W0 = soft_iron_matrix(e.w0.data());
  // The prior in the result's gauge: det W = 1, or scaled to the given field.
  double F0;
  const Mat3d W0g = F_given ? W0 : Mat3d(W0 / std::cbrt(W0.determinant()));
  r.rms_prior = sphere_rms(W0g, e.V0, &F0);
  // One output invariant for every method: an estimate that is not finite,
  // not a plausible soft-iron matrix, not an earth field, or whose residual
  // exceeds 10 % of the field is never reported as the calibration. The
  // prior takes its place with the prior's own σ; the estimate is kept
  // under rejected_W / rejected_V.
  std::string why_W;
  const bool finite = plausible_W(r.W, &why_W) && r.V.allFinite();
  r.rms_after = finite ? sphere_rms(r.W, r.V, &r.field_strength) : NAN;
  const bool V_undetermined = std::any_of(r.undetermined.begin(), r.undetermined.end(),
                                          [](const std::string& n) { return n.rfind("V_", 0) == 0; });
  const std::string rejected_why =
      estimate_problem(r.W, r.V, r.field_strength, r.rms_after, !V_undetermined, options.config);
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
                             bool V_determined, const CalibratorConfig& config) {
  std::string why;
  if (!plausible_W(W, &why)) return why;
  if (!V.allFinite() || V.cwiseAbs().maxCoeff() > kMaxRawField) return "V is not finite or beyond 0.1 T";
  if (!V_determined) return "the data did not determine V (too little rotation for it)";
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

std::vector<std::string> unit_problems(const SensorLog& log) {
  std::vector<double> a, m, g;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i] && log.acc[i].allFinite()) a.push_back(log.acc[i].norm());
    if (log.has_imu[i] && log.gyr[i].allFinite()) g.push_back(log.gyr[i].norm());
    if (log.has_mag[i] && log.mag[i].allFinite()) m.push_back(log.mag[i].norm());
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  std::vector<std::string> out;
  char buf[256];
  // Time: the median interval between IMU rows (any IMU runs at 1 Hz-10 kHz).
  std::vector<double> dt;
  double t_prev = NAN;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (!log.has_imu[i] || !std::isfinite(log.t[i])) continue;
    if (std::isfinite(t_prev) && log.t[i] > t_prev) dt.push_back(log.t[i] - t_prev);
    t_prev = log.t[i];
  }
  if (!dt.empty()) {
    const double md = median(dt);
    if (md < 1e-4 || md > 1.0) {
      std::snprintf(buf, sizeof buf, "median IMU interval %.3g s: outside 0.1 ms-1 s; %s", md,
                    md > 1.0 ? (md > 100.0 ? "time given in us or ns?" : "time given in ms?")
                             : "time given in s but read as ms or us?");
      out.push_back(buf);
    }
  }
  if (!a.empty()) {
    const double ma = median(a);
    if (ma > 0.5 && ma < 2.0) {
      std::snprintf(buf, sizeof buf, "accelerometer median |a| = %.3g m/s^2: looks like g (give the unit g)", ma);
      out.push_back(buf);
    } else if (ma < 2.0 || ma > 50.0) {
      std::snprintf(buf, sizeof buf, "accelerometer median |a| = %.3g m/s^2: implausible (expected ~9.8)", ma);
      out.push_back(buf);
    }
  }
  if (!m.empty()) {
    const double mm = median(m);
    if (mm < 5.0 || mm > 500.0) {
      std::snprintf(buf, sizeof buf,
                    "magnetometer median |m| = %.3g uT: outside 5-500 uT (earth field 25-65 uT); "
                    "%s", mm, mm < 5.0 ? "given in gauss (G)?" : "given in nT or mG?");
      out.push_back(buf);
    }
  }
  if (!g.empty()) {
    const double mx = *std::max_element(g.begin(), g.end());
    if (mx > 50.0) {
      std::snprintf(buf, sizeof buf, "gyro peaks at %.3g rad/s: given in deg/s?", mx);
      out.push_back(buf);
    }
  }
  return out;
}

void check_log(const SensorLog& log, const CalibrationOptions& options) {
  log.validate();
  options.config.validate();
  if (!options.unit_check) return;
  const std::vector<std::string> problems = unit_problems(log);
  if (problems.empty()) return;
  std::string msg = "likely unit mistake:";
  for (const auto& p : problems) msg += " " + p + ";";
  throw UnitError(msg + " give the units, or turn the unit check off");
}

void mark_not_usable(CalibrationResult* r, const std::string& why) {
  r->usable = false;
  r->message = why;
  r->quality.verdict = "not usable";
  r->quality.reasons = {why};
}

CalibrationResult calibrate_log(const SensorLog& log, const CalibrationOptions& options) {
  check_log(log, options);
  if (options.method == Method::kSmoother || options.method == Method::kBatch) {
    throw std::invalid_argument(std::string("method '") + method_name(options.method) +
                                "' is in ironcal::smoother (smoother::calibrate_log_batch / _window)");
  }
  const std::size_t n = log.size();
  const std::optional<double> F_given = options.config.ekf.field_strength;
  CalibrationResult r = new_result(log, options.method, F_given);

  if (options.method == Method::kEllipsoid) {
    MagScreen screen(options.config.skip_repeated_mag);
    std::vector<Vec3d> Bp;
    for (std::size_t i = 0; i < n; ++i) {
      if (!log.has_mag[i]) continue;
      const UpdateStatus s = screen.screen(log.t[i], log.mag[i]);
      r.mag_status[i] = s;
      r.mag_counts.add(s);
      if (s == UpdateStatus::kUsed) Bp.push_back(log.mag[i]);
    }
    try {
      const EllipsoidFitResult fit = ellipsoid_fit(Bp, F_given);
      r.W = fit.W;
      r.V = fit.V;
      r.field_strength = fit.field_strength;
    } catch (const std::domain_error& e) {
      mark_not_usable(&r, e.what());
      return r;
    }
    const InverseModel model(r.W, r.V);
    for (std::size_t i = 0; i < n; ++i) {
      if (log.has_mag[i] && log.mag[i].allFinite()) {
        r.cal[i] = model(log.mag[i]);
        r.has_cal[i] = 1;
      }
    }
  } else {
    CalibrationOptions pass = options;
    CalibratorConfig& cfg = pass.config;
    std::optional<MagEkf> ekf;
    if (options.estimate_time_offset && !options.time_offset_candidates.empty()) {
      double best = INFINITY;
      const double passes = static_cast<double>(options.time_offset_candidates.size());
      for (double offset : options.time_offset_candidates) {
        cfg.mag_time_offset = offset;
        CalibrationResult trial = r;
        double score;
        const double done = static_cast<double>(r.time_offset_scores.size());
        std::function<void(double)> pass_progress;
        if (options.progress) pass_progress = [&](double f) { options.progress((done + f) / passes); };
        std::optional<MagEkf> e = online_pass(log, pass, options.record_history, &trial, &score, pass_progress);
        r.time_offset_scores.emplace_back(offset, score);
        if (!e && !ekf) {
          // No candidate has started the EKF yet: keep this pass's per-row
          // statuses and counts, so that every row is accounted for if none does.
          r.mag_status = trial.mag_status;
          r.imu_status = trial.imu_status;
          r.mag_counts = trial.mag_counts;
          r.imu_counts = trial.imu_counts;
        }
        // Ties (no recursive update in any pass: the start-up window never
        // closed) go to the candidate nearest 0.
        if (e && (!ekf || score < best ||
                  (score == best && std::abs(offset) < std::abs(r.mag_time_offset)))) {
          best = score;
          const auto scores = r.time_offset_scores;
          r = std::move(trial);
          r.time_offset_scores = scores;
          r.mag_time_offset = offset;
          ekf = std::move(e);
        }
      }
      cfg.mag_time_offset = r.mag_time_offset;
    } else {
      double score;
      ekf = online_pass(log, pass, options.record_history, &r, &score, options.progress);
      r.mag_time_offset = cfg.mag_time_offset;
    }
    if (!ekf) {
      mark_not_usable(&r, "no magnetometer sample entered the EKF (the attitude filter needs IMU samples first)");
      return r;
    }
    r.W = ekf->W();
    r.V = ekf->V();
    r.sigma_W = ekf->sigma_W();
    r.sigma_V = ekf->sigma_V();
    r.covariance = ekf->P();
    if (F_given) apply_field_strength_over_readings(log, *F_given, &r);
    r.cov_wV = r.covariance->bottomRightCorner<9, 9>();
    const EkfConfig& e = cfg.ekf;
    for (int k = kIdxW; k < kStateDim; ++k) {
      const double prior = k >= kIdxV ? e.sigma_V0 : (k < kIdxW + 3 ? e.sigma_w0_diag : e.sigma_w0_offdiag);
      // V also when the EKF does not stand on the data (MagEkf::determined).
      if (std::sqrt(std::max(0.0, (*r.covariance)(k, k))) > 0.5 * prior || (k >= kIdxV && !ekf->determined())) {
        r.undetermined.push_back(kStateNames[k]);
      }
    }
  }
  finish_result(log, options, &r);
  return r;
}

}  // namespace ironcal
