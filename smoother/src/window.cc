#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>

#include <ceres/rotation.h>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

#include "ironcal/calibrate.h"
#include "ironcal/online_run.h"
#include "ironcal/residuals.h"
#include "ironcal/rotation.h"
#include "problem.h"

namespace ironcal::smoother {

using namespace detail;

namespace {

// What the marginalised keyframes left behind: a Gaussian on the remaining
// blocks, linearised at x̄ and expressed in their tangent spaces,
//   cost = ½·|S·δ + e|²,  δ = x ⊟ x̄ (Euclidean: x − x̄; attitude:
//   ceres::QuaternionManifold's Minus, half the rotation vector of x·x̄⁻¹),
// with SᵀS = H* and Sᵀe = g*, the Schur complement of the marginalised
// block in the Gauss-Newton system of the residuals that touched it.
struct MarginalPrior {
  std::vector<int> sizes;            // ambient size per block (4: attitude)
  std::vector<std::vector<double>> lin;
  Eigen::MatrixXd S;                 // rank × tangent size
  Eigen::VectorXd e;

  template <typename T>
  bool operator()(T const* const* p, T* r) const {
    std::vector<T> d;
    for (std::size_t b = 0; b < sizes.size(); ++b) {
      if (sizes[b] == 4) {
        T lin_c[4] = {T(lin[b][0]), T(-lin[b][1]), T(-lin[b][2]), T(-lin[b][3])};
        T dq[4], aa[3];
        ceres::QuaternionProduct(p[b], lin_c, dq);
        ceres::QuaternionToAngleAxis(dq, aa);
        for (int i = 0; i < 3; ++i) d.push_back(T(0.5) * aa[i]);
      } else {
        for (int i = 0; i < sizes[b]; ++i) d.push_back(p[b][i] - T(lin[b][i]));
      }
    }
    for (int i = 0; i < S.rows(); ++i) {
      T acc = T(e[i]);
      for (int j = 0; j < S.cols(); ++j) acc += T(S(i, j)) * d[static_cast<std::size_t>(j)];
      r[i] = acc;
    }
    return true;
  }
};

}  // namespace

struct WindowSolver::Impl {
  explicit Impl(const SmootherConfig& c) : shared(c), problem(problem_options(/*fast_removal=*/true)) {}
  Shared shared;
  ceres::Problem problem;
  Globals g;
  std::deque<KeyframeBlocks> blocks;
  ceres::ResidualBlockId prior = nullptr;
  bool started = false;
  double yaw = 0.0;  // frontend heading → magnetic-north heading
  std::optional<Mat3d> V_prior_sqrt_info;  // of the prior on V from the frontend
};

WindowSolver::WindowSolver(const SmootherConfig& config) : config_(config), impl_(new Impl(config)) {
  config_.validate();
}

WindowSolver::~WindowSolver() = default;

bool WindowSolver::started() const { return impl_->started; }

void WindowSolver::add(const Keyframe& kf) {
  Impl& m = *impl_;
  if (!m.started && !kf.frontend.converged) {
    ++waiting_;
    return;
  }
  if (!m.started) {
    m.yaw = init_globals(config_, kf.frontend, kf, kf.q_init, &m.g);
    add_global_residuals(m.problem, config_, m.g, /*heading_gauge=*/true, config_.estimate_time_offset);
    // What the frontend knew of V from the readings before the window
    // (SmootherSettings::frontend_V_prior_scale). The config's V prior
    // stays beside it: it is in the EKF's too, but at σ_V0 (100 µT by
    // default) counting it twice changes nothing measurable.
    const double k = config_.frontend_V_prior_scale;
    const Eigen::LLT<Mat3d> llt(k * k * kf.frontend.cov_V);
    if (k > 0.0 && llt.info() == Eigen::Success) {
      auto* prior = new GaussianPrior<3>;
      prior->mean = kf.frontend.V;
      prior->sqrt_info = llt.matrixL().solve(Mat3d::Identity());
      m.V_prior_sqrt_info = prior->sqrt_info;
      m.problem.AddResidualBlock(new ceres::AutoDiffCostFunction<GaussianPrior<3>, 3, 3>(prior), nullptr,
                                 m.g.V_block());
    }
    m.started = true;
  }
  const Vec3d b(m.g.b[0], m.g.b[1], m.g.b[2]);
  Eigen::Quaterniond q;
  if (kf.linked && !m.blocks.empty()) {
    q = propagate(to_quat(m.blocks.back().q), kf, b);
  } else {
    q = Eigen::AngleAxisd(m.yaw, Vec3d::UnitZ()) * kf.q_init;
  }
  m.blocks.emplace_back();
  m.blocks.back().q = from_quat(q);
  KeyframeBlocks* prev = m.blocks.size() > 1 ? &m.blocks[m.blocks.size() - 2] : nullptr;
  add_keyframe_residuals(m.problem, config_, kf, m.blocks.back(), prev, m.g, m.shared);
  kf_.push_back(kf);
  ++unsolved_;
  while (kf_.size() > 2 && kf_.back().t - kf_.front().t > config_.window_length) marginalize_oldest();
}

void WindowSolver::marginalize_oldest() {
  Impl& m = *impl_;
  KeyframeBlocks& old = m.blocks[0];
  KeyframeBlocks& next = m.blocks[1];
  std::vector<ceres::ResidualBlockId> res;
  for (auto id : {old.mag, old.gravity, next.gyro, m.prior}) {
    if (id) res.push_back(id);
  }
  const bool offset = config_.estimate_time_offset;
  std::vector<double*> params = {old.q.data(), next.q.data(), m.g.m_e.data(), m.g.w.data(),
                                 m.g.V.data(), m.g.b.data()};
  std::vector<int> ambient = {4, 4, 3, 6, 3, 3};
  if (offset) {
    params.push_back(&m.g.dt);
    ambient.push_back(1);
  }
  ceres::Problem::EvaluateOptions eo;
  eo.parameter_blocks = params;
  eo.residual_blocks = res;
  eo.apply_loss_function = true;
  std::vector<double> r;
  ceres::CRSMatrix crs;
  double cost = 0.0;
  {
    const InformationLinearisation info(m.shared);
    m.problem.Evaluate(eo, &cost, &r, nullptr, &crs);
  }
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(crs.num_rows, crs.num_cols);
  for (int i = 0; i < crs.num_rows; ++i) {
    for (int k = crs.rows[i]; k < crs.rows[i + 1]; ++k) J(i, crs.cols[k]) = crs.values[k];
  }
  const Eigen::VectorXd rv = Eigen::Map<const Eigen::VectorXd>(r.data(), static_cast<Eigen::Index>(r.size()));
  const Eigen::MatrixXd H = J.transpose() * J;
  const Eigen::VectorXd gr = J.transpose() * rv;
  // Schur complement of the oldest attitude (tangent columns 0..2).
  const int n = static_cast<int>(H.rows()) - 3;
  const Eigen::Matrix3d Hmm = H.topLeftCorner<3, 3>();
  const Eigen::Matrix3d Hmm_inv = Hmm.ldlt().solve(Eigen::Matrix3d::Identity());
  const Eigen::MatrixXd Hrm = H.bottomLeftCorner(n, 3);
  const Eigen::MatrixXd Hs = H.bottomRightCorner(n, n) - Hrm * Hmm_inv * Hrm.transpose();
  const Eigen::VectorXd gs = gr.tail(n) - Hrm * Hmm_inv * gr.head<3>();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(0.5 * (Hs + Hs.transpose()));
  const double lmax = eig.eigenvalues().maxCoeff();
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) {
    if (eig.eigenvalues()[i] > 1e-10 * lmax) keep.push_back(i);
  }
  auto* prior = new MarginalPrior;
  prior->S.resize(static_cast<Eigen::Index>(keep.size()), n);
  prior->e.resize(static_cast<Eigen::Index>(keep.size()));
  for (std::size_t k = 0; k < keep.size(); ++k) {
    const double l = eig.eigenvalues()[keep[k]];
    const Eigen::VectorXd u = eig.eigenvectors().col(keep[k]);
    prior->S.row(static_cast<Eigen::Index>(k)) = std::sqrt(l) * u.transpose();
    prior->e[static_cast<Eigen::Index>(k)] = u.dot(gs) / std::sqrt(l);
  }
  auto* cost_fn = new ceres::DynamicAutoDiffCostFunction<MarginalPrior, 8>(prior);
  std::vector<double*> kept(params.begin() + 1, params.end());
  for (std::size_t b = 0; b < kept.size(); ++b) {
    const int size = ambient[b + 1];
    prior->sizes.push_back(size);
    prior->lin.emplace_back(kept[b], kept[b] + size);
    cost_fn->AddParameterBlock(size);
  }
  cost_fn->SetNumResiduals(static_cast<int>(keep.size()));

  for (auto id : res) m.problem.RemoveResidualBlock(id);
  next.gyro = nullptr;
  m.problem.RemoveParameterBlock(old.q.data());
  m.blocks.pop_front();
  kf_.pop_front();
  m.prior = keep.empty() ? nullptr : m.problem.AddResidualBlock(cost_fn, nullptr, kept);
  if (keep.empty()) delete cost_fn;
}

void WindowSolver::solve() {
  if (!impl_->started) return;
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = config_.window_iterations;
  so.num_threads = 1;
  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(so, &impl_->problem, &summary);
  last_report_.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  last_report_.iterations = static_cast<int>(summary.iterations.size()) - 1;
  last_report_.initial_cost = summary.initial_cost;
  last_report_.final_cost = summary.final_cost;
  last_report_.converged = summary.termination_type == ceres::CONVERGENCE;
  last_report_.message = summary.message;
  ++solves_;
  unsolved_ = 0;
}

SmootherEstimate WindowSolver::estimate() const {
  SmootherEstimate est;
  if (!impl_->started) {
    est.message = "no keyframe yet";
    return est;
  }
  fill_globals(config_, impl_->g, &est);
  est.solver = last_report_;
  est.keyframes = kf_.size();
  for (std::size_t k = 0; k < kf_.size(); ++k) {
    est.t.push_back(kf_[k].t);
    est.q_es.push_back(to_quat(impl_->blocks[k].q));
  }
  est.usable = solves_ > 0 && global_covariance(impl_->problem, impl_->shared, impl_->blocks, impl_->g, config_.estimate_time_offset, &est);
  if (!est.usable) est.message = "window covariance not computable yet";
  return est;
}

Mat3d WindowSolver::W() const { return soft_iron_matrix(impl_->g.w.data()); }
double window_misfit(const std::deque<Keyframe>& kf, const Mat3d& W, const Vec3d& V,
                     const std::vector<Eigen::Quaterniond>* q_kf) {
  const InverseModel model(W, V);
  auto each = [&](auto&& f) {
    for (std::size_t i = 0; i < kf.size(); ++i) {
      const Keyframe& k = kf[i];
      const Eigen::Quaterniond& q = q_kf ? (*q_kf)[i] : k.q_init;
      f(q, k.Bp);
      for (const AttachedReading& a : k.readings) f(q * a.dq, a.Bp);
    }
  };
  Vec3d m = Vec3d::Zero();
  std::size_t n = 0;
  each([&](const Eigen::Quaterniond& q, const Vec3d& Bp) {
    m += q * model(Bp);
    ++n;
  });
  if (n == 0) return NAN;
  m /= static_cast<double>(n);
  double sum = 0.0;
  each([&](const Eigen::Quaterniond& q, const Vec3d& Bp) {
    sum += (Bp - (W * (q.conjugate() * m) + V)).squaredNorm();
  });
  return std::sqrt(sum / static_cast<double>(n));
}

Vec3d WindowSolver::V() const { return Vec3d(impl_->g.V[0], impl_->g.V[1], impl_->g.V[2]); }

std::vector<Eigen::Quaterniond> WindowSolver::attitudes() const {
  std::vector<Eigen::Quaterniond> q;
  q.reserve(impl_->blocks.size());
  for (const KeyframeBlocks& b : impl_->blocks) q.push_back(to_quat(b.q));
  return q;
}

bool WindowSolver::warmed_up() const {
  // On too little data the window knows less than the EKF it would replace.
  return !kf_.empty() && kf_.back().t - kf_.front().t >=
                             std::min(config_.warm_up, config_.window_length - 1.5 / config_.keyframe_rate);
}

bool WindowSolver::learnt_V(const Eigen::Matrix<double, 9, 9>& cov_wV) {
  if (learnt_V_ || !impl_->V_prior_sqrt_info) return learnt_V_ = true;
  // The covariance in the prior's whitened coordinates: its largest
  // eigenvalue is the largest variance ratio over all directions.
  const Mat3d& A = *impl_->V_prior_sqrt_info;
  const Mat3d R = A * cov_wV.bottomRightCorner<3, 3>() * A.transpose();
  const double worst = Eigen::SelfAdjointEigenSolver<Mat3d>(0.5 * (R + R.transpose()), Eigen::EigenvaluesOnly)
                           .eigenvalues()[2];
  const double f = config_.warm_up_V_sigma_ratio;
  return learnt_V_ = worst <= f * f;
}

bool WindowSolver::beats_frontend(const Mat3d& W, const Vec3d& V, const std::vector<Eigen::Quaterniond>& q) const {
  if (kf_.empty() || q.size() != kf_.size()) return false;  // one attitude per keyframe
  const FrontendSnapshot& ekf = kf_.back().frontend;
  // Under its own attitudes a solve may win by re-fitting them; under the
  // filter's — those the EKF's innovations will use once it is handed back —
  // it may lose by as much. It must win under its own and, over the two, not
  // lose: a W, V that fits only the attitudes it came with is refused.
  const double own = window_misfit(kf_, W, V, &q);
  const double frontend = window_misfit(kf_, ekf.W_out, ekf.V_out);
  return own <= frontend && own + window_misfit(kf_, W, V) <= 2.0 * frontend;
}

SlidingWindowSmoother::SlidingWindowSmoother(const SmootherConfig& config)
    : builder_(config, /*detect_changes=*/true),
      config_(config),
      window_(std::make_unique<WindowSolver>(config)) {}

UpdateStatus SlidingWindowSmoother::update_imu(double t, const Vec3d& gyr, const Vec3d& acc) {
  return builder_.add_imu(t, gyr, acc);
}

void SlidingWindowSmoother::take(const Keyframe& kf) {
  if (kf.epoch != epoch_) {
    window_ = std::make_unique<WindowSolver>(config_);
    epoch_ = kf.epoch;
    ++restarts_;
    window_out_ = false;
    restarted_at_ = kf.t;
  }
  window_->add(kf);
  if (window_->solve_due()) solve();
}

void SlidingWindowSmoother::solve() {
  window_->solve();
  window_out_ = false;
  if (!window_->warmed_up()) return;
  if (!window_->learnt_V()) {
    // The covariance only until the window has learnt V.
    const SmootherEstimate e = window_->estimate();
    if (!e.usable || !e.cov_wV || !window_->learnt_V(*e.cov_wV)) return;
  }
  window_out_ = window_->beats_frontend(window_->W(), window_->V(), window_->attitudes());
}

UpdateStatus SlidingWindowSmoother::update_mag(double t, const Vec3d& Bp) {
  const UpdateStatus s = builder_.add_mag(t, Bp);
  if (const Keyframe* kf = builder_.completed()) take(*kf);
  return s;
}

void SlidingWindowSmoother::finish() {
  if (const Keyframe* kf = builder_.flush()) take(*kf);
  if (window_->solve_due(/*last=*/true)) solve();
}

Vec3d SlidingWindowSmoother::calibrate(const Vec3d& Bp) const {
  if (!window_out_) return builder_.frontend().ekf().calibrate(Bp);
  return InverseModel(window_->W(), window_->V())(Bp);
}

SmootherRun calibrate_log_window(const SensorLog& log, const CalibrationOptions& options,
                                 const SmootherConfig& config_in) {
  check_log(log, options);
  SmootherConfig config = config_in;
  config.frontend = options.config;
  bool searched = options.estimate_time_offset && !options.time_offset_candidates.empty();
  if (searched) {
    // The frontend at the offset the EKF's search picks, as in the online
    // pair; the window estimates its own around it. A frontend lagging the
    // IMU uncorrected raises false change alarms on fast rotation (trial
    // 07: dozens of re-openings at 0 ms, none at the search's 12.5 ms), and
    // each would restart the window.
    CalibrationOptions search = options;
    search.method = Method::kEkf;
    search.progress = {};
    search.record_history = false;
    const CalibrationResult frontend = calibrate_log(log, search);
    config.frontend.mag_time_offset = frontend.mag_time_offset;
    searched = frontend.mag_time_offset_estimated;  // not with too little rotation for a calibration
  }
  SmootherRun run;
  CalibrationResult& r = run.result;
  r = new_result(log, Method::kSmoother, options.config.ekf.field_strength);
  // The frontend's offset, reported as such if the window gives none of its own.
  r.mag_time_offset = config.frontend.mag_time_offset;
  r.mag_time_offset_estimated = searched;
  SlidingWindowSmoother sw(config);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) r.imu_status[i] = sw.update_imu(log.t[i], log.gyr[i], log.acc[i]);
    if (!log.has_mag[i]) continue;
    r.mag_status[i] = sw.update_mag(log.t[i], log.mag[i]);
    record_change(sw.frontend(), &r.change_events);
    if (sw.frontend().ekf().initialized() && log.mag[i].allFinite()) {
      r.cal[i] = sw.calibrate(log.mag[i]);
      r.has_cal[i] = 1;
    }
  }
  sw.finish();
  // The final estimate describes the readings since the last restart.
  if (sw.restarts() > 0) r.t_judged_from = sw.restarted_at();
  r.mag_counts = sw.mag_stats();
  r.imu_counts = sw.frontend().filter().stats();
  run.estimate = sw.estimate();
  const SmootherEstimate& e = run.estimate;
  if (!sw.has_estimate()) {
    std::string why = sw.keyframes_waiting() > 0
                          ? "the window never started: the frontend EKF never knew V to 2 uT (" +
                                std::to_string(sw.keyframes_waiting()) + " keyframes waited; too little rotation)"
                          : "the window never solved (" + e.message + ")";
    if (sw.restarts() > 0) why += " after it restarted at the change at " + std::to_string(sw.restarted_at()) + " s";
    report_prior(log, options, why, &r);
    return run;
  }
  copy_estimate(e, &r);
  finish_smoother_result(log, options, e, sw.decimated(), &r);
  return run;
}

}  // namespace ironcal::smoother
