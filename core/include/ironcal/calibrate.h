// Whole-log calibration: the loop the `ironcal calibrate` command and the
// Python batch API run. Rows are time-ordered; each holds an IMU sample, a
// magnetometer sample, or both, and optionally a reference attitude.
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "ironcal/calibrator.h"
#include "ironcal/sensor_log.h"
#include "ironcal/metrics.h"
#include "ironcal/quality.h"
#include "ironcal/simulator.h"

namespace ironcal {


// kSmoother (sliding window), kBatch and kOnline (the EKF with the window
// beside it, handing its calibration back) live in ironcal::smoother.
enum class Method { kEkf, kGyroEkf, kEllipsoid, kSmoother, kBatch, kOnline };
const char* method_name(Method m);  // "ekf", "gyro-ekf", "ellipsoid", "smoother", "batch", "online"
Method method_from_name(const std::string& name);  // throws std::invalid_argument

struct CalibrationOptions {
  Method method = Method::kEkf;
  CalibratorConfig config;  // its ekf.field_strength sets the gauge of every method
  // Online methods: estimate the magnetometer's time offset by running the
  // pipeline for each candidate (s) and keeping the one with the smallest
  // mean normalised innovation (each update's NIS capped at 25, so a few
  // disturbed readings do not decide). Overrides config.mag_time_offset.
  bool estimate_time_offset = false;
  // Online methods: record W, V and their σ after every magnetometer row
  // (CalibrationResult::history).
  bool record_history = false;
  // Called now and then (every 1 % of the work) with the fraction done, for
  // a progress display on long logs; the time-offset search counts each
  // candidate's pass. Empty: not called.
  std::function<void(double)> progress;
  // Every method with an error model: scale its σ by √(long-run variance
  // ratio) of the final calibration's residuals |W⁻¹(Bp − V)| − F (metrics.h;
  // never below 1). The filters assume independent readings; real ones come
  // in runs (BROAD: ratio 10–30), and the unscaled σ was then 2–4× too small
  // (docs/design.md, "σ on real data").
  bool inflate_sigma = true;
  // Refuse logs whose values look like a unit mistake (unit_problems):
  // std::invalid_argument naming each.
  bool unit_check = true;
  std::vector<double> time_offset_candidates = {-0.005, -0.0025, 0.0,  0.0025, 0.005, 0.0075,
                                                0.01,   0.0125,  0.015, 0.0175, 0.02,  0.025};
};

struct CalibrationResult {
  Method method = Method::kEkf;
  bool usable = false;
  std::string message;         // why not usable, or which parameters the data left undetermined
  Mat3d W = Mat3d::Identity();
  Vec3d V = Vec3d::Zero();     // µT
  double field_strength = 0.0; // µT: given (gauge field_strength) or mean |Bc| (unit_determinant)
  Gauge gauge = Gauge::kUnitDeterminant;
  // 1-σ and the full 12×12 EKF covariance (state order of ekf.h); not set for
  // the ellipsoid fit, which has no error model.
  std::optional<Mat3d> sigma_W;
  std::optional<Vec3d> sigma_V;
  std::optional<StateCov> covariance;
  std::optional<CovWV> cov_wV;  // [w, V] block, every method with an error model (EKF and smoother)
  std::vector<std::string> undetermined;  // parameters whose σ stayed above half the prior's
                                          // (judged on the estimator's own σ, before inflation);
                                          // V too where the EKF is not determined() (ekf.h).
                                          // Undetermined V: not usable, the prior is returned.
  // The factor every σ above (and the covariances, squared) carries:
  // √max(1, residual_variance.ratio) with CalibrationOptions::inflate_sigma,
  // else 1; and the residuals' long-run variance ratio it came from (NaN
  // when the log had too few readings to tell: no inflation).
  double sigma_inflation = 1.0;
  VarianceRatio residual_variance;
  // Do no harm (online methods; the ellipsoid baseline stays plain): when the
  // estimate makes |Bc| less constant than the prior
  // (W0, V0) does — RMS distance to the sphere above both 1.1× and 0.1 µT
  // more than the prior's — the data do not support it (model errors the
  // covariance does not know, e.g. BROAD trial 11's translation through a
  // non-uniform field). W, V are then the prior and the estimate is kept here.
  bool fell_back_to_prior = false;
  std::optional<Mat3d> rejected_W;
  std::optional<Vec3d> rejected_V;
  double rms_prior = 0.0;      // µT, RMS distance to the sphere with the prior W0, V0
  double mag_time_offset = 0.0;  // s, used (given or estimated)
  // Whether the user gave the offset (CalibrationOptions::estimate_time_offset
  // off), and whether this result estimated it (the EKF's search, the
  // smoother's unknown). Neither: an estimate was asked for but none was
  // made (no solve), and the value is the default.
  bool mag_time_offset_given = false, mag_time_offset_estimated = false;
  std::optional<double> sigma_mag_time_offset;  // s (smoother methods)
  // Smoother methods: the estimated gyro bias and the solver's report.
  std::optional<Vec3d> gyro_bias, sigma_gyro_bias;  // rad/s
  std::optional<Vec3d> earth_field;  // µT, ENU, heading gauge: no east component
  // The soft-iron model estimated: "full" (the symmetric W) for every method
  // but the batch, which may solve "diagonal" or "scale" (W = s·I) instead
  // (smoother.h, SoftIronModel); with its auto choice, the full fit's Wald
  // χ² of W − s·I (5 dof) and of W's off-diagonals (3 dof) it chose by.
  std::string soft_iron_model = "full";
  std::optional<double> chi2_anisotropy, chi2_off_diagonal;
  struct SolverInfo {
    int iterations = 0;
    double initial_cost = 0.0, final_cost = 0.0, time_s = 0.0;
    bool converged = false;
    std::string message;
    std::size_t keyframes = 0;
  };
  std::optional<SolverInfo> solver;
  // The online pair (method online): what went between the EKF and the
  // window beside it.
  struct HandBacks {
    std::uint64_t keyframes = 0;  // keyframes sent to the window
    std::uint64_t dropped = 0;    // not sent: the worker's queue was full (their gyro link merged into the next)
    std::uint64_t waiting = 0;    // sent before the EKF knew V to 2 µT: the window had not started
    std::uint64_t solves = 0;     // window solves
    std::uint64_t warming = 0;    // solves before the window spanned warm_up or had learnt V: not offered
    std::uint64_t offered = 0;    // solves handed back (covariance computable, no worse than the EKF)
    std::uint64_t refused = 0;    // solves that fit the window's readings worse than the EKF's calibration
    std::uint64_t failed = 0;     // solves whose covariance was not computable
    std::uint64_t applied = 0;    // hand-backs the EKF took
    std::uint64_t stale = 0;      // hand-backs from before a change of the surroundings, not applied
    std::uint64_t rejected = 0;   // hand-backs the EKF refused (MagEkf::set_calibration: not positive definite)
  };
  std::optional<HandBacks> hand_backs;
  // Several logs of one device calibrated together (the batch over them,
  // smoother::calibrate_logs_joint): one W, V for all, and what each log has
  // of its own. The per-row arrays and figures above are over the logs one
  // after the other; gyro_bias, mag_time_offset and earth_field are the
  // first log's. Empty for one log.
  struct LogPart {
    std::string name;
    std::size_t rows = 0, keyframes = 0;
    Vec3d gyro_bias = Vec3d::Zero();  // rad/s
    std::optional<Vec3d> sigma_gyro_bias;
    double mag_time_offset = 0.0;     // s
    std::optional<double> sigma_mag_time_offset;
    Vec3d earth_field = Vec3d::Zero();  // µT, ENU, the log's own heading gauge
    double rms_after = 0.0;  // µT, RMS of |W⁻¹(Bp − V)| − |m_e| over the log's readings
  };
  std::vector<LogPart> joint_logs;
  // Estimated offsets: candidate (s) and its score (mean capped NIS).
  std::vector<std::pair<double, double>> time_offset_scores;
  StatusCounts mag_counts, imu_counts;
  // Online methods: what the change detector did (calibrator.h), in order.
  std::vector<ChangeEvent> change_events;
  // s: the calibrated figures, the quality report and the output invariant
  // cover the readings from here (online methods: since the final estimate
  // first stood on the data, MagEkf::determined, after the last re-opening;
  // a rest before it, or other surroundings, are not its to explain);
  // −∞: the whole log. The raw figures always cover the whole log.
  double t_judged_from = -INFINITY;
  double rms_before = 0.0;     // µT, RMS distance of raw |Bp| to field_strength
  double rms_after = 0.0;      // µT, RMS distance of |W⁻¹(Bp − V)| to field_strength
  std::optional<double> world_rms_angle_raw, world_rms_angle_after;  // rad, with a reference
  QualityReport quality;       // of the final W, V over the metric readings (quality.h)
  // Per input row: calibrated reading (online methods: with the estimate at
  // that row, causal; ellipsoid: the final estimate), and what happened.
  std::vector<Vec3d> cal;
  std::vector<std::uint8_t> has_cal;
  std::vector<UpdateStatus> mag_status, imu_status;  // kAbsent where the row had none
  // With CalibrationOptions::record_history (online methods): the estimate
  // after each row, in the result's gauge; valid where has_cal.
  struct History {
    std::vector<Vec6d> w, sigma_w;   // [W11 W22 W33 W12 W13 W23]
    std::vector<Vec3d> V, sigma_V;   // µT
  };
  std::optional<History> history;
  std::uint64_t samples_used() const { return mag_counts.used(); }
  std::uint64_t samples_skipped() const { return mag_counts.skipped(); }
};

class OnlineCompanion;  // online_run.h
// Makes the companion of one pass over a log (a new one per pass).
using CompanionFactory = std::function<std::unique_ptr<OnlineCompanion>(const CalibratorConfig&)>;

// Throws std::invalid_argument for malformed logs (lengths) or configs, and
// for the smoother methods (see ironcal/smoother/smoother.h).
// Problems of the data itself end in usable = false with a message.
// companion (method online, which needs one): runs beside the Calibrator in
// the final pass — after the time-offset search, which runs the EKF alone —
// made for the pass's config.
CalibrationResult calibrate_log(const SensorLog& log, const CalibrationOptions& options,
                                const CompanionFactory& companion = {});

// For other estimators reporting through CalibrationResult (the smoother):
// an empty result with per-row arrays sized to the log, and the common
// finish — metrics over the readings whose mag_status says they were
// distinct and valid, the do-no-harm check, the verdict — once W, V, per-row
// outputs and statuses are filled.
CalibrationResult new_result(const SensorLog& log, Method method,
                             const std::optional<double>& field_strength);
void finish_result(const SensorLog& log, const CalibrationOptions& options, CalibrationResult* r);
// An EKF's final estimate into r: W, V, σ and covariance under the output's
// soft-iron model (MagEkf::model_estimate), the model's name and, with auto,
// the χ² it was chosen by; covariance_scale as MagEkf::model_estimate.
void set_ekf_estimate(const MagEkf& ekf, double covariance_scale, CalibrationResult* r);
// Ends a result that has no estimate: usable = false, the reason as message
// and as the quality report's verdict.
void mark_not_usable(CalibrationResult* r, const std::string& why);
// A method that produced no estimate at all (a window that never started, a
// batch that never solved): the prior W0, V0 reported on the data like any
// other result (field strength, RMS, quality figures), then marked not
// usable with the reason.
void report_prior(const SensorLog& log, const CalibrationOptions& options, const std::string& why,
                  CalibrationResult* r);

// The output invariant, one rule for every method and path (whole-log,
// streamed, Python): why an estimate must not be reported as a calibration
// — W not finite, not positive definite or condition > 10; V not finite or
// beyond 0.1 T; parameters the data did not determine and no prior holds
// (unheld: their names, "" if none — V for the EKF, whose prior holds W;
// any of them for the ellipsoid fit, which has no prior); a field strength
// outside config.field_min..field_max (no earth field); an RMS residual
// | |Bc| − F | beyond 10 % of F — or "" when it may.
std::string estimate_problem(const Mat3d& W, const Vec3d& V, double field_strength, double rms_residual,
                             const std::string& unheld, const CalibratorConfig& config);

// Values that look like a unit mistake, one message each: a median IMU
// interval outside 0.1 ms–1 s (time in ms, µs or ns read as s, or the
// reverse), an accelerometer whose median magnitude is ~1 (g given as
// m/s²), a magnetometer far outside 5–500 µT (G, nT or mG given as µT), a
// gyro whose peaks exceed 50 rad/s (deg/s given as rad/s).
std::vector<std::string> unit_problems(const SensorLog& log);

// A log whose values look like a unit mistake (check_log).
class UnitError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

// What every whole-log entry point checks first (calibrate_log and the
// smoother's): lengths, config, and with options.unit_check the units.
// Throws std::invalid_argument (UnitError for the units).
void check_log(const SensorLog& log, const CalibrationOptions& options);

}  // namespace ironcal
