#include "ironcal/ekf.h"

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <new>
#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/calibrate.h"
#include "ironcal/residuals.h"
#include "ironcal/rotation.h"
#include "ironcal/simulator.h"
#include "test_util.h"


namespace ironcal {
namespace {

using test::RelativelyNear;

SimLog sim(Motion m, double duration, std::uint32_t seed = 1) {
  SimConfig c;
  c.motion = m;
  c.duration = duration;
  c.seed = seed;
  return simulate(c);
}

CalibrationResult run(const SimLog& s, Method m, std::optional<double> F = std::nullopt) {
  CalibrationOptions o;
  o.method = m;
  o.config.ekf.field_strength = F;
  return calibrate_log(to_sensor_log(s), o);
}

// Truth W in the det W = 1 gauge the EKF reports by default.
Mat3d unit_det(const Mat3d& W) { return W / std::cbrt(W.determinant()); }

TEST(MagEkf, RecoversWAndVFromFigure8) {
  const SimLog s = sim(Motion::kFigure8, 60.0);
  const CalibrationResult r = run(s, Method::kEkf);
  ASSERT_TRUE(r.usable) << r.message;
  // 6000 readings of σm = 0.84 µT over the whole sphere: the batch bound on V
  // is ~0.025 µT per axis (Python scipy check); the EKF, whose dR carries
  // the filter's tilt corrections, is within 0.1 µT (measured 0.03–0.08 over
  // seeds 1–3). 0.2 µT and 0.01 in W leave room and still fail a wrong gauge,
  // a missing soft iron or a lagged dR.
  EXPECT_LT((r.V - s.V).norm(), 0.2);
  EXPECT_LT((r.W - unit_det(s.W)).cwiseAbs().maxCoeff(), 0.01);
  EXPECT_TRUE(r.undetermined.empty());
  // Calibrated |Bc| spread is the sensor noise: σm/√1 per sample ≈ 0.84 µT RMS.
  EXPECT_LT(r.rms_after, 1.0);
  EXPECT_GT(r.rms_before, 20.0);
}

TEST(MagEkf, RecoversWAndVFromPhoneCallWhereEllipsoidFitFails) {
  const SimLog s = sim(Motion::kPhoneCall, 60.0);
  const CalibrationResult ekf = run(s, Method::kEkf, 52.6);
  const CalibrationResult ell = run(s, Method::kEllipsoid, 52.6);
  ASSERT_TRUE(ekf.usable) << ekf.message;
  // Limited rotation: the batch σ of V is ~0.2 µT per axis; the filter-fed
  // EKF measured 0.3–0.95 µT over seeds 1–3, so 1.5 µT (the core issue's
  // real-data target) with W within 0.03.
  EXPECT_LT((ekf.V - s.V).norm(), 1.5);
  EXPECT_LT((ekf.W - s.W).cwiseAbs().maxCoeff(), 0.03);
  EXPECT_LT((ekf.W - s.W).norm(), 0.5 * (Mat3d::Identity() - s.W).norm());  // far better than W = I
  // The ellipsoid fit sees a patch of the sphere and lands far off (measured: 30 µT).
  const double ell_err = ell.usable ? (ell.V - s.V).norm() : INFINITY;
  EXPECT_GT(ell_err, 5.0 * (ekf.V - s.V).norm());
}

TEST(MagEkf, CovarianceIsConsistentWhenDeltaRIsExact) {
  // With dR from the noise-free truth the EKF's only error source is the
  // modelled magnetometer noise, so the normalised error of V (3 dof) over
  // seeds must follow χ²(3): the mean NEES of 8 runs is χ²(24)/8, whose
  // 99.9 % interval is [0.932, 6.685] (scipy.stats.chi2.ppf(0.0005 and
  // 0.9995, 24) / 8), here rounded outwards to [0.9, 6.7].
  double nees = 0.0;
  const int runs = 8;
  for (int seed = 1; seed <= runs; ++seed) {
    const SimLog s = sim(Motion::kFigure8, 30.0, static_cast<std::uint32_t>(seed));
    MagEkf ekf;
    for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
      if (j > 0) {
        ekf.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 1.0 / 100.0);
      }
      ekf.update(s.mag[j]);
    }
    const Vec3d e = ekf.V() - s.V;
    const Mat3d P_V = ekf.P().block<3, 3>(kIdxV, kIdxV);
    nees += e.dot(P_V.ldlt().solve(e));
  }
  nees /= runs;
  EXPECT_GT(nees, 0.9);
  EXPECT_LT(nees, 6.7);
  std::cout << "mean NEES of V over " << runs << " runs: " << nees << "\n";
}

TEST(MagEkf, GaugesHoldOnOutput) {
  const SimLog s = sim(Motion::kFigure8, 20.0);
  const CalibrationResult det = run(s, Method::kEkf);
  EXPECT_EQ(det.gauge, Gauge::kUnitDeterminant);
  EXPECT_NEAR(det.W.determinant(), 1.0, 1e-12);
  const CalibrationResult fs = run(s, Method::kEkf, 52.6);
  EXPECT_EQ(fs.gauge, Gauge::kFieldStrength);
  EXPECT_DOUBLE_EQ(fs.field_strength, 52.6);
  // W differs between gauges by a scale only; V is the same in every gauge.
  const double scale = fs.W(0, 0) / det.W(0, 0);
  EXPECT_THAT(fs.W, RelativelyNear(Mat3d(scale * det.W), 1e-9));
  EXPECT_THAT(fs.V, RelativelyNear(det.V, 1e-9));
}

TEST(ApplyGauge, CovarianceMapsThroughTheJacobianOfTheRescaling) {
  StateVec x;
  x << 10, 20, -40, 1.1, 0.9, 1.05, 0.02, -0.03, 0.01, 5, 6, 7;
  for (bool fs : {false, true}) {
    EkfConfig c;
    if (fs) c.field_strength = 50.0;
    const StateCov I = StateCov::Identity();
    StateCov J;
    for (int k = 0; k < kStateDim; ++k) {
      StateVec a = x, b = x;
      a[k] += 1e-6;
      b[k] -= 1e-6;
      J.col(k) = (apply_gauge(a, I, c).x - apply_gauge(b, I, c).x) / 2e-6;
    }
    // Central difference of a smooth map: truncation ~h², round-off ~ε/h ≈ 1e-10.
    EXPECT_THAT(apply_gauge(x, I, c).P, RelativelyNear(StateCov(J * J.transpose()), 1e-7));
    const GaugedEstimate g = apply_gauge(x, I, c);
    if (fs) {
      EXPECT_NEAR(g.x.segment<3>(kIdxBc).norm(), 50.0, 1e-12);
    } else {
      EXPECT_NEAR(soft_iron_matrix(g.x.data() + kIdxW).determinant(), 1.0, 1e-12);
    }
  }
}

TEST(MagEkf, GyroOnlyEkfDriftsMoreUnderGyroBias) {
  // The paper's stability experiment: calibrate while moving, then rest for
  // 10 minutes with an added gyro bias of 0.5 °/s on every axis. Drift is
  // the largest change, over the rest, of the calibration applied to one
  // fixed noise-free reading (the sensor noise would otherwise dominate:
  // ~5.8 µT max over 60 000 noisy samples).
  SimConfig c;
  c.motion = Motion::kFigure8;
  c.duration = 60.0;
  c.rest_after = 600.0;
  c.gyro_bias = Vec3d::Constant(0.5 * M_PI / 180.0);
  const SimLog s = simulate(c);
  const Vec3d Bp_fixed = s.W * s.Bc.back() + s.V;
  auto drift = [&](bool use_accelerometer) {
    CalibratorConfig cfg;
    cfg.filter.use_accelerometer = use_accelerometer;
    Calibrator cal(cfg);
    std::size_t j = 0;
    Vec3d first = Vec3d::Zero();
    double d = 0.0;
    for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
      cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
      for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
        cal.update_mag(s.t_mag[j], s.mag[j]);
        if (s.t_mag[j] < 62.0) continue;
        const Vec3d out = cal.ekf().calibrate(Bp_fixed);
        if (d == 0.0 && first.isZero()) first = out;
        d = std::max(d, (out - first).norm());
      }
    }
    return d;
  };
  const double d_filter = drift(true);
  const double d_gyro = drift(false);
  std::cout << "drift over 10 min rest, 0.5 deg/s bias: filter-fed " << d_filter
            << " uT, gyro-only " << d_gyro << " uT\n";
  // Paper: 4.12 µT (filter-fed) vs 11.10 µT (gyro only), sensor noise included.
  EXPECT_LT(d_filter, 1.0) << "gyro-only drift " << d_gyro;
  EXPECT_GT(d_gyro, 2.0 * d_filter) << "filter-fed drift " << d_filter;
}

TEST(MagEkf, MagnetometerAtAnotherRateThanTheImu) {
  // 200 Hz IMU, 37 Hz magnetometer: most readings fall between IMU samples,
  // and the Calibrator extrapolates the attitude to each of them.
  SimConfig c;
  c.duration = 60.0;
  c.imu_rate = 200.0;
  c.mag_rate = 37.0;
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  std::size_t mag_only_rows = 0;
  for (std::size_t i = 0; i < log.size(); ++i) mag_only_rows += log.has_mag[i] && !log.has_imu[i];
  ASSERT_GT(mag_only_rows, s.t_mag.size() / 2);
  const CalibrationResult r = calibrate_log(log, CalibrationOptions());
  EXPECT_EQ(r.mag_counts[UpdateStatus::kUsed] + r.mag_counts[UpdateStatus::kInitialized] +
                r.mag_counts[UpdateStatus::kSkippedNotInitialized],
            s.t_mag.size());
  // 2200 readings over the sphere: like the 100 Hz figure-8 case, within 0.3 µT.
  EXPECT_LT((r.V - s.V).norm(), 0.3);
}

TEST(MagEkf, RandomWalkOfWAndVOpensTheirCovariance) {
  EkfConfig c;
  c.init_window.reset();
  c.V_random_walk = 0.5;   // µT/√s
  c.w_random_walk = 0.01;  // 1/√s
  MagEkf ekf(c);
  ekf.update(Vec3d(10, 20, 30));
  const StateCov P0 = ekf.state().P;
  ASSERT_TRUE(ekf.predict(Mat3d::Identity(), 4.0));
  // Δt = 4 s: variance grows by q²·Δt = 1 µT² on each V, 4e-4 on each w.
  EXPECT_NEAR(ekf.state().P(kIdxV, kIdxV) - P0(kIdxV, kIdxV), 1.0, 1e-9);
  EXPECT_NEAR(ekf.state().P(kIdxW, kIdxW) - P0(kIdxW, kIdxW), 4e-4, 1e-12);
  EkfConfig constant;  // unset: W and V rows untouched by predict
  constant.init_window.reset();
  constant.w_random_walk.reset();
  constant.V_random_walk.reset();
  MagEkf off(constant);
  off.update(Vec3d(10, 20, 30));
  const StateCov Q0 = off.state().P;
  off.predict(Mat3d::Identity(), 4.0);
  const bool unchanged = off.state().P.bottomRightCorner<9, 9>() == Q0.bottomRightCorner<9, 9>();
  EXPECT_TRUE(unchanged);
}

TEST(MagEkf, NonFiniteInputLeavesStateUntouched) {
  const SimLog s = sim(Motion::kFigure8, 5.0);
  MagEkf ekf;
  for (std::size_t j = 0; j < 100; ++j) {
    if (j > 0) ekf.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
    ekf.update(s.mag[j]);
  }
  const EkfState before = ekf.state();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(ekf.update(Vec3d(nan, 1, 2)), UpdateStatus::kSkippedNonFinite);
  EXPECT_FALSE(ekf.predict(Mat3d::Constant(nan), 0.01));
  EXPECT_FALSE(ekf.predict(Mat3d::Identity(), -1.0));
  EXPECT_FALSE(ekf.predict(Mat3d::Identity(), 0.01, nan));
  EXPECT_EQ(ekf.state().x, before.x);
  EXPECT_EQ(ekf.state().P, before.P);
  EXPECT_EQ(ekf.stats()[UpdateStatus::kSkippedNonFinite], 1u);
}

TEST(MagEkf, StateSaveRestoreReproducesTheRunFromInsideTheStartUpWindow) {
  const SimLog s = sim(Motion::kPhoneCall, 10.0);
  MagEkf a;
  std::size_t j = 0;
  for (; j < 50; ++j) {
    if (j > 0) a.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
    a.update(s.mag[j]);
  }
  ASSERT_TRUE(a.state().in_init_window);  // saved mid-window: the window is part of the state
  const EkfState saved = a.state();
  MagEkf b;
  b.set_state(saved);
  for (std::size_t k = j; k < s.t_mag.size(); ++k) {
    const Mat3d dR = MahonyFilter::delta_R(s.q_es_mag[k - 1], s.q_es_mag[k]);
    a.predict(dR, 0.01);
    b.predict(dR, 0.01);
    a.update(s.mag[k]);
    b.update(s.mag[k]);
  }
  EXPECT_EQ(a.state().x, b.state().x);
  EXPECT_EQ(a.state().P, b.state().P);
  EXPECT_EQ(a.stats().total(), b.stats().total());
  EXPECT_FALSE(a.state().in_init_window);
}

TEST(MagEkf, SetCalibrationKeepsThePredictedReadingAndItsPreparedHalvesAreBitIdentical) {
  using Cov9 = Eigen::Matrix<double, 9, 9>;
  MagEkf fresh;
  EXPECT_FALSE(fresh.set_calibration(Mat3d::Identity(), Vec3d::Zero(), Cov9::Identity()));  // before the first update
  const SimLog s = sim(Motion::kFigure8, 20.0);
  MagEkf a;
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (j > 0) a.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
    a.update(s.mag[j]);
  }
  const Vec3d Bp_pred = a.W() * a.Bc() + a.V();  // gauge-free
  // The truth, known closely: the full model; W = I known loosely: the
  // scale model, unless the EKF's output has already had more parameters
  // (EkfState::out_least), which a hand-back does not take back.
  struct Case {
    Mat3d W;
    double sigma_w;
    SoftIronModel least, expected;
  };
  const Case cases[] = {{unit_det(s.W), 1e-3, SoftIronModel::kScale, SoftIronModel::kFull},
                        {Mat3d::Identity(), 0.05, SoftIronModel::kScale, SoftIronModel::kScale},
                        {Mat3d::Identity(), 0.05, SoftIronModel::kDiagonal, SoftIronModel::kDiagonal},
                        {Mat3d::Identity(), 0.05, SoftIronModel::kFull, SoftIronModel::kFull}};
  for (const Case& k : cases) {
    const Mat3d& W = k.W;
    Cov9 cov = Cov9::Identity() * k.sigma_w * k.sigma_w;
    cov.bottomRightCorner<3, 3>() = 0.04 * Mat3d::Identity();
    EkfState st = a.state();
    st.out_least = k.least;
    MagEkf whole = a, halves = a;
    whole.set_state(st);
    halves.set_state(st);
    ASSERT_TRUE(whole.set_calibration(W, s.V, cov));
    const PreparedCalibration p = MagEkf::prepare_calibration(halves.config(), W, s.V, cov);
    ASSERT_TRUE(p.ok);
    ASSERT_TRUE(halves.set_calibration(p));
    EXPECT_EQ(whole.state().x, halves.state().x);
    EXPECT_EQ(whole.state().P, halves.state().P);
    EXPECT_EQ(whole.state().out_model, k.expected);
    EXPECT_EQ(halves.state().out_model, k.expected);
    EXPECT_EQ(whole.state().out_least, k.expected);
    if (k.expected != SoftIronModel::kFull) {
      EXPECT_EQ(whole.state().out_w, halves.state().out_w);
      EXPECT_EQ(whole.state().out_V, halves.state().out_V);
      // The handed-back Gaussian conditioned on that model.
      StateVec x = StateVec::Zero();
      StateCov P = StateCov::Identity();
      x.segment<6>(kIdxW) = soft_iron_params(W);
      x.segment<3>(kIdxV) = s.V;
      P.bottomRightCorner<9, 9>() = cov;
      ASSERT_TRUE(condition_on_soft_iron_model<kStateDim>(k.expected, kIdxW, &x, &P));
      EXPECT_LT((whole.state().out_w - x.segment<6>(kIdxW)).norm(), 1e-12);
      EXPECT_LT((whole.state().out_V - x.segment<3>(kIdxV)).norm(), 1e-12);
    }
    EXPECT_LT((whole.W() - W).norm(), 1e-12);
    EXPECT_EQ(whole.V(), s.V);
    EXPECT_LT((whole.W() * whole.Bc() + whole.V() - Bp_pred).norm(), 1e-9);
    EXPECT_NEAR(whole.sigma_V().x(), 0.2, 1e-12);
    EXPECT_FALSE(whole.state().in_init_window);
  }
  // Refused, the state untouched: a covariance that is not positive
  // definite, a singular W, a non-finite V.
  Cov9 bad = Cov9::Identity();
  bad(0, 0) = -1.0;
  Mat3d singular = Mat3d::Identity();
  singular(2, 2) = 0.0;
  const Vec3d nan_V(std::numeric_limits<double>::quiet_NaN(), 0, 0);
  MagEkf b = a;
  EXPECT_FALSE(MagEkf::prepare_calibration(b.config(), Mat3d::Identity(), s.V, bad).ok);
  EXPECT_FALSE(MagEkf::prepare_calibration(b.config(), singular, s.V, Cov9::Identity()).ok);
  EXPECT_FALSE(MagEkf::prepare_calibration(b.config(), Mat3d::Identity(), nan_V, Cov9::Identity()).ok);
  EXPECT_FALSE(b.set_calibration(Mat3d::Identity(), s.V, bad));
  EXPECT_FALSE(b.set_calibration(PreparedCalibration()));
  EXPECT_EQ(b.state().x, a.state().x);
  EXPECT_EQ(b.state().P, a.state().P);
}

TEST(MagEkf, ChiSquareGateRejectsADisturbance) {
  const SimLog s = sim(Motion::kFigure8, 30.0);
  EkfConfig c;
  c.chi2_gate = 16.27;  // χ²(3) 99.9 %
  MagEkf ekf(c);
  int gated = 0;
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (j > 0) ekf.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
    Vec3d Bp = s.mag[j];
    const bool disturbed = s.t_mag[j] > 20.0 && s.t_mag[j] < 22.0;
    if (disturbed) Bp += Vec3d(30, 0, 0);  // a magnet passing by
    if (ekf.update(Bp) == UpdateStatus::kGatedDisturbance && disturbed) ++gated;
  }
  EXPECT_GT(gated, 190);  // of 200 disturbed readings
  EXPECT_LT((ekf.V() - s.V).norm(), 0.2);
}

TEST(EkfConfig, ValidateNamesFieldAndValue) {
  EkfConfig c;
  c.sigma_m = -1.0;
  EXPECT_THAT([&] { c.validate(); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  ::testing::HasSubstr("EkfConfig.sigma_m must be > 0 (got -1")));
  EkfConfig d;
  d.field_strength = 0.0;
  EXPECT_THROW(MagEkf{d}, std::invalid_argument);
  EkfConfig e;
  e.w0.setZero();
  EXPECT_THROW(e.validate(), std::invalid_argument);
  EkfConfig f;
  f.full_weight_rate = -0.1;
  EXPECT_THAT([&] { f.validate(); }, ::testing::ThrowsMessage<std::invalid_argument>(
                                         ::testing::HasSubstr("EkfConfig.full_weight_rate must be >= 0")));
}

}  // namespace
}  // namespace ironcal

namespace ironcal {
namespace {

TEST(MagEkf, HandExpandedUpdateEqualsTheDenseKalmanUpdateOfTheSharedModel) {
  // The recursive update takes P·Hᵀ apart for speed; here it is pinned to
  // the textbook update with H = mag_jacobians(Bc, w).H() and the residual
  // of predict_raw (residuals.h), from the same state.
  const SimLog s = sim(Motion::kFigure8, 30.0);
  MagEkf ekf;
  std::size_t j = 0;
  for (; j < s.t_mag.size() && (j < 50 || ekf.state().in_init_window); ++j) {
    if (j > 0) ekf.predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
    ekf.update(s.mag[j]);
  }
  ASSERT_LT(j + 40, s.t_mag.size());
  for (std::size_t k = j; k < j + 40; ++k) {
    // The last 20 at a hundredth of the rotation rate: weights below 1.
    const double slow = k < j + 20 ? 1.0 : 0.01;
    const Mat3d dR = so3_exp(slow * so3_log(MahonyFilter::delta_R(s.q_es_mag[k - 1], s.q_es_mag[k])));
    ekf.predict(dR, 0.01);
    const double weight = ekf.reading_weight();
    if (k == j + 39) {
      EXPECT_LT(weight, 0.9);
    }
    const EkfState before = ekf.state();
    ASSERT_EQ(ekf.update(s.mag[k]), UpdateStatus::kUsed);
    const StateVec& x = before.x;
    const StateCov& P = before.P;
    const Vec3d Bc = x.segment<3>(kIdxBc);
    const Vec6d w = x.segment<6>(kIdxW);
    const Eigen::Matrix<double, 3, kStateDim> H = mag_jacobians(Bc, w).H();
    const Vec3d y = s.mag[k] - predict_raw(w.data(), x.data() + kIdxV, Bc);
    // The reading's variance σm²/weight (EkfConfig::full_weight_rate); the
    // NIS against σm² alone.
    const double r0 = ekf.config().sigma_m * ekf.config().sigma_m;
    const double r = r0 / weight;
    const Mat3d S0 = H * P * H.transpose() + r0 * Mat3d::Identity();
    const Mat3d S = H * P * H.transpose() + r * Mat3d::Identity();
    const Eigen::Matrix<double, kStateDim, 3> K = P * H.transpose() * S.inverse();
    const StateVec x_ref = x + K * y;
    const StateCov I_KH = StateCov::Identity() - K * H;
    const StateCov P_ref = I_KH * P * I_KH.transpose() + r * K * K.transpose();  // Joseph form
    EXPECT_LT((ekf.state().x - x_ref).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + x_ref.cwiseAbs().maxCoeff())) << k;
    EXPECT_LT((ekf.state().P - P_ref).cwiseAbs().maxCoeff(), 1e-9 * (1.0 + P_ref.cwiseAbs().maxCoeff())) << k;
    EXPECT_TRUE(ekf.state().P == ekf.state().P.transpose()) << "P exactly symmetric, " << k;
    EXPECT_NEAR(ekf.state().last_nis, y.dot(S0.inverse() * y), 1e-9 * (1.0 + ekf.state().last_nis)) << k;
  }
}

TEST(MagEkf, AReadingWeighsByTheRotationRateAndARestAsOneAttitude) {
  // The weight follows the rotation rate averaged over kRateTimeConstant.
  MagEkf ekf;
  ekf.update(Vec3d(20, 0, -40));
  const Mat3d turn = so3_exp(Vec3d(0, 0, 0.05 * 0.01));  // 0.05 rad/s at 100 Hz
  for (int k = 0; k < 200; ++k) ekf.predict(turn, 0.01);
  EXPECT_NEAR(ekf.reading_weight(), 0.5, 1e-9);
  for (int k = 0; k < 200; ++k) ekf.predict(Mat3d::Identity(), 0.01);
  EXPECT_EQ(ekf.reading_weight(), kMinRotationWeight);
  EkfConfig off;
  off.full_weight_rate = 0.0;
  MagEkf unweighted(off);
  unweighted.update(Vec3d(20, 0, -40));
  unweighted.predict(Mat3d::Identity(), 0.01);
  EXPECT_EQ(unweighted.reading_weight(), 1.0);

  // A minute at rest after 30 s of figure 8: weighed, it adds about as much
  // information on V as the last readings in motion (the rate average
  // decays over ~20 readings), a twentieth of what it adds unweighed.
  const SimLog s = sim(Motion::kFigure8, 30.0);
  MagEkf weighted;
  for (MagEkf* e : {&weighted, &unweighted}) {
    for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
      if (j > 0) e->predict(MahonyFilter::delta_R(s.q_es_mag[j - 1], s.q_es_mag[j]), 0.01);
      e->update(s.mag[j]);
    }
    ASSERT_FALSE(e->state().in_init_window);
  }
  const double info_before_w = weighted.P().block<3, 3>(kIdxV, kIdxV).inverse().trace();
  const double info_before_u = unweighted.P().block<3, 3>(kIdxV, kIdxV).inverse().trace();
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, weighted.config().sigma_m);
  const Vec3d Bp_rest = s.mag.back();
  double nis_w = 0.0, nis_u = 0.0;
  for (int k = 0; k < 6000; ++k) {
    Vec3d Bp = Bp_rest + Vec3d(noise(rng), noise(rng), noise(rng));
    if (k == 5999) Bp += Vec3d(30, 0, 0);  // a magnet attached at rest
    for (MagEkf* e : {&weighted, &unweighted}) {
      e->predict(Mat3d::Identity(), 0.01);
      e->update(Bp);
    }
    if (k == 5999) {
      nis_w = weighted.state().last_nis;
      nis_u = unweighted.state().last_nis;
    }
  }
  const double gain_w = weighted.P().block<3, 3>(kIdxV, kIdxV).inverse().trace() - info_before_w;
  const double gain_u = unweighted.P().block<3, 3>(kIdxV, kIdxV).inverse().trace() - info_before_u;
  EXPECT_GT(gain_u, 0.0);
  EXPECT_LT(gain_w, 0.1 * gain_u);
  // The NIS is measured against σm whatever the weight: the magnet is as
  // surprising at rest as in motion (the change detector and the gate rely
  // on it).
  EXPECT_GT(nis_w, 100.0);
  EXPECT_GT(nis_u, 100.0);
}

}  // namespace
}  // namespace ironcal
