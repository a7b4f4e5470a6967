#include "ironcal/sensor_log.h"

#include <limits>
#include <stdexcept>
#include <string>

namespace ironcal {

void SensorLog::reserve(std::size_t n) {
  t.reserve(n);
  gyr.reserve(n);
  acc.reserve(n);
  mag.reserve(n);
  has_imu.reserve(n);
  has_mag.reserve(n);
  has_ref.reserve(n);
  ref_q_es.reserve(n);
}

void SensorLog::push_back(double t_, const Vec3d* gyr_, const Vec3d* acc_, const Vec3d* mag_,
                          const Eigen::Quaterniond* ref) {
  const Vec3d nan = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());
  t.push_back(t_);
  const bool imu = gyr_ != nullptr && acc_ != nullptr;
  has_imu.push_back(imu);
  gyr.push_back(imu ? *gyr_ : nan);
  acc.push_back(imu ? *acc_ : nan);
  has_mag.push_back(mag_ != nullptr);
  mag.push_back(mag_ ? *mag_ : nan);
  has_ref.push_back(ref != nullptr);
  ref_q_es.push_back(ref ? *ref : Eigen::Quaterniond::Identity());
}

void SensorLog::validate() const {
  const std::size_t n = t.size();
  if (gyr.size() != n || acc.size() != n || mag.size() != n || has_imu.size() != n ||
      has_mag.size() != n || has_ref.size() != n || ref_q_es.size() != n) {
    throw std::invalid_argument("SensorLog: column lengths disagree with t (" + std::to_string(n) +
                                " rows)");
  }
}

SensorLog SensorLog::slice(double t0, double t1) const {
  SensorLog out;
  for (std::size_t i = 0; i < size(); ++i) {
    if (!(t[i] >= t0 && t[i] <= t1)) continue;
    out.push_back(t[i], has_imu[i] ? &gyr[i] : nullptr, has_imu[i] ? &acc[i] : nullptr, has_mag[i] ? &mag[i] : nullptr,
                  has_ref[i] ? &ref_q_es[i] : nullptr);
  }
  return out;
}

}  // namespace ironcal
