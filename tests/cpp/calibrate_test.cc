// End-to-end checks on real BROAD logs (trimmed copies in tests/data, see
// tests/data/ATTRIBUTION.md) and on bad input rows.
#include "ironcal/calibrate.h"
#include "ironcal/residuals.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/log_csv.h"
#include "ironcal/simulator.h"
#include "test_util.h"

namespace ironcal {
namespace {

using test::RelativelyNear;
constexpr double kRadPerDeg = M_PI / 180.0;

const SensorLog& broad02() {
  static const SensorLog log = read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"));
  return log;
}

TEST(Conventions, BroadReferenceOrientationIsSensorToEnu) {
  // At rest (35-40 s of trial 02) the accelerometer rotated into the earth
  // frame reads +g up, and the magnetometer rotated into the earth frame is
  // the lab field [0, 15.7, −41.5] µT (ENU: north and down), whatever the
  // attitude: so the reference quaternion is R_es and Bc = R_esᵀ·m_e.
  const SensorLog& log = broad02();
  Vec3d acc_e = Vec3d::Zero(), mag_e = Vec3d::Zero();
  int n = 0;
  std::vector<Vec3d> mags;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (!log.has_ref[i] || !log.has_mag[i]) continue;
    const Vec3d m = log.ref_q_es[i] * log.mag[i];
    mags.push_back(m);
    if (log.t[i] < 40.0) {
      acc_e += log.ref_q_es[i] * log.acc[i];
      ++n;
    }
    mag_e += m;
  }
  ASSERT_GT(n, 100);
  acc_e /= n;
  mag_e /= static_cast<double>(mags.size());
  EXPECT_NEAR(acc_e.z(), 9.81, 0.05);
  EXPECT_LT(acc_e.head<2>().norm(), 0.2);
  // Moving part included: the world field stays within a few µT of the lab
  // field (sensor noise 0.7 µT, reference orientation error ~1-2°).
  EXPECT_THAT(mag_e, RelativelyNear(Vec3d(0.0, 15.7, -41.5), 0.05));
  double spread = 0;
  for (const auto& m : mags) spread += (m - mag_e).squaredNorm();
  EXPECT_LT(std::sqrt(spread / mags.size()), 2.5);
}

TEST(CalibrateLog, EkfRecoversPaperDistortionOnRealBroad02) {
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SensorLog log = test::distort(broad02(), W, V);
  CalibrationOptions o;
  o.config.ekf.field_strength = 44.3;  // the lab field, shared/data/README.md
  const CalibrationResult r = calibrate_log(log, o);
  ASSERT_TRUE(r.usable) << r.message;
  // The undistorted log is itself calibrated only to ~0.5 µT (an ellipsoid
  // fit of it finds an offset of that size), so V is known to ~0.5 µT; the
  // core issue's target is 1.5 µT. Measured: 0.92 µT.
  EXPECT_LT((r.V - V).norm(), 1.5);
  // Measured 0.034 (largest element). It moves by ±0.004 with where the
  // start-up window hands over, and is 5.6 of the EKF's (inflated) σ: on
  // real motion the recursion's σ of W is too small (attitude errors are
  // not white), an open problem.
  EXPECT_LT((r.W - W).cwiseAbs().maxCoeff(), 0.035);
  // W = I is 0.037 off in its largest element: the estimate must beat it
  // as a whole (Frobenius norm), not only element by element.
  const double e_W = (r.W - W).norm(), e_I = (Mat3d::Identity() - W).norm();
  std::cout << "|W - W_true|_F = " << e_W << " (W = I: " << e_I << ")\n";
  EXPECT_LT(e_W, 0.75 * e_I);
  // |Bc| spread: the undistorted floor on this piece is 0.85 µT; target 1.3×.
  const CalibrationResult raw = [&] {
    CalibrationOptions e;
    e.method = Method::kEllipsoid;
    e.config.ekf.field_strength = 44.3;
    return calibrate_log(broad02(), e);
  }();
  EXPECT_LT(r.rms_after, 1.3 * raw.rms_before);
  ASSERT_TRUE(r.world_rms_angle_after.has_value());
  EXPECT_LT(*r.world_rms_angle_after, 2.5 * kRadPerDeg);
  // Every magnetometer row is accounted for.
  std::size_t mag_rows = 0;
  for (auto h : log.has_mag) mag_rows += h;
  EXPECT_EQ(r.mag_counts.total(), mag_rows);
  EXPECT_EQ(r.samples_used() + r.samples_skipped(), mag_rows);
  // A third of BROAD's readings repeat the previous value (held, not new).
  EXPECT_GT(r.mag_counts[UpdateStatus::kSkippedRepeated], mag_rows / 5);
}

TEST(CalibrateLog, RealMagnetOnTheBoardTrial34) {
  // Magnet attached from 44.5 s to 46 s (field changing), removed at ~99.5 s.
  const SensorLog log = test::slice(
      read_log_csv(test::test_data("broad34_attached_magnet_40-100s.csv")), 46.0, 99.5);
  CalibrationOptions o;
  o.config.ekf.field_strength = 44.3;
  const CalibrationResult r = calibrate_log(log, o);
  ASSERT_TRUE(r.usable) << r.message;
  // Core issue target: RMS of |Bc| − 44.3 µT below 1.5 µT (measured 0.84).
  EXPECT_LT(r.rms_after, 1.5);
  EXPECT_GT(r.rms_before, 5.0);
  // Hard iron ≈ 13.7 µT (shared/data/README.md).
  EXPECT_NEAR(r.V.norm(), 14.0, 1.5);
}

TEST(CalibrateLog, NoFlagsOnDistortedBroad02TheRestKeepsThePriorAndTheMotionDeterminesV) {
  // No field strength, 5 s of rest, then motion. At rest nothing about W, V
  // is observable: the per-row output is the prior's (here the raw reading),
  // never worse. The start-up window once read a 0.8° rotation of the
  // converging attitude filter as information and moved V by tens of µT.
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SensorLog log = test::distort(broad02(), W, V);
  for (Method m : {Method::kEkf, Method::kGyroEkf}) {
    CalibrationOptions o;
    o.method = m;
    const CalibrationResult r = calibrate_log(log, o);
    ASSERT_TRUE(r.usable) << method_name(m) << ": " << r.message;
    EXPECT_LT((r.V - V).norm(), 1.5) << method_name(m);
    EXPECT_NEAR(r.W.determinant(), 1.0, 1e-9);
    std::size_t at_rest = 0, moving = 0;
    double sq = 0.0;
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (!r.has_cal[i]) continue;
      ASSERT_TRUE(r.cal[i].allFinite()) << "row " << i;
      if (log.t[i] < 39.5) {
        EXPECT_EQ(r.cal[i], log.mag[i]) << method_name(m) << " t = " << log.t[i];
        ++at_rest;
      } else if (log.t[i] > 50.0) {
        sq += std::pow(r.cal[i].norm() - r.field_strength, 2);
        ++moving;
      }
    }
    EXPECT_GT(at_rest, 500u);
    // Causal output 10 s into the motion: on the sphere to ~1.5 µT RMS.
    EXPECT_LT(std::sqrt(sq / static_cast<double>(moving)), 1.5) << method_name(m);
  }
}

TEST(CalibrateLog, AnUncorrectedLagOnFastRotationRaisesFewFalseAlarms) {
  // Trial 07 (fast rotation, no change of surroundings), its 12.5 ms
  // magnetometer lag not corrected: each reading is turned against the
  // gyro's attitude by up to a few degrees, which the NIS reads as a change.
  // While the calibration from before an alarm still explains the readings'
  // magnitude it re-opens nothing (without that rule: 34 re-openings).
  // The count turns on single alarms near their threshold, so rounding alone
  // moves it: offsets of a few nanoseconds (no change to the data) give 7 or
  // 11. It is measured at five of them.
  const std::string path = test::shared_data("broad/07_undisturbed_fast_rotation_B.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  for (const double offset : {0.0, 1e-9, -1e-9, 2e-9, -2e-9}) {
    CalibrationOptions o;
    o.config.mag_time_offset = offset;
    const CalibrationResult r = calibrate_log(log, o);
    const auto reopened = std::count_if(r.change_events.begin(), r.change_events.end(),
                                        [](const ChangeEvent& e) { return e.kind == ChangeEvent::Kind::kReopened; });
    std::printf("trial 07, time offset %g s: %ld re-openings\n", offset, static_cast<long>(reopened));
    EXPECT_LE(reopened, 12) << offset;  // measured 7 or 11
  }
}

TEST(CalibrateLog, WholeTrial34NoFlagsEveryOnlineMethodStaysFinite) {
  // 45 s of rest, the magnet attached, motion, the magnet removed: the
  // whole shared log, as a user's first run gives it. Once W reached
  // entries of 1e199 here (the rest's bogus estimate drove det W through 0).
  const std::string path = test::shared_data("broad/34_disturbed_attached_magnet_3cm.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  for (Method m : {Method::kEkf, Method::kGyroEkf}) {
    CalibrationOptions o;
    o.method = m;
    const CalibrationResult r = calibrate_log(log, o);
    ASSERT_TRUE(r.usable) << method_name(m) << ": " << r.message;
    EXPECT_TRUE(r.W.allFinite() && r.V.allFinite());
    EXPECT_LT((r.W - Mat3d::Identity()).cwiseAbs().maxCoeff(), 0.2);
    EXPECT_NEAR(r.field_strength, 44.3, 2.0);
    // After the magnet is removed the log is clean: V back near 0.
    EXPECT_LT(r.V.norm(), 3.0) << r.V.transpose();
    double sq = 0.0, sq_raw = 0.0;
    int n = 0;
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (r.has_cal[i]) {
        ASSERT_TRUE(r.cal[i].allFinite()) << "row " << i;
        // The magnet on, at rest, before the motion (put on by hand over
        // 44.7-46.3 s, the estimate re-opened at 45.6 s): the re-opened
        // prior, moved by the magnet's step once the readings have settled
        // (about 47 s), gives the field's magnitude back (44.3 uT), where
        // the raw reading's is about 32 uT.
        if (log.t[i] >= 47.2 && log.t[i] < 48.2) {
          sq += std::pow(r.cal[i].norm() - 44.3, 2);
          sq_raw += std::pow(log.mag[i].norm() - 44.3, 2);
          ++n;
        }
      }
    }
    ASSERT_GT(n, 250);
    std::printf("%s: magnet on at rest, | |cal| - F | RMS %.2f uT (raw %.2f uT)\n", method_name(m),
                std::sqrt(sq / n), std::sqrt(sq_raw / n));
    EXPECT_LT(std::sqrt(sq / n), 1.5) << method_name(m);
  }
}

TEST(CalibrateLog, FieldStrengthGaugeHasNoScaleBias) {
  // 10 simulated minutes of figure-8 motion (gyro noise, the filter's own
  // attitude errors), the field strength given: W's scale within 0.05 %
  // (at the last epoch's |Bc| it ran 0.32-0.35 % long over seeds 2-4).
  for (std::uint32_t seed : {2u, 3u}) {
    SimConfig c;
    c.duration = 600.0;
    c.seed = seed;
    const SimLog s = simulate(c);
    CalibrationOptions o;
    o.config.ekf.field_strength = c.field_strength;
    const CalibrationResult r = calibrate_log(to_sensor_log(s), o);
    ASSERT_TRUE(r.usable) << r.message;
    const double scale = std::cbrt(r.W.determinant() / s.W.determinant());
    EXPECT_LT(std::abs(scale - 1.0), 5e-4) << "seed " << seed;
  }
}

// Simulated: 30 s of rest with a magnet attached at 20 s (no hard iron
// before), then a minute of figure-8 motion; and a minute of vibration with
// hardly any rotation. Every method, no flags.
SensorLog rest_then_motion_with_a_magnet(SimLog* truth) {
  SimConfig c;
  c.duration = 60.0;
  c.rest_before = 30.0;
  c.attach_time = 20.0;
  *truth = simulate(c);
  return to_sensor_log(*truth);
}

TEST(CalibrateLog, SimulatedMagnetAttachedDuringARestBeforeTheMotion) {
  SimLog s;
  const SensorLog log = rest_then_motion_with_a_magnet(&s);
  for (Method m : {Method::kEkf, Method::kGyroEkf}) {
    CalibrationOptions o;
    o.method = m;
    o.estimate_time_offset = true;  // as the command does
    const CalibrationResult r = calibrate_log(log, o);
    ASSERT_TRUE(r.usable) << method_name(m) << ": " << r.message;
    EXPECT_LT((r.V - s.V).norm(), 0.5) << method_name(m);
    EXPECT_GE(r.t_judged_from, 30.0);  // judged on the motion, not on the rest before the magnet
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (!r.has_cal[i]) continue;
      ASSERT_TRUE(r.cal[i].allFinite());
      if (log.t[i] < 20.0) {
        ASSERT_EQ(r.cal[i], log.mag[i]) << method_name(m) << " t = " << log.t[i];  // the prior's
      } else if (log.t[i] >= 22.0 && log.t[i] < 29.0) {
        // The re-opened prior is moved by the magnet's step (s.V: no hard
        // iron before it), measured at rest: the output is as the prior's
        // was before the magnet (W's error alike), not the raw reading.
        ASSERT_LT((r.cal[i] - (log.mag[i] - s.V)).norm(), 0.5)
            << method_name(m) << " t = " << log.t[i];
      }
    }
  }
}

TEST(CalibrateLog, SimulatedVibrationWithLittleRotationReturnsThePrior) {
  SimConfig c;
  c.motion = Motion::kVibration;
  c.duration = 60.0;
  const SensorLog log = to_sensor_log(simulate(c));
  for (Method m : {Method::kEkf, Method::kGyroEkf, Method::kEllipsoid}) {
    CalibrationOptions o;
    o.method = m;
    const CalibrationResult r = calibrate_log(log, o);
    EXPECT_FALSE(r.usable) << method_name(m);
    EXPECT_EQ(r.V, Vec3d::Zero());
    EXPECT_TRUE(r.rejected_W.has_value());
    ASSERT_TRUE(r.world_rms_angle_after && r.world_rms_angle_raw);
    EXPECT_LE(*r.world_rms_angle_after, *r.world_rms_angle_raw + 0.3 * kRadPerDeg);
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (r.has_cal[i]) {
        ASSERT_EQ(r.cal[i], log.mag[i]) << method_name(m);
      }
    }
  }
}

TEST(CalibrateLog, TooLittleRotationForACalibrationRunsNoTimeOffsetSearch) {
  // At rest and vibrating the offset has nothing to act on: one pass, at the
  // candidate nearest 0, and the offset reported as not estimated. The same
  // result as the whole search gave (the prior).
  for (Motion motion : {Motion::kStatic, Motion::kVibration}) {
    SimConfig c;
    c.motion = motion;
    c.duration = 60.0;
    const SensorLog log = to_sensor_log(simulate(c));
    for (Method m : {Method::kEkf, Method::kGyroEkf}) {
      CalibrationOptions o;
      o.method = m;
      o.estimate_time_offset = true;
      const CalibrationResult r = calibrate_log(log, o);
      EXPECT_FALSE(r.usable) << method_name(m);
      EXPECT_TRUE(r.time_offset_scores.empty()) << method_name(m);
      EXPECT_EQ(r.mag_time_offset, 0.0);
      EXPECT_FALSE(r.mag_time_offset_estimated);
      EXPECT_FALSE(r.mag_time_offset_given);
      EXPECT_EQ(r.V, Vec3d::Zero());
    }
  }
  // A figure 8 of 5 s after 55 s at rest is searched: the calibration was
  // determined in the pass, though late.
  SimConfig c;
  c.rest_before = 55.0;
  c.duration = 5.0;
  c.mag_delay = 0.01;
  CalibrationOptions o;
  o.estimate_time_offset = true;
  const CalibrationResult r = calibrate_log(to_sensor_log(simulate(c)), o);
  EXPECT_EQ(r.time_offset_scores.size(), o.time_offset_candidates.size());
  EXPECT_TRUE(std::is_sorted(r.time_offset_scores.begin(), r.time_offset_scores.end()));
  EXPECT_TRUE(r.mag_time_offset_estimated);
}

TEST(CalibrateLog, EstimatesTheMagnetometerTimeOffset) {
  SimConfig c;
  c.duration = 40.0;
  c.mag_delay = 0.01;
  CalibrationOptions o;
  o.estimate_time_offset = true;
  const CalibrationResult r = calibrate_log(to_sensor_log(simulate(c)), o);
  // Candidates are 2.5 ms apart; the true 10 ms is one of them.
  EXPECT_NEAR(r.mag_time_offset, 0.01, 0.0025 + 1e-12);
  EXPECT_EQ(r.time_offset_scores.size(), o.time_offset_candidates.size());
  // Real log: BROAD's magnetometer lags by about 12.5 ms in every trial
  // (measured on the full trials 02, 07, 11, 30, 34); 10 ms on this piece.
  const CalibrationResult b = calibrate_log(
      test::distort(broad02(), paper_table2_W(), paper_table2_V()), o);
  EXPECT_GE(b.mag_time_offset, 0.0075);
  EXPECT_LE(b.mag_time_offset, 0.015);
}

TEST(CalibrateLog, DoesNoHarmOnTrial11WithLittleRotation) {
  // Trial 11 barely rotates and translates through the lab: the EKF's
  // estimate on this piece makes |Bc| spread 1.76 µT against the raw 0.86,
  // so the prior is returned; an ellipsoid fit fails badly.
  const SensorLog log = read_log_csv(test::test_data("broad11_slow_translation_40-70s.csv"));
  CalibrationOptions o;
  o.config.ekf.field_strength = 44.3;
  // The start-up window never sees rotation beyond its own noise here, so V
  // is not determined: not usable, the prior returned (exit 3).
  const CalibrationResult r = calibrate_log(log, o);
  EXPECT_FALSE(r.usable);
  ASSERT_TRUE(r.rejected_W.has_value());
  EXPECT_EQ(r.W, Mat3d::Identity());
  EXPECT_EQ(r.V, Vec3d::Zero());
  EXPECT_THAT(r.message, ::testing::HasSubstr("did not determine V"));
  // Refusing lost nothing: the calibrated |Bc| of the estimate it refused
  // spreads over the readings it used about as widely as the raw |Bp|
  // (0.841 against 0.846 uT): the little rotation told it nothing.
  auto spread = [&](const Mat3d& W, const Vec3d& V) {
    const InverseModel model(W, V);
    double s1 = 0.0, s2 = 0.0, n = 0.0;
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (r.mag_status[i] != UpdateStatus::kUsed) continue;
      const double m = model(log.mag[i]).norm();
      s1 += m;
      s2 += m * m;
      n += 1.0;
    }
    return std::sqrt(std::max(0.0, s2 / n - (s1 / n) * (s1 / n)));
  };
  const double raw = spread(Mat3d::Identity(), Vec3d::Zero());
  const double refused = spread(*r.rejected_W, *r.rejected_V);
  std::cout << "|Bc| std on trial 11: raw " << raw << " uT, refused estimate " << refused << " uT\n";
  EXPECT_GT(refused, 0.98 * raw);
  o.method = Method::kEllipsoid;
  // The ellipsoid fit's own covariance says the little rotation left some of
  // its parameters undetermined; with no prior to hold them, the output
  // invariant returns the prior, not usable, with the fit kept under
  // rejected_W / rejected_V.
  const CalibrationResult e = calibrate_log(log, o);
  EXPECT_FALSE(e.fell_back_to_prior);
  EXPECT_FALSE(e.usable);
  ASSERT_TRUE(e.rejected_W.has_value());
  EXPECT_EQ(e.W, Mat3d::Identity());
  EXPECT_THAT(e.message, ::testing::HasSubstr("the estimate is not usable: the data did not determine W"));
}

TEST(CalibrateLog, SigmaCarriesTheInflationForCorrelatedResidualsOnRealDataOnly) {
  // Simulated white noise: the residuals' long-run variance ratio is about 1
  // and σ is left alone. Real readings (BROAD 02) come in runs: σ is scaled
  // by √ratio, everything else unchanged.
  SimConfig c;
  c.duration = 60.0;
  CalibrationOptions o;
  o.config.ekf.field_strength = c.field_strength;
  const CalibrationResult sim = calibrate_log(to_sensor_log(simulate(c)), o);
  ASSERT_TRUE(sim.usable);
  EXPECT_NEAR(sim.residual_variance.ratio, 1.0, 0.4);
  EXPECT_LT(sim.sigma_inflation, 1.2);

  o.config.ekf.field_strength = 44.3;
  const SensorLog log = test::distort(broad02(), paper_table2_W(), paper_table2_V());
  const CalibrationResult r = calibrate_log(log, o);
  o.inflate_sigma = false;
  const CalibrationResult plain = calibrate_log(log, o);
  ASSERT_TRUE(r.usable && plain.usable);
  EXPECT_GT(r.residual_variance.ratio, 4.0);
  EXPECT_DOUBLE_EQ(r.sigma_inflation, std::sqrt(r.residual_variance.ratio));
  EXPECT_DOUBLE_EQ(plain.sigma_inflation, 1.0);
  EXPECT_EQ(r.V, plain.V);
  EXPECT_THAT(*r.sigma_V, RelativelyNear(Vec3d(r.sigma_inflation * *plain.sigma_V), 1e-12));
  EXPECT_NEAR((*r.cov_wV)(8, 8), r.sigma_inflation * r.sigma_inflation * (*plain.cov_wV)(8, 8),
              1e-12 * (*r.cov_wV)(8, 8));
}

TEST(CalibrateLog, BadRowsAreCountedAndDoNotPoisonTheEstimate) {
  SimConfig c;
  c.duration = 30.0;
  SensorLog log = to_sensor_log(simulate(c));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  log.mag[500] = Vec3d(nan, 0, 0);
  log.mag[501] = Vec3d(0, inf, 0);
  log.gyr[700] = Vec3d(nan, nan, nan);
  log.acc[900] = Vec3d(0, 0, 0.01);  // free fall
  log.t[1200] = log.t[1199];         // duplicate stamp
  log.t[1500] = 3.0;                 // time going backwards
  const CalibrationResult r = calibrate_log(log, CalibrationOptions());
  ASSERT_TRUE(r.usable) << r.message;
  EXPECT_EQ(r.mag_status[500], UpdateStatus::kSkippedNonFinite);
  EXPECT_EQ(r.mag_status[501], UpdateStatus::kSkippedNonFinite);
  EXPECT_EQ(r.imu_status[700], UpdateStatus::kSkippedNonFinite);
  EXPECT_EQ(r.imu_status[900], UpdateStatus::kUsedGyroOnly);
  EXPECT_EQ(r.mag_status[1200], UpdateStatus::kSkippedTimeNotIncreasing);
  EXPECT_EQ(r.imu_status[1500], UpdateStatus::kSkippedTimeNotIncreasing);
  EXPECT_EQ(r.mag_counts.total(), log.size());
  EXPECT_TRUE(r.W.allFinite() && r.V.allFinite());
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (r.has_cal[i]) {
      ASSERT_TRUE(r.cal[i].allFinite()) << "row " << i;
    }
  }
  // Long gap: the filter re-initialises and the EKF re-opens Bc.
  SensorLog gap = to_sensor_log(simulate(c));
  for (std::size_t i = 1500; i < gap.size(); ++i) gap.t[i] += 10.0;
  const CalibrationResult g = calibrate_log(gap, CalibrationOptions());
  EXPECT_EQ(g.imu_counts[UpdateStatus::kGapReinitialized], 1u);
  EXPECT_TRUE(g.usable) << g.message;
}

TEST(CalibrateLog, NoImuMeansNoEkfButAClearMessage) {
  SensorLog log;
  const Vec3d m(10, 20, 30);
  for (int i = 0; i < 100; ++i) log.push_back(0.01 * i, nullptr, nullptr, &m);
  const CalibrationResult r = calibrate_log(log, CalibrationOptions());
  EXPECT_FALSE(r.usable);
  EXPECT_THAT(r.message, ::testing::HasSubstr("no magnetometer sample entered the EKF"));
  SensorLog broken = log;
  broken.gyr.pop_back();
  EXPECT_THROW(calibrate_log(broken, CalibrationOptions()), std::invalid_argument);
  EXPECT_THROW(method_from_name("kalman"), std::invalid_argument);
}

}  // namespace
}  // namespace ironcal
