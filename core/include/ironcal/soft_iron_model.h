// How many parameters W has, and the criterion that picks the simplest one
// the data support — shared by the batch (smoother/) and the EKF's output.
#pragma once

#include <string>

#include "ironcal/conventions.h"

namespace ironcal {

// The symmetric 3×3 (full, 6 parameters), a diagonal (3), or a scale
// (W = s·I: hard iron and scale only; with det W = 1, W = I). Auto: the
// simplest the data support (choose_soft_iron_model).
enum class SoftIronModel { kAuto, kFull, kDiagonal, kScale };
const char* soft_iron_model_name(SoftIronModel m);  // "auto", "full", "diagonal", "scale"
// Parses soft_iron_model_name(); throws std::invalid_argument listing the names.
SoftIronModel soft_iron_model_from_name(const std::string& name);
// W's parameters in the model: scale 1, diagonal 3, full 6 (auto: 6, the
// most it may choose).
int soft_iron_parameters(SoftIronModel m);

struct SoftIronModelChoice {
  SoftIronModel model = SoftIronModel::kFull;
  double chi2_anisotropy = 0.0;    // Wald χ² of W − s·I (5 dof)
  double chi2_off_diagonal = 0.0;  // Wald χ² of W12, W13, W23 (3 dof)
};

// Akaike's criterion in its Wald form, on the full model's estimate w and
// its covariance C (6×6, order W11 W22 W33 W12 W13 W23): a block of k
// parameters is worth keeping when its χ² = θᵀC⁻¹θ exceeds 2k. W − s·I
// (5 dof, above 10) decides between the scale model and more; the
// off-diagonals (3 dof, above 6) between a diagonal W and the full one.
SoftIronModelChoice choose_soft_iron_model(const Vec6d& w, const Eigen::Matrix<double, 6, 6>& C);
// The same from the constraint's values a = [W11 − W22, W22 − W33, W12, W13,
// W23] and their covariance S (5×5; the off-diagonals' is its lower-right
// 3×3 block).
using Vec5d = Eigen::Matrix<double, 5, 1>;
using Mat5d = Eigen::Matrix<double, 5, 5>;
SoftIronModelChoice choose_soft_iron_model(const Vec5d& a, const Mat5d& S);
// The rows A of that constraint, a = A·w.
Eigen::Matrix<double, 5, 6> soft_iron_constraint_rows();

// The Gaussian N(x, P) conditioned on the model's linear constraint on the
// w block at `at` (diagonal: W12 = W13 = W23 = 0; scale: also W11 = W22 =
// W33): for a linearised problem, the reduced model's own estimate and
// covariance. N: the state size. No-op for the full model; false (x, P
// unchanged) if the constraint's covariance is singular.
template <int N>
bool condition_on_soft_iron_model(SoftIronModel m, int at, Eigen::Matrix<double, N, 1>* x,
                                  Eigen::Matrix<double, N, N>* P);

}  // namespace ironcal
