// Improved Mahony complementary filter (Li et al. 2020, §3): gyro integration
// corrected towards the accelerometer's gravity direction with the adaptive
// gain Kp = kp_scale·exp(−2·|1 − |a|/g|) (paper eq. 7), so that samples with
// linear acceleration (|a| far from g) barely pull the attitude. Ki = 0 by
// default. Attitude q_es: sensor to earth (ENU), conventions.h.
#pragma once

#include <Eigen/Geometry>

#include "ironcal/conventions.h"
#include "ironcal/status.h"

namespace ironcal {

struct MahonyConfig {
  // rad/s per unit gravity error: Kp at |a| = g. The paper uses 1. The
  // corrections steer the attitude (q_es), not the rotation the EKF
  // propagates Bc with (MahonyState::q_gyro). Rest detection (below)
  // removes the gyro bias that a strong Kp would otherwise fight.
  double kp_scale = 0.1;
  bool adaptive_kp = true;         // false: fixed Kp = kp_scale (for comparison)
  double ki = 0.0;                 // rad/s^2 per unit error, integral gain (paper: 0)
  bool use_accelerometer = true;   // false: gyro-only integration, the paper's baseline
  int init_samples = 20;           // accelerometer samples averaged for the initial tilt
  double acc_min = 0.5 * kGravity; // m/s^2; below (free fall) or above acc_max: gyro only
  double acc_max = 3.0 * kGravity; // m/s^2
  double max_gap = 0.5;            // s; a longer IMU gap re-initialises the attitude
  // Sensor limits. A gyro component at gyro_range (clipped: the rotation is
  // larger than measured) or an accelerometer component at acc_range is
  // kSaturated: the gyro is still integrated, the accelerometer not used,
  // and a clipped gyro makes the EKF re-derive Bc at the next reading
  // (rotation_lost). The same six IMU values stuck_samples times in a row
  // are a dead sensor: kSkippedStuck, not integrated, rotation_lost too.
  double gyro_range = 34.9;        // rad/s (2000 °/s)
  double acc_range = 16.0 * kGravity;  // m/s² (16 g)
  int stuck_samples = 50;
  // Rest detection and gyro bias (beyond the paper, after VQF): while the
  // low-passed gyro stays within rest_gyro of the bias estimate and the accelerometer
  // within rest_acc of its low-pass value for rest_time, the mean gyro is the
  // bias, tracked with time constant bias_tau and subtracted. Off in
  // gyro-only mode (it needs the accelerometer). Without it a resting gyro's
  // bias (BROAD: ~0.003 rad/s) is read as rotation, and the EKF explains the
  // unchanging magnetometer by a wrong W and V.
  bool rest_bias_estimation = true;
  double rest_gyro = 0.035;        // rad/s (2°/s)
  double rest_acc = 0.3;           // m/s²
  double rest_time = 1.0;          // s
  double bias_tau = 2.0;           // s
  void validate() const;           // throws std::invalid_argument naming field and value
};

// Filter state: a copyable value, so save/restore is an assignment.
struct MahonyState {
  Eigen::Quaterniond q_es = Eigen::Quaterniond::Identity();
  Vec3d omega_corrected = Vec3d::Zero();  // rad/s, last corrected body rate
  Vec3d e_integral = Vec3d::Zero();       // ∫e dt, for Ki
  double t = 0.0;                         // s, time of the last used IMU sample
  bool initialized = false;
  int init_count = 0;                     // accelerometer samples summed so far
  Vec3d acc_sum = Vec3d::Zero();
  std::uint64_t reinit_count = 0;         // gaps that re-initialised the attitude
  std::uint64_t rotation_lost = 0;        // saturated or stuck samples: rotation not fully measured
  Vec3d last_gyr = Vec3d::Zero(), last_acc = Vec3d::Zero();  // for the stuck test
  int same_count = 0;                     // consecutive samples equal to the last
  // The rotation the gyro measured since the (re-)initialisation: gyro minus
  // the rest-estimated bias, integrated without the accelerometer's
  // corrections, and its last rate. The EKF's dR comes from it: a correction
  // moves the attitude estimate towards gravity, but the sensor did not
  // rotate by it, so the field in the sensor frame did not either.
  Eigen::Quaterniond q_gyro = Eigen::Quaterniond::Identity();
  Vec3d omega_gyro = Vec3d::Zero();       // rad/s
  Vec3d gyro_bias = Vec3d::Zero();        // rad/s, estimated at rest
  Vec3d acc_lowpass = Vec3d::Zero();      // m/s², for rest detection
  Vec3d gyro_lowpass = Vec3d::Zero();     // rad/s, for rest detection
  double rest_duration = 0.0;             // s at rest so far (0: moving)
  StatusCounts stats;                     // IMU samples by status
};

class MahonyFilter {
 public:
  explicit MahonyFilter(const MahonyConfig& config = MahonyConfig());

  // One IMU sample at time t (s). gyr (rad/s) is the mean body rate over
  // (t_prev, t]; acc (m/s^2) the specific force (+g up at rest). Never throws.
  // Returns kInitialized while the first init_samples are averaged (no
  // attitude yet), kGapReinitialized after a gap, kUsedGyroOnly when |a| is
  // outside [acc_min, acc_max] or not finite (gyro still integrated).
  UpdateStatus update(double t, const Vec3d& gyr, const Vec3d& acc);

  // Attitude at time t near the last sample, extrapolated with the last
  // corrected rate (exact at t = state().t). Used to query the attitude at
  // magnetometer epochs between IMU samples.
  Eigen::Quaterniond attitude_at(double t) const;
  // The measured rotation (MahonyState::q_gyro) at time t, extrapolated the
  // same way: what the EKF's dR is taken from (delta_R of two epochs).
  Eigen::Quaterniond rotation_at(double t) const;

  // Rotation increment between two magnetometer epochs, in the form the EKF
  // propagates with: Bc(t1) = dR · Bc(t0), dR = R(t1)^T · R(t0) (R: q_es or
  // q_gyro, sensor to a fixed frame).
  static Mat3d delta_R(const Eigen::Quaterniond& q_es_t0, const Eigen::Quaterniond& q_es_t1);

  // Gain the filter applies for an accelerometer magnitude (rad/s).
  double kp_for(double acc_norm) const;

  bool at_rest() const { return state_.rest_duration >= config_.rest_time; }
  bool initialized() const { return state_.initialized; }
  const MahonyState& state() const { return state_; }
  void set_state(const MahonyState& s) { state_ = s; }
  const MahonyConfig& config() const { return config_; }
  const StatusCounts& stats() const { return state_.stats; }

 private:
  UpdateStatus accumulate_init(double t, const Vec3d& acc);
  void track_rest(double dt, const Vec3d& gyr, const Vec3d& acc);
  bool stuck(const Vec3d& gyr, const Vec3d& acc);
  MahonyConfig config_;
  MahonyState state_;
};

}  // namespace ironcal
