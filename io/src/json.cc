#include "ironcal/json.h"

#include "ironcal/export.h"

#include <cmath>
#include <iomanip>
#include <sstream>

namespace ironcal {
namespace {

std::string num(double v) {
  if (!std::isfinite(v)) return "null";  // JSON has no NaN/Inf
  std::ostringstream s;
  s << std::setprecision(10) << v;
  return s.str();
}

std::string str(const std::string& v) {
  std::string o = "\"";
  for (char c : v) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      o += ' ';
    } else {
      o += c;
    }
  }
  return o + "\"";
}

template <typename M>
std::string matrix(const M& m) {
  std::string o = "[";
  for (int i = 0; i < m.rows(); ++i) {
    o += i ? ", [" : "[";
    for (int j = 0; j < m.cols(); ++j) o += (j ? ", " : "") + num(m(i, j));
    o += "]";
  }
  return o + "]";
}

std::string vec(const Vec3d& v) { return "[" + num(v[0]) + ", " + num(v[1]) + ", " + num(v[2]) + "]"; }

std::string counts(const StatusCounts& c) {
  std::string o = "{";
  bool first = true;
  for (int k = 0; k < kNumUpdateStatus; ++k) {
    const auto s = static_cast<UpdateStatus>(k);
    if (s == UpdateStatus::kAbsent || c[s] == 0) continue;
    o += (first ? "" : ", ") + str(status_name(s)) + ": " + std::to_string(c[s]);
    first = false;
  }
  return o + "}";
}

}  // namespace

void write_result_json(std::ostream& out, const CalibrationResult& r, const std::string& log_name) {
  constexpr double kDeg = 57.29577951308232;
  out << "{\n";
  out << "  \"log\": " << str(log_name) << ",\n";
  out << "  \"method\": " << str(method_name(r.method)) << ",\n";
  out << "  \"usable\": " << (r.usable ? "true" : "false") << ",\n";
  out << "  \"message\": " << str(r.message) << ",\n";
  out << "  \"W\": " << matrix(r.W) << ",\n";
  out << "  \"V\": " << vec(r.V) << ",\n";
  out << "  \"field_strength\": " << num(r.field_strength) << ",\n";
  out << "  \"gauge\": " << str(gauge_name(r.gauge)) << ",\n";
  out << "  \"sigma_W\": " << (r.sigma_W ? matrix(*r.sigma_W) : "null") << ",\n";
  out << "  \"sigma_V\": " << (r.sigma_V ? vec(*r.sigma_V) : "null") << ",\n";
  out << "  \"sigma_inflation\": " << num(r.sigma_inflation) << ",\n";
  out << "  \"residual_variance_ratio\": " << num(r.residual_variance.ratio) << ",\n";
  out << "  \"residual_batch_size\": " << r.residual_variance.batch_size << ",\n";
  out << "  \"covariance\": " << (r.covariance ? matrix(*r.covariance) : "null") << ",\n";
  out << "  \"covariance_order\": [\"Bc_x\", \"Bc_y\", \"Bc_z\", \"W11\", \"W22\", \"W33\", \"W12\", "
         "\"W13\", \"W23\", \"V_x\", \"V_y\", \"V_z\"],\n";
  out << "  \"undetermined\": [";
  for (std::size_t i = 0; i < r.undetermined.size(); ++i) out << (i ? ", " : "") << str(r.undetermined[i]);
  out << "],\n";
  out << "  \"fell_back_to_prior\": " << (r.fell_back_to_prior ? "true" : "false") << ",\n";
  out << "  \"rejected_W\": " << (r.rejected_W ? matrix(*r.rejected_W) : "null") << ",\n";
  out << "  \"rejected_V\": " << (r.rejected_V ? vec(*r.rejected_V) : "null") << ",\n";
  out << "  \"rms_prior\": " << num(r.rms_prior) << ",\n";
  out << "  \"samples_used\": " << r.samples_used() << ",\n";
  out << "  \"samples_skipped\": " << r.samples_skipped() << ",\n";
  out << "  \"change_events\": [";
  for (std::size_t i = 0; i < r.change_events.size(); ++i) {
    out << (i ? ", " : "") << "{\"t\": " << num(r.change_events[i].t) << ", \"kind\": "
        << str(change_event_name(r.change_events[i].kind)) << "}";
  }
  out << "],\n";
  out << "  \"mag_status_counts\": " << counts(r.mag_counts) << ",\n";
  out << "  \"imu_status_counts\": " << counts(r.imu_counts) << ",\n";
  out << "  \"mag_time_offset\": " << num(r.mag_time_offset) << ",\n";
  out << "  \"mag_time_offset_estimated\": " << (r.time_offset_scores.empty() ? "false" : "true") << ",\n";
  out << "  \"sigma_mag_time_offset\": "
      << (r.sigma_mag_time_offset ? num(*r.sigma_mag_time_offset) : "null") << ",\n";
  out << "  \"gyro_bias\": " << (r.gyro_bias ? vec(*r.gyro_bias) : "null") << ",\n";
  out << "  \"sigma_gyro_bias\": " << (r.sigma_gyro_bias ? vec(*r.sigma_gyro_bias) : "null") << ",\n";
  if (r.solver) {
    const auto& s = *r.solver;
    out << "  \"solver\": {\"iterations\": " << s.iterations << ", \"initial_cost\": " << num(s.initial_cost)
        << ", \"final_cost\": " << num(s.final_cost) << ", \"time_s\": " << num(s.time_s)
        << ", \"converged\": " << (s.converged ? "true" : "false") << ", \"keyframes\": " << s.keyframes
        << ", \"message\": " << str(s.message) << "},\n";
  } else {
    out << "  \"solver\": null,\n";
  }
  out << "  \"judged_from_s\": " << (std::isfinite(r.t_judged_from) ? num(r.t_judged_from) : "null") << ",\n";
  out << "  \"rms_before\": " << num(r.rms_before) << ",\n";
  out << "  \"rms_after\": " << num(r.rms_after) << ",\n";
  out << "  \"world_rms_angle_deg_raw\": "
      << (r.world_rms_angle_raw ? num(*r.world_rms_angle_raw * kDeg) : "null") << ",\n";
  out << "  \"world_rms_angle_deg_after\": "
      << (r.world_rms_angle_after ? num(*r.world_rms_angle_after * kDeg) : "null") << ",\n";
  const QualityReport& q = r.quality;
  auto opt_deg = [&](const std::optional<double>& v) { return v ? num(*v * kDeg) : std::string("null"); };
  out << "  \"quality\": {\n";
  out << "    \"verdict\": " << str(q.verdict) << ",\n";
  out << "    \"reasons\": [";
  for (std::size_t i = 0; i < q.reasons.size(); ++i) out << (i ? ", " : "") << str(q.reasons[i]);
  out << "],\n";
  out << "    \"readings\": " << q.n << ",\n";
  out << "    \"rms_residual\": " << num(q.rms_residual) << ",\n";
  out << "    \"rms_residual_pct\": " << num(q.rms_residual_pct) << ",\n";
  out << "    \"norm_std\": " << num(q.norm_std) << ",\n";
  out << "    \"norm_p05\": " << num(q.norm_p05) << ",\n";
  out << "    \"norm_p95\": " << num(q.norm_p95) << ",\n";
  out << "    \"quasi_static_readings\": " << q.n_static << ",\n";
  out << "    \"dip_deg\": " << num(q.dip_mean * kDeg) << ",\n";
  out << "    \"dip_std_deg\": " << num(q.dip_std * kDeg) << ",\n";
  out << "    \"coverage\": " << num(q.coverage) << ",\n";
  out << "    \"direction_spread\": " << vec(q.direction_spread) << ",\n";
  out << "    \"least_spread_axis\": " << vec(q.least_spread_axis) << ",\n";
  out << "    \"heading_sigma_deg_rms\": " << opt_deg(q.heading_sigma_rms) << ",\n";
  out << "    \"heading_sigma_deg_max\": " << opt_deg(q.heading_sigma_max) << "\n";
  out << "  },\n";
  out << "  \"exports\": {";
  bool first_format = true;
  for (ExportFormat f : all_export_formats()) {
    out << (first_format ? "\n" : ",\n") << "    " << str(export_format_name(f)) << ": {";
    first_format = false;
    bool first = true;
    for (const auto& [name, v] : export_parameters(r.W, r.V, r.field_strength, f)) {
      out << (first ? "" : ", ") << str(name) << ": " << num(v);
      first = false;
    }
    out << "}";
  }
  out << "\n  }\n";
  out << "}\n";
}

}  // namespace ironcal
