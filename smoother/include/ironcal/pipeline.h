// The one entry point for a whole log, every method: what the `ironcal`
// command and Python's `ironcal.calibrate` run, with the defaults both use.
// (It lives beside the smoother because it dispatches to it; the core's
// calibrate_log and the smoother's calibrate_log_batch / _window are the
// building blocks it calls, each with its own explicit options.)
#pragma once

#include <cmath>
#include <optional>

#include "ironcal/calibrate.h"
#include "ironcal/smoother/online.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal {

struct RunOptions : CalibrationOptions {
  // The user-facing defaults where they differ from the building blocks':
  // the magnetometer's time offset is estimated (real logs lag: BROAD
  // 12.5 ms, which costs degrees at fast rotation). A given offset: set
  // estimate_time_offset = false and config.mag_time_offset.
  RunOptions() { estimate_time_offset = true; }
  // smoother, batch and online: keyframes, window, loss, solver. They run on
  // this struct's config as their frontend, with its estimate_time_offset.
  smoother::SmootherSettings smoother;
  // batch: attitudes held at the log's reference (the "oracle" fit of W, V
  // and the earth field); needs a reference attitude in every row it uses.
  bool hold_reference_attitude = false;
  // online: hand each window solve back to the EKF (off: the window runs
  // beside the EKF and is counted, the EKF's output is the EKF alone's).
  // A whole log runs the worker synchronously (WorkerMode::kSynchronous):
  // the same result run to run.
  bool hand_back = true;
  // s: only the rows with t_start <= t <= t_end (after the checks on the
  // whole log); the result's per-row arrays are those rows'.
  double t_start = -INFINITY, t_end = INFINITY;
};

struct Run {
  CalibrationResult result;
  std::optional<smoother::SmootherEstimate> estimate;  // smoother and batch
  // The rows kept, when a time range was given; the logs one after the
  // other (smoother::one_after_another) for a joint calibration.
  std::optional<SensorLog> in_range;
  // The rows the result's per-row arrays describe: in_range, or the whole log.
  const SensorLog& rows(const SensorLog& whole) const { return in_range ? *in_range : whole; }
};

// Checks the whole log (check_log: lengths, config, units), keeps the time
// range, and runs options.method. Throws std::invalid_argument for a bad log
// or options (UnitError for likely unit mistakes; a time range without rows
// names the log's); problems of the data end in result.usable = false.
Run calibrate(const SensorLog& log, const RunOptions& options);

// Several logs of one device, one W, V (smoother::calibrate_logs_joint):
// the batch method only (Method::kBatch; no time range, no held
// reference attitude); each log checked like calibrate's; names label them.
Run calibrate_joint(const std::vector<SensorLog>& logs, const std::vector<std::string>& names,
                    const RunOptions& options);

// The rows of log the time range keeps; throws std::invalid_argument naming
// the log's own range when none is.
SensorLog time_range(const SensorLog& log, double t_start, double t_end);

}  // namespace ironcal
