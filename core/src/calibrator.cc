#include "ironcal/calibrator.h"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace ironcal {

void CalibratorConfig::validate() const {
  filter.validate();
  ekf.validate();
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
    const std::uint64_t reinit = filter_.state().reinit_count;
    if (have_prev_) {
      if (reinit != filter_reinit_seen_ || t_meas - t_prev_ > config_.max_mag_gap) {
        ekf_.reopen_Bc();
      } else {
        ekf_.predict(MahonyFilter::delta_R(q_prev_, q), t_meas - t_prev_,
                     filter_.state().correction_var - correction_var_prev_);
      }
    }
    // Bc now lives at this epoch whatever the update does (a gated or failed
    // update keeps the predicted state), so this epoch is the next origin.
    status = ekf_.update(Bp);
    have_prev_ = true;
    q_prev_ = q;
    t_prev_ = t_meas;
    filter_reinit_seen_ = reinit;
    correction_var_prev_ = filter_.state().correction_var;
  }
  mag_stats_.add(status);
  return status;
}

}  // namespace ironcal
