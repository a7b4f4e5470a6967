#include "ironcal/metrics.h"
#include "ironcal/residuals.h"

#include <algorithm>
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

VarianceRatio long_run_variance_ratio(const std::vector<double>& residuals) {
  VarianceRatio out;
  if (residuals.size() < 400) return out;
  std::vector<double> sorted = residuals;
  auto median = [](std::vector<double>& v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double med = median(sorted);
  for (auto& x : sorted) x = std::abs(x - med);
  const double robust_sigma = 1.4826 * median(sorted);
  std::vector<double> e;
  e.reserve(residuals.size());
  for (double x : residuals) {
    // All but a few alike (quantised readings): nothing to call an outlier by.
    if (std::isfinite(x) && (robust_sigma == 0.0 || std::abs(x - med) <= 5.0 * robust_sigma)) e.push_back(x);
  }
  out.outliers = residuals.size() - e.size();
  out.n = e.size();
  const std::size_t b = static_cast<std::size_t>(std::sqrt(static_cast<double>(e.size())));
  const std::size_t batches = b > 0 ? e.size() / b : 0;
  if (batches < 20) return out;
  out.batch_size = b;
  const std::size_t used = batches * b;  // the incomplete last batch is left out
  double mean = 0.0;
  for (std::size_t i = 0; i < used; ++i) mean += e[i];
  mean /= static_cast<double>(used);
  double var = 0.0, var_batch = 0.0;
  for (std::size_t i = 0; i < used; ++i) var += (e[i] - mean) * (e[i] - mean);
  var /= static_cast<double>(used - 1);
  for (std::size_t k = 0; k < batches; ++k) {
    double m = 0.0;
    for (std::size_t i = k * b; i < (k + 1) * b; ++i) m += e[i];
    m = m / static_cast<double>(b) - mean;
    var_batch += m * m;
  }
  var_batch /= static_cast<double>(batches - 1);
  if (var > 0.0) out.ratio = static_cast<double>(b) * var_batch / var;
  return out;
}

std::vector<Vec3d> apply_calibration(const Mat3d& W, const Vec3d& V, const std::vector<Vec3d>& Bp) {
  const InverseModel model(W, V);
  std::vector<Vec3d> out(Bp.size());
  for (std::size_t i = 0; i < Bp.size(); ++i) out[i] = model(Bp[i]);
  return out;
}

}  // namespace ironcal
