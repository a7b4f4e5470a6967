// The joint problem the EKF approximates, solved with Ceres: over keyframes
// (decimated magnetometer epochs) estimate the attitude q_es,k at each, W,
// V, a constant gyro bias b, the earth field m_e and the magnetometer time
// offset δ, from
//   - the magnetometer: core's MagAttitudeResidual at the reading's time
//     (MagReadingResidual), for every used reading — readings between
//     keyframes are tied to the earlier keyframe by the preintegrated gyro —
//     under a robust loss;
//   - the gyro: preintegrated rotation between keyframes (GyroResidual);
//   - the accelerometer: gravity direction, down-weighted under linear
//     acceleration like the improved filter's Kp (GravityResidual);
//   - priors on w, V (as the EKF's), b and δ; the gauges.
// Gauges: heading — m_e has no east component (the world y axis is
// magnetic north); scale — |m_e| = field_strength if given, else det W = 1.
//
// solve_batch() solves it over a whole log; SlidingWindowSmoother keeps the
// last keyframes and marginalises the oldest into a prior (Schur complement).
// Both take initial values and screened readings from the core Calibrator
// (filter + EKF) run on the same stream.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "ironcal/calibrate.h"
#include "ironcal/calibrator.h"
#include "ironcal/soft_iron_model.h"

namespace ceres {
class Problem;
class ResidualBlock;
}  // namespace ceres

namespace ironcal::smoother {

enum class Loss { kNone, kHuber, kCauchy };

// The batch's soft-iron model (soft_iron_model.h): auto solves the full
// model, then keeps the simplest one the data support, judged on the full
// fit's covariance scaled by the residuals' long-run variance ratio; a
// reduced model is solved again, held by a stiff residual.

// The smoother's own settings: keyframes, residual weights, loss, solver,
// window. The whole-log entry (pipeline.h) takes these alone; the frontend
// and whether δ is estimated come from its own options.
struct SmootherSettings {
  // χ² gate (3 dof) for the frontend EKF when its config sets none: the
  // robust loss is non-convex, and initial values from an EKF dragged by a
  // disturbance (30 µT for 3 s on BROAD 02: V off by 4 µT) lead it into the
  // wrong minimum. 50 rejects such readings and hardly any clean one
  // (measured: 0–0.5 % of readings at 16.3 on the BROAD trials).
  std::optional<double> frontend_chi2_gate = 50.0;
  double keyframe_rate = 20.0;      // Hz; attitude states
  // Readings between keyframes: attached to the earlier keyframe through the
  // preintegrated gyro (true), or counted as decimated and left out (false:
  // √(rate ratio) larger σ, but a window solve several times faster).
  bool attach_readings = true;
  double gyro_noise = 0.001;        // rad/s/√Hz; gyro residual σθ² = n²·Δt + floor²
  double rotation_floor = 0.002;    // rad per keyframe interval: model error of the rotation
  double sigma_gravity = 0.05;      // rad, gravity direction at |a| = g
  double sigma_bias = 0.02;         // rad/s, prior σ of each gyro bias component (mean 0)
  double sigma_time_offset = 0.05;  // s, prior σ of δ around frontend.mag_time_offset
  // Readings at one attitude repeat one error: the magnetometer's slow
  // noise and the model's error there do not average out over time spent at
  // that attitude, only over attitudes covered. So a keyframe's readings
  // weigh min(1, ω̄/full_weight_rate), ω̄ its mean rotation rate since the
  // previous keyframe (a rest: ω̄ of a few mrad/s; the weight never falls
  // below 0.001), in the batch and the window alike (docs/design.md).
  // 0: every keyframe weighs 1.
  double full_weight_rate = 0.1;    // rad/s (5.7°/s)
  Loss loss = Loss::kCauchy;        // on the magnetometer residual (units of σm)
  double loss_scale = 3.0;
  int max_iterations = 100;         // batch; the window uses window_iterations
  SoftIronModel soft_iron_model = SoftIronModel::kAuto;  // batch (the window solves the full model)
  bool progress = false;            // batch: one line per iteration on stderr
  // Threads for the batch's Jacobians, solve and covariance (results do not
  // depend on it beyond rounding); 0: all cores.
  int num_threads = 0;
  // Sliding window.
  double window_length = 10.0;      // s
  int window_iterations = 5;
  // Keyframes between window solves (SlidingWindowSmoother and the online
  // pair's worker; 10: every 0.5 s at 20 Hz): each keyframe still enters,
  // and the oldest leave, as it comes; the warm-started solve covers those
  // added since the last, and the last keyframe is always solved. The solve
  // is the whole cost: every keyframe, a 3-minute log at ~6x real time;
  // every 10th, ~45x, with the final W, V within 0.01 uT of solving every
  // keyframe on the BROAD trials (the pair on trial 34: 47 s against 10 s,
  // per-row output within 0.03° on the shared and simulated logs).
  int window_solve_every = 10;
  // Seconds of keyframes the window must span (at most the window length
  // less 1.5 keyframe intervals) before its calibration replaces the
  // frontend EKF's: the SlidingWindowSmoother's output and the online
  // pair's hand-back (WindowSolver::warmed_up). The first solves, on half a
  // second of data, went 15° astray on a simulated phone call. Of the spans
  // measured (1 to 5 s), 2 s gave the best first 10 s of motion on trial 02
  // and about the same elsewhere (docs/measurements.md, "online pair").
  double warm_up = 2.0;
  // The window starts once its frontend EKF knows V (FrontendSnapshot::
  // converged), with the readings before that left out. What the EKF knew
  // of V from them enters the window as a Gaussian prior on V: the EKF's V
  // with its covariance scaled by frontend_V_prior_scale² (the EKF counts
  // its readings as independent; on the BROAD logs the √(long-run variance
  // ratio) its σ carries at the end of a log is 5.5–7.8). Without it the
  // window's first solves after warm_up rested on its few seconds of
  // keyframes alone: on simulated walking 2.6–4.2° per second against the
  // EKF's 1.2–1.3° (docs/measurements.md, "online pair"). 0: no such prior.
  double frontend_V_prior_scale = 5.0;
  // Beside warm_up: the window's σ of V, in every direction, at most this
  // fraction of the prior's on V it started with (WindowSolver::learnt_V),
  // so that its calibration stands on its own readings, not on the EKF's
  // early V under a widened σ. On a simulated phone call the first solve
  // after warm_up passed the fit test with its V 5 µT off in the one
  // direction its 2 s of readings did not show (σ ratio 0.83 there; 0.47
  // on trial 02's first). Measured for 0.4–1 (docs/measurements.md,
  // "The online pair"). 1: no such condition.
  double warm_up_V_sigma_ratio = 0.5;
  void validate() const;            // throws std::invalid_argument
};

// The settings with the frontend they run on: what the batch, the window
// and the keyframe builder take.
struct SmootherConfig : SmootherSettings {
  CalibratorConfig frontend;        // filter + EKF: screening and initial values
  bool estimate_time_offset = true; // estimate δ (else held at frontend.mag_time_offset)
  void validate() const;            // the frontend's and the settings'; throws std::invalid_argument
};

// A reading between two keyframes, tied to the earlier one by the gyro.
struct AttachedReading {
  double t = 0.0;
  Vec3d Bp = Vec3d::Zero();
  Vec3d gyr = Vec3d::Zero();
  Eigen::Quaterniond dq = Eigen::Quaterniond::Identity();  // preintegrated from the keyframe
  Mat3d J_b = Mat3d::Zero();
};

// What the frontend (the Calibrator that screened the readings) knew when a
// keyframe was completed: the window's initial values, and the calibration
// the online pair compares a window solve with.
struct FrontendSnapshot {
  // MagEkf::converged: V known to 2 µT. The window starts only then.
  bool converged = false;
  // Initial values: the EKF's W, V where converged, else its prior W0, V0.
  Mat3d W = Mat3d::Identity();
  Vec3d V = Vec3d::Zero();
  // What the EKF calibrates with (MagEkf::calibrate: the estimate where
  // determined, else the prior), in its output gauge.
  Mat3d W_out = Mat3d::Identity();
  Vec3d V_out = Vec3d::Zero();
  Vec3d gyro_bias = Vec3d::Zero();  // rad/s, the filter's
  Mat3d cov_V = Mat3d::Zero();      // µT², the EKF's covariance of V (zero before it starts)
  // Re-openings and rollbacks of the change detector so far: keyframes of
  // another epoch belong to other surroundings.
  std::uint64_t epoch = 0;
};
FrontendSnapshot snapshot_of(const Calibrator& frontend);
// The frontend's re-openings and rollbacks so far (FrontendSnapshot::epoch).
std::uint64_t epoch_of(const Calibrator& frontend);

// One keyframe: a magnetometer epoch and what the IMU says up to it.
struct Keyframe {
  // Attached readings a keyframe holds at most (storage reserved once, so
  // that building keyframes never allocates); at higher magnetometer rates
  // than kMaxAttached × keyframe_rate a keyframe starts early.
  static constexpr std::size_t kMaxAttached = 63;
  double t = 0.0;                   // s, stamp of the reading
  Vec3d Bp = Vec3d::Zero();         // µT
  Vec3d gyr = Vec3d::Zero();        // rad/s, last gyro sample at or before t
  Vec3d acc = Vec3d::Zero();        // m/s², last accelerometer sample at or before t
  Eigen::Quaterniond q_init = Eigen::Quaterniond::Identity();  // filter attitude at t
  std::optional<Eigen::Quaterniond> q_ref;  // reference attitude, if the log has one
  // Gyro preintegrated from the previous keyframe (identity for the first).
  Eigen::Quaterniond dq_bar = Eigen::Quaterniond::Identity();
  Mat3d J_b = Mat3d::Zero();
  double dt = 0.0;                  // s since the previous keyframe
  bool linked = false;              // false for the first keyframe and after an IMU gap
  std::vector<AttachedReading> readings;  // the readings up to the next keyframe
  FrontendSnapshot frontend;        // at completion (when the next keyframe started)
  // The frontend's epoch (FrontendSnapshot::epoch) at the keyframe's own
  // reading: the surroundings it was taken in. Its snapshot's may be later
  // (a change detected before the next keyframe started).
  std::uint64_t epoch = 0;
};

// Turns the samples a frontend Calibrator has screened into keyframes:
// preintegrates the gyro and groups the used readings. Fed after each of
// the frontend's updates with its status; never allocates after
// construction (two keyframes' storage, swapped).
class KeyframeAssembler {
 public:
  explicit KeyframeAssembler(const SmootherSettings& settings);
  void imu(double t, const Vec3d& gyr, const Vec3d& acc, UpdateStatus s);
  // A used reading either starts a new keyframe — then the previous one is
  // completed (completed(), until the next call) — or is attached to the
  // current one. Returns whether a keyframe was completed.
  bool mag(double t, const Vec3d& Bp, UpdateStatus s, const Calibrator& frontend,
           const Eigen::Quaterniond* q_ref = nullptr);
  // Mutable, so that a consumer may exchange its storage for other storage
  // reserved alike (SmootherWorker's queue) instead of copying it.
  Keyframe& completed() { return done_; }
  const Keyframe& completed() const { return done_; }
  // The keyframe still being filled (at the end of a stream), completed
  // now; null if there is none.
  Keyframe* flush(const Calibrator& frontend);
  std::uint64_t attached() const { return attached_; }    // used readings attached to a keyframe
  std::uint64_t decimated() const { return decimated_; }  // used readings left out (attach_readings off)

 private:
  void integrate_to(double t, const Vec3d& gyr);
  double keyframe_rate_;
  bool attach_readings_;
  bool have_kf_ = false;
  bool pending_ = false;  // cur_ holds a keyframe being filled
  double t_kf_ = 0.0;
  double t_pre_ = 0.0;  // preintegration covers up to here
  Vec3d last_gyr_ = Vec3d::Zero(), last_acc_ = Vec3d::Zero();
  Eigen::Quaterniond dq_ = Eigen::Quaterniond::Identity();
  Mat3d J_b_ = Mat3d::Zero();
  Keyframe cur_, done_;
  std::uint64_t attached_ = 0, decimated_ = 0;
};

// A frontend Calibrator and the keyframes of its stream (the batch's and
// the synchronous window's input). The frontend is config.frontend with the
// χ² gate frontend_chi2_gate where it sets none, and its change detector
// (config.frontend.change) only with detect_changes: the batch solves for
// one constant W, V over the whole log, and a frontend that re-opened would
// give it initial values of only the last part; the sliding window starts
// afresh at each new epoch instead.
class KeyframeBuilder {
 public:
  explicit KeyframeBuilder(const SmootherConfig& config, bool detect_changes = false);
  UpdateStatus add_imu(double t, const Vec3d& gyr, const Vec3d& acc);
  // The reading's status; a completed keyframe is then in completed().
  UpdateStatus add_mag(double t, const Vec3d& Bp, const Eigen::Quaterniond* q_ref = nullptr);
  const Keyframe* completed() const { return completed_ ? &assembler_.completed() : nullptr; }
  const Keyframe* flush() { return assembler_.flush(cal_); }
  const Calibrator& frontend() const { return cal_; }
  std::uint64_t attached() const { return assembler_.attached(); }
  std::uint64_t decimated() const { return assembler_.decimated(); }

 private:
  Calibrator cal_;
  KeyframeAssembler assembler_;
  bool completed_ = false;
};

struct SolverReport {
  int iterations = 0;
  double initial_cost = 0.0, final_cost = 0.0;
  double time_s = 0.0;
  bool converged = false;
  std::string message;  // Ceres's termination message
};

struct SmootherEstimate {
  bool usable = false;
  std::string message;
  Mat3d W = Mat3d::Identity();
  Vec3d V = Vec3d::Zero();
  Vec3d gyro_bias = Vec3d::Zero();  // rad/s
  double time_offset = 0.0;         // s
  bool time_offset_estimated = false;  // an unknown of the solve (else held)
  Vec3d m_e = Vec3d::Zero();        // µT, ENU with east = 0
  double field_strength = 0.0;      // µT
  Gauge gauge = Gauge::kUnitDeterminant;
  // 1-σ from the covariance (batch: ceres::Covariance; window: the
  // normal equations of the window and its prior).
  std::optional<Mat3d> sigma_W;
  std::optional<Vec3d> sigma_V, sigma_bias;
  std::optional<double> sigma_time_offset;
  std::optional<Eigen::Matrix<double, 9, 9>> cov_wV;  // [w (6), V (3)]
  // The soft-iron model solved (never kAuto), and with auto the full fit's
  // Wald χ² of W − s·I (5 dof) and of the off-diagonals (3 dof).
  SoftIronModel soft_iron_model = SoftIronModel::kFull;
  std::optional<double> chi2_anisotropy, chi2_off_diagonal;
  SolverReport solver;
  std::vector<double> t;                   // keyframe times
  std::vector<Eigen::Quaterniond> q_es;    // attitude at each keyframe
  std::size_t keyframes = 0;
};

// Whole log. Sparse Cholesky; covariance by ceres::Covariance. With
// fix_attitude_to_reference, attitudes are held at the log's reference
// (keyframes without one are dropped): the "oracle" fit of W, V, m_e.
SmootherEstimate solve_batch(const SensorLog& log, const SmootherConfig& config,
                             bool fix_attitude_to_reference = false);

// RMS (µT) of the misfit of a calibration W, V to the readings of the
// window's keyframes (and their attached readings) when the field is held
// to one constant world vector under attitudes R_j — q_kf per keyframe
// (null: the filter's, q_init), attached readings carried from their
// keyframe by the gyro: with c_j = R_j·W⁻¹(Bp_j − V) and m̂ their mean,
// e_j = Bp_j − (W·R_jᵀ·m̂ + V). Gauge-free (W·Bc is); NaN without readings.
double window_misfit(const std::deque<Keyframe>& kf, const Mat3d& W, const Vec3d& V,
                     const std::vector<Eigen::Quaterniond>* q_kf = nullptr);

// The sliding window over keyframes: each keyframe enters warm-started
// from the previous, the oldest beyond window_length are marginalised into
// a prior (Schur complement), solve() runs window_iterations. No frontend
// of its own: keyframes carry what it needs (FrontendSnapshot), so it runs
// wherever they are delivered — in the caller's thread (SlidingWindowSmoother)
// or on the online pair's worker (online.h).
class WindowSolver {
 public:
  explicit WindowSolver(const SmootherConfig& config);
  ~WindowSolver();
  WindowSolver(const WindowSolver&) = delete;
  WindowSolver& operator=(const WindowSolver&) = delete;

  // A completed keyframe. Before its frontend knew V to 2 µT (converged)
  // it is only counted (waiting()): keyframes marginalised before then
  // would fix W, V, m_e to a linearisation point tens of µT off.
  void add(const Keyframe& kf);
  void solve();  // no-op before the window started
  bool started() const;
  // The solve cadence of both runners (SlidingWindowSmoother, the online
  // pair's worker): a solve is due once config.window_solve_every keyframes
  // have entered since the last, or, at the end of the stream (last), once
  // any has.
  bool solve_due(bool last = false) const {
    return unsolved_ > 0 && (last || unsolved_ >= config_.window_solve_every);
  }
  bool has_estimate() const { return solves_ > 0; }
  long solves() const { return solves_; }
  SmootherEstimate estimate() const;  // W, V, b, δ, σ; trajectory of the window
  Mat3d W() const;                    // current values, no covariance
  Vec3d V() const;
  std::vector<Eigen::Quaterniond> attitudes() const;  // the window's, one per keyframe
  // Whether a solve of the window may replace its frontend EKF's
  // calibration: the keyframes span config.warm_up, and over their readings
  // W, V (under attitudes q) fit one constant earth field at least as well
  // as the EKF's calibration at the newest keyframe (window_misfit), each
  // with the attitudes it was estimated with: the window's own, and the
  // filter's for the EKF (the rotations its innovations use); and W, V's
  // misfits under q and under the filter's attitudes average no more than
  // the EKF's.
  bool warmed_up() const;
  // Whether a solve's covariance of [w, V] (its estimate's cov_wV) knows V
  // from the window's readings, not only from the prior on V the window
  // started with (SmootherSettings::frontend_V_prior_scale): its σ in every
  // direction at most config.warm_up_V_sigma_ratio of the prior's. True
  // when the window has no such prior. Once true it stays true, and the
  // overload without a covariance says whether it is: the window's
  // information only grows (marginalised keyframes stay in its prior).
  bool learnt_V(const Eigen::Matrix<double, 9, 9>& cov_wV);
  bool learnt_V() const { return learnt_V_; }
  bool beats_frontend(const Mat3d& W, const Vec3d& V, const std::vector<Eigen::Quaterniond>& q) const;
  const std::deque<Keyframe>& keyframes() const { return kf_; }
  std::uint64_t waiting() const { return waiting_; }
  const SolverReport& last_solve() const { return last_report_; }

 private:
  struct Impl;
  void marginalize_oldest();
  SmootherConfig config_;
  std::unique_ptr<Impl> impl_;
  std::deque<Keyframe> kf_;
  long solves_ = 0;
  int unsolved_ = 0;  // keyframes entered since the last solve
  std::uint64_t waiting_ = 0;
  bool learnt_V_ = false;
  SolverReport last_report_;
};

// The window on a stream, synchronous: a frontend (KeyframeBuilder) and a
// WindowSolver solved in the caller's thread at every keyframe. Its output
// is the window's calibration once a solve has warmed up, learnt V and
// beats the frontend's (WindowSolver::warmed_up, learnt_V, beats_frontend),
// else the frontend EKF's; the frontend is not changed by it (the online pair, online.h,
// hands the window's calibration back to an EKF by the same rule).
// When the frontend's change detector re-opens or rolls back (a new
// FrontendSnapshot::epoch), the window starts afresh: its keyframes and
// marginal prior describe the old surroundings, and carrying them across
// would fit one W, V to two. Until the new window's solves pass that rule
// the output is the frontend EKF's, which re-opened at the change.
class SlidingWindowSmoother {
 public:
  explicit SlidingWindowSmoother(const SmootherConfig& config = SmootherConfig());

  UpdateStatus update_imu(double t, const Vec3d& gyr, const Vec3d& acc);
  // A completed keyframe (one keyframe interval after it started, when its
  // attached readings are in) enters the window; every window_solve_every-th
  // re-solves it.
  UpdateStatus update_mag(double t, const Vec3d& Bp);
  // End of stream: the last keyframe enters and the window is solved.
  void finish();

  bool has_estimate() const { return window_->has_estimate(); }
  SmootherEstimate estimate() const { return window_->estimate(); }
  // W⁻¹(Bp − V) with the window's estimate, or the frontend EKF's while the
  // window's last solve does not pass the rule above (window_output()).
  Vec3d calibrate(const Vec3d& Bp) const;
  bool window_output() const { return window_out_; }
  const Calibrator& frontend() const { return builder_.frontend(); }
  const StatusCounts& mag_stats() const { return builder_.frontend().mag_stats(); }
  double last_solve_seconds() const { return window_->last_solve().time_s; }
  const SolverReport& last_solve() const { return window_->last_solve(); }
  // Readings the frontend used but the window left out (attach_readings off).
  std::uint64_t decimated() const { return builder_.decimated(); }
  std::size_t window_size() const { return window_->keyframes().size(); }
  // Keyframes of the current window that came before the frontend EKF knew
  // V to 2 µT (MagEkf::converged) and so never entered it.
  std::uint64_t keyframes_waiting() const { return window_->waiting(); }
  // Windows started afresh at a frontend change (0: one window throughout),
  // and the time of the current window's first keyframe (−∞ without one).
  std::uint64_t restarts() const { return restarts_; }
  double restarted_at() const { return restarted_at_; }

 private:
  void take(const Keyframe& kf);
  void solve();
  KeyframeBuilder builder_;
  SmootherConfig config_;
  std::unique_ptr<WindowSolver> window_;
  std::uint64_t epoch_ = 0;  // the frontend epoch of the current window's keyframes
  std::uint64_t restarts_ = 0;
  double restarted_at_ = -INFINITY;
  bool window_out_ = false;  // the last solve passed warmed_up and beats_frontend
};

// The CLI's and Python's entry: a whole log through the batch
// ("batch") or the sliding window ("smoother"), reported as a
// CalibrationResult (metrics, per-row output, do-no-harm check as for the
// core methods) plus the smoother's estimate.
struct SmootherRun {
  CalibrationResult result;
  SmootherEstimate estimate;
};
// The batch: one W, V for the whole log, unless its frontend (with the
// change detector unless config.frontend.change is off) sees the
// surroundings change, a second frontend at the time offset the whole-log
// fit solved sees it too, and the calibration of the surroundings at the
// log's end does not explain the others' readings' magnitudes; then the
// result is that calibration (t_judged_from: the readings since the last
// change, change_events), each row calibrated by its own surroundings'
// solve, and estimate is its solve (docs/design.md, "Persistent change").
SmootherRun calibrate_log_batch(const SensorLog& log, const CalibrationOptions& options,
                                const SmootherConfig& config, bool fix_attitude_to_reference = false);
SmootherRun calibrate_log_window(const SensorLog& log, const CalibrationOptions& options,
                                 const SmootherConfig& config);
// Several logs of one device, one calibration: the batch over all of them
// with one W, V, and each log its own attitudes, gyro bias, time offset and
// earth field (CalibrationResult::joint_logs; names label them). It
// determines what logs too gentle alone do not (rotations about different
// axes in different logs), and says so through the joint covariance. The
// result's per-row arrays and report cover the logs one after the other.
// Throws std::invalid_argument for fewer than two logs or a bad one (named).
SmootherRun calibrate_logs_joint(const std::vector<SensorLog>& logs, const std::vector<std::string>& names,
                                 const CalibrationOptions& options, const SmootherConfig& config);
// The logs one after the other, each shifted to start 1 s after the
// previous one ends (the rows of a joint result); *start: each log's first row.
SensorLog one_after_another(const std::vector<SensorLog>& logs, std::vector<std::size_t>* start = nullptr);

}  // namespace ironcal::smoother
