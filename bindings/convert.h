// Python bindings, conversion: NumPy arrays to a SensorLog and back, the
// result description (result_fields.h) as Python values. Arrays: N×3
// float64 (integers converted), rows of a time-ordered log; a row that is
// entirely NaN means "no reading of this sensor in this row" (as an empty
// CSV cell); any other non-finite value is a ValueError naming the argument
// and row.
#pragma once

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <string>
#include <vector>

#include "ironcal/calibrate.h"
#include "ironcal/pipeline.h"
#include "ironcal/result_fields.h"

namespace ironcal::py_bind {

namespace py = pybind11;
using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

[[noreturn]] void fail(const std::string& msg);  // ValueError

// N×3 array → rows; all-NaN rows are "absent". `name` goes into messages.
struct Rows {
  std::vector<Vec3d> v;
  std::vector<std::uint8_t> present;
};
Rows rows3(const py::object& obj, const char* name, py::ssize_t n, bool required);
SensorLog make_log(const py::object& t, const py::object& gyr, const py::object& acc, const py::object& mag,
                   const py::object& ref_q);
py::array_t<double> to_array(const std::vector<Vec3d>& v, const std::vector<std::uint8_t>* mask = nullptr);
// Reference attitudes as (N, 4) [w x y z], NaN rows where a row has none.
py::array_t<double> quat_array(const SensorLog& log);
py::dict log_dict(const SensorLog& log);  // t, gyr, acc, mag, ref_q
py::object to_py(const Value& v);
// The fields (describe_result), their units and the per-row series.
py::tuple result_for_python(const Run& run, const SensorLog& log, const std::string& log_name);
// Per-row EKF history for cross-checks (state, covariance, attitude, statuses).
py::dict run_calibrator_history(const SensorLog& log, const CalibratorConfig& cfg);
// Binds the config structs and UpdateStatus (configs.cc).
void bind_configs(py::module_& m);

}  // namespace ironcal::py_bind
