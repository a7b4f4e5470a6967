// Internal: the parameter blocks and residuals shared by the batch and the
// sliding window.
#pragma once

#include <array>
#include <deque>
#include <memory>
#include <vector>

#include <ceres/ceres.h>

#include "ironcal/smoother/factors.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal::smoother::detail {

// The blocks every keyframe of a log shares.
struct Globals {
  std::array<double, 3> m_e{};  // µT, ENU
  std::array<double, 6> w{};
  std::array<double, 3> V{};
  std::array<double, 3> b{};    // rad/s
  double dt = 0.0;              // s, magnetometer time offset
  // Several logs of one device solved together share one W, V: those of
  // `shared` (the first log's Globals), not this struct's own w, V.
  Globals* shared = nullptr;
  double* w_block() { return shared ? shared->w.data() : w.data(); }
  double* V_block() { return shared ? shared->V.data() : V.data(); }
  const double* w_block() const { return shared ? shared->w.data() : w.data(); }
  const double* V_block() const { return shared ? shared->V.data() : V.data(); }
};

struct KeyframeBlocks {
  std::array<double, 4> q{};    // q_es, [w x y z]
  // mag: the keyframe's reading and those attached to it (KeyframeMagCost);
  // gyro: the link to the previous keyframe.
  ceres::ResidualBlockId mag = nullptr, gravity = nullptr, gyro = nullptr;
};

// Owns what Ceres does not: the manifold and the loss, shared by all blocks,
// and how the magnetometer blocks linearise their loss (KeyframeMagCost):
// for the solve, or for the information while an InformationLinearisation
// is alive.
struct Shared {
  std::unique_ptr<ceres::Manifold> quat{new ceres::QuaternionManifold};
  std::unique_ptr<ceres::LossFunction> loss;
  RobustLinearisation linearisation = RobustLinearisation::kExactCost;
  explicit Shared(const SmootherConfig& c);
};

// The magnetometer blocks of sh give the robust cost's Gauss-Newton
// information (covariance, marginalisation) for the guard's lifetime.
class InformationLinearisation {
 public:
  explicit InformationLinearisation(Shared& sh) : sh_(sh) { sh_.linearisation = RobustLinearisation::kInformation; }
  ~InformationLinearisation() { sh_.linearisation = RobustLinearisation::kExactCost; }
  InformationLinearisation(const InformationLinearisation&) = delete;
  InformationLinearisation& operator=(const InformationLinearisation&) = delete;

 private:
  Shared& sh_;
};

ceres::Problem::Options problem_options(bool fast_removal);

// Initial globals from what the frontend knew (its estimate where V is
// known to 2 µT, else its prior) and a first attitude; returns the yaw (rad,
// about up) that puts the initial field's east component to zero.
double init_globals(const SmootherConfig& c, const FrontendSnapshot& frontend, const Keyframe& kf,
                    const Eigen::Quaterniond& q, Globals* g);

// Priors on w, V, b, δ and the gauges, added once.
void add_global_residuals(ceres::Problem& P, const SmootherConfig& c, Globals& g, bool heading_gauge,
                          bool estimate_offset);
// The same in parts, for several logs sharing W, V: the priors on w, V
// (once); a log's priors on b, δ, its heading gauge and, given a field
// strength, its |m_e| = F (per log); det W = 1 when no field strength is
// given (once). add_global_residuals is the three in this order.
void add_calibration_priors(ceres::Problem& P, const SmootherConfig& c, Globals& g);
void add_log_priors(ceres::Problem& P, const SmootherConfig& c, Globals& g, bool heading_gauge, bool estimate_offset);
void add_determinant_gauge(ceres::Problem& P, const SmootherConfig& c, Globals& g);

// The weight of a keyframe's magnetometer readings: residuals.h's
// rotation_weight of ω̄, the mean rotation rate since the previous keyframe
// (SmootherSettings::full_weight_rate); 1 for a keyframe with no gyro link.
double rotation_weight(const SmootherSettings& c, const Keyframe& kf);

// Residuals of one keyframe: magnetometer, gravity, and the gyro link to
// `prev` (when kf.linked and prev is not null).
void add_keyframe_residuals(ceres::Problem& P, const SmootherConfig& c, const Keyframe& kf,
                            KeyframeBlocks& blocks, KeyframeBlocks* prev, Globals& g, Shared& sh);

// The batch's starting attitudes: the filter's heading drifts (it has no
// magnetometer; the gyro's bias about up integrates), while the frontend's
// calibrated readings say where magnetic north is, but one by one with the
// calibration's own error and every disturbance. Per keyframe, the angle
// (rad, about up) that turns turn·q_init so that the calibrated field's
// heading, averaged over ±half_window s (weighted by its horizontal part),
// has no east component (the heading gauge). The minimum is the same; the
// start is nearer it (docs/measurements.md, "The batch with the defaults").
std::vector<double> heading_corrections(const std::vector<const Keyframe*>& kfs, const InverseModel& model,
                                        const Eigen::Quaterniond& turn, double half_window);

// Attitude of a new keyframe carried from the previous one by the
// preintegrated gyro (bias-corrected to first order).
Eigen::Quaterniond propagate(const Eigen::Quaterniond& q_prev, const Keyframe& kf, const Vec3d& b);

Eigen::Quaterniond to_quat(const std::array<double, 4>& q);
std::array<double, 4> from_quat(const Eigen::Quaterniond& q);

// Covariances of w, V, b, δ from the problem, the attitudes (kf, in
// keyframe order) marginalised; false if they could not be computed (rank
// deficiency). The order of the blocks is fixed by kf, not by Ceres
// (which keeps them by address), so the result is the same run to run.
bool global_covariance(ceres::Problem& P, Shared& sh, const std::deque<KeyframeBlocks>& kf, Globals& g,
                       bool estimate_offset, SmootherEstimate* est, int num_threads = 1);
// The same for logs sharing W, V (logs[0] owns them; the attitudes of all
// in kf): the marginal covariance of [w (6), V (3), then per log b (3),
// m_e (3)[, δ (1)]] into *C; the rows and columns of a held block (constant
// in P, e.g. the oracle's gyro bias) are NaN.
bool joint_covariance(ceres::Problem& P, Shared& sh, const std::deque<KeyframeBlocks>& kf,
                      const std::vector<Globals*>& logs, bool estimate_offset, int num_threads, Eigen::MatrixXd* C);
// σ of w, V and of log 0's b, δ from that covariance into est; each log's
// b, δ σ into *parts when given.
void sigmas_of(const Eigen::MatrixXd& C, std::size_t logs, bool estimate_offset, SmootherEstimate* est,
               std::vector<CalibrationResult::LogPart>* parts);

// SmootherConfig::num_threads: 0 means all cores.
int resolve_threads(int n);

// The residuals P stands for: its rows, a KeyframeMagCost counted as 3 per
// reading however many rows it returns (a χ² per residual is about 1).
int stacked_residuals(const ceres::Problem& P);

void fill_globals(const SmootherConfig& c, const Globals& g, SmootherEstimate* est);

// The estimate's calibration, σ, bias, time offset and solver report into a
// CalibrationResult (both smoother entry points report through it).
void copy_estimate(const SmootherEstimate& e, CalibrationResult* r);

// The common finish (core's finish_result), then the estimate's own message
// and the count of readings left out between keyframes.
void finish_smoother_result(const SensorLog& log, const CalibrationOptions& options, const SmootherEstimate& e,
                            std::uint64_t decimated, CalibrationResult* r);

}  // namespace ironcal::smoother::detail
