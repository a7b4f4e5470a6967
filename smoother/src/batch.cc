#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>

#include "ironcal/residuals.h"
#include "ironcal/rotation.h"
#include "problem.h"

namespace ironcal::smoother {
namespace {

using namespace detail;

class ProgressPrinter : public ceres::IterationCallback {
 public:
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    std::fprintf(stderr, "\rbatch: iteration %3d  cost %.6e  |step| %.2e", s.iteration, s.cost, s.step_norm);
    return ceres::SOLVER_CONTINUE;
  }
};

// Keyframes of a whole log; per-row statuses into r when given.
std::vector<Keyframe> keyframes_of(const SensorLog& log, KeyframeBuilder& builder, CalibrationResult* r) {
  std::vector<Keyframe> kfs;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) {
      const UpdateStatus s = builder.add_imu(log.t[i], log.gyr[i], log.acc[i]);
      if (r) r->imu_status[i] = s;
    }
    if (!log.has_mag[i]) continue;
    const UpdateStatus s = builder.add_mag(log.t[i], log.mag[i], log.has_ref[i] ? &log.ref_q_es[i] : nullptr);
    if (r) r->mag_status[i] = s;
    if (const Keyframe* kf = builder.completed()) kfs.push_back(*kf);
  }
  if (const Keyframe* last = builder.flush()) kfs.push_back(*last);
  return kfs;
}

SmootherEstimate solve(const std::vector<Keyframe>& all, const KeyframeBuilder& builder,
                       const SmootherConfig& c, bool oracle) {
  SmootherEstimate est;
  std::vector<Keyframe> kfs;
  for (const auto& k : all) {
    if (!oracle || k.q_ref) kfs.push_back(k);
  }
  if (kfs.size() < 10) {
    est.message = "too few keyframes (" + std::to_string(kfs.size()) + ") for the smoother";
    return est;
  }
  Shared sh(c);
  ceres::Problem P(problem_options());
  Globals g;
  std::deque<KeyframeBlocks> blocks(kfs.size());
  // Initial attitudes: the filter's, turned about up so that the field's
  // initial east component is zero (the heading gauge).
  // What the frontend knew at the end of the log: its final estimate.
  const FrontendSnapshot f = snapshot_of(builder.frontend());
  const InverseModel model(f.W_out, f.V_out);
  const double yaw = init_globals(c, f, kfs.front(), kfs.front().q_init, &g);
  const Eigen::Quaterniond turn(Eigen::AngleAxisd(yaw, Vec3d::UnitZ()));
  Vec3d m_sum = Vec3d::Zero();
  for (std::size_t k = 0; k < kfs.size(); ++k) {
    const Eigen::Quaterniond q = oracle ? *kfs[k].q_ref : turn * kfs[k].q_init;
    blocks[k].q = from_quat(q);
    m_sum += q * model(kfs[k].Bp);
  }
  Vec3d m0 = m_sum / static_cast<double>(kfs.size());
  if (!oracle) m0.x() = 0.0;
  for (int i = 0; i < 3; ++i) g.m_e[i] = m0[i];
  add_global_residuals(P, c, g, /*heading_gauge=*/!oracle, c.estimate_time_offset && !oracle);
  for (std::size_t k = 0; k < kfs.size(); ++k) {
    Keyframe kf = kfs[k];
    if (oracle) kf.linked = false;
    add_keyframe_residuals(P, c, kf, blocks[k], k > 0 ? &blocks[k - 1] : nullptr, g, sh);
    if (oracle) P.SetParameterBlockConstant(blocks[k].q.data());
  }
  if (oracle) P.SetParameterBlockConstant(g.b.data());

  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = c.max_iterations;
  so.num_threads = resolve_threads(c.num_threads);
  so.function_tolerance = 1e-10;
  so.gradient_tolerance = 1e-12;
  so.parameter_tolerance = 1e-10;
  ProgressPrinter progress;
  if (c.progress) so.callbacks.push_back(&progress);
  ceres::Solver::Summary summary;
  const auto t0 = std::chrono::steady_clock::now();
  ceres::Solve(so, &P, &summary);
  if (c.progress) std::fprintf(stderr, "\n");
  est.solver.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  est.solver.iterations = static_cast<int>(summary.iterations.size()) - 1;
  est.solver.initial_cost = summary.initial_cost;
  est.solver.final_cost = summary.final_cost;
  est.solver.converged = summary.termination_type == ceres::CONVERGENCE;
  est.solver.message = summary.message;
  fill_globals(c, g, &est);
  est.keyframes = kfs.size();
  for (std::size_t k = 0; k < kfs.size(); ++k) {
    est.t.push_back(kfs[k].t);
    est.q_es.push_back(to_quat(blocks[k].q));
  }
  if (!summary.IsSolutionUsable()) {
    est.message = "solver failed: " + summary.message;
    return est;
  }
  if (!global_covariance(P, blocks, g, c.estimate_time_offset && !oracle, &est, resolve_threads(c.num_threads))) {
    est.message = "covariance not computable (the problem is rank deficient)";
  }
  est.usable = true;
  return est;
}

}  // namespace

SmootherEstimate solve_batch(const SensorLog& log, const SmootherConfig& config, bool fix_attitude_to_reference) {
  log.validate();
  KeyframeBuilder builder(config);
  const std::vector<Keyframe> kfs = keyframes_of(log, builder, nullptr);
  return solve(kfs, builder, config, fix_attitude_to_reference);
}

SmootherRun calibrate_log_batch(const SensorLog& log, const CalibrationOptions& options,
                                const SmootherConfig& config_in, bool fix_attitude_to_reference) {
  check_log(log, options);
  SmootherConfig config = config_in;
  config.frontend = options.config;
  SmootherRun run;
  CalibrationResult& r = run.result;
  r = new_result(log, Method::kBatch, options.config.ekf.field_strength);
  KeyframeBuilder builder(config);
  const std::vector<Keyframe> kfs = keyframes_of(log, builder, &r);
  r.mag_counts = builder.frontend().mag_stats();
  r.imu_counts = builder.frontend().filter().stats();
  run.estimate = solve(kfs, builder, config, fix_attitude_to_reference);
  const SmootherEstimate& e = run.estimate;
  if (!e.usable) {
    report_prior(log, options, e.message, &r);
    return run;
  }
  copy_estimate(e, &r);
  const InverseModel model(r.W, r.V);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i] && log.mag[i].allFinite()) {
      r.cal[i] = model(log.mag[i]);
      r.has_cal[i] = 1;
    }
  }
  finish_smoother_result(log, options, e, builder.decimated(), &r);
  return run;
}

}  // namespace ironcal::smoother
