#include "ironcal/residuals.h"

namespace ironcal {

MagJacobians mag_jacobians(const Vec3d& Bc, const Vec6d& w) {
  MagJacobians J;
  J.J_Bp_Bc = soft_iron_matrix(w.data());
  // d(W·Bc)/d[W11 W22 W33 W12 W13 W23]: each off-diagonal parameter appears
  // twice. Linear in Bc, independent of w.
  J.J_Bp_w << Bc.x(), 0.0, 0.0, Bc.y(), Bc.z(), 0.0,
              0.0, Bc.y(), 0.0, Bc.x(), 0.0, Bc.z(),
              0.0, 0.0, Bc.z(), 0.0, Bc.x(), Bc.y();
  return J;
}

Eigen::Matrix<double, 3, kStateDim> MagJacobians::H() const {
  Eigen::Matrix<double, 3, kStateDim> H;
  H.block<3, 3>(0, kIdxBc) = J_Bp_Bc;
  H.block<3, 6>(0, kIdxW) = J_Bp_w;
  H.block<3, 3>(0, kIdxV) = Mat3d::Identity();
  return H;
}

}  // namespace ironcal
