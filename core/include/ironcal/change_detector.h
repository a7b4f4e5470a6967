// Persistent change of W and V (a magnet attached or removed, the device
// moved into other surroundings), beyond the paper: watches the EKF's
// innovations after every magnetometer update and re-opens or rolls back
// the estimate. Used by the Calibrator; its state is a value.
#pragma once

#include <cmath>
#include <cstdint>
#include <optional>

#include <Eigen/Geometry>

#include "ironcal/ekf.h"

namespace ironcal {

// The EKF's normalised
// innovation NIS (χ², 3 dof: mean 3; in the start-up window too) is averaged
// over short_tau; a change is
// declared when that mean stays above both min_nis and ratio × its long-run
// baseline (long_tau) for hold seconds — unless the newest snapshot (below)
// of the calibration from before the alarm still explains the readings'
// magnitude over it (|W⁻¹(Bp − V)| − F, RMS within quiet_sigma·σm): a
// change of the iron changes magnitudes, while a magnetometer lag or an
// attitude error under fast rotation only turns the readings, which the
// NIS alone cannot tell apart. The estimate then re-opens: a fresh
// EKF (start-up window and all) with the current W, V as its prior mean and
// the prior's σ — or, if the estimate is not yet determined
// (MagEkf::determined), with the prior it had; but with the config's prior
// (w0, V0: no iron by default) where, over the alarm, that explains the
// readings' magnitude better than the calibration from before the change
// (the iron was taken away: its calibration would be the output until the
// new one is determined). The calibration from before
// the change (a snapshot of a determined estimate taken before the alarm
// began) is kept, and its attitude-free residual
// |W⁻¹(Bp − V)| − F watched: back within quiet_sigma·σm (RMS over
// short_tau) for hold seconds means the change was transient, and that
// calibration is restored (rolled back); settle seconds after the last
// re-opening without that, the new estimate is accepted.
//
// The re-opened prior's V is moved by the step the change made. The
// calibrated field from before the alarm (the output's, averaged over 0.5 s
// in the gyro's frame, whether or not the estimate was determined), carried
// to each reading by the gyro's rotation (c), is what the new prior must
// reproduce: its V0 becomes the running mean (over short_tau) of
// d = Bp − W0·c, over the alarm and then on every reading while the new
// estimate is not determined (within settle seconds) — whenever d is
// steady (spread E|d − E d|² within quiet_sigma²·σm²), as a change of hard
// iron makes it; a magnetometer lag or an attitude error under rotation, or
// the iron still moving, turns d about and leaves V0 where it is. A magnet
// attached at rest then leaves the output as good as it was before the
// magnet, not the raw reading, until the motion determines the new
// calibration; the σ of the prior stays the config's.
struct ChangeDetectionConfig {
  bool enabled = true;
  double short_tau = 0.5;   // s
  double long_tau = 30.0;   // s
  double min_nis = 15.0;
  double ratio = 5.0;
  double hold = 0.5;        // s
  double settle = 5.0;      // s after the last re-opening: accept the new estimate
  double quiet_sigma = 3.0; // no re-opening, or a rollback, while the residual RMS < this × σm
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

// Everything the detector needs to resume: a copyable value.
struct ChangeDetectorState {
  // A calibration at one time, in the EKF's output gauge.
  struct Snapshot {
    double t = -INFINITY;
    Mat3d W = Mat3d::Identity();
    Vec3d V = Vec3d::Zero();
    Eigen::Matrix<double, 9, 9> cov = Eigen::Matrix<double, 9, 9>::Zero();
    double F = 0.0;
  };
  // Running NIS means (recent, baseline), time in alarm.
  double nis_recent = 3.0, nis_baseline = 3.0, alarm_time = 0.0;
  bool have_nis = false;
  // A rollback is possible: the calibration kept from before the change,
  // its residual's running mean square and how long it has been quiet.
  bool pending = false;
  Snapshot kept;
  double kept_ms = 0.0, kept_quiet = 0.0, t_reopened = 0.0;
  // Over the current alarm: the residual's running mean square under the
  // newest snapshot and under the config's prior (which a re-opening
  // starts from).
  bool have_ms = false;
  double ms_before = 0.0, ms_bare = 0.0;
  // Snapshots every 0.5 s (a fixed ring: no allocation).
  Snapshot ring[4];
  int ring_next = 0;
  // The output's calibrated reading u turned into the frame of the gyro's
  // rotation q (q·u), averaged over kRefTau: the field as the calibration in
  // use saw it, the reading's noise averaged out. References of it every
  // 0.5 s outside alarms.
  static constexpr double kRefTau = 0.5;  // s
  bool have_field = false;
  Vec3d field = Vec3d::Zero();
  struct Reference {
    double t = -INFINITY;
    Vec3d field = Vec3d::Zero();
  };
  Reference refs[4];
  int refs_next = 0;
  // The step of the current alarm, and after a re-opening while it is
  // refined: the reference it is measured from and the running moments of
  // the reading Bp and of the reference's field carried to it, c = q⁻¹·field,
  // from which the mean and spread of d = Bp − W0·c follow for any W0 (the
  // prior is chosen at the re-opening, after the alarm).
  struct StepMoments {
    Vec3d b = Vec3d::Zero(), c = Vec3d::Zero();
    double bb = 0.0;                             // E|Bp|²
    Mat3d bc = Mat3d::Zero(), cc = Mat3d::Zero();  // E[Bp·cᵀ], E[c·cᵀ]
    void add(const Vec3d& Bp, const Vec3d& c_now, double a);  // a: the new reading's weight (1: the first)
    Vec3d mean(const Mat3d& W0) const { return b - W0 * c; }
    double spread(const Mat3d& W0) const;        // E|d − E d|² (µT²)
  };
  bool have_step = false, refining = false;
  Reference step_ref;
  StepMoments step;
  std::optional<ChangeEvent> last;  // the latest event
  std::uint64_t counts[3] = {0, 0, 0};  // events of each kind
};

class ChangeDetector {
 public:
  // sigma_m: the EKF's magnetometer noise (µT), the scale of "quiet".
  ChangeDetector(const ChangeDetectionConfig& config, double sigma_m);
  // After each magnetometer update: t (s, the reading's time), the raw
  // reading Bp (µT), the EKF's output for it before the update u
  // (MagEkf::calibrate), the update's status, the time since the previous
  // epoch dt (s) and the gyro's rotation at the reading (the attitude the
  // EKF's ΔR is taken from; nullptr where the rotation since the previous
  // reading is unknown, e.g. after a gap: the references are dropped). May
  // re-open ekf (MagEkf::reopen) or restore the kept calibration
  // (set_calibration). Never allocates.
  void watch(double t, const Vec3d& Bp, const Vec3d& u, UpdateStatus s, double dt, const Eigen::Quaterniond* q,
             MagEkf* ekf);
  const ChangeDetectorState& state() const { return state_; }
  void set_state(const ChangeDetectorState& s) { state_ = s; }

 private:
  void record(ChangeEvent::Kind k, double t);
  ChangeDetectionConfig config_;
  double sigma_m_;
  ChangeDetectorState state_;
};

}  // namespace ironcal
