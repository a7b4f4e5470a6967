#include "convert.h"

#include <cmath>
#include <string>

#include "ironcal/rotation.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal::py_bind {
void fail(const std::string& msg) { throw py::value_error(msg); }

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

py::array_t<double> to_array(const std::vector<Vec3d>& v, const std::vector<std::uint8_t>* mask) {
  py::array_t<double> out({static_cast<py::ssize_t>(v.size()), static_cast<py::ssize_t>(3)});
  auto u = out.mutable_unchecked<2>();
  for (std::size_t i = 0; i < v.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      u(static_cast<py::ssize_t>(i), k) = (mask && !(*mask)[i]) ? NAN : v[i][k];
    }
  }
  return out;
}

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

py::dict log_dict(const SensorLog& log) {
  py::dict d;
  d["t"] = py::array_t<double>(static_cast<py::ssize_t>(log.size()), log.t.data());
  d["gyr"] = to_array(log.gyr, &log.has_imu);
  d["acc"] = to_array(log.acc, &log.has_imu);
  d["mag"] = to_array(log.mag, &log.has_mag);
  d["ref_q"] = quat_array(log);
  return d;
}

}  // namespace ironcal::py_bind
