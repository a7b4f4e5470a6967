// Accuracy metrics (Li et al. 2020, eq. 18-19) and a world-frame check that
// uses a reference orientation.
#pragma once

#include <limits>
#include <vector>

#include <Eigen/Geometry>

#include "ironcal/conventions.h"

namespace ironcal {

struct DistanceStats {
  double mean = 0.0;  // M: mean of D_i (µT)
  double rms = 0.0;   // RMS of D_i (µT)
  double max = 0.0;   // max of D_i (µT)
  std::size_t n = 0;
};

// Error distance D_i = | |Bc_i| − F | to the ideal sphere of radius F (eq. 18).
double error_distance(const Vec3d& Bc, double field_strength);
// M, RMS and max of D over the points (eq. 19). Empty input: n = 0, zeros.
DistanceStats distance_stats(const std::vector<Vec3d>& Bc, double field_strength);

struct WorldFieldStats {
  Vec3d mean_field = Vec3d::Zero();  // µT, mean of R_es·Bc over the samples
  double rms_angle = 0.0;            // rad, RMS angle between R_es·Bc and mean_field
  double dip = 0.0;                  // rad, dip of mean_field below the horizontal (ENU)
  std::size_t n = 0;
};

// Rotate each calibrated reading into the earth frame with its reference
// attitude q_es (same length as Bc) and measure how constant its direction is.
WorldFieldStats world_field_stats(const std::vector<Vec3d>& Bc,
                                  const std::vector<Eigen::Quaterniond>& q_es);

// How much more a mean of these residuals varies than it would if they were
// independent: the ratio of their long-run variance to their variance, by
// non-overlapping batch means (batch size ⌊√n⌋, the usual rule: Flegal &
// Jones 2010, Ann. Statist. 38(2)). 1 for white noise; k for noise that comes
// in runs of about k alike readings. Residuals beyond 5 robust σ (median
// absolute deviation) are left out, so that a few disturbed readings do not
// decide. Returns NaN below 400 residuals (fewer than 20 batches).
struct VarianceRatio {
  double ratio = std::numeric_limits<double>::quiet_NaN();
  std::size_t n = 0;           // residuals used
  std::size_t batch_size = 0;  // readings per batch
  std::size_t outliers = 0;    // left out (beyond 5 robust σ)
};
VarianceRatio long_run_variance_ratio(const std::vector<double>& residuals);

// W⁻¹(Bp − V) for each reading.
std::vector<Vec3d> apply_calibration(const Mat3d& W, const Vec3d& V, const std::vector<Vec3d>& Bp);

}  // namespace ironcal
