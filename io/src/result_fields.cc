#include "ironcal/result_fields.h"

#include <charconv>
#include <cmath>

#include "ironcal/export.h"

namespace ironcal {
namespace {

constexpr double kDegPerRad = 57.29577951308232;

Value opt_num(const std::optional<double>& v, double scale = 1.0) {
  return v ? Value::number(*v * scale) : Value::null();
}
template <typename M>
Value opt_mat(const std::optional<M>& m) {
  return m ? Value::matrix(*m) : Value::null();
}
Value opt_vec(const std::optional<Vec3d>& v) { return v ? Value::vector(*v) : Value::null(); }
Value strings(const std::vector<std::string>& v) {
  std::vector<Value> out;
  for (const auto& s : v) out.push_back(Value::string(s));
  return Value::list(std::move(out));
}
Value counts(const StatusCounts& c) {
  std::vector<Field> f;
  for (int k = 0; k < kNumUpdateStatus; ++k) {
    const auto s = static_cast<UpdateStatus>(k);
    if (s == UpdateStatus::kAbsent || c[s] == 0) continue;
    f.push_back({status_name(s), "", Value::integer(static_cast<std::int64_t>(c[s]))});
  }
  return Value::object(std::move(f));
}
Value count(std::size_t n) { return Value::integer(static_cast<std::int64_t>(n)); }

}  // namespace

Value Value::boolean(bool v) {
  Value o;
  o.kind = Kind::kBool;
  o.b = v;
  return o;
}
Value Value::integer(std::int64_t v) {
  Value o;
  o.kind = Kind::kInt;
  o.i = v;
  return o;
}
Value Value::number(double v) {
  Value o;
  o.kind = Kind::kNumber;
  o.x = v;
  return o;
}
Value Value::string(std::string v) {
  Value o;
  o.kind = Kind::kString;
  o.s = std::move(v);
  return o;
}
Value Value::vector(const Vec3d& v) {
  Value o;
  o.kind = Kind::kArray;
  o.shape = {3};
  o.a = {v[0], v[1], v[2]};
  return o;
}
Value Value::matrix(const Eigen::MatrixXd& m) {
  Value o;
  o.kind = Kind::kArray;
  o.shape = {static_cast<std::size_t>(m.rows()), static_cast<std::size_t>(m.cols())};
  for (Eigen::Index i = 0; i < m.rows(); ++i) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) o.a.push_back(m(i, j));
  }
  return o;
}
Value Value::list(std::vector<Value> v) {
  Value o;
  o.kind = Kind::kList;
  o.items = std::move(v);
  return o;
}
Value Value::object(std::vector<Field> f) {
  Value o;
  o.kind = Kind::kObject;
  o.fields = std::move(f);
  return o;
}

std::string format_number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, res.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";  // a number, not an integer, when read back
  return s;
}

std::vector<Field> describe_result(const CalibrationResult& r, const std::string& log_name) {
  std::vector<Field> f;
  auto add = [&](const char* name, const char* unit, Value v) { f.push_back({name, unit, std::move(v)}); };
  add("log", "", Value::string(log_name));
  add("method", "", Value::string(method_name(r.method)));
  add("usable", "", Value::boolean(r.usable));
  add("message", "", Value::string(r.message));
  add("W", "", Value::matrix(r.W));
  add("V", "uT", Value::vector(r.V));
  add("field_strength", "uT", Value::number(r.field_strength));
  add("gauge", "", Value::string(gauge_name(r.gauge)));
  add("sigma_W", "", opt_mat(r.sigma_W));
  add("sigma_V", "uT", opt_vec(r.sigma_V));
  add("sigma_inflation", "", Value::number(r.sigma_inflation));
  add("residual_variance_ratio", "", Value::number(r.residual_variance.ratio));
  add("residual_batch_size", "readings", count(r.residual_variance.batch_size));
  add("covariance", "state units squared (covariance_order; Bc and V in uT)", opt_mat(r.covariance));
  add("covariance_order", "",
      strings({"Bc_x", "Bc_y", "Bc_z", "W11", "W22", "W33", "W12", "W13", "W23", "V_x", "V_y", "V_z"}));
  add("cov_wV", "state units squared (covariance_order from W11)", opt_mat(r.cov_wV));
  add("undetermined", "", strings(r.undetermined));
  add("fell_back_to_prior", "", Value::boolean(r.fell_back_to_prior));
  add("rejected_W", "", opt_mat(r.rejected_W));
  add("rejected_V", "uT", opt_vec(r.rejected_V));
  add("rms_prior", "uT", Value::number(r.rms_prior));
  add("samples_used", "readings", Value::integer(static_cast<std::int64_t>(r.samples_used())));
  add("samples_skipped", "readings", Value::integer(static_cast<std::int64_t>(r.samples_skipped())));
  {
    std::vector<Value> ev;
    for (const ChangeEvent& e : r.change_events) {
      ev.push_back(Value::object({{"t", "s", Value::number(e.t)},
                                  {"kind", "", Value::string(change_event_name(e.kind))}}));
    }
    add("change_events", "", Value::list(std::move(ev)));
  }
  add("mag_status_counts", "readings", counts(r.mag_counts));
  add("imu_status_counts", "samples", counts(r.imu_counts));
  add("mag_time_offset", "s", Value::number(r.mag_time_offset));
  add("mag_time_offset_given", "", Value::boolean(r.mag_time_offset_given));
  add("mag_time_offset_estimated", "", Value::boolean(r.mag_time_offset_estimated));
  add("sigma_mag_time_offset", "s", opt_num(r.sigma_mag_time_offset));
  add("gyro_bias", "rad/s", opt_vec(r.gyro_bias));
  add("sigma_gyro_bias", "rad/s", opt_vec(r.sigma_gyro_bias));
  add("earth_field", "uT", opt_vec(r.earth_field));
  add("soft_iron_model", "", Value::string(r.soft_iron_model));
  add("chi2_anisotropy", "", opt_num(r.chi2_anisotropy));
  add("chi2_off_diagonal", "", opt_num(r.chi2_off_diagonal));
  if (r.solver) {
    const auto& s = *r.solver;
    add("solver", "",
        Value::object({{"iterations", "", count(static_cast<std::size_t>(s.iterations))},
                       {"initial_cost", "", Value::number(s.initial_cost)},
                       {"final_cost", "", Value::number(s.final_cost)},
                       {"time_s", "s", Value::number(s.time_s)},
                       {"converged", "", Value::boolean(s.converged)},
                       {"keyframes", "", count(s.keyframes)},
                       {"message", "", Value::string(s.message)}}));
  } else {
    add("solver", "", Value::null());
  }
  if (r.hand_backs) {
    const auto& h = *r.hand_backs;
    add("hand_backs", "",
        Value::object({{"keyframes", "", count(h.keyframes)},
                       {"dropped", "", count(h.dropped)},
                       {"waiting", "", count(h.waiting)},
                       {"solves", "", count(h.solves)},
                       {"warming", "", count(h.warming)},
                       {"offered", "", count(h.offered)},
                       {"refused", "", count(h.refused)},
                       {"failed", "", count(h.failed)},
                       {"applied", "", count(h.applied)},
                       {"stale", "", count(h.stale)},
                       {"rejected", "", count(h.rejected)}}));
  } else {
    add("hand_backs", "", Value::null());
  }
  {
    std::vector<Value> parts;
    for (const CalibrationResult::LogPart& p : r.joint_logs) {
      parts.push_back(Value::object({{"log", "", Value::string(p.name)},
                                     {"rows", "rows", count(p.rows)},
                                     {"keyframes", "", count(p.keyframes)},
                                     {"gyro_bias", "rad/s", Value::vector(p.gyro_bias)},
                                     {"sigma_gyro_bias", "rad/s", opt_vec(p.sigma_gyro_bias)},
                                     {"mag_time_offset", "s", Value::number(p.mag_time_offset)},
                                     {"sigma_mag_time_offset", "s", opt_num(p.sigma_mag_time_offset)},
                                     {"earth_field", "uT", Value::vector(p.earth_field)},
                                     {"rms_after", "uT", Value::number(p.rms_after)}}));
    }
    add("joint_logs", "", Value::list(std::move(parts)));
  }
  add("judged_from_s", "s", std::isfinite(r.t_judged_from) ? Value::number(r.t_judged_from) : Value::null());
  add("rms_before", "uT", Value::number(r.rms_before));
  add("rms_after", "uT", Value::number(r.rms_after));
  add("world_rms_angle_deg_raw", "deg", opt_num(r.world_rms_angle_raw, kDegPerRad));
  add("world_rms_angle_deg_after", "deg", opt_num(r.world_rms_angle_after, kDegPerRad));
  {
    const QualityReport& q = r.quality;
    add("quality", "",
        Value::object({{"verdict", "", Value::string(q.verdict)},
                       {"reasons", "", strings(q.reasons)},
                       {"readings", "readings", count(q.n)},
                       {"rms_residual", "uT", Value::number(q.rms_residual)},
                       {"rms_residual_pct", "%", Value::number(q.rms_residual_pct)},
                       {"norm_std", "uT", Value::number(q.norm_std)},
                       {"norm_p05", "uT", Value::number(q.norm_p05)},
                       {"norm_p95", "uT", Value::number(q.norm_p95)},
                       {"quasi_static_readings", "readings", count(q.n_static)},
                       {"dip_deg", "deg", Value::number(q.dip_mean * kDegPerRad)},
                       {"dip_std_deg", "deg", Value::number(q.dip_std * kDegPerRad)},
                       {"coverage", "", Value::number(q.coverage)},
                       {"direction_spread", "", Value::vector(q.direction_spread)},
                       {"least_spread_axis", "", Value::vector(q.least_spread_axis)},
                       {"heading_sigma_deg_rms", "deg", opt_num(q.heading_sigma_rms, kDegPerRad)},
                       {"heading_sigma_deg_max", "deg", opt_num(q.heading_sigma_max, kDegPerRad)}}));
  }
  {
    std::vector<Field> formats;
    for (ExportFormat e : all_export_formats()) {
      std::vector<Field> params;
      for (const auto& [name, v] : export_parameters(r.W, r.V, r.field_strength, e)) {
        params.push_back({name, "", Value::number(v)});
      }
      formats.push_back({export_format_name(e), "the format's own units (export.h)", Value::object(std::move(params))});
    }
    add("exports", "", Value::object(std::move(formats)));
  }
  return f;
}

}  // namespace ironcal
