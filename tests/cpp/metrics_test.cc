#include "ironcal/metrics.h"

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

}  // namespace
}  // namespace ironcal
