// Seeded, deterministic simulator of an IMU + magnetometer carried through a
// motion, with the truth needed to grade an estimator.
//
// Gyro sample k is the mean body rate over (t_{k−1}, t_k] (what the filter
// integrates), plus constant bias, bias random walk and white noise.
// Accelerometer: R_esᵀ·(a_lin + g·z_e) + noise (reads +g up at rest).
// Magnetometer at its own rate: Bp = W·R_esᵀ·m_e + V + N(0, σm²·I).
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "ironcal/conventions.h"
#include "ironcal/sensor_log.h"

namespace ironcal {

enum class Motion {
  kFigure8,    // full rotations about all axes ("figure 8"): the sphere is covered
  kPhoneCall,  // phone lifted from the hand to the ear and back: limited rotation
  kWalking,    // phone in hand: small sway at step rate, 90° turns, bobbing
  kShaking,    // fast oscillation about all axes with strong linear acceleration
  kStatic,     // not moving, tilted
  kVibration,  // tilted as kStatic, vibrating (±0.5 mm at 20-27 Hz, ~1 g peaks), rotating < 0.5°
};
const char* motion_name(Motion m);  // "figure8", "phone_call", "walking", "shaking", "static", "vibration"
// Parses motion_name(); throws std::invalid_argument listing the valid names.
Motion motion_from_name(const std::string& name);

// Li et al. 2020, Table 2, "mag-raw": the paper's estimated distortion.
Mat3d paper_table2_W();
Vec3d paper_table2_V();  // µT

struct SimConfig {
  Motion motion = Motion::kFigure8;
  double duration = 60.0;        // s of motion
  double rest_after = 0.0;       // s at rest afterwards, at the motion's last attitude
  double rest_before = 0.0;      // s at rest first, at the motion's first attitude
  // A magnet attached at attach_time (s; negative: none): the hard iron is
  // V_before_attach until then, V afterwards.
  double attach_time = -1.0;
  Vec3d V_before_attach = Vec3d::Zero();
  double imu_rate = 100.0;       // Hz (paper: 100 Hz)
  double mag_rate = 100.0;       // Hz
  double mag_delay = 0.0;        // s; the reading stamped t was taken at t − mag_delay
  double gyro_noise = 0.001;     // rad/s/√Hz white noise density (0.06 °/s/√Hz, phone-grade)
  Vec3d gyro_bias = Vec3d::Zero();  // rad/s, constant
  double gyro_bias_walk = 0.0;   // rad/s/√s, bias random walk
  double acc_noise = 0.03;       // m/s² per sample (std)
  double sigma_m = 0.83666;      // µT per axis (paper: σm² = 0.7 µT²)
  Mat3d W = paper_table2_W();    // soft iron (symmetric)
  Vec3d V = paper_table2_V();    // µT, hard iron
  double field_strength = 52.6;  // µT (paper's site)
  double dip = 0.9599;           // rad (55°), inclination below the horizon
  std::uint32_t seed = 1;
  void validate() const;         // throws std::invalid_argument
};

struct SimLog {
  std::vector<double> t_imu;
  std::vector<Vec3d> gyr, acc;
  std::vector<Eigen::Quaterniond> q_es_imu;  // truth at IMU times
  std::vector<double> t_mag;
  std::vector<Vec3d> mag;                    // raw Bp
  std::vector<Vec3d> Bc;                     // truth R_esᵀ·m_e at magnetometer times
  std::vector<Eigen::Quaterniond> q_es_mag;  // truth when each reading was taken (t − mag_delay)
  std::vector<Vec3d> gyro_bias;              // truth at IMU times
  Mat3d W;
  Vec3d V;
  Vec3d m_e;                                 // µT, earth field in ENU
};

SimLog simulate(const SimConfig& config);

// Rows of a simulated log, IMU and magnetometer samples merged by time (equal
// stamps share a row); the truth attitude becomes the reference.
SensorLog to_sensor_log(const SimLog& sim);

// True attitude R_es and linear acceleration (ENU, m/s²) of a motion at t;
// after t_stop the device rests at its attitude of t_stop.
Eigen::Quaterniond motion_attitude(Motion m, double t, double t_stop = INFINITY);
Vec3d motion_linear_acceleration(Motion m, double t, double t_stop = INFINITY);

}  // namespace ironcal
