#include "ironcal/metrics.h"

#include <cmath>
#include <stdexcept>

#include <Eigen/LU>

namespace ironcal {

double error_distance(const Vec3d& Bc, double field_strength) {
  return std::abs(Bc.norm() - field_strength);
}

DistanceStats distance_stats(const std::vector<Vec3d>& Bc, double field_strength) {
  DistanceStats s;
  s.n = Bc.size();
  if (s.n == 0) return s;
  double sum = 0.0, sum2 = 0.0;
  for (const auto& b : Bc) {
    const double d = error_distance(b, field_strength);
    sum += d;
    sum2 += d * d;
    s.max = std::max(s.max, d);
  }
  s.mean = sum / static_cast<double>(s.n);
  s.rms = std::sqrt(sum2 / static_cast<double>(s.n));
  return s;
}

WorldFieldStats world_field_stats(const std::vector<Vec3d>& Bc,
                                  const std::vector<Eigen::Quaterniond>& q_es) {
  if (Bc.size() != q_es.size()) {
    throw std::invalid_argument("world_field_stats: Bc and q_es differ in length");
  }
  WorldFieldStats s;
  s.n = Bc.size();
  if (s.n == 0) return s;
  std::vector<Vec3d> world(s.n);
  for (std::size_t i = 0; i < s.n; ++i) {
    world[i] = q_es[i] * Bc[i];
    s.mean_field += world[i];
  }
  s.mean_field /= static_cast<double>(s.n);
  const Vec3d dir = s.mean_field.normalized();
  double sum2 = 0.0;
  for (const auto& m : world) {
    const double a = std::atan2(m.cross(dir).norm(), m.dot(dir));
    sum2 += a * a;
  }
  s.rms_angle = std::sqrt(sum2 / static_cast<double>(s.n));
  s.dip = std::atan2(-s.mean_field.z(), s.mean_field.head<2>().norm());
  return s;
}

std::vector<Vec3d> apply_calibration(const Mat3d& W, const Vec3d& V, const std::vector<Vec3d>& Bp) {
  const Mat3d Winv = W.inverse();
  std::vector<Vec3d> out(Bp.size());
  for (std::size_t i = 0; i < Bp.size(); ++i) out[i] = Winv * (Bp[i] - V);
  return out;
}

}  // namespace ironcal
