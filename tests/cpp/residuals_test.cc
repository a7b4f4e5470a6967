#include "ironcal/residuals.h"

#include <random>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#ifdef IRONCAL_HAVE_CERES_JET
#include <ceres/jet.h>
#endif

#include "ironcal/simulator.h"
#include "test_util.h"

namespace ironcal {
namespace {

using test::RelativelyNear;

struct Point {
  Vec3d Bc;
  Vec6d w;
  Vec3d V;
};

// 200 random points plus the edge cases: Bc ≈ 0, W = I, |V| = 500 µT.
std::vector<Point> residual_test_points(std::mt19937& rng) {
  std::normal_distribution<double> n;
  std::vector<Point> pts;
  for (int i = 0; i < 200; ++i) {
    Point p;
    p.Bc = 50.0 * Vec3d(n(rng), n(rng), n(rng));
    p.w << 1 + 0.2 * n(rng), 1 + 0.2 * n(rng), 1 + 0.2 * n(rng), 0.1 * n(rng), 0.1 * n(rng), 0.1 * n(rng);
    p.V = 100.0 * Vec3d(n(rng), n(rng), n(rng));
    pts.push_back(p);
  }
  pts.push_back({Vec3d::Zero(), (Vec6d() << 1, 1, 1, 0, 0, 0).finished(), Vec3d::Zero()});
  pts.push_back({Vec3d(1e-9, -1e-9, 0), (Vec6d() << 1, 1, 1, 0, 0, 0).finished(),
                 Vec3d(500, 0, 0)});
  pts.push_back({Vec3d(30, -20, 40), (Vec6d() << 1, 1, 1, 0, 0, 0).finished(),
                 Vec3d(0, 300, -400)});
  return pts;
}

// Residual Jacobian (3×12, state order [Bc, w, V]) by central differences.
Eigen::Matrix<double, 3, kStateDim> J_central(const Point& p, const Vec3d& Bp, double h) {
  Eigen::Matrix<double, kStateDim, 1> x;
  x << p.Bc, p.w, p.V;
  Eigen::Matrix<double, 3, kStateDim> J;
  const MagResidual res{Bp, 1.0};
  for (int k = 0; k < kStateDim; ++k) {
    auto xp = x, xm = x;
    xp[k] += h;
    xm[k] -= h;
    Vec3d rp, rm;
    res(xp.data(), xp.data() + 3, xp.data() + 9, rp.data());
    res(xm.data(), xm.data() + 3, xm.data() + 9, rm.data());
    J.col(k) = (rp - rm) / (2 * h);
  }
  return J;
}

TEST(MagResidual, ZeroAtTheTruthThatGeneratedIt) {
  std::mt19937 rng(7);
  for (const auto& p : residual_test_points(rng)) {
    const Vec3d Bp = soft_iron_matrix(p.w.data()) * p.Bc + p.V;
    Vec3d r;
    ASSERT_TRUE((MagResidual{Bp, 1.0 / 0.8})(p.Bc.data(), p.w.data(), p.V.data(), r.data()));
    EXPECT_LT(r.norm(), 1e-12 * (1.0 + Bp.norm()));
  }
}

TEST(MagResidual, AttitudeFormMatchesBcForm) {
  const Eigen::Quaterniond q_es = Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Vec3d(1, 2, 3).normalized()));
  const Vec3d m_e(0.0, 15.7, -41.5);
  const Vec6d w = soft_iron_params(paper_table2_W());
  const Vec3d V = paper_table2_V();
  const Vec3d Bc = q_es.conjugate() * m_e;
  const Vec3d Bp(10, -20, 5);
  Vec3d r1, r2;
  MagResidual{Bp, 2.0}(Bc.data(), w.data(), V.data(), r1.data());
  const Eigen::Vector4d q_wxyz(q_es.w(), q_es.x(), q_es.y(), q_es.z());
  MagAttitudeResidual{Bp, 2.0}(q_wxyz.data(), m_e.data(), w.data(), V.data(), r2.data());
  EXPECT_THAT(r2, RelativelyNear(r1, 1e-14));
}

TEST(MagResidual, JacobianMatchesCentralDifference) {
  std::mt19937 rng(7);
  for (const auto& p : residual_test_points(rng)) {
    const Vec3d Bp(1.0, 2.0, 3.0);
    const auto H = mag_jacobians(p.Bc, p.w).H();
    // Central difference, h = 1e-6: the model is bilinear, so no truncation
    // error; round-off ~ε·|Bp|/h ≈ 1e-7 at |Bp| = 500 µT.
    EXPECT_THAT(H, RelativelyNear(J_central(p, Bp, 1e-6), 1e-6));
  }
}

#ifdef IRONCAL_HAVE_CERES_JET
TEST(MagResidual, JacobianMatchesCeresJet) {
  using Jet = ceres::Jet<double, kStateDim>;
  std::mt19937 rng(7);
  for (const auto& p : residual_test_points(rng)) {
    Jet Bc[3], w[6], V[3], r[3];
    for (int i = 0; i < 3; ++i) Bc[i] = Jet(p.Bc[i], kIdxBc + i);
    for (int i = 0; i < 6; ++i) w[i] = Jet(p.w[i], kIdxW + i);
    for (int i = 0; i < 3; ++i) V[i] = Jet(p.V[i], kIdxV + i);
    ASSERT_TRUE((MagResidual{Vec3d(1, 2, 3), 1.0})(Bc, w, V, r));
    Eigen::Matrix<double, 3, kStateDim> J_jet;
    for (int i = 0; i < 3; ++i) J_jet.row(i) = r[i].v.transpose();
    // Analytic and Jet do the same arithmetic in another order: agree to round-off.
    EXPECT_THAT(mag_jacobians(p.Bc, p.w).H(), RelativelyNear(J_jet, 1e-12));
  }
}
#endif

}  // namespace
}  // namespace ironcal
