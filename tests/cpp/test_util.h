// Helpers shared by the GoogleTest suites.
#pragma once

#include <cmath>
#include <fstream>
#include <random>
#include <string>

#include <Eigen/Core>
#include <gmock/gmock.h>

#include "ironcal/calibrate.h"

namespace ironcal::test {

// |a − b| <= tol·max(1, |b|) elementwise-norm, printed with both matrices on failure.
MATCHER_P2(RelativelyNear, expected, tol, "") {
  const double scale = std::max(1.0, expected.norm());
  const double err = (arg - expected).norm();
  *result_listener << "error " << err << " > " << tol * scale << "\nactual\n"
                   << arg << "\nexpected\n"
                   << expected;
  return err <= tol * scale;
}

inline std::string test_data(const std::string& name) { return std::string(IRONCAL_TEST_DATA) + "/" + name; }
inline std::string shared_data(const std::string& name) {
  return std::string(IRONCAL_SHARED_DATA) + "/" + name;
}
inline bool exists(const std::string& path) { return std::ifstream(path).good(); }

// Bp = W·m + V on every magnetometer row (the test's known distortion).
inline SensorLog distort(SensorLog log, const Mat3d& W, const Vec3d& V) {
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i]) log.mag[i] = W * log.mag[i] + V;
  }
  return log;
}

inline SensorLog slice(const SensorLog& log, double t0, double t1) {
  SensorLog out;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.t[i] < t0 || log.t[i] > t1) continue;
    out.push_back(log.t[i], log.has_imu[i] ? &log.gyr[i] : nullptr,
                  log.has_imu[i] ? &log.acc[i] : nullptr, log.has_mag[i] ? &log.mag[i] : nullptr,
                  log.has_ref[i] ? &log.ref_q_es[i] : nullptr);
  }
  return out;
}

}  // namespace ironcal::test
