#include "summary.h"

#include <iomanip>
#include <iostream>

namespace ironcal::cli {
namespace {

constexpr double kDegPerRad = 57.29577951308232;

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
    std::cout << "    dip " << q.dip_mean * kDegPerRad << " deg, spread " << q.dip_std * kDegPerRad << " deg (" << q.n_static
              << " quasi-static readings)\n";
  } else {
    std::cout << "    dip: no quasi-static readings (|a| within 2 % of g)\n";
  }
  std::cout << "    coverage " << 100.0 * q.coverage << " % of the sphere of directions; spread eigenvalues ["
            << std::setprecision(4) << q.direction_spread[0] << ", " << q.direction_spread[1] << ", "
            << q.direction_spread[2] << "]\n"
            << std::setprecision(2);
  if (q.heading_sigma_rms) {
    std::cout << "    predicted heading error (1-sigma, from the covariance) " << *q.heading_sigma_rms * kDegPerRad
              << " deg RMS, " << *q.heading_sigma_max * kDegPerRad << " deg worst\n";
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

}  // namespace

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
    std::cout << "\n  magnetometer time offset " << r.mag_time_offset * 1000.0 << " ms"
              << (r.mag_time_offset_given       ? " (given)"
                  : r.mag_time_offset_estimated ? " (estimated)"
                                                : " (not estimated: the data determined no calibration; the default)");
  }
  if (r.soft_iron_model != "full") {
    std::cout << "\n  soft-iron model: " << r.soft_iron_model
              << (r.soft_iron_model == "scale" ? " (W = s*I)" : " (diagonal W)")
              << (r.chi2_anisotropy ? ": the data do not support more parameters" : ": as asked");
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
  for (const CalibrationResult::LogPart& p : r.joint_logs) {
    std::cout << "\n  log " << p.name << ": " << p.rows << " rows, " << p.keyframes << " keyframes, field "
              << p.earth_field.norm() << " uT, RMS residual " << p.rms_after << " uT, time offset "
              << p.mag_time_offset * 1000.0 << " ms, gyro bias [" << p.gyro_bias[0] * 57.29578 << ", "
              << p.gyro_bias[1] * 57.29578 << ", " << p.gyro_bias[2] * 57.29578 << "] deg/s";
  }
  if (r.hand_backs) {
    const auto& h = *r.hand_backs;
    std::cout << "\n  window beside the EKF: " << h.keyframes << " keyframes (" << h.waiting
              << " before the EKF knew V to 2 uT";
    if (h.dropped) std::cout << ", " << h.dropped << " dropped: worker behind";
    std::cout << "), " << h.solves << " solves (" << h.warming << " while the window filled), " << h.applied
              << " handed back";
    if (h.refused) std::cout << ", " << h.refused << " refused (fit worse than the EKF's)";
    if (h.failed) std::cout << ", " << h.failed << " without covariance";
    if (h.stale) std::cout << ", " << h.stale << " from before a change";
    if (h.rejected) std::cout << ", " << h.rejected << " rejected by the EKF";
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
              << *r.world_rms_angle_raw * kDegPerRad << " deg -> calibrated " << *r.world_rms_angle_after * kDegPerRad
              << " deg\n";
  }
  print_quality(r);
}

}  // namespace ironcal::cli
