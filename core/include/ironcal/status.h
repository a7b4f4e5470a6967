// What happened to one sample. The per-sample path never throws: it returns
// one of these and counts it (MahonyFilter::stats(), MagEkf::stats(),
// Calibrator::stats()).
#pragma once

#include <array>
#include <cstdint>

namespace ironcal {

enum class UpdateStatus : std::uint8_t {
  kUsed = 0,                   // the sample entered the estimate
  kUsedGyroOnly,               // IMU: gyro integrated, accelerometer not used (|a| implausible)
  kInitialized,                // the sample initialised the estimator
  kSkippedNonFinite,           // a NaN or Inf in the sample or its time
  kSkippedTimeNotIncreasing,   // t <= previous t of the same stream (backwards or duplicate)
  kSkippedRepeated,            // magnetometer value identical to the previous one (held, not new)
  kSkippedNotInitialized,      // magnetometer before the attitude filter is initialised
  kGapReinitialized,           // IMU: gap > max_gap; attitude re-initialised from the accelerometer
  kGatedDisturbance,           // magnetometer: innovation failed the chi-square gate
  kNumericalFailure,           // innovation covariance not positive definite; state unchanged
  kSaturated,                  // IMU: a gyro or accelerometer component at the sensor's range (clipped)
  kSkippedStuck,               // IMU: the same six values as the last stuck_samples samples (not live)
  kSkippedImplausible,         // magnetometer: calibrated magnitude outside the earth-field range, or raw > 0.1 T
  kAbsent,                     // per-row results only: the row had no reading of this sensor
};
constexpr int kNumUpdateStatus = 14;

// Stable lower-case name, used in CSV and JSON output ("used", "skipped_repeated", ...).
const char* status_name(UpdateStatus s);

// Counts of each status, indexed by the enum value.
struct StatusCounts {
  std::array<std::uint64_t, kNumUpdateStatus> n{};
  void add(UpdateStatus s) { ++n[static_cast<int>(s)]; }
  std::uint64_t operator[](UpdateStatus s) const { return n[static_cast<int>(s)]; }
  std::uint64_t total() const;
  // Samples that entered the estimate: kUsed, kUsedGyroOnly, kInitialized, kGapReinitialized, kSaturated.
  std::uint64_t used() const;
  std::uint64_t skipped() const { return total() - used(); }
};

}  // namespace ironcal
