#include "ironcal/online_run.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace ironcal {
namespace {

CalibratorConfig online_config(const CalibrationOptions& o, const OnlineCompanion* companion) {
  if (o.method != Method::kEkf && o.method != Method::kGyroEkf && o.method != Method::kOnline) {
    throw std::invalid_argument(std::string("OnlineRun runs the online methods (ekf, gyro-ekf, online), not ") +
                                method_name(o.method));
  }
  if ((o.method == Method::kOnline) != (companion != nullptr)) {
    throw std::invalid_argument("OnlineRun: the online method runs with a companion (the window), and only it");
  }
  CalibratorConfig c = o.config;
  if (o.method == Method::kGyroEkf) c.filter.use_accelerometer = false;
  return c;
}

}  // namespace

bool record_change(const Calibrator& cal, std::vector<ChangeEvent>* events) {
  const std::optional<ChangeEvent>& change = cal.last_change();
  if (!change || (!events->empty() && events->back().t == change->t && events->back().kind == change->kind)) {
    return false;
  }
  events->push_back(*change);
  return true;
}

OnlineRun::OnlineRun(const CalibrationOptions& options, OnlineCompanion* companion)
    : method_(options.method), cal_(online_config(options, companion)), companion_(companion) {}

void OnlineRun::finish() {
  if (companion_) companion_->finish(cal_);
}

OnlineRun::Row OnlineRun::add(double t, const Vec3d* gyr, const Vec3d* acc, const Vec3d* mag) {
  Row row;
  if (gyr && acc) {
    row.imu = cal_.update_imu(t, *gyr, *acc);
    if (companion_) companion_->after_imu(t, *gyr, *acc, row.imu, cal_);
  }
  if (!mag) return row;
  if (companion_) companion_->before_mag(t, cal_);
  row.mag = cal_.update_mag(t, *mag);
  if (companion_) companion_->after_mag(t, *mag, row.mag, cal_);
  if (record_change(cal_, &events_) && events_.back().kind == ChangeEvent::Kind::kReopened) {
    t_judged_from_ = INFINITY;  // a new estimate
  }
  const MagEkf& ekf = cal_.ekf();
  if (!std::isfinite(t_judged_from_) && ekf.determined()) t_judged_from_ = t;
  if (row.mag == UpdateStatus::kUsed && !ekf.state().in_init_window) {
    nis_sum_ += std::min(25.0, ekf.state().last_nis);
    ++nis_n_;
  }
  if (ekf.initialized() && mag->allFinite()) {
    row.cal = ekf.calibrate(*mag);
    row.has_cal = true;
    if (row.mag == UpdateStatus::kUsed && ekf.determined()) {
      const std::optional<double>& F = cal_.config().ekf.field_strength;
      const double f = F ? *F : ekf.Bc().norm();
      const double c = row.cal.norm();
      sum_cal_ += (c - f) * (c - f);
      sum_raw_ += (mag->norm() - f) * (mag->norm() - f);
      sum_norm_ += c;
      ++n_causal_;
    }
  }
  return row;
}

CalibrationResult OnlineRun::streamed_result() const {
  const CalibratorConfig& cfg = cal_.config();
  const std::optional<double>& F = cfg.ekf.field_strength;
  CalibrationResult r;
  r.method = method_;
  r.mag_counts = cal_.mag_stats();
  r.imu_counts = cal_.filter().stats();
  r.change_events = events_;
  if (companion_) r.hand_backs = companion_->counts();
  r.t_judged_from = t_judged_from_;
  r.mag_time_offset = cfg.mag_time_offset;
  r.gauge = F ? Gauge::kFieldStrength : Gauge::kUnitDeterminant;
  const MagEkf& ekf = cal_.ekf();
  const double n = static_cast<double>(n_causal_);
  const double F_est = F ? *F : (n_causal_ ? sum_norm_ / n : NAN);
  const double rms = n_causal_ ? std::sqrt(sum_cal_ / n) : NAN;
  const std::string problem = !ekf.initialized() ? "no magnetometer sample entered the EKF"
                                                 : estimate_problem(ekf.W(), ekf.V(), F_est, rms, ekf.determined() ? "" : "V", cfg);
  r.usable = problem.empty();
  r.rms_before = n_causal_ ? std::sqrt(sum_raw_ / n) : 0.0;
  if (r.usable) {
    set_ekf_estimate(ekf, 1.0, &r);  // streamed: no whole-log residuals to scale by
    r.cov_wV = r.covariance->bottomRightCorner<9, 9>();
    r.field_strength = F_est;
    r.rms_after = rms;
    r.message = "streamed: rms_before/rms_after are causal (each reading with the estimate at its row); "
                "no quality report or time-offset search (they need the whole log)";
    r.quality.verdict = "not assessed (streamed)";
  } else {
    if (ekf.initialized()) {
      r.rejected_W = ekf.W();
      r.rejected_V = ekf.V();
    }
    r.W = ekf.W0();
    r.V = cfg.ekf.V0;
    mark_not_usable(&r, "the estimate is not usable: " + problem + "; the prior W0, V0 is returned");
  }
  return r;
}

}  // namespace ironcal
