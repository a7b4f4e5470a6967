#include "ironcal/pipeline.h"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace ironcal {

SensorLog time_range(const SensorLog& log, double t_start, double t_end) {
  if (!std::isfinite(t_start) && !std::isfinite(t_end)) return log;
  SensorLog out = log.slice(t_start, t_end);
  if (out.size() > 0) return out;
  std::ostringstream m;
  m << "no rows in the time range [" << t_start << ", " << t_end << "] s";
  if (log.size() > 0) {
    const auto [lo, hi] = std::minmax_element(log.t.begin(), log.t.end());
    m << ": the log spans " << *lo << " to " << *hi << " s";
  }
  throw std::invalid_argument(m.str());
}

Run calibrate(const SensorLog& whole, const RunOptions& options) {
  check_log(whole, options);
  Run run;
  if (std::isfinite(options.t_start) || std::isfinite(options.t_end)) {
    run.in_range = time_range(whole, options.t_start, options.t_end);
  }
  const SensorLog& log = run.rows(whole);
  CalibrationOptions o = options;
  o.unit_check = false;  // checked above, on the whole log
  if (options.hold_reference_attitude && options.method != Method::kBatch) {
    throw std::invalid_argument("hold_reference_attitude goes with the batch method");
  }
  if (options.hold_reference_attitude && std::none_of(log.has_ref.begin(), log.has_ref.end(), [](auto h) { return h; })) {
    throw std::invalid_argument("hold_reference_attitude needs a reference attitude in the log");
  }
  if (options.method == Method::kSmoother || options.method == Method::kBatch) {
    smoother::SmootherConfig sc;
    static_cast<smoother::SmootherSettings&>(sc) = options.smoother;
    sc.frontend = options.config;
    sc.estimate_time_offset = options.estimate_time_offset;
    smoother::SmootherRun s = options.method == Method::kBatch
                                  ? smoother::calibrate_log_batch(log, o, sc, options.hold_reference_attitude)
                                  : smoother::calibrate_log_window(log, o, sc);
    run.result = std::move(s.result);
    run.estimate = std::move(s.estimate);
  } else if (options.method == Method::kOnline) {
    // The EKF's time-offset search picks the EKF's offset; the window
    // estimates its own around it (estimate_time_offset).
    const CompanionFactory companion = [&](const CalibratorConfig& c) -> std::unique_ptr<OnlineCompanion> {
      smoother::OnlineConfig oc;
      oc.calibrator = c;
      oc.smoother = options.smoother;
      oc.estimate_time_offset = options.estimate_time_offset;
      oc.hand_back = options.hand_back;
      oc.worker = smoother::WorkerMode::kSynchronous;
      return std::make_unique<smoother::SmootherWorker>(oc);
    };
    run.result = calibrate_log(log, o, companion);
  } else {
    run.result = calibrate_log(log, o);
  }
  return run;
}

Run calibrate_joint(const std::vector<SensorLog>& logs, const std::vector<std::string>& names,
                    const RunOptions& options) {
  if (options.method != Method::kBatch) throw std::invalid_argument("a joint calibration is solved by the batch method");
  if (std::isfinite(options.t_start) || std::isfinite(options.t_end) || options.hold_reference_attitude) {
    throw std::invalid_argument("a joint calibration takes whole logs (no time range, no held reference attitude)");
  }
  smoother::SmootherConfig sc;
  static_cast<smoother::SmootherSettings&>(sc) = options.smoother;
  sc.frontend = options.config;
  sc.estimate_time_offset = options.estimate_time_offset;
  smoother::SmootherRun s = smoother::calibrate_logs_joint(logs, names, options, sc);
  Run run;
  run.result = std::move(s.result);
  run.estimate = std::move(s.estimate);
  run.in_range = smoother::one_after_another(logs);
  return run;
}

}  // namespace ironcal
