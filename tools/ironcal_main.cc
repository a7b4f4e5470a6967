// The `ironcal` command. Subcommands:
//   calibrate LOG.csv [--method ekf|gyro-ekf|ellipsoid] [--field-strength UT]
//             [--mag-time-offset S] [--t-start S] [--t-end S]
//             [--json OUT.json] [--output CALIBRATED.csv]
//   distort IN.csv OUT.csv [--W w11,w22,w33,w12,w13,w23] [--V vx,vy,vz]
//   simulate OUT.csv [--motion NAME] [--duration S] [--seed N] [--imu-rate HZ]
//             [--mag-rate HZ] [--gyro-bias-dps X]
// Exit codes: 0 success; 1 usage; 2 bad input; 3 calibration not usable.
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "ironcal/calibrate.h"
#include "ironcal/export.h"
#include "ironcal/json.h"
#include "ironcal/log_csv.h"
#include "ironcal/online_run.h"
#include "ironcal/pipeline.h"
#include "ironcal/result_fields.h"
#include "ironcal/rows_csv.h"
#include "ironcal/simulator.h"
#include "ironcal/smoother/smoother.h"
#include "reproduce.h"

namespace {

using namespace ironcal;

constexpr double kDeg = 57.29577951308232;

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

const char* kUsage =
    "usage:\n"
    "  ironcal calibrate LOG.csv [--method ekf|gyro-ekf|ellipsoid|smoother|batch] [--field-strength UT]\n"
    "                    [--mag-time-offset S|auto (default)] [--t-start S] [--t-end S]\n"
    "                    [--kp-scale K] [--sigma-m UT] [--keyframe-rate HZ] [--window S]\n"
    "                    [--change-detection on (default)|off]   (online methods: re-open on a persistent change)\n"
    "                    [--chi2-gate X|off (default)]   (EKF: skip readings whose NIS exceeds X, e.g. 16.3)\n"
    "                    [--sigma-inflation on (default)|off]   (scale sigma for correlated residuals)\n"
    "                    [--reference-attitude hold]   (batch: attitudes held at the log's reference)\n"
    "                    [--columns t=NAME,gx=NAME,...] [--time-unit s|ms|us|ns] [--gyro-unit rad/s|deg/s]\n"
    "                    [--acc-unit m/s^2|g] [--mag-unit uT|nT|mG|G|T] [--unit-check on|off]\n"
    "                    (LOG may be gzip-compressed; headers like 'Gyroscope X (deg/s)' are read as such)\n"
    "                    [--json OUT.json] [--output CALIBRATED.csv] [--plot DIR]\n"
    "                    [--stream on|off (default)]   (online methods, plain CSV or - for stdin: bounded memory)\n"
    "                    [--export fusion=F.h,matlab=F.m,ardupilot=F.parm,px4=F.params]\n"
    "                    [--export-unusable on|off (default)]   (write the exports even for an unusable result)\n"
    "  ironcal distort IN.csv OUT.csv [--W w11,w22,w33,w12,w13,w23] [--V vx,vy,vz]\n"
    "  ironcal simulate OUT.csv [--motion figure8|phone_call|walking|shaking|static|vibration]\n"
    "                    [--duration S] [--rest S (static afterwards)] [--rest-before S (static first)]\n"
    "                    [--attach-at S (V = 0 until then: a magnet attached)] [--seed N] [--imu-rate HZ] [--mag-rate HZ]\n"
    "                    [--gyro-bias-dps X]\n"
    "  ironcal reproduce [--experiment convenience|accuracy|stability|all] [--short on|off]\n"
    "                    [--data DIR (default tests/data; real logs, skipped if absent)] [--seed N]\n";

// --key value pairs after the positional arguments.
struct Args {
  std::vector<std::string> pos;
  std::map<std::string, std::string> opt;
  std::string get(const std::string& k, const std::string& def = "") const {
    auto it = opt.find(k);
    return it == opt.end() ? def : it->second;
  }
  bool has(const std::string& k) const { return opt.count(k) > 0; }
};

Args parse_args(int argc, char** argv, int first, const std::vector<std::string>& known) {
  Args a;
  for (int i = first; i < argc; ++i) {
    std::string s = argv[i];
    if (s.rfind("--", 0) == 0) {
      const std::string key = s.substr(2);
      bool ok = false;
      for (const auto& k : known) ok = ok || k == key;
      if (!ok) throw UsageError("unknown option --" + key);
      if (i + 1 >= argc) throw UsageError("option --" + key + " needs a value");
      a.opt[key] = argv[++i];
    } else {
      a.pos.push_back(s);
    }
  }
  return a;
}

double to_double(const std::string& key, const std::string& v) {
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(d)) {
    throw UsageError("--" + key + " needs a finite number (got '" + v + "')");
  }
  return d;
}

std::vector<double> to_list(const std::string& key, const std::string& v, std::size_t n) {
  std::vector<double> out;
  std::stringstream ss(v);
  std::string item;
  while (std::getline(ss, item, ',')) out.push_back(to_double(key, item));
  if (out.size() != n) {
    throw UsageError("--" + key + " needs " + std::to_string(n) + " comma-separated numbers");
  }
  return out;
}

void print_quality(const CalibrationResult& r) {
  const QualityReport& q = r.quality;
  if (q.n == 0) {
    std::cout << "  verdict: " << q.verdict << "\n";
    for (const auto& why : q.reasons) std::cout << "    - " << why << "\n";
    return;
  }
  std::cout << std::setprecision(2);
  std::cout << "  quality (" << q.n << " readings, final W and V):\n";
  std::cout << "    RMS residual " << q.rms_residual << " uT (" << q.rms_residual_pct << " % of the field); |Bc| std "
            << q.norm_std << " uT, 5-95 % " << q.norm_p05 << " .. " << q.norm_p95 << " uT\n";
  if (q.n_static > 0) {
    std::cout << "    dip " << q.dip_mean * kDeg << " deg, spread " << q.dip_std * kDeg << " deg (" << q.n_static
              << " quasi-static readings)\n";
  } else {
    std::cout << "    dip: no quasi-static readings (|a| within 2 % of g)\n";
  }
  std::cout << "    coverage " << 100.0 * q.coverage << " % of the sphere of directions; spread eigenvalues ["
            << std::setprecision(4) << q.direction_spread[0] << ", " << q.direction_spread[1] << ", "
            << q.direction_spread[2] << "]\n"
            << std::setprecision(2);
  if (q.heading_sigma_rms) {
    std::cout << "    predicted heading error (1-sigma, from the covariance) " << *q.heading_sigma_rms * kDeg
              << " deg RMS, " << *q.heading_sigma_max * kDeg << " deg worst\n";
  } else {
    const std::string why = r.fell_back_to_prior ? "the prior was kept"
                            : !r.cov_wV          ? "no covariance (method " + std::string(method_name(r.method)) + ")"
                                                 : "no readings with |a| within 5 % of g";
    std::cout << "    predicted heading error: not available, " << why << "\n";
  }
  std::cout << "  verdict: " << q.verdict << "\n";
  for (const auto& why : q.reasons) std::cout << "    - " << why << "\n";
  std::cout << std::setprecision(3);
}

void print_summary(const CalibrationResult& r, const std::string& name) {
  std::cout << std::fixed << std::setprecision(4);
  std::cout << "ironcal calibrate " << name << " --method " << method_name(r.method) << "\n";
  std::cout << "  W (soft iron) =";
  for (int i = 0; i < 3; ++i) {
    std::cout << (i ? "                 " : " ") << "[" << std::setw(8) << r.W(i, 0) << " "
              << std::setw(8) << r.W(i, 1) << " " << std::setw(8) << r.W(i, 2) << "]\n";
  }
  std::cout << std::setprecision(3);
  std::cout << "  V (hard iron) = [" << r.V[0] << ", " << r.V[1] << ", " << r.V[2] << "] uT";
  if (r.sigma_V) {
    std::cout << "  (1-sigma " << (*r.sigma_V)[0] << ", " << (*r.sigma_V)[1] << ", " << (*r.sigma_V)[2] << ")";
  }
  if (r.method != Method::kEllipsoid) {
    const bool estimated = !r.time_offset_scores.empty() || r.sigma_mag_time_offset.has_value();
    std::cout << "\n  magnetometer time offset " << r.mag_time_offset * 1000.0 << " ms"
              << (estimated ? " (estimated)" : " (given)");
  }
  if (r.gyro_bias) {
    std::cout << "\n  gyro bias [" << (*r.gyro_bias)[0] * 57.29578 << ", " << (*r.gyro_bias)[1] * 57.29578
              << ", " << (*r.gyro_bias)[2] * 57.29578 << "] deg/s";
  }
  if (r.sigma_V && r.residual_variance.batch_size > 0) {
    std::cout << "\n  residuals' long-run variance " << r.residual_variance.ratio << "x their variance (batches of "
              << r.residual_variance.batch_size << "); sigma ";
    if (r.sigma_inflation > 1.0) {
      std::cout << "scaled by " << r.sigma_inflation << " for their correlation";
    } else {
      std::cout << "not scaled";
    }
  }
  if (r.sigma_mag_time_offset) std::cout << "; time offset 1-sigma " << *r.sigma_mag_time_offset * 1000.0 << " ms";
  if (r.solver) {
    std::cout << "\n  solver: " << r.solver->keyframes << " keyframes, " << r.solver->iterations
              << " iterations, cost " << r.solver->initial_cost << " -> " << r.solver->final_cost << ", "
              << r.solver->time_s << " s" << (r.solver->converged ? "" : " (not converged)");
  }
  std::cout << "\n  field strength " << r.field_strength << " uT, gauge " << gauge_name(r.gauge) << "\n";
  std::cout << "  magnetometer samples used " << r.samples_used() << ", skipped " << r.samples_skipped();
  const char* reasons[] = {"skipped_repeated", "skipped_non_finite", "skipped_time_not_increasing",
                           "skipped_not_initialized", "gated_disturbance", "numerical_failure",
                           "skipped_implausible_field"};
  bool any = false;
  for (int k = 0; k < kNumUpdateStatus; ++k) {
    const auto s = static_cast<UpdateStatus>(k);
    for (const char* rn : reasons) {
      if (std::string(status_name(s)) == rn && r.mag_counts[s] > 0) {
        std::cout << (any ? ", " : " (") << r.mag_counts[s] << " " << rn;
        any = true;
      }
    }
  }
  std::cout << (any ? ")" : "") << "\n";
  if (!r.change_events.empty()) {
    std::cout << "  change detector:";
    for (const ChangeEvent& e : r.change_events) std::cout << " " << change_event_name(e.kind) << " at " << e.t << " s;";
    std::cout << "\n";
  }
  std::cout << "  RMS distance to the sphere: raw " << r.rms_before << " uT -> calibrated " << r.rms_after
            << " uT\n";
  if (r.world_rms_angle_after) {
    std::cout << "  world-frame field direction RMS (reference attitude): raw "
              << *r.world_rms_angle_raw * kDeg << " deg -> calibrated " << *r.world_rms_angle_after * kDeg
              << " deg\n";
  }
  print_quality(r);
}

// One row per input row: the reading calibrated as the method gave it at
// that row (online methods: causal) and with the final W, V, and statuses.
void write_output_csv(const std::string& path, const SensorLog& log, const CalibrationResult& r) {
  std::ofstream out(path);
  if (!out) throw std::invalid_argument(path + ": cannot write");
  write_rows_csv(out, log, r);
}

// The files `python3 -m ironcal.plot DIR` draws from: the result, and per
// magnetometer row the raw and calibrated reading, the gyro rate and (online
// methods) W, V and their σ at that row.
void write_plot_data(const std::string& dir, const std::string& log_name, const SensorLog& log,
                     const CalibrationResult& r) {
  {
    std::ofstream json(dir + "/result.json");
    if (!json) throw std::invalid_argument(dir + ": cannot write (does the directory exist?)");
    write_result_json(json, r, log_name);
  }
  std::ofstream out(dir + "/rows.csv");
  if (!out) throw std::invalid_argument(dir + "/rows.csv: cannot write");
  out << "t,mx,my,mz,cal_mx,cal_my,cal_mz,fin_mx,fin_my,fin_mz,gyro_norm,status";
  const char* const kW[6] = {"W11", "W22", "W33", "W12", "W13", "W23"};
  const char* const kV[3] = {"V_x", "V_y", "V_z"};
  if (r.history) {
    for (const char* w : kW) out << ',' << w << ",sigma_" << w;
    for (const char* v : kV) out << ',' << v << ",sigma_" << v;
  }
  out << '\n' << std::setprecision(9);
  const InverseModel final_model(r.W, r.V);
  double gyro_norm = NAN;
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_imu[i]) gyro_norm = log.gyr[i].norm();
    if (!log.has_mag[i] || !log.mag[i].allFinite()) continue;
    const Vec3d fin = final_model(log.mag[i]);
    out << log.t[i] << ',' << log.mag[i][0] << ',' << log.mag[i][1] << ',' << log.mag[i][2];
    for (int k = 0; k < 3; ++k) out << ',' << (r.has_cal[i] ? r.cal[i][k] : NAN);
    out << ',' << fin[0] << ',' << fin[1] << ',' << fin[2] << ',' << gyro_norm << ',' << status_name(r.mag_status[i]);
    if (r.history) {
      const auto& h = *r.history;
      for (int k = 0; k < 6; ++k) out << ',' << h.w[i][k] << ',' << h.sigma_w[i][k];
      for (int k = 0; k < 3; ++k) out << ',' << h.V[i][k] << ',' << h.sigma_V[i][k];
    }
    out << '\n';
  }
}

// --export fusion=PATH,matlab=PATH,ardupilot=PATH,px4=PATH
void write_exports(const std::string& spec, const CalibrationResult& r) {
  std::stringstream ss(spec);
  std::string item;
  while (std::getline(ss, item, ',')) {
    const auto eq = item.find('=');
    if (eq == std::string::npos) throw UsageError("--export takes format=PATH pairs (got '" + item + "')");
    ExportFormat f;
    try {
      f = export_format_from_name(item.substr(0, eq));
    } catch (const std::invalid_argument& e) {
      throw UsageError(std::string("--export: ") + e.what());
    }
    std::ofstream out(item.substr(eq + 1));
    if (!out) throw std::invalid_argument(item.substr(eq + 1) + ": cannot write");
    if (!r.usable) {  // forced (--export-unusable on): say so in the file itself
      const char* c = f == ExportFormat::kFusion ? "//" : f == ExportFormat::kMatlab ? "%" : "#";
      out << c << " NOT USABLE: " << r.message << "\n" << c
          << " These are the prior's parameters (W0, V0), not a calibration; do not load them onto a vehicle.\n";
    }
    write_export(out, r.W, r.V, r.field_strength, f);
  }
}

// --stream on: the online pipeline row by row from the reader, the per-row
// output written as it goes: memory does not grow with the log. The metrics
// are causal (each reading calibrated with the estimate at its row); the
// quality report and the time-offset search need the whole log.
int calibrate_stream(const std::string& path, const CalibrationOptions& opt, const CsvLayout& layout,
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
  OnlineRun run(opt);
  std::ofstream out;
  if (a.has("output")) {
    out.open(a.get("output"));
    if (!out) throw std::invalid_argument(a.get("output") + ": cannot write");
    out << "t,cal_mx,cal_my,cal_mz,status,imu_status\n";
  }
  const double t0 = a.has("t-start") ? to_double("t-start", a.get("t-start")) : -INFINITY;
  const double t1 = a.has("t-end") ? to_double("t-end", a.get("t-end")) : INFINITY;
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
  const CalibrationResult r = run.streamed_result();
  std::cerr << "ironcal: streamed " << rows << " rows (" << rows_out << " in the time range"
            << (out.is_open() ? ", each written to the output)" : ")")
            << (reader.report().truncated_last_line ? "; truncated last line dropped" : "") << "\n";
  print_summary(r, path);
  if (a.has("json")) {
    std::ofstream js(a.get("json"));
    if (!js) throw std::invalid_argument(a.get("json") + ": cannot write");
    write_result_json(js, r, path);
  }
  return r.usable ? 0 : 3;
}

int cmd_calibrate(int argc, char** argv) {
  const Args a = parse_args(argc, argv, 2,
                            {"method", "field-strength", "json", "output", "mag-time-offset", "t-start", "t-end",
                             "kp-scale", "sigma-m", "keyframe-rate", "window", "reference-attitude", "columns",
                             "time-unit", "gyro-unit", "acc-unit", "mag-unit", "unit-check", "export", "plot",
                             "change-detection", "chi2-gate", "stream", "sigma-inflation", "export-unusable"});
  if (a.pos.size() != 1) throw UsageError("calibrate needs exactly one LOG.csv");
  RunOptions opt;
  opt.method = method_from_name(a.get("method", "ekf"));
  if (a.has("field-strength")) opt.config.ekf.field_strength = to_double("field-strength", a.get("field-strength"));
  // "auto" (RunOptions' default) estimates the offset; a number is held.
  if (a.get("mag-time-offset", "auto") != "auto") {
    opt.estimate_time_offset = false;
    opt.config.mag_time_offset = to_double("mag-time-offset", a.get("mag-time-offset"));
  }
  if (a.has("export")) {  // fail on a bad format before the work, not after
    std::stringstream ss(a.get("export"));
    std::string item;
    while (std::getline(ss, item, ',')) {
      try {
        export_format_from_name(item.substr(0, item.find('=')));
      } catch (const std::invalid_argument& e) {
        throw UsageError(std::string("--export: ") + e.what());
      }
    }
  }
  opt.record_history = a.has("plot");
  const std::string cd = a.get("change-detection", "on");
  if (cd != "on" && cd != "off") throw UsageError("--change-detection takes on or off");
  opt.config.change.enabled = cd == "on";
  const std::string si = a.get("sigma-inflation", "on");
  if (si != "on" && si != "off") throw UsageError("--sigma-inflation takes on or off");
  opt.inflate_sigma = si == "on";
  if (a.has("chi2-gate") && a.get("chi2-gate") != "off") opt.config.ekf.chi2_gate = to_double("chi2-gate", a.get("chi2-gate"));
  if (a.has("kp-scale")) opt.config.filter.kp_scale = to_double("kp-scale", a.get("kp-scale"));
  if (a.has("sigma-m")) opt.config.ekf.sigma_m = to_double("sigma-m", a.get("sigma-m"));
  CsvLayout layout;
  if (a.has("columns")) {
    std::stringstream ss(a.get("columns"));
    std::string item;
    while (std::getline(ss, item, ',')) {
      const auto eq = item.find('=');
      if (eq == std::string::npos) throw UsageError("--columns takes field=header pairs (got '" + item + "')");
      layout.columns[item.substr(0, eq)] = item.substr(eq + 1);
    }
  }
  if (a.has("time-unit")) layout.time_unit = a.get("time-unit");
  if (a.has("gyro-unit")) layout.gyro_unit = a.get("gyro-unit");
  if (a.has("acc-unit")) layout.acc_unit = a.get("acc-unit");
  if (a.has("mag-unit")) layout.mag_unit = a.get("mag-unit");
  const std::string check = a.get("unit-check", "on");
  if (check != "on" && check != "off") throw UsageError("--unit-check takes on or off");
  opt.unit_check = check == "on";
  const std::string stream = a.get("stream", "off");
  if (stream != "on" && stream != "off") throw UsageError("--stream takes on or off");
  if (stream == "on") {
    if (opt.method != Method::kEkf && opt.method != Method::kGyroEkf) {
      throw UsageError("--stream on goes with the online methods (ekf, gyro-ekf)");
    }
    if (opt.estimate_time_offset) {
      throw UsageError("--stream on: the time-offset search needs the whole log; give --mag-time-offset S");
    }
    for (const char* k : {"plot", "export"}) {
      if (a.has(k)) throw UsageError(std::string("--stream on: --") + k + " needs the whole log");
    }
    return calibrate_stream(a.pos[0], opt, layout, a);
  }
  CsvReadReport rep;
  const SensorLog whole = read_log_csv(a.pos[0], &rep, layout);
  if (rep.truncated_last_line) std::cerr << "ironcal: warning: " << a.pos[0] << ": truncated last line dropped\n";
  if (rep.time_unit != "s" || rep.gyro_unit != "rad/s" || rep.acc_unit != "m/s^2" || rep.mag_unit != "uT") {
    std::cerr << "ironcal: units read as time " << rep.time_unit << ", gyro " << rep.gyro_unit << ", accelerometer "
              << rep.acc_unit << ", magnetometer " << rep.mag_unit << " (converted to s, rad/s, m/s^2, uT)\n";
  }
  if (a.has("t-start")) opt.t_start = to_double("t-start", a.get("t-start"));
  if (a.has("t-end")) opt.t_end = to_double("t-end", a.get("t-end"));
  if (a.has("keyframe-rate")) opt.smoother.keyframe_rate = to_double("keyframe-rate", a.get("keyframe-rate"));
  if (a.has("window")) opt.smoother.window_length = to_double("window", a.get("window"));
  if (a.has("reference-attitude")) {
    if (opt.method != Method::kBatch || a.get("reference-attitude") != "hold") {
      throw UsageError("--reference-attitude hold goes with --method batch");
    }
    opt.hold_reference_attitude = true;
  }
  // Progress on long logs, on stderr: updated in place on a terminal, a line
  // per 10 % otherwise; the batch reports its iterations.
  if (whole.size() > 200000 && opt.method != Method::kEllipsoid) {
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
    run = calibrate(whole, opt);
  } catch (const UnitError& e) {
    throw std::invalid_argument(a.pos[0] + ": " + e.what() +
                                " (--time-unit, --gyro-unit, --acc-unit, --mag-unit; --unit-check off)");
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(a.pos[0] + ": " + e.what());
  }
  const CalibrationResult& r = run.result;
  const SensorLog log = time_range(whole, opt.t_start, opt.t_end);
  if (opt.progress) std::fprintf(stderr, isatty(fileno(stderr)) ? "\r  calibrating: 100 %%\n" : "  calibrating: done\n");
  print_summary(r, a.pos[0]);
  if (a.has("json")) {
    std::ofstream out(a.get("json"));
    if (!out) throw std::invalid_argument(a.get("json") + ": cannot write");
    write_result_json(out, r, a.pos[0]);
  }
  if (a.has("output")) write_output_csv(a.get("output"), log, r);
  if (a.has("export")) {
    if (r.usable || a.get("export-unusable", "off") == "on") {
      write_exports(a.get("export"), r);
    } else {
      std::cerr << "ironcal: export files not written: the calibration is not usable (" << r.message
                << "); --export-unusable on writes the prior's parameters, marked as such\n";
    }
  }
  if (a.has("plot")) {
    const std::string dir = a.get("plot");
    write_plot_data(dir, a.pos[0], log, r);
    const char* py = std::getenv("IRONCAL_PYTHON");
    const std::string cmd = std::string(py ? py : "python3") + " -m ironcal.plot '" + dir + "'";
    std::cout.flush();
    if (std::system(cmd.c_str()) != 0) {
      std::cerr << "ironcal: plotting failed; the data are in " << dir << " (run: " << cmd
                << "; needs the ironcal Python package and matplotlib, see tools/setup.sh)\n";
      return 2;
    }
  }
  return r.usable ? 0 : 3;
}

int cmd_distort(int argc, char** argv) {
  const Args a = parse_args(argc, argv, 2, {"W", "V"});
  if (a.pos.size() != 2) throw UsageError("distort needs IN.csv and OUT.csv");
  Mat3d W = paper_table2_W();
  Vec3d V = paper_table2_V();
  if (a.has("W")) {
    const auto w = to_list("W", a.get("W"), 6);
    W = soft_iron_matrix(w.data());
  }
  if (a.has("V")) {
    const auto v = to_list("V", a.get("V"), 3);
    V = Vec3d(v[0], v[1], v[2]);
  }
  SensorLog log = read_log_csv(a.pos[0]);
  for (std::size_t i = 0; i < log.size(); ++i) {
    if (log.has_mag[i]) log.mag[i] = W * log.mag[i] + V;
  }
  std::ofstream out(a.pos[1]);
  if (!out) throw std::invalid_argument(a.pos[1] + ": cannot write");
  write_log_csv(out, log);
  return 0;
}

int cmd_reproduce(int argc, char** argv) {
  const Args a = parse_args(argc, argv, 2, {"experiment", "short", "data", "seed"});
  if (!a.pos.empty()) throw UsageError("reproduce takes options only");
  ReproduceOptions o;
  o.experiment = a.get("experiment", "all");
  const std::string s = a.get("short", "off");
  if (s != "on" && s != "off") throw UsageError("--short takes on or off");
  o.short_mode = s == "on";
  o.data_dir = a.get("data", "tests/data");
  if (a.has("seed")) o.seed = static_cast<unsigned>(to_double("seed", a.get("seed")));
  reproduce(o, std::cout);
  return 0;
}

int cmd_simulate(int argc, char** argv) {
  const Args a = parse_args(argc, argv, 2, {"motion", "duration", "rest", "rest-before", "attach-at", "seed", "imu-rate", "mag-rate",
                                             "gyro-bias-dps"});
  if (a.pos.size() != 1) throw UsageError("simulate needs OUT.csv");
  SimConfig c;
  c.motion = motion_from_name(a.get("motion", "figure8"));
  if (a.has("duration")) c.duration = to_double("duration", a.get("duration"));
  if (a.has("rest")) c.rest_after = to_double("rest", a.get("rest"));
  if (a.has("rest-before")) c.rest_before = to_double("rest-before", a.get("rest-before"));
  if (a.has("attach-at")) c.attach_time = to_double("attach-at", a.get("attach-at"));  // no hard iron before
  if (a.has("seed")) c.seed = static_cast<std::uint32_t>(to_double("seed", a.get("seed")));
  if (a.has("imu-rate")) c.imu_rate = to_double("imu-rate", a.get("imu-rate"));
  if (a.has("mag-rate")) c.mag_rate = to_double("mag-rate", a.get("mag-rate"));
  if (a.has("gyro-bias-dps")) c.gyro_bias = Vec3d::Constant(to_double("gyro-bias-dps", a.get("gyro-bias-dps")) / kDeg);
  std::ofstream out(a.pos[0]);
  if (!out) throw std::invalid_argument(a.pos[0] + ": cannot write");
  write_log_csv(out, to_sensor_log(simulate(c)));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::cerr << kUsage;
    return 1;
  }
  const std::string cmd = argv[1];
  try {
    if (cmd == "calibrate") return cmd_calibrate(argc, argv);
    if (cmd == "distort") return cmd_distort(argc, argv);
    if (cmd == "simulate") return cmd_simulate(argc, argv);
    if (cmd == "reproduce") return cmd_reproduce(argc, argv);
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
      std::cout << kUsage;
      return 0;
    }
    throw UsageError("unknown command '" + cmd + "'");
  } catch (const UsageError& e) {
    std::cerr << "ironcal: " << e.what() << "\n" << kUsage;
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "ironcal: " << e.what() << "\n";
    return 2;
  }
}
