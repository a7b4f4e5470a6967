// A quality report for a finished calibration: how well the model explains
// the data, how much of the sphere of directions the log covered, what the
// covariance predicts for heading, and a verdict with its reasons.
#pragma once

#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "ironcal/conventions.h"

namespace ironcal {

// Covariance of [W11 W22 W33 W12 W13 W23, V_x V_y V_z] in the result's gauge.
using CovWV = Eigen::Matrix<double, 9, 9>;

struct QualityReport {
  std::size_t n = 0;               // readings assessed (distinct, finite)
  double rms_residual = 0.0;       // µT, RMS of |Bc| − F
  double rms_residual_pct = 0.0;   // the same in % of F
  double norm_std = 0.0;           // µT, standard deviation of |Bc|
  double norm_p05 = 0.0, norm_p95 = 0.0;  // µT, 5th and 95th percentile of |Bc|
  // Dip of Bc below the horizontal, over the quasi-static readings (|a|
  // within 2 % of g and |ω| below 0.1 rad/s: the accelerometer gives "up");
  // NaN when there are none.
  std::size_t n_static = 0;
  double dip_mean = std::numeric_limits<double>::quiet_NaN();  // rad
  double dip_std = std::numeric_limits<double>::quiet_NaN();   // rad
  // Fraction of 100 near-equal-area cells (a Fibonacci sphere) of the unit
  // sphere of calibrated directions that hold at least one reading.
  double coverage = 0.0;
  // Eigenvalues (ascending) of the covariance of the unit directions and the
  // eigenvector of the smallest: near-zero smallest means the readings lie on
  // one circle, i.e. the device turned about that axis only.
  Vec3d direction_spread = Vec3d::Zero();
  Vec3d least_spread_axis = Vec3d::UnitZ();
  // 1-σ heading error predicted from the covariance of W and V, at the
  // attitudes of the log's readings with |a| within 5 % of g (the
  // accelerometer gives their tilt), RMS and worst; unset without a
  // covariance or without such readings.
  std::optional<double> heading_sigma_rms, heading_sigma_max;  // rad
  // "good", "limited" (usable, with reasons) or "not usable"; set by
  // finish_result, which adds the estimator's own reasons (undetermined
  // parameters, prior kept) to the geometric ones found here.
  std::string verdict;
  std::vector<std::string> reasons;
};

// Thresholds behind the reasons; see the README's quality section.
struct QualityThresholds {
  double residual_pct = 2.0;      // RMS residual above this % of F
  double coverage = 0.25;         // fraction of cells below this
  double single_axis_ratio = 0.02;  // smallest / largest direction spread below this
  double min_spread = 0.003;      // largest direction spread below this: hardly any rotation
  double heading_deg = 1.0;       // predicted RMS heading error above this
  double dip_std_deg = 3.0;       // dip spread above this
};

// The spread of unit directions, each with a weight: the eigenvalues
// (ascending) and eigenvectors of their weighted covariance. The quality
// report measures rotation with it, and the batch checks its keyframes with
// it before a solve.
class DirectionScatter {
 public:
  void add(const Vec3d& d, double weight = 1.0) {
    sw_ += weight;
    s1_ += weight * d;
    s2_ += weight * d * d.transpose();
  }
  // Eigenvalues ascending, clamped at 0; all zero without weight.
  Vec3d eigenvalues() const;
  // The eigenvector of the smallest eigenvalue: the axis the directions
  // turned about least.
  Vec3d least_spread_axis() const;

 private:
  Mat3d covariance() const;
  double sw_ = 0.0;
  Vec3d s1_ = Vec3d::Zero();
  Mat3d s2_ = Mat3d::Zero();
};

// Bc: the readings calibrated with the final W, V; acc, gyr: the latest IMU
// sample (m/s², rad/s) at each reading's row, NaN where none is known yet.
// cov: optional.
QualityReport assess_quality(const std::vector<Vec3d>& Bc, const std::vector<Vec3d>& acc,
                             const std::vector<Vec3d>& gyr, double field_strength,
                             const Mat3d& W, const std::optional<CovWV>& cov,
                             const QualityThresholds& th = QualityThresholds());

}  // namespace ironcal
