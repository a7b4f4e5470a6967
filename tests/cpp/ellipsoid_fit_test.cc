#include "ironcal/ellipsoid_fit.h"

#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/simulator.h"
#include "test_util.h"

namespace ironcal {
namespace {

using test::RelativelyNear;

std::vector<Vec3d> sphere_points(int n, double F, std::mt19937& rng) {
  std::normal_distribution<double> N;
  std::vector<Vec3d> out;
  for (int i = 0; i < n; ++i) out.push_back(F * Vec3d(N(rng), N(rng), N(rng)).normalized());
  return out;
}

TEST(EllipsoidFit, ExactOnAnExactEllipsoid) {
  std::mt19937 rng(1);
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  std::vector<Vec3d> Bp;
  for (const auto& m : sphere_points(500, 52.6, rng)) Bp.push_back(W * m + V);
  const EllipsoidFitResult r = ellipsoid_fit(Bp, 52.6);
  // Noise-free points on the ellipsoid: the algebraic fit is exact to round-off.
  EXPECT_THAT(r.W, RelativelyNear(W, 1e-9));
  EXPECT_THAT(r.V, RelativelyNear(V, 1e-9));
  EXPECT_TRUE(r.gauge_field_strength);
  // Without a field strength: det W = 1, same shape.
  const EllipsoidFitResult u = ellipsoid_fit(Bp);
  EXPECT_NEAR(u.W.determinant(), 1.0, 1e-9);
  EXPECT_THAT(u.W, RelativelyNear(Mat3d(W / std::cbrt(W.determinant())), 1e-9));
  EXPECT_NEAR(u.field_strength, 52.6 * std::cbrt(W.determinant()), 1e-6);
}

TEST(EllipsoidFit, RecoversFromNoiselessSimulatedFigure8) {
  SimConfig c;
  c.motion = Motion::kFigure8;
  c.duration = 30.0;
  c.sigma_m = 0.0;
  const SimLog s = simulate(c);
  const EllipsoidFitResult r = ellipsoid_fit(s.mag, 52.6);
  EXPECT_THAT(r.W, RelativelyNear(s.W, 1e-9));
  EXPECT_THAT(r.V, RelativelyNear(s.V, 1e-9));
}

// A figure 8 with sensor noise, then a long rest at one attitude where a
// nearby magnet adds 3 µT: ten times the readings of the motion, all in one
// cell of directions. The coverage weights keep the rest from pulling the fit;
// an unweighted fit (algebraic or geometric) is pulled by it.
TEST(EllipsoidFit, ALongDisturbedRestDoesNotOutweighTheMotion) {
  SimConfig c;
  c.motion = Motion::kFigure8;
  c.duration = 30.0;
  c.seed = 3;
  const SimLog s = simulate(c);
  std::vector<Vec3d> Bp = s.mag;
  const std::size_t moving = Bp.size();
  std::mt19937 rng(4);
  std::normal_distribution<double> N(0.0, c.sigma_m);
  const Vec3d Bc_rest = s.Bc.front().normalized() * (c.field_strength + 3.0);
  for (std::size_t i = 0; i < 10 * moving; ++i) Bp.push_back(s.W * Bc_rest + s.V + Vec3d(N(rng), N(rng), N(rng)));
  const EllipsoidFitResult r = ellipsoid_fit(Bp, c.field_strength);
  EXPECT_LT((r.V - s.V).norm(), 0.3);
  EXPECT_LT((r.W - s.W).norm(), 0.01);
}

// The reported covariance describes the spread of the estimate over noise
// draws: the error of V in units of its σ has an RMS near 1.
TEST(EllipsoidFit, TheCovarianceMatchesTheSpreadOverNoiseDraws) {
  double sum_sq = 0.0;
  int n = 0;
  for (unsigned seed = 1; seed <= 30; ++seed) {
    SimConfig c;
    c.motion = Motion::kFigure8;
    c.duration = 20.0;
    c.seed = seed;
    const SimLog s = simulate(c);
    const EllipsoidFitResult r = ellipsoid_fit(s.mag, c.field_strength);
    ASSERT_TRUE(r.cov_wV.has_value());
    for (int k = 0; k < 3; ++k) {
      const double z = (r.V[k] - s.V[k]) / std::sqrt((*r.cov_wV)(6 + k, 6 + k));
      sum_sq += z * z;
      ++n;
    }
  }
  const double z_rms = std::sqrt(sum_sq / n);
  EXPECT_GT(z_rms, 0.6);
  EXPECT_LT(z_rms, 1.5);
}

TEST(EllipsoidFit, ClearErrorsWhenThePointsCannotDefineAnEllipsoid) {
  std::vector<Vec3d> few(5, Vec3d(1, 2, 3));
  EXPECT_THAT([&] { ellipsoid_fit(few); }, ::testing::ThrowsMessage<std::domain_error>(
                                               ::testing::HasSubstr("at least 10 points")));
  std::vector<Vec3d> same(50, Vec3d(1, 2, 3));
  EXPECT_THROW(ellipsoid_fit(same), std::domain_error);
  // A circle in a plane (rotation about one axis only).
  std::vector<Vec3d> circle;
  for (int i = 0; i < 100; ++i) circle.push_back(Vec3d(50 * std::cos(0.1 * i), 50 * std::sin(0.1 * i), -20));
  EXPECT_THROW(ellipsoid_fit(circle), std::domain_error);
  std::vector<Vec3d> bad = circle;
  bad[3].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT([&] { ellipsoid_fit(bad); }, ::testing::ThrowsMessage<std::invalid_argument>(
                                               ::testing::HasSubstr("mag[3] is not finite")));
  std::mt19937 rng(2);
  EXPECT_THROW(ellipsoid_fit(sphere_points(100, 50, rng), -1.0), std::invalid_argument);
}

}  // namespace
}  // namespace ironcal
