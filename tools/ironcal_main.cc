// The `ironcal` command: calibrate, distort, simulate, reproduce. Each
// command's options are declared once below (name, value, help); parsing,
// `--help` and the exit codes are in cli/args.h, the printed summary in
// cli/summary.h, the writers in io/.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "cli/args.h"
#include "cli/summary.h"
#include "ironcal/calibrate.h"
#include "ironcal/export.h"
#include "ironcal/json.h"
#include "ironcal/log_csv.h"
#include "ironcal/online_run.h"
#include "ironcal/pipeline.h"
#include "ironcal/plot_data.h"
#include "ironcal/result_fields.h"
#include "ironcal/rows_csv.h"
#include "ironcal/simulator.h"
#include "reproduce.h"

#ifndef IRONCAL_VERSION
#define IRONCAL_VERSION "unknown"
#endif

namespace {

using namespace ironcal;
using namespace ironcal::cli;

constexpr double kDegPerRad = 57.29577951308232;

const CommandSpec kCalibrate{
    "calibrate", "LOG.csv",
    "Calibrate a whole log (CSV, plain or gzip; '-' with --stream on reads stdin): W, V, sigma, quality.",
    {{"method", "ekf|gyro-ekf|ellipsoid|smoother|batch|online", "estimator (default ekf)"},
     {"field-strength", "UT", "local field strength: gauge |Bc| = F (default: det W = 1)"},
     {"mag-time-offset", "S|auto", "magnetometer lag behind the IMU (default auto: estimated)"},
     {"t-start", "S", "first row's time to use"},
     {"t-end", "S", "last row's time to use"},
     {"kp-scale", "K", "scale of the attitude filter's gain"},
     {"sigma-m", "UT", "magnetometer noise sigma (default 0.837: 0.7 uT^2)"},
     {"keyframe-rate", "HZ", "smoother/batch keyframes (default 20)"},
     {"window", "S", "smoother window length (default 10)"},
     {"window-solve-every", "N", "keyframes between sliding-window solves (default 10)"},
     {"soft-iron-model", "auto|full|diagonal|scale", "batch, EKF output: parameters of W (default auto: the simplest the data support)"},
     {"threads", "N", "batch: Ceres threads (default 0: one per core)"},
     {"hand-back", "on|off", "online: window solves handed back to the EKF (default on)"},
     {"change-detection", "on|off", "online methods: re-open on a persistent change; batch: solve the surroundings at the log's end (default on)"},
     {"chi2-gate", "X|off", "EKF: skip readings whose NIS exceeds X, e.g. 16.3 (default off)"},
     {"random-walk", "W,V|off", "EKF: random walk of W (1/sqrt(s)) and V (uT/sqrt(s)); off: constant (default 1e-5,1e-4)"},
     {"sigma-inflation", "on|off", "scale sigma for correlated residuals (default on)"},
     {"reference-attitude", "hold", "batch: attitudes held at the log's reference"},
     {"columns", "t=NAME,gx=NAME,...", "which header holds each field (t gx gy gz ax ay az mx my mz ref_q*)"},
     {"time-unit", "s|ms|us|ns", "time unit (default: from the header, else s)"},
     {"gyro-unit", "rad/s|deg/s", "gyro unit (default: from the header, else rad/s)"},
     {"acc-unit", "m/s^2|g", "accelerometer unit (default: from the header, else m/s^2)"},
     {"mag-unit", "uT|nT|mG|G|T", "magnetometer unit (default: from the header, else uT)"},
     {"unit-check", "on|off", "refuse values that look like a unit mistake (default on)"},
     {"json", "OUT.json", "the result as JSON"},
     {"output", "ROWS.csv", "one row per input row: calibrated readings and statuses"},
     {"plot", "DIR", "plots (and their data) into DIR, created if missing"},
     {"stream", "on|off", "online methods: row by row, bounded memory (default off)"},
     {"export", "fusion=F.h,matlab=F.m,ardupilot=F.parm,px4=F.params", "the calibration in other tools' forms"},
     {"export-unusable", "on|off", "write the exports even for an unusable result, marked (default off)"},
     {"log-name", "NAME", "the log's name in the summary, JSON and plots (default: LOG.csv)"},
     {"joint", "on|off", "several logs of one device (LOG.csv LOG2.csv ...), one W, V: the batch over all"}}};

const CommandSpec kDistort{"distort", "IN.csv OUT.csv",
                           "Apply a soft/hard-iron distortion to a log's magnetometer (default: the paper's Table 2); "
                           "OUT.csv holds the canonical columns only.",
                           {{"W", "w11,w22,w33,w12,w13,w23", "soft iron"}, {"V", "vx,vy,vz", "hard iron, uT"}}};

const CommandSpec kSimulate{
    "simulate", "OUT.csv", "Write a seeded simulated log (truth attitude as the reference).",
    {{"motion", "figure8|phone_call|walking|shaking|static|vibration", "motion (default figure8)"},
     {"duration", "S", "length of the motion"},
     {"rest", "S", "static afterwards"},
     {"rest-before", "S", "static first"},
     {"attach-at", "S", "V = 0 until then: a magnet attached"},
     {"seed", "N", "random seed"},
     {"imu-rate", "HZ", "IMU rate"},
     {"mag-rate", "HZ", "magnetometer rate"},
     {"gyro-bias-dps", "X", "constant gyro bias on every axis, deg/s"}}};

const CommandSpec kReproduce{
    "reproduce", "", "The paper's experiments beside the paper's figures.",
    {{"experiment", "convenience|accuracy|stability|all", "which (default all)"},
     {"short", "on|off", "shorter runs (default off)"},
     {"data", "DIR", "real logs (default tests/data; skipped if absent)"},
     {"seed", "N", "random seed"}}};

// An output path whose directory exists and can be written: checked before
// the run, so that a long run does not end in "cannot write".
void check_writable(const std::string& path, const std::string& option) {
  namespace fs = std::filesystem;
  const fs::path p(path);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw std::invalid_argument(option + " " + path + ": directory " + dir.string() + " does not exist");
  }
  if (fs::is_directory(p, ec)) throw std::invalid_argument(option + " " + path + ": is a directory");
  if (access(dir.c_str(), W_OK) != 0) throw std::invalid_argument(option + " " + path + ": directory not writable");
}

void make_directory(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec || access(dir.c_str(), W_OK) != 0) {
    throw std::invalid_argument("--plot " + dir + ": cannot create or write the directory" +
                                (ec ? " (" + ec.message() + ")" : ""));
  }
}

// --export fusion=PATH,matlab=PATH,ardupilot=PATH,px4=PATH
std::vector<std::pair<ExportFormat, std::string>> parse_exports(const std::string& spec) {
  std::vector<std::pair<ExportFormat, std::string>> out;
  if (spec.empty()) return out;
  std::stringstream ss(spec);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos) throw UsageError("--export takes format=PATH pairs (got '" + item + "')");
    try {
      out.emplace_back(export_format_from_name(item.substr(0, eq)), item.substr(eq + 1));
    } catch (const std::invalid_argument& e) {
      throw UsageError(std::string("--export: ") + e.what());
    }
  }
  return out;
}

void write_exports(const std::vector<std::pair<ExportFormat, std::string>>& exports, const CalibrationResult& r) {
  for (const auto& [f, path] : exports) {
    std::ofstream out(path);
    if (!out) throw std::invalid_argument(path + ": cannot write");
    if (!r.usable) {  // forced (--export-unusable on): say so in the file itself
      const char* c = f == ExportFormat::kFusion ? "//" : f == ExportFormat::kMatlab ? "%" : "#";
      out << c << " NOT USABLE: " << r.message << "\n" << c
          << " These are the prior's parameters (W0, V0), not a calibration; do not load them onto a vehicle.\n";
    }
    write_export(out, r.W, r.V, r.field_strength, f);
  }
}

void write_output_csv(const std::string& path, const SensorLog& log, const CalibrationResult& r) {
  std::ofstream out(path);
  if (!out) throw std::invalid_argument(path + ": cannot write");
  write_rows_csv(out, log, r);
}

// --stream on: the online pipeline row by row from the reader, the per-row
// output written as it goes: memory does not grow with the log. The metrics
// are causal (each reading calibrated with the estimate at its row); the
// quality report and the time-offset search need the whole log.
int calibrate_stream(const std::string& path, const RunOptions& opt, const CsvLayout& layout,
                     const Args& a) {
  std::ifstream file;
  std::istream* in = &std::cin;
  if (path != "-") {
    file.open(path, std::ios::binary);
    if (!file) throw std::invalid_argument(path + ": cannot open file");
    if (file.peek() == 0x1f) throw std::invalid_argument(path + ": --stream reads plain CSV (gzip: zcat LOG | ironcal calibrate - --stream on ...)");
    in = &file;
  }
  CsvLogReader reader(*in, path, layout);
  // online: the window beside the EKF, run synchronously at each keyframe
  // (a file arrives faster than real time; the threaded worker is the
  // real-time arrangement of OnlineCalibrator).
  std::unique_ptr<smoother::SmootherWorker> worker;
  if (opt.method == Method::kOnline) {
    smoother::OnlineConfig oc;
    oc.calibrator = opt.config;
    oc.smoother = opt.smoother;
    oc.estimate_time_offset = opt.estimate_time_offset;
    oc.hand_back = opt.hand_back;
    oc.worker = smoother::WorkerMode::kSynchronous;
    worker = std::make_unique<smoother::SmootherWorker>(oc);
  }
  OnlineRun run(opt, worker.get());
  std::ofstream out;
  if (a.has("output")) {
    out.open(a.get("output"));
    if (!out) throw std::invalid_argument(a.get("output") + ": cannot write");
    out << "t,cal_mx,cal_my,cal_mz,status,imu_status\n";
  }
  const double t0 = a.has("t-start") ? a.number("t-start") : -INFINITY;
  const double t1 = a.has("t-end") ? a.number("t-end") : INFINITY;
  LogRow row;
  std::uint64_t rows = 0, rows_out = 0;
  // The unit check of the whole-log path, on the first rows (up to 20 000:
  // about a minute at 300 Hz), which are held back until it has passed.
  std::vector<LogRow> head;
  if (opt.unit_check) {
    SensorLog first;
    while (head.size() < 20000 && reader.next(&row)) {
      head.push_back(row);
      first.push_back(row.t, row.has_imu ? &row.gyr : nullptr, row.has_imu ? &row.acc : nullptr,
                      row.has_mag ? &row.mag : nullptr);
    }
    try {
      check_log(first, opt);
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument(path + ": " + e.what() +
                                  " (--time-unit, --gyro-unit, --acc-unit, --mag-unit; --unit-check off)");
    }
  }
  std::size_t next_head = 0;
  auto next_row = [&](LogRow* r) {
    if (next_head < head.size()) {
      *r = head[next_head++];
      return true;
    }
    return reader.next(r);
  };
  while (next_row(&row)) {
    ++rows;
    if (!(row.t >= t0 && row.t <= t1)) continue;
    const OnlineRun::Row o = run.add(row.t, row.has_imu ? &row.gyr : nullptr, row.has_imu ? &row.acc : nullptr,
                                     row.has_mag ? &row.mag : nullptr);
    if (out.is_open()) {
      out << format_number(row.t);
      for (int k = 0; k < 3; ++k) {
        out << ',';
        if (o.has_cal && std::isfinite(o.cal[k])) out << format_number(o.cal[k]);
      }
      out << ',' << (row.has_mag ? status_name(o.mag) : "no_mag") << ',' << (row.has_imu ? status_name(o.imu) : "no_imu")
          << '\n';
    }
    ++rows_out;
  }
  if (rows == 0) throw std::invalid_argument(path + ": no data rows");
  run.finish();
  const CalibrationResult r = run.streamed_result();
  std::cerr << "ironcal: streamed " << rows << " rows (" << rows_out << " in the time range"
            << (out.is_open() ? ", each written to the output)" : ")")
            << (reader.report().truncated_last_line ? "; truncated last line dropped" : "") << "\n";
  print_summary(r, a.get("log-name", path));
  if (a.has("json")) {
    std::ofstream js(a.get("json"));
    if (!js) throw std::invalid_argument(a.get("json") + ": cannot write");
    write_result_json(js, r, a.get("log-name", path));
  }
  return r.usable ? kExitOk : kExitUnusable;
}

int cmd_calibrate(int argc, char** argv) {
  const Args a = parse_args(kCalibrate, argc, argv, 2);
  const bool joint = a.on("joint", false);
  if (joint && a.pos.size() < 2) throw UsageError("--joint on needs two or more logs");
  if (!joint && a.pos.size() != 1) throw UsageError("calibrate needs exactly one LOG.csv (several of one device: --joint on)");
  RunOptions opt;
  try {
    opt.method = method_from_name(a.get("method", joint ? "batch" : "ekf"));
  } catch (const std::invalid_argument& e) {
    throw UsageError(std::string("--method: ") + e.what());
  }
  if (joint && opt.method != Method::kBatch) throw UsageError("--joint on is solved by --method batch");
  if (joint) {
    for (const char* k : {"t-start", "t-end", "reference-attitude", "stream"}) {
      if (a.has(k)) throw UsageError(std::string("--joint on takes whole logs: no --") + k);
    }
  }
  if (a.has("field-strength")) opt.config.ekf.field_strength = a.number("field-strength");
  // "auto" (RunOptions' default) estimates the offset; a number is held.
  if (a.get("mag-time-offset", "auto") != "auto") {
    opt.estimate_time_offset = false;
    opt.config.mag_time_offset = a.number("mag-time-offset");
  }
  // Every output is checked before the work, not after it.
  const std::vector<std::pair<ExportFormat, std::string>> exports = parse_exports(a.get("export"));
  for (const auto& e : exports) check_writable(e.second, "--export");
  for (const char* k : {"json", "output"}) {
    if (a.has(k)) check_writable(a.get(k), std::string("--") + k);
  }
  if (a.has("plot")) make_directory(a.get("plot"));
  opt.record_history = a.has("plot");
  opt.config.change.enabled = a.on("change-detection", true);
  opt.inflate_sigma = a.on("sigma-inflation", true);
  if (a.has("chi2-gate") && a.get("chi2-gate") != "off") opt.config.ekf.chi2_gate = a.number("chi2-gate");
  if (a.has("random-walk")) {
    if (a.get("random-walk") == "off") {
      opt.config.ekf.w_random_walk.reset();
      opt.config.ekf.V_random_walk.reset();
    } else {
      const std::vector<double> q = a.numbers("random-walk", 2);
      if (!(q[0] > 0.0 && q[1] > 0.0)) throw UsageError("--random-walk takes two positive numbers (W, V) or off");
      opt.config.ekf.w_random_walk = q[0];
      opt.config.ekf.V_random_walk = q[1];
    }
  }
  if (a.has("kp-scale")) opt.config.filter.kp_scale = a.number("kp-scale");
  if (a.has("sigma-m")) opt.config.ekf.sigma_m = a.number("sigma-m");
  CsvLayout layout;
  if (a.has("columns")) {
    std::stringstream ss(a.get("columns"));
    std::string item;
    while (std::getline(ss, item, ',')) {
      const auto eq = item.find('=');
      if (eq == std::string::npos) throw UsageError("--columns takes field=header pairs (got '" + item + "')");
      const std::string field = item.substr(0, eq);
      const std::vector<std::string>& known = csv_fields();
      if (std::find(known.begin(), known.end(), field) == known.end()) {
        const std::string near = nearest(field, known);
        throw UsageError("--columns: unknown field '" + field + "'" + (near.empty() ? "" : " (did you mean " + near + "?)") +
                         "; fields: t gx gy gz ax ay az mx my mz ref_qw ref_qx ref_qy ref_qz");
      }
      layout.columns[field] = item.substr(eq + 1);
    }
  }
  if (a.has("time-unit")) layout.time_unit = a.get("time-unit");
  if (a.has("gyro-unit")) layout.gyro_unit = a.get("gyro-unit");
  if (a.has("acc-unit")) layout.acc_unit = a.get("acc-unit");
  if (a.has("mag-unit")) layout.mag_unit = a.get("mag-unit");
  opt.unit_check = a.on("unit-check", true);
  if (a.has("hand-back") && opt.method != Method::kOnline) throw UsageError("--hand-back goes with --method online");
  opt.hand_back = a.on("hand-back", true);
  if (a.has("keyframe-rate")) opt.smoother.keyframe_rate = a.number("keyframe-rate");
  if (a.has("window")) opt.smoother.window_length = a.number("window");
  if (a.has("window-solve-every")) {
    if (opt.method != Method::kSmoother) throw UsageError("--window-solve-every goes with --method smoother");
    const double n = a.number("window-solve-every");
    if (!(n >= 1.0 && n <= 1e6 && n == std::floor(n))) throw UsageError("--window-solve-every: a whole number >= 1");
    opt.smoother.window_solve_every = static_cast<int>(n);
  }
  if (a.has("soft-iron-model")) {
    if (opt.method == Method::kSmoother || opt.method == Method::kEllipsoid) {
      throw UsageError("--soft-iron-model goes with --method batch, ekf, gyro-ekf or online");
    }
    try {
      // The batch's own model; its frontend EKF keeps the default (a model
      // forced on the screening EKF would bias what it lets through).
      const SoftIronModel m = soft_iron_model_from_name(a.get("soft-iron-model"));
      if (opt.method == Method::kBatch) {
        opt.smoother.soft_iron_model = m;
      } else {
        opt.config.ekf.soft_iron_model = m;
      }
    } catch (const std::invalid_argument& e) {
      throw UsageError(std::string("--soft-iron-model: ") + e.what());
    }
  }
  if (a.has("threads")) {
    const double n = a.number("threads");
    if (!(n >= 0.0 && n <= 1024.0 && n == std::floor(n))) throw UsageError("--threads: a whole number >= 0");
    opt.smoother.num_threads = static_cast<int>(n);
  }
  const bool export_unusable = a.on("export-unusable", false);
  if (a.on("stream", false)) {
    if (opt.method != Method::kEkf && opt.method != Method::kGyroEkf && opt.method != Method::kOnline) {
      throw UsageError("--stream on goes with the online methods (ekf, gyro-ekf, online)");
    }
    if (opt.estimate_time_offset) {
      throw UsageError("--stream on: the time-offset search needs the whole log; give --mag-time-offset S");
    }
    for (const char* k : {"plot", "export"}) {
      if (a.has(k)) throw UsageError(std::string("--stream on: --") + k + " needs the whole log");
    }
    return calibrate_stream(a.pos[0], opt, layout, a);
  }
  std::vector<SensorLog> logs;
  for (const std::string& path : a.pos) {
    CsvReadReport rep;
    logs.push_back(read_log_csv(path, &rep, layout));
    if (rep.truncated_last_line) std::cerr << "ironcal: warning: " << path << ": truncated last line dropped\n";
    if (rep.time_unit != "s" || rep.gyro_unit != "rad/s" || rep.acc_unit != "m/s^2" || rep.mag_unit != "uT") {
      std::cerr << "ironcal: " << (joint ? path + ": " : "") << "units read as time " << rep.time_unit << ", gyro "
                << rep.gyro_unit << ", accelerometer " << rep.acc_unit << ", magnetometer " << rep.mag_unit
                << " (converted to s, rad/s, m/s^2, uT)\n";
    }
  }
  const SensorLog& whole = logs[0];
  if (a.has("t-start")) opt.t_start = a.number("t-start");
  if (a.has("t-end")) opt.t_end = a.number("t-end");
  if (a.has("reference-attitude")) {
    if (opt.method != Method::kBatch || a.get("reference-attitude") != "hold") {
      throw UsageError("--reference-attitude hold goes with --method batch");
    }
    opt.hold_reference_attitude = true;
  }
  // Progress on long logs, on stderr: updated in place on a terminal, a line
  // per 10 % otherwise; the batch reports its iterations.
  std::size_t rows = 0;
  for (const SensorLog& l : logs) rows += l.size();
  if (rows > 200000 && opt.method != Method::kEllipsoid) {
    const bool tty = isatty(fileno(stderr));
    opt.progress = [tty, last = -1](double f) mutable {
      const int pct = static_cast<int>(100.0 * f);
      if (tty && pct != last) {
        std::fprintf(stderr, "\r  %s: %3d %%", "calibrating", pct);
      } else if (!tty && pct / 10 != last / 10) {
        std::fprintf(stderr, "  calibrating: %d %%\n", pct / 10 * 10);
      }
      last = pct;
    };
    opt.smoother.progress = opt.method == Method::kBatch;
  }
  Run run;
  try {
    run = joint ? calibrate_joint(logs, a.pos, opt) : calibrate(whole, opt);
  } catch (const UnitError& e) {
    if (joint) throw;
    throw std::invalid_argument(a.pos[0] + ": " + e.what() +
                                " (--time-unit, --gyro-unit, --acc-unit, --mag-unit; --unit-check off)");
  } catch (const std::invalid_argument& e) {
    if (joint) throw;  // names the log itself
    throw std::invalid_argument(a.pos[0] + ": " + e.what());
  }
  const CalibrationResult& r = run.result;
  const SensorLog& log = run.rows(whole);
  if (opt.progress) std::fprintf(stderr, isatty(fileno(stderr)) ? "\r  calibrating: 100 %%\n" : "  calibrating: done\n");
  std::string joint_name = "joint calibration of";
  for (const std::string& p : a.pos) joint_name += " " + p;
  const std::string name = a.get("log-name", joint ? joint_name : a.pos[0]);
  print_summary(r, name);
  if (a.has("json")) {
    std::ofstream out(a.get("json"));
    if (!out) throw std::invalid_argument(a.get("json") + ": cannot write");
    write_result_json(out, r, name);
  }
  if (a.has("output")) write_output_csv(a.get("output"), log, r);
  if (a.has("export")) {
    if (r.usable || export_unusable) {
      write_exports(exports, r);
    } else {
      std::cerr << "ironcal: export files not written: the calibration is not usable (" << r.message
                << "); --export-unusable on writes the prior's parameters, marked as such\n";
    }
  }
  if (a.has("plot")) {
    const std::string dir = a.get("plot");
    write_plot_data(dir, name, log, r);
    const char* py = std::getenv("IRONCAL_PYTHON");
    const std::string cmd = std::string(py ? py : "python3") + " -m ironcal.plot '" + dir + "'";
    std::cout.flush();
    if (std::system(cmd.c_str()) != 0) {
      std::cerr << "ironcal: plotting failed; the data are in " << dir << " (run: " << cmd
                << "; needs the ironcal Python package and matplotlib, see tools/setup.sh)\n";
      return kExitInput;
    }
  }
  return r.usable ? kExitOk : kExitUnusable;
}

int cmd_distort(int argc, char** argv) {
  const Args a = parse_args(kDistort, argc, argv, 2);
  if (a.pos.size() != 2) throw UsageError("distort needs IN.csv and OUT.csv");
  Mat3d W = paper_table2_W();
  Vec3d V = paper_table2_V();
  if (a.has("W")) {
    const auto w = a.numbers("W", 6);
    W = soft_iron_matrix(w.data());
  }
  if (a.has("V")) {
    const auto v = a.numbers("V", 3);
    V = Vec3d(v[0], v[1], v[2]);
  }
  SensorLog log = read_log_csv(a.pos[0]);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i]) log.mag[i] = W * log.mag[i] + V;
  }
  std::ofstream out(a.pos[1]);
  if (!out) throw std::invalid_argument(a.pos[1] + ": cannot write");
  write_log_csv(out, log);
  return kExitOk;
}

int cmd_reproduce(int argc, char** argv) {
  const Args a = parse_args(kReproduce, argc, argv, 2);
  if (!a.pos.empty()) throw UsageError("reproduce takes options only");
  ReproduceOptions o;
  o.experiment = a.get("experiment", "all");
  const std::vector<std::string> experiments = {"convenience", "accuracy", "stability", "all"};
  if (std::find(experiments.begin(), experiments.end(), o.experiment) == experiments.end()) {
    throw UsageError("--experiment: unknown experiment '" + o.experiment +
                     "' (expected convenience, accuracy, stability or all)");
  }
  o.short_mode = a.on("short", false);
  o.data_dir = a.get("data", "tests/data");
  if (a.has("seed")) o.seed = static_cast<unsigned>(a.number("seed"));
  reproduce(o, std::cout);
  return kExitOk;
}

int cmd_simulate(int argc, char** argv) {
  const Args a = parse_args(kSimulate, argc, argv, 2);
  if (a.pos.size() != 1) throw UsageError("simulate needs OUT.csv");
  SimConfig c;
  c.motion = motion_from_name(a.get("motion", "figure8"));
  if (a.has("duration")) c.duration = a.number("duration");
  if (a.has("rest")) c.rest_after = a.number("rest");
  if (a.has("rest-before")) c.rest_before = a.number("rest-before");
  if (a.has("attach-at")) c.attach_time = a.number("attach-at");  // no hard iron before
  if (a.has("seed")) c.seed = static_cast<std::uint32_t>(a.number("seed"));
  if (a.has("imu-rate")) c.imu_rate = a.number("imu-rate");
  if (a.has("mag-rate")) c.mag_rate = a.number("mag-rate");
  if (a.has("gyro-bias-dps")) c.gyro_bias = Vec3d::Constant(a.number("gyro-bias-dps") / kDegPerRad);
  std::ofstream out(a.pos[0]);
  if (!out) throw std::invalid_argument(a.pos[0] + ": cannot write");
  write_log_csv(out, to_sensor_log(simulate(c)));
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  const std::vector<CommandSpec> specs = {kCalibrate, kDistort, kSimulate, kReproduce};
  if (argc < 2) {
    std::cerr << overview(specs);
    return kExitUsage;
  }
  const std::string cmd = argv[1];
  try {
    if (cmd == "calibrate") return cmd_calibrate(argc, argv);
    if (cmd == "distort") return cmd_distort(argc, argv);
    if (cmd == "simulate") return cmd_simulate(argc, argv);
    if (cmd == "reproduce") return cmd_reproduce(argc, argv);
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
      std::cout << overview(specs);
      return kExitOk;
    }
    if (cmd == "--version" || cmd == "version") {
      std::cout << "ironcal " << IRONCAL_VERSION << "\n";
      return kExitOk;
    }
    std::vector<std::string> names;
    for (const CommandSpec& s : specs) names.push_back(s.name);
    const std::string near = nearest(cmd, names);
    throw UsageError("unknown command '" + cmd + "'" + (near.empty() ? "" : " (did you mean " + near + "?)"));
  } catch (const HelpRequested& h) {
    std::cout << h.text;
    return kExitOk;
  } catch (const UsageError& e) {
    std::cerr << "ironcal: " << e.what() << "\n(ironcal --help lists the commands)\n";
    return kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << "ironcal: " << e.what() << "\n";
    return kExitInput;
  }
}
