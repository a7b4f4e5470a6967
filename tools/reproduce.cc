#include "reproduce.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <optional>
#include <stdexcept>
#include <vector>

#include <Eigen/LU>

#include "ironcal/calibrate.h"
#include "ironcal/log_csv.h"
#include "ironcal/metrics.h"
#include "ironcal/residuals.h"
#include "ironcal/simulator.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal {
namespace {

constexpr double kDegPerRad = 57.29577951308232;

struct Cal {
  Mat3d W;
  Vec3d V;
};

template <typename T>
std::string fmt(const char* f, T v) {
  char b[96];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

// RMS distance of the calibrated noisy readings to the sphere of radius F
// (the paper's eq. 19 on its own data).
double sphere_rms(const Cal& c, const std::vector<Vec3d>& Bp, double F) {
  return distance_stats(apply_calibration(c.W, c.V, Bp), F).rms;
}

// The calibration error alone: each noise-free reading W_T·Bc + V_T
// calibrated with c, against the true Bc.
struct TruthError {
  double rms_vector = 0.0;    // µT, RMS |Bc_est − Bc|
  double max_distance = 0.0;  // µT, max ||Bc_est| − F| (the paper's max error distance)
};
TruthError truth_error(const Cal& c, const SimLog& s, double F) {
  const InverseModel model(c.W, c.V);
  TruthError e;
  for (const Vec3d& Bc : s.Bc) {
    const Vec3d est = model(s.W * Bc + s.V);
    e.rms_vector += (est - Bc).squaredNorm();
    e.max_distance = std::max(e.max_distance, std::abs(est.norm() - F));
  }
  e.rms_vector = std::sqrt(e.rms_vector / static_cast<double>(s.Bc.size()));
  return e;
}

CalibrationOptions sim_options(Method m, double F) {
  CalibrationOptions o;
  o.method = m;
  o.config.ekf.field_strength = F;
  return o;
}

CalibrationResult run(const SensorLog& log, const CalibrationOptions& o) {
  if (o.method == Method::kBatch) {
    smoother::SmootherConfig sc;  // as the command: the offset is estimated only when asked
    sc.estimate_time_offset = o.estimate_time_offset;
    return smoother::calibrate_log_batch(log, o, sc).result;
  }
  return calibrate_log(log, o);
}

// "12.34" or "failed"/"prior" when the method gave no estimate of its own.
std::string cell(const CalibrationResult& r, double v, const char* f = "%8.2f") {
  if (!r.usable) return "  failed";
  return fmt(f, v) + (r.fell_back_to_prior ? "*" : " ");
}

void experiment_convenience(const ReproduceOptions& o, std::ostream& out) {
  const double F = 52.6;
  out << "\n== 1. Convenience: limited everyday motion, simulated (100 Hz, sigma_m^2 = 0.7 uT^2, Table 2 W and V, "
         "52.6 uT) ==\n";
  out << "RMS distance to the ideal sphere (uT) of the calibrated noisy readings | in brackets: RMS error of the\n"
         "calibration itself, |Bc_est - Bc_true| on noise-free readings (uT). Final estimate over the whole log.\n";
  out << "  motion       raw      ellipsoid            ekf                  batch smoother\n";
  const double duration = o.short_mode ? 20.0 : 40.0;
  for (Motion m : {Motion::kPhoneCall, Motion::kWalking, Motion::kShaking}) {
    SimConfig c;
    c.motion = m;
    c.duration = duration;
    c.seed = o.seed;
    const SimLog s = simulate(c);
    const SensorLog log = to_sensor_log(s);
    out << "  " << fmt("%-11s", motion_name(m)) << fmt("%7.2f", distance_stats(s.mag, F).rms);
    for (Method meth : {Method::kEllipsoid, Method::kEkf, Method::kBatch}) {
      const CalibrationResult r = run(log, sim_options(meth, F));
      const Cal cal{r.W, r.V};
      out << "  " << cell(r, sphere_rms(cal, s.mag, F)) << " ["
          << (r.usable ? fmt("%6.2f", truth_error(cal, s, F).rms_vector) : std::string("     -")) << "]";
    }
    out << "\n";
  }
  out << "  (" << duration << " s of each motion, seed " << o.seed << "; * = the prior was kept: do-no-harm)\n";
  out << "  paper (its own hardware and data): raw 71.12 uT -> 11.77 uT with its EKF; ellipsoid fitting fails.\n";
  out << "  why ours differ: the sphere distance of a good calibration is set by the sensor noise (sigma_m = 0.84 uT\n"
         "  per axis gives ~0.84 uT); the paper's 11.77 uT includes its real sensor's errors. The ellipsoid fit\n"
         "  fails here too: the few directions these motions visit leave some of its parameters undetermined\n"
         "  (failed: reported not usable), or it fits a wrong ellipsoid to them (a small sphere distance with a\n"
         "  large calibration error).\n";

  if (o.data_dir.empty()) return;
  out << "\nReal logs (tests/data, BROAD; field 44.3 uT): RMS distance to the sphere (uT) | [world-frame direction\n"
         "RMS, deg, with the optical reference attitude]\n";
  out << "  log                                   raw            ellipsoid            ekf                  batch\n";
  struct Piece {
    const char* file;
    double t0, t1;
  };
  const Piece pieces[] = {{"broad02_slow_rotation_35-85s.csv", -INFINITY, INFINITY},
                          {"broad11_slow_translation_40-70s.csv", -INFINITY, INFINITY},
                          {"broad34_attached_magnet_40-100s.csv", 46.0, 99.5}};
  for (const Piece& p : pieces) {
    const std::string path = o.data_dir + "/" + p.file;
    if (!std::ifstream(path)) {
      out << "  " << p.file << ": not found, skipped\n";
      continue;
    }
    const SensorLog log = read_log_csv(path).slice(p.t0, p.t1);
    out << "  " << fmt("%-36s", p.file);
    bool raw_done = false;
    for (Method meth : {Method::kEllipsoid, Method::kEkf, Method::kBatch}) {
      CalibrationOptions opt = sim_options(meth, 44.3);
      opt.estimate_time_offset = meth != Method::kEllipsoid;
      const CalibrationResult r = run(log, opt);
      if (!raw_done) {
        out << fmt("%6.2f", r.rms_before) << " [" << fmt("%5.1f", r.world_rms_angle_raw.value_or(NAN) * kDegPerRad) << "]";
        raw_done = true;
      }
      out << "  " << cell(r, r.rms_after) << " [" << fmt("%5.1f", r.world_rms_angle_after.value_or(NAN) * kDegPerRad)
          << "]";
    }
    out << "\n";
  }
  out << "  (trial 34 from 46 to 99.5 s, the magnet attached; * = the prior was kept. On trial 11 (translation,\n"
         "  little rotation) the ellipsoid fit fails outright; the online EKF keeps its prior (do-no-harm).)\n";
}

// The estimate of an online run at time T: the last row at or before T
// with a calibrated output (history recorded).
std::optional<Cal> estimate_at(const SensorLog& log, const CalibrationResult& r, double T) {
  std::optional<Cal> c;
  for (std::size_t i = 0; i < log.size() && log.t[i] <= T; ++i) {
    if (!r.has_cal[i] || !r.history) continue;
    const Vec6d& w = r.history->w[i];
    if (!w.allFinite()) continue;
    c = Cal{soft_iron_matrix(w.data()), r.history->V[i]};
  }
  return c;
}

void experiment_accuracy(const ReproduceOptions& o, std::ostream& out) {
  const double F = 52.6;
  const double bias_dps = 0.2;
  SimConfig c;
  c.motion = Motion::kFigure8;
  c.duration = 12.0;
  c.seed = o.seed;
  c.gyro_bias = Vec3d::Constant(bias_dps / kDegPerRad);
  const SimLog s = simulate(c);
  const SensorLog log = to_sensor_log(s);
  out << "\n== 2. Accuracy and speed: figure-8 handling, simulated (Table 2 W, V; gyro bias " << bias_dps
      << " deg/s per axis) ==\n";
  out << "After T s of data: max error distance ||Bc_est| - F| over the log's noise-free readings (uT) |\n"
         "[|V - V_true| uT, ||W - W_true||_F]. EKF and gyro-only EKF: the running estimate at T; batch: solved over\n"
         "the first T s.\n";
  out << "  T (s)   ekf                          gyro-only ekf                batch smoother\n";
  CalibrationOptions oe = sim_options(Method::kEkf, F);
  oe.record_history = true;
  CalibrationOptions og = sim_options(Method::kGyroEkf, F);
  og.record_history = true;
  const CalibrationResult re = calibrate_log(log, oe), rg = calibrate_log(log, og);
  auto show = [&](const std::optional<Cal>& cal) {
    if (!cal) return std::string("  (not initialised yet)       ");
    const TruthError e = truth_error(*cal, s, F);
    return fmt("%7.3f", e.max_distance) + " [" + fmt("%6.3f", (cal->V - s.V).norm()) + ", " +
           fmt("%6.4f", (cal->W - s.W).norm()) + "]     ";
  };
  for (double T : {1.0, 2.0, 5.0, 10.0}) {
    const SensorLog head = log.slice(-INFINITY, T);
    std::optional<Cal> batch;
    try {
      const CalibrationResult rb = run(head, sim_options(Method::kBatch, F));
      if (rb.usable && !rb.fell_back_to_prior) batch = Cal{rb.W, rb.V};
    } catch (const std::exception&) {
    }
    out << "  " << fmt("%5.0f", T) << "   " << show(estimate_at(log, re, T)) << show(estimate_at(log, rg, T))
        << show(batch) << "\n";
  }
  out << "  paper (its hardware): max error distance after 5 s 0.42 uT (ours) vs 0.98 uT (gyro-only).\n";
  out << "  filter-fed EKF at 5 s against the filter's gain kp_scale (ironcal's default 0.1, the paper's 1):\n   ";
  for (double kp : {0.0, 0.03, 0.1, 0.3, 1.0}) {
    CalibrationOptions ok = oe;
    ok.config.filter.kp_scale = kp;
    const std::optional<Cal> c5 = estimate_at(log, calibrate_log(log, ok), 5.0);
    out << (kp == 0.0 ? " kp " : ", kp ") << kp << ": " << (c5 ? fmt("%.2f", (c5->V - s.V).norm()) : std::string("-")) << " uT";
  }
  out << "  (|V - V_true|)\n";
  out << "  why the two EKFs agree here: both take dR from the rotation the gyro measured. The filter's\n"
         "  accelerometer corrections move its attitude estimate, not the sensor, so they stay out of dR\n"
         "  (MahonyState::q_gyro) and its gain does not change the EKF (the kp line above); what the filter adds\n"
         "  is the gyro bias it estimates at rest, and this log has no rest. The paper's 5 s gain of its\n"
         "  filter-fed EKF over the gyro-only one is not reproduced. The filter-fed EKF wins on drift\n"
         "  (experiment 3). The batch over the first T s also estimates the gyro bias, which a few seconds of\n"
         "  data do not determine: it trades bias against W and V until about 10 s.\n";
}

void experiment_stability(const ReproduceOptions& o, std::ostream& out) {
  const double F = 52.6;
  const double move = o.short_mode ? 20.0 : 60.0, rest = o.short_mode ? 60.0 : 600.0;
  out << "\n== 3. Stability: " << move << " s of figure-8 motion, then " << rest
      << " s static; added gyro bias on every axis ==\n";
  out << "Drift distance: the largest change over the rest of the calibration applied to one fixed noise-free\n"
         "reading, |cal_t(Bp) - cal_t0(Bp)| (uT), t0 = 2 s into the rest.\n";
  out << "  bias (deg/s)   filter-fed EKF   gyro-only EKF   paper filter-fed   paper gyro-only\n";
  std::vector<double> biases = {0.0, 0.1, 0.2, 0.3, 0.4, 0.5};
  if (o.short_mode) biases = {0.0, 0.5};
  for (double b : biases) {
    SimConfig c;
    c.motion = Motion::kFigure8;
    c.duration = move;
    c.rest_after = rest;
    c.seed = o.seed;
    c.gyro_bias = Vec3d::Constant(b / kDegPerRad);
    const SimLog s = simulate(c);
    const SensorLog log = to_sensor_log(s);
    const Vec3d Bp_fixed = s.W * s.Bc.back() + s.V;
    auto drift = [&](Method m) {
      CalibrationOptions opt = sim_options(m, F);
      opt.record_history = true;
      const CalibrationResult r = calibrate_log(log, opt);
      std::optional<Vec3d> first;
      double d = 0.0;
      for (std::size_t i = 0; i < log.size(); ++i) {
        if (log.t[i] < move + 2.0 || !r.has_cal[i] || !r.history->w[i].allFinite()) continue;
        const Vec3d out_i = InverseModel(soft_iron_matrix(r.history->w[i].data()), r.history->V[i])(Bp_fixed);
        if (!first) first = out_i;
        d = std::max(d, (out_i - *first).norm());
      }
      return d;
    };
    const char* paper_f = b == 0.0 ? "4.12" : (b == 0.1 ? "1.90" : (b == 0.5 ? "5.47" : "-"));
    const char* paper_g = b == 0.0 ? "11.10" : "-";
    out << "  " << fmt("%8.1f", b) << "      " << fmt("%10.3f", drift(Method::kEkf)) << "      "
        << fmt("%10.3f", drift(Method::kGyroEkf)) << "       " << fmt("%10s", paper_f) << "        "
        << fmt("%10s", paper_g) << "\n";
  }
  out << "  paper (its hardware): 10 static minutes 4.12 uT (ours) vs 11.10 uT (gyro-only); Table 3, added bias\n"
         "  0.1 to 0.5 deg/s: 1.90 to 5.47 uT (\"-\": a value of the paper not quoted here).\n";
  out << "  why ours differ: the paper's drift includes the noise of each reading (sigma_m = 0.84 uT per axis:\n"
         "  the largest change over 60 000 noisy readings is several uT); ours isolates the calibration's drift.\n"
         "  The filter-fed EKF drifts little because the filter's rest detector (it needs the accelerometer)\n"
         "  estimates the gyro bias, and dR is the gyro rotation less that bias; the gyro-only EKF's dR rotates with\n"
         "  the bias, and the EKF moves W, V to follow the readings it can no longer predict.\n";
}

}  // namespace

void reproduce(const ReproduceOptions& o, std::ostream& out) {
  const std::string& e = o.experiment;
  if (e != "all" && e != "convenience" && e != "accuracy" && e != "stability") {
    throw std::invalid_argument("unknown experiment '" + e + "' (expected convenience, accuracy, stability or all)");
  }
  out << "ironcal reproduce: Li, Cai, Zhao, Liu 2020 (J. Phys. Conf. Ser. 1627 012028), experiments 1-3"
      << (o.short_mode ? " (short mode)" : "") << "\n";
  if (e == "all" || e == "convenience") experiment_convenience(o, out);
  if (e == "all" || e == "accuracy") experiment_accuracy(o, out);
  if (e == "all" || e == "stability") experiment_stability(o, out);
}

}  // namespace ironcal
