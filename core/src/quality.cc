#include "ironcal/quality.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "ironcal/residuals.h"

namespace ironcal {
namespace {

constexpr double kDegPerRad = 57.29577951308232;
constexpr int kCells = 100;

std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

// Centres of kCells near-equal-area cells: a Fibonacci sphere.
const std::vector<Vec3d>& cell_centres() {
  static const std::vector<Vec3d> c = [] {
    std::vector<Vec3d> out;
    const double golden = M_PI * (3.0 - std::sqrt(5.0));
    for (int i = 0; i < kCells; ++i) {
      const double z = 1.0 - (2.0 * i + 1.0) / kCells;
      const double r = std::sqrt(1.0 - z * z);
      out.emplace_back(r * std::cos(golden * i), r * std::sin(golden * i), z);
    }
    return out;
  }();
  return c;
}

const char* axis_name(int k) { return k == 0 ? "x" : (k == 1 ? "y" : "z"); }

}  // namespace

Mat3d DirectionScatter::covariance() const {
  if (!(sw_ > 0.0)) return Mat3d::Zero();
  const Vec3d mean = s1_ / sw_;
  return s2_ / sw_ - mean * mean.transpose();
}

Vec3d DirectionScatter::eigenvalues() const {
  return Eigen::SelfAdjointEigenSolver<Mat3d>(covariance(), Eigen::EigenvaluesOnly).eigenvalues().cwiseMax(0.0);
}

Vec3d DirectionScatter::least_spread_axis() const {
  return Eigen::SelfAdjointEigenSolver<Mat3d>(covariance()).eigenvectors().col(0);
}

QualityReport assess_quality(const std::vector<Vec3d>& Bc, const std::vector<Vec3d>& acc,
                             const std::vector<Vec3d>& gyr, double F,
                             const Mat3d& W, const std::optional<CovWV>& cov, const QualityThresholds& th) {
  QualityReport q;
  std::vector<double> norms;
  std::vector<Vec3d> dirs;
  // static_idx: quasi-static readings, where the accelerometer gives "up"
  // well enough for the dip; tilt_idx: |a| near g, enough for the heading
  // error (a tilt error of a few degrees hardly changes its variance).
  std::vector<std::size_t> static_idx, tilt_idx;
  for (std::size_t i = 0; i < Bc.size(); ++i) {
    const double n = Bc[i].norm();
    if (!std::isfinite(n) || n <= 0.0) continue;
    norms.push_back(n);
    dirs.push_back(Bc[i] / n);
    const double a = i < acc.size() ? acc[i].norm() : NAN;
    const double w = i < gyr.size() ? gyr[i].norm() : NAN;
    if (!std::isfinite(a)) continue;
    if (std::abs(a / kGravity - 1.0) < 0.05) tilt_idx.push_back(i);
    if (std::abs(a / kGravity - 1.0) < 0.02 && w < 0.1) static_idx.push_back(i);
  }
  q.n = norms.size();
  if (q.n == 0) {
    q.reasons.push_back("no calibrated readings to assess");
    return q;
  }
  const double nn = static_cast<double>(q.n);
  double sum = 0.0, sum2 = 0.0, res2 = 0.0;
  for (double n : norms) {
    sum += n;
    sum2 += n * n;
    res2 += (n - F) * (n - F);
  }
  const double mean = sum / nn;
  q.rms_residual = std::sqrt(res2 / nn);
  q.rms_residual_pct = F > 0.0 ? 100.0 * q.rms_residual / F : NAN;
  q.norm_std = std::sqrt(std::max(0.0, sum2 / nn - mean * mean));
  std::vector<double> sorted = norms;
  std::sort(sorted.begin(), sorted.end());
  q.norm_p05 = sorted[static_cast<std::size_t>(0.05 * (nn - 1))];
  q.norm_p95 = sorted[static_cast<std::size_t>(0.95 * (nn - 1))];

  // Coverage and the spread of directions.
  std::vector<char> hit(kCells, 0);
  DirectionScatter scatter;
  for (const Vec3d& d : dirs) {
    int best = 0;
    double best_dot = -2.0;
    const auto& c = cell_centres();
    for (int k = 0; k < kCells; ++k) {
      const double dot = c[k].dot(d);
      if (dot > best_dot) {
        best_dot = dot;
        best = k;
      }
    }
    hit[best] = 1;
    scatter.add(d);
  }
  q.coverage = static_cast<double>(std::count(hit.begin(), hit.end(), 1)) / kCells;
  q.direction_spread = scatter.eigenvalues();
  q.least_spread_axis = scatter.least_spread_axis();

  // Dip over the quasi-static readings.
  q.n_static = static_idx.size();
  if (!static_idx.empty()) {
    double ds = 0.0, ds2 = 0.0;
    for (std::size_t i : static_idx) {
      const Vec3d up = acc[i].normalized();
      const double dip = std::asin(std::clamp(-Bc[i].dot(up) / Bc[i].norm(), -1.0, 1.0));
      ds += dip;
      ds2 += dip * dip;
    }
    const double ns = static_cast<double>(q.n_static);
    q.dip_mean = ds / ns;
    q.dip_std = std::sqrt(std::max(0.0, ds2 / ns - q.dip_mean * q.dip_mean));
  }
  // Predicted heading error: δψ = e·δBc / |h|, e the horizontal unit vector
  // across the horizontal field h, δBc = J_Bc_wV·δ[w, V].
  if (cov && !tilt_idx.empty()) {
    const InverseModel model(W, Vec3d::Zero());  // its Jacobian in w, V does not depend on V
    double h2 = 0.0, hmax = 0.0;
    std::size_t nh = 0;
    for (std::size_t i : tilt_idx) {
      const Vec3d up = acc[i].normalized();
      const Vec3d h = Bc[i] - Bc[i].dot(up) * up;
      if (h.norm() < 1e-6 * Bc[i].norm()) continue;  // field vertical: heading undefined
      const Vec3d e = up.cross(h).normalized();
      const Eigen::Matrix<double, 1, 9> J = e.transpose() * model.jacobian_wV(Bc[i]) / h.norm();
      const double var = std::max(0.0, (J * (*cov) * J.transpose())(0, 0));
      h2 += var;
      hmax = std::max(hmax, std::sqrt(var));
      ++nh;
    }
    if (nh > 0) {
      q.heading_sigma_rms = std::sqrt(h2 / static_cast<double>(nh));
      q.heading_sigma_max = hmax;
    }
  }

  // Reasons the data cannot support a full calibration, with what to do.
  const Vec3d& ev = q.direction_spread;
  if (ev[2] < th.min_spread) {
    q.reasons.push_back("hardly any rotation (calibrated directions within " +
                        fmt("%.1f", std::sqrt(ev[2]) * kDegPerRad) +
                        " deg): W and V cannot be told apart; turn the device through many orientations");
  } else if (ev[0] < th.single_axis_ratio * ev[2]) {
    const Vec3d n = q.least_spread_axis;
    int k;
    n.cwiseAbs().maxCoeff(&k);
    std::string what, turn;
    if (std::abs(n[k]) > 0.9) {
      // Any axis across the one turned about helps: name both sensor axes.
      static const char* const kColumn[3] = {"W11, W12 and W13", "W12, W22 and W23", "W13, W23 and W33"};
      what = std::string("about the sensor's ") + axis_name(k) + " axis only: " + kColumn[k] +
             " (the column of W along it) cannot be told apart from V";
      turn = std::string(axis_name(k == 0 ? 1 : 0)) + " or " + axis_name(k == 2 ? 1 : 2);
    } else {
      what = "about one axis only ([" + fmt("%.2f", n[0]) + ", " + fmt("%.2f", n[1]) + ", " + fmt("%.2f", n[2]) +
             "] in the sensor frame): the column of W along it cannot be told apart from V";
      int least;
      n.cwiseAbs().minCoeff(&least);
      turn = axis_name(least);
    }
    q.reasons.push_back("rotation " + what + "; turn the device about its " + turn + " axis");
  } else if (q.coverage < th.coverage) {
    q.reasons.push_back("the readings cover " + fmt("%.0f", 100.0 * q.coverage) +
                        "% of the sphere of directions: W rests on few directions; turn the device further");
  }
  if (q.rms_residual_pct > th.residual_pct) {
    q.reasons.push_back("RMS residual " + fmt("%.1f", q.rms_residual_pct) +
                        "% of the field: constant W, V in a uniform field does not explain the data "
                        "(disturbances, a changing environment or a non-uniform field)");
  }
  if (q.heading_sigma_rms && *q.heading_sigma_rms * kDegPerRad > th.heading_deg) {
    q.reasons.push_back("predicted heading error " + fmt("%.1f", *q.heading_sigma_rms * kDegPerRad) +
                        " deg RMS (1-sigma) from the parameters' covariance");
  }
  if (q.n_static >= 10 && q.dip_std * kDegPerRad > th.dip_std_deg) {
    q.reasons.push_back("the dip angle varies by " + fmt("%.1f", q.dip_std * kDegPerRad) +
                        " deg (1-sigma) over the quasi-static readings");
  }
  return q;
}

}  // namespace ironcal
