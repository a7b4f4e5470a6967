// The online pipeline: improved Mahony filter on the IMU stream, 12-state EKF
// on the magnetometer stream, joined by the rotation increment dR between
// magnetometer epochs. The two streams may have different rates; samples of
// each must arrive in time order (a late sample is skipped and counted).
#pragma once

#include <cstdint>
#include <limits>
#include <optional>

#include <Eigen/Geometry>

#include "ironcal/change_detector.h"
#include "ironcal/ekf.h"
#include "ironcal/mahony.h"

namespace ironcal {

// Screens a magnetometer stream before it reaches an estimator: non-finite
// values, stamps that do not increase, and held (bit-identical) repeats.
// Returns kUsed for a reading that should be used. Shared by the EKF pipeline
// and the offline methods so that every method sees the same samples.
class MagScreen {
 public:
  explicit MagScreen(bool skip_repeated = true) : skip_repeated_(skip_repeated) {}
  UpdateStatus screen(double t, const Vec3d& Bp);

 private:
  bool skip_repeated_;
  bool have_stamp_ = false;
  double t_last_ = 0.0;
  Vec3d Bp_last_ = Vec3d::Constant(std::numeric_limits<double>::quiet_NaN());
};

struct CalibratorConfig {
  MahonyConfig filter;
  EkfConfig ekf;
  // s; the magnetometer reading stamped t was taken at t − mag_time_offset
  // (BROAD's magnetometer lags the gyro by a few ms).
  double mag_time_offset = 0.0;
  // A value bit-identical to the previous one is a held sample, not a new
  // measurement (a third of BROAD's rows): skipped as kSkippedRepeated.
  bool skip_repeated_mag = true;
  // s; magnetometer epochs further apart re-open Bc (the rotation between
  // them is too uncertain to carry Bc across).
  double max_mag_gap = 1.0;
  ChangeDetectionConfig change;
  // µT; once the EKF has settled (past its start-up window, σ of V < 2 µT), a reading whose calibrated
  // magnitude |W⁻¹(Bp − V)| falls outside this range is no earth field (a
  // magnet next to the sensor, wrong units): it is not used
  // (kSkippedImplausible, counted) but still counts as evidence of a change.
  double field_min = 15.0, field_max = 80.0;
  void validate() const;
};

// Everything the Calibrator needs to resume at any sample: a copyable value.
struct CalibratorState {
  MahonyState filter;
  EkfState ekf;
  ChangeDetectorState change;
  // The Calibrator's own: the magnetometer stream between epochs.
  struct Stream {
    MagScreen screen;
    StatusCounts mag_stats;        // magnetometer samples by status
    bool have_prev = false;        // a magnetometer epoch has entered the EKF
    Eigen::Quaterniond q_prev = Eigen::Quaterniond::Identity();  // measured rotation at that epoch
    double t_prev = 0.0;           // its time (stamp − offset)
    std::uint64_t filter_reinit_seen = 0;
  } stream;
};

class Calibrator {
 public:
  explicit Calibrator(const CalibratorConfig& config = CalibratorConfig());

  UpdateStatus update_imu(double t, const Vec3d& gyr, const Vec3d& acc);
  // Bp: raw magnetometer reading (µT) stamped t (s). Never throws or allocates.
  UpdateStatus update_mag(double t, const Vec3d& Bp);

  const MahonyFilter& filter() const { return filter_; }
  const MagEkf& ekf() const { return ekf_; }
  MagEkf& ekf() { return ekf_; }
  const CalibratorConfig& config() const { return config_; }
  // Magnetometer samples by status (the filter and EKF keep their own counts).
  const StatusCounts& mag_stats() const { return s_.mag_stats; }
  // Change detection: the latest event (none: kind unset), the number of each
  // kind so far, and whether the calibration from before a change is kept.
  const std::optional<ChangeEvent>& last_change() const { return change_.state().last; }
  std::uint64_t changes(ChangeEvent::Kind k) const { return change_.state().counts[static_cast<int>(k)]; }
  bool rollback_pending() const { return change_.state().pending; }
  // Save and restore at any sample (start-up window, pending rollback and
  // counters included), for a Calibrator of the same config.
  CalibratorState state() const;
  void set_state(const CalibratorState& s);

 private:
  CalibratorConfig config_;
  MahonyFilter filter_;
  MagEkf ekf_;
  ChangeDetector change_;
  CalibratorState::Stream s_;
};

}  // namespace ironcal
