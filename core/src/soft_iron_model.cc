#include "ironcal/soft_iron_model.h"

#include <cmath>
#include <stdexcept>

#include <Eigen/Cholesky>

namespace ironcal {
namespace {

// Rows of the constraint A·w = 0: W − s·I (5) or the off-diagonals (3).
Eigen::Matrix<double, 5, 6> anisotropy_rows() { return soft_iron_constraint_rows(); }

Eigen::Matrix<double, 3, 6> off_diagonal_rows() { return soft_iron_constraint_rows().bottomRows<3>(); }

template <int R>
double wald(const Eigen::Matrix<double, R, 1>& a, const Eigen::Matrix<double, R, R>& S) {
  const Eigen::LDLT<Eigen::Matrix<double, R, R>> l(S);
  if (l.info() != Eigen::Success || !l.isPositive()) return INFINITY;
  const double q = a.dot(l.solve(a));
  return std::isfinite(q) ? q : INFINITY;
}

template <int N, int R>
bool condition(const Eigen::Matrix<double, R, 6>& A6, int at, Eigen::Matrix<double, N, 1>* x,
               Eigen::Matrix<double, N, N>* P) {
  // x ← x − P·Aᵀ·(A·P·Aᵀ)⁻¹·A·x, P ← P − P·Aᵀ·(A·P·Aᵀ)⁻¹·A·P.
  const Eigen::Matrix<double, N, R> PAt = P->template middleCols<6>(at) * A6.transpose();
  const Eigen::Matrix<double, R, R> S = A6 * PAt.template middleRows<6>(at);
  const Eigen::LDLT<Eigen::Matrix<double, R, R>> l(S);
  if (l.info() != Eigen::Success || !l.isPositive()) return false;
  const Eigen::Matrix<double, R, 1> a = A6 * x->template segment<6>(at);
  const Eigen::Matrix<double, N, 1> xn = *x - PAt * l.solve(a);
  Eigen::Matrix<double, N, N> Pn = *P - PAt * l.solve(PAt.transpose());
  if (!xn.allFinite() || !Pn.allFinite()) return false;
  *x = xn;
  *P = 0.5 * (Pn + Pn.transpose());
  return true;
}

}  // namespace

const char* soft_iron_model_name(SoftIronModel m) {
  switch (m) {
    case SoftIronModel::kAuto: return "auto";
    case SoftIronModel::kFull: return "full";
    case SoftIronModel::kDiagonal: return "diagonal";
    case SoftIronModel::kScale: return "scale";
  }
  return "?";
}

SoftIronModel soft_iron_model_from_name(const std::string& name) {
  for (SoftIronModel m : {SoftIronModel::kAuto, SoftIronModel::kFull, SoftIronModel::kDiagonal, SoftIronModel::kScale}) {
    if (name == soft_iron_model_name(m)) return m;
  }
  throw std::invalid_argument("unknown soft-iron model '" + name + "' (expected auto, full, diagonal or scale)");
}

int soft_iron_parameters(SoftIronModel m) {
  switch (m) {
    case SoftIronModel::kScale: return 1;
    case SoftIronModel::kDiagonal: return 3;
    default: return 6;
  }
}

Eigen::Matrix<double, 5, 6> soft_iron_constraint_rows() {
  Eigen::Matrix<double, 5, 6> A = Eigen::Matrix<double, 5, 6>::Zero();
  A(0, 0) = 1.0;
  A(0, 1) = -1.0;
  A(1, 1) = 1.0;
  A(1, 2) = -1.0;
  A.bottomRightCorner<3, 3>().setIdentity();
  return A;
}

SoftIronModelChoice choose_soft_iron_model(const Vec6d& w, const Eigen::Matrix<double, 6, 6>& C) {
  const Eigen::Matrix<double, 5, 6> A = soft_iron_constraint_rows();
  return choose_soft_iron_model(Vec5d(A * w), Mat5d(A * C * A.transpose()));
}

SoftIronModelChoice choose_soft_iron_model(const Vec5d& a, const Mat5d& S) {
  SoftIronModelChoice c;
  c.chi2_anisotropy = wald<5>(a, S);
  c.chi2_off_diagonal = wald<3>(a.tail<3>(), S.bottomRightCorner<3, 3>());
  c.model = c.chi2_anisotropy <= 10.0    ? SoftIronModel::kScale
            : c.chi2_off_diagonal <= 6.0 ? SoftIronModel::kDiagonal
                                         : SoftIronModel::kFull;
  return c;
}

template <int N>
bool condition_on_soft_iron_model(SoftIronModel m, int at, Eigen::Matrix<double, N, 1>* x,
                                  Eigen::Matrix<double, N, N>* P) {
  switch (m) {
    case SoftIronModel::kScale: return condition<N>(anisotropy_rows(), at, x, P);
    case SoftIronModel::kDiagonal: return condition<N>(off_diagonal_rows(), at, x, P);
    default: return true;
  }
}

template bool condition_on_soft_iron_model<kStateDim>(SoftIronModel, int, Eigen::Matrix<double, kStateDim, 1>*,
                                                      Eigen::Matrix<double, kStateDim, kStateDim>*);

}  // namespace ironcal
