#include "ironcal/rotation.h"

#include <random>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test_util.h"

namespace ironcal {
namespace {

using test::RelativelyNear;
constexpr double kPi = 3.14159265358979323846;

Vec3d random_axis(std::mt19937& rng) {
  std::normal_distribution<double> n;
  return Vec3d(n(rng), n(rng), n(rng)).normalized();
}

TEST(Rotation, SkewIsCrossProduct) {
  const Vec3d a(1.0, -2.0, 3.0), b(0.5, 4.0, -1.0);
  EXPECT_THAT(skew(a) * b, RelativelyNear(a.cross(b), 1e-15));
}

TEST(Rotation, ExpMatchesAngleAxis) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ang(0.0, kPi);
  for (int i = 0; i < 200; ++i) {
    const Vec3d axis = random_axis(rng);
    const double a = ang(rng);
    const Mat3d expected = Eigen::AngleAxisd(a, axis).toRotationMatrix();
    EXPECT_THAT(so3_exp(a * axis), RelativelyNear(expected, 1e-13));
    EXPECT_THAT(quat_exp(a * axis).toRotationMatrix(), RelativelyNear(expected, 1e-13));
  }
}

TEST(Rotation, QuatExpSeriesBranchMatchesClosedFormAndIsUnit) {
  // quat_exp takes a series below 0.1 rad (a filter step) and sin/cos above:
  // both sides of the switch agree with the closed form to rounding.
  std::mt19937 rng(4);
  for (double a : {0.0, 1e-9, 1e-4, 0.01, 0.05, 0.0999999, 0.1, 0.1000001, 0.3}) {
    for (int k = 0; k < 20; ++k) {
      const Vec3d axis = random_axis(rng);
      const Eigen::Quaterniond q = quat_exp(a * axis);
      const Eigen::Quaterniond ref(Eigen::AngleAxisd(a, axis));
      EXPECT_NEAR(q.norm(), 1.0, 1e-15) << "angle " << a;
      EXPECT_NEAR(q.w(), ref.w(), 1e-16) << "angle " << a;
      EXPECT_THAT(q.vec(), RelativelyNear(ref.vec(), 1e-15)) << "angle " << a;
    }
  }
}

TEST(Rotation, So3SeriesBranchMatchesClosedFormAndRightJacobianIsFirstOrder) {
  // So3Coefficients takes a series below 0.1 rad and sin/cos above: Exp agrees
  // with the closed form on both sides of the switch, c with (θ − sin θ)/θ³
  // computed in long double, and Jr(φ) is the derivative it is defined to be:
  // Exp(φ + δ) = Exp(φ)·Exp(Jr(φ)·δ) + O(|δ|²).
  std::mt19937 rng(6);
  for (double a : {0.0, 1e-9, 1e-4, 0.01, 0.05, 0.0999999, 0.1, 0.1000001, 0.3, 2.0}) {
    for (int k = 0; k < 20; ++k) {
      const Vec3d phi = a * random_axis(rng);
      const So3Coefficients c(phi.squaredNorm());
      EXPECT_THAT(so3_exp(phi), RelativelyNear(Mat3d(Eigen::AngleAxisd(a, phi.normalized())), 1e-15))
          << "angle " << a;
      if (a >= 1e-2) {
        // Above the switch the closed form loses θ/(θ − sin θ)·ε to
        // cancellation, ~1e-14 at 0.1 rad; the series below it does not.
        const long double t = a;
        EXPECT_NEAR(c.c, static_cast<double>((t - std::sin(t)) / (t * t * t)), a < 0.0999 ? 1e-15 : 1e-13)
            << "angle " << a;
      } else {
        EXPECT_NEAR(c.c, 1.0 / 6.0 - a * a / 120.0, 1e-15) << "angle " << a;
      }
      const Vec3d d = 1e-6 * random_axis(rng);
      const Mat3d lhs = so3_exp(Vec3d(phi + d));
      const Mat3d rhs = so3_exp(phi) * so3_exp(Vec3d(so3_right_jacobian(phi, c) * d));
      EXPECT_LT((lhs - rhs).cwiseAbs().maxCoeff(), 1e-11) << "angle " << a;
    }
  }
}

TEST(Rotation, LogInvertsExpIncludingSmallAndNearPi) {
  std::mt19937 rng(5);
  // Angles from 1e-12 rad (series branch) to within 1e-9 of pi, where acos-based logs fail.
  for (double a : {0.0, 1e-12, 1e-9, 1e-6, 0.1, 1.0, 2.5, kPi - 1e-6, kPi - 1e-9}) {
    for (int k = 0; k < 20; ++k) {
      const Vec3d phi = a * random_axis(rng);
      EXPECT_THAT(so3_log(so3_exp(phi)), RelativelyNear(phi, 1e-8)) << "angle " << a;
      EXPECT_THAT(quat_log(quat_exp(phi)), RelativelyNear(phi, 1e-8)) << "angle " << a;
    }
  }
}

TEST(Rotation, QuaternionScalarFirstRoundTrip) {
  const Eigen::Vector4d wxyz(0.5, 0.5, -0.5, 0.5);
  const Eigen::Quaterniond q = quat_from_wxyz(wxyz);
  EXPECT_DOUBLE_EQ(q.w(), 0.5);
  EXPECT_DOUBLE_EQ(q.y(), -0.5);
  EXPECT_THAT(quat_to_wxyz(q), RelativelyNear(wxyz, 0.0));
}

TEST(Rotation, AngleBetweenIsSymmetricAndIgnoresSign) {
  const Eigen::Quaterniond a = quat_exp(Vec3d(0.1, 0.2, 0.3));
  const Eigen::Quaterniond b = quat_exp(Vec3d(-0.4, 0.0, 0.5));
  EXPECT_NEAR(rotation_angle_between(a, b), rotation_angle_between(b, a), 1e-14);
  Eigen::Quaterniond minus_b = b;
  minus_b.coeffs() *= -1.0;
  EXPECT_NEAR(rotation_angle_between(a, b), rotation_angle_between(a, minus_b), 1e-14);
  EXPECT_NEAR(rotation_angle_between(a, a), 0.0, 1e-15);
}

TEST(Rotation, AttitudeFromGravityMapsMeasuredUpToEarthUp) {
  std::mt19937 rng(9);
  for (int i = 0; i < 50; ++i) {
    const Vec3d up_s = random_axis(rng);
    const Eigen::Quaterniond q_es = attitude_from_gravity(9.81 * up_s);
    EXPECT_THAT(q_es * up_s, RelativelyNear(Vec3d::UnitZ(), 1e-12));
  }
}

}  // namespace
}  // namespace ironcal
