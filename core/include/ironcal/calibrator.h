// The online pipeline: improved Mahony filter on the IMU stream, 12-state EKF
// on the magnetometer stream, joined by the rotation increment dR between
// magnetometer epochs. The two streams may have different rates; samples of
// each must arrive in time order (a late sample is skipped and counted).
#pragma once

#include <cstdint>
#include <limits>
#include <optional>

#include <Eigen/Geometry>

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

// Persistent change of W and V (a magnet attached or removed, the device
// moved into other surroundings), beyond the paper. The EKF's normalised
// innovation NIS (χ², 3 dof: mean 3) is averaged over short_tau; a change is
// declared when that mean stays above both min_nis and ratio × its long-run
// baseline (long_tau) for hold seconds. The estimate then re-opens: a fresh
// EKF (start-up window and all) with the current W, V as its prior mean and
// the prior's σ. The calibration from before the change (a snapshot taken
// before the alarm began) is kept, and its attitude-free residual
// |W⁻¹(Bp − V)| − F watched: back within quiet_sigma·σm (RMS over
// short_tau) for hold seconds means the change was transient, and that
// calibration is restored (rolled back); settle seconds after the last
// re-opening without that, the new estimate is accepted.
struct ChangeDetectionConfig {
  bool enabled = true;
  double short_tau = 0.5;   // s
  double long_tau = 30.0;   // s
  double min_nis = 15.0;
  double ratio = 5.0;
  double hold = 0.5;        // s
  double settle = 5.0;      // s after the last re-opening: accept the new estimate
  double quiet_sigma = 3.0; // rollback when the kept calibration's residual RMS < this × σm
  double nis_cap = 100.0;   // one reading's NIS counts at most this
  void validate() const;
};

// What the change detector did, with the time (s, reading's stamp).
struct ChangeEvent {
  enum class Kind { kReopened, kRolledBack, kAccepted };
  Kind kind;
  double t;
};
const char* change_event_name(ChangeEvent::Kind k);  // "reopened", "rolled_back", "accepted"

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
  const StatusCounts& mag_stats() const { return mag_stats_; }
  // Change detection: the latest event (none: kind unset), the number of each
  // kind so far, and whether the calibration from before a change is kept.
  const std::optional<ChangeEvent>& last_change() const { return last_change_; }
  std::uint64_t changes(ChangeEvent::Kind k) const { return change_counts_[static_cast<int>(k)]; }
  bool rollback_pending() const { return pending_; }

 private:
  void watch_for_change(double t, const Vec3d& Bp, UpdateStatus s, double dt);
  void record(ChangeEvent::Kind k, double t);
  CalibratorConfig config_;
  MahonyFilter filter_;
  MagEkf ekf_;
  StatusCounts mag_stats_;
  bool have_prev_ = false;       // a magnetometer epoch has entered the EKF
  Eigen::Quaterniond q_prev_;    // attitude at that epoch
  double t_prev_ = 0.0;          // its time (stamp − offset)
  MagScreen screen_;
  std::uint64_t filter_reinit_seen_ = 0;
  double correction_var_prev_ = 0.0;  // filter's correction_var at that epoch
  // Change detection state: running NIS means (recent, baseline), time in
  // alarm, snapshots of the calibration every 0.5 s (fixed ring: no
  // allocation), the one kept while a rollback is possible, and its residual.
  struct Snapshot {
    double t = -INFINITY;
    Mat3d W = Mat3d::Identity();
    Vec3d V = Vec3d::Zero();
    Eigen::Matrix<double, 9, 9> cov = Eigen::Matrix<double, 9, 9>::Zero();
    double F = 0.0;
  };
  double nis_recent_ = 3.0, nis_baseline_ = 3.0, alarm_time_ = 0.0;
  bool have_nis_ = false, pending_ = false;
  Snapshot ring_[4];
  int ring_next_ = 0;
  Snapshot kept_;
  double kept_ms_ = 0.0, kept_quiet_ = 0.0, t_reopened_ = 0.0;
  std::optional<ChangeEvent> last_change_;
  std::uint64_t change_counts_[3] = {0, 0, 0};
};

}  // namespace ironcal
