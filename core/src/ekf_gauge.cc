// The EKF's outputs in a gauge: the internal state's free scale removed
// (det W = 1, or |Bc| = F from the readings' recent mean).
#include "ironcal/ekf.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ekf_internal.h"
#include "ironcal/residuals.h"
#include "ironcal/rotation.h"

namespace ironcal {

using detail::det_w;
using detail::det_w_gradient;
using detail::symmetrize;

GaugedEstimate apply_gauge(const StateVec& x, const StateCov& P, const EkfConfig& config, double field_norm) {
  // x' = g(x): Bc' = s·Bc, w' = w/s, V' = V, with s(x) from the gauge.
  // J = ∂x'/∂x = D + [Bc; −w/s²; 0]·(∂s/∂x), D = diag(s·I3, I6/s, I3).
  const Vec3d Bc = x.segment<3>(kIdxBc);
  const Vec6d w = x.segment<6>(kIdxW);
  double s;
  StateVec ds = StateVec::Zero();  // ∂s/∂x
  if (config.field_strength) {
    // s = F / field_norm, field_norm taken proportional to |Bc| for the
    // Jacobian (so the scale direction stays the null direction of P).
    const double n = std::max(Bc.norm(), 1e-12);
    const double f = std::isfinite(field_norm) && field_norm > 0.0 ? field_norm : n;
    s = *config.field_strength / f;
    ds.segment<3>(kIdxBc) = -s / (n * n) * Bc;
  } else {
    const double d = std::max(det_w(w), 1e-300);
    s = std::cbrt(d);
    ds.segment<6>(kIdxW) = s / (3.0 * d) * det_w_gradient(w);
  }
  GaugedEstimate g;
  g.scale = s;
  g.x = x;
  g.x.segment<3>(kIdxBc) = s * Bc;
  g.x.segment<6>(kIdxW) = w / s;
  StateVec dx_ds = StateVec::Zero();
  dx_ds.segment<3>(kIdxBc) = Bc;
  dx_ds.segment<6>(kIdxW) = -w / (s * s);
  StateCov J = dx_ds * ds.transpose();
  J.diagonal().segment<3>(kIdxBc).array() += s;
  J.diagonal().segment<6>(kIdxW).array() += 1.0 / s;
  J.diagonal().segment<3>(kIdxV).array() += 1.0;
  g.P = J.lazyProduct(P).eval().lazyProduct(J.transpose());  // lazy: no GEMM packing at 12×12
  g.P = 0.5 * (g.P + g.P.transpose()).eval();
  return g;
}

double MagEkf::field_norm() const {
  // Enough recursive updates for the mean (a few seconds): else |Bc| itself.
  return state_.field_n >= 200 ? state_.field_mean * state_.x.segment<3>(kIdxBc).norm()
                               : std::numeric_limits<double>::quiet_NaN();
}

double MagEkf::scale() const {
  if (config_.field_strength) {
    const double f = field_norm();
    return *config_.field_strength / (std::isfinite(f) ? f : std::max(state_.x.segment<3>(kIdxBc).norm(), 1e-12));
  }
  return std::cbrt(std::max(det_w(state_.x.segment<6>(kIdxW)), 1e-300));
}

Mat3d MagEkf::W() const { return soft_iron_matrix(state_.x.data() + kIdxW) / scale(); }

Vec3d MagEkf::Bc() const { return scale() * state_.x.segment<3>(kIdxBc); }

}  // namespace ironcal
