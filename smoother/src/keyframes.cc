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
  req(std::isfinite(full_weight_rate) && full_weight_rate >= 0.0, "full_weight_rate", full_weight_rate, ">= 0");
  req(pos(loss_scale), "loss_scale", loss_scale, "> 0");
  req(max_iterations >= 1, "max_iterations", max_iterations, ">= 1");
  req(pos(window_length), "window_length", window_length, "> 0");
  req(window_iterations >= 1, "window_iterations", window_iterations, ">= 1");
  req(window_solve_every >= 1, "window_solve_every", window_solve_every, ">= 1");
  req(std::isfinite(warm_up) && warm_up >= 0.0, "warm_up", warm_up, ">= 0 s");
  req(std::isfinite(warm_up_V_sigma_ratio) && warm_up_V_sigma_ratio > 0.0 && warm_up_V_sigma_ratio <= 1.0,
      "warm_up_V_sigma_ratio", warm_up_V_sigma_ratio, "in (0, 1]");
  req(std::isfinite(frontend_V_prior_scale) && frontend_V_prior_scale >= 0.0, "frontend_V_prior_scale",
      frontend_V_prior_scale, ">= 0");
  req(num_threads >= 0, "num_threads", num_threads, ">= 0");
}

namespace {
CalibratorConfig frontend_config(const SmootherConfig& c, bool detect_changes) {
  CalibratorConfig f = c.frontend;
  f.change.enabled = f.change.enabled && detect_changes;
  if (!f.ekf.chi2_gate && c.frontend_chi2_gate) f.ekf.chi2_gate = c.frontend_chi2_gate;
  return f;
}

bool used_imu(UpdateStatus s) {
  return s == UpdateStatus::kUsed || s == UpdateStatus::kUsedGyroOnly || s == UpdateStatus::kGapReinitialized ||
         s == UpdateStatus::kInitialized;
}
}  // namespace

FrontendSnapshot snapshot_of(const Calibrator& frontend) {
  FrontendSnapshot f;
  const MagEkf& ekf = frontend.ekf();
  f.converged = ekf.converged();
  const bool determined = f.converged || ekf.determined();
  if (ekf.initialized()) {
    const Mat3d W = ekf.W();
    f.W = f.converged ? W : ekf.W0();
    f.V = f.converged ? ekf.V() : ekf.V0();
    f.W_out = determined ? W : ekf.W0();
    f.V_out = determined ? ekf.V() : ekf.V0();
    f.cov_V = ekf.state().P.block<3, 3>(kIdxV, kIdxV);
  } else {
    f.W = f.W_out = ekf.W0();
    f.V = f.V_out = ekf.V0();
  }
  f.gyro_bias = frontend.filter().state().gyro_bias;
  f.epoch = epoch_of(frontend);
  return f;
}

std::uint64_t epoch_of(const Calibrator& frontend) {
  return frontend.changes(ChangeEvent::Kind::kReopened) + frontend.changes(ChangeEvent::Kind::kRolledBack);
}

KeyframeAssembler::KeyframeAssembler(const SmootherSettings& settings)
    : keyframe_rate_(settings.keyframe_rate), attach_readings_(settings.attach_readings) {
  settings.validate();
  cur_.readings.reserve(Keyframe::kMaxAttached);
  done_.readings.reserve(Keyframe::kMaxAttached);
}

void KeyframeAssembler::integrate_to(double t, const Vec3d& gyr) {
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

void KeyframeAssembler::imu(double t, const Vec3d& gyr, const Vec3d& acc, UpdateStatus s) {
  if (!used_imu(s)) return;
  if (s == UpdateStatus::kGapReinitialized) {
    // The rotation over the gap is unknown: the next keyframe starts a new
    // chain without a gyro link to the previous one.
    have_kf_ = false;
  }
  if (have_kf_) integrate_to(t, gyr);
  if (!have_kf_) t_pre_ = t;
  last_gyr_ = gyr;
  if (acc.allFinite()) last_acc_ = acc;
}

bool KeyframeAssembler::mag(double t, const Vec3d& Bp, UpdateStatus s, const Calibrator& frontend,
                            const Eigen::Quaterniond* q_ref) {
  if (s != UpdateStatus::kUsed && s != UpdateStatus::kInitialized) return false;
  integrate_to(t, last_gyr_);  // the part of the last IMU interval up to t
  if (have_kf_ && pending_ && t - t_kf_ < 1.0 / keyframe_rate_ - 1e-9 &&
      cur_.readings.size() < Keyframe::kMaxAttached) {
    if (!attach_readings_) {
      ++decimated_;
      return false;
    }
    AttachedReading& a = cur_.readings.emplace_back();
    a.t = t;
    a.Bp = Bp;
    a.gyr = last_gyr_;
    a.dq = dq_;
    a.J_b = J_b_;
    ++attached_;
    return false;
  }
  const bool completed = pending_;
  if (completed) {
    std::swap(cur_, done_);  // swaps the readings' storage too: no allocation
    done_.frontend = snapshot_of(frontend);
  }
  Keyframe& k = cur_;
  k.readings.clear();
  k.t = t;
  k.Bp = Bp;
  k.gyr = last_gyr_;
  k.acc = last_acc_;
  k.q_init = frontend.filter().attitude_at(t);
  k.q_ref.reset();
  if (q_ref) k.q_ref = *q_ref;
  k.dq_bar.setIdentity();
  k.J_b.setZero();
  k.dt = 0.0;
  k.linked = false;
  if (have_kf_) {
    k.dq_bar = dq_;
    k.J_b = J_b_;
    k.dt = t - t_kf_;
    k.linked = true;
  }
  k.frontend = FrontendSnapshot();
  k.epoch = epoch_of(frontend);
  dq_.setIdentity();
  J_b_.setZero();
  t_pre_ = t;
  t_kf_ = t;
  have_kf_ = true;
  pending_ = true;
  return completed;
}

Keyframe* KeyframeAssembler::flush(const Calibrator& frontend) {
  if (!pending_) return nullptr;
  pending_ = false;
  std::swap(cur_, done_);
  done_.frontend = snapshot_of(frontend);
  return &done_;
}

KeyframeBuilder::KeyframeBuilder(const SmootherConfig& config, bool detect_changes)
    : cal_(frontend_config(config, detect_changes)), assembler_(config) {
  config.validate();
}

UpdateStatus KeyframeBuilder::add_imu(double t, const Vec3d& gyr, const Vec3d& acc) {
  const UpdateStatus s = cal_.update_imu(t, gyr, acc);
  assembler_.imu(t, gyr, acc, s);
  return s;
}

UpdateStatus KeyframeBuilder::add_mag(double t, const Vec3d& Bp, const Eigen::Quaterniond* q_ref) {
  const UpdateStatus s = cal_.update_mag(t, Bp);
  completed_ = assembler_.mag(t, Bp, s, cal_, q_ref);
  return s;
}

}  // namespace ironcal::smoother
