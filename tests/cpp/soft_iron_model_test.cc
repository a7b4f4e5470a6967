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

// 6 s of phone calls with hard iron only (12 seeds): the EKF's output and
// final estimate use the scale model. Its V is closer to the truth than the
// full model's over the seeds together (seed by seed it is not always), and
// its per-row output within 5 % of the full model's.
TEST(SoftIronModel, EkfOutputOnShortGentleMotion) {
  double dV_a = 0.0, dV_f = 0.0, rows_a = 0.0, rows_f = 0.0;
  SensorLog log2;  // seed 2's, for the conditioning check below
  CalibrationOptions o;
  for (int seed = 1; seed <= 12; ++seed) {
    SimConfig c;
    c.motion = Motion::kPhoneCall;
    c.duration = 6.0;
    c.seed = static_cast<std::uint32_t>(seed);
    c.W = Mat3d::Identity();
    const SimLog s = simulate(c);
    const SensorLog log = to_sensor_log(s);
    if (seed == 2) log2 = log;
    o = CalibrationOptions();
    o.config.ekf.field_strength = c.field_strength;
    o.config.mag_time_offset = 0.0;
    o.estimate_time_offset = false;
    const CalibrationResult a = calibrate_log(log, o);
    o.config.ekf.soft_iron_model = SoftIronModel::kFull;
    const CalibrationResult f = calibrate_log(log, o);
    ASSERT_TRUE(a.usable && f.usable) << seed << ": " << a.message << " / " << f.message;
    EXPECT_NE(a.soft_iron_model, "full") << seed;
    ASSERT_TRUE(a.chi2_anisotropy.has_value());
    EXPECT_EQ(f.soft_iron_model, "full");
    EXPECT_FALSE(f.chi2_anisotropy.has_value());
    EXPECT_LT(Vec3d(a.W(0, 1), a.W(0, 2), a.W(1, 2)).cwiseAbs().maxCoeff(), 1e-9);
    dV_a += (a.V - s.V).norm();
    dV_f += (f.V - s.V).norm();
    // The per-row output of the last rows: the reduced model's.
    int n = 0;
    for (std::size_t i = log.size() / 2; i < log.size(); ++i) {
      if (!a.has_cal[i]) continue;
      const Vec3d truth = s.W.inverse() * (log.mag[i] - s.V);
      rows_a += (a.cal[i] - truth).squaredNorm();
      rows_f += (f.cal[i] - truth).squaredNorm();
      ++n;
    }
    ASSERT_GT(n, 100);
  }
  EXPECT_LT(dV_a, 0.8 * dV_f);     // measured: 7.5 against 10.9 uT
  EXPECT_LT(rows_a, 1.05 * rows_f);  // measured: 1.02 of the full model's
  // The per-row path's w, V (spelt out for speed) are the state's Gaussian
  // conditioned on the model.
  CalibratorConfig auto_cfg = o.config;
  auto_cfg.ekf.soft_iron_model = SoftIronModel::kAuto;
  Calibrator run(auto_cfg);
  const SensorLog& log = log2;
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

// The EKF's auto output never goes back to fewer parameters of W than it
// has chosen once (EkfConfig::soft_iron_model): on a simulated phone call
// (seed 2) the Wald statistic of the off-diagonals sits near its threshold
// and, chosen afresh each time, the output would flip between the diagonal
// and the full model.
TEST(SoftIronModel, TheEkfOutputKeepsTheParametersItHasChosen) {
  SimConfig c;
  c.motion = Motion::kPhoneCall;
  c.duration = 30.0;
  c.rest_before = 10.0;
  c.seed = 2;
  const SensorLog log = to_sensor_log(simulate(c));
  CalibratorConfig cfg;
  cfg.mag_time_offset = 0.0;
  Calibrator run(cfg);
  int choices = 0, held = 0, last = 0, age = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) run.update_imu(log.t[i], log.gyr[i], log.acc[i]);
    if (!log.has_mag[i]) continue;
    run.update_mag(log.t[i], log.mag[i]);
    const EkfState& st = run.ekf().state();
    if (!st.initialized || st.in_init_window) continue;
    ASSERT_EQ(run.changes(ChangeEvent::Kind::kReopened), 0u);  // one epoch
    const bool chosen = st.out_age == 0 && age > 0;  // every kOutputModelEvery updates
    age = st.out_age;
    if (chosen) ++choices;
    if (choices == 0) continue;  // full from the start-up window's closing to the first choice
    const int k = soft_iron_parameters(st.out_model);
    EXPECT_GE(k, last) << "t " << log.t[i];
    last = k;
    if (!chosen) continue;
    const SoftIronModel afresh =
        choose_soft_iron_model(Vec6d(st.x.segment<6>(kIdxW)), Eigen::Matrix<double, 6, 6>(st.P.block<6, 6>(kIdxW, kIdxW)))
            .model;
    if (soft_iron_parameters(afresh) < k) ++held;
  }
  EXPECT_GT(choices, 20);
  EXPECT_GE(held, 1);  // the rule acted
  EXPECT_EQ(last, 6);
}

}  // namespace
}  // namespace ironcal
