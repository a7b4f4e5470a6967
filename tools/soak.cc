// Soak run: the Calibrator (filter + EKF) on a long simulated stream at
// 100 Hz, generated on the fly (the simulator's model: motion, gyro noise and
// bias, accelerometer, Table 2 W and V, σm² = 0.7 µT²), with checks every
// simulated second:
//   - no divergence: state and covariance finite;
//   - covariance symmetric (max |P − Pᵀ|) and positive definite (Cholesky);
//   - W and V within 3σ of the truth (counted; the fraction is reported);
//   - memory flat: resident set size at each report.
// Exit status 1 if the state diverged or P lost symmetry or definiteness.
//   ironcal_soak [--hours H (24)] [--motion figure8|walking|phone_call|shaking] [--report-hours R (1)]
//                [--random-walk W,V|off]  (the EKF's random walk of W (1/√s), V (µT/√s);
//                                          off: constant, the paper's model; default: EkfConfig's)
//                [--no-bias]    (no gyro bias)
//                [--gauge field_strength (default)|unit_determinant]
//                  (the truth's gauge: |Bc| = F, or det W = 1 with the truth scaled to det 1)
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <string>

#include <Eigen/Cholesky>

#include "ironcal/calibrator.h"
#include "ironcal/rotation.h"
#include "ironcal/simulator.h"

using namespace ironcal;

namespace {

double rss_mb() {
  std::ifstream f("/proc/self/statm");
  long pages = 0, resident = 0;
  f >> pages >> resident;
  return static_cast<double>(resident) * 4096.0 / (1024.0 * 1024.0);
}

}  // namespace

int main(int argc, char** argv) {
  double hours = 24.0, report_hours = 1.0;
  Motion motion = Motion::kFigure8;
  bool no_bias = false, unit_det = false;
  CalibratorConfig cfg;  // the EKF's random walk of W, V: EkfConfig's unless --random-walk
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--hours" && i + 1 < argc) {
      hours = std::atof(argv[++i]);
    } else if (a == "--report-hours" && i + 1 < argc) {
      report_hours = std::atof(argv[++i]);
    } else if (a == "--motion" && i + 1 < argc) {
      motion = motion_from_name(argv[++i]);
    } else if (a == "--random-walk" && i + 1 < argc) {
      const std::string v = argv[++i];
      double w = 0.0, V = 0.0;
      if (v == "off") {  // the paper's model
        cfg.ekf.w_random_walk.reset();
        cfg.ekf.V_random_walk.reset();
      } else if (std::sscanf(v.c_str(), "%lf,%lf", &w, &V) == 2 && w > 0.0 && V > 0.0) {
        cfg.ekf.w_random_walk = w;
        cfg.ekf.V_random_walk = V;
      } else {
        std::fprintf(stderr, "--random-walk takes W,V (two positive numbers) or off\n");
        return 2;
      }
    } else if (a == "--no-bias") {
      no_bias = true;
    } else if (a == "--gauge" && i + 1 < argc) {
      const std::string g = argv[++i];
      if (g != "field_strength" && g != "unit_determinant") {
        std::fprintf(stderr, "--gauge takes field_strength or unit_determinant\n");
        return 2;
      }
      unit_det = g == "unit_determinant";
    } else {
      std::fprintf(stderr, "usage: ironcal_soak [--hours H] [--motion NAME] [--report-hours R] [--random-walk W,V|off] [--no-bias] [--gauge G]\n");
      return 2;
    }
  }
  const SimConfig sim;  // noise levels, W, V, field of the simulator's defaults
  const double rate = 100.0, dt = 1.0 / rate;
  const auto steps = static_cast<long long>(hours * 3600.0 * rate);
  const long long report_every = std::max<long long>(1, static_cast<long long>(report_hours * 3600.0 * rate));
  if (!unit_det) cfg.ekf.field_strength = sim.field_strength;  // the truth's gauge
  Calibrator cal(cfg);
  const Vec3d m_e = sim.field_strength * Vec3d(0.0, std::cos(sim.dip), -std::sin(sim.dip));
  const Mat3d W_true = unit_det ? Mat3d(sim.W / std::cbrt(sim.W.determinant())) : sim.W;
  const Vec6d w_true = soft_iron_params(W_true);
  std::mt19937_64 rng(42);
  std::normal_distribution<double> N01(0.0, 1.0);
  auto noise3 = [&](double s) { return Vec3d(s * N01(rng), s * N01(rng), s * N01(rng)); };
  const double gyro_sigma = sim.gyro_noise * std::sqrt(rate);
  const Vec3d bias = no_bias ? Vec3d::Zero() : Vec3d(0.002, -0.001, 0.0015);  // rad/s, constant
  auto attitude = [&](double t) { return motion_attitude(motion, t); };

  long long checks = 0, within_3sigma = 0, V_within_3sigma = 0, asym = 0, not_pd = 0, diverged = 0;
  double max_asym = 0.0;
  const double rss0 = rss_mb();
  double rss_max = rss0;
  Eigen::Quaterniond q_prev = attitude(0.0);
  std::printf("soak: %.2f h at 100 Hz (%lld steps), motion %s, gyro bias [%.4f %.4f %.4f] rad/s%s%s\n", hours, steps,
              motion_name(motion), bias.x(), bias.y(), bias.z(), cfg.ekf.V_random_walk ? ", W/V random walk" : ", W/V constant",
              unit_det ? ", gauge det W = 1" : ", gauge |Bc| = F");
  std::printf("%8s %10s %10s %10s %10s %12s %12s %8s\n", "hours", "|dV| uT", "max dV/sd", "|dW|_F", "W scale-1",
              "P asym", "3sd frac", "RSS MB");
  for (long long k = 1; k <= steps; ++k) {
    const double t = static_cast<double>(k) * dt;
    const Eigen::Quaterniond q = attitude(t);
    const Vec3d omega = quat_log(q_prev.conjugate() * q) / dt;
    const Vec3d f_e = motion_linear_acceleration(motion, t) + kGravity * Vec3d::UnitZ();
    cal.update_imu(t, omega + bias + noise3(gyro_sigma), q.conjugate() * f_e + noise3(sim.acc_noise));
    const Vec3d Bc = q.conjugate() * m_e;
    cal.update_mag(t, sim.W * Bc + sim.V + noise3(sim.sigma_m));
    q_prev = q;
    if (k % 100 != 0 || !cal.ekf().initialized() || cal.ekf().state().in_init_window) continue;
    const EkfState& s = cal.ekf().state();
    if (!s.x.allFinite() || !s.P.allFinite()) {
      ++diverged;
      continue;
    }
    ++checks;
    const double a = (s.P - s.P.transpose()).cwiseAbs().maxCoeff();
    max_asym = std::max(max_asym, a);
    if (a > 1e-9 * s.P.cwiseAbs().maxCoeff()) ++asym;
    if (Eigen::LLT<StateCov>(s.P).info() != Eigen::Success) ++not_pd;
    const GaugedEstimate g = cal.ekf().estimate();
    bool ok = true;
    for (int i = 0; i < 6; ++i) ok = ok && std::abs(g.x[kIdxW + i] - w_true[i]) <= 3.0 * std::sqrt(g.P(kIdxW + i, kIdxW + i));
    bool ok_V = true;
    for (int i = 0; i < 3; ++i) ok_V = ok_V && std::abs(g.x[kIdxV + i] - sim.V[i]) <= 3.0 * std::sqrt(g.P(kIdxV + i, kIdxV + i));
    within_3sigma += ok && ok_V;
    V_within_3sigma += ok_V;
    if (k % report_every == 0 || k == steps - steps % 100) {
      double worst = 0.0;
      for (int i = 0; i < 3; ++i) {
        worst = std::max(worst, std::abs(g.x[kIdxV + i] - sim.V[i]) / std::sqrt(g.P(kIdxV + i, kIdxV + i)));
      }
      const double rss = rss_mb();
      rss_max = std::max(rss_max, rss);
      const Mat3d W = soft_iron_matrix(g.x.data() + kIdxW);
      std::printf("%8.2f %10.4f %10.2f %10.5f %10.5f %12.2e %12.3f %8.1f\n", t / 3600.0,
                  (g.x.segment<3>(kIdxV) - sim.V).norm(), worst, (W - W_true).norm(),
                  std::cbrt(W.determinant() / W_true.determinant()) - 1.0, max_asym, static_cast<double>(within_3sigma) / static_cast<double>(checks), rss);
      std::fflush(stdout);
    }
  }
  std::printf("soak: %lld checks; diverged %lld, P not symmetric %lld (max |P - P^T| %.2e), not positive definite %lld; "
              "W and V within 3 sigma of truth in %.1f %% of checks (V alone: %.1f %%); RSS %.1f MB at start, %.1f MB max; "
              "change detector: %llu re-opened, %llu rolled back\n",
              checks, diverged, asym, max_asym, not_pd,
              checks ? 100.0 * static_cast<double>(within_3sigma) / static_cast<double>(checks) : 0.0,
              checks ? 100.0 * static_cast<double>(V_within_3sigma) / static_cast<double>(checks) : 0.0, rss0, rss_max,
              static_cast<unsigned long long>(cal.changes(ChangeEvent::Kind::kReopened)),
              static_cast<unsigned long long>(cal.changes(ChangeEvent::Kind::kRolledBack)));
  return diverged || asym || not_pd || checks == 0 ? 1 : 0;
}
