// 12-state EKF for magnetometer calibration (Li et al. 2020, §4).
//
// State x = [Bc (3, µT), W11 W22 W33 W12 W13 W23 (6), V (3, µT)] (paper eq. 11).
// Predict (eq. 12):  Bc ← dR·Bc; W, V constant up to a slow random walk
//                     (EkfConfig::w_random_walk, V_random_walk; unset: the paper's constant W, V).
// Update (eq. 15):   Bp = W·Bc + V + n, n ~ N(0, σm²·I); H = [W, J_Bp_w, I]
//                    (eq. 14, 16) from mag_jacobians(); P ← P − K·S·Kᵀ (the
//                    Joseph form's value for the optimal gain, at a ninth of
//                    its cost; the NumPy reference keeps Joseph), computed as
//                    P − M·Mᵀ with M = P·Hᵀ·L⁻ᵀ, S = L·Lᵀ: P stays exactly
//                    symmetric.
//
// Process noise. The paper's eq. (13) is ad hoc; here it is derived from the
// uncertainty δθ of the rotation increment, Bc ← Exp(δθ)·dR·Bc, so
// Q_Bc = [Bc]× Σθ [Bc]×ᵀ = σθ²·(|Bc|²·I − Bc·Bcᵀ), with
//   σθ² = (gyro_noise² + attitude_noise²)·Δt + (rotation_scale_noise·|dθ|)²
//         + Σ(|correction|·dt)²
// (angle random walk of the gyro, other attitude error, errors proportional
// to the rotation itself — scale, misalignment, timing — and the rotation the
// complementary filter added from the accelerometer, which is wrong under
// linear acceleration; the Calibrator passes the last term to predict()).
//
// Start-up. A plain EKF started with V tens of µT off linearises its first
// updates at a Bc that is just as far off, and keeps the wrong W information
// for good (measured: V off by 10–40 µT after a minute of "phone call"
// motion; divergence on BROAD trial 34 when motion starts after a rest).
// So the first epochs are solved jointly — a Gauss-Newton MAP on the same
// residual with the same prior, re-solved every init_solve_every epochs —
// until every σ of V is below init_sigma_V (the state is then close enough
// to linearise) or init_window seconds (600) have passed; the recursion starts
// from that solution and its covariance. During the window, outputs come
// from the latest solve.
// The window holds the filter's rotations C_k as exact, but they are not:
// the gyro's noise and the filter's corrections (a filter converging from
// its first tilt turns by a degree while the sensor lies still) accumulate
// the same σθ² the recursion adds as process noise. So each epoch's weight
// decays as exp(−σθ²(since the epoch) / (σm/F)²) (F = 50 µT, mid-range of
// the earth's field, whatever the gauge): an epoch counts fully
// while its rotation to the newest is known to better than the measurement
// noise, and fades once it is not (at rest, after ~4 s with the defaults).
// Without the decay, a board at rest for 45 s (BROAD 34) had V pulled
// 100 µT off by a 0.8° rotation that never happened, with σ 15 µT.
//
// Gauge. W·Bc = (W/s)·(s·Bc): the scale is not observable. Internally it is
// held by the W prior (no measurement moves it); every output — W(), Bc(),
// P(), calibrate() — is expressed in the gauge, with the covariance mapped
// through the Jacobian of the rescaling (its null direction is the scale):
//   Gauge::kFieldStrength    s such that |Bc| = field_strength (option set);
//   Gauge::kUnitDeterminant  s such that det W = 1 (default).
// A pseudo-measurement of the gauge at each update was tried first: applied
// repeatedly it biased V by up to 4 µT (20σ) on simulated walking motion.
// V is the same in every gauge.
#pragma once

#include <limits>
#include <optional>

#include <Eigen/Core>
#include <Eigen/LU>

#include "ironcal/conventions.h"
#include "ironcal/soft_iron_model.h"
#include "ironcal/residuals.h"
#include "ironcal/status.h"

namespace ironcal {

using StateVec = Eigen::Matrix<double, kStateDim, 1>;
using StateCov = Eigen::Matrix<double, kStateDim, kStateDim>;

enum class Gauge { kFieldStrength, kUnitDeterminant };
const char* gauge_name(Gauge g);  // "field_strength" or "unit_determinant"

struct EkfConfig {
  double sigma_m = 0.83666;           // µT, magnetometer noise std (paper: σm² = 0.7 µT²)
  double gyro_noise = 0.001;          // rad/s/√Hz, gyro angle random walk (phone-grade MEMS)
  double attitude_noise = 0.01;       // rad/√s, error of the filter's corrections
  double rotation_scale_noise = 0.01; // relative error of the rotation angle |dθ|
  std::optional<double> field_strength;  // µT; set: gauge |Bc| = F, else det W = 1
  Vec6d w0 = (Vec6d() << 1, 1, 1, 0, 0, 0).finished();  // initial W (identity)
  Vec3d V0 = Vec3d::Zero();           // µT, initial hard iron
  double sigma_w0_diag = 0.2;         // initial σ of W11, W22, W33
  double sigma_w0_offdiag = 0.1;      // initial σ of W12, W13, W23
  double sigma_V0 = 100.0;            // µT, initial σ of each V component
  // Random walk of W and V (process noise on their rows; unset: constant,
  // the paper's model). With W, V constant P only shrinks, as 1/t, while
  // the estimate keeps an error the model does not know of (the filter's
  // attitude errors, iron that does drift): on a 24-hour simulated run
  // (tools/soak.cc) V stood at 3.8σ after a day, 63 % of the once-a-second
  // checks within 3σ. With these defaults σ stays at the estimate's error
  // (99.8 % within 3σ, |V − V_true| 0.003–0.007 µT), and on the 3-minute
  // BROAD trials σ_V is within 0.5 % and V within 0.003 µT of constant's.
  // W's walk keeps V's σ open too (they are correlated): V's 1e-3 gave the
  // same fraction with |V − V_true| three times larger.
  std::optional<double> w_random_walk = 1e-5;  // 1/√s
  std::optional<double> V_random_walk = 1e-4;  // µT/√s
  std::optional<double> chi2_gate;    // set: reject updates whose NIS (3 dof) exceeds it
  // rad/s; a reading weighs rotation_weight(ω̄, full_weight_rate)
  // (residuals.h): its variance is σm²/weight, ω̄ the mean rotation rate over
  // the last kRateTimeConstant, as the smoother weighs a keyframe. A rest
  // then counts as about one attitude, not as its duration. 0: every
  // reading weighs 1 (the paper's EKF).
  double full_weight_rate = 0.1;
  // s, longest start-up window; unset: plain EKF. Long by default: the
  // window's decay makes its length harmless, while a recursion started
  // before V is determined (at rest) gains spurious information — the
  // EKF's Jacobians, taken at a wandering estimate, make the unobservable
  // trade between V and W·Bc look observable (simulated 90 s rest: V 23 µT
  // off with σ 2.4 µT when the window closed after 60 s).
  std::optional<double> init_window = 600.0;
  int init_solve_every = 20;          // epochs between window solves
  double init_sigma_V = 2.0;          // µT; the window closes once every σ of V is below
  // The soft-iron model of the output (calibrate(), model_estimate()): the
  // state always carries the full W; auto gives the estimate conditioned on
  // the simplest model its covariance supports (soft_iron_model.h), chosen
  // again every kOutputModelEvery recursive updates and at a hand-back
  // (set_calibration); kFull: the state's own. Within an epoch auto never
  // goes back to fewer parameters than it has chosen once: the information
  // in W, once gained, is lost only as slowly as W's random walk, and a
  // Wald statistic near its threshold would flip the output between
  // models, as would a hand-back's covariance, wider than the EKF's,
  // taking back what the EKF's readings had shown (simulated phone call, seed 2: full → diagonal at the first
  // hand-back, the output 0.3–0.6° worse per row for the next 8 s).
  SoftIronModel soft_iron_model = SoftIronModel::kAuto;
  Gauge gauge() const {
    return field_strength ? Gauge::kFieldStrength : Gauge::kUnitDeterminant;
  }
  void validate() const;              // throws std::invalid_argument naming field and value
  // The W of parameters w (e.g. w0) in the output's gauge: as it is with a
  // field strength, else scaled to det W = 1.
  Mat3d output_W(const Vec6d& w) const;
};

// Filter state: a copyable value (save/restore = assignment). x and P are in
// the internal scale (see Gauge above); use MagEkf's accessors for outputs.
// The start-up window (MagEkf, init_window): the epochs since the EKF
// started, summarised in a fixed-size moment matrix, and its last solution.
struct EkfInitWindow {
  static constexpr double kBpScale = 100.0;  // µT; keeps Z's entries of similar size
  Eigen::Matrix<double, 13, 13> Z = Eigen::Matrix<double, 13, 13>::Zero();  // Σ z zᵀ (lower)
  Mat3d C_now = Mat3d::Identity();  // rotation from the first epoch: Bc_k = C_k·Bc_0
  double var_pending = 0.0;         // rad², rotation noise since the last epoch was added
  // Σ of the epochs' weights and Σ weight·(rotation variance since the
  // epoch): their ratio is the rotation variance between the weighted
  // epochs and now, which Bc at the latest epoch inherits.
  double weight_sum = 0.0, weighted_var = 0.0;
  double duration = 0.0;            // s
  long n = 0;                       // epochs
  StateVec theta = StateVec::Zero();  // last solution, at the first epoch
  // Adds an epoch of the given weight (EkfConfig::full_weight_rate); older
  // ones are down-weighted by exp(−var_pending / var_ref).
  void add(const Vec3d& Bp, double var_ref, double weight = 1.0);
  double var_theta() const { return weight_sum > 0.0 ? weighted_var / weight_sum : 0.0; }
  // rad: RMS angle of the weighted epochs' rotations C_k about their mean
  // (from Z's moments; |C_k − C̄|²_F ≈ 2θ² for small angles).
  double rotation_spread() const;
};

// Everything the EKF needs to resume at any sample — the start-up window,
// the prior in use (a re-opening replaces it) and the counters included: a
// copyable value, so save/restore is an assignment.
struct EkfState {
  StateVec x = StateVec::Zero();
  StateCov P = StateCov::Zero();
  bool initialized = false;
  bool reopen_Bc = false;       // next update re-initialises Bc from the measurement
  bool in_init_window = false;  // collecting the start-up window
  // Normalised innovation squared of the last update (against σm²); in the
  // start-up window, against the latest solve (NaN where not computable).
  double last_nis = 0.0;
  // rad/s: the rotation rate, averaged over kRateTimeConstant (predict());
  // it weighs the next reading (EkfConfig::full_weight_rate).
  Vec3d rate = Vec3d::Zero();
  // Mean of |W⁻¹(Bp − V)| / |Bc| over the recent recursive updates (the
  // last ~3000) and their number: the |Bc| = F gauge's scale (a ratio, so
  // that the drift of the internal scale does not enter).
  double field_mean = 0.0;
  long field_n = 0;
  EkfInitWindow window;  // while in_init_window
  Vec6d w0 = Vec6d::Zero();  // the prior mean of w and V: config's, or a re-opening's
  Vec3d V0 = Vec3d::Zero();  // µT
  StatusCounts stats;        // updates by status
  // The output's soft-iron model (EkfConfig::soft_iron_model) and, when it
  // is not the full one, the internal w, V conditioned on it; updates since
  // it was chosen.
  SoftIronModel out_model = SoftIronModel::kFull;
  Vec6d out_w = Vec6d::Zero();
  Vec3d out_V = Vec3d::Zero();
  int out_age = 0;
  // The fewest parameters an auto choice may give from here: the most it
  // has chosen since the EKF (re)started (EkfConfig::soft_iron_model).
  SoftIronModel out_least = SoftIronModel::kScale;
};

// The estimate expressed in a gauge.
struct GaugedEstimate {
  StateVec x;   // [Bc, w, V] with the gauge applied
  StateCov P;   // its covariance
  double scale; // s: x.Bc = s·Bc_internal, x.w = w_internal / s
};
// Rescales x (internal) into the gauge of `config`, mapping P through the
// Jacobian of the rescaling. Exposed for tests. field_norm (|Bc| = F gauge):
// the internal field magnitude to scale to F; NaN: |Bc| itself. MagEkf
// passes the readings' recent mean |W⁻¹(Bp − V)|: the EKF's additive
// updates lengthen Bc a little with every tangential correction, and the
// last epoch's |Bc| ran 0.3 % long over 10 simulated minutes.
GaugedEstimate apply_gauge(const StateVec& x, const StateCov& P, const EkfConfig& config,
                           double field_norm = std::numeric_limits<double>::quiet_NaN());

// A calibration for MagEkf::set_calibration, checked, with everything that
// depends on it alone derived: the work a worker thread can do, so that the
// real-time thread only installs it (MagEkf::prepare_calibration).
struct PreparedCalibration {
  bool ok = false;  // finite, W invertible, the covariance positive definite
  Vec6d w = Vec6d::Zero();
  Vec3d V = Vec3d::Zero();
  Eigen::FullPivLU<Mat3d> lu;  // of W
  Eigen::Matrix<double, 9, 9> cov = Eigen::Matrix<double, 9, 9>::Identity();  // symmetric
  // The output's soft-iron model on this calibration (EkfState::out_*),
  // and, when that is the scale model, the diagonal one's for an EKF whose
  // output may no longer drop below diagonal (EkfState::out_least).
  SoftIronModel out_model = SoftIronModel::kFull;
  Vec6d out_w = Vec6d::Zero();
  Vec3d out_V = Vec3d::Zero();
  SoftIronModel chosen = SoftIronModel::kFull;  // out_model, unless its constraint's covariance is singular
  SoftIronModel diag_model = SoftIronModel::kFull;  // kDiagonal, or kFull if W's off-diagonals' covariance is singular
  Vec6d diag_w = Vec6d::Zero();
  Vec3d diag_V = Vec3d::Zero();
};

// µT; a raw reading with a component beyond this (0.1 T, twenty times a
// magnetometer's usual range) is garbage or in the wrong unit: the EKF
// refuses it (kSkippedImplausible) rather than let it overflow the state.
constexpr double kMaxRawField = 1e5;

class MagEkf {
 public:
  explicit MagEkf(const EkfConfig& config = EkfConfig());

  // Prediction with the rotation increment dR (Bc_k = dR·Bc_{k−1}) over dt s.
  // extra_var_theta (rad²) adds to σθ²: a caller's own uncertainty of dR
  // over the interval beyond the EKF's rotation noise.
  // No-op before the first update. Non-finite input: state kept, returns false.
  bool predict(const Mat3d& dR, double dt, double extra_var_theta = 0.0);

  // Magnetometer update with a raw reading Bp (µT). The first call
  // initialises: W = w0, V = V0, Bc = W⁻¹(Bp − V) with the prior covariance
  // propagated (Bc is correlated with W and V through this reading); the
  // following init_window − 1 readings are solved jointly with it.
  // Never throws, never allocates.
  UpdateStatus update(const Vec3d& Bp);

  // Replaces W and V — given in this EKF's output gauge, e.g. refined by
  // the smoother — and their covariance (9×9, order [w (6), V (3)]). Bc is
  // re-derived so that the predicted reading W·Bc + V is unchanged; its
  // cross-covariance with W and V is reset. Ends the start-up window.
  // Returns false (state unchanged) before the first update or on
  // non-finite or non-positive-definite input.
  bool set_calibration(const Mat3d& W, const Vec3d& V, const Eigen::Matrix<double, 9, 9>& cov_wV);
  // The same in two halves: prepare_calibration (any thread; a function of
  // its arguments and the config alone) checks the input and derives what
  // does not depend on the state — W's factorisation, the output's model —
  // and set_calibration(prepared) installs it (a few writes and a 3×3
  // solve; never allocates).
  // ok false: the input would be refused. set_calibration(W, V, cov) is
  // their composition, bit for bit.
  static PreparedCalibration prepare_calibration(const EkfConfig& config, const Mat3d& W, const Vec3d& V,
                                                 const Eigen::Matrix<double, 9, 9>& cov_wV);
  bool set_calibration(const PreparedCalibration& c);

  // Before the estimate stands on its data (not initialised, or in the
  // start-up window and not determined()): replaces the prior mean of V —
  // the window's and the output's — keeping its σ; e.g. moved by the step a
  // change of the iron made (ChangeDetector). Returns false otherwise.
  bool move_prior_V(const Vec3d& V0);
  // Forget Bc (after an attitude gap): the next update re-derives it from W, V.
  void reopen_Bc() { state_.reopen_Bc = true; }
  // Start afresh (start-up window and all) with the prior mean w0, V0 — the
  // config's σ — e.g. after a change of the surroundings. Counters are kept.
  void reopen(const Vec6d& w0, const Vec3d& V0);

  // Gauged outputs (see Gauge above).
  GaugedEstimate estimate() const { return apply_gauge(state_.x, state_.P, config_, field_norm()); }
  // The gauged estimate under the output's soft-iron model (the config's,
  // or with auto the one chosen on this estimate — *choice says which and
  // by what χ²): estimate() conditioned on the model's constraint.
  // covariance_scale multiplies P for the choice alone: a whole-log run
  // passes the residuals' long-run variance ratio (correlated readings carry
  // less news than the filter counts); the per-reading output uses 1.
  GaugedEstimate model_estimate(SoftIronModelChoice* choice = nullptr, double covariance_scale = 1.0) const;
  // s: the averaging time of the rotation rate that weighs a reading — the
  // smoother's keyframe interval at its default 20 Hz, so that both weigh
  // the same motion alike.
  static constexpr double kRateTimeConstant = 0.05;
  // The weight the next reading gets (EkfConfig::full_weight_rate).
  double reading_weight() const { return rotation_weight(state_.rate.norm(), config_.full_weight_rate); }
  // Recursive updates between choices of the output's model.
  static constexpr int kOutputModelEvery = 25;
  // Whether the estimate stands on the data rather than on the prior: its
  // largest σ of V is below init_sigma_V, or below a third of the distance
  // of V from the prior mean V0 (the prior is then off by more than 3σ)
  // while the start-up window holds rotation well beyond its own noise (an
  // RMS spread of 10·σm/50 µT, ~10°). Not so at rest, in pure translation
  // or early in the window, where V can wander tens of µT: the window
  // holds rotations within ~1° as exact, and at rest those are the
  // filter's noise (a simulated rest: V 3σ off for 6 s of 90).
  bool determined() const;
  // Whether V is known to init_sigma_V (the start-up window's closing test):
  // close enough to linearise at, e.g. as a solver's starting point.
  bool converged() const;
  // The calibrated reading (µT, |result| ≈ field strength): W⁻¹(Bp − V)
  // with the estimate where determined(), else with the prior W0, V0 (in
  // the output gauge), so that an undetermined estimate never makes the
  // output worse than the raw reading. Under the output's soft-iron model
  // (EkfConfig::soft_iron_model).
  Vec3d calibrate(const Vec3d& Bp) const;
  // The prior mean in use, W0 in the output gauge (det W0 = 1 without a
  // field strength) and V0 (µT).
  const Mat3d& W0() const { return W0_; }
  const Vec3d& V0() const { return state_.V0; }
  // W0⁻¹(Bp − V0) with the config's own prior (in the output gauge), which
  // a re-opening may replace in the state but not here.
  const InverseModel& config_prior() const { return config_prior_; }
  Mat3d W() const;
  Vec3d V() const { return state_.x.segment<3>(kIdxV); }
  Vec3d Bc() const;
  StateCov P() const { return estimate().P; }
  Mat3d sigma_W() const;  // 1-σ of each element of W
  Vec3d sigma_V() const;  // 1-σ of each component of V (µT)

  bool initialized() const { return state_.initialized; }
  const EkfState& state() const { return state_; }
  // Any state this EKF's config produced, at any sample (in the start-up
  // window too): the run continues exactly as from where it was saved.
  void set_state(const EkfState& s);
  const EkfConfig& config() const { return config_; }
  const StatusCounts& stats() const { return state_.stats; }

 private:
  void initialize_from(const Vec3d& Bp, bool keep_wV);
  bool solve_init_window();
  double window_var_ref() const;  // rad², (σm/F)²: the window's decay scale
  double field_norm() const;      // the F gauge's internal field magnitude (see apply_gauge)
  double rotation_variance(double angle2, double dt) const;  // σθ² of a rotation by √angle2 rad over dt s
  double scale() const;
  void choose_output_model();

  // Start-up window: fixed size, whatever its length (see solve_init_window).
  EkfConfig config_;
  void set_prior(const Vec6d& w0, const Vec3d& V0);
  // Derived from state_.w0, V0 (set_prior).
  Mat3d W0_;            // the prior W0 in the output gauge
  InverseModel prior_;         // W0⁻¹(Bp − V0)
  InverseModel config_prior_;  // the same with the config's w0, V0
  EkfState state_;
};

}  // namespace ironcal
