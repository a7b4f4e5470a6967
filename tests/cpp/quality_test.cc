#include "ironcal/quality.h"

#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "ironcal/calibrate.h"
#include "ironcal/rotation.h"
#include "ironcal/simulator.h"

namespace ironcal {
namespace {

using ::testing::HasSubstr;

const Vec3d kMe(0.0, 20.0, -40.0);  // µT, ENU: dip ~63°
constexpr double kDegPerRad = 57.29577951308232;

// Readings and accelerometer of a device held at attitudes q_es (at rest).
void readings(const std::vector<Eigen::Quaterniond>& q, std::vector<Vec3d>* Bc, std::vector<Vec3d>* acc,
              std::vector<Vec3d>* gyr) {
  for (const auto& qi : q) {
    Bc->push_back(qi.conjugate() * kMe);
    acc->push_back(qi.conjugate() * Vec3d(0, 0, kGravity));
    gyr->push_back(Vec3d::Zero());
  }
}

TEST(Quality, AllRoundRotationIsGoodAndDipIsExact) {
  std::vector<Eigen::Quaterniond> q;
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 1.0);
  for (int i = 0; i < 2000; ++i) q.push_back(quat_exp(Vec3d(n(rng), n(rng), n(rng))));
  std::vector<Vec3d> Bc, acc, gyr;
  readings(q, &Bc, &acc, &gyr);
  const QualityReport r = assess_quality(Bc, acc, gyr, kMe.norm(), Mat3d::Identity(), std::nullopt);
  EXPECT_EQ(r.n, 2000u);
  EXPECT_EQ(r.n_static, 2000u);
  EXPECT_NEAR(r.rms_residual, 0.0, 1e-9);
  EXPECT_NEAR(r.dip_mean, std::atan2(40.0, 20.0), 1e-9);
  EXPECT_NEAR(r.dip_std, 0.0, 1e-6);
  EXPECT_GT(r.coverage, 0.95);
  EXPECT_TRUE(r.reasons.empty()) << r.reasons.front();
  EXPECT_FALSE(r.heading_sigma_rms.has_value());  // no covariance given
}

TEST(Quality, RotationAboutOneAxisNamesTheConfoundedColumnAndWhatToDo) {
  // Level device turned about its z axis (= up) only: the readings trace a
  // cone about z, and W's third column is indistinguishable from V.
  std::vector<Eigen::Quaterniond> q;
  for (int i = 0; i < 720; ++i) q.push_back(quat_exp(Vec3d(0, 0, i * M_PI / 180.0)));
  std::vector<Vec3d> Bc, acc, gyr;
  readings(q, &Bc, &acc, &gyr);
  const QualityReport r = assess_quality(Bc, acc, gyr, kMe.norm(), Mat3d::Identity(), std::nullopt);
  ASSERT_FALSE(r.reasons.empty());
  EXPECT_THAT(r.reasons[0], HasSubstr("about the sensor's z axis only"));
  EXPECT_THAT(r.reasons[0], HasSubstr("W13, W23 and W33"));
  EXPECT_THAT(r.reasons[0], HasSubstr("turn the device about its x or y axis"));
  EXPECT_NEAR(std::abs(r.least_spread_axis.z()), 1.0, 1e-6);
  EXPECT_LT(r.coverage, 0.2);
}

TEST(Quality, StillDeviceHasHardlyAnyRotation) {
  std::vector<Eigen::Quaterniond> q(500, quat_exp(Vec3d(0.2, -0.1, 1.0)));
  std::vector<Vec3d> Bc, acc, gyr;
  readings(q, &Bc, &acc, &gyr);
  const QualityReport r = assess_quality(Bc, acc, gyr, kMe.norm(), Mat3d::Identity(), std::nullopt);
  ASSERT_FALSE(r.reasons.empty());
  EXPECT_THAT(r.reasons[0], HasSubstr("hardly any rotation"));
}

TEST(Quality, PredictedHeadingErrorMatchesMonteCarlo) {
  // Sample (w, V) errors from a covariance, recompute each heading and
  // compare the spread with the first-order prediction.
  std::vector<Eigen::Quaterniond> q;
  for (int i = 0; i < 36; ++i) q.push_back(quat_exp(Vec3d(0.1 * std::sin(i), 0.2, i * 10.0 / kDegPerRad)));
  std::vector<Vec3d> Bc, acc, gyr;
  readings(q, &Bc, &acc, &gyr);
  const Mat3d W = soft_iron_matrix(Vec6d(1.02, 0.97, 1.01, 0.02, -0.01, 0.03).data());
  Eigen::Matrix<double, 9, 9> A = Eigen::Matrix<double, 9, 9>::Random() * 0.01;
  const CovWV cov = A * A.transpose() + CovWV::Identity() * 1e-5;
  // The raw readings behind the calibrated ones: Bp = W·Bc + V.
  const Vec3d V(5.0, -3.0, 10.0);
  std::vector<Vec3d> Bp;
  for (const auto& b : Bc) Bp.push_back(W * b + V);
  const QualityReport r = assess_quality(Bc, acc, gyr, kMe.norm(), W, cov);
  ASSERT_TRUE(r.heading_sigma_rms.has_value());

  const Eigen::LLT<CovWV> L(cov);
  std::mt19937 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  auto heading = [](const Vec3d& b, const Vec3d& up) {
    const Vec3d h = b - b.dot(up) * up;
    const Vec3d e1 = up.unitOrthogonal(), e2 = up.cross(e1);
    return std::atan2(h.dot(e2), h.dot(e1));
  };
  double var_sum = 0.0;
  const int draws = 4000;
  for (std::size_t i = 0; i < Bc.size(); ++i) {
    const Vec3d up = acc[i].normalized();
    const double psi0 = heading(Bc[i], up);
    double s2 = 0.0;
    std::mt19937 local(static_cast<unsigned>(i));
    for (int k = 0; k < draws; ++k) {
      Eigen::Matrix<double, 9, 1> z;
      for (int j = 0; j < 9; ++j) z[j] = n(local);
      const Eigen::Matrix<double, 9, 1> d = L.matrixL() * z;
      Vec6d w = soft_iron_params(W) + d.head<6>();
      const Vec3d b = soft_iron_matrix(w.data()).inverse() * (Bp[i] - (V + d.tail<3>()));
      const double dpsi = std::remainder(heading(b, up) - psi0, 2.0 * M_PI);
      s2 += dpsi * dpsi;
    }
    var_sum += s2 / draws;
  }
  const double mc_rms = std::sqrt(var_sum / static_cast<double>(Bc.size()));
  EXPECT_NEAR(*r.heading_sigma_rms, mc_rms, 0.05 * mc_rms) << "predicted " << *r.heading_sigma_rms * kDegPerRad
                                                            << " deg, Monte Carlo " << mc_rms * kDegPerRad << " deg";
}

TEST(Quality, CalibrateLogFillsTheReportAndVerdict) {
  SimConfig c;
  c.duration = 40.0;
  const SensorLog log = to_sensor_log(simulate(c));
  CalibrationOptions o;
  o.config.ekf.field_strength = 52.6;
  const CalibrationResult r = calibrate_log(log, o);
  EXPECT_EQ(r.quality.verdict, "good") << (r.quality.reasons.empty() ? "" : r.quality.reasons.front());
  EXPECT_NEAR(r.quality.rms_residual, r.rms_after, 1e-9);
  EXPECT_GT(r.quality.coverage, 0.6);
  ASSERT_TRUE(r.quality.heading_sigma_rms.has_value());
  EXPECT_LT(*r.quality.heading_sigma_rms * kDegPerRad, 1.0);
  // The same log with almost no motion: the verdict says why.
  SimConfig still = c;
  still.motion = Motion::kStatic;
  const CalibrationResult rs = calibrate_log(to_sensor_log(simulate(still)), o);
  EXPECT_NE(rs.quality.verdict, "good");
  EXPECT_FALSE(rs.quality.reasons.empty());
}

}  // namespace
}  // namespace ironcal
