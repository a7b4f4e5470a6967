// The smoother's other residuals — gyro, gravity, gauges — each zero at the
// truth that generated it, with the first-order response to a known
// perturbation, and Ceres' automatic Jacobian equal to central differences.
#include "ironcal/smoother/factors.h"

#include <cmath>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include <ceres/autodiff_cost_function.h>

#include "ironcal/rotation.h"

namespace ironcal::smoother {
namespace {

Eigen::Vector4d wxyz(const Eigen::Quaterniond& q) { return Eigen::Vector4d(q.w(), q.x(), q.y(), q.z()); }

// Jacobians of a cost function (ambient coordinates) against central
// differences of its own residual.
void expect_jacobians_match_differences(const ceres::CostFunction& cost, std::vector<std::vector<double>> params) {
  const int nr = cost.num_residuals();
  const auto& sizes = cost.parameter_block_sizes();
  std::vector<double*> ptr;
  for (auto& p : params) ptr.push_back(p.data());
  std::vector<std::vector<double>> jac(params.size());
  std::vector<double*> jptr;
  for (std::size_t b = 0; b < params.size(); ++b) {
    jac[b].resize(static_cast<std::size_t>(nr * sizes[b]));
    jptr.push_back(jac[b].data());
  }
  std::vector<double> r(static_cast<std::size_t>(nr)), rp(r), rm(r);
  ASSERT_TRUE(cost.Evaluate(ptr.data(), r.data(), jptr.data()));
  const double h = 1e-6;
  for (std::size_t b = 0; b < params.size(); ++b) {
    for (int k = 0; k < sizes[b]; ++k) {
      const double x = params[b][static_cast<std::size_t>(k)];
      params[b][static_cast<std::size_t>(k)] = x + h;
      cost.Evaluate(ptr.data(), rp.data(), nullptr);
      params[b][static_cast<std::size_t>(k)] = x - h;
      cost.Evaluate(ptr.data(), rm.data(), nullptr);
      params[b][static_cast<std::size_t>(k)] = x;
      for (int i = 0; i < nr; ++i) {
        const double num = (rp[static_cast<std::size_t>(i)] - rm[static_cast<std::size_t>(i)]) / (2 * h);
        const double ana = jac[b][static_cast<std::size_t>(i * sizes[b] + k)];
        EXPECT_NEAR(ana, num, 1e-5 * (1.0 + std::abs(num))) << "block " << b << " param " << k << " residual " << i;
      }
    }
  }
}

struct Fixture {
  std::mt19937 rng{7};
  std::normal_distribution<double> n{0.0, 1.0};
  Vec3d vec(double s) { return s * Vec3d(n(rng), n(rng), n(rng)); }
  Eigen::Quaterniond quat() { return Eigen::Quaterniond(so3_exp(vec(1.0))).normalized(); }
};

TEST(GyroResidual, ZeroAtTruthFirstOrderInARotationAndTheBias) {
  Fixture f;
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::Quaterniond q0 = f.quat(), dq = f.quat();
    GyroResidual g;
    g.dq_bar = wxyz(dq);
    g.J_b = Mat3d::Identity() * 0.05 + 0.01 * Mat3d::Random();
    g.b_bar = f.vec(0.01);
    g.inv_sigma = 1.0 / 0.002;
    const Eigen::Quaterniond q1 = q0 * dq;
    Vec3d b = g.b_bar, r;
    const Eigen::Vector4d a = wxyz(q0), c = wxyz(q1);
    ASSERT_TRUE(g(a.data(), c.data(), b.data(), r.data()));
    EXPECT_LT(r.norm(), 1e-9);
    // q1 turned by a small body-frame rotation ε: r = ε/σ to first order.
    const Vec3d eps = f.vec(1e-5);
    const Eigen::Vector4d c2 = wxyz(q1 * Eigen::Quaterniond(so3_exp(eps)));
    g(a.data(), c2.data(), b.data(), r.data());
    EXPECT_LT((r - eps * g.inv_sigma).norm(), 1e-4 * (eps * g.inv_sigma).norm());
    // The bias: a predicted ΔR·Exp(J_b·δb) the measurement lacks: r = −J_b·δb/σ.
    const Vec3d db = f.vec(1e-6);
    b = g.b_bar + db;
    g(a.data(), c.data(), b.data(), r.data());
    EXPECT_LT((r + g.J_b * db * g.inv_sigma).norm(), 1e-4 * (g.J_b * db * g.inv_sigma).norm());
    ceres::AutoDiffCostFunction<GyroResidual, 3, 4, 4, 3> cost(new GyroResidual(g));
    expect_jacobians_match_differences(cost, {{a.data(), a.data() + 4}, {c2.data(), c2.data() + 4},
                                              {b.data(), b.data() + 3}});
  }
}

TEST(GravityResidual, ZeroAtTruthFirstOrderInATilt) {
  Fixture f;
  for (int trial = 0; trial < 5; ++trial) {
    const Eigen::Quaterniond q = f.quat();
    GravityResidual g{q.conjugate() * Vec3d::UnitZ(), 1.0 / 0.05};
    Vec3d r;
    const Eigen::Vector4d a = wxyz(q);
    ASSERT_TRUE(g(a.data(), r.data()));
    EXPECT_LT(r.norm(), 1e-12);
    // The attitude turned by ε in the earth frame: up = R_esᵀ·Exp(−ε)·z.
    const Vec3d eps = f.vec(1e-6);
    const Eigen::Vector4d b = wxyz(Eigen::Quaterniond(so3_exp(eps)) * q);
    g(b.data(), r.data());
    const Vec3d expect = -(q.conjugate() * eps.cross(Vec3d::UnitZ())) * g.inv_sigma;
    EXPECT_LT((r - expect).norm(), 1e-4 * expect.norm() + 1e-12);
    ceres::AutoDiffCostFunction<GravityResidual, 3, 4> cost(new GravityResidual(g));
    expect_jacobians_match_differences(cost, {{b.data(), b.data() + 4}});
  }
}

TEST(Gauges, ZeroOnTheGaugeFirstOrderOffIt) {
  Vec3d m(0.0, 20.0, -40.0);
  double r = 1.0;
  ASSERT_TRUE(HeadingGauge()(m.data(), &r));
  EXPECT_EQ(r, 0.0);
  m.x() = 1e-6;
  HeadingGauge()(m.data(), &r);
  EXPECT_NEAR(r, 1e-3, 1e-12);
  const FieldStrengthGauge fs{44.3};
  Vec3d me = Vec3d(0.0, 0.6, -0.8) * 44.3;
  fs(me.data(), &r);
  EXPECT_NEAR(r, 0.0, 1e-12);
  me *= 1.0 + 1e-6;  // |m_e| = F·(1 + δ): r = 1e3·δ
  fs(me.data(), &r);
  EXPECT_NEAR(r, 1e-3, 1e-9);
  // det W = 1 on the gauge; W·(1 + δ) has det (1 + δ)³: r ≈ 3e3·δ.
  Mat3d W;
  W << 1.02, 0.01, -0.02, 0.01, 0.97, 0.03, -0.02, 0.03, 1.01;
  W /= std::cbrt(W.determinant());
  Vec6d w(W(0, 0), W(1, 1), W(2, 2), W(0, 1), W(0, 2), W(1, 2));
  UnitDeterminantGauge()(w.data(), &r);
  EXPECT_NEAR(r, 0.0, 1e-9);
  Vec6d w2 = w * (1.0 + 1e-6);
  UnitDeterminantGauge()(w2.data(), &r);
  EXPECT_NEAR(r, 3e-3, 1e-8);
  ceres::AutoDiffCostFunction<FieldStrengthGauge, 1, 3> c1(new FieldStrengthGauge(fs));
  expect_jacobians_match_differences(c1, {{me.data(), me.data() + 3}});
  ceres::AutoDiffCostFunction<UnitDeterminantGauge, 1, 6> c2(new UnitDeterminantGauge());
  expect_jacobians_match_differences(c2, {{w2.data(), w2.data() + 6}});
}

}  // namespace
}  // namespace ironcal::smoother
