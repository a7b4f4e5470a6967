// Helpers shared by the EKF's source files (ekf.cc, ekf_window.cc, ekf_gauge.cc).
#pragma once

#include "ironcal/conventions.h"

namespace ironcal::detail {

inline double det_w(const Vec6d& w) { return soft_iron_matrix(w.data()).determinant(); }

// d det(W) / d[W11 W22 W33 W12 W13 W23]: cofactors, off-diagonals counted twice.
inline Vec6d det_w_gradient(const Vec6d& w) {
  Vec6d g;
  g << w[1] * w[2] - w[5] * w[5], w[0] * w[2] - w[4] * w[4], w[0] * w[1] - w[3] * w[3],
      2.0 * (w[4] * w[5] - w[2] * w[3]), 2.0 * (w[3] * w[5] - w[1] * w[4]),
      2.0 * (w[3] * w[4] - w[0] * w[5]);
  return g;
}

inline void symmetrize(StateCov& P) { P = 0.5 * (P + P.transpose()).eval(); }

}  // namespace ironcal::detail
