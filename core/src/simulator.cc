#include "ironcal/simulator.h"

#include <cmath>
#include <random>
#include <stdexcept>

#include "ironcal/rotation.h"

namespace ironcal {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2.0 * kPi;

Eigen::Quaterniond ypr(double yaw, double pitch, double roll) {
  return (Eigen::AngleAxisd(yaw, Vec3d::UnitZ()) * Eigen::AngleAxisd(pitch, Vec3d::UnitY()) *
          Eigen::AngleAxisd(roll, Vec3d::UnitX()))
      .normalized();
}

// 0 → 1 smoothly (raised cosine) as t goes from 0 to 1.
double smoothstep(double t) {
  if (t <= 0.0) return 0.0;
  if (t >= 1.0) return 1.0;
  return 0.5 * (1.0 - std::cos(kPi * t));
}

// Position (m, ENU) of each motion; its second derivative is the linear acceleration.
Vec3d motion_position(Motion m, double t) {
  switch (m) {
    case Motion::kFigure8:
      return 0.2 * Vec3d(std::sin(kTwoPi * 0.2 * t), std::sin(kTwoPi * 0.4 * t), 0.0);
    case Motion::kPhoneCall: {
      const double s = 0.5 * (1.0 - std::cos(kTwoPi * t / 6.0));  // hand → ear → hand, 6 s
      return Vec3d(0.0, 0.1 * s, 0.45 * s);
    }
    case Motion::kWalking:
      // Bobbing at the 2 Hz step rate (±2 cm → ±3.2 m/s²) and lateral sway.
      return Vec3d(0.02 * std::sin(kTwoPi * 1.0 * t), 0.0, 0.02 * std::sin(kTwoPi * 2.0 * t));
    case Motion::kShaking:
      return Vec3d(0.03 * std::sin(kTwoPi * 3.0 * t), 0.02 * std::sin(kTwoPi * 2.5 * t + 1.0),
                   0.02 * std::sin(kTwoPi * 3.5 * t + 2.0));
    case Motion::kStatic:
      return Vec3d::Zero();
    case Motion::kVibration:
      return 5e-4 * Vec3d(std::sin(kTwoPi * 20.0 * t), std::sin(kTwoPi * 23.0 * t + 1.0),
                          std::sin(kTwoPi * 27.0 * t + 2.0));
  }
  return Vec3d::Zero();
}

}  // namespace

const char* motion_name(Motion m) {
  switch (m) {
    case Motion::kFigure8: return "figure8";
    case Motion::kPhoneCall: return "phone_call";
    case Motion::kWalking: return "walking";
    case Motion::kShaking: return "shaking";
    case Motion::kStatic: return "static";
    case Motion::kVibration: return "vibration";
  }
  return "unknown";
}

Motion motion_from_name(const std::string& name) {
  for (Motion m : {Motion::kFigure8, Motion::kPhoneCall, Motion::kWalking, Motion::kShaking,
                   Motion::kStatic, Motion::kVibration}) {
    if (name == motion_name(m)) return m;
  }
  throw std::invalid_argument("unknown motion '" + name +
                              "' (expected figure8, phone_call, walking, shaking, static or vibration)");
}

Mat3d paper_table2_W() {
  Mat3d W;
  W << 0.9880, -0.0373, 0.0009, -0.0373, 1.0344, -0.0154, 0.0009, -0.0154, 0.9800;
  return W;
}

Vec3d paper_table2_V() { return Vec3d(-8.3567, -11.7763, -70.5351); }

Eigen::Quaterniond motion_attitude(Motion m, double t_in, double t_stop) {
  const double t = std::min(t_in, t_stop);
  switch (m) {
    case Motion::kFigure8:
      // Incommensurate sweeps: roll through ±140°, pitch ±70°, yaw all round.
      return ypr(kTwoPi * 0.07 * t + 1.0 * std::sin(kTwoPi * 0.11 * t),
                 1.2 * std::sin(kTwoPi * 0.13 * t + 0.3), 2.4 * std::sin(kTwoPi * 0.17 * t + 0.5));
    case Motion::kPhoneCall: {
      // Screen in front of the face (pitched down 30°) to the ear (rolled 75°,
      // pitched up 20°) and back every 6 s, the head turning a little.
      const double s = 0.5 * (1.0 - std::cos(kTwoPi * t / 6.0));
      return ypr(0.3 * std::sin(kTwoPi * t / 11.0), -0.5 + 0.85 * s, 1.3 * s);
    }
    case Motion::kWalking: {
      // Heading: a 90° turn over 2 s every 10 s (alternating left and right).
      const double k = std::floor(t / 10.0);
      const double frac = smoothstep((t - 10.0 * k) / 2.0);
      const double turns = std::fmod(k, 2.0) == 0.0 ? frac : 1.0 - frac;
      const double yaw = 0.3 + 0.5 * kPi * turns;
      return ypr(yaw + 0.05 * std::sin(kTwoPi * 1.0 * t),
                 -0.6 + 0.08 * std::sin(kTwoPi * 2.0 * t), 0.1 * std::sin(kTwoPi * 1.0 * t + 0.4));
    }
    case Motion::kShaking:
      return ypr(0.4 + 0.6 * std::sin(kTwoPi * 1.7 * t), 0.4 * std::sin(kTwoPi * 2.3 * t + 1.0),
                 0.5 * std::sin(kTwoPi * 3.0 * t));
    case Motion::kStatic:
      return ypr(0.7, -0.2, 0.1);
    case Motion::kVibration:
      return ypr(0.7 + 0.004 * std::sin(kTwoPi * 13.0 * t), -0.2 + 0.003 * std::sin(kTwoPi * 17.0 * t + 1.0),
                 0.1 + 0.005 * std::sin(kTwoPi * 11.0 * t + 2.0));
  }
  return Eigen::Quaterniond::Identity();
}

Vec3d motion_linear_acceleration(Motion m, double t, double t_stop) {
  // Central second difference of the position; h = 1e-3 s keeps the error
  // (~h²·p''''/12) far below the accelerometer noise for these motions.
  // At rest the position holds, so the acceleration is zero.
  if (t > t_stop) return Vec3d::Zero();
  const double h = 1e-3;
  return (motion_position(m, t + h) - 2.0 * motion_position(m, t) + motion_position(m, t - h)) /
         (h * h);
}

void SimConfig::validate() const {
  auto req = [](bool ok, const std::string& what) {
    if (!ok) throw std::invalid_argument("SimConfig." + what);
  };
  req(std::isfinite(duration) && duration > 0.0, "duration must be > 0");
  req(std::isfinite(rest_after) && rest_after >= 0.0, "rest_after must be >= 0");
  req(std::isfinite(rest_before) && rest_before >= 0.0, "rest_before must be >= 0");
  req(std::isfinite(attach_time) && V_before_attach.allFinite(), "attach_time and V_before_attach must be finite");
  req(std::isfinite(imu_rate) && imu_rate > 0.0, "imu_rate must be > 0");
  req(std::isfinite(mag_rate) && mag_rate > 0.0, "mag_rate must be > 0");
  req(std::isfinite(mag_delay) && std::abs(mag_delay) < 1.0, "mag_delay must be within ±1 s");
  req((rest_before + duration + rest_after) * (imu_rate + mag_rate) < 5e8, "duration × rates is too large (> 5e8 samples)");
  req(std::isfinite(gyro_noise) && gyro_noise >= 0.0, "gyro_noise must be >= 0");
  req(gyro_bias.allFinite(), "gyro_bias must be finite");
  req(std::isfinite(gyro_bias_walk) && gyro_bias_walk >= 0.0, "gyro_bias_walk must be >= 0");
  req(std::isfinite(acc_noise) && acc_noise >= 0.0, "acc_noise must be >= 0");
  req(std::isfinite(sigma_m) && sigma_m >= 0.0, "sigma_m must be >= 0");
  req(W.allFinite() && (W - W.transpose()).norm() < 1e-12, "W must be finite and symmetric");
  req(V.allFinite(), "V must be finite");
  req(std::isfinite(field_strength) && field_strength > 0.0, "field_strength must be > 0");
  req(std::isfinite(dip) && std::abs(dip) < 0.5 * kPi, "dip must be within ±90°");
}

SimLog simulate(const SimConfig& c) {
  c.validate();
  std::mt19937_64 rng(c.seed);
  std::normal_distribution<double> N01(0.0, 1.0);
  auto noise3 = [&](double s) { return Vec3d(s * N01(rng), s * N01(rng), s * N01(rng)); };

  SimLog log;
  log.W = c.W;
  log.V = c.V;
  log.m_e = c.field_strength * Vec3d(0.0, std::cos(c.dip), -std::sin(c.dip));

  const double dt = 1.0 / c.imu_rate;
  const double T = c.rest_before + c.duration + c.rest_after;
  // Motion time: held at 0 through the rest before, at duration after.
  auto attitude = [&](double t) { return motion_attitude(c.motion, std::max(0.0, t - c.rest_before), c.duration); };
  const auto n_imu = static_cast<std::size_t>(std::floor(T * c.imu_rate)) + 1;
  log.t_imu.reserve(n_imu);
  const double gyro_sigma = c.gyro_noise * std::sqrt(c.imu_rate);
  Vec3d bias = c.gyro_bias;
  Eigen::Quaterniond q_prev = c.rest_before > 0.0 ? attitude(0.0) : motion_attitude(c.motion, -dt, c.duration);
  for (std::size_t k = 0; k < n_imu; ++k) {
    const double t = static_cast<double>(k) * dt;
    const Eigen::Quaterniond q = attitude(t);
    if (k > 0) bias += noise3(c.gyro_bias_walk * std::sqrt(dt));
    const Vec3d rate = quat_log(q_prev.conjugate() * q) / dt;  // mean over (t − dt, t]
    log.t_imu.push_back(t);
    log.q_es_imu.push_back(q);
    log.gyro_bias.push_back(bias);
    log.gyr.push_back(rate + bias + noise3(gyro_sigma));
    const Vec3d a_e = t < c.rest_before ? Vec3d::Zero()
                                        : motion_linear_acceleration(c.motion, t - c.rest_before, c.duration);
    const Vec3d f_e = a_e + kGravity * Vec3d::UnitZ();
    log.acc.push_back(q.conjugate() * f_e + noise3(c.acc_noise));
    q_prev = q;
  }
  const auto n_mag = static_cast<std::size_t>(std::floor(T * c.mag_rate)) + 1;
  for (std::size_t j = 0; j < n_mag; ++j) {
    const double t = static_cast<double>(j) / c.mag_rate;
    const Eigen::Quaterniond q = attitude(t - c.mag_delay);
    const Vec3d Bc = q.conjugate() * log.m_e;
    log.t_mag.push_back(t);
    log.q_es_mag.push_back(q);
    log.Bc.push_back(Bc);
    const Vec3d& V = c.attach_time >= 0.0 && t < c.attach_time ? c.V_before_attach : c.V;
    log.mag.push_back(c.W * Bc + V + noise3(c.sigma_m));
  }
  return log;
}

SensorLog to_sensor_log(const SimLog& sim) {
  SensorLog log;
  log.reserve(sim.t_imu.size() + sim.t_mag.size());
  std::size_t i = 0, j = 0;
  while (i < sim.t_imu.size() || j < sim.t_mag.size()) {
    const double ti = i < sim.t_imu.size() ? sim.t_imu[i] : INFINITY;
    const double tj = j < sim.t_mag.size() ? sim.t_mag[j] : INFINITY;
    // Stamps within 1 ns are one row (rates that divide evenly give equal stamps).
    if (std::abs(ti - tj) < 1e-9) {
      log.push_back(ti, &sim.gyr[i], &sim.acc[i], &sim.mag[j], &sim.q_es_imu[i]);
      ++i;
      ++j;
    } else if (ti < tj) {
      log.push_back(ti, &sim.gyr[i], &sim.acc[i], nullptr, &sim.q_es_imu[i]);
      ++i;
    } else {
      log.push_back(tj, nullptr, nullptr, &sim.mag[j], &sim.q_es_mag[j]);
      ++j;
    }
  }
  return log;
}

}  // namespace ironcal
