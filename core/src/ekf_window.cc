// The EKF's start-up window: the first readings solved jointly (Gauss-Newton
// over a moment summary of the epochs), then handed to the recursion.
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

double MagEkf::window_var_ref() const {
  // F = 50 µT, the middle of the earth's range, in every gauge (a given
  // field strength fixes the gauge, it must not change the estimate). Not
  // the state's |Bc|: in the internal scale, and with V undetermined, that
  // can be anything (10 µT at rest: the decay then took a minute).
  constexpr double kF = 50.0;
  return config_.sigma_m * config_.sigma_m / (kF * kF);
}

void EkfInitWindow::add(const Vec3d& Bp, double var_ref, double weight) {
  // Z = Σ a_k·g_k·z_k·z_kᵀ with a_k = exp(−σθ²(epoch k → now) / var_ref)
  // and g_k the epoch's own weight.
  const double decay = std::exp(-var_pending / var_ref);
  Z *= decay;
  weighted_var = decay * (weighted_var + var_pending * weight_sum);
  weight_sum = decay * weight_sum + weight;
  var_pending = 0.0;
  Eigen::Matrix<double, 13, 1> z;
  for (int i = 0; i < 3; ++i) z.segment<3>(3 * i) = C_now.row(i).transpose();
  z.segment<3>(9) = Bp / kBpScale;
  z[12] = 1.0;
  Z.selfadjointView<Eigen::Lower>().rankUpdate(z, weight);
  ++n;
}

bool MagEkf::solve_init_window() {
  // MAP of θ = [Bc_0 (first epoch), w, V] from every window reading and the
  // (w, V) prior, by Gauss-Newton on the shared model r_k = Bp_k −
  // (W·C_k·Bc_0 + V), C_k the rotation from the first epoch to epoch k.
  //
  // r_k and its Jacobian J_k = [W·C_k, J_Bp_w(C_k·Bc_0), I] are linear in
  // z_k = [vec C_k; Bp_k; 1], so Σ J_kᵀJ_k and Σ J_kᵀr_k are linear in the
  // moment matrix Z = Σ z_k z_kᵀ. Writing Z = Σ_i ẑ_i ẑ_iᵀ (13 terms, from
  // its eigendecomposition) gives the exact normal equations from 13 virtual
  // epochs ẑ_i: the window needs O(1) memory and O(1) time per solve however
  // long it runs.
  const EkfConfig& c = config_;
  StateVec prior_info = StateVec::Zero();
  for (int i = 0; i < 3; ++i) {
    prior_info[kIdxW + i] = 1.0 / (c.sigma_w0_diag * c.sigma_w0_diag);
    prior_info[kIdxW + 3 + i] = 1.0 / (c.sigma_w0_offdiag * c.sigma_w0_offdiag);
    prior_info[kIdxV + i] = 1.0 / (c.sigma_V0 * c.sigma_V0);
  }
  StateVec prior_mean = StateVec::Zero();
  prior_mean.segment<6>(kIdxW) = state_.w0;
  prior_mean.segment<3>(kIdxV) = state_.V0;
  const double inv_r = 1.0 / (c.sigma_m * c.sigma_m);

  using Mat13 = Eigen::Matrix<double, 13, 13>;
  const Mat13 Z = state_.window.Z.selfadjointView<Eigen::Lower>();
  const Eigen::SelfAdjointEigenSolver<Mat13> eig(Z);
  if (eig.info() != Eigen::Success) return false;
  const Mat13 zhat = eig.eigenvectors() * eig.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();

  // Residuals of the 13 virtual epochs, their Jacobian and the cost at θ.
  auto linearize = [&](const StateVec& theta, StateCov* Lambda, StateVec* b) -> double {
    const StateVec dp = prior_mean - theta;
    double cost = dp.dot(prior_info.cwiseProduct(dp));
    if (Lambda) {
      *Lambda = prior_info.asDiagonal();
      *b = prior_info.cwiseProduct(dp);
    }
    const Vec3d Bc0 = theta.segment<3>(kIdxBc);
    const Vec6d w = theta.segment<6>(kIdxW);
    const Mat3d W = soft_iron_matrix(w.data());
    const Vec3d V = theta.segment<3>(kIdxV);
    // The 13 virtual epochs' Jacobians stacked (39×12): one product for Λ.
    Eigen::Matrix<double, 39, kStateDim> J;
    Eigen::Matrix<double, 39, 1> rs;
    for (int i = 0; i < 13; ++i) {
      const auto z = zhat.col(i);
      Mat3d C;
      for (int row = 0; row < 3; ++row) C.row(row) = z.segment<3>(3 * row).transpose();
      const Vec3d Bp = EkfInitWindow::kBpScale * z.segment<3>(9);
      const double one = z[12];
      const Vec3d u = C * Bc0;
      // predict_raw in the window's homogeneous sigma-point coordinates: the
      // epoch's "1" is itself a sigma-point coordinate (one), multiplying V.
      const Vec3d r = Bp - (W * u + one * V);
      cost += inv_r * r.squaredNorm();
      if (!Lambda) continue;
      rs.segment<3>(3 * i) = r;
      J.block<3, 3>(3 * i, 0) = W * C;
      J.block<3, 6>(3 * i, kIdxW) = mag_jacobians(u, w).J_Bp_w;
      J.block<3, 3>(3 * i, kIdxV) = one * Mat3d::Identity();
    }
    if (Lambda) {
      Lambda->selfadjointView<Eigen::Lower>().rankUpdate(J.transpose(), inv_r);
      *Lambda = Lambda->selfadjointView<Eigen::Lower>();
      b->noalias() += inv_r * J.transpose() * rs;
    }
    return cost;
  };

  // Gauss-Newton with step halving: the cost is quartic in θ, and a full
  // step from a poor start (a rest, where only the prior holds most
  // directions) can overshoot.
  auto gauss_newton = [&](StateVec theta, StateCov* Lambda, double* cost) -> StateVec {
    StateVec b;
    *cost = linearize(theta, Lambda, &b);
    for (int it = 0; it < 30; ++it) {
      const Eigen::LDLT<StateCov> ldlt(*Lambda);
      if (ldlt.info() != Eigen::Success) break;
      StateVec delta = ldlt.solve(b);
      if (!delta.allFinite()) break;
      double new_cost = linearize(theta + delta, nullptr, nullptr);
      bool full_step = true;
      for (int halve = 0; halve < 20 && !(new_cost <= *cost); ++halve) {
        delta *= 0.5;
        full_step = false;
        new_cost = linearize(theta + delta, nullptr, nullptr);
      }
      if (!(new_cost <= *cost)) break;  // no descent left: at the minimum to round-off
      theta += delta;
      // Converged once a full step's predicted decrease δᵀb = δᵀΛδ (the
      // step's squared Mahalanobis length) is below 1e-6: the solution is
      // then within 1e-3 σ of the minimum in every direction. A test on
      // the step's Euclidean length took 10-20 iterations at rest, crawling
      // along directions the prior alone holds, to no effect on the estimate.
      const bool converged = full_step && delta.dot(b) < 1e-6;
      *cost = linearize(theta, Lambda, &b);
      if (converged) break;
    }
    return theta;
  };

  // Two starts, keeping the lower cost: the previous solution, and the
  // global minimum of the problem with W held at its prior, which is linear
  // in (Bc_0, V) — so a bad basin found from early, inconsistent readings
  // (BROAD 34 while the magnet is being attached) is not inherited.
  StateVec linear_start = state_.window.theta;
  linear_start.segment<6>(kIdxW) = c.w0;
  {
    StateCov L;
    StateVec b;
    linearize(linear_start, &L, &b);
    Eigen::Matrix<int, 6, 1> idx;
    idx << 0, 1, 2, 9, 10, 11;
    Eigen::Matrix<double, 6, 6> L6;
    Eigen::Matrix<double, 6, 1> b6;
    for (int i = 0; i < 6; ++i) {
      b6[i] = b[idx[i]];
      for (int j = 0; j < 6; ++j) L6(i, j) = L(idx[i], idx[j]);
    }
    // One Newton step is exact: the residual is linear in (Bc_0, V) at fixed W.
    const Eigen::Matrix<double, 6, 1> d6 = L6.ldlt().solve(b6);
    if (d6.allFinite()) {
      for (int i = 0; i < 6; ++i) linear_start[idx[i]] += d6[i];
    }
  }
  StateCov Lambda, Lambda_b;
  double cost_a, cost_b;
  StateVec theta = gauss_newton(state_.window.theta, &Lambda, &cost_a);
  const StateVec theta_b = gauss_newton(linear_start, &Lambda_b, &cost_b);
  if (cost_b < cost_a) {
    theta = theta_b;
    Lambda = Lambda_b;
  }
  const StateCov cov0 = Lambda.ldlt().solve(StateCov::Identity());
  if (!theta.allFinite() || !cov0.allFinite()) return false;
  state_.window.theta = theta;
  // Move to the latest epoch: Bc_N = C_N·Bc_0, P = T·cov·Tᵀ + accumulated rotation noise.
  StateCov T = StateCov::Identity();
  T.topLeftCorner<3, 3>() = state_.window.C_now;
  state_.x = theta;
  const Vec3d Bc = state_.window.C_now * theta.segment<3>(kIdxBc);
  state_.x.segment<3>(kIdxBc) = Bc;
  state_.P = T * cov0 * T.transpose();
  state_.P.topLeftCorner<3, 3>() +=
      (state_.window.var_theta() + state_.window.var_pending) * (Bc.squaredNorm() * Mat3d::Identity() - Bc * Bc.transpose());
  symmetrize(state_.P);
  if (state_.P.diagonal().segment<3>(kIdxV).maxCoeff() < c.init_sigma_V * c.init_sigma_V) {
    state_.in_init_window = false;
  }
  return true;
}

double EkfInitWindow::rotation_spread() const {
  const double w = Z(12, 12);
  if (!(w > 0.0)) return 0.0;
  double second = 0.0, mean_sq = 0.0;
  for (int i = 0; i < 9; ++i) {
    second += Z(i, i) / w;
    const double m = Z(12, i) / w;
    mean_sq += m * m;
  }
  return std::sqrt(std::max(0.0, second - mean_sq) / 2.0);
}

}  // namespace ironcal
