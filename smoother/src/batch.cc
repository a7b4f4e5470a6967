#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <optional>
#include <stdexcept>
#include <string>

#include "ironcal/metrics.h"
#include "ironcal/online_run.h"
#include "ironcal/quality.h"
#include "ironcal/residuals.h"
#include "ironcal/smoother/factors.h"
#include "ironcal/rotation.h"
#include "problem.h"

namespace ironcal::smoother {
namespace {

using namespace detail;

// s: the heading correction's averaging, long against a motion's swings (so
// that the calibration's orientation-dependent error averages out), short
// against the filter's drift (a 6D filter drifts by degrees in minutes).
constexpr double kHeadingHalfWindow = 10.0;

// The long-run variance ratio of the readings' |Bc| residuals at the
// solution (metrics.h): how much less independent news they carry than the
// solve counts.
double residual_variance_ratio(const std::vector<std::vector<const Keyframe*>>& kfs, const Globals& g) {
  const InverseModel model(soft_iron_matrix(g.w_block()), Vec3d(g.V_block()[0], g.V_block()[1], g.V_block()[2]));
  const double F = Vec3d(g.m_e[0], g.m_e[1], g.m_e[2]).norm();
  std::vector<double> e;
  for (const auto& log : kfs) {
    for (const Keyframe* k : log) {
      e.push_back(model(k->Bp).norm() - F);
      for (const AttachedReading& a : k->readings) e.push_back(model(a.Bp).norm() - F);
    }
  }
  return std::max(1.0, long_run_variance_ratio(e).ratio);
}

class ProgressPrinter : public ceres::IterationCallback {
 public:
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    std::fprintf(stderr, "\rbatch: iteration %3d  cost %.6e  |step| %.2e", s.iteration, s.cost, s.step_norm);
    return ceres::SOLVER_CONTINUE;
  }
};

// The spread of the earth field's direction in the sensor frame over the
// keyframes (the largest eigenvalue of its covariance), from their attitudes
// (the reference for the oracle, else the filter's) and each log's mean field
// through the frontend's calibration: the quality report's direction spread,
// known before the solve, with each keyframe weighed as in the solve
// (rotation_weight), so that a long rest does not hide a short motion.
double field_direction_spread(const std::vector<std::vector<const Keyframe*>>& kfs, const InverseModel& model,
                              const SmootherConfig& c, bool oracle) {
  DirectionScatter scatter;
  for (const auto& log : kfs) {
    Vec3d m = Vec3d::Zero();
    for (const Keyframe* k : log) m += (oracle ? *k->q_ref : k->q_init) * model(k->Bp);
    if (!(m.norm() > 0.0)) continue;
    m.normalize();
    for (const Keyframe* k : log) scatter.add((oracle ? *k->q_ref : k->q_init).conjugate() * m, rotation_weight(c, *k));
  }
  return scatter.eigenvalues()[2];
}

// Keyframes of a whole log; per-row statuses and the frontend's change
// events into r when given, and each row's epoch (epoch_of the frontend
// after the row) into *row_epoch.
std::vector<Keyframe> keyframes_of(const SensorLog& log, KeyframeBuilder& builder, CalibrationResult* r,
                                   std::vector<std::uint64_t>* row_epoch = nullptr) {
  std::vector<Keyframe> kfs;
  if (row_epoch) row_epoch->assign(log.size(), 0);
  std::uint64_t epoch = 0;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) {
      const UpdateStatus s = builder.add_imu(log.t[i], log.gyr[i], log.acc[i]);
      if (r) r->imu_status[i] = s;
    }
    if (log.has_mag[i]) {
      const UpdateStatus s = builder.add_mag(log.t[i], log.mag[i], log.has_ref[i] ? &log.ref_q_es[i] : nullptr);
      if (r) {
        r->mag_status[i] = s;
        if (record_change(builder.frontend(), &r->change_events)) epoch = epoch_of(builder.frontend());
      }
      if (const Keyframe* kf = builder.completed()) kfs.push_back(*kf);
    }
    if (row_epoch) (*row_epoch)[i] = epoch;
  }
  if (const Keyframe* last = builder.flush()) kfs.push_back(*last);
  return kfs;
}

// One log's keyframes and what its frontend knew at their end.
struct LogKeyframes {
  const std::vector<Keyframe>* kfs = nullptr;
  FrontendSnapshot frontend;
};

// The batch over one or several logs: one W, V shared by all, each log with
// its own attitudes, gyro bias, time offset and earth field (its own
// heading gauge; its own |m_e| = F when F is given, det W = 1 once when
// not). For one log, the residuals are added in the same order as always.
// est gets W, V, their σ and log 0's globals; *parts (when given) each log's.
SmootherEstimate solve_logs(const std::vector<LogKeyframes>& logs_in, const SmootherConfig& c, bool oracle,
                            std::vector<CalibrationResult::LogPart>* parts) {
  SmootherEstimate est;
  std::vector<std::vector<const Keyframe*>> kfs(logs_in.size());  // the oracle's: those with a reference
  std::size_t total = 0;
  for (std::size_t j = 0; j < logs_in.size(); ++j) {
    for (const auto& k : *logs_in[j].kfs) {
      if (!oracle || k.q_ref) kfs[j].push_back(&k);
    }
    total += kfs[j].size();
  }
  for (std::size_t j = 0; j < kfs.size(); ++j) {
    if (kfs[j].size() < 10) {
      est.message = "too few keyframes (" + std::to_string(kfs[j].size()) + ") for the smoother" +
                    (kfs.size() > 1 ? " in log " + std::to_string(j + 1) : "");
      return est;
    }
  }
  Shared sh(c);
  ceres::Problem P(problem_options(/*fast_removal=*/false));
  std::deque<Globals> g(kfs.size());
  std::deque<KeyframeBlocks> blocks(total);
  // Initial values: W, V from the first frontend that knew V to 2 µT (else
  // the first log's); each log's attitudes those of its filter, turned about
  // up so that its field's initial east component is zero (the heading gauge).
  std::size_t ref = 0;
  for (std::size_t j = 0; j < kfs.size(); ++j) {
    if (logs_in[j].frontend.converged) {
      ref = j;
      break;
    }
  }
  const FrontendSnapshot& f_ref = logs_in[ref].frontend;
  const InverseModel model(f_ref.W_out, f_ref.V_out);
  // Without rotation W, V, the attitudes and the time offset are not
  // determined, and the solver wanders along the unknown directions for its
  // whole iteration limit (a 3-minute log at rest: 13 s, to a field of
  // 1000 µT), so it is not run.
  if (const double spread = field_direction_spread(kfs, model, c, oracle); spread < QualityThresholds().min_spread) {
    char deg[32];
    std::snprintf(deg, sizeof deg, "%.1f", std::sqrt(spread) * 180.0 / M_PI);
    est.message = std::string("hardly any rotation (the field's direction in the sensor frame within ") + deg +
                  " deg): W and V cannot be told apart; turn the device through many orientations";
    return est;
  }
  std::size_t first = 0;
  for (std::size_t j = 0; j < kfs.size(); ++j) {
    if (j > 0) g[j].shared = &g[0];
    const double yaw = init_globals(c, f_ref, *kfs[j].front(), kfs[j].front()->q_init, &g[j]);
    const Vec3d b = logs_in[j].frontend.gyro_bias;
    for (int i = 0; i < 3; ++i) g[j].b[i] = b[i];
    const Eigen::Quaterniond turn(Eigen::AngleAxisd(yaw, Vec3d::UnitZ()));
    // The filter's heading drift taken out where the frontend's calibration
    // can tell north (V known to 2 µT).
    const std::vector<double> heading = !oracle && f_ref.converged
                                            ? heading_corrections(kfs[j], model, turn, kHeadingHalfWindow)
                                            : std::vector<double>(kfs[j].size(), 0.0);
    Vec3d m_sum = Vec3d::Zero();
    for (std::size_t k = 0; k < kfs[j].size(); ++k) {
      const Keyframe& kf = *kfs[j][k];
      const Eigen::Quaterniond q =
          oracle ? *kf.q_ref : Eigen::Quaterniond(Eigen::AngleAxisd(heading[k], Vec3d::UnitZ())) * turn * kf.q_init;
      blocks[first + k].q = from_quat(q);
      m_sum += q * model(kf.Bp);
    }
    Vec3d m0 = m_sum / static_cast<double>(kfs[j].size());
    if (!oracle) m0.x() = 0.0;
    for (int i = 0; i < 3; ++i) g[j].m_e[i] = m0[i];
    first += kfs[j].size();
  }
  const bool offset = c.estimate_time_offset && !oracle;
  add_calibration_priors(P, c, g[0]);
  for (Globals& gj : g) add_log_priors(P, c, gj, /*heading_gauge=*/!oracle, offset);
  add_determinant_gauge(P, c, g[0]);
  first = 0;
  for (std::size_t j = 0; j < kfs.size(); ++j) {
    for (std::size_t k = 0; k < kfs[j].size(); ++k) {
      // The oracle's attitudes are held: no gyro links.
      add_keyframe_residuals(P, c, *kfs[j][k], blocks[first + k], k > 0 && !oracle ? &blocks[first + k - 1] : nullptr,
                             g[j], sh);
      if (oracle) P.SetParameterBlockConstant(blocks[first + k].q.data());
    }
    if (oracle) P.SetParameterBlockConstant(g[j].b.data());
    first += kfs[j].size();
  }

  auto constrain = [&](SoftIronModel m) {
    P.AddResidualBlock(new ceres::AutoDiffCostFunction<SoftIronModelConstraint, 5, 6>(
                           new SoftIronModelConstraint{m == SoftIronModel::kScale}),
                       nullptr, g[0].w_block());
    est.soft_iron_model = m;
  };
  if (c.soft_iron_model == SoftIronModel::kDiagonal || c.soft_iron_model == SoftIronModel::kScale) {
    constrain(c.soft_iron_model);
  }

  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = c.max_iterations;
  so.num_threads = resolve_threads(c.num_threads);
  // Stop once an iteration lowers the cost by less than 0.005 (χ² by 0.01):
  // such a step moves the estimate by ~0.1σ in the metric of the information,
  // and the ones after it by far less. The cost at the optimum is about half
  // the number of residuals, so as a relative change that is 0.01/residuals.
  so.function_tolerance = std::min(1e-6, 0.01 / std::max(1, stacked_residuals(P)));
  so.gradient_tolerance = 1e-12;
  so.parameter_tolerance = 1e-10;
  ProgressPrinter progress;
  if (c.progress) so.callbacks.push_back(&progress);
  // Each solve's report and solution into est (and *parts): the full
  // model's, then the reduced model's if auto chooses one.
  const auto t0 = std::chrono::steady_clock::now();
  const std::size_t parts_at = parts ? parts->size() : 0;
  auto solve_and_record = [&](bool again) {
    ceres::Solver::Summary summary;
    ceres::Solve(so, &P, &summary);
    if (c.progress) std::fprintf(stderr, "\n");
    est.solver.time_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    est.solver.iterations = (again ? est.solver.iterations : 0) + static_cast<int>(summary.iterations.size()) - 1;
    if (!again) est.solver.initial_cost = summary.initial_cost;
    est.solver.final_cost = summary.final_cost;
    est.solver.converged = summary.termination_type == ceres::CONVERGENCE;
    est.solver.message = summary.message;
    fill_globals(c, g[0], &est);
    est.time_offset_estimated = offset;
    est.keyframes = total;
    est.t.clear();
    est.q_es.clear();
    if (parts) parts->resize(parts_at);
    std::size_t at = 0;
    for (std::size_t j = 0; j < kfs.size(); ++j) {
      for (std::size_t k = 0; k < kfs[j].size(); ++k) {
        est.t.push_back(kfs[j][k]->t);
        est.q_es.push_back(to_quat(blocks[at + k].q));
      }
      at += kfs[j].size();
      if (parts) {
        CalibrationResult::LogPart p;
        p.keyframes = kfs[j].size();
        p.gyro_bias = Vec3d(g[j].b[0], g[j].b[1], g[j].b[2]);
        p.mag_time_offset = g[j].dt;
        p.earth_field = Vec3d(g[j].m_e[0], g[j].m_e[1], g[j].m_e[2]);
        parts->push_back(p);
      }
    }
    if (!summary.IsSolutionUsable()) est.message = "solver failed: " + summary.message;
    return summary.IsSolutionUsable();
  };
  if (!solve_and_record(false)) return est;
  const int threads = resolve_threads(c.num_threads);
  std::vector<Globals*> gp;
  for (Globals& gj : g) gp.push_back(&gj);
  Eigen::MatrixXd C;
  bool have_cov = joint_covariance(P, sh, blocks, gp, offset, threads, &C);
  if (have_cov && c.soft_iron_model == SoftIronModel::kAuto) {
    // The simplest model the data support, judged on the full fit.
    const Eigen::Matrix<double, 6, 6> Cw = C.topLeftCorner<6, 6>() * residual_variance_ratio(kfs, g[0]);
    const Vec6d w = Eigen::Map<const Vec6d>(g[0].w_block());
    const SoftIronModelChoice choice = choose_soft_iron_model(w, Cw);
    est.chi2_anisotropy = choice.chi2_anisotropy;
    est.chi2_off_diagonal = choice.chi2_off_diagonal;
    const SoftIronModel m = choice.model;
    if (m != SoftIronModel::kFull) {
      constrain(m);
      if (!solve_and_record(true)) return est;
      have_cov = joint_covariance(P, sh, blocks, gp, offset, threads, &C);
    }
  }
  if (have_cov) sigmas_of(C, kfs.size(), offset, &est, parts);
  if (!have_cov) est.message = "covariance not computable (the problem is rank deficient)";
  est.usable = true;
  return est;
}

SmootherEstimate solve(const std::vector<Keyframe>& all, const KeyframeBuilder& builder, const SmootherConfig& c,
                       bool oracle) {
  return solve_logs({LogKeyframes{&all, snapshot_of(builder.frontend())}}, c, oracle, nullptr);
}

}  // namespace

SmootherEstimate solve_batch(const SensorLog& log, const SmootherConfig& config, bool fix_attitude_to_reference) {
  log.validate();
  KeyframeBuilder builder(config);
  const std::vector<Keyframe> kfs = keyframes_of(log, builder, nullptr);
  return solve(kfs, builder, config, fix_attitude_to_reference);
}

namespace {

// Each epoch of a change-detecting frontend (FrontendSnapshot::epoch), the
// surroundings it belongs to: a re-opening starts new ones, a rollback
// returns to those before the latest re-opening. events in order.
std::vector<std::size_t> surroundings_of_epochs(const std::vector<ChangeEvent>& events) {
  std::vector<std::size_t> s{0};
  std::size_t next = 1, before_reopen = 0;
  for (const ChangeEvent& e : events) {
    if (e.kind == ChangeEvent::Kind::kReopened) {
      before_reopen = s.back();
      s.push_back(next++);
    } else if (e.kind == ChangeEvent::Kind::kRolledBack) {
      s.push_back(before_reopen);
    }
  }
  return s;
}

// Whether keyframes of more than one epoch (Keyframe::epoch) are among kfs.
bool changes_within(const std::vector<Keyframe>& kfs) {
  return !kfs.empty() && kfs.front().epoch != kfs.back().epoch;
}

// RMS (µT) of | |W⁻¹(Bp − V)| − F | over the readings of keyframes (the
// keyframe's and those attached to it): attitude-free, so a magnetometer
// lag or an attitude error does not move it, a change of the iron does.
template <class Parts>
double magnitude_rms(const Parts& parts, const SmootherEstimate& e) {
  const InverseModel model(e.W, e.V);
  double ss = 0.0;
  std::size_t n = 0;
  for (const auto& part : parts) {
    for (const Keyframe& k : part.kfs) {
      ss += std::pow(model(k.Bp).norm() - e.field_strength, 2);
      ++n;
      for (const AttachedReading& a : k.readings) {
        ss += std::pow(model(a.Bp).norm() - e.field_strength, 2);
        ++n;
      }
    }
  }
  return n > 0 ? std::sqrt(ss / static_cast<double>(n)) : 0.0;
}

// The surroundings a change-detecting frontend saw, at the whole log's time
// offset (docs/design.md, "Persistent change"), each over its runs of
// keyframes (a run of fewer than 10 left out). Those at the log's end are
// solved first; the readings of other surroundings whose magnitudes that
// solve explains (magnitude_rms within the change detector's quiet_sigma·σm:
// its own test for a change of iron) are theirs too — a false alarm, a
// transient not rolled back, or a return to them — and they are solved
// again over all their runs (one W, V; each run its own attitudes, gyro
// bias, offset and field). The result is that solve, judged from its last
// run, each row calibrated by its own surroundings' solve (the prior where
// that has none). Nothing when the frontend saw no change, when every other
// surroundings merged (or had too few keyframes), or when the last ones have
// no solve (then the frontend's events and why go into *whole_result, the
// whole log's).
std::optional<SmootherRun> batch_by_surroundings(const SensorLog& log, const CalibrationOptions& options,
                                                 SmootherConfig config, bool oracle, const SmootherEstimate& whole,
                                                 CalibrationResult* whole_result) {
  if (whole.time_offset_estimated) config.frontend.mag_time_offset = whole.time_offset;
  SmootherRun run;
  CalibrationResult& r = run.result;
  r = new_result(log, Method::kBatch, options.config.ekf.field_strength);
  KeyframeBuilder builder(config, /*detect_changes=*/true);
  std::vector<std::uint64_t> row_epoch;
  const std::vector<Keyframe> kfs = keyframes_of(log, builder, &r, &row_epoch);
  if (!changes_within(kfs)) return std::nullopt;
  r.mag_counts = builder.frontend().mag_stats();
  r.imu_counts = builder.frontend().filter().stats();
  const std::vector<std::size_t> surr = surroundings_of_epochs(r.change_events);
  auto surroundings = [&](std::uint64_t epoch) { return surr[std::min<std::size_t>(epoch, surr.size() - 1)]; };
  const std::size_t n_surr = *std::max_element(surr.begin(), surr.end()) + 1;
  const std::size_t final_surr = surroundings(kfs.back().epoch);
  // Runs of keyframes of one surroundings, each with what the frontend knew
  // at its end (at the log's end for the last run).
  struct Part {
    std::vector<Keyframe> kfs;
    FrontendSnapshot frontend;
  };
  std::vector<std::deque<Part>> runs(n_surr);
  bool last_run = false;  // the run to the log's end is among them
  for (std::size_t b = 0; b < kfs.size();) {
    std::size_t e = b;
    while (e < kfs.size() && kfs[e].epoch == kfs[b].epoch) ++e;
    if (e - b >= 10) {
      last_run = e == kfs.size();
      std::size_t last = e - 1;  // the last snapshot taken in the run's epoch
      while (last > b && kfs[last].frontend.epoch != kfs[b].epoch) --last;
      runs[surroundings(kfs[b].epoch)].push_back(
          Part{std::vector<Keyframe>(kfs.begin() + static_cast<long>(b), kfs.begin() + static_cast<long>(e)),
               e == kfs.size() ? snapshot_of(builder.frontend()) : kfs[last].frontend});
    }
    b = e;
  }
  auto solve_surroundings = [&](const std::deque<Part>& parts) {
    std::vector<LogKeyframes> in;
    for (const Part& part : parts) in.push_back(LogKeyframes{&part.kfs, part.frontend});
    return solve_logs(in, config, oracle, nullptr);
  };
  std::vector<SmootherEstimate> est(n_surr);
  if (last_run) est[final_surr] = solve_surroundings(runs[final_surr]);
  char at[32];
  std::snprintf(at, sizeof at, "%.1f", kfs.back().t);
  for (const ChangeEvent& ev : r.change_events) {
    if (ev.kind != ChangeEvent::Kind::kAccepted) std::snprintf(at, sizeof at, "%.1f", ev.t);
  }
  if (!est[final_surr].usable) {
    whole_result->change_events = r.change_events;
    whole_result->message += (whole_result->message.empty() ? "" : "; ") +
                             std::string("the frontend saw the surroundings change (last at ") + at +
                             " s); the readings since give no calibration of their own (" +
                             (last_run ? est[final_surr].message : std::string("fewer than 10 keyframes")) +
                             "): this is the whole log's";
    return std::nullopt;
  }
  const double t_from = runs[final_surr].back().kfs.front().t;  // the readings since the last change
  const double quiet = config.frontend.change.quiet_sigma * config.frontend.ekf.sigma_m;
  std::vector<std::size_t> owner(n_surr);
  bool merged = false, apart = false;
  for (std::size_t s = 0; s < n_surr; ++s) {
    owner[s] = s;
    if (s == final_surr || runs[s].empty()) continue;
    if (magnitude_rms(runs[s], est[final_surr]) <= quiet) {
      owner[s] = final_surr;
      for (Part& part : runs[s]) runs[final_surr].push_back(std::move(part));
      runs[s].clear();
      merged = true;
    } else {
      apart = true;
      est[s] = solve_surroundings(runs[s]);
    }
  }
  if (!apart) return std::nullopt;
  if (merged) {
    std::sort(runs[final_surr].begin(), runs[final_surr].end(),
              [](const Part& x, const Part& y) { return x.kfs.front().t < y.kfs.front().t; });
    est[final_surr] = solve_surroundings(runs[final_surr]);
  }
  run.estimate = est[final_surr];
  const SmootherEstimate& e = run.estimate;
  if (!e.usable) return std::nullopt;  // the merged solve failed where its parts' did not: the whole log's stands
  r.t_judged_from = t_from;
  copy_estimate(e, &r);
  const EkfConfig& ec = options.config.ekf;
  const InverseModel prior(ec.output_W(ec.w0), ec.V0);
  std::vector<InverseModel> model;
  for (std::size_t s = 0; s < n_surr; ++s) {
    const SmootherEstimate& es = est[owner[s]];
    model.push_back(es.usable ? InverseModel(es.W, es.V) : prior);
  }
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i] && log.mag[i].allFinite()) {
      r.cal[i] = model[surroundings(row_epoch[i])](log.mag[i]);
      r.has_cal[i] = 1;
    }
  }
  finish_smoother_result(log, options, e, builder.decimated(), &r);
  std::size_t others = 0, own = 0;
  for (std::size_t s = 0; s < n_surr; ++s) {
    if (owner[s] != s || s == final_surr || runs[s].empty()) continue;
    ++others;
    own += est[s].usable;
  }
  std::snprintf(at, sizeof at, "%.1f", t_from);
  r.message += (r.message.empty() ? "" : "; ") + std::string("the surroundings changed within the log (") +
               std::to_string(r.change_events.size()) + " change events; " + std::to_string(others) +
               " other surroundings, " + std::to_string(own) +
               " with a calibration of their own): the calibration is that of the surroundings at the log's end, "
               "judged on the readings since " + at + " s";
  return run;
}

}  // namespace

SmootherRun calibrate_log_batch(const SensorLog& log, const CalibrationOptions& options,
                                const SmootherConfig& config_in, bool fix_attitude_to_reference) {
  check_log(log, options);
  SmootherConfig config = config_in;
  config.frontend = options.config;
  SmootherRun run;
  CalibrationResult& r = run.result;
  r = new_result(log, Method::kBatch, options.config.ekf.field_strength);
  // The frontend watches for a change of surroundings; with none it is the
  // plain frontend (the detector acts only at its events).
  const bool detect = config.frontend.change.enabled;
  std::optional<KeyframeBuilder> builder;
  builder.emplace(config, detect);
  std::vector<Keyframe> kfs = keyframes_of(log, *builder, &r);
  const bool alarm = detect && changes_within(kfs);
  if (alarm) {
    // At the configured time offset (0 by default: a lag left uncorrected
    // raises false alarms under fast rotation) an alarm does not split the
    // log: the whole log is fitted as one, by a frontend without the
    // detector, and the change looked for at the offset that fit solves.
    r = new_result(log, Method::kBatch, options.config.ekf.field_strength);
    builder.emplace(config, false);
    kfs = keyframes_of(log, *builder, &r);
  }
  r.mag_counts = builder->frontend().mag_stats();
  r.imu_counts = builder->frontend().filter().stats();
  run.estimate = solve(kfs, *builder, config, fix_attitude_to_reference);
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
  finish_smoother_result(log, options, e, builder->decimated(), &r);
  if (alarm) {
    std::optional<SmootherRun> by = batch_by_surroundings(log, options, config, fix_attitude_to_reference, e, &r);
    if (by) return std::move(*by);
  }
  return run;
}

SensorLog one_after_another(const std::vector<SensorLog>& logs, std::vector<std::size_t>* start) {
  SensorLog all;
  double t_next = 0.0;
  for (const SensorLog& lg : logs) {
    if (start) start->push_back(all.size());
    if (lg.size() == 0) continue;
    const double shift = t_next - lg.t.front();
    for (std::size_t i = 0; i < lg.size(); ++i) {
      all.push_back(lg.t[i] + shift, lg.has_imu[i] ? &lg.gyr[i] : nullptr, lg.has_imu[i] ? &lg.acc[i] : nullptr,
                    lg.has_mag[i] ? &lg.mag[i] : nullptr, lg.has_ref[i] ? &lg.ref_q_es[i] : nullptr);
    }
    t_next = all.t.back() + 1.0;
  }
  return all;
}

SmootherRun calibrate_logs_joint(const std::vector<SensorLog>& logs, const std::vector<std::string>& names,
                                 const CalibrationOptions& options, const SmootherConfig& config_in) {
  if (logs.size() < 2) throw std::invalid_argument("a joint calibration needs at least two logs");
  if (names.size() != logs.size()) throw std::invalid_argument("a joint calibration needs one name per log");
  for (std::size_t j = 0; j < logs.size(); ++j) {
    try {
      check_log(logs[j], options);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(names[j] + ": " + e.what());
    }
    if (logs[j].size() == 0) throw std::invalid_argument(names[j] + ": no rows");
  }
  SmootherConfig config = config_in;
  config.frontend = options.config;
  std::vector<std::size_t> start;
  const SensorLog all = one_after_another(logs, &start);
  SmootherRun run;
  CalibrationResult& r = run.result;
  r = new_result(all, Method::kBatch, options.config.ekf.field_strength);
  std::deque<KeyframeBuilder> builders;
  std::vector<std::vector<Keyframe>> kfs(logs.size());
  std::vector<LogKeyframes> in;
  std::uint64_t decimated = 0;
  for (std::size_t j = 0; j < logs.size(); ++j) {
    builders.emplace_back(config);
    CalibrationResult part = new_result(logs[j], Method::kBatch, options.config.ekf.field_strength);
    kfs[j] = keyframes_of(logs[j], builders.back(), &part);
    std::copy(part.mag_status.begin(), part.mag_status.end(), r.mag_status.begin() + static_cast<long>(start[j]));
    std::copy(part.imu_status.begin(), part.imu_status.end(), r.imu_status.begin() + static_cast<long>(start[j]));
    for (int k = 0; k < kNumUpdateStatus; ++k) {
      r.mag_counts.n[k] += builders.back().frontend().mag_stats().n[k];
      r.imu_counts.n[k] += builders.back().frontend().filter().stats().n[k];
    }
    decimated += builders.back().decimated();
    in.push_back(LogKeyframes{&kfs[j], snapshot_of(builders.back().frontend())});
  }
  run.estimate = solve_logs(in, config, false, &r.joint_logs);
  const SmootherEstimate& e = run.estimate;
  for (std::size_t j = 0; j < r.joint_logs.size(); ++j) {
    r.joint_logs[j].name = names[j];
    r.joint_logs[j].rows = logs[j].size();
  }
  if (!e.usable) {
    report_prior(all, options, e.message, &r);
    return run;
  }
  copy_estimate(e, &r);
  const InverseModel model(r.W, r.V);
  for (std::size_t j = 0; j < logs.size(); ++j) {
    double ss = 0.0;
    std::size_t n = 0;
    const double F = r.joint_logs[j].earth_field.norm();
    for (std::size_t i = 0; i < logs[j].size(); ++i) {
      const std::size_t at = start[j] + i;
      if (!all.has_mag[at] || !all.mag[at].allFinite()) continue;
      r.cal[at] = model(all.mag[at]);
      r.has_cal[at] = 1;
      if (r.mag_status[at] == UpdateStatus::kUsed) {
        const double d = r.cal[at].norm() - F;
        ss += d * d;
        ++n;
      }
    }
    r.joint_logs[j].rms_after = n > 0 ? std::sqrt(ss / static_cast<double>(n)) : 0.0;
  }
  finish_smoother_result(all, options, e, decimated, &r);
  return run;
}

}  // namespace ironcal::smoother
