#include "ironcal/ellipsoid_fit.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

namespace ironcal {

namespace {

using Vec9 = Eigen::Matrix<double, 9, 1>;
using Mat9 = Eigen::Matrix<double, 9, 9>;

// The geometric fit's parameters θ = [l (6, soft_iron order), c (3)]: the
// ellipsoid |L·(p − c)| = 1 of the scaled points p = (Bp − mean) / scale.
struct Scaled {
  const std::vector<Vec3d>& mag;
  Vec3d mean;
  double scale;
  Vec3d p(std::size_t i) const { return (mag[i] - mean) / scale; }
};

// Each point's weight: 1 / (the number of points in its cell of a 20 × 20
// equal-area grid of directions). A log dwells far longer at some attitudes
// (rests) than at others; unweighted, the fit would be pulled to where the
// sensor sat, not to the shape the rotation traced.
std::vector<double> coverage_weights(const Scaled& s, const Mat3d& L, const Vec3d& c) {
  constexpr int kCells = 20;
  std::vector<int> cell(s.mag.size()), count(kCells * kCells, 0);
  for (std::size_t i = 0; i < s.mag.size(); ++i) {
    const Vec3d u = (L * (s.p(i) - c)).normalized();
    const int a = std::clamp(static_cast<int>((std::atan2(u.y(), u.x()) + M_PI) / (2 * M_PI) * kCells), 0, kCells - 1);
    const int e = std::clamp(static_cast<int>((u.z() + 1.0) / 2.0 * kCells), 0, kCells - 1);
    cell[i] = a * kCells + e;
    ++count[cell[i]];
  }
  std::vector<double> w(s.mag.size());
  for (std::size_t i = 0; i < w.size(); ++i) w[i] = 1.0 / count[cell[i]];
  return w;
}

// Residual |L·(p − c)| − 1 and its gradient in θ.
double residual(const Vec3d& p, const Mat3d& L, const Vec3d& c, Vec9* J) {
  const Vec3d d = p - c;
  const Vec3d u = L * d;
  const double rho = u.norm();
  if (J) {
    const Vec3d n = rho > 0.0 ? Vec3d(u / rho) : Vec3d::Zero();
    *J << n.x() * d.x(), n.y() * d.y(), n.z() * d.z(), n.x() * d.y() + n.y() * d.x(),
        n.x() * d.z() + n.z() * d.x(), n.y() * d.z() + n.z() * d.y(), -(L.transpose() * n);
  }
  return rho - 1.0;
}

// Weighted Levenberg–Marquardt, min Σ wᵢ·rᵢ², from θ. Keeps a step only when
// it lowers the cost and L stays positive definite.
void refine_geometric(const Scaled& s, const std::vector<double>& w, Vec9* theta) {
  auto L_of = [](const Vec9& th) { return soft_iron_matrix(th.data()); };
  auto cost = [&](const Vec9& th) {
    const Mat3d L = L_of(th);
    const Vec3d c = th.tail<3>();
    double f = 0.0;
    for (std::size_t i = 0; i < s.mag.size(); ++i) {
      const double r = residual(s.p(i), L, c, nullptr);
      f += w[i] * r * r;
    }
    return f;
  };
  double f = cost(*theta), lambda = 1e-3;
  for (int iter = 0; iter < 50; ++iter) {
    Mat9 H = Mat9::Zero();
    Vec9 g = Vec9::Zero();
    const Mat3d L = L_of(*theta);
    const Vec3d c = theta->tail<3>();
    for (std::size_t i = 0; i < s.mag.size(); ++i) {
      Vec9 J;
      const double r = residual(s.p(i), L, c, &J);
      H.selfadjointView<Eigen::Lower>().rankUpdate(J, w[i]);
      g += w[i] * r * J;
    }
    H = H.selfadjointView<Eigen::Lower>();
    bool stepped = false;
    for (; lambda < 1e8; lambda *= 10.0) {
      Mat9 Hd = H;
      Hd.diagonal() *= 1.0 + lambda;
      const Vec9 next = *theta - Hd.ldlt().solve(g);
      const double fn = next.allFinite() ? cost(next) : INFINITY;
      if (fn < f &&
          Eigen::SelfAdjointEigenSolver<Mat3d>(L_of(next), Eigen::EigenvaluesOnly).eigenvalues()[0] > 0.0) {
        stepped = (f - fn) > 1e-12 * f;
        *theta = next;
        f = fn;
        lambda = std::max(lambda / 10.0, 1e-9);
        break;
      }
    }
    if (!stepped) break;
  }
}

// The model's [w (6), V (3)] and F from θ, in the gauge asked for.
Vec9 model_of(const Scaled& s, const Vec9& theta, std::optional<double> field_strength, double* F_out) {
  // (Bp − V)ᵀ·Q·(Bp − V) = 1 with Q = L² / scale². With Bc = W⁻¹(Bp − V)
  // and |Bc| = F: W⁻² = F²·Q, so W = L⁻¹·scale / F; det W = 1 gives
  // F = scale / cbrt(det L).
  const Mat3d L = soft_iron_matrix(theta.data());
  const double F = field_strength ? *field_strength : s.scale / std::cbrt(L.determinant());
  if (F_out) *F_out = F;
  const Mat3d W = L.inverse() * (s.scale / F);
  Vec9 out;
  out << soft_iron_params(0.5 * (W + W.transpose())), s.mean + s.scale * theta.tail<3>();
  return out;
}

}  // namespace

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

  // The algebraic fit minimises a quadric's value, not a distance: biased by
  // uneven coverage and by points off the ellipsoid (a disturbance). It
  // starts the geometric fit, min Σ wᵢ·(|L·(p − c)| − 1)².
  const Scaled sc{mag, mean, scale};
  Eigen::SelfAdjointEigenSolver<Mat3d> eig_ak(A / k);
  const Mat3d L0 = eig_ak.eigenvectors() * eig_ak.eigenvalues().cwiseSqrt().asDiagonal() *
                   eig_ak.eigenvectors().transpose();
  Vec9 theta;
  theta << soft_iron_params(L0), centre;
  const std::vector<double> w = coverage_weights(sc, L0, centre);
  refine_geometric(sc, w, &theta);

  EllipsoidFitResult r;
  r.gauge_field_strength = field_strength.has_value();
  const Vec9 model = model_of(sc, theta, field_strength, &r.field_strength);
  r.W = soft_iron_matrix(model.data());
  r.V = model.tail<3>();
  if (!r.W.allFinite() || !r.V.allFinite() || !(r.field_strength > 0.0)) {
    throw std::domain_error("ellipsoid_fit: degenerate fit");
  }

  // Covariance of [w, V]: the weighted fit's sandwich A⁻¹·B·A⁻¹ (A = Σ wᵢ JᵢJᵢᵀ,
  // B = σr²·Σ wᵢ² JᵢJᵢᵀ, σr² the residuals' variance), mapped through the
  // model's Jacobian in θ (central differences).
  Mat9 Aw = Mat9::Zero(), Bw = Mat9::Zero();
  double ss = 0.0;
  const Mat3d L = soft_iron_matrix(theta.data());
  for (std::size_t i = 0; i < n; ++i) {
    Vec9 J;
    const double res = residual(sc.p(i), L, theta.tail<3>(), &J);
    Aw.selfadjointView<Eigen::Lower>().rankUpdate(J, w[i]);
    Bw.selfadjointView<Eigen::Lower>().rankUpdate(J, w[i] * w[i]);
    ss += res * res;
  }
  Aw = Aw.selfadjointView<Eigen::Lower>();
  Bw = Mat9(Bw.selfadjointView<Eigen::Lower>()) * (ss / static_cast<double>(n > 9 ? n - 9 : 1));
  const Eigen::FullPivLU<Mat9> lu(Aw);
  if (lu.isInvertible()) {
    const Mat9 Ai = lu.inverse();
    Mat9 G;
    for (int j = 0; j < 9; ++j) {
      const double h = 1e-6 * std::max(1.0, std::abs(theta[j]));
      Vec9 up = theta, dn = theta;
      up[j] += h;
      dn[j] -= h;
      G.col(j) = (model_of(sc, up, field_strength, nullptr) - model_of(sc, dn, field_strength, nullptr)) / (2 * h);
    }
    const Mat9 cov = G * Ai * Bw * Ai * G.transpose();
    if (cov.allFinite()) r.cov_wV = 0.5 * (cov + cov.transpose());
  }
  return r;
}

}  // namespace ironcal
