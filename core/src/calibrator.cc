#include "ironcal/calibrator.h"

#include "ironcal/residuals.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace ironcal {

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
    : config_(config),
      filter_(config.filter),
      ekf_(config.ekf),
      change_(config.change, config.ekf.sigma_m) {
  s_.screen = MagScreen(config.skip_repeated_mag);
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
  UpdateStatus status = s_.screen.screen(t, Bp);
  if (status == UpdateStatus::kUsed && !filter_.initialized()) {
    status = UpdateStatus::kSkippedNotInitialized;
  } else if (status == UpdateStatus::kUsed) {
    const double t_meas = t - config_.mag_time_offset;
    const Eigen::Quaterniond q = filter_.rotation_at(t_meas);
    // Re-initialised attitude, or rotation the gyro could not measure
    // (saturated, stuck): Bc cannot be carried across.
    const std::uint64_t reinit = filter_.state().reinit_count + filter_.state().rotation_lost;
    double dt = 0.0;
    bool rotation_known = true;
    if (s_.have_prev) {
      dt = t_meas - s_.t_prev;
      if (reinit != s_.filter_reinit_seen || dt > config_.max_mag_gap) {
        ekf_.reopen_Bc();
        rotation_known = false;
      } else {
        ekf_.predict(MahonyFilter::delta_R(s_.q_prev, q), dt);
      }
    }
    // Bc now lives at this epoch whatever the update does (a gated or failed
    // update keeps the predicted state), so this epoch is the next origin.
    // The range test needs a settled estimate (V known to 2 µT); before that
    // an uncalibrated reading may well lie outside it.
    const EkfState& st = ekf_.state();
    const bool settled = st.initialized && !st.in_init_window && !st.reopen_Bc &&
                         st.P.diagonal().segment<3>(kIdxV).maxCoeff() < 4.0;
    const Vec3d u = ekf_.calibrate(Bp);  // the output before the update: range check, change detector
    const double field = settled ? u.norm() : NAN;
    status = std::isfinite(field) && (field < config_.field_min || field > config_.field_max)
                 ? UpdateStatus::kSkippedImplausible
                 : ekf_.update(Bp);
    if (config_.change.enabled) change_.watch(t_meas, Bp, u, status, dt, rotation_known ? &q : nullptr, &ekf_);
    s_.have_prev = true;
    s_.q_prev = q;
    s_.t_prev = t_meas;
    s_.filter_reinit_seen = reinit;
  }
  s_.mag_stats.add(status);
  return status;
}

CalibratorState Calibrator::state() const { return {filter_.state(), ekf_.state(), change_.state(), s_}; }

void Calibrator::set_state(const CalibratorState& s) {
  filter_.set_state(s.filter);
  ekf_.set_state(s.ekf);
  change_.set_state(s.change);
  s_ = s.stream;
}

}  // namespace ironcal
