#include "problem.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <thread>
#include <unordered_map>

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>

#include "ironcal/residuals.h"
#include "ironcal/rotation.h"
#include "ironcal/smoother/factors.h"

namespace ironcal::smoother::detail {

Shared::Shared(const SmootherConfig& c) {
  switch (c.loss) {
    case Loss::kNone: break;
    case Loss::kHuber: loss.reset(new ceres::HuberLoss(c.loss_scale)); break;
    case Loss::kCauchy: loss.reset(new ceres::CauchyLoss(c.loss_scale)); break;
  }
}

ceres::Problem::Options problem_options(bool fast_removal) {
  ceres::Problem::Options o;
  o.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  o.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  // The window removes blocks every keyframe; the batch never does, and
  // keeping Ceres' set of residual blocks costs it ~4 % of its time.
  o.enable_fast_removal = fast_removal;
  return o;
}

Eigen::Quaterniond to_quat(const std::array<double, 4>& q) {
  return Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized();
}
std::array<double, 4> from_quat(const Eigen::Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }

double init_globals(const SmootherConfig& c, const FrontendSnapshot& f, const Keyframe& kf,
                    const Eigen::Quaterniond& q, Globals* g) {
  // A start from an estimate tens of µT off (|m_e| twice the field) leaves
  // the robust loss nothing to pull on: hence the prior until converged.
  const Vec6d w = soft_iron_params(f.W);
  for (int i = 0; i < 6; ++i) g->w[i] = w[i];
  for (int i = 0; i < 3; ++i) g->V[i] = f.V[i];
  for (int i = 0; i < 3; ++i) g->b[i] = f.gyro_bias[i];
  g->dt = c.frontend.mag_time_offset;
  const Vec3d m = q * InverseModel(f.W_out, f.V_out)(kf.Bp);
  const double yaw = std::atan2(m.x(), m.y());
  const Vec3d m_aligned = Eigen::AngleAxisd(yaw, Vec3d::UnitZ()) * m;
  for (int i = 0; i < 3; ++i) g->m_e[i] = m_aligned[i];
  return yaw;
}

void add_calibration_priors(ceres::Problem& P, const SmootherConfig& c, Globals& g) {
  const EkfConfig& e = c.frontend.ekf;
  auto* pw = new DiagonalPrior<6>;
  pw->mean = e.w0;
  pw->inv_sigma << Vec3d::Constant(1.0 / e.sigma_w0_diag), Vec3d::Constant(1.0 / e.sigma_w0_offdiag);
  P.AddResidualBlock(new ceres::AutoDiffCostFunction<DiagonalPrior<6>, 6, 6>(pw), nullptr, g.w_block());
  auto* pV = new DiagonalPrior<3>;
  pV->mean = e.V0;
  pV->inv_sigma = Vec3d::Constant(1.0 / e.sigma_V0);
  P.AddResidualBlock(new ceres::AutoDiffCostFunction<DiagonalPrior<3>, 3, 3>(pV), nullptr, g.V_block());
}

void add_log_priors(ceres::Problem& P, const SmootherConfig& c, Globals& g, bool heading_gauge, bool estimate_offset) {
  auto* pb = new DiagonalPrior<3>;
  pb->mean.setZero();
  pb->inv_sigma = Vec3d::Constant(1.0 / c.sigma_bias);
  P.AddResidualBlock(new ceres::AutoDiffCostFunction<DiagonalPrior<3>, 3, 3>(pb), nullptr, g.b.data());
  auto* pd = new DiagonalPrior<1>;
  pd->mean[0] = c.frontend.mag_time_offset;
  pd->inv_sigma[0] = 1.0 / c.sigma_time_offset;
  P.AddResidualBlock(new ceres::AutoDiffCostFunction<DiagonalPrior<1>, 1, 1>(pd), nullptr, &g.dt);
  if (!estimate_offset) P.SetParameterBlockConstant(&g.dt);
  if (heading_gauge) {
    P.AddResidualBlock(new ceres::AutoDiffCostFunction<HeadingGauge, 1, 3>(new HeadingGauge), nullptr,
                       g.m_e.data());
  }
  if (c.frontend.ekf.field_strength) {
    P.AddResidualBlock(new ceres::AutoDiffCostFunction<FieldStrengthGauge, 1, 3>(
                           new FieldStrengthGauge{*c.frontend.ekf.field_strength}),
                       nullptr, g.m_e.data());
  }
}

void add_determinant_gauge(ceres::Problem& P, const SmootherConfig& c, Globals& g) {
  if (c.frontend.ekf.field_strength) return;
  P.AddResidualBlock(new ceres::AutoDiffCostFunction<UnitDeterminantGauge, 1, 6>(new UnitDeterminantGauge),
                     nullptr, g.w_block());
}

void add_global_residuals(ceres::Problem& P, const SmootherConfig& c, Globals& g, bool heading_gauge,
                          bool estimate_offset) {
  add_calibration_priors(P, c, g);
  add_log_priors(P, c, g, heading_gauge, estimate_offset);
  add_determinant_gauge(P, c, g);
}

double rotation_weight(const SmootherSettings& c, const Keyframe& kf) {
  if (!kf.linked || !(kf.dt > 0.0)) return 1.0;
  const double angle = 2.0 * std::acos(std::min(1.0, std::abs(kf.dq_bar.w())));
  return ironcal::rotation_weight(angle / kf.dt, c.full_weight_rate);
}

void add_keyframe_residuals(ceres::Problem& P, const SmootherConfig& c, const Keyframe& kf,
                            KeyframeBlocks& blocks, KeyframeBlocks* prev, Globals& g, Shared& sh) {
  P.AddParameterBlock(blocks.q.data(), 4, sh.quat.get());
  const double inv_sigma = std::sqrt(rotation_weight(c, kf)) / c.frontend.ekf.sigma_m;
  std::vector<MagReadingResidual> readings;
  readings.reserve(1 + kf.readings.size());
  readings.push_back({MagAttitudeResidual{kf.Bp, inv_sigma}, kf.gyr, Eigen::Vector4d(1, 0, 0, 0), Mat3d::Zero()});
  for (const AttachedReading& a : kf.readings) {
    readings.push_back(
        {MagAttitudeResidual{a.Bp, inv_sigma}, a.gyr, Eigen::Vector4d(a.dq.w(), a.dq.x(), a.dq.y(), a.dq.z()), a.J_b});
  }
  blocks.mag = P.AddResidualBlock(new KeyframeMagCost(std::move(readings), sh.loss.get(), &sh.linearisation), nullptr,
                                  blocks.q.data(), g.m_e.data(), g.w_block(), g.V_block(), g.b.data(), &g.dt);
  const double an = kf.acc.norm();
  if (std::isfinite(an) && an > 0.5 * kGravity && an < 3.0 * kGravity) {
    const double weight = std::exp(-2.0 * std::abs(1.0 - an / kGravity));
    auto* grav = new GravityResidual{kf.acc / an, weight / c.sigma_gravity};
    blocks.gravity = P.AddResidualBlock(new ceres::AutoDiffCostFunction<GravityResidual, 3, 4>(grav),
                                        nullptr, blocks.q.data());
  }
  if (prev && kf.linked) {
    const double sigma = std::sqrt(c.gyro_noise * c.gyro_noise * kf.dt + c.rotation_floor * c.rotation_floor);
    auto* gyro = new GyroResidual{Eigen::Vector4d(kf.dq_bar.w(), kf.dq_bar.x(), kf.dq_bar.y(), kf.dq_bar.z()),
                                  kf.J_b, Vec3d::Zero(), 1.0 / sigma};
    blocks.gyro = P.AddResidualBlock(new ceres::AutoDiffCostFunction<GyroResidual, 3, 4, 4, 3>(gyro),
                                     nullptr, prev->q.data(), blocks.q.data(), g.b.data());
  }
}

Eigen::Quaterniond propagate(const Eigen::Quaterniond& q_prev, const Keyframe& kf, const Vec3d& b) {
  return (q_prev * kf.dq_bar * quat_exp(kf.J_b * b)).normalized();
}

std::vector<double> heading_corrections(const std::vector<const Keyframe*>& kfs, const InverseModel& model,
                                        const Eigen::Quaterniond& turn, double half_window) {
  // Prefix sums of the weighted unit headings: each window's mean in O(1).
  const std::size_t n = kfs.size();
  std::vector<double> sum_c(n + 1, 0.0), sum_s(n + 1, 0.0), out(n, 0.0);
  for (std::size_t k = 0; k < n; ++k) {
    const Vec3d m = turn * kfs[k]->q_init * model(kfs[k]->Bp);
    // (m.y, m.x) is the horizontal part |h|·(cos ψ, sin ψ); weighted by |h|².
    const double h = std::hypot(m.x(), m.y());
    sum_c[k + 1] = sum_c[k] + (std::isfinite(h) ? h * m.y() : 0.0);
    sum_s[k + 1] = sum_s[k] + (std::isfinite(h) ? h * m.x() : 0.0);
  }
  std::size_t lo = 0, hi = 0;
  for (std::size_t k = 0; k < n; ++k) {
    while (kfs[lo]->t < kfs[k]->t - half_window) ++lo;
    while (hi < n && kfs[hi]->t <= kfs[k]->t + half_window) ++hi;
    out[k] = std::atan2(sum_s[hi] - sum_s[lo], sum_c[hi] - sum_c[lo]);
  }
  return out;
}

int stacked_residuals(const ceres::Problem& P) {
  std::vector<ceres::ResidualBlockId> ids;
  P.GetResidualBlocks(&ids);
  int n = 0;
  for (ceres::ResidualBlockId id : ids) {
    const ceres::CostFunction* f = P.GetCostFunctionForResidualBlock(id);
    const auto* mag = dynamic_cast<const KeyframeMagCost*>(f);
    n += mag ? 3 * static_cast<int>(mag->readings()) : f->num_residuals();
  }
  return n;
}

int resolve_threads(int n) {
  return n > 0 ? n : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

bool global_covariance(ceres::Problem& P, Shared& sh, const std::deque<KeyframeBlocks>& kf, Globals& g,
                       bool estimate_offset, SmootherEstimate* est, int num_threads) {
  Eigen::MatrixXd C;
  if (!joint_covariance(P, sh, kf, {&g}, estimate_offset, num_threads, &C)) return false;
  sigmas_of(C, 1, estimate_offset, est, nullptr);
  return true;
}

void sigmas_of(const Eigen::MatrixXd& C, std::size_t logs, bool estimate_offset, SmootherEstimate* est,
               std::vector<CalibrationResult::LogPart>* parts) {
  // Order: w (6), V (3), then per log b (3), m_e (3)[, dt (1)].
  const Eigen::Matrix<double, 9, 9> cwv = C.topLeftCorner<9, 9>();
  est->cov_wV = cwv;
  const Vec6d sw = cwv.topLeftCorner<6, 6>().diagonal().cwiseMax(0.0).cwiseSqrt();
  est->sigma_W = soft_iron_matrix(sw.data());
  est->sigma_V = Vec3d(cwv.bottomRightCorner<3, 3>().diagonal().cwiseMax(0.0).cwiseSqrt());
  const int per = estimate_offset ? 7 : 6;
  for (std::size_t j = 0; j < logs; ++j) {
    const int at = 9 + per * static_cast<int>(j);
    // NaN: held in the solve (joint_covariance), no σ.
    const std::optional<Vec3d> sb = std::isnan(C(at, at)) ? std::nullopt
                                    : std::optional<Vec3d>(C.block<3, 3>(at, at).diagonal().cwiseMax(0.0).cwiseSqrt());
    const std::optional<double> sd = estimate_offset && !std::isnan(C(at + 6, at + 6))
                                         ? std::optional<double>(std::sqrt(std::max(0.0, C(at + 6, at + 6))))
                                         : std::nullopt;
    if (j == 0) {
      est->sigma_bias = sb;
      est->sigma_time_offset = sd;
    }
    if (parts) {
      (*parts)[j].sigma_gyro_bias = sb;
      (*parts)[j].sigma_mag_time_offset = sd;
    }
  }
}

bool joint_covariance(ceres::Problem& P, Shared& sh, const std::deque<KeyframeBlocks>& kf,
                      const std::vector<Globals*>& logs, bool estimate_offset, int num_threads, Eigen::MatrixXd* C) {
  // Marginal covariance of the globals by the Schur complement of the
  // Gauss-Newton information H = JᵀJ (tangent space, robust loss applied, as
  // ceres::Covariance): Σ_gg = (H_gg − H_agᵀ·H_aa⁻¹·H_ag)⁻¹, with H_aa the
  // attitude block — sparse (a chain through the gyro residuals), so a
  // sparse Cholesky solves it in linear time. (ceres::Covariance's sparse QR
  // of the whole problem took 0.95 s of a 10-minute batch; the Jacobian as
  // one CRS matrix from ceres::Problem::Evaluate, 0.06 s of the 3-minute
  // batch's 0.1 s covariance, hence the blocks one by one.)
  std::vector<double*> globals = {logs[0]->w_block(), logs[0]->V_block()};
  for (Globals* g : logs) {
    globals.push_back(g->b.data());
    globals.push_back(g->m_e.data());
    if (estimate_offset) globals.push_back(&g->dt);
  }
  std::vector<double*> blocks;
  for (const KeyframeBlocks& k : kf) {
    double* q = const_cast<double*>(k.q.data());
    if (P.HasParameterBlock(q) && !P.IsParameterBlockConstant(q)) blocks.push_back(q);
  }
  // A held global (the oracle's gyro bias) is left out of the information;
  // its rows and columns of *C are NaN: it has no σ.
  struct Place {
    int full_at, free_at, size;  // in *C, in the covariance of the free blocks
  };
  std::vector<double*> free_globals;
  std::vector<Place> places;
  int n_full = 0, n_free = 0;
  for (double* x : globals) {
    const int size = P.ParameterBlockTangentSize(x);
    if (!P.IsParameterBlockConstant(x)) {
      free_globals.push_back(x);
      places.push_back({n_full, n_free, size});
      n_free += size;
    } else if (x == logs[0]->w_block() || x == logs[0]->V_block()) {
      return false;
    }
    n_full += size;
  }
  globals = free_globals;
  const int n_att = [&] {
    int n = 0;
    for (double* x : blocks) n += P.ParameterBlockTangentSize(x);
    return n;
  }();
  // Each free block's first column: attitudes in keyframe order, then the globals.
  std::unordered_map<const double*, int> column;
  int n_cols = 0;
  for (double* x : blocks) {
    column[x] = n_cols;
    n_cols += P.ParameterBlockTangentSize(x);
  }
  for (double* x : globals) {
    column[x] = n_cols;
    n_cols += P.ParameterBlockTangentSize(x);
  }
  const int n_g = n_cols - n_att;
  const int n_kf = n_att / 3;
  // H = JᵀJ block by block (each residual block's Jacobians, the loss and
  // the manifolds applied: ceres::Problem::EvaluateResidualBlock), in
  // threads over the residual blocks, each with its own sums: H_aa's 3 × 3
  // blocks of the chain (a block touches at most two keyframes, adjacent),
  // H_ag and H_gg.
  struct Sums {
    std::vector<Eigen::Matrix3d> diag, next;  // (k, k), (k, k + 1)
    std::vector<Eigen::Triplet<double>> trips;  // any other pair of keyframes
    Eigen::MatrixXd H_ag, H_gg;
    bool ok = true;
  };
  std::vector<ceres::ResidualBlockId> ids;
  P.GetResidualBlocks(&ids);
  const int n_threads = std::max(1, std::min(num_threads, static_cast<int>(ids.size() / 1000) + 1));
  std::vector<Sums> sums(static_cast<std::size_t>(n_threads));
  auto accumulate = [&](int part) {
    Sums& S = sums[static_cast<std::size_t>(part)];
    S.diag.assign(static_cast<std::size_t>(n_kf), Eigen::Matrix3d::Zero());
    S.next.assign(static_cast<std::size_t>(n_kf), Eigen::Matrix3d::Zero());
    S.H_ag = Eigen::MatrixXd::Zero(n_att, n_g);
    S.H_gg = Eigen::MatrixXd::Zero(n_g, n_g);
    std::vector<double*> pbs;
    std::vector<int> cols, sizes, at;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J;
    std::vector<double*> jp;
    Eigen::MatrixXd J_all, G;  // the block's Jacobians side by side, and J_allᵀ·J_all
    const std::size_t begin = ids.size() * static_cast<std::size_t>(part) / static_cast<std::size_t>(n_threads);
    const std::size_t end = ids.size() * static_cast<std::size_t>(part + 1) / static_cast<std::size_t>(n_threads);
    for (std::size_t r = begin; r < end; ++r) {
      P.GetParameterBlocksForResidualBlock(ids[r], &pbs);
      const int rows = P.GetCostFunctionForResidualBlock(ids[r])->num_residuals();
      cols.assign(pbs.size(), -1);
      sizes.assign(pbs.size(), 0);
      at.assign(pbs.size(), 0);
      J.resize(pbs.size());
      jp.assign(pbs.size(), nullptr);
      int width = 0;
      for (std::size_t i = 0; i < pbs.size(); ++i) {
        const auto it = column.find(pbs[i]);
        if (it == column.end()) continue;  // held, or not asked for
        cols[i] = it->second;
        sizes[i] = P.ParameterBlockTangentSize(pbs[i]);
        at[i] = width;
        width += sizes[i];
        J[i].resize(rows, sizes[i]);
        jp[i] = J[i].data();
      }
      if (width == 0) continue;
      if (!P.EvaluateResidualBlock(ids[r], /*apply_loss_function=*/true, nullptr, nullptr, jp.data())) {
        S.ok = false;
        return;
      }
      // One product for all the block's pairs (a keyframe's readings: 20
      // columns), then each pair's part of it where H needs it.
      J_all.resize(rows, width);
      for (std::size_t i = 0; i < pbs.size(); ++i) {
        if (cols[i] >= 0) J_all.middleCols(at[i], sizes[i]) = J[i];
      }
      G.noalias() = J_all.transpose() * J_all;
      for (std::size_t i = 0; i < pbs.size(); ++i) {
        if (cols[i] < 0) continue;
        for (std::size_t j = 0; j < pbs.size(); ++j) {
          if (cols[j] < 0) continue;
          const auto Hij = G.block(at[i], at[j], sizes[i], sizes[j]);
          const int ci = cols[i], cj = cols[j];
          if (ci >= n_att && cj >= n_att) {
            S.H_gg.block(ci - n_att, cj - n_att, sizes[i], sizes[j]) += Hij;
          } else if (ci < n_att && cj >= n_att) {
            S.H_ag.block(ci, cj - n_att, sizes[i], sizes[j]) += Hij;
          } else if (ci < n_att && cj < n_att) {
            const int ki = ci / 3, kj = cj / 3;
            if (ki == kj) {
              S.diag[static_cast<std::size_t>(ki)] += Hij;
            } else if (kj == ki + 1) {
              S.next[static_cast<std::size_t>(ki)] += Hij;
            } else if (ki != kj + 1) {
              for (int a = 0; a < 3; ++a) {
                for (int b = 0; b < 3; ++b) S.trips.emplace_back(ci + a, cj + b, Hij(a, b));
              }
            }
          }
        }
      }
    }
  };
  {
    const InformationLinearisation info(sh);
    std::vector<std::thread> workers;
    for (int part = 1; part < n_threads; ++part) workers.emplace_back(accumulate, part);
    accumulate(0);
    for (std::thread& t : workers) t.join();
  }
  for (std::size_t part = 1; part < sums.size(); ++part) {
    if (!sums[part].ok) sums[0].ok = false;
    for (int k = 0; k < n_kf; ++k) {
      sums[0].diag[static_cast<std::size_t>(k)] += sums[part].diag[static_cast<std::size_t>(k)];
      sums[0].next[static_cast<std::size_t>(k)] += sums[part].next[static_cast<std::size_t>(k)];
    }
    sums[0].trips.insert(sums[0].trips.end(), sums[part].trips.begin(), sums[part].trips.end());
    sums[0].H_ag += sums[part].H_ag;
    sums[0].H_gg += sums[part].H_gg;
  }
  if (!sums[0].ok) return false;
  std::vector<Eigen::Matrix3d>& diag = sums[0].diag;
  std::vector<Eigen::Matrix3d>& next = sums[0].next;
  std::vector<Eigen::Triplet<double>>& trips = sums[0].trips;
  const Eigen::MatrixXd& H_ag = sums[0].H_ag;
  const Eigen::MatrixXd& H_gg = sums[0].H_gg;
  for (int k = 0; k < n_kf; ++k) {
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < 3; ++b) {
        trips.emplace_back(3 * k + a, 3 * k + b, diag[static_cast<std::size_t>(k)](a, b));
        if (k + 1 < n_kf) {
          const double v = next[static_cast<std::size_t>(k)](a, b);
          trips.emplace_back(3 * k + a, 3 * (k + 1) + b, v);
          trips.emplace_back(3 * (k + 1) + b, 3 * k + a, v);
        }
      }
    }
  }
  Eigen::SparseMatrix<double> H_aa(n_att, n_att);
  H_aa.setFromTriplets(trips.begin(), trips.end());  // sums duplicates
  Eigen::MatrixXd S = H_gg;
  if (n_att > 0) {
    Eigen::SimplicialLDLT<Eigen::SparseMatrix<double>> ldlt(H_aa);
    if (ldlt.info() != Eigen::Success) return false;
    const Eigen::MatrixXd X = ldlt.solve(H_ag);
    if (ldlt.info() != Eigen::Success) return false;
    S -= H_ag.transpose() * X;
  }
  const Eigen::LDLT<Eigen::MatrixXd> sl(0.5 * (S + S.transpose()));
  if (sl.info() != Eigen::Success || !sl.isPositive() || sl.vectorD().minCoeff() <= 0.0) return false;
  const Eigen::MatrixXd C_free = sl.solve(Eigen::MatrixXd::Identity(n_g, n_g));
  if (!C_free.allFinite()) return false;
  C->setConstant(n_full, n_full, std::numeric_limits<double>::quiet_NaN());
  for (const Place& a : places) {
    for (const Place& b : places) {
      C->block(a.full_at, b.full_at, a.size, b.size) = C_free.block(a.free_at, b.free_at, a.size, b.size);
    }
  }
  return true;
}

void fill_globals(const SmootherConfig& c, const Globals& g, SmootherEstimate* est) {
  est->W = soft_iron_matrix(g.w_block());
  const double* V = g.V_block();
  est->V = Vec3d(V[0], V[1], V[2]);
  est->gyro_bias = Vec3d(g.b[0], g.b[1], g.b[2]);
  est->time_offset = g.dt;
  est->time_offset_estimated = c.estimate_time_offset;
  est->m_e = Vec3d(g.m_e[0], g.m_e[1], g.m_e[2]);
  est->gauge = c.frontend.ekf.gauge();
  // Field strength: |m_e| in either gauge (det W = 1 makes it the estimate).
  est->field_strength = est->m_e.norm();
}

void copy_estimate(const SmootherEstimate& e, CalibrationResult* r) {
  r->W = e.W;
  r->V = e.V;
  r->sigma_W = e.sigma_W;
  r->sigma_V = e.sigma_V;
  r->cov_wV = e.cov_wV;
  r->mag_time_offset = e.time_offset;
  r->mag_time_offset_estimated = e.time_offset_estimated;
  r->sigma_mag_time_offset = e.sigma_time_offset;
  r->gyro_bias = e.gyro_bias;
  r->sigma_gyro_bias = e.sigma_bias;
  r->earth_field = e.m_e;
  r->soft_iron_model = soft_iron_model_name(e.soft_iron_model);
  r->chi2_anisotropy = e.chi2_anisotropy;
  r->chi2_off_diagonal = e.chi2_off_diagonal;
  r->solver = CalibrationResult::SolverInfo{e.solver.iterations, e.solver.initial_cost, e.solver.final_cost,
                                            e.solver.time_s,     e.solver.converged,    e.solver.message,
                                            e.keyframes};
}

void finish_smoother_result(const SensorLog& log, const CalibrationOptions& options, const SmootherEstimate& e,
                            std::uint64_t decimated, CalibrationResult* r) {
  finish_result(log, options, r);
  auto add = [&](const std::string& m) { r->message += (r->message.empty() ? "" : "; ") + m; };
  if (!e.message.empty()) add(e.message);
  if (decimated > 0) {
    add(std::to_string(decimated) +
        " readings between keyframes left out of the solve (attach_readings off; their status is the frontend's)");
  }
}

}  // namespace ironcal::smoother::detail
