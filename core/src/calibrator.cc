#include "ironcal/calibrator.h"

#include "ironcal/residuals.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace ironcal {

const char* change_event_name(ChangeEvent::Kind k) {
  switch (k) {
    case ChangeEvent::Kind::kReopened: return "reopened";
    case ChangeEvent::Kind::kRolledBack: return "rolled_back";
    case ChangeEvent::Kind::kAccepted: return "accepted";
  }
  return "unknown";
}

void ChangeDetectionConfig::validate() const {
  auto pos = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!pos(short_tau) || !pos(long_tau) || !pos(min_nis) || !pos(ratio) || !pos(hold) || !pos(settle) ||
      !pos(nis_cap) || !pos(quiet_sigma) || short_tau >= long_tau) {
    throw std::invalid_argument(
        "ChangeDetectionConfig: short_tau < long_tau, min_nis, ratio, hold, settle, nis_cap and quiet_sigma "
        "must be > 0");
  }
}

void CalibratorConfig::validate() const {
  filter.validate();
  ekf.validate();
  change.validate();
  if (!(std::isfinite(field_min) && std::isfinite(field_max) && field_min >= 0.0 && field_min < field_max)) {
    throw std::invalid_argument("CalibratorConfig.field_min, field_max must be finite with 0 <= min < max (got " +
                                std::to_string(field_min) + ", " + std::to_string(field_max) + ")");
  }
  if (!std::isfinite(mag_time_offset) || std::abs(mag_time_offset) > 1.0) {
    throw std::invalid_argument("CalibratorConfig.mag_time_offset must be finite and within 1 s (got " +
                                std::to_string(mag_time_offset) + ")");
  }
  if (!std::isfinite(max_mag_gap) || max_mag_gap <= 0.0) {
    throw std::invalid_argument("CalibratorConfig.max_mag_gap must be > 0 (got " +
                                std::to_string(max_mag_gap) + ")");
  }
}

Calibrator::Calibrator(const CalibratorConfig& config)
    : config_(config), filter_(config.filter), ekf_(config.ekf), screen_(config.skip_repeated_mag) {
  config_.validate();
}

UpdateStatus Calibrator::update_imu(double t, const Vec3d& gyr, const Vec3d& acc) {
  return filter_.update(t, gyr, acc);
}

UpdateStatus MagScreen::screen(double t, const Vec3d& Bp) {
  if (!std::isfinite(t) || !Bp.allFinite()) return UpdateStatus::kSkippedNonFinite;
  if (have_stamp_ && t <= t_last_) return UpdateStatus::kSkippedTimeNotIncreasing;
  have_stamp_ = true;
  t_last_ = t;
  const bool repeated = Bp == Bp_last_;
  Bp_last_ = Bp;
  return skip_repeated_ && repeated ? UpdateStatus::kSkippedRepeated : UpdateStatus::kUsed;
}

UpdateStatus Calibrator::update_mag(double t, const Vec3d& Bp) {
  UpdateStatus status = screen_.screen(t, Bp);
  if (status == UpdateStatus::kUsed && !filter_.initialized()) {
    status = UpdateStatus::kSkippedNotInitialized;
  } else if (status == UpdateStatus::kUsed) {
    const double t_meas = t - config_.mag_time_offset;
    const Eigen::Quaterniond q = filter_.attitude_at(t_meas);
    // Re-initialised attitude, or rotation the gyro could not measure
    // (saturated, stuck): Bc cannot be carried across.
    const std::uint64_t reinit = filter_.state().reinit_count + filter_.state().rotation_lost;
    double dt = 0.0;
    if (have_prev_) {
      dt = t_meas - t_prev_;
      if (reinit != filter_reinit_seen_ || dt > config_.max_mag_gap) {
        ekf_.reopen_Bc();
      } else {
        const Mat3d dR = MahonyFilter::delta_R(q_prev_, q);
        const double var = filter_.state().correction_var - correction_var_prev_;
        ekf_.predict(dR, dt, var);
      }
    }
    // Bc now lives at this epoch whatever the update does (a gated or failed
    // update keeps the predicted state), so this epoch is the next origin.
    // The range test needs a settled estimate (V known to 2 µT); before that
    // an uncalibrated reading may well lie outside it.
    const EkfState& st = ekf_.state();
    const bool settled = st.initialized && !st.in_init_window && !st.reopen_Bc &&
                         st.P.diagonal().segment<3>(kIdxV).maxCoeff() < 4.0;
    const double field = settled ? ekf_.calibrate(Bp).norm() : NAN;
    status = std::isfinite(field) && (field < config_.field_min || field > config_.field_max)
                 ? UpdateStatus::kSkippedImplausible
                 : ekf_.update(Bp);
    if (config_.change.enabled) watch_for_change(t_meas, Bp, status, dt);
    have_prev_ = true;
    q_prev_ = q;
    t_prev_ = t_meas;
    filter_reinit_seen_ = reinit;
    correction_var_prev_ = filter_.state().correction_var;
  }
  mag_stats_.add(status);
  return status;
}

void Calibrator::record(ChangeEvent::Kind k, double t) {
  last_change_ = ChangeEvent{k, t};
  ++change_counts_[static_cast<int>(k)];
}

void Calibrator::watch_for_change(double t, const Vec3d& Bp, UpdateStatus s, double dt) {
  const ChangeDetectionConfig& c = config_.change;
  // Exponentially weighted mean; 1 − e^(−u) by its series for the small u of
  // one sample step (this runs for every reading).
  auto ew = [&](double& mean, double x, double tau) {
    const double u = dt / tau;
    const double a = u < 0.05 ? u * (1.0 - u * (0.5 - u / 6.0)) : 1.0 - std::exp(-u);
    mean += a * (x - mean);
  };
  const EkfState& st = ekf_.state();
  const bool settled = st.initialized && !st.in_init_window && s != UpdateStatus::kInitialized;
  // While a rollback is possible: does the kept calibration explain the
  // readings again?
  if (pending_) {
    const double e = InverseModel(kept_.W, kept_.V)(Bp).norm() - kept_.F;
    ew(kept_ms_, e * e, c.short_tau);
    const double sm = config_.ekf.sigma_m;
    kept_quiet_ = kept_ms_ < c.quiet_sigma * c.quiet_sigma * sm * sm ? kept_quiet_ + dt : 0.0;
    if (kept_quiet_ >= c.hold && settled && ekf_.set_calibration(kept_.W, kept_.V, kept_.cov)) {
      pending_ = false;
      have_nis_ = false;
      record(ChangeEvent::Kind::kRolledBack, t);
      return;
    }
    if (t - t_reopened_ >= c.settle) {
      pending_ = false;
      record(ChangeEvent::Kind::kAccepted, t);
    }
  }
  if (!settled) {
    have_nis_ = false;
    return;
  }
  if (s != UpdateStatus::kUsed && s != UpdateStatus::kGatedDisturbance && s != UpdateStatus::kSkippedImplausible) {
    return;
  }
  // An implausible reading is as strong evidence as the NIS can count.
  const double nis = s == UpdateStatus::kSkippedImplausible ? c.nis_cap : std::min(c.nis_cap, st.last_nis);
  if (!std::isfinite(nis)) return;
  if (!have_nis_) {
    nis_recent_ = std::min(nis, c.min_nis);
    nis_baseline_ = 3.0;
    alarm_time_ = 0.0;
    have_nis_ = true;
    return;
  }
  ew(nis_recent_, nis, c.short_tau);
  const double threshold = std::max(c.min_nis, c.ratio * nis_baseline_);
  if (nis_recent_ > threshold) {
    alarm_time_ += dt;
  } else {
    alarm_time_ = 0.0;
    ew(nis_baseline_, nis, c.long_tau);
    const Snapshot& last = ring_[(ring_next_ + 3) % 4];
    if (t - last.t >= 0.5) {
      const GaugedEstimate g = ekf_.estimate();
      ring_[ring_next_] = Snapshot{t, soft_iron_matrix(g.x.data() + kIdxW), g.x.segment<3>(kIdxV),
                                   g.P.bottomRightCorner<9, 9>(), g.x.segment<3>(kIdxBc).norm()};
      ring_next_ = (ring_next_ + 1) % 4;
    }
  }
  if (alarm_time_ < c.hold) return;
  // Re-open: a fresh EKF with the current estimate as its prior mean. The
  // calibration kept is the newest snapshot from before the alarm began
  // (the recent mean lags the change by about short_tau); a run of alarms
  // keeps the one from before the first.
  const GaugedEstimate g = ekf_.estimate();
  if (!g.x.allFinite() || !(std::abs(soft_iron_matrix(g.x.data() + kIdxW).determinant()) > 1e-6)) return;
  if (!pending_) {
    const double onset = t - alarm_time_ - c.short_tau;
    const Snapshot* best = nullptr;
    for (const Snapshot& r : ring_) {
      if (r.t <= onset && (!best || r.t > best->t)) best = &r;
    }
    if (!best) {  // no snapshot old enough: the oldest there is
      for (const Snapshot& r : ring_) {
        if (std::isfinite(r.t) && (!best || r.t < best->t)) best = &r;
      }
    }
    if (best) {
      kept_ = *best;
      kept_ms_ = 100.0 * c.quiet_sigma * c.quiet_sigma * config_.ekf.sigma_m * config_.ekf.sigma_m;  // not quiet yet
      kept_quiet_ = 0.0;
      for (Snapshot& r : ring_) r.t = -INFINITY;  // snapshots of the old surroundings are spent
      pending_ = true;
    }
  }
  EkfConfig e = config_.ekf;
  e.w0 = g.x.segment<6>(kIdxW);
  e.V0 = g.x.segment<3>(kIdxV);
  ekf_ = MagEkf(e);
  t_reopened_ = t;
  have_nis_ = false;
  record(ChangeEvent::Kind::kReopened, t);
}

}  // namespace ironcal
