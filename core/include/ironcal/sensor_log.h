// A time-ordered log of IMU and magnetometer samples: what every reader
// produces and every whole-log entry point takes. Each row holds an IMU
// sample, a magnetometer sample, or both, and optionally a reference
// attitude.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "ironcal/conventions.h"

namespace ironcal {

struct SensorLog {
  std::vector<double> t;                  // s
  std::vector<Vec3d> gyr, acc, mag;       // rad/s, m/s², µT (unset parts are ignored)
  std::vector<std::uint8_t> has_imu, has_mag, has_ref;
  std::vector<Eigen::Quaterniond> ref_q_es;  // reference attitude, where has_ref
  std::size_t size() const { return t.size(); }
  void reserve(std::size_t n);
  void push_back(double t, const Vec3d* gyr, const Vec3d* acc, const Vec3d* mag,
                 const Eigen::Quaterniond* ref = nullptr);
  // Throws std::invalid_argument if the column lengths disagree.
  void validate() const;
  // The rows with t0 <= t <= t1 (possibly none).
  SensorLog slice(double t0, double t1) const;
};

}  // namespace ironcal
