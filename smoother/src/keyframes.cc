#include <cmath>
#include <stdexcept>
#include <string>

#include "ironcal/rotation.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal::smoother {

void SmootherConfig::validate() const {
  frontend.validate();
  SmootherSettings::validate();
}

void SmootherSettings::validate() const {
  auto req = [](bool ok, const char* field, double v, const char* rule) {
    if (!ok) {
      throw std::invalid_argument(std::string("SmootherConfig.") + field + " must be " + rule +
                                  " (got " + std::to_string(v) + ")");
    }
  };
  auto pos = [](double v) { return std::isfinite(v) && v > 0.0; };
  req(pos(keyframe_rate), "keyframe_rate", keyframe_rate, "> 0");
  req(std::isfinite(gyro_noise) && gyro_noise >= 0.0, "gyro_noise", gyro_noise, ">= 0");
  req(pos(rotation_floor), "rotation_floor", rotation_floor, "> 0");
  req(pos(sigma_gravity), "sigma_gravity", sigma_gravity, "> 0");
  req(pos(sigma_bias), "sigma_bias", sigma_bias, "> 0");
  req(pos(sigma_time_offset), "sigma_time_offset", sigma_time_offset, "> 0");
  req(pos(loss_scale), "loss_scale", loss_scale, "> 0");
  req(max_iterations >= 1, "max_iterations", max_iterations, ">= 1");
  req(pos(window_length), "window_length", window_length, "> 0");
  req(window_iterations >= 1, "window_iterations", window_iterations, ">= 1");
  req(num_threads >= 0, "num_threads", num_threads, ">= 0");
}

namespace {
CalibratorConfig frontend_config(const SmootherConfig& c) {
  CalibratorConfig f = c.frontend;
  // The smoother solves for one constant W, V (its robust loss handles
  // transients); a frontend that re-opens on a change would hand it the
  // initial values of only the last part.
  f.change.enabled = false;
  if (!f.ekf.chi2_gate && c.frontend_chi2_gate) f.ekf.chi2_gate = c.frontend_chi2_gate;
  return f;
}
}  // namespace

KeyframeBuilder::KeyframeBuilder(const SmootherConfig& config)
    : config_(config), cal_(frontend_config(config)) {
  config_.validate();
}

void KeyframeBuilder::integrate_to(double t, const Vec3d& gyr) {
  // Right-multiplied increments E = Exp(ω·dt); the bias Jacobian follows
  // J ← Eᵀ·J − dt·I (first order, right Jacobian of Exp taken as I: the
  // increments between samples are small).
  const double dt = t - t_pre_;
  if (!(dt > 0.0)) return;
  const Mat3d E = so3_exp(gyr * dt);
  dq_ = (dq_ * quat_exp(gyr * dt)).normalized();
  J_b_ = E.transpose() * J_b_ - dt * Mat3d::Identity();
  t_pre_ = t;
}

UpdateStatus KeyframeBuilder::add_imu(double t, const Vec3d& gyr, const Vec3d& acc) {
  const UpdateStatus s = cal_.update_imu(t, gyr, acc);
  const bool used = s == UpdateStatus::kUsed || s == UpdateStatus::kUsedGyroOnly ||
                    s == UpdateStatus::kGapReinitialized || s == UpdateStatus::kInitialized;
  if (!used) return s;
  if (s == UpdateStatus::kGapReinitialized) {
    // The rotation over the gap is unknown: the next keyframe starts a new
    // chain without a gyro link to the previous one.
    have_kf_ = false;
  }
  if (have_kf_) integrate_to(t, gyr);
  if (!have_kf_) t_pre_ = t;
  have_imu_ = true;
  last_gyr_ = gyr;
  if (acc.allFinite()) last_acc_ = acc;
  return s;
}

UpdateStatus KeyframeBuilder::add_mag(double t, const Vec3d& Bp, std::optional<Keyframe>* kf,
                                      const Eigen::Quaterniond* q_ref) {
  kf->reset();
  const UpdateStatus s = cal_.update_mag(t, Bp);
  if (s != UpdateStatus::kUsed && s != UpdateStatus::kInitialized) return s;
  integrate_to(t, last_gyr_);  // the part of the last IMU interval up to t
  if (have_kf_ && pending_ && t - t_kf_ < 1.0 / config_.keyframe_rate - 1e-9) {
    if (!config_.attach_readings) {
      ++decimated_;
      return s;
    }
    AttachedReading a;
    a.t = t;
    a.Bp = Bp;
    a.gyr = last_gyr_;
    a.dq = dq_;
    a.J_b = J_b_;
    pending_->readings.push_back(a);
    ++attached_;
    return s;
  }
  Keyframe k;
  k.t = t;
  k.Bp = Bp;
  k.gyr = last_gyr_;
  k.acc = last_acc_;
  k.q_init = cal_.filter().attitude_at(t);
  if (q_ref) k.q_ref = *q_ref;
  if (have_kf_) {
    k.dq_bar = dq_;
    k.J_b = J_b_;
    k.dt = t - t_kf_;
    k.linked = true;
  }
  dq_.setIdentity();
  J_b_.setZero();
  t_pre_ = t;
  t_kf_ = t;
  have_kf_ = true;
  *kf = std::move(pending_);
  pending_ = std::move(k);
  return s;
}

std::optional<Keyframe> KeyframeBuilder::flush() {
  std::optional<Keyframe> k = std::move(pending_);
  pending_.reset();
  return k;
}

}  // namespace ironcal::smoother
