// Baseline: ellipsoid fit, converted to the model Bp = W·Bc + V with a
// symmetric W. The algebraic fit of Q. Li, J. G. Griffiths ("Least squares
// ellipsoid specific fitting", GMP 2004) starts a geometric least-squares fit,
// min Σ wᵢ·(|W⁻¹(Bp − V)|/F − 1)², each reading weighted by 1 / the number of
// readings in its cell of a grid of directions (so that the attitudes a log
// dwells at do not outweigh the rest). Needs points spread over the ellipsoid
// ("figure 8"); offline only.
#pragma once

#include <optional>
#include <vector>

#include "ironcal/conventions.h"

namespace ironcal {

struct EllipsoidFitResult {
  Mat3d W;                // symmetric, positive definite
  Vec3d V;                // µT, centre
  double field_strength;  // µT, radius of the calibrated sphere (given or from det W = 1)
  bool gauge_field_strength;  // true: field_strength was given; false: det W = 1
  // Covariance of [W11 W22 W33 W12 W13 W23, V] in that gauge, from the
  // geometric fit (readings taken as independent); unset if singular.
  std::optional<Eigen::Matrix<double, 9, 9>> cov_wV;
};

// Fits mag (raw readings, µT, at least 10, all finite). field_strength set:
// |Bc| = field_strength; otherwise det W = 1. Throws std::invalid_argument on
// bad input and std::domain_error, saying why, when the points do not define
// an ellipsoid (too few, coplanar, or a fitted quadric that is not one).
EllipsoidFitResult ellipsoid_fit(const std::vector<Vec3d>& mag,
                                 std::optional<double> field_strength = std::nullopt);

}  // namespace ironcal
