#include "fuzz_targets.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <stdexcept>
#include <string>

#include "ironcal/calibrate.h"
#include "ironcal/calibrator.h"
#include "ironcal/log_csv.h"

namespace ironcal::fuzz {
namespace {

void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
    std::abort();
  }
}

// Reads doubles from the byte stream: raw 8-byte patterns (any bit pattern,
// NaN and Inf included) or, by a selector byte, "nice" values near the
// sensors' ranges, so both garbage and plausible data are explored.
struct Bytes {
  const std::uint8_t* p;
  std::size_t n;
  std::uint8_t byte() {
    if (n == 0) return 0;
    --n;
    return *p++;
  }
  double value(double scale) {
    const std::uint8_t sel = byte();
    if (sel < 64) {
      std::uint64_t bits = 0;
      for (int i = 0; i < 8; ++i) bits = (bits << 8) | byte();
      double d;
      std::memcpy(&d, &bits, sizeof d);
      return d;
    }
    const int v = static_cast<int>(byte()) - 128;
    return scale * v / 16.0;
  }
  bool done() const { return n == 0; }
};

}  // namespace

void csv_reader(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::istringstream in(text);
  SensorLog log;
  try {
    log = read_log_csv(in, "fuzz.csv");
  } catch (const std::invalid_argument&) {
    return;  // a clear error is a correct answer
  }
  log.validate();
  CalibrationOptions o;
  o.unit_check = false;  // the estimators themselves, on whatever the reader let through
  CalibrationResult r;
  try {
    r = calibrate_log(log, o);
  } catch (const std::invalid_argument&) {
    return;
  }
  std::uint64_t mag_rows = 0;
  for (std::size_t i = 0; i < log.size(); ++i) mag_rows += log.has_mag[i];
  require(r.mag_counts.total() == mag_rows, "every magnetometer row is counted");
  // The output invariant: usable or not, nothing non-finite is reported.
  require(r.W.allFinite() && r.V.allFinite() && std::isfinite(r.field_strength), "the result is finite");
  for (std::size_t i = 0; i < log.size(); ++i) {
    require(!r.has_cal[i] || r.cal[i].allFinite(), "every per-row output is finite");
  }
}

void update_api(const std::uint8_t* data, std::size_t size) {
  Bytes b{data, size};
  Calibrator cal;
  double t = 0.0;
  while (!b.done()) {
    const std::uint8_t op = b.byte();
    // Time: mostly forward by ~10 ms, sometimes backwards, equal, a gap, or raw.
    switch (op % 8) {
      case 0: t -= 0.01; break;
      case 1: break;
      case 2: t += 2.0; break;
      case 3: t = b.value(100.0); break;
      default: t += 0.01; break;
    }
    if (op & 0x80) {
      const Vec3d Bp(b.value(40.0), b.value(40.0), b.value(40.0));
      cal.update_mag(t, Bp);
    } else {
      const Vec3d gyr(b.value(1.0), b.value(1.0), b.value(1.0));
      const Vec3d acc(b.value(2.0), b.value(2.0), b.value(12.0));
      cal.update_imu(t, gyr, acc);
    }
    const EkfState& s = cal.ekf().state();
    if (s.initialized) {
      require(s.x.allFinite(), "EKF state finite");
      require(s.P.allFinite(), "EKF covariance finite");
    }
  }
}

}  // namespace ironcal::fuzz
