// What every whole-log entry point checks first: lengths, config, units
// (calibrate.h: unit_problems, check_log).
#include "ironcal/calibrate.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ironcal/metrics.h"
#include "ironcal/residuals.h"

namespace ironcal {

std::vector<std::string> unit_problems(const SensorLog& log) {
  std::vector<double> a, m, g;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i] && log.acc[i].allFinite()) a.push_back(log.acc[i].norm());
    if (log.has_imu[i] && log.gyr[i].allFinite()) g.push_back(log.gyr[i].norm());
    if (log.has_mag[i] && log.mag[i].allFinite()) m.push_back(log.mag[i].norm());
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  std::vector<std::string> out;
  char buf[256];
  // Time: the median interval between IMU rows (any IMU runs at 1 Hz-10 kHz).
  std::vector<double> dt;
  double t_prev = NAN;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (!log.has_imu[i] || !std::isfinite(log.t[i])) continue;
    if (std::isfinite(t_prev) && log.t[i] > t_prev) dt.push_back(log.t[i] - t_prev);
    t_prev = log.t[i];
  }
  if (!dt.empty()) {
    const double md = median(dt);
    if (md < 1e-4 || md > 1.0) {
      std::snprintf(buf, sizeof buf, "median IMU interval %.3g s: outside 0.1 ms-1 s; %s", md,
                    md > 1.0 ? (md > 100.0 ? "time given in us or ns?" : "time given in ms?")
                             : "time given in s but read as ms or us?");
      out.push_back(buf);
    }
  }
  if (!a.empty()) {
    const double ma = median(a);
    if (ma > 0.5 && ma < 2.0) {
      std::snprintf(buf, sizeof buf, "accelerometer median |a| = %.3g m/s^2: looks like g (give the unit g)", ma);
      out.push_back(buf);
    } else if (ma < 2.0 || ma > 50.0) {
      std::snprintf(buf, sizeof buf, "accelerometer median |a| = %.3g m/s^2: implausible (expected ~9.8)", ma);
      out.push_back(buf);
    }
  }
  if (!m.empty()) {
    const double mm = median(m);
    if (mm < 5.0 || mm > 500.0) {
      std::snprintf(buf, sizeof buf,
                    "magnetometer median |m| = %.3g uT: outside 5-500 uT (earth field 25-65 uT); "
                    "%s", mm, mm < 5.0 ? "given in gauss (G)?" : "given in nT or mG?");
      out.push_back(buf);
    }
  }
  if (!g.empty()) {
    const double mx = *std::max_element(g.begin(), g.end());
    if (mx > 50.0) {
      std::snprintf(buf, sizeof buf, "gyro peaks at %.3g rad/s: given in deg/s?", mx);
      out.push_back(buf);
    }
  }
  return out;
}

void check_log(const SensorLog& log, const CalibrationOptions& options) {
  log.validate();
  options.config.validate();
  if (!options.unit_check) return;
  const std::vector<std::string> problems = unit_problems(log);
  if (problems.empty()) return;
  std::string msg = "likely unit mistake:";
  for (const auto& p : problems) msg += " " + p + ";";
  throw UnitError(msg + " give the units, or turn the unit check off");
}

}  // namespace ironcal
