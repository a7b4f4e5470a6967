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

// One pass of the online pipeline over the log: per-row outputs and counts
// into r, the final EKF (nullopt if no reading entered it) and the score
// for the time-offset search: mean NIS of the recursive updates, each
// capped at 25.
// progress(fraction of this pass) is called every 1 % of the rows.
// companion: given, runs beside the Calibrator (method online); else the
// pass is the EKF alone.
std::optional<MagEkf> online_pass(const SensorLog& log, const CalibrationOptions& options, bool record,
                                  CalibrationResult* r, double* score,
                                  const std::function<void(double)>& progress, const CompanionFactory& companion) {
  CalibrationOptions o = options;
  std::unique_ptr<OnlineCompanion> c;
  if (companion) {
    c = companion(o.config);
  } else if (o.method == Method::kOnline) {
    o.method = Method::kEkf;
  }
  OnlineRun run(o, c.get());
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
  run.finish();
  r->change_events = run.change_events();
  if (c) r->hand_backs = c->counts();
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

// The long-run variance ratio (metrics.h) of |W⁻¹(Bp − V)| over the
// readings the EKF used from t_judged_from, with its full estimate: what
// scales its covariance for the choice of the soft-iron model, as the
// result's σ are scaled (finish_result). 1 with fewer than 100 readings.
double residual_variance_ratio(const SensorLog& log, const MagEkf& ekf, const CalibrationResult& r) {
  const InverseModel model(ekf.W(), ekf.V());
  std::vector<double> e;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (r.mag_status[i] == UpdateStatus::kUsed && log.t[i] >= r.t_judged_from) e.push_back(model(log.mag[i]).norm());
  }
  if (e.size() < 100) return 1.0;
  const double ratio = long_run_variance_ratio(e).ratio;
  return std::isfinite(ratio) ? std::max(1.0, ratio) : 1.0;
}

}  // namespace

void set_ekf_estimate(const MagEkf& ekf, double covariance_scale, CalibrationResult* r) {
  SoftIronModelChoice choice;
  const GaugedEstimate e = ekf.model_estimate(&choice, covariance_scale);
  r->W = soft_iron_matrix(e.x.data() + kIdxW);
  r->V = e.x.segment<3>(kIdxV);
  const Vec6d sw = e.P.diagonal().segment<6>(kIdxW).cwiseMax(0.0).cwiseSqrt();
  r->sigma_W = soft_iron_matrix(sw.data());
  r->sigma_V = Vec3d(e.P.diagonal().segment<3>(kIdxV).cwiseMax(0.0).cwiseSqrt());
  r->covariance = e.P;
  r->soft_iron_model = soft_iron_model_name(choice.model);
  if (ekf.config().soft_iron_model == SoftIronModel::kAuto) {
    r->chi2_anisotropy = choice.chi2_anisotropy;
    r->chi2_off_diagonal = choice.chi2_off_diagonal;
  }
}

namespace {

// The parameters whose σ (r->cov_wV) stayed above half the EKF prior's, by
// name; V also when the estimate does not stand on the data.
void mark_undetermined(const EkfConfig& e, bool V_determined, CalibrationResult* r) {
  for (int k = 0; k < 9; ++k) {
    const double prior = k >= 6 ? e.sigma_V0 : (k < 3 ? e.sigma_w0_diag : e.sigma_w0_offdiag);
    if (std::sqrt(std::max(0.0, (*r->cov_wV)(k, k))) > 0.5 * prior || (k >= 6 && !V_determined)) {
      r->undetermined.push_back(kStateNames[kIdxW + k]);
    }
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
    case Method::kOnline: return "online";
  }
  return "unknown";
}

Method method_from_name(const std::string& name) {
  for (Method m :
       {Method::kEkf, Method::kGyroEkf, Method::kEllipsoid, Method::kSmoother, Method::kBatch, Method::kOnline}) {
    if (name == method_name(m)) return m;
  }
  throw std::invalid_argument("unknown method '" + name +
                              "' (expected ekf, gyro-ekf, ellipsoid, smoother, batch or online)");
}

CalibrationResult calibrate_log(const SensorLog& log, const CalibrationOptions& options,
                                const CompanionFactory& companion) {
  check_log(log, options);
  if (options.method == Method::kSmoother || options.method == Method::kBatch) {
    throw std::invalid_argument(std::string("method '") + method_name(options.method) +
                                "' is in ironcal::smoother (smoother::calibrate_log_batch / _window)");
  }
  if ((options.method == Method::kOnline) != static_cast<bool>(companion)) {
    throw std::invalid_argument("method 'online' runs with the window as companion, and only it "
                                "(ironcal::calibrate in pipeline.h)");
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
      if (fit.cov_wV) {
        r.cov_wV = *fit.cov_wV;
        const Vec6d sw = fit.cov_wV->topLeftCorner<6, 6>().diagonal().cwiseMax(0.0).cwiseSqrt();
        r.sigma_W = soft_iron_matrix(sw.data());
        r.sigma_V = Vec3d(fit.cov_wV->bottomRightCorner<3, 3>().diagonal().cwiseMax(0.0).cwiseSqrt());
        mark_undetermined(options.config.ekf, true, &r);
      }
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
      // The candidate nearest 0 first. If its pass never determined the
      // calibration (or never started the EKF), the others are not run: the
      // offset acts only through the rotation between a reading and the
      // gyro, and a log with too little rotation to determine W, V (at rest,
      // vibrating, translating) says nothing about it either. The offset is
      // then that candidate, not estimated.
      std::vector<double> order = options.time_offset_candidates;
      const auto nearest_0 = std::min_element(order.begin(), order.end(),
                                              [](double a, double b) { return std::abs(a) < std::abs(b); });
      std::rotate(order.begin(), nearest_0, nearest_0 + 1);
      const double passes = static_cast<double>(order.size());
      bool determined_once = true;
      for (double offset : order) {
        cfg.mag_time_offset = offset;
        CalibrationResult trial = r;
        double score;
        const double done = static_cast<double>(r.time_offset_scores.size());
        std::function<void(double)> pass_progress;
        // With the window beside the final pass, that pass is most of the work.
        const double share = companion ? 0.2 : 1.0;
        if (options.progress) pass_progress = [&](double f) { options.progress(share * (done + f) / passes); };
        std::optional<MagEkf> e = online_pass(log, pass, options.record_history, &trial, &score, pass_progress, {});
        r.time_offset_scores.emplace_back(offset, score);
        const bool first = r.time_offset_scores.size() == 1;
        if (first) determined_once = e && std::isfinite(trial.t_judged_from);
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
        if (!determined_once) break;
      }
      if (determined_once) {
        std::sort(r.time_offset_scores.begin(), r.time_offset_scores.end());
      } else {
        r.mag_time_offset = order.front();
        r.time_offset_scores.clear();  // no search: not estimated
      }
      cfg.mag_time_offset = r.mag_time_offset;
      if (companion && ekf) {
        // The pair's own pass at the offset the EKF's search chose.
        const auto scores = r.time_offset_scores;
        r = new_result(log, options.method, F_given);
        double score;
        std::function<void(double)> pair_progress;
        if (options.progress) pair_progress = [&](double f) { options.progress(0.2 + 0.8 * f); };
        ekf = online_pass(log, pass, options.record_history, &r, &score, pair_progress, companion);
        r.time_offset_scores = scores;
        r.mag_time_offset = cfg.mag_time_offset;
      }
    } else {
      double score;
      ekf = online_pass(log, pass, options.record_history, &r, &score, options.progress, companion);
      r.mag_time_offset = cfg.mag_time_offset;
    }
    if (!ekf) {
      mark_not_usable(&r, "no magnetometer sample entered the EKF (the attitude filter needs IMU samples first)");
      return r;
    }
    set_ekf_estimate(*ekf, residual_variance_ratio(log, *ekf, r), &r);
    if (F_given) apply_field_strength_over_readings(log, *F_given, &r);
    r.cov_wV = r.covariance->bottomRightCorner<9, 9>();
    mark_undetermined(cfg.ekf, ekf->determined(), &r);
  }
  finish_result(log, options, &r);
  return r;
}

}  // namespace ironcal
