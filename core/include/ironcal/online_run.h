// The online methods (ekf, gyro-ekf) one log row at a time: the loop that
// calibrate_log runs over a whole log and that a streamed log runs as its
// rows arrive — one loop, so both give the same per-row output, statuses
// and change events. It also gathers the causal figures (each reading
// calibrated with the estimate at its row) that a streamed run is judged on.
#pragma once

#include <cstdint>
#include <vector>

#include "ironcal/calibrate.h"
#include "ironcal/calibrator.h"

namespace ironcal {

// Runs beside a Calibrator on the same stream — the online pair's smoother
// worker (smoother/online.h) — seeing every sample with the Calibrator's
// status, and may replace the EKF's calibration just before a
// magnetometer reading (a hand-back). The caller invokes, per sample:
// update_imu then after_imu; before_mag, update_mag, then after_mag.
class OnlineCompanion {
 public:
  virtual ~OnlineCompanion() = default;
  virtual void after_imu(double t, const Vec3d& gyr, const Vec3d& acc, UpdateStatus s, const Calibrator& cal) = 0;
  virtual void before_mag(double t, Calibrator& cal) = 0;
  virtual void after_mag(double t, const Vec3d& Bp, UpdateStatus s, const Calibrator& cal) = 0;
  // End of the stream: the last work completes (may block) and may still
  // hand a calibration back.
  virtual void finish(Calibrator& cal) = 0;
  virtual CalibrationResult::HandBacks counts() const = 0;
};

// Appends the calibrator's change event of its last magnetometer reading
// (Calibrator::last_change) to *events unless it is already the last one;
// true if it did. Every whole-log loop over a Calibrator keeps its events so.
bool record_change(const Calibrator& cal, std::vector<ChangeEvent>* events);

class OnlineRun {
 public:
  // options.method: kEkf, kGyroEkf (without the accelerometer) or kOnline
  // (the EKF with companion, which must then be given and outlive this);
  // options.config.mag_time_offset is used as given. Throws
  // std::invalid_argument for another method or an invalid config.
  explicit OnlineRun(const CalibrationOptions& options, OnlineCompanion* companion = nullptr);

  struct Row {
    UpdateStatus imu = UpdateStatus::kAbsent, mag = UpdateStatus::kAbsent;
    bool has_cal = false;  // cal holds W⁻¹(Bp − V) with the estimate after this row
    Vec3d cal = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());  // µT
  };
  // One row: t (s), gyr (rad/s) and acc (m/s²) both or neither, mag (µT);
  // null where the row has none. Never throws.
  Row add(double t, const Vec3d* gyr, const Vec3d* acc, const Vec3d* mag);

  const Calibrator& calibrator() const { return cal_; }
  const CalibratorConfig& config() const { return cal_.config(); }
  // What the change detector did, in order (one entry per event).
  const std::vector<ChangeEvent>& change_events() const { return events_; }
  // s: where the current estimate first stood on the data (MagEkf::determined)
  // after the last re-opening; +∞ until then.
  double t_judged_from() const { return t_judged_from_; }
  // Mean NIS of the recursive updates, each capped at 25 (+∞ without any):
  // the time-offset search's score.
  double score() const { return nis_n_ ? nis_sum_ / static_cast<double>(nis_n_) : INFINITY; }

  // The end of a streamed run: the final estimate judged by the output
  // invariant (estimate_problem) on the causal figures — RMS over the
  // readings used once the estimate was determined — or the prior, not
  // usable. No quality report, do-no-harm check or time-offset search
  // (they need the whole log); the message says so.
  CalibrationResult streamed_result() const;
  // End of the stream: the companion's last work (may block).
  void finish();


 private:
  Method method_;
  Calibrator cal_;
  OnlineCompanion* companion_;
  std::vector<ChangeEvent> events_;
  double t_judged_from_ = INFINITY;
  double nis_sum_ = 0.0;
  std::uint64_t nis_n_ = 0;
  // Causal figures over the used readings once determined.
  double sum_cal_ = 0.0, sum_raw_ = 0.0, sum_norm_ = 0.0;
  std::uint64_t n_causal_ = 0;
};

}  // namespace ironcal
