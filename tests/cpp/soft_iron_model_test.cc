#include "ironcal/soft_iron_model.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/calibrate.h"
#include "ironcal/calibrator.h"
#include "ironcal/ekf.h"
#include "ironcal/simulator.h"

namespace ironcal {
namespace {

TEST(SoftIronModel, ChoiceByTheWaldChiSquareOfEachBlock) {
  Eigen::Matrix<double, 6, 6> C = Eigen::Matrix<double, 6, 6>::Identity() * 1e-4;  // σ 0.01
  Vec6d w;
  w << 1.0, 1.0, 1.0, 0.0, 0.0, 0.0;
  EXPECT_EQ(choose_soft_iron_model(w, C).model, SoftIronModel::kScale);
  w << 1.05, 0.97, 1.0, 0.0, 0.0, 0.0;  // anisotropy χ² 33 (5 dof); no off-diagonals
  SoftIronModelChoice c = choose_soft_iron_model(w, C);
  EXPECT_EQ(c.model, SoftIronModel::kDiagonal);
  // d = (W11 − W22, W22 − W33) = (0.08, −0.03), cov 1e-4·[[2, −1], [−1, 2]]: χ² = dᵀ·cov⁻¹·d.
  EXPECT_NEAR(c.chi2_anisotropy, 1e4 / 3.0 * (2 * 0.08 * 0.08 + 2 * 0.08 * -0.03 + 2 * 0.03 * 0.03), 1e-6);
  w << 1.05, 0.97, 1.0, 0.03, 0.0, 0.0;  // off-diagonal χ² 9 > 6
  c = choose_soft_iron_model(w, C);
  EXPECT_EQ(c.model, SoftIronModel::kFull);
  EXPECT_NEAR(c.chi2_off_diagonal, 9.0, 1e-9);
  EXPECT_EQ(soft_iron_model_from_name(soft_iron_model_name(SoftIronModel::kDiagonal)), SoftIronModel::kDiagonal);
  EXPECT_THROW(soft_iron_model_from_name("sphere"), std::invalid_argument);
}

TEST(SoftIronModel, ConditioningIsTheGaussianOnTheConstraint) {
  // A random positive-definite P and x: conditioned on the scale model,
  // W = s·I exactly, and the result is the dense formula's.
  std::srand(3);
  const StateCov R = StateCov::Random();
  const StateCov P = R * R.transpose() + StateCov::Identity();
  const StateVec x = StateVec::Random();
  StateVec xc = x;
  StateCov Pc = P;
  ASSERT_TRUE(condition_on_soft_iron_model<kStateDim>(SoftIronModel::kScale, kIdxW, &xc, &Pc));
  EXPECT_NEAR(xc[kIdxW], xc[kIdxW + 1], 1e-12);
  EXPECT_NEAR(xc[kIdxW + 1], xc[kIdxW + 2], 1e-12);
  for (int i = 3; i < 6; ++i) EXPECT_NEAR(xc[kIdxW + i], 0.0, 1e-12);
  Eigen::Matrix<double, 5, kStateDim> A = Eigen::Matrix<double, 5, kStateDim>::Zero();
  A(0, kIdxW) = 1, A(0, kIdxW + 1) = -1, A(1, kIdxW + 1) = 1, A(1, kIdxW + 2) = -1;
  A.block<3, 3>(2, kIdxW + 3).setIdentity();
  const Eigen::Matrix<double, kStateDim, 5> K = P * A.transpose() * (A * P * A.transpose()).inverse();
  EXPECT_LT((xc - (x - K * A * x)).norm(), 1e-9);
  EXPECT_LT((Pc - (P - K * A * P)).norm(), 1e-9);
  EXPECT_LT((A * Pc * A.transpose()).norm(), 1e-9);  // no variance left along the constraint
}

// 6 s of a phone call with hard iron only: the EKF's output and final
// estimate use the scale model (σ of the independent simulated readings
// is the filter's own), and are closer to the truth than the full model's.
TEST(SoftIronModel, EkfOutputOnShortGentleMotion) {
  SimConfig c;
  c.motion = Motion::kPhoneCall;
  c.duration = 6.0;
  c.seed = 2;
  c.W = Mat3d::Identity();
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  CalibrationOptions o;
  o.config.ekf.field_strength = c.field_strength;
  o.config.mag_time_offset = 0.0;
  o.estimate_time_offset = false;
  const CalibrationResult a = calibrate_log(log, o);
  o.config.ekf.soft_iron_model = SoftIronModel::kFull;
  const CalibrationResult f = calibrate_log(log, o);
  ASSERT_TRUE(a.usable && f.usable) << a.message << " / " << f.message;
  EXPECT_NE(a.soft_iron_model, "full");
  ASSERT_TRUE(a.chi2_anisotropy.has_value());
  EXPECT_EQ(f.soft_iron_model, "full");
  EXPECT_FALSE(f.chi2_anisotropy.has_value());
  EXPECT_LT((a.V - s.V).norm(), (f.V - s.V).norm());
  EXPECT_LT(Vec3d(a.W(0, 1), a.W(0, 2), a.W(1, 2)).cwiseAbs().maxCoeff(), 1e-9);
  // The per-row output of the last rows: the reduced model's.
  double err_a = 0.0, err_f = 0.0;
  int n = 0;
  for (std::size_t i = log.size() / 2; i < log.size(); ++i) {
    if (!a.has_cal[i]) continue;
    const Vec3d truth = s.W.inverse() * (log.mag[i] - s.V);
    err_a += (a.cal[i] - truth).squaredNorm();
    err_f += (f.cal[i] - truth).squaredNorm();
    ++n;
  }
  ASSERT_GT(n, 100);
  EXPECT_LT(err_a, err_f);
  // The per-row path's w, V (spelt out for speed) are the state's Gaussian
  // conditioned on the model.
  CalibratorConfig auto_cfg = o.config;
  auto_cfg.ekf.soft_iron_model = SoftIronModel::kAuto;
  Calibrator run(auto_cfg);
  int compared = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) run.update_imu(log.t[i], log.gyr[i], log.acc[i]);
    if (!log.has_mag[i]) continue;
    run.update_mag(log.t[i], log.mag[i]);
    const EkfState& st = run.ekf().state();
    if (st.out_age != 0 || st.out_model == SoftIronModel::kFull || st.in_init_window) continue;
    StateVec x = st.x;  // chosen at this update: compare
    StateCov P = st.P;
    ASSERT_TRUE(condition_on_soft_iron_model<kStateDim>(st.out_model, kIdxW, &x, &P));
    EXPECT_LT((st.out_w - x.segment<6>(kIdxW)).norm(), 1e-12);
    EXPECT_LT((st.out_V - x.segment<3>(kIdxV)).norm(), 1e-9);
    ++compared;
  }
  EXPECT_GE(compared, 5);
}

}  // namespace
}  // namespace ironcal
