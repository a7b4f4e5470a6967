#include "ironcal/ellipsoid_fit.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace ironcal {

EllipsoidFitResult ellipsoid_fit(const std::vector<Vec3d>& mag, std::optional<double> field_strength) {
  const std::size_t n = mag.size();
  if (n < 10) {
    throw std::domain_error("ellipsoid_fit: need at least 10 points to define an ellipsoid (got " +
                            std::to_string(n) + ")");
  }
  if (field_strength && !(std::isfinite(*field_strength) && *field_strength > 0.0)) {
    throw std::invalid_argument("ellipsoid_fit: field_strength must be > 0 (got " +
                                std::to_string(*field_strength) + ")");
  }
  // Centre and scale the points first: the 10×10 scatter matrix of raw µT
  // values spans ~10 orders of magnitude and loses the small eigenvalues.
  Vec3d mean = Vec3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    if (!mag[i].allFinite()) {
      throw std::invalid_argument("ellipsoid_fit: mag[" + std::to_string(i) + "] is not finite");
    }
    mean += mag[i];
  }
  mean /= static_cast<double>(n);
  double scale = 0.0;
  for (const auto& m : mag) scale += (m - mean).squaredNorm();
  scale = std::sqrt(scale / static_cast<double>(n));
  if (!(scale > 0.0)) throw std::domain_error("ellipsoid_fit: all points are identical");

  // Design rows [x², y², z², 2yz, 2xz, 2xy, 2x, 2y, 2z, 1] (Li & Griffiths eq. 2).
  Eigen::Matrix<double, 10, 10> S = Eigen::Matrix<double, 10, 10>::Zero();
  for (const auto& m : mag) {
    const Vec3d p = (m - mean) / scale;
    Eigen::Matrix<double, 10, 1> d;
    d << p.x() * p.x(), p.y() * p.y(), p.z() * p.z(), 2 * p.y() * p.z(), 2 * p.x() * p.z(),
        2 * p.x() * p.y(), 2 * p.x(), 2 * p.y(), 2 * p.z(), 1.0;
    S.selfadjointView<Eigen::Lower>().rankUpdate(d);
  }
  S = S.selfadjointView<Eigen::Lower>();
  const Eigen::Matrix<double, 6, 6> S11 = S.topLeftCorner<6, 6>();
  const Eigen::Matrix<double, 6, 4> S12 = S.topRightCorner<6, 4>();
  const Eigen::Matrix<double, 4, 4> S22 = S.bottomRightCorner<4, 4>();
  const Eigen::FullPivLU<Eigen::Matrix<double, 4, 4>> lu22(S22);
  if (lu22.rank() < 4 || lu22.rcond() < 1e-12) {
    throw std::domain_error("ellipsoid_fit: points are (nearly) coplanar; they cannot define an ellipsoid");
  }
  // Constraint 4J − I² = 1 with k = 4 (eq. 6): C1 is the 6×6 constraint matrix.
  Eigen::Matrix<double, 6, 6> C1 = Eigen::Matrix<double, 6, 6>::Zero();
  C1.topLeftCorner<3, 3>() << -1, 1, 1, 1, -1, 1, 1, 1, -1;
  C1.bottomRightCorner<3, 3>() = -4.0 * Mat3d::Identity();
  const Eigen::Matrix<double, 6, 6> M = C1.inverse() * (S11 - S12 * lu22.solve(S12.transpose()));
  Eigen::EigenSolver<Eigen::Matrix<double, 6, 6>> es(M);
  // The ellipsoid is the eigenvector that satisfies the constraint
  // (v1ᵀ·C1·v1 > 0); Li & Griffiths show it is unique and its eigenvalue is
  // the positive one — zero to round-off for exact data, so select by the
  // constraint, not by the sign of the eigenvalue.
  int best = -1;
  double best_val = INFINITY;
  for (int i = 0; i < 6; ++i) {
    if (std::abs(es.eigenvalues()[i].imag()) > 1e-9 * (1.0 + std::abs(es.eigenvalues()[i].real()))) {
      continue;
    }
    const Eigen::Matrix<double, 6, 1> v = es.eigenvectors().col(i).real();
    if (v.dot(C1 * v) > 1e-12 * v.squaredNorm() && es.eigenvalues()[i].real() < best_val) {
      best_val = es.eigenvalues()[i].real();
      best = i;
    }
  }
  if (best < 0) throw std::domain_error("ellipsoid_fit: no ellipsoid solution (no eigenvector meets 4J − I² > 0)");
  const Eigen::Matrix<double, 6, 1> v1 = es.eigenvectors().col(best).real();
  const Eigen::Matrix<double, 4, 1> v2 = -lu22.solve(S12.transpose() * v1);

  // Quadric pᵀA p + 2bᵀp + c = 0 in scaled coordinates.
  Mat3d A;
  A << v1[0], v1[5], v1[4], v1[5], v1[1], v1[3], v1[4], v1[3], v1[2];
  const Vec3d b = v2.head<3>();
  const double c = v2[3];
  Eigen::SelfAdjointEigenSolver<Mat3d> eig_a(A);
  if (eig_a.eigenvalues().minCoeff() * eig_a.eigenvalues().maxCoeff() <= 0.0) {
    throw std::domain_error("ellipsoid_fit: the fitted quadric is not an ellipsoid (mixed-sign axes)");
  }
  // The quadric's overall sign is free: make A positive definite.
  const double sign = eig_a.eigenvalues()[0] < 0.0 ? -1.0 : 1.0;
  A *= sign;
  const Vec3d b_pos = sign * b;
  const double c_pos = sign * c;
  const Vec3d centre = -A.ldlt().solve(b_pos);
  const double k = centre.dot(A * centre) - c_pos;  // (p − centre)ᵀA(p − centre) = k
  if (!(k > 0.0)) throw std::domain_error("ellipsoid_fit: the fitted quadric is imaginary (empty)");

  // Back to µT: (Bp − V)ᵀ·Q·(Bp − V) = 1 with Q = A / (k·scale²). With
  // Bc = W⁻¹(Bp − V) and |Bc| = F: W⁻² = F²·Q, so W = (F²·Q)^(−1/2).
  const Mat3d Q = A / (k * scale * scale);
  Eigen::SelfAdjointEigenSolver<Mat3d> eig_q(Q);
  const Vec3d lam = eig_q.eigenvalues();
  EllipsoidFitResult r;
  r.V = mean + scale * centre;
  r.gauge_field_strength = field_strength.has_value();
  // det W = F⁻³·det(Q)^(−1/2) = 1 gives F = det(Q)^(−1/6).
  r.field_strength = field_strength ? *field_strength : std::pow(lam.prod(), -1.0 / 6.0);
  const double F = r.field_strength;
  r.W = eig_q.eigenvectors() * (lam.cwiseSqrt().cwiseInverse() / F).asDiagonal() *
        eig_q.eigenvectors().transpose();
  r.W = 0.5 * (r.W + r.W.transpose()).eval();
  if (!r.W.allFinite() || !r.V.allFinite()) throw std::domain_error("ellipsoid_fit: degenerate fit");
  return r;
}

}  // namespace ironcal
