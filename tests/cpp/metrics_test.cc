#include "ironcal/metrics.h"

#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/rotation.h"
#include "test_util.h"

namespace ironcal {
namespace {

TEST(Metrics, DistanceStatsOfKnownPoints) {
  // |Bc| = 50, 52, 47 against F = 50: D = 0, 2, 3 (paper eq. 18-19).
  const std::vector<Vec3d> Bc = {Vec3d(50, 0, 0), Vec3d(0, 52, 0), Vec3d(0, 0, -47)};
  const DistanceStats s = distance_stats(Bc, 50.0);
  EXPECT_EQ(s.n, 3u);
  EXPECT_DOUBLE_EQ(s.mean, 5.0 / 3.0);
  EXPECT_DOUBLE_EQ(s.rms, std::sqrt(13.0 / 3.0));
  EXPECT_DOUBLE_EQ(s.max, 3.0);
  EXPECT_EQ(distance_stats({}, 50.0).n, 0u);
}

TEST(Metrics, WorldFieldIsConstantForConsistentData) {
  const Vec3d m_e(0.0, 15.7, -41.5);
  std::vector<Vec3d> Bc;
  std::vector<Eigen::Quaterniond> q;
  for (int i = 0; i < 100; ++i) {
    q.push_back(quat_exp(Vec3d(0.03 * i, -0.02 * i, 0.05 * i)));
    Bc.push_back(q.back().conjugate() * m_e);
  }
  const WorldFieldStats s = world_field_stats(Bc, q);
  EXPECT_NEAR(s.rms_angle, 0.0, 1e-7);
  EXPECT_THAT(s.mean_field, test::RelativelyNear(m_e, 1e-12));
  EXPECT_NEAR(s.dip, std::atan2(41.5, 15.7), 1e-12);
  // A 2° error on every sample shows as 2° RMS.
  for (auto& b : Bc) b = Eigen::AngleAxisd(2.0 * M_PI / 180.0, Vec3d::UnitX()) * b;
  const WorldFieldStats s2 = world_field_stats(Bc, q);
  EXPECT_GT(s2.rms_angle, 0.5 * M_PI / 180.0);
  EXPECT_THROW(world_field_stats(Bc, {}), std::invalid_argument);
}

TEST(Metrics, ApplyCalibrationInvertsTheModel) {
  const Mat3d W = (Mat3d() << 1.1, 0.05, 0.0, 0.05, 0.9, 0.02, 0.0, 0.02, 1.0).finished();
  const Vec3d V(5, -10, 20), Bc(10, 20, -40);
  const auto out = apply_calibration(W, V, {W * Bc + V});
  EXPECT_THAT(out[0], test::RelativelyNear(Bc, 1e-13));
}


TEST(Metrics, LongRunVarianceRatioOfWhiteRunsAndAutoregressiveNoise) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> N(0.0, 1.0);
  const std::size_t n = 40000;  // 200 batches of 200: the ratio's own σ is about 0.1
  std::vector<double> white(n), runs(n), ar(n);
  for (auto& x : white) x = N(rng);
  for (std::size_t i = 0; i < n; i += 8) {  // each value held for 8 readings
    const double v = N(rng);
    for (std::size_t k = i; k < i + 8; ++k) runs[k] = v;
  }
  const double phi = 0.8;  // AR(1): long-run ratio (1 + φ)/(1 − φ) = 9
  double prev = 0.0;
  for (auto& x : ar) x = prev = phi * prev + std::sqrt(1.0 - phi * phi) * N(rng);
  const VarianceRatio w = long_run_variance_ratio(white);
  EXPECT_EQ(w.batch_size, 200u);
  EXPECT_EQ(w.outliers, 0u);
  EXPECT_NEAR(w.ratio, 1.0, 0.35);
  EXPECT_NEAR(long_run_variance_ratio(runs).ratio, 8.0, 2.5);
  EXPECT_NEAR(long_run_variance_ratio(ar).ratio, 9.0, 2.5);
}

TEST(Metrics, LongRunVarianceRatioLeavesOutOutliersAndNeedsEnoughReadings) {
  std::mt19937_64 rng(8);
  std::normal_distribution<double> N(0.0, 1.0);
  std::vector<double> e(10000);
  for (auto& x : e) x = N(rng);
  for (std::size_t i = 5000; i < 5030; ++i) e[i] = 200.0;  // a disturbance: 30 readings far off
  const VarianceRatio r = long_run_variance_ratio(e);
  EXPECT_EQ(r.outliers, 30u);
  EXPECT_EQ(r.n, 9970u);
  EXPECT_NEAR(r.ratio, 1.0, 0.5);
  EXPECT_TRUE(std::isnan(long_run_variance_ratio(std::vector<double>(399, 1.0)).ratio));
  EXPECT_TRUE(std::isnan(long_run_variance_ratio(std::vector<double>(1000, 1.0)).ratio));  // no spread
}

}  // namespace
}  // namespace ironcal
