// Python bindings: conversion and calls only; the algorithms are the C++ ones.
// Arrays: N×3 float64, rows of a time-ordered log. A row that is entirely
// NaN means "no reading of this sensor in this row" (as an empty CSV cell);
// any other non-finite value is a ValueError naming the argument and row.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <sstream>
#include <string>

#include "ironcal/calibrate.h"
#include "ironcal/ellipsoid_fit.h"
#include "ironcal/export.h"
#include "ironcal/log_csv.h"
#include "ironcal/metrics.h"
#include "ironcal/rotation.h"
#include "ironcal/pipeline.h"
#include "ironcal/result_fields.h"
#include "ironcal/smoother/smoother.h"

namespace py = pybind11;
using namespace ironcal;

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

// Keyword constructor and repr for a config struct bound with def_readwrite.
template <typename T, typename... Extra>
void config_class(py::class_<T, Extra...>& c) {
  c.def(py::init([](const py::kwargs& kw) {
    auto* obj = new T();
    py::object view = py::cast(obj, py::return_value_policy::reference);
    for (const auto& item : kw) {
      const std::string key = py::str(item.first);
      if (!py::hasattr(view, key.c_str())) {
        delete obj;
        throw py::type_error("unknown field '" + key + "'");
      }
      view.attr(key.c_str()) = item.second;
    }
    return obj;
  }));
  c.def("__repr__", [](py::object self) {
    std::string out = std::string(py::str(py::type::of(self).attr("__name__"))) + "(";
    bool first = true;
    for (const auto& name : py::module_::import("builtins").attr("dir")(self)) {
      const std::string n = py::str(name);
      if (n.rfind("_", 0) == 0) continue;
      py::object v = self.attr(name);
      if (PyCallable_Check(v.ptr())) continue;
      out += (first ? "" : ", ") + n + "=" + std::string(py::repr(v));
      first = false;
    }
    return out + ")";
  });
}

void fail(const std::string& msg) { throw py::value_error(msg); }

// N×3 array → rows; all-NaN rows are "absent". `name` goes into messages.
struct Rows {
  std::vector<Vec3d> v;
  std::vector<std::uint8_t> present;
};
Rows rows3(const py::object& obj, const char* name, py::ssize_t n, bool required) {
  Rows r;
  r.v.assign(static_cast<std::size_t>(n), Vec3d::Zero());
  r.present.assign(static_cast<std::size_t>(n), 0);
  if (obj.is_none()) {
    if (required) fail(std::string(name) + " is required");
    return r;
  }
  const py::array raw = py::array::ensure(obj);
  if (!raw) fail(std::string(name) + " must be an array of numbers");
  if (raw.dtype().kind() != 'f' && raw.dtype().kind() != 'i' && raw.dtype().kind() != 'u') {
    fail(std::string(name) + " must hold numbers (got dtype " + std::string(py::str(raw.dtype())) + ")");
  }
  const Array a = Array::ensure(raw);
  if (a.ndim() != 2 || a.shape(1) != 3) {
    std::ostringstream s;
    s << name << " must have shape (N, 3) (got (";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) s << (i ? ", " : "") << a.shape(i);
    s << "))";
    fail(s.str());
  }
  if (a.shape(0) != n) {
    fail(std::string(name) + " has " + std::to_string(a.shape(0)) + " rows but t has " + std::to_string(n));
  }
  auto u = a.unchecked<2>();
  for (py::ssize_t i = 0; i < n; ++i) {
    const Vec3d x(u(i, 0), u(i, 1), u(i, 2));
    if (x.array().isNaN().all()) continue;
    if (!x.allFinite()) fail(std::string(name) + "[" + std::to_string(i) + "] is not finite (NaN only as a whole row: absent)");
    r.v[static_cast<std::size_t>(i)] = x;
    r.present[static_cast<std::size_t>(i)] = 1;
  }
  return r;
}

std::vector<double> times(const py::object& obj) {
  const py::array raw = py::array::ensure(obj);
  if (!raw || (raw.dtype().kind() != 'f' && raw.dtype().kind() != 'i')) fail("t must be an array of numbers");
  const Array a = Array::ensure(raw);
  if (a.ndim() != 1) fail("t must have shape (N,) (got " + std::to_string(a.ndim()) + " dimensions)");
  auto u = a.unchecked<1>();
  std::vector<double> t(static_cast<std::size_t>(a.shape(0)));
  for (py::ssize_t i = 0; i < a.shape(0); ++i) {
    t[static_cast<std::size_t>(i)] = u(i);
    if (!std::isfinite(u(i))) fail("t[" + std::to_string(i) + "] is not finite");
    if (i > 0 && !(u(i) > u(i - 1))) {
      std::ostringstream s;
      s << "t[" << i << "] = " << u(i) << " s is not after t[" << i - 1 << "] = " << u(i - 1) << " s";
      fail(s.str());
    }
  }
  if (t.empty()) fail("t is empty");
  return t;
}

SensorLog make_log(const py::object& t_obj, const py::object& gyr, const py::object& acc, const py::object& mag,
                   const py::object& ref_q) {
  const std::vector<double> t = times(t_obj);
  const auto n = static_cast<py::ssize_t>(t.size());
  const Rows g = rows3(gyr, "gyr", n, true), a = rows3(acc, "acc", n, true), m = rows3(mag, "mag", n, true);
  std::vector<Eigen::Quaterniond> q(t.size());
  std::vector<std::uint8_t> has_q(t.size(), 0);
  if (!ref_q.is_none()) {
    const Array rq = Array::ensure(ref_q);
    if (!rq || rq.ndim() != 2 || rq.shape(1) != 4 || rq.shape(0) != n) fail("ref_q must have shape (N, 4) [w x y z]");
    auto u = rq.unchecked<2>();
    for (py::ssize_t i = 0; i < n; ++i) {
      const Eigen::Vector4d v(u(i, 0), u(i, 1), u(i, 2), u(i, 3));
      if (v.array().isNaN().all()) continue;
      if (!v.allFinite() || std::abs(v.norm() - 1.0) > 1e-3) fail("ref_q[" + std::to_string(i) + "] is not a unit quaternion");
      q[static_cast<std::size_t>(i)] = unit_quat_from_wxyz(v[0], v[1], v[2], v[3]);
      has_q[static_cast<std::size_t>(i)] = 1;
    }
  }
  SensorLog log;
  log.reserve(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (g.present[i] != a.present[i]) fail("gyr and acc must be absent (NaN rows) together; row " + std::to_string(i));
    log.push_back(t[i], g.present[i] ? &g.v[i] : nullptr, a.present[i] ? &a.v[i] : nullptr,
                  m.present[i] ? &m.v[i] : nullptr, has_q[i] ? &q[i] : nullptr);
  }
  return log;
}

py::array_t<double> to_array(const std::vector<Vec3d>& v, const std::vector<std::uint8_t>* mask = nullptr) {
  py::array_t<double> out({static_cast<py::ssize_t>(v.size()), static_cast<py::ssize_t>(3)});
  auto u = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < v.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      u(static_cast<py::ssize_t>(i), k) = (mask && !(*mask)[i]) ? NAN : v[i][k];
    }
  }
  return out;
}

// Reference attitudes as (N, 4) [w x y z], NaN rows where a row has none.
py::array_t<double> quat_array(const SensorLog& log) {
  py::array_t<double> q({static_cast<py::ssize_t>(log.size()), static_cast<py::ssize_t>(4)});
  auto u = q.mutable_unchecked<2>();
  for (std::size_t i = 0; i < log.size(); ++i) {
    const Eigen::Vector4d v = log.has_ref[i] ? quat_to_wxyz(log.ref_q_es[i]) : Eigen::Vector4d::Constant(NAN);
    for (int k = 0; k < 4; ++k) u(static_cast<py::ssize_t>(i), k) = v[k];
  }
  return q;
}

py::list status_list(const std::vector<UpdateStatus>& s) {
  py::list l;
  for (auto x : s) l.append(status_name(x));
  return l;
}

// A described value (result_fields.h) as Python: None, bool, int, float,
// str, NumPy arrays (vectors and matrices), lists and dicts.
py::object to_py(const Value& v) {
  switch (v.kind) {
    case Value::Kind::kNull: return py::none();
    case Value::Kind::kBool: return py::bool_(v.b);
    case Value::Kind::kInt: return py::int_(v.i);
    case Value::Kind::kNumber: return py::float_(v.x);
    case Value::Kind::kString: return py::str(v.s);
    case Value::Kind::kArray: {
      std::vector<py::ssize_t> shape(v.shape.begin(), v.shape.end());
      py::array_t<double> a(shape);
      std::copy(v.a.begin(), v.a.end(), a.mutable_data());
      return std::move(a);
    }
    case Value::Kind::kList: {
      py::list l;
      for (const Value& x : v.items) l.append(to_py(x));
      return std::move(l);
    }
    case Value::Kind::kObject: {
      py::dict d;
      for (const Field& f : v.fields) d[py::str(f.name)] = to_py(f.value);
      return std::move(d);
    }
  }
  return py::none();
}

// The result for Python: the fields of the JSON report (describe_result,
// same keys, units and values), their units, and the per-row series the
// command writes to its CSV instead.
py::tuple result_for_python(const Run& run, const SensorLog& log, const std::string& log_name) {
  const CalibrationResult& r = run.result;
  py::dict fields, units, series;
  for (const Field& f : describe_result(r, log_name)) {
    fields[py::str(f.name)] = to_py(f.value);
    if (!f.unit.empty()) units[py::str(f.name)] = f.unit;
    if (f.value.kind == Value::Kind::kObject && f.name != "exports") {
      for (const Field& g : f.value.fields) {
        if (!g.unit.empty()) units[py::str(f.name + "." + g.name)] = g.unit;
      }
    }
  }
  series["t"] = py::array_t<double>(static_cast<py::ssize_t>(log.size()), log.t.data());
  series["cal"] = to_array(r.cal, &r.has_cal);
  series["mag_status"] = status_list(r.mag_status);
  series["imu_status"] = status_list(r.imu_status);
  if (r.history) {
    auto mat = [](const auto& rows, int cols) {
      py::array_t<double> a({static_cast<py::ssize_t>(rows.size()), static_cast<py::ssize_t>(cols)});
      auto u = a.template mutable_unchecked<2>();
      for (std::size_t i = 0; i < rows.size(); ++i) {
        for (int k = 0; k < cols; ++k) u(static_cast<py::ssize_t>(i), k) = rows[i][k];
      }
      return a;
    };
    py::dict h;
    h["w"] = mat(r.history->w, 6);
    h["sigma_w"] = mat(r.history->sigma_w, 6);
    h["V"] = mat(r.history->V, 3);
    h["sigma_V"] = mat(r.history->sigma_V, 3);
    series["history"] = h;
  }
  if (run.estimate) {
    // Keyframe attitudes (batch: the whole log; window: its last window).
    const smoother::SmootherEstimate& est = *run.estimate;
    py::array_t<double> q({static_cast<py::ssize_t>(est.q_es.size()), static_cast<py::ssize_t>(4)});
    auto u = q.mutable_unchecked<2>();
    for (std::size_t i = 0; i < est.q_es.size(); ++i) {
      const Eigen::Vector4d v = quat_to_wxyz(est.q_es[i]);
      for (int k = 0; k < 4; ++k) u(static_cast<py::ssize_t>(i), k) = v[k];
    }
    series["trajectory_t"] = py::array_t<double>(static_cast<py::ssize_t>(est.t.size()), est.t.data());
    series["trajectory_q"] = q;
  }
  return py::make_tuple(fields, units, series);
}

// Per-row EKF history for cross-checks: state x (N×12) and covariance P
// (N×12×12) after each row, in the internal scale (EkfState), NaN before init.
py::dict run_calibrator_history(const SensorLog& log, const CalibratorConfig& cfg) {
  const auto n = static_cast<py::ssize_t>(log.size());
  py::array_t<double> X({n, static_cast<py::ssize_t>(kStateDim)});
  py::array_t<double> P({n, static_cast<py::ssize_t>(kStateDim), static_cast<py::ssize_t>(kStateDim)});
  py::array_t<double> Q({n, static_cast<py::ssize_t>(4)});
  std::vector<UpdateStatus> ms(log.size(), UpdateStatus::kAbsent), is(log.size(), UpdateStatus::kAbsent);
  {
    auto x = X.mutable_unchecked<2>();
    auto p = P.mutable_unchecked<3>();
    auto q = Q.mutable_unchecked<2>();
    py::gil_scoped_release release;
    Calibrator cal(cfg);
    for (py::ssize_t i = 0; i < n; ++i) {
      const auto k = static_cast<std::size_t>(i);
      if (log.has_imu[k]) is[k] = cal.update_imu(log.t[k], log.gyr[k], log.acc[k]);
      if (log.has_mag[k]) ms[k] = cal.update_mag(log.t[k], log.mag[k]);
      const EkfState& s = cal.ekf().state();
      const Eigen::Quaterniond qq = cal.filter().state().q_es;
      q(i, 0) = qq.w(); q(i, 1) = qq.x(); q(i, 2) = qq.y(); q(i, 3) = qq.z();
      for (int a = 0; a < kStateDim; ++a) {
        x(i, a) = s.initialized ? s.x[a] : NAN;
        for (int b = 0; b < kStateDim; ++b) p(i, a, b) = s.initialized ? s.P(a, b) : NAN;
      }
    }
  }
  py::dict d;
  d["x"] = X;
  d["P"] = P;
  d["q_es"] = Q;
  d["mag_status"] = status_list(ms);
  d["imu_status"] = status_list(is);
  return d;
}

}  // namespace

PYBIND11_MODULE(_ironcal, m) {
  m.doc() = "ironcal: real-time magnetometer calibration (C++ core)";
  py::enum_<UpdateStatus>(m, "UpdateStatus", "What happened to one sample (every update returns one and counts it).")
      .value("USED", UpdateStatus::kUsed, "the sample entered the estimate")
      .value("USED_GYRO_ONLY", UpdateStatus::kUsedGyroOnly, "IMU: gyro integrated, accelerometer not used (|a| implausible)")
      .value("INITIALIZED", UpdateStatus::kInitialized, "the sample initialised the estimator")
      .value("SKIPPED_NON_FINITE", UpdateStatus::kSkippedNonFinite, "a NaN or Inf in the sample or its time")
      .value("SKIPPED_TIME_NOT_INCREASING", UpdateStatus::kSkippedTimeNotIncreasing, "t <= the previous t of the same stream (backwards or duplicate)")
      .value("SKIPPED_REPEATED", UpdateStatus::kSkippedRepeated, "magnetometer value identical to the previous one (held, not new)")
      .value("SKIPPED_NOT_INITIALIZED", UpdateStatus::kSkippedNotInitialized, "magnetometer before the attitude filter is initialised")
      .value("GAP_REINITIALIZED", UpdateStatus::kGapReinitialized, "IMU: gap > max_gap; attitude re-initialised from the accelerometer")
      .value("GATED_DISTURBANCE", UpdateStatus::kGatedDisturbance, "magnetometer: innovation failed the chi-square gate")
      .value("SATURATED", UpdateStatus::kSaturated, "IMU: a gyro or accelerometer component at the sensor's range (clipped)")
      .value("SKIPPED_STUCK", UpdateStatus::kSkippedStuck, "IMU: the same six values as the last stuck_samples samples (not live)")
      .value("SKIPPED_IMPLAUSIBLE", UpdateStatus::kSkippedImplausible, "magnetometer: calibrated magnitude outside the earth-field range, or raw > 0.1 T")
      .value("NUMERICAL_FAILURE", UpdateStatus::kNumericalFailure, "innovation covariance not positive definite; state unchanged")
      .value("ABSENT", UpdateStatus::kAbsent, "per-row results only: the row had no reading of this sensor");

  py::class_<MahonyConfig> mc(m, "MahonyConfig", "Improved Mahony filter settings (see mahony.h).");
  config_class(mc);
  mc.def_readwrite("kp_scale", &MahonyConfig::kp_scale)
      .def_readwrite("adaptive_kp", &MahonyConfig::adaptive_kp)
      .def_readwrite("ki", &MahonyConfig::ki)
      .def_readwrite("use_accelerometer", &MahonyConfig::use_accelerometer)
      .def_readwrite("init_samples", &MahonyConfig::init_samples)
      .def_readwrite("acc_min", &MahonyConfig::acc_min)
      .def_readwrite("acc_max", &MahonyConfig::acc_max)
      .def_readwrite("max_gap", &MahonyConfig::max_gap)
      .def_readwrite("rest_bias_estimation", &MahonyConfig::rest_bias_estimation)
      .def_readwrite("rest_gyro", &MahonyConfig::rest_gyro)
      .def_readwrite("rest_acc", &MahonyConfig::rest_acc)
      .def_readwrite("rest_time", &MahonyConfig::rest_time)
      .def_readwrite("bias_tau", &MahonyConfig::bias_tau)
      .def_readwrite("gyro_range", &MahonyConfig::gyro_range)
      .def_readwrite("acc_range", &MahonyConfig::acc_range)
      .def_readwrite("stuck_samples", &MahonyConfig::stuck_samples)
      .def("validate", &MahonyConfig::validate);

  py::class_<EkfConfig> ec(m, "EkfConfig", "12-state EKF settings (see ekf.h).");
  config_class(ec);
  ec.def_readwrite("sigma_m", &EkfConfig::sigma_m)
      .def_readwrite("gyro_noise", &EkfConfig::gyro_noise)
      .def_readwrite("attitude_noise", &EkfConfig::attitude_noise)
      .def_readwrite("rotation_scale_noise", &EkfConfig::rotation_scale_noise)
      .def_readwrite("field_strength", &EkfConfig::field_strength)
      .def_readwrite("w0", &EkfConfig::w0)
      .def_readwrite("V0", &EkfConfig::V0)
      .def_readwrite("sigma_w0_diag", &EkfConfig::sigma_w0_diag)
      .def_readwrite("sigma_w0_offdiag", &EkfConfig::sigma_w0_offdiag)
      .def_readwrite("sigma_V0", &EkfConfig::sigma_V0)
      .def_readwrite("w_random_walk", &EkfConfig::w_random_walk)
      .def_readwrite("V_random_walk", &EkfConfig::V_random_walk)
      .def_readwrite("chi2_gate", &EkfConfig::chi2_gate)
      .def_readwrite("init_window", &EkfConfig::init_window)
      .def_readwrite("init_solve_every", &EkfConfig::init_solve_every)
      .def_readwrite("init_sigma_V", &EkfConfig::init_sigma_V)
      .def("validate", &EkfConfig::validate);

  py::class_<ChangeDetectionConfig> chg(m, "ChangeDetectionConfig",
                                       "Persistent-change detection, re-opening and rollback (see calibrator.h).");
  config_class(chg);
  chg.def_readwrite("enabled", &ChangeDetectionConfig::enabled)
      .def_readwrite("short_tau", &ChangeDetectionConfig::short_tau)
      .def_readwrite("long_tau", &ChangeDetectionConfig::long_tau)
      .def_readwrite("min_nis", &ChangeDetectionConfig::min_nis)
      .def_readwrite("ratio", &ChangeDetectionConfig::ratio)
      .def_readwrite("hold", &ChangeDetectionConfig::hold)
      .def_readwrite("settle", &ChangeDetectionConfig::settle)
      .def_readwrite("quiet_sigma", &ChangeDetectionConfig::quiet_sigma)
      .def_readwrite("nis_cap", &ChangeDetectionConfig::nis_cap)
      .def("validate", &ChangeDetectionConfig::validate);

  py::class_<CalibratorConfig> cc(m, "CalibratorConfig", "Filter + EKF pipeline settings (see calibrator.h).");
  config_class(cc);
  cc.def_readwrite("filter", &CalibratorConfig::filter)
      .def_readwrite("ekf", &CalibratorConfig::ekf)
      .def_readwrite("mag_time_offset", &CalibratorConfig::mag_time_offset)
      .def_readwrite("skip_repeated_mag", &CalibratorConfig::skip_repeated_mag)
      .def_readwrite("max_mag_gap", &CalibratorConfig::max_mag_gap)
      .def_readwrite("change", &CalibratorConfig::change)
      .def_readwrite("field_min", &CalibratorConfig::field_min)
      .def_readwrite("field_max", &CalibratorConfig::field_max)
      .def("validate", &CalibratorConfig::validate);

  py::enum_<smoother::Loss>(m, "Loss")
      .value("NONE", smoother::Loss::kNone)
      .value("HUBER", smoother::Loss::kHuber)
      .value("CAUCHY", smoother::Loss::kCauchy);
  py::class_<smoother::SmootherConfig> sc(m, "SmootherConfig", "Ceres smoother settings (see smoother.h).");
  config_class(sc);
  sc.def_readwrite("frontend", &smoother::SmootherConfig::frontend)
      .def_readwrite("frontend_chi2_gate", &smoother::SmootherConfig::frontend_chi2_gate)
      .def_readwrite("keyframe_rate", &smoother::SmootherConfig::keyframe_rate)
      .def_readwrite("attach_readings", &smoother::SmootherConfig::attach_readings)
      .def_readwrite("gyro_noise", &smoother::SmootherConfig::gyro_noise)
      .def_readwrite("rotation_floor", &smoother::SmootherConfig::rotation_floor)
      .def_readwrite("sigma_gravity", &smoother::SmootherConfig::sigma_gravity)
      .def_readwrite("sigma_bias", &smoother::SmootherConfig::sigma_bias)
      .def_readwrite("estimate_time_offset", &smoother::SmootherConfig::estimate_time_offset)
      .def_readwrite("sigma_time_offset", &smoother::SmootherConfig::sigma_time_offset)
      .def_readwrite("loss", &smoother::SmootherConfig::loss)
      .def_readwrite("loss_scale", &smoother::SmootherConfig::loss_scale)
      .def_readwrite("max_iterations", &smoother::SmootherConfig::max_iterations)
      .def_readwrite("num_threads", &smoother::SmootherConfig::num_threads)
      .def_readwrite("window_length", &smoother::SmootherConfig::window_length)
      .def_readwrite("window_iterations", &smoother::SmootherConfig::window_iterations)
      .def_readwrite("hand_back", &smoother::SmootherConfig::hand_back)
      .def_readwrite("progress", &smoother::SmootherConfig::progress)
      .def("validate", &smoother::SmootherConfig::validate);

  py::class_<MahonyFilter>(m, "MahonyFilter", "Improved Mahony filter, one IMU sample at a time.")
      .def(py::init<const MahonyConfig&>(), py::arg("config") = MahonyConfig())
      .def("update", &MahonyFilter::update, py::arg("t"), py::arg("gyr"), py::arg("acc"))
      .def("attitude_at", [](const MahonyFilter& f, double t) { return quat_to_wxyz(f.attitude_at(t)); })
      .def_property_readonly("q_es", [](const MahonyFilter& f) { return quat_to_wxyz(f.state().q_es); })
      .def_property_readonly("gyro_bias", [](const MahonyFilter& f) { return f.state().gyro_bias; })
      .def_property_readonly("initialized", &MahonyFilter::initialized)
      .def("kp_for", &MahonyFilter::kp_for);

  py::class_<MagEkf>(m, "MagEkf", "The 12-state EKF; outputs in the configured gauge.")
      .def(py::init<const EkfConfig&>(), py::arg("config") = EkfConfig())
      .def("predict", &MagEkf::predict, py::arg("dR"), py::arg("dt"), py::arg("extra_var_theta") = 0.0)
      .def("update", &MagEkf::update, py::arg("Bp"))
      .def("calibrate", &MagEkf::calibrate, py::arg("Bp"))
      .def_property_readonly("W", &MagEkf::W)
      .def_property_readonly("V", &MagEkf::V)
      .def_property_readonly("Bc", &MagEkf::Bc)
      .def_property_readonly("P", &MagEkf::P)
      .def_property_readonly("sigma_W", &MagEkf::sigma_W)
      .def_property_readonly("sigma_V", &MagEkf::sigma_V)
      .def_property_readonly("x_internal", [](const MagEkf& e) { return e.state().x; })
      .def_property_readonly("P_internal", [](const MagEkf& e) { return e.state().P; })
      .def_property_readonly("initialized", &MagEkf::initialized);

  py::class_<Calibrator>(m, "Calibrator",
                         "Streaming filter + EKF, one sample at a time (IMU and magnetometer asynchronous, each\n"
                         "in time order). Units: t in s, gyr in rad/s, acc in m/s², mag in µT.")
      .def(py::init<const CalibratorConfig&>(), py::arg("config") = CalibratorConfig())
      .def("update_imu", &Calibrator::update_imu, py::arg("t"), py::arg("gyr"), py::arg("acc"),
           "One IMU sample: t (s), gyr (3,) rad/s, acc (3,) m/s². Returns its UpdateStatus; never raises.")
      .def("update_mag", &Calibrator::update_mag, py::arg("t"), py::arg("mag"),
           "One raw magnetometer reading: t (s, the reading's stamp), mag (3,) µT. Returns its UpdateStatus;\n"
           "never raises.")
      .def_property_readonly("ekf", [](Calibrator& c) -> MagEkf& { return c.ekf(); }, py::return_value_policy::reference_internal,
                             "The EKF (W, V, covariance, determined()).")
      .def_property_readonly("filter", &Calibrator::filter, py::return_value_policy::reference_internal,
                             "The attitude filter (q_es [w x y z], gyro_bias rad/s).")
      .def_property_readonly("W", [](const Calibrator& c) { return c.ekf().W(); }, "Soft iron W (3, 3), the result's gauge.")
      .def_property_readonly("V", [](const Calibrator& c) { return c.ekf().V(); }, "Hard iron V (3,), µT.")
      .def_property_readonly("covariance", [](const Calibrator& c) { return c.ekf().P(); },
                             "12×12 covariance, state order [Bc (µT), W11 W22 W33 W12 W13 W23, V (µT)].")
      .def("calibrate", [](const Calibrator& c, const Vec3d& Bp) { return c.ekf().calibrate(Bp); }, py::arg("mag"),
           "W⁻¹(mag − V) in µT with the current estimate (the prior W0, V0 until V is determined).");

  py::class_<smoother::SlidingWindowSmoother>(m, "SlidingWindowSmoother",
                                              "Streaming Ceres sliding window over keyframes (smoother.h). Units: t in s,\n"
                                              "gyr in rad/s, acc in m/s², mag in µT; W, V (µT) and covariance as Calibrator's.")
      .def(py::init<const smoother::SmootherConfig&>(), py::arg("config") = smoother::SmootherConfig())
      .def("update_imu", &smoother::SlidingWindowSmoother::update_imu, py::arg("t"), py::arg("gyr"), py::arg("acc"))
      .def("update_mag", &smoother::SlidingWindowSmoother::update_mag, py::arg("t"), py::arg("mag"))
      .def("finish", &smoother::SlidingWindowSmoother::finish)
      .def("hand_back", &smoother::SlidingWindowSmoother::hand_back)
      .def("calibrate", &smoother::SlidingWindowSmoother::calibrate)
      .def_property_readonly("W", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().W; })
      .def_property_readonly("V", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().V; })
      .def_property_readonly("covariance", [](const smoother::SlidingWindowSmoother& s) -> py::object {
        const auto e = s.estimate();
        return e.cov_wV ? py::cast(*e.cov_wV) : py::none();
      })
      .def_property_readonly("gyro_bias", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().gyro_bias; })
      .def_property_readonly("has_estimate", &smoother::SlidingWindowSmoother::has_estimate);

  m.def("_calibrate",
        [](const py::object& t, const py::object& gyr, const py::object& acc, const py::object& mag,
           const std::string& method, const CalibratorConfig& config, std::optional<double> mag_time_offset,
           const smoother::SmootherConfig& smoother_config, const py::object& ref_q, bool hold_reference,
           bool history, bool inflate_sigma, bool unit_check, double t_start, double t_end) {
          const SensorLog whole = make_log(t, gyr, acc, mag, ref_q);
          RunOptions o;  // the command's defaults, changed only where asked
          o.method = method_from_name(method);
          o.config = config;
          if (mag_time_offset) {
            o.estimate_time_offset = false;
            o.config.mag_time_offset = *mag_time_offset;
          }
          o.smoother = smoother_config;
          o.hold_reference_attitude = hold_reference;
          o.record_history = history;
          o.inflate_sigma = inflate_sigma;
          o.unit_check = unit_check;
          o.t_start = t_start;
          o.t_end = t_end;
          Run run;
          {
            py::gil_scoped_release release;
            run = calibrate(whole, o);
          }
          const SensorLog log = time_range(whole, t_start, t_end);
          return result_for_python(run, log, "");
        });
  m.def("_run_calibrator", [](const py::object& t, const py::object& gyr, const py::object& acc,
                              const py::object& mag, const CalibratorConfig& config) {
    return run_calibrator_history(make_log(t, gyr, acc, mag, py::none()), config);
  });
  m.def("ellipsoid_fit", [](const py::object& mag, std::optional<double> field_strength) {
    const Array a = Array::ensure(mag);
    if (!a || a.ndim() != 2 || a.shape(1) != 3) fail("mag must have shape (N, 3)");
    const Rows r = rows3(mag, "mag", a.shape(0), true);
    std::vector<Vec3d> pts;
    for (std::size_t i = 0; i < r.v.size(); ++i) {
      if (!r.present[i]) fail("mag[" + std::to_string(i) + "] is NaN");
      pts.push_back(r.v[i]);
    }
    EllipsoidFitResult f;
    try {
      f = ellipsoid_fit(pts, field_strength);
    } catch (const std::domain_error& e) {
      fail(e.what());
    }
    py::dict d;
    d["W"] = f.W;
    d["V"] = f.V;
    d["field_strength"] = f.field_strength;
    d["gauge"] = f.gauge_field_strength ? "field_strength" : "unit_determinant";
    return d;
  }, py::arg("mag"), py::arg("field_strength") = py::none(), "Li & Griffiths ellipsoid fit → W, V, field strength.");
  m.def("apply", [](const Mat3d& W, const Vec3d& V, const py::object& mag) {
    const Array a = Array::ensure(mag);
    if (!a || a.ndim() != 2 || a.shape(1) != 3) fail("mag must have shape (N, 3)");
    if (std::abs(W.determinant()) < 1e-12) fail("W is singular");
    const Rows r = rows3(mag, "mag", a.shape(0), true);
    return to_array(apply_calibration(W, V, r.v), &r.present);
  }, py::arg("W"), py::arg("V"), py::arg("mag"), "W⁻¹(mag − V) row by row (NaN rows stay NaN).");
  m.def("_simulate", [](const std::string& motion, double duration, double rest_after, std::uint32_t seed,
                        double imu_rate, double mag_rate, const Vec3d& gyro_bias, double mag_delay,
                        std::optional<Mat3d> W, std::optional<Vec3d> V, double field_strength, double sigma_m) {
    SimConfig c;
    c.motion = motion_from_name(motion);
    c.duration = duration;
    c.rest_after = rest_after;
    c.seed = seed;
    c.imu_rate = imu_rate;
    c.mag_rate = mag_rate;
    c.gyro_bias = gyro_bias;
    c.mag_delay = mag_delay;
    if (W) c.W = *W;
    if (V) c.V = *V;
    c.field_strength = field_strength;
    c.sigma_m = sigma_m;
    SimLog s;
    try {
      s = simulate(c);
    } catch (const std::invalid_argument& e) {
      fail(e.what());
    }
    const SensorLog log = to_sensor_log(s);
    py::dict d;
    d["t"] = py::array_t<double>(static_cast<py::ssize_t>(log.size()), log.t.data());
    d["gyr"] = to_array(log.gyr, &log.has_imu);
    d["acc"] = to_array(log.acc, &log.has_imu);
    d["mag"] = to_array(log.mag, &log.has_mag);
    d["ref_q"] = quat_array(log);
    d["W"] = s.W;
    d["V"] = s.V;
    d["m_e"] = s.m_e;
    return d;
  });
  m.def("_load_csv", [](const std::string& path, const std::map<std::string, std::string>& columns,
                        std::optional<std::string> time_unit, std::optional<std::string> gyro_unit,
                        std::optional<std::string> acc_unit, std::optional<std::string> mag_unit, bool unit_check) {
    SensorLog log;
    CsvLayout layout;
    layout.columns = columns;
    layout.time_unit = time_unit;
    layout.gyro_unit = gyro_unit;
    layout.acc_unit = acc_unit;
    layout.mag_unit = mag_unit;
    try {
      log = read_log_csv(path, nullptr, layout);
      if (unit_check) {
        const auto problems = unit_problems(log);
        if (!problems.empty()) {
          std::string msg = path + ": likely unit mistake:";
          for (const auto& p : problems) msg += " " + p + ";";
          fail(msg + " pass the unit or unit_check=False");
        }
      }
    } catch (const std::invalid_argument& e) {
      fail(e.what());
    }
    py::dict d;
    d["t"] = py::array_t<double>(static_cast<py::ssize_t>(log.size()), log.t.data());
    d["gyr"] = to_array(log.gyr, &log.has_imu);
    d["acc"] = to_array(log.acc, &log.has_imu);
    d["mag"] = to_array(log.mag, &log.has_mag);
    d["ref_q"] = quat_array(log);
    return d;
  });
  m.def(
      "export_parameters",
      [](const Mat3d& W, const Vec3d& V, double field_strength, const std::string& format) {
        py::dict d;
        for (const auto& [name, v] : export_parameters(W, V, field_strength, export_format_from_name(format))) {
          d[name.c_str()] = v;
        }
        return d;
      },
      py::arg("W"), py::arg("V"), py::arg("field_strength"), py::arg("format"),
      "The calibration as another tool's parameters (format: fusion, matlab, ardupilot, px4), in its\n"
      "names and units; conventions in the README and io/include/ironcal/export.h.");
  m.def("status_name", [](UpdateStatus s) { return std::string(status_name(s)); });
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const std::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const std::domain_error& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
}
