#include "ironcal/smoother/smoother.h"
#include "ironcal/pipeline.h"

#include <algorithm>
#include <cmath>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <limits>
#include <random>

#include <ceres/autodiff_cost_function.h>
#include <ceres/loss_function.h>
#include <ceres/manifold.h>
#include <ceres/crs_matrix.h>
#include <ceres/problem.h>

#include "ironcal/log_csv.h"
#include "ironcal/rotation.h"
#include "ironcal/smoother/factors.h"
#include "ironcal/simulator.h"
#include "test_util.h"

namespace ironcal::smoother {
namespace {

constexpr double kRadPerDeg = M_PI / 180.0;

SensorLog sim_log(Motion m, double duration, std::uint32_t seed, double bias_dps, SimLog* truth = nullptr,
                  double mag_delay = 0.0) {
  SimConfig c;
  c.motion = m;
  c.duration = duration;
  c.seed = seed;
  c.gyro_bias = Vec3d::Constant(bias_dps * kRadPerDeg);
  c.mag_delay = mag_delay;
  const SimLog s = simulate(c);
  if (truth) *truth = s;
  return to_sensor_log(s);
}

CalibrationOptions options(double F) {
  CalibrationOptions o;
  o.config.ekf.field_strength = F;
  return o;
}

TEST(MagReadingCost, AnalyticJacobiansEqualAutodiffOnTheManifold) {
  // The analytic cost against the templated functor it implements, at
  // random points: residuals equal, and Jacobians equal in the tangent space
  // (the quaternion's ambient Jacobian times the manifold's PlusJacobian).
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 1.0);
  auto v3 = [&](double s) { return Vec3d(s * n(rng), s * n(rng), s * n(rng)); };
  const ceres::QuaternionManifold manifold;
  for (int trial = 0; trial < 50; ++trial) {
    const Eigen::Quaterniond dq = quat_exp(v3(0.3));
    MagReadingResidual f{MagAttitudeResidual{v3(40.0), 1.0 / 0.8}, v3(2.0),
                         Eigen::Vector4d(dq.w(), dq.x(), dq.y(), dq.z()), skew(v3(0.05)) + 0.04 * Mat3d::Identity()};
    if (trial == 0) {  // a keyframe's own reading: dq = I, J_b = 0
      f.dq = Eigen::Vector4d(1, 0, 0, 0);
      f.J_b.setZero();
    }
    const Eigen::Quaterniond qk = quat_exp(v3(1.5));
    double q[4] = {qk.w(), qk.x(), qk.y(), qk.z()};
    Vec3d m_e = v3(30.0);
    Vec6d w;
    w << 1.0 + 0.05 * n(rng), 1.0 + 0.05 * n(rng), 1.0 + 0.05 * n(rng), 0.03 * n(rng), 0.03 * n(rng), 0.03 * n(rng);
    Vec3d V = v3(20.0), b = v3(0.02);
    double dt = trial % 3 == 0 ? 0.0 : 0.02 * n(rng);
    const double* params[6] = {q, m_e.data(), w.data(), V.data(), b.data(), &dt};
    const int sizes[6] = {4, 3, 6, 3, 3, 1};
    double r_a[3], r_b[3];
    std::vector<std::vector<double>> J_a(6), J_b(6);
    double* ja[6];
    double* jb[6];
    for (int k = 0; k < 6; ++k) {
      J_a[k].resize(3 * sizes[k]);
      J_b[k].resize(3 * sizes[k]);
      ja[k] = J_a[k].data();
      jb[k] = J_b[k].data();
    }
    ceres::AutoDiffCostFunction<MagReadingResidual, 3, 4, 3, 6, 3, 3, 1> autodiff(new MagReadingResidual(f));
    MagReadingCost analytic(f);
    ASSERT_TRUE(autodiff.Evaluate(params, r_a, ja));
    ASSERT_TRUE(analytic.Evaluate(params, r_b, jb));
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(r_a[i], r_b[i], 1e-9 * (1.0 + std::abs(r_a[i])));
    double pj[12];
    manifold.PlusJacobian(q, pj);
    const Eigen::Map<const Eigen::Matrix<double, 4, 3, Eigen::RowMajor>> PJ(pj);
    const Eigen::Matrix<double, 3, 3> Jq_a =
        Eigen::Map<const Eigen::Matrix<double, 3, 4, Eigen::RowMajor>>(ja[0]) * PJ;
    const Eigen::Matrix<double, 3, 3> Jq_b =
        Eigen::Map<const Eigen::Matrix<double, 3, 4, Eigen::RowMajor>>(jb[0]) * PJ;
    EXPECT_LT((Jq_a - Jq_b).norm(), 1e-8 * (1.0 + Jq_a.norm())) << "trial " << trial << "\n" << Jq_a << "\n" << Jq_b;
    for (int k = 1; k < 6; ++k) {
      double diff = 0.0, scale = 1.0;
      for (int i = 0; i < 3 * sizes[k]; ++i) {
        diff = std::max(diff, std::abs(J_a[k][i] - J_b[k][i]));
        scale = std::max(scale, std::abs(J_a[k][i]));
      }
      // The bias and offset Jacobians use the first-order right Jacobian,
      // as exact as autodiff of the closed form.
      EXPECT_LT(diff, 1e-7 * scale) << "block " << k << ", trial " << trial;
    }
  }
}

// A keyframe's readings at a random point, a few of them outliers, for KeyframeMagCost.
struct KeyframePoint {
  std::vector<MagReadingResidual> readings;
  double q[4];
  Vec3d m_e;
  Vec6d w;
  Vec3d V, b;
  double dt;
  const double* params[6];
  static constexpr int kSizes[6] = {4, 3, 6, 3, 3, 1};

  // spread: of the readings' attitudes about the keyframe's and of their
  // gyro terms (0: every reading's Jacobian the same, a Gram of rank 4).
  explicit KeyframePoint(std::uint32_t seed, int n_readings = 6, double spread = 1.0) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> n(0.0, 1.0);
    auto v3 = [&](double s) { return Vec3d(s * n(rng), s * n(rng), s * n(rng)); };
    const Eigen::Quaterniond qk = quat_exp(v3(1.5));
    q[0] = qk.w(), q[1] = qk.x(), q[2] = qk.y(), q[3] = qk.z();
    m_e = Vec3d(0.0, 20.0, -40.0);
    w << 1.0 + 0.05 * n(rng), 1.0 + 0.05 * n(rng), 1.0 + 0.05 * n(rng), 0.03 * n(rng), 0.03 * n(rng), 0.03 * n(rng);
    V = v3(20.0);
    b = v3(0.02);
    dt = 0.01 * n(rng);
    for (int i = 0; i < n_readings; ++i) {
      const Eigen::Quaterniond dq = quat_exp(v3(0.05 * i * spread));
      MagReadingResidual f{MagAttitudeResidual{Vec3d::Zero(), 1.0 / 0.8}, spread * v3(1.0),
                           Eigen::Vector4d(dq.w(), dq.x(), dq.y(), dq.z()),
                           i == 0 ? Mat3d::Zero() : skew(spread * v3(0.02))};
      double r[3];
      const double* p[6] = {q, m_e.data(), w.data(), V.data(), b.data(), &dt};
      MagReadingCost(f).Evaluate(p, r, nullptr);  // the reading the model predicts, then noise or an outlier
      f.mag.Bp = Eigen::Map<Vec3d>(r) * 0.8 + v3(i == 3 ? 15.0 : 1.0);
      readings.push_back(f);
    }
    const double* p[6] = {q, m_e.data(), w.data(), V.data(), b.data(), &dt};
    std::copy(p, p + 6, params);
  }
};

// Residuals and Jacobians (all blocks side by side, 3 rows per reading) of a cost at kp.
struct Linearised {
  Eigen::VectorXd r;
  Eigen::MatrixXd J;  // ambient columns
};
Linearised linearise(const ceres::CostFunction& cost, const KeyframePoint& kp) {
  const int rows = cost.num_residuals();
  Linearised out{Eigen::VectorXd(rows), Eigen::MatrixXd(rows, 20)};
  std::vector<std::vector<double>> J(6);
  double* jp[6];
  for (int k = 0; k < 6; ++k) {
    J[k].resize(static_cast<std::size_t>(rows * KeyframePoint::kSizes[k]));
    jp[k] = J[k].data();
  }
  EXPECT_TRUE(cost.Evaluate(kp.params, out.r.data(), jp));
  for (int k = 0, at = 0; k < 6; at += KeyframePoint::kSizes[k++]) {
    out.J.middleCols(at, KeyframePoint::kSizes[k]) =
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(jp[k], rows,
                                                                                           KeyframePoint::kSizes[k]);
  }
  return out;
}

// kp's readings one Ceres block each, the loss given to Ceres: the reference
// KeyframeMagCost is checked against.
struct PerReadingProblem {
  double q[4];
  Vec3d m_e, V, b;
  Vec6d w;
  double dt;
  ceres::Problem P;
  std::vector<double*> blocks;
  static ceres::Problem::Options options() {
    ceres::Problem::Options po;
    po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
    return po;
  }
  PerReadingProblem(const KeyframePoint& kp, const ceres::LossFunction* loss)
      : m_e(kp.m_e), V(kp.V), b(kp.b), w(kp.w), dt(kp.dt), P(options()) {
    std::copy(kp.q, kp.q + 4, q);
    blocks = {q, m_e.data(), w.data(), V.data(), b.data(), &dt};
    for (const MagReadingResidual& f : kp.readings) {
      P.AddResidualBlock(new MagReadingCost(f), const_cast<ceres::LossFunction*>(loss), blocks);
    }
  }
};

TEST(KeyframeMagCost, WithoutALossItIsEachReadingsCostStacked) {
  const KeyframePoint kp(11);
  const RobustLinearisation mode = RobustLinearisation::kExactCost;
  const KeyframeMagCost cost(kp.readings, nullptr, &mode);
  ASSERT_EQ(cost.num_residuals(), 18);
  const Linearised all = linearise(cost, kp);
  for (std::size_t i = 0; i < kp.readings.size(); ++i) {
    const Linearised one = linearise(MagReadingCost(kp.readings[i]), kp);
    const int at = 3 * static_cast<int>(i);
    EXPECT_LT((all.r.segment(at, 3) - one.r).norm(), 1e-12 * (1.0 + one.r.norm()));
    EXPECT_LT((all.J.middleRows(at, 3) - one.J).norm(), 1e-12 * (1.0 + one.J.norm()));
  }
}

TEST(KeyframeMagCost, TheSolveLinearisationIsTheRobustCostWithItsExactJacobian) {
  // kExactCost: ½|r|² equals Ceres' robust cost ½·Σρ(s) of the readings one
  // block each, and the Jacobian is the derivative of r (central
  // differences; the attitude along the manifold's tangent).
  const KeyframePoint kp(12);
  const ceres::CauchyLoss loss(3.0);
  const RobustLinearisation mode = RobustLinearisation::kExactCost;
  const KeyframeMagCost cost(kp.readings, &loss, &mode);
  PerReadingProblem ref(kp, &loss);
  double ceres_cost = 0.0;
  ASSERT_TRUE(ref.P.Evaluate(ceres::Problem::EvaluateOptions(), &ceres_cost, nullptr, nullptr, nullptr));
  const Linearised lin = linearise(cost, kp);
  EXPECT_NEAR(0.5 * lin.r.squaredNorm(), ceres_cost, 1e-10 * ceres_cost);
  // Numerical Jacobian in the tangent (attitude: Plus(q, δ)) against the analytic one times PlusJacobian.
  const ceres::QuaternionManifold manifold;
  double pj[12];
  manifold.PlusJacobian(kp.q, pj);
  Eigen::MatrixXd J_tan(lin.J.rows(), 19);
  J_tan.leftCols(3) = lin.J.leftCols(4) * Eigen::Map<const Eigen::Matrix<double, 4, 3, Eigen::RowMajor>>(pj);
  J_tan.rightCols(16) = lin.J.rightCols(16);
  const double h = 1e-6;
  for (int c = 0; c < 19; ++c) {
    Eigen::VectorXd r_pm[2];
    for (int sgn = 0; sgn < 2; ++sgn) {
      KeyframePoint x = kp;
      const double d = sgn == 0 ? h : -h;
      double q_new[4];
      if (c < 3) {
        double delta[3] = {0, 0, 0};
        delta[c] = d;
        manifold.Plus(kp.q, delta, q_new);
      } else {
        std::copy(kp.q, kp.q + 4, q_new);
      }
      std::copy(q_new, q_new + 4, x.q);
      double* euclid[5] = {x.m_e.data(), x.w.data(), x.V.data(), x.b.data(), &x.dt};
      for (int k = 1, at = 3; k < 6; at += KeyframePoint::kSizes[k++]) {
        if (c >= at && c < at + KeyframePoint::kSizes[k]) euclid[k - 1][c - at] += d;
      }
      const double* p[6] = {x.q, x.m_e.data(), x.w.data(), x.V.data(), x.b.data(), &x.dt};
      std::copy(p, p + 6, x.params);
      r_pm[sgn] = Eigen::VectorXd(lin.r.size());
      ASSERT_TRUE(cost.Evaluate(x.params, r_pm[sgn].data(), nullptr));
    }
    const Eigen::VectorXd num = (r_pm[0] - r_pm[1]) / (2.0 * h);
    EXPECT_LT((num - J_tan.col(c)).norm(), 1e-5 * (1.0 + num.norm())) << "column " << c;
  }
}

// ρ(s) = s + s²/20: ρ'' > 0, where ceres::Corrector's α term acts.
struct ConvexLoss : ceres::LossFunction {
  void Evaluate(double s, double rho[3]) const override {
    rho[0] = s + s * s / 20.0;
    rho[1] = 1.0 + s / 10.0;
    rho[2] = 0.1;
  }
};

TEST(KeyframeMagCost, TheInformationLinearisationIsCeresOwnWithTheLossPerReading) {
  // kInformation: Jᵀr and JᵀJ equal those ceres::Problem::Evaluate gives for
  // the same readings one block each with the loss given to Ceres.
  const KeyframePoint kp(13, 8);  // 24 rows: returned compressed to 20
  for (int which = 0; which < 2; ++which) {
    // Cauchy (ρ'' < 0: Ceres scales by √ρ' alone), and a loss with ρ'' > 0
    // (the corrector's α term).
    std::unique_ptr<ceres::LossFunction> loss(which == 0 ? static_cast<ceres::LossFunction*>(new ceres::CauchyLoss(3.0))
                                                         : new ConvexLoss);
    const RobustLinearisation mode = RobustLinearisation::kInformation;
    const KeyframeMagCost cost(kp.readings, loss.get(), &mode);
    const Linearised lin = linearise(cost, kp);
    PerReadingProblem ref(kp, loss.get());
    ceres::Problem::EvaluateOptions eo;
    eo.parameter_blocks = ref.blocks;  // no manifold: ambient columns, as lin.J
    std::vector<double> r;
    ceres::CRSMatrix crs;
    ASSERT_TRUE(ref.P.Evaluate(eo, nullptr, &r, nullptr, &crs));
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
    for (int i = 0; i < crs.num_rows; ++i) {
      for (int k = crs.rows[i]; k < crs.rows[i + 1]; ++k) J(i, crs.cols[k]) = crs.values[k];
    }
    const Eigen::VectorXd rv = Eigen::Map<const Eigen::VectorXd>(r.data(), static_cast<Eigen::Index>(r.size()));
    const Eigen::MatrixXd H_ceres = J.transpose() * J, H = lin.J.transpose() * lin.J;
    EXPECT_LT((H - H_ceres).norm(), 1e-9 * H_ceres.norm()) << "loss " << which;
    EXPECT_LT((lin.J.transpose() * lin.r - J.transpose() * rv).norm(), 1e-9 * (J.transpose() * rv).norm());
  }
}

// Residuals and Jacobians of cost at kp with only the blocks in want asked
// for; the columns of the others zero.
Linearised linearise_blocks(const ceres::CostFunction& cost, const double* const* params, const bool* want) {
  const int rows = cost.num_residuals();
  Linearised out{Eigen::VectorXd(rows), Eigen::MatrixXd::Zero(rows, 20)};
  std::vector<std::vector<double>> J(6);
  double* jp[6];
  for (int k = 0; k < 6; ++k) {
    J[k].resize(static_cast<std::size_t>(rows * KeyframePoint::kSizes[k]));
    jp[k] = want[k] ? J[k].data() : nullptr;
  }
  EXPECT_TRUE(cost.Evaluate(params, out.r.data(), jp));
  for (int k = 0, at = 0; k < 6; at += KeyframePoint::kSizes[k++]) {
    if (!want[k]) continue;
    out.J.middleCols(at, KeyframePoint::kSizes[k]) =
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(jp[k], rows,
                                                                                           KeyframePoint::kSizes[k]);
  }
  return out;
}

TEST(KeyframeMagCost, MoreThanSixReadingsAreTwentyRowsWithTheStackedReadingsCostGradientAndInformation) {
  // Above 20 rows the block returns 20 whose ½|r|², Jᵀr and JᵀJ are those of
  // its readings' rows stacked (each reading a block of its own here): what
  // a Levenberg-Marquardt step, a covariance or a marginalisation uses. With
  // and without a loss, in both linearisations, with blocks left out (held
  // constant), the cost alone (no Jacobians), and readings whose Jacobians
  // are all the same (a rank-deficient Gram, as at rest).
  const ceres::CauchyLoss cauchy(3.0);
  const ConvexLoss convex;
  for (const auto& [n, spread] : {std::pair{7, 1.0}, std::pair{30, 1.0}, std::pair{12, 0.0}, std::pair{12, 1e-4}, std::pair{12, 1e-2}}) {
    const KeyframePoint kp(14, n, spread);
    for (const ceres::LossFunction* loss : {static_cast<const ceres::LossFunction*>(nullptr),
                                            static_cast<const ceres::LossFunction*>(&cauchy),
                                            static_cast<const ceres::LossFunction*>(&convex)}) {
      for (RobustLinearisation mode : {RobustLinearisation::kExactCost, RobustLinearisation::kInformation}) {
        const KeyframeMagCost cost(kp.readings, loss, &mode);
        ASSERT_EQ(cost.num_residuals(), 20);
        for (int held = 0; held < 2; ++held) {
          // held: m_e and the time offset constant.
          const bool want[6] = {true, held == 0, true, true, true, held == 0};
          const Linearised lin = linearise_blocks(cost, kp.params, want);
          double cost_ref = 0.0;
          Eigen::VectorXd g_ref = Eigen::VectorXd::Zero(20);
          Eigen::MatrixXd H_ref = Eigen::MatrixXd::Zero(20, 20);
          for (const MagReadingResidual& f : kp.readings) {
            const KeyframeMagCost one({f}, loss, &mode);
            const Linearised o = linearise_blocks(one, kp.params, want);
            cost_ref += 0.5 * o.r.squaredNorm();
            g_ref += o.J.transpose() * o.r;
            H_ref += o.J.transpose() * o.J;
          }
          const std::string what = "n " + std::to_string(n) + " spread " + std::to_string(spread) + (loss ? " loss" : "") +
                                   (mode == RobustLinearisation::kExactCost ? " exact" : " information") +
                                   (held ? " held" : "");
          EXPECT_NEAR(0.5 * lin.r.squaredNorm(), cost_ref, 1e-12 * cost_ref) << what;
          EXPECT_LT((lin.J.transpose() * lin.r - g_ref).norm(), 1e-9 * g_ref.norm()) << what;
          EXPECT_LT((lin.J.transpose() * lin.J - H_ref).norm(), 1e-9 * H_ref.norm()) << what;
          Eigen::VectorXd r(20);
          ASSERT_TRUE(cost.Evaluate(kp.params, r.data(), nullptr));
          EXPECT_NEAR(0.5 * r.squaredNorm(), cost_ref, 1e-12 * cost_ref) << what;
        }
      }
    }
  }
}

// A reading that is not finite: the evaluation fails or its residuals are
// not finite, with and without Jacobians, compressed or not, so Ceres
// refuses the point (never zeros, which would look like a perfect fit).
TEST(KeyframeMagCost, ANonFiniteReadingIsNeverAFiniteResult) {
  const ceres::CauchyLoss cauchy(3.0);
  const RobustLinearisation mode = RobustLinearisation::kExactCost;
  for (int n : {4, 12}) {
    for (double bad : {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()}) {
      KeyframePoint kp(15, n);
      kp.readings[2].mag.Bp.y() = bad;
      for (const ceres::LossFunction* loss : {static_cast<const ceres::LossFunction*>(nullptr),
                                              static_cast<const ceres::LossFunction*>(&cauchy)}) {
        const KeyframeMagCost cost(kp.readings, loss, &mode);
        const std::string what = "n " + std::to_string(n) + " " + std::to_string(bad) + (loss ? " loss" : "");
        Eigen::VectorXd r(cost.num_residuals());
        const bool ok_cost = cost.Evaluate(kp.params, r.data(), nullptr);
        EXPECT_FALSE(ok_cost && r.allFinite()) << what << ": cost only";
        std::vector<std::vector<double>> J(6);
        double* jp[6];
        for (int k = 0; k < 6; ++k) {
          J[k].assign(static_cast<std::size_t>(cost.num_residuals() * KeyframePoint::kSizes[k]), 0.0);
          jp[k] = J[k].data();
        }
        r.setZero();
        const bool ok_jac = cost.Evaluate(kp.params, r.data(), jp);
        EXPECT_FALSE(ok_jac && r.allFinite()) << what << ": with Jacobians";
      }
    }
  }
}

TEST(SmootherBatch, RecoversWVAndGyroBiasOnSimulatedMotions) {
  for (Motion m : {Motion::kFigure8, Motion::kPhoneCall, Motion::kWalking}) {
    SimLog s;
    const SensorLog log = sim_log(m, 60.0, 1, 0.5, &s);
    const SmootherRun run = calibrate_log_batch(log, options(52.6), SmootherConfig());
    ASSERT_TRUE(run.result.usable) << motion_name(m) << ": " << run.result.message;
    const SmootherEstimate& e = run.estimate;
    ASSERT_TRUE(e.sigma_V && e.sigma_W && e.sigma_bias);
    // Bounds from the solver's own covariance (4σ: three parameters per
    // motion, three motions) and absolute sanity bounds.
    for (int i = 0; i < 3; ++i) {
      EXPECT_LT(std::abs(e.V[i] - s.V[i]), 4.0 * (*e.sigma_V)[i] + 0.02) << motion_name(m) << " V" << i;
      EXPECT_LT(std::abs(e.gyro_bias[i] - 0.5 * kRadPerDeg), 4.0 * (*e.sigma_bias)[i]) << motion_name(m) << " b" << i;
    }
    EXPECT_LT((e.V - s.V).norm(), 1.5) << motion_name(m);
    EXPECT_LT((e.W - s.W).cwiseAbs().maxCoeff(), 0.03) << motion_name(m);
    EXPECT_LT((e.W - s.W).norm(), 0.5 * (Mat3d::Identity() - s.W).norm()) << motion_name(m);  // far better than W = I
    EXPECT_LT((e.W - s.W).cwiseQuotient(*e.sigma_W).cwiseAbs().maxCoeff(), 4.0) << motion_name(m);
    EXPECT_NEAR(e.field_strength, 52.6, 0.1);
    EXPECT_TRUE(e.solver.converged) << e.solver.message;
  }
}

// The filter has no magnetometer, so its heading drifts with the gyro's bias
// (0.5 °/s about each axis here: tens of degrees in 3 minutes). The batch
// starts from its attitudes turned towards the frontend's magnetic north,
// and so starts near the minimum. Measured: 5 iterations, the initial cost
// 1.5× the final; from the filter's attitudes as they are, 30 and 17×.
TEST(SmootherBatch, StartsFromTheFilterAttitudesWithTheirHeadingDriftTakenOut) {
  SimLog s;
  const SensorLog log = sim_log(Motion::kWalking, 180.0, 4, 0.5, &s);
  const SmootherRun run = calibrate_log_batch(log, CalibrationOptions(), SmootherConfig());
  ASSERT_TRUE(run.result.usable) << run.result.message;
  const SmootherEstimate& e = run.estimate;
  EXPECT_TRUE(e.solver.converged) << e.solver.message;
  EXPECT_LE(e.solver.iterations, 10);
  EXPECT_LT(e.solver.initial_cost, 3.0 * e.solver.final_cost);
  EXPECT_LT((e.V - s.V).norm(), 0.3);
}

// The batch's soft-iron model: the full W where the motion determines it,
// fewer parameters where it does not, each model holding its structure.
TEST(SmootherBatch, SoftIronModelIsTheSimplestTheDataSupport) {
  // 60 s of figure 8 with the paper's W: the full model.
  SimLog s;
  const SmootherRun full = calibrate_log_batch(sim_log(Motion::kFigure8, 60.0, 1, 0.0, &s), options(52.6),
                                               SmootherConfig());
  ASSERT_TRUE(full.result.usable);
  EXPECT_EQ(full.result.soft_iron_model, "full");
  ASSERT_TRUE(full.estimate.chi2_anisotropy && full.estimate.chi2_off_diagonal);
  EXPECT_GT(*full.estimate.chi2_off_diagonal, 6.0);
  // 6 s of a phone call, hard iron only (W = I): too little for nine
  // parameters; the scale model is chosen, and its V is at least as close
  // as the full model's, within its own 4σ.
  SimConfig c;
  c.motion = Motion::kPhoneCall;
  c.duration = 6.0;
  c.seed = 2;
  c.W = Mat3d::Identity();
  const SimLog g = simulate(c);
  const SensorLog gentle = to_sensor_log(g);
  const SmootherRun a = calibrate_log_batch(gentle, options(52.6), SmootherConfig());
  SmootherConfig fc;
  fc.soft_iron_model = SoftIronModel::kFull;
  const SmootherRun f = calibrate_log_batch(gentle, options(52.6), fc);
  ASSERT_TRUE(a.result.usable) << a.result.message;
  EXPECT_EQ(a.result.soft_iron_model, "scale");
  EXPECT_LT((a.result.V - g.V).norm(), (f.result.V - g.V).norm());
  ASSERT_TRUE(a.result.sigma_V);
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(a.result.V[i] - g.V[i]), 4.0 * (*a.result.sigma_V)[i]);
  const Mat3d& W = a.result.W;
  EXPECT_NEAR(W(0, 0), W(1, 1), 1e-5);
  EXPECT_NEAR(W(1, 1), W(2, 2), 1e-5);
  EXPECT_LT(Vec3d(W(0, 1), W(0, 2), W(1, 2)).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_EQ(f.result.soft_iron_model, "full");
  EXPECT_FALSE(f.estimate.chi2_anisotropy);
  // Asked for: a diagonal W.
  SmootherConfig dc;
  dc.soft_iron_model = SoftIronModel::kDiagonal;
  const SmootherRun d = calibrate_log_batch(gentle, options(52.6), dc);
  EXPECT_EQ(d.result.soft_iron_model, "diagonal");
  EXPECT_LT(Vec3d(d.result.W(0, 1), d.result.W(0, 2), d.result.W(1, 2)).cwiseAbs().maxCoeff(), 1e-5);
  EXPECT_EQ(soft_iron_model_from_name("scale"), SoftIronModel::kScale);
  EXPECT_THROW(soft_iron_model_from_name("sphere"), std::invalid_argument);
}

TEST(SmootherBatch, EstimatesTheMagnetometerTimeOffset) {
  SimLog s;
  const SensorLog log = sim_log(Motion::kFigure8, 40.0, 2, 0.0, &s, 0.012);
  const SmootherRun run = calibrate_log_batch(log, options(52.6), SmootherConfig());
  ASSERT_TRUE(run.estimate.sigma_time_offset.has_value());
  EXPECT_NEAR(run.estimate.time_offset, 0.012, 3.0 * *run.estimate.sigma_time_offset + 2e-4);
  EXPECT_LT(*run.estimate.sigma_time_offset, 0.002);
}

TEST(SmootherBatch, OracleWithTrueAttitudesRecoversTheDistortion) {
  SimLog s;
  const SensorLog log = sim_log(Motion::kPhoneCall, 30.0, 3, 0.0, &s);
  SmootherConfig c;
  c.estimate_time_offset = false;
  const SmootherRun run = calibrate_log_batch(log, options(52.6), c, /*fix_attitude_to_reference=*/true);
  ASSERT_TRUE(run.result.usable) << run.result.message;
  // Attitudes known exactly: only the magnetometer noise is left (σ ~0.3 µT per axis).
  EXPECT_LT((run.estimate.V - s.V).norm(), 1.0);
  EXPECT_THAT(run.estimate.m_e, test::RelativelyNear(s.m_e, 0.01));
  // σ of W and V with the bias held (it has none of its own).
  ASSERT_TRUE(run.estimate.sigma_V.has_value()) << run.estimate.message;
  ASSERT_TRUE(run.estimate.sigma_W.has_value());
  EXPECT_FALSE(run.estimate.sigma_bias.has_value());
  for (int i = 0; i < 3; ++i) {
    EXPECT_GT((*run.estimate.sigma_V)[i], 0.01) << i;
    EXPECT_LT((*run.estimate.sigma_V)[i], 1.0) << i;
    EXPECT_LT(std::abs(run.estimate.V[i] - s.V[i]), 4.0 * (*run.estimate.sigma_V)[i]) << i;
  }
  EXPECT_TRUE(run.result.sigma_V.has_value());
}

// The window marginalises what leaves it; at the end of the same stream it
// must agree with the batch over the same residuals far inside their σ.
TEST(SlidingWindow, AgreesWithTheBatchOnTheSameData) {
  SimLog s;
  const SensorLog log = sim_log(Motion::kPhoneCall, 30.0, 4, 0.5, &s);
  SmootherConfig c;
  c.attach_readings = false;  // keeps the test fast; the same for both
  c.window_length = 10.0;
  // The window's marginalisation against the batch, on the keyframes both
  // solve: without the frontend EKF's V, which summarises the readings
  // before the window by the EKF's model, not the batch's (with it, W is
  // 0.26σ from the batch's).
  c.frontend_V_prior_scale = 0.0;
  const SmootherRun b = calibrate_log_batch(log, options(52.6), c);
  const SmootherRun w = calibrate_log_window(log, options(52.6), c);
  ASSERT_TRUE(b.result.usable && w.result.usable) << b.result.message << w.result.message;
  const Vec3d sV = *b.estimate.sigma_V;
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(w.estimate.V[i] - b.estimate.V[i]), 0.25 * sV[i]) << i;
  EXPECT_LT((w.estimate.W - b.estimate.W).cwiseQuotient(*b.estimate.sigma_W).cwiseAbs().maxCoeff(), 0.25);
  EXPECT_LT((w.estimate.gyro_bias - b.estimate.gyro_bias).norm(), 0.25 * b.estimate.sigma_bias->norm());
  // The window's covariance includes the marginalised past: σ close to the batch's.
  EXPECT_THAT(*w.estimate.sigma_V, test::RelativelyNear(sV, 0.3));
  EXPECT_LE(w.estimate.keyframes, 10.0 * c.keyframe_rate + 2);
  // Readings left out between keyframes are said so (their row status is the frontend's "used").
  EXPECT_THAT(w.result.message, ::testing::HasSubstr("readings between keyframes left out"));
}

TEST(SlidingWindow, SolvingEveryFewKeyframesEndsAtTheSameEstimate) {
  const SensorLog log = sim_log(Motion::kPhoneCall, 30.0, 4, 0.5);
  SmootherConfig c;
  c.attach_readings = false;
  const SmootherRun each = calibrate_log_window(log, options(52.6), c);
  c.window_solve_every = 8;
  const SmootherRun few = calibrate_log_window(log, options(52.6), c);
  ASSERT_TRUE(each.result.usable && few.result.usable) << each.result.message << few.result.message;
  const Vec3d sV = *each.estimate.sigma_V;
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(few.estimate.V[i] - each.estimate.V[i]), 0.05 * sV[i]) << i;
  EXPECT_LT((few.estimate.W - each.estimate.W).cwiseQuotient(*each.estimate.sigma_W).cwiseAbs().maxCoeff(), 0.05);
  EXPECT_THAT(*few.estimate.sigma_V, test::RelativelyNear(sV, 0.05));
  c.window_solve_every = 0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

TEST(SlidingWindow, BatchAndWindowBeatTheEkfOnShortLimitedMotionWithGyroBias) {
  // 20 s of phone-call motion with 0.5 °/s gyro bias, 4 seeds: the EKF has
  // no bias state and the biased rotation leaks into W and V.
  double e_ekf = 0, e_batch = 0, e_window = 0;
  for (std::uint32_t seed = 1; seed <= 4; ++seed) {
    SimLog s;
    const SensorLog log = sim_log(Motion::kPhoneCall, 20.0, seed, 0.5, &s);
    SmootherConfig c;
    c.attach_readings = false;
    e_ekf += (calibrate_log(log, options(52.6)).V - s.V).squaredNorm();
    e_batch += (calibrate_log_batch(log, options(52.6), SmootherConfig()).estimate.V - s.V).squaredNorm();
    e_window += (calibrate_log_window(log, options(52.6), c).estimate.V - s.V).squaredNorm();
  }
  // Measured RMS |V − V_true|: EKF 1.9 µT, batch 0.4, window (decimated) 0.8.
  EXPECT_LT(e_batch, 0.36 * e_ekf);   // RMS ratio below 0.6
  EXPECT_LT(e_window, 0.36 * e_ekf);
}

const SensorLog& broad02() {
  static const SensorLog log = read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"));
  return log;
}

TEST(KeyframeMagCost, OnARealLogsKeyframesTheTwentyRowsHaveTheStackedCostGradientAndInformation) {
  // The keyframes of the shipped 02 piece (286 Hz, 20 Hz keyframes: 5 s of
  // rest, then slow rotation), their readings' Grams as rank-deficient as
  // real data makes them, at the frontend's attitudes and a plausible
  // point, with the solve's loss: each block's 20 rows against its readings
  // one block each.
  const SensorLog& log = broad02();
  SmootherConfig c;
  KeyframeBuilder builder(c);
  std::vector<Keyframe> kfs;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) builder.add_imu(log.t[i], log.gyr[i], log.acc[i]);
    if (log.has_mag[i]) {
      builder.add_mag(log.t[i], log.mag[i]);
      if (builder.completed()) kfs.push_back(*builder.completed());
    }
  }
  ASSERT_GT(kfs.size(), 500u);
  const ceres::CauchyLoss loss(3.0);
  const RobustLinearisation mode = RobustLinearisation::kExactCost;
  Vec3d m_e(0.0, 20.0, -40.0), V(1.0, -2.0, 3.0), b(0.001, -0.002, 0.001);
  Vec6d w;
  w << 1.02, 0.98, 1.0, 0.01, -0.02, 0.01;
  double dt = 0.01;
  const bool want[6] = {true, true, true, true, true, true};
  std::size_t compressed = 0;
  for (const Keyframe& kf : kfs) {
    std::vector<MagReadingResidual> readings{
        {MagAttitudeResidual{kf.Bp, 1.0 / 0.84}, kf.gyr, Eigen::Vector4d(1, 0, 0, 0), Mat3d::Zero()}};
    for (const AttachedReading& a : kf.readings) {
      readings.push_back({MagAttitudeResidual{a.Bp, 1.0 / 0.84}, a.gyr,
                          Eigen::Vector4d(a.dq.w(), a.dq.x(), a.dq.y(), a.dq.z()), a.J_b});
    }
    const KeyframeMagCost cost(readings, &loss, &mode);
    if (cost.num_residuals() != 20) continue;
    ++compressed;
    const double q[4] = {kf.q_init.w(), kf.q_init.x(), kf.q_init.y(), kf.q_init.z()};
    const double* params[6] = {q, m_e.data(), w.data(), V.data(), b.data(), &dt};
    const Linearised lin = linearise_blocks(cost, params, want);
    double cost_ref = 0.0;
    Eigen::VectorXd g_ref = Eigen::VectorXd::Zero(20);
    Eigen::MatrixXd H_ref = Eigen::MatrixXd::Zero(20, 20);
    for (const MagReadingResidual& f : readings) {
      const Linearised o = linearise_blocks(KeyframeMagCost({f}, &loss, &mode), params, want);
      cost_ref += 0.5 * o.r.squaredNorm();
      g_ref += o.J.transpose() * o.r;
      H_ref += o.J.transpose() * o.J;
    }
    ASSERT_NEAR(0.5 * lin.r.squaredNorm(), cost_ref, 1e-11 * cost_ref) << "keyframe at " << kf.t;
    ASSERT_LT((lin.J.transpose() * lin.r - g_ref).norm(), 1e-9 * g_ref.norm()) << "keyframe at " << kf.t;
    ASSERT_LT((lin.J.transpose() * lin.J - H_ref).norm(), 1e-9 * H_ref.norm()) << "keyframe at " << kf.t;
  }
  EXPECT_GT(compressed, kfs.size() / 2);
}

TEST(SmootherBatch, RecoversPaperDistortionOnRealBroad02) {
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SmootherRun clean = calibrate_log_batch(broad02(), options(44.3), SmootherConfig());
  const SmootherRun dist = calibrate_log_batch(test::distort(broad02(), W, V), options(44.3), SmootherConfig());
  ASSERT_TRUE(clean.result.usable && dist.result.usable);
  // The undistorted log keeps its own small offset V0 (the batch finds ~0.4
  // µT); distorting maps it to W·V0 + V. Against that the batch is exact to
  // a few hundredths of a µT (measured 0.016 µT on the whole trial 02).
  EXPECT_LT((dist.estimate.V - (W * clean.estimate.V + V)).norm(), 0.1);
  EXPECT_LT((dist.estimate.V - V).norm(), 1.0);
  // |Bc| RMS within 10 % of the undistorted data's own floor (issue 3).
  EXPECT_LT(dist.result.rms_after, 1.1 * clean.result.rms_before);
  EXPECT_NEAR(dist.estimate.time_offset, 0.012, 0.002);  // BROAD's lag, ~12 ms in every trial
}

TEST(SmootherBatchAndWindow, NoFieldStrengthOnDistortedBroad02WithARestFirst) {
  // A user's first run: no field strength (det W = 1 gauge), the log starting
  // with a 5 s rest. Both must recover V as well as with the field strength:
  // the window starts only once the frontend EKF has determined V (before,
  // it began from |m_e| ≈ 110 µT and V = 0, and ended 116 µT off).
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SensorLog log = test::distort(broad02(), W, V);
  const SmootherRun clean = calibrate_log_batch(broad02(), options(44.3), SmootherConfig());
  const Vec3d V_true = W * clean.estimate.V + V;
  CalibrationOptions none;
  const SmootherRun b = calibrate_log_batch(log, none, SmootherConfig());
  const SmootherRun w = calibrate_log_window(log, none, SmootherConfig());
  for (const SmootherRun* run : {&b, &w}) {
    const CalibrationResult& r = run->result;
    ASSERT_TRUE(r.usable) << r.message;
    EXPECT_NEAR(r.W.determinant(), 1.0, 1e-3);  // the det gauge is a residual, not a constraint
  }
  EXPECT_LT((b.result.V - V_true).norm(), 0.3);
  EXPECT_NEAR(b.result.field_strength, 44.3, 0.7);
  // The window starts once the frontend knows V to 2 µT, a few seconds into
  // this piece's 45 s of motion: measured 0.63 µT, F 45.06 µT. On the whole
  // trial (below) it reaches the 0.3 µT of the target.
  EXPECT_LT((w.result.V - V_true).norm(), 1.0);
  EXPECT_NEAR(w.result.field_strength, 44.3, 1.0);
}

TEST(SlidingWindow, AMagnetPutOnInMotionStartsTheWindowAfresh) {
  // A magnet put on at 60 s and left, in motion throughout. The frontend's
  // change detector re-opens; the window starts afresh there, so its output
  // from then on is fitted to the readings with the magnet alone. With the
  // detector off, one window spans both and its output lags the change by
  // the window's memory (the marginal prior keeps the old W, V).
  SimConfig c;
  c.duration = 120.0;
  c.seed = 4;
  SimLog s = simulate(c);
  const Vec3d dV(12.0, -6.0, 9.0);
  for (std::size_t j = 0; j < s.t_mag.size(); ++j) {
    if (s.t_mag[j] >= 60.0) s.mag[j] += dV;
  }
  const SensorLog log = to_sensor_log(s);
  // RMS angle between each row's output and the true Bc over 70–120 s.
  auto output_error = [&](const CalibrationResult& r) {
    double sq = 0.0;
    int n = 0;
    std::size_t j = 0;
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (!log.has_mag[i]) continue;
      while (s.t_mag[j] < log.t[i]) ++j;
      if (log.t[i] < 70.0 || !r.has_cal[i]) continue;
      const double a = std::atan2(r.cal[i].cross(s.Bc[j]).norm(), r.cal[i].dot(s.Bc[j]));
      sq += a * a;
      ++n;
    }
    EXPECT_GT(n, 1000);
    return std::sqrt(sq / n) / kRadPerDeg;
  };
  const SmootherRun on = calibrate_log_window(log, CalibrationOptions(), SmootherConfig());
  CalibrationOptions off_options;
  off_options.config.change.enabled = false;
  const SmootherRun off = calibrate_log_window(log, off_options, SmootherConfig());
  ASSERT_FALSE(on.result.change_events.empty());
  const ChangeEvent& first = on.result.change_events.front();
  EXPECT_EQ(first.kind, ChangeEvent::Kind::kReopened);
  EXPECT_GT(first.t, 60.0);
  EXPECT_LT(first.t, 62.0);
  EXPECT_TRUE(off.result.change_events.empty());
  ASSERT_TRUE(on.result.usable) << on.result.message;
  // Judged from the new window's first keyframe: the first one taken after
  // the re-opening (Keyframe::epoch).
  EXPECT_GE(on.result.t_judged_from, first.t);
  EXPECT_LT(on.result.t_judged_from, first.t + 0.2);
  const double e_on = output_error(on.result), e_off = output_error(off.result);
  std::printf("output error over 70-120 s: %.2f deg with the window started afresh, %.2f deg without; "
              "|V - V_true| %.2f uT\n",
              e_on, e_off, (on.result.V - (s.V + dV)).norm());
  EXPECT_LT((on.result.V - (s.V + dV)).norm(), 0.5);
  EXPECT_LT(e_on, 0.5 * e_off);  // measured 1.31° and 13.6°
}

TEST(SlidingWindow, OutputsTheFrontendsCalibrationUntilTheWindowHasWarmedUp) {
  // A simulated phone call from rest. The window's first solves, on a
  // second of data, are worse than the frontend EKF's calibration; the
  // output takes the window's only once its keyframes span warm_up, its
  // readings have narrowed V's σ from its prior's (learnt_V) and it fits
  // them at least as well (WindowSolver::warmed_up, beats_frontend), and is
  // the frontend's until then; "eager": neither warm-up condition.
  SimConfig c;
  c.motion = Motion::kPhoneCall;
  c.duration = 120.0;
  c.rest_before = 10.0;
  c.seed = 1;
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  // RMS angle (deg) of the output to the true Bc over the first 10 s of motion.
  auto first_seconds = [&](double warm_up, double* t_first) {
    SmootherConfig config;
    config.warm_up = warm_up;
    if (warm_up == 0.0) config.warm_up_V_sigma_ratio = 1.0;
    SlidingWindowSmoother sw(config);
    double sq = 0.0;
    int n = 0, frontend_rows = 0;
    std::size_t j = 0;
    *t_first = NAN;
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (log.has_imu[i]) sw.update_imu(log.t[i], log.gyr[i], log.acc[i]);
      if (!log.has_mag[i]) continue;
      sw.update_mag(log.t[i], log.mag[i]);
      while (s.t_mag[j] < log.t[i]) ++j;
      if (!sw.frontend().ekf().initialized()) continue;
      const Vec3d out = sw.calibrate(log.mag[i]);
      if (sw.window_output()) {
        if (std::isnan(*t_first)) {
          *t_first = log.t[i];
          // The keyframes span warm_up (keyframe_rate apart).
          EXPECT_GE(static_cast<double>(sw.window_size() - 1) / config.keyframe_rate, warm_up - 1e-9);
        }
      } else {
        EXPECT_EQ(out, sw.frontend().ekf().calibrate(log.mag[i]));
        ++frontend_rows;
      }
      if (log.t[i] < 10.0 || log.t[i] >= 20.0) continue;
      const double a = std::atan2(out.cross(s.Bc[j]).norm(), out.dot(s.Bc[j]));
      sq += a * a;
      ++n;
    }
    EXPECT_GT(frontend_rows, 0);
    return std::sqrt(sq / n) / kRadPerDeg;
  };
  double t_warm = NAN, t_eager = NAN;
  const double warm = first_seconds(SmootherConfig().warm_up, &t_warm);
  const double eager = first_seconds(0.0, &t_eager);
  std::printf("first 10 s of motion: %.2f deg with warm_up %.1f s (window output from %.2f s), %.2f deg with 0 "
              "(from %.2f s)\n",
              warm, SmootherConfig().warm_up, t_warm, eager, t_eager);
  EXPECT_GT(t_warm, t_eager);
  EXPECT_LT(warm, eager);
}

TEST(Pipeline, TheFirstSecondsOfMotionAreAsGoodAsABatchOverTheDataSoFar) {
  // Each online method's per-row (causal) output over the first 10 s of
  // motion after a rest, no flags, against what a batch over the data seen
  // so far gives: a no-flag batch to 10 + k s applied to the rows of the
  // second after it (k = 0..9). Both scored by the RMS angle to the true Bc.
  // Trial 34 below. The window's output
  // meets it on walking with the frontend's V as its starting prior
  // (SmootherSettings::frontend_V_prior_scale), not without (smoother 7.09°
  // against the bound's 6.98°).
  const std::vector<Method> kOnline = {Method::kEkf, Method::kGyroEkf, Method::kSmoother, Method::kOnline};
  for (Motion m : {Motion::kPhoneCall, Motion::kWalking, Motion::kFigure8}) {
    SimConfig c;
    c.motion = m;
    c.duration = 30.0;
    c.rest_before = 10.0;
    c.seed = 1;
    const SimLog s = simulate(c);
    const SensorLog log = to_sensor_log(s);
    std::vector<std::size_t> truth(log.size());  // the SimLog row of each magnetometer row
    for (std::size_t i = 0, j = 0; i < log.size(); ++i) {
      if (!log.has_mag[i]) continue;
      while (s.t_mag[j] < log.t[i]) ++j;
      truth[i] = j;
    }
    auto sq_angle = [&](std::size_t i, const Vec3d& out) {
      const Vec3d& b = s.Bc[truth[i]];
      const double a = std::atan2(out.cross(b).norm(), out.dot(b));
      return a * a;
    };
    double bound_sq = 0.0;
    std::vector<double> method_sq(kOnline.size(), 0.0);
    std::vector<CalibrationResult> runs;
    for (Method method : kOnline) {
      RunOptions o;
      o.method = method;
      runs.push_back(calibrate(log, o).result);
    }
    int n = 0;
    for (int k = 0; k < 10; ++k) {
      RunOptions o;
      o.method = Method::kBatch;
      o.t_end = 10.0 + k;
      const CalibrationResult b = calibrate(log, o).result;  // the prior where not usable
      const InverseModel so_far(b.W, b.V);
      for (std::size_t i = 0; i < log.size(); ++i) {
        if (!log.has_mag[i] || log.t[i] < 10.0 + k || log.t[i] >= 11.0 + k) continue;
        for (std::size_t r = 0; r < runs.size(); ++r) {
          ASSERT_TRUE(runs[r].has_cal[i]) << method_name(kOnline[r]);
          method_sq[r] += sq_angle(i, runs[r].cal[i]);
        }
        bound_sq += sq_angle(i, so_far(log.mag[i]));
        ++n;
      }
    }
    const double bound = std::sqrt(bound_sq / n) / kRadPerDeg;
    std::printf("%s, first 10 s of motion: batch so far %.2f deg;", motion_name(m), bound);
    for (std::size_t r = 0; r < runs.size(); ++r) {
      const double e = std::sqrt(method_sq[r] / n) / kRadPerDeg;
      std::printf(" %s %.2f", method_name(kOnline[r]), e);
      EXPECT_LE(e, bound) << motion_name(m) << " " << method_name(kOnline[r]);
    }
    std::printf("\n");
  }
}

TEST(Pipeline, TheFirstSecondsOfMotionOnTrial34AreAsGoodAsABatchOverTheDataSoFar) {
  // The same comparison on the whole real trial 34, no flags, scored as
  // tools/online_study.py scores it: world direction with the optical
  // reference attitude, each part (the magnet on, 46-99.5 s; off, from
  // 100.5 s) against the mean world direction of a batch over that part,
  // over the first 10 s of motion of each (48.27 s, the log's `moving`
  // column; 100.5 s), pooled. The bound: a no-flag batch over the part's
  // data to the start of each second, applied to that second's rows. The
  // magnet is put on at rest, before the motion: the re-opened prior moved
  // by its step keeps the output near the field's direction until the
  // motion determines the new calibration.
  const std::string path = test::shared_data("broad/34_disturbed_attached_magnet_3cm.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  struct Part {
    double t0, t1, t_first;
  };
  const Part parts[] = {{46.0, 99.5, 48.27}, {100.5, INFINITY, 100.5}};
  const std::vector<Method> kOnline = {Method::kEkf, Method::kGyroEkf, Method::kSmoother, Method::kOnline};
  std::vector<CalibrationResult> runs;
  for (Method method : kOnline) {
    RunOptions o;
    o.method = method;
    runs.push_back(calibrate(log, o).result);
  }
  auto world = [&](std::size_t i, const Vec3d& out) { return Vec3d((log.ref_q_es[i] * out).normalized()); };
  double bound_sq = 0.0;
  std::vector<double> method_sq(kOnline.size(), 0.0);
  int n = 0;
  for (const Part& p : parts) {
    RunOptions whole;
    whole.method = Method::kBatch;
    whole.t_start = p.t0;
    whole.t_end = p.t1;
    const CalibrationResult ref = calibrate(log, whole).result;
    ASSERT_TRUE(ref.usable) << ref.message;
    const InverseModel best(ref.W, ref.V);
    Vec3d m = Vec3d::Zero();
    for (std::size_t i = 0; i < log.size(); ++i) {
      if (log.has_mag[i] && log.has_ref[i] && log.t[i] >= p.t_first && log.t[i] <= p.t1) {
        m += world(i, best(log.mag[i]));
      }
    }
    m.normalize();
    auto sq_angle = [&](std::size_t i, const Vec3d& out) {
      const double a = std::acos(std::clamp(world(i, out).dot(m), -1.0, 1.0));
      return a * a;
    };
    for (int k = 0; k < 10; ++k) {
      RunOptions o;
      o.method = Method::kBatch;
      // At a part's start, with no data of its own yet: over everything before it.
      o.t_start = p.t_first + k > p.t0 ? p.t0 : -INFINITY;
      o.t_end = p.t_first + k;
      const CalibrationResult b = calibrate(log, o).result;  // the prior where not usable
      const InverseModel so_far(b.W, b.V);
      for (std::size_t i = 0; i < log.size(); ++i) {
        if (!log.has_mag[i] || !log.has_ref[i] || log.t[i] < p.t_first + k || log.t[i] >= p.t_first + k + 1) continue;
        bool all = true;
        for (const CalibrationResult& r : runs) all = all && r.has_cal[i];
        if (!all) continue;
        for (std::size_t r = 0; r < runs.size(); ++r) method_sq[r] += sq_angle(i, runs[r].cal[i]);
        bound_sq += sq_angle(i, so_far(log.mag[i]));
        ++n;
      }
    }
  }
  ASSERT_GT(n, 5000);
  const double bound = std::sqrt(bound_sq / n) / kRadPerDeg;
  std::printf("trial 34, first 10 s of motion of each part: batch so far %.2f deg;", bound);
  for (std::size_t r = 0; r < runs.size(); ++r) {
    const double e = std::sqrt(method_sq[r] / n) / kRadPerDeg;
    std::printf(" %s %.2f", method_name(kOnline[r]), e);
    EXPECT_LE(e, bound) << method_name(kOnline[r]);
  }
  std::printf("\n");
}

TEST(SlidingWindow, NoFieldStrengthOnTheWholeDistortedTrial02) {
  const std::string path = test::shared_data("broad/02_undisturbed_slow_rotation_B.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog clean = read_log_csv(path);
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SmootherRun own = calibrate_log_batch(clean, options(44.3), SmootherConfig());
  const SmootherRun w = calibrate_log_window(test::distort(clean, W, V), CalibrationOptions(), SmootherConfig());
  ASSERT_TRUE(w.result.usable) << w.result.message;
  EXPECT_LT((w.result.V - (W * own.estimate.V + V)).norm(), 0.3);  // measured 0.09 µT
}

// Trial 07 rests 26 s before it rotates fast; the window starts with the
// motion and never sees the rest. Counted per second, the rest pulled the
// batch's V (and so the reference W·V0 + V) 0.3–0.4 µT from the window's;
// weighed per attitude, the two agree.
TEST(SlidingWindow, NoFieldStrengthOnTheWholeDistortedTrial07) {
  const std::string path = test::shared_data("broad/07_undisturbed_fast_rotation_B.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog clean = read_log_csv(path);
  const SmootherRun own = calibrate_log_batch(clean, options(44.3), SmootherConfig());
  Mat3d W_strong;  // eigenvalues 0.88–1.06, |V| ≈ 40 µT (tools/check_defaults.py)
  W_strong << 0.9255, -0.0401, -0.0212, -0.0401, 0.9693, -0.0635, -0.0212, -0.0635, 1.0152;
  const std::pair<Mat3d, Vec3d> distortions[] = {{paper_table2_W(), paper_table2_V()},
                                                 {W_strong, Vec3d(25.0, -20.0, 24.0)}};
  // The command's defaults (RunOptions): no field strength, the time offset
  // estimated.
  RunOptions o;
  o.method = Method::kSmoother;
  for (const auto& [W, V] : distortions) {
    const ironcal::Run w = calibrate(test::distort(clean, W, V), o);
    ASSERT_TRUE(w.result.usable) << w.result.message;
    EXPECT_TRUE(w.result.change_events.empty());
    EXPECT_LT((w.result.V - (W * own.estimate.V + V)).norm(), 0.3);  // measured 0.14, 0.12 µT
  }
}

TEST(SmootherBatch, ARestWeighsAsOneAttitudeNotAsItsDuration) {
  // The batch over the whole trial 07 against the batch over its motion
  // alone (from 26.5 s): the 26 s of rest add one attitude, and should move
  // V by little. Counted per second (full_weight_rate 0) they move it more.
  const std::string path = test::shared_data("broad/07_undisturbed_fast_rotation_B.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  const SensorLog motion = test::slice(log, 26.5, 1e9);
  SmootherConfig per_second;
  per_second.full_weight_rate = 0.0;
  const Vec3d V_motion = calibrate_log_batch(motion, options(44.3), SmootherConfig()).estimate.V;
  const Vec3d V_weighed = calibrate_log_batch(log, options(44.3), SmootherConfig()).estimate.V;
  const Vec3d V_per_second = calibrate_log_batch(log, options(44.3), per_second).estimate.V;
  std::printf("rest moves V by %.3f uT weighed per attitude, %.3f uT per second\n", (V_weighed - V_motion).norm(),
              (V_per_second - V_motion).norm());
  EXPECT_LT((V_weighed - V_motion).norm(), 0.5 * (V_per_second - V_motion).norm());
  EXPECT_LT((V_weighed - V_motion).norm(), 0.1);
}

// A magnet passing by: the reading 10 µT longer, along itself, over
// 60-63 s (a change of |Bp| no attitude can explain).
SensorLog magnet_passing_by(SensorLog log) {
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i] && log.t[i] > 60.0 && log.t[i] < 63.0) log.mag[i] += 10.0 * log.mag[i].normalized();
  }
  return log;
}

TEST(SmootherBatch, RobustLossIgnoresATransientDisturbance) {
  // A magnet passing by: the reading 10 µT longer, along itself, for 3 s in
  // the middle of the motion (a change of |Bp| no attitude can explain).
  // The frontend's χ² gate and change detector are off, so that the
  // disturbed readings reach the solve and only the loss stands between
  // them and W, V.
  const SensorLog clean = test::distort(broad02(), paper_table2_W(), paper_table2_V());
  const SensorLog disturbed = magnet_passing_by(clean);
  SmootherConfig c;
  c.frontend_chi2_gate.reset();
  CalibrationOptions o = options(44.3);
  o.config.change.enabled = false;
  const SmootherRun a = calibrate_log_batch(clean, o, c);
  const SmootherRun b = calibrate_log_batch(disturbed, o, c);
  c.loss = Loss::kNone;
  const SmootherRun plain = calibrate_log_batch(disturbed, o, c);
  ASSERT_TRUE(a.result.usable) << a.result.message;
  ASSERT_TRUE(b.result.usable) << b.result.message;
  // In the σ the clean run reports (inflated for the readings' correlation).
  const Vec3d sV = *a.result.sigma_V;
  auto shift = [&](const SmootherRun& r) {
    return std::max((r.estimate.V - a.estimate.V).cwiseQuotient(sV).cwiseAbs().maxCoeff(),
                    (r.estimate.W - a.estimate.W).cwiseQuotient(*a.result.sigma_W).cwiseAbs().maxCoeff());
  };
  std::cout << "largest shift of W, V in the clean run's sigma: Cauchy " << shift(b) << ", no loss " << shift(plain)
            << "\n";
  EXPECT_LT(shift(b), 3.0);
  EXPECT_GT(shift(plain), 3.0 * shift(b));  // the loss is what keeps it there
}

TEST(SmootherConfig, ValidateAndTooLittleData) {
  SmootherConfig c;
  c.keyframe_rate = 0.0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
  for (double bad : {-1.0, static_cast<double>(NAN)}) {
    SmootherConfig w;
    w.warm_up = bad;
    EXPECT_THROW(w.validate(), std::invalid_argument) << bad;
    SmootherConfig p;
    p.frontend_V_prior_scale = bad;
    EXPECT_THROW(p.validate(), std::invalid_argument) << bad;
  }
  SensorLog tiny;
  const Vec3d g(0, 0, 0), a(0, 0, 9.81), m(10, 20, 30);
  tiny.push_back(0.0, &g, &a, &m);
  const SmootherRun r = calibrate_log_batch(tiny, CalibrationOptions(), SmootherConfig());
  EXPECT_FALSE(r.result.usable);
  EXPECT_THAT(r.result.message, ::testing::HasSubstr("too few keyframes"));
  // Asked to estimate the time offset, it made no estimate: neither given
  // nor estimated (the summary says so, not "given").
  CalibrationOptions est;
  est.estimate_time_offset = true;
  const SmootherRun n = calibrate_log_batch(tiny, est, SmootherConfig());
  EXPECT_FALSE(n.result.mag_time_offset_given);
  EXPECT_FALSE(n.result.mag_time_offset_estimated);
  EXPECT_TRUE(r.result.mag_time_offset_given);  // estimate_time_offset off: the config's offset
}

TEST(SmootherBatch, AMagnetAttachedMidLogIsSolvedOverTheSurroundingsAtTheEnd) {
  // A magnet attached at 30 s of a 60-s figure 8: the hard iron steps by
  // dV. One W, V for the whole log cannot fit both halves (its residual is
  // refused); the batch of the readings since the change the frontend saw
  // is the result, and each half's rows are calibrated by their own half's
  // solve. No flags.
  SimLog s;
  SensorLog log = sim_log(Motion::kFigure8, 60.0, 1, 0.0, &s);
  const Vec3d dV(15.0, -10.0, 20.0);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i] && log.t[i] >= 30.0) log.mag[i] += dV;
  }
  CalibrationOptions off;
  off.config.change.enabled = false;
  const SmootherRun whole = calibrate_log_batch(log, off, SmootherConfig());
  EXPECT_FALSE(whole.result.usable);  // without the frontend's changes: one W, V, refused
  const SmootherRun run = calibrate_log_batch(log, CalibrationOptions(), SmootherConfig());
  const CalibrationResult& r = run.result;
  ASSERT_TRUE(r.usable) << r.message;
  ASSERT_FALSE(r.change_events.empty());
  EXPECT_EQ(r.change_events.front().kind, ChangeEvent::Kind::kReopened);
  EXPECT_NEAR(r.change_events.front().t, 30.0, 2.0);
  // Judged from the first keyframe of the new epoch: the change, within a
  // keyframe or the detector's delay.
  std::printf("change events: %s at %.2f s, judged from %.2f s\n", change_event_name(r.change_events.front().kind),
              r.change_events.front().t, r.t_judged_from);
  EXPECT_GT(r.t_judged_from, 29.9);
  EXPECT_LT(r.t_judged_from, 33.0);
  EXPECT_NE(r.message.find("the surroundings changed within the log"), std::string::npos) << r.message;
  ASSERT_TRUE(r.sigma_V);
  const Vec3d V_after = s.V + dV;
  std::printf("since the change: |V - V_true| %.3f uT, sigma_V %.3f %.3f %.3f\n", (r.V - V_after).norm(),
              (*r.sigma_V)[0], (*r.sigma_V)[1], (*r.sigma_V)[2]);
  for (int i = 0; i < 3; ++i) EXPECT_LT(std::abs(r.V[i] - V_after[i]), 4.0 * (*r.sigma_V)[i] + 0.05) << i;
  EXPECT_LT((r.V - V_after).norm(), 1.0);
  // Per row: each half by its own calibration, |cal| constant within each
  // (the whole log's one W, V would leave each half ~|dV|/2 off centre).
  std::vector<double> norms[2];
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (r.has_cal[i] && std::abs(log.t[i] - 30.0) > 3.0) norms[log.t[i] >= 30.0].push_back(r.cal[i].norm());
  }
  for (int h = 0; h < 2; ++h) {
    ASSERT_GT(norms[h].size(), 1000u);
    double mean = 0.0, sq = 0.0;
    for (double v : norms[h]) mean += v / static_cast<double>(norms[h].size());
    for (double v : norms[h]) sq += (v - mean) * (v - mean) / static_cast<double>(norms[h].size());
    std::printf("half %d per row: |cal| mean %.2f uT, RMS about it %.3f uT\n", h, mean, std::sqrt(sq));
    EXPECT_LT(std::sqrt(sq), 1.0) << h;
    EXPECT_NEAR(mean, s.m_e.norm(), 3.0) << h;
  }
}

TEST(SmootherBatch, AChangeAtRestAtTheEndLeavesTheWholeLogsFitAndSaysSo) {
  // 40 s of figure 8, then 20 s at rest with a magnet attached 5 s into the
  // rest: the readings after the change do not determine a calibration.
  // The whole log's fit stands, and its message says why it is not the
  // calibration after the change.
  SimConfig c;
  c.duration = 40.0;
  c.rest_after = 20.0;
  c.attach_time = 45.0;  // V = 0 until then, Table 2's after
  const SensorLog log = to_sensor_log(simulate(c));
  const SmootherRun run = calibrate_log_batch(log, CalibrationOptions(), SmootherConfig());
  const CalibrationResult& r = run.result;
  ASSERT_FALSE(r.change_events.empty());
  std::printf("usable %d, message: %s\n", r.usable, r.message.c_str());
  EXPECT_NE(r.message.find("the readings since give no calibration of their own"), std::string::npos) << r.message;
  EXPECT_FALSE(std::isfinite(r.t_judged_from));
}

TEST(SmootherBatch, ATransientDisturbanceLeavesTheWholeLogsCalibration) {
  // A magnet passing by for 3 s (the reading 10 µT longer, along itself),
  // no flags: whatever the frontend's detector makes of it, the result is
  // the clean log's calibration within its σ, and the rows outside the
  // disturbance are calibrated with it.
  const SensorLog clean = test::distort(broad02(), paper_table2_W(), paper_table2_V());
  const SensorLog disturbed = magnet_passing_by(clean);
  const SmootherRun a = calibrate_log_batch(clean, CalibrationOptions(), SmootherConfig());
  const SmootherRun b = calibrate_log_batch(disturbed, CalibrationOptions(), SmootherConfig());
  ASSERT_TRUE(a.result.usable) << a.result.message;
  ASSERT_TRUE(b.result.usable) << b.result.message;
  // Measured: re-opened at 60.55 and 63.55 s, accepted at 68.55 s. The
  // calibration after the disturbance explains the magnitudes before it:
  // both are solved as one, the 3 s between left out.
  for (const ChangeEvent& e : b.result.change_events) std::printf("%s at %.2f s\n", change_event_name(e.kind), e.t);
  std::printf("message: %s\n", b.result.message.c_str());
  const Vec3d sV = *a.result.sigma_V;
  std::printf("V shift in sigma: %.2f %.2f %.2f\n", (b.result.V - a.result.V).cwiseQuotient(sV).x(),
              (b.result.V - a.result.V).cwiseQuotient(sV).y(), (b.result.V - a.result.V).cwiseQuotient(sV).z());
  EXPECT_LT((b.result.V - a.result.V).cwiseQuotient(sV).cwiseAbs().maxCoeff(), 3.0);
  if (!b.result.change_events.empty()) {
    EXPECT_GT(b.estimate.keyframes, a.estimate.keyframes * 9 / 10) << "the readings before it solved too";
    EXPECT_LT(b.estimate.keyframes, a.estimate.keyframes) << "the disturbed ones left out";
  }
  const InverseModel final_model(b.result.W, b.result.V);
  int n = 0;
  for (std::size_t i = 0; i < disturbed.size(); ++i) {
    if (!b.result.has_cal[i] || (disturbed.t[i] > 59.5 && disturbed.t[i] < 64.5)) continue;
    ASSERT_EQ(b.result.cal[i], final_model(disturbed.mag[i])) << "row " << i << " at " << disturbed.t[i] << " s";
    ++n;
  }
  EXPECT_GT(n, 5000);
}

TEST(SmootherBatch, FalseAlarmsAtAnUncorrectedLagDoNotSplitTheLog) {
  // Trial 07 (fast rotation) through a frontend at 0 ms: its magnetometer's
  // 12 ms lag raises a dozen false change alarms. The whole log is fitted
  // as one and the change looked for again at the solved offset, where
  // there is none: the result is the batch without the detector, bit for
  // bit.
  const std::string path = test::shared_data("broad/07_undisturbed_fast_rotation_B.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  CalibrationOptions off;
  off.config.change.enabled = false;
  const SmootherRun plain = calibrate_log_batch(log, off, SmootherConfig());
  const SmootherRun run = calibrate_log_batch(log, CalibrationOptions(), SmootherConfig());
  ASSERT_TRUE(run.result.usable) << run.result.message;
  EXPECT_TRUE(run.result.change_events.empty());
  EXPECT_EQ(run.result.W, plain.result.W);
  EXPECT_EQ(run.result.V, plain.result.V);
  EXPECT_EQ(run.result.message, plain.result.message);
  // The frontend at 0 ms does raise them (what the refit is for).
  CalibrationOptions ekf;
  ekf.method = Method::kEkf;
  ekf.estimate_time_offset = false;
  EXPECT_GE(calibrate_log(log, ekf).change_events.size(), 3u);
}

TEST(SmootherBatch, WholeTrial34NoFlagsIsTheCalibrationAfterTheMagnet) {
  // The shared trial 34 as a user's first run: a rest, the magnet put on
  // (46 s), motion, the magnet taken off in motion (99.5 s). One W, V for the
  // whole log is refused; the result is the batch after the removal, and the
  // magnet-on rows are calibrated by their own part's solve.
  const std::string path = test::shared_data("broad/34_disturbed_attached_magnet_3cm.csv");
  if (!test::exists(path)) GTEST_SKIP() << path << " not present";
  const SensorLog log = read_log_csv(path);
  RunOptions o;
  o.method = Method::kBatch;
  const CalibrationResult r = calibrate(log, o).result;
  ASSERT_TRUE(r.usable) << r.message;
  EXPECT_GT(r.t_judged_from, 99.5);
  EXPECT_LT(r.t_judged_from, 102.0);
  EXPECT_LT(r.V.norm(), 1.0) << r.V.transpose();  // no magnet: the board's own small hard iron
  EXPECT_NEAR(r.field_strength, 44.3, 1.0);
  EXPECT_EQ(r.quality.verdict, "good");
  double sq = 0.0, sq_raw = 0.0;
  int n = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (r.has_cal[i] && log.t[i] >= 50.0 && log.t[i] < 99.0) {
      sq += std::pow(r.cal[i].norm() - r.field_strength, 2);
      sq_raw += std::pow(log.mag[i].norm() - r.field_strength, 2);
      ++n;
    }
  }
  ASSERT_GT(n, 10000);
  std::printf("magnet on, per row: | |cal| - F | RMS %.2f uT (raw %.2f uT)\n", std::sqrt(sq / n), std::sqrt(sq_raw / n));
  EXPECT_LT(std::sqrt(sq / n), 1.5);
}

TEST(SmootherBatch, HardlyAnyRotationIsReportedWithoutASolve) {
  // At rest and vibrating, W, V, the attitudes and the time offset are not
  // determined: the batch says so without running the solver (which would
  // wander for its whole iteration limit), returns the prior and makes no
  // estimate of the offset; the sliding window alike.
  for (Motion motion : {Motion::kStatic, Motion::kVibration}) {
    SimConfig sc;
    sc.motion = motion;
    sc.duration = 60.0;
    const SensorLog log = to_sensor_log(simulate(sc));
    CalibrationOptions o;
    o.estimate_time_offset = true;
    const SmootherRun b = calibrate_log_batch(log, o, SmootherConfig());
    EXPECT_FALSE(b.result.usable);
    EXPECT_THAT(b.result.message, ::testing::HasSubstr("hardly any rotation"));
    EXPECT_EQ(b.estimate.solver.iterations, 0);
    EXPECT_EQ(b.result.V, Vec3d::Zero());
    EXPECT_FALSE(b.result.mag_time_offset_estimated);
    const SmootherRun w = calibrate_log_window(log, o, SmootherConfig());
    EXPECT_FALSE(w.result.usable);
    EXPECT_FALSE(w.result.mag_time_offset_estimated);
  }
  // 50 minutes at rest, then 3 s of figure 8: counted per keyframe the
  // rest would hide the motion (its spread diluted below the threshold);
  // weighed by rotation, as in the solve, it does not, and the batch solves.
  SimConfig sc;
  sc.rest_before = 3000.0;
  sc.duration = 3.0;
  sc.imu_rate = sc.mag_rate = 20.0;
  SmootherConfig slow;
  slow.keyframe_rate = 2.0;
  const SmootherRun b = calibrate_log_batch(to_sensor_log(simulate(sc)), options(52.6), slow);
  EXPECT_GT(b.estimate.solver.iterations, 0) << b.result.message;
}

TEST(SmootherBatch, SaysWhetherTheTimeOffsetWasEstimated) {
  CalibrationOptions o = options(44.3);
  o.estimate_time_offset = true;
  SmootherConfig c;
  const SmootherRun est = calibrate_log_batch(broad02(), o, c);
  EXPECT_TRUE(est.result.mag_time_offset_estimated);
  EXPECT_FALSE(est.result.mag_time_offset_given);
  o.estimate_time_offset = false;
  c.estimate_time_offset = false;
  const SmootherRun held = calibrate_log_batch(broad02(), o, c);
  EXPECT_FALSE(held.result.mag_time_offset_estimated);
  EXPECT_TRUE(held.result.mag_time_offset_given);
}


// The same readings seen by the sensor mounted turned 90° about z: the
// log's rotation about the sensor's x axis becomes one about its y axis.
SensorLog turned_about_z(const SensorLog& log) {
  const Mat3d R = Eigen::AngleAxisd(M_PI / 2.0, Vec3d::UnitZ()).toRotationMatrix();
  SensorLog out;
  for (std::size_t i = 0; i < log.size(); ++i) {
    const Vec3d g = R * log.gyr[i], a = R * log.acc[i], m = R * log.mag[i];
    out.push_back(log.t[i], log.has_imu[i] ? &g : nullptr, log.has_imu[i] ? &a : nullptr,
                  log.has_mag[i] ? &m : nullptr);
  }
  return out;
}

TEST(SmootherJoint, TwoGentleLogsDetermineWhatNeitherDoesAlone) {
  // Each log turns about one sensor axis only (x, then y), so each alone
  // leaves that axis's column of W poorly determined; the two together do
  // not. No field strength: the det W = 1 gauge, once for both.
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const SensorLog A = test::distort(broad02(), W, V);
  const SensorLog B = test::distort(turned_about_z(broad02()), W, V);
  const SmootherRun a = calibrate_log_batch(A, CalibrationOptions(), SmootherConfig());
  const SmootherRun b = calibrate_log_batch(B, CalibrationOptions(), SmootherConfig());
  const SmootherRun j = calibrate_logs_joint({A, B}, {"A", "B"}, CalibrationOptions(), SmootherConfig());
  ASSERT_TRUE(a.result.usable && b.result.usable);
  ASSERT_TRUE(j.result.usable) << j.result.message;
  EXPECT_NEAR(j.result.W.determinant(), 1.0, 1e-3);
  // σ of the column each log alone turns about: measured 0.021 → 0.005.
  ASSERT_TRUE(j.result.sigma_W && a.result.sigma_W && b.result.sigma_W);
  EXPECT_LT((*j.result.sigma_W)(0, 0), 0.4 * (*a.result.sigma_W)(0, 0));
  EXPECT_LT((*j.result.sigma_W)(1, 1), 0.4 * (*b.result.sigma_W)(1, 1));
  ASSERT_TRUE(j.result.quality.heading_sigma_rms && a.result.quality.heading_sigma_rms);
  EXPECT_LT(*j.result.quality.heading_sigma_rms, 0.7 * *a.result.quality.heading_sigma_rms);
  EXPECT_EQ(j.result.quality.verdict, "good");
  EXPECT_NE(a.result.quality.verdict, "good");
  // V against the distortion of the trial's own small offset V0 (its
  // rotated copy carries R·V0 instead: the two disagree by ~0.5 µT).
  const SmootherRun own = calibrate_log_batch(broad02(), options(44.3), SmootherConfig());
  EXPECT_LT((j.result.V - (W * own.estimate.V + V)).norm(), 1.0);
  // Each log its own globals: B's gyro bias is A's turned.
  ASSERT_EQ(j.result.joint_logs.size(), 2u);
  EXPECT_EQ(j.result.joint_logs[1].name, "B");
  EXPECT_EQ(j.result.joint_logs[1].rows, B.size());
  const Mat3d R = Eigen::AngleAxisd(M_PI / 2.0, Vec3d::UnitZ()).toRotationMatrix();
  EXPECT_LT((j.result.joint_logs[1].gyro_bias - R * j.result.joint_logs[0].gyro_bias).norm(), 0.002);  // rad/s
  ASSERT_TRUE(j.result.joint_logs[0].sigma_gyro_bias && j.result.joint_logs[1].sigma_mag_time_offset);
  for (const auto& p : j.result.joint_logs) {
    EXPECT_NEAR(p.earth_field.norm(), j.result.field_strength, 0.5);
    EXPECT_LT(p.rms_after, 1.0);
  }
  // Per-row output over both logs, one after the other.
  EXPECT_EQ(j.result.cal.size(), A.size() + B.size());
}

TEST(SmootherJoint, FiveGentleSimulatedLogsOfOneDevice) {
  // One device (the paper's W, V), five gentle logs: walking turns the
  // sensor about one axis only, and the sensor sits differently in each
  // (about its z, y, x, z, y axes), so each log alone leaves one column of W
  // poorly determined. Together W and V are within 3σ of the truth, and the
  // worst-determined parameter's σ is at least 2× smaller than the best
  // single log's (measured: 0.0019 against 0.0100 for W, 0.083 against 0.51 µT for V).
  const Mat3d W = paper_table2_W();
  const Vec3d V = paper_table2_V();
  const std::vector<Eigen::AngleAxisd> mount = {
      Eigen::AngleAxisd(0.0, Vec3d::UnitX()), Eigen::AngleAxisd(M_PI / 2, Vec3d::UnitX()),
      Eigen::AngleAxisd(M_PI / 2, Vec3d::UnitY()), Eigen::AngleAxisd(0.0, Vec3d::UnitX()),
      Eigen::AngleAxisd(-M_PI / 2, Vec3d::UnitX())};
  std::vector<SensorLog> logs;
  std::vector<std::string> names;
  double best_w = INFINITY, best_V = INFINITY;
  for (std::size_t k = 0; k < mount.size(); ++k) {
    SimConfig c;
    c.motion = Motion::kWalking;
    c.duration = 40.0;
    c.seed = static_cast<std::uint32_t>(k + 1);
    c.W = Mat3d::Identity();
    c.V = Vec3d::Zero();
    const SensorLog clean = to_sensor_log(simulate(c));
    const Mat3d R = mount[k].toRotationMatrix();
    SensorLog turned;
    for (std::size_t i = 0; i < clean.size(); ++i) {
      const Vec3d g = R * clean.gyr[i], a = R * clean.acc[i], m = W * (R * clean.mag[i]) + V;
      turned.push_back(clean.t[i], clean.has_imu[i] ? &g : nullptr, clean.has_imu[i] ? &a : nullptr,
                       clean.has_mag[i] ? &m : nullptr);
    }
    logs.push_back(turned);
    names.push_back("walk" + std::to_string(k));
    const SmootherRun one = calibrate_log_batch(logs.back(), options(52.6), SmootherConfig());
    ASSERT_TRUE(one.result.sigma_W && one.result.sigma_V) << one.result.message;
    EXPECT_NE(one.result.quality.verdict, "good") << k;
    best_w = std::min(best_w, one.result.sigma_W->maxCoeff());
    best_V = std::min(best_V, one.result.sigma_V->maxCoeff());
  }
  const SmootherRun j = calibrate_logs_joint(logs, names, options(52.6), SmootherConfig());
  ASSERT_TRUE(j.result.usable) << j.result.message;
  const Vec6d sw = soft_iron_params(*j.result.sigma_W);
  const Vec6d dw = (soft_iron_params(j.result.W) - soft_iron_params(W)).cwiseAbs();
  const Vec3d dV = (j.result.V - V).cwiseAbs();
  for (int i = 0; i < 6; ++i) EXPECT_LT(dw[i], 3.0 * sw[i]) << "w" << i << ": " << dw.transpose() << " sigma " << sw.transpose();
  for (int i = 0; i < 3; ++i) {
    EXPECT_LT(dV[i], 3.0 * (*j.result.sigma_V)[i]) << "V" << i << ": " << dV.transpose() << " sigma "
                                                   << j.result.sigma_V->transpose();
  }
  EXPECT_LT(sw.maxCoeff(), 0.5 * best_w) << "joint " << sw.maxCoeff() << ", best single log " << best_w;
  EXPECT_LT(j.result.sigma_V->maxCoeff(), 0.5 * best_V) << "joint " << j.result.sigma_V->maxCoeff()
                                                        << ", best single log " << best_V;
  EXPECT_EQ(j.result.quality.verdict, "good");
}

TEST(SmootherJoint, NeedsTwoLogsAndNamesABadOne) {
  EXPECT_THROW(calibrate_logs_joint({broad02()}, {"A"}, CalibrationOptions(), SmootherConfig()), std::invalid_argument);
  SensorLog bad = broad02();
  bad.mag.pop_back();  // columns of different lengths
  try {
    calibrate_logs_joint({broad02(), bad}, {"good.csv", "bad.csv"}, CalibrationOptions(), SmootherConfig());
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("bad.csv"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace ironcal::smoother
