#include "ironcal/mahony.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "ironcal/rotation.h"
#include "require.h"

namespace ironcal {
namespace {

void require(bool ok, const char* field, double value, const char* rule) {
  detail::require(ok, "MahonyConfig", field, value, rule);
}

}  // namespace

void MahonyConfig::validate() const {
  require(std::isfinite(kp_scale) && kp_scale >= 0.0, "kp_scale", kp_scale, ">= 0");
  require(std::isfinite(ki) && ki >= 0.0, "ki", ki, ">= 0");
  require(init_samples >= 1, "init_samples", init_samples, ">= 1");
  require(std::isfinite(acc_min) && acc_min > 0.0, "acc_min", acc_min, "> 0");
  require(std::isfinite(acc_max) && acc_max > acc_min, "acc_max", acc_max, "> acc_min");
  require(std::isfinite(max_gap) && max_gap > 0.0, "max_gap", max_gap, "> 0");
  require(std::isfinite(rest_gyro) && rest_gyro > 0.0, "rest_gyro", rest_gyro, "> 0");
  require(std::isfinite(rest_acc) && rest_acc > 0.0, "rest_acc", rest_acc, "> 0");
  require(std::isfinite(rest_time) && rest_time > 0.0, "rest_time", rest_time, "> 0");
  require(std::isfinite(bias_tau) && bias_tau > 0.0, "bias_tau", bias_tau, "> 0");
  require(std::isfinite(gyro_range) && gyro_range > 0.0, "gyro_range", gyro_range, "> 0");
  require(std::isfinite(acc_range) && acc_range > acc_min, "acc_range", acc_range, "> acc_min");
  require(stuck_samples >= 2, "stuck_samples", stuck_samples, ">= 2");
}

MahonyFilter::MahonyFilter(const MahonyConfig& config) : config_(config) { config_.validate(); }

double MahonyFilter::kp_for(double acc_norm) const {
  if (!config_.adaptive_kp) return config_.kp_scale;
  return config_.kp_scale * std::exp(-2.0 * std::abs(1.0 - acc_norm / kGravity));
}

UpdateStatus MahonyFilter::accumulate_init(double t, const Vec3d& acc) {
  const double n = acc.norm();
  state_.t = t;
  if (!(n >= config_.acc_min && n <= config_.acc_max)) return UpdateStatus::kUsedGyroOnly;
  state_.acc_sum += acc;
  if (++state_.init_count < config_.init_samples) return UpdateStatus::kInitialized;
  state_.q_es = attitude_from_gravity(state_.acc_sum);
  state_.acc_lowpass = state_.acc_sum / state_.init_count;
  state_.gyro_lowpass = state_.gyro_bias;
  state_.omega_corrected.setZero();
  state_.e_integral.setZero();
  state_.initialized = true;
  return UpdateStatus::kInitialized;
}

UpdateStatus MahonyFilter::update(double t, const Vec3d& gyr, const Vec3d& acc) {
  UpdateStatus status;
  const bool started = state_.initialized || state_.init_count > 0;
  if (!std::isfinite(t) || !gyr.allFinite()) {
    status = UpdateStatus::kSkippedNonFinite;
  } else if (started && t <= state_.t) {
    status = UpdateStatus::kSkippedTimeNotIncreasing;
  } else if (!state_.initialized) {
    status = acc.allFinite() ? accumulate_init(t, acc) : UpdateStatus::kSkippedNonFinite;
    if (status == UpdateStatus::kUsedGyroOnly) status = UpdateStatus::kSkippedNotInitialized;
  } else if (t - state_.t > config_.max_gap) {
    // Nothing is known about the rotation during the gap: start the tilt
    // afresh from gravity. Heading is lost; the EKF re-opens Bc (Calibrator).
    const std::uint64_t reinit = state_.reinit_count + 1;
    const StatusCounts counts = state_.stats;
    state_ = MahonyState();
    state_.reinit_count = reinit;
    state_.stats = counts;
    accumulate_init(t, acc.allFinite() ? acc : Vec3d::Zero());
    status = UpdateStatus::kGapReinitialized;
  } else if (stuck(gyr, acc)) {
    ++state_.rotation_lost;
    state_.t = t;
    status = UpdateStatus::kSkippedStuck;
  } else {
    const double dt = t - state_.t;
    const double n = acc.norm();
    const bool gyro_clipped = gyr.cwiseAbs().maxCoeff() >= config_.gyro_range;
    const bool acc_clipped = acc.allFinite() && acc.cwiseAbs().maxCoeff() >= config_.acc_range;
    if (config_.use_accelerometer && config_.rest_bias_estimation && acc.allFinite()) {
      track_rest(dt, gyr, acc);
    }
    Vec3d omega = gyr - state_.gyro_bias;
    state_.q_gyro = (state_.q_gyro * quat_exp(omega * dt)).normalized();
    state_.omega_gyro = omega;
    status = UpdateStatus::kUsedGyroOnly;
    if (config_.use_accelerometer && std::isfinite(n) && n >= config_.acc_min && n <= config_.acc_max &&
        !acc_clipped) {
      // Estimated up in the sensor frame, v̂ = R_es^T·z_e. e = a × v̂ turns v̂
      // towards a: dv̂/dt = v̂ × ω gains the term v̂ × (a × v̂) = a − v̂(v̂·a).
      // R_es^T·z_e is R_es's third row, spelt out from q_es.
      const Eigen::Quaterniond& q = state_.q_es;
      const Vec3d up_est(2.0 * (q.x() * q.z() - q.w() * q.y()), 2.0 * (q.y() * q.z() + q.w() * q.x()),
                         1.0 - 2.0 * (q.x() * q.x() + q.y() * q.y()));
      const Vec3d e = (acc / n).cross(up_est);
      state_.e_integral += e * dt;
      const Vec3d correction = kp_for(n) * e + config_.ki * state_.e_integral;
      omega += correction;
      status = UpdateStatus::kUsed;
    } else if (!config_.use_accelerometer) {
      status = UpdateStatus::kUsed;
    }
    state_.q_es = (state_.q_es * quat_exp(omega * dt)).normalized();
    state_.omega_corrected = omega;
    state_.t = t;
    if (gyro_clipped || acc_clipped) {
      if (gyro_clipped) ++state_.rotation_lost;
      status = UpdateStatus::kSaturated;
    }
  }
  state_.stats.add(status);
  return status;
}

bool MahonyFilter::stuck(const Vec3d& gyr, const Vec3d& acc) {
  const bool same = gyr == state_.last_gyr && acc == state_.last_acc;
  state_.last_gyr = gyr;
  state_.last_acc = acc;
  state_.same_count = same ? state_.same_count + 1 : 0;
  return state_.same_count >= config_.stuck_samples;
}

void MahonyFilter::track_rest(double dt, const Vec3d& gyr, const Vec3d& acc) {
  // Rest when the low-passed gyro stays near the bias estimate and the
  // accelerometer near its low-passed value. The gyro is low-passed (time
  // constant rest_time/5) because single samples of a noisy gyro cross any
  // useful threshold every few hundred samples and would reset the timer.
  const double a_acc = std::min(1.0, dt / config_.rest_time);
  const double a_gyr = std::min(1.0, 5.0 * dt / config_.rest_time);
  state_.acc_lowpass += a_acc * (acc - state_.acc_lowpass);
  state_.gyro_lowpass += a_gyr * (gyr - state_.gyro_lowpass);
  const bool quiet = (state_.gyro_lowpass - state_.gyro_bias).norm() < config_.rest_gyro &&
                     (acc - state_.acc_lowpass).norm() < config_.rest_acc;
  state_.rest_duration = quiet ? state_.rest_duration + dt : 0.0;
  if (at_rest()) {
    state_.gyro_bias += std::min(1.0, dt / config_.bias_tau) * (gyr - state_.gyro_bias);
  }
}

Eigen::Quaterniond MahonyFilter::attitude_at(double t) const {
  return (state_.q_es * quat_exp(state_.omega_corrected * (t - state_.t))).normalized();
}

Eigen::Quaterniond MahonyFilter::rotation_at(double t) const {
  return (state_.q_gyro * quat_exp(state_.omega_gyro * (t - state_.t))).normalized();
}

Mat3d MahonyFilter::delta_R(const Eigen::Quaterniond& q_es_t0, const Eigen::Quaterniond& q_es_t1) {
  return (q_es_t1.conjugate() * q_es_t0).toRotationMatrix();
}

}  // namespace ironcal
