// Python bindings, the module: streaming classes and whole-log functions;
// conversion in convert.cc, configs in configs.cc. The algorithms are the
// C++ ones; the Python package (python/ironcal) wraps these.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cmath>
#include <string>

#include "convert.h"
#include "ironcal/calibrate.h"
#include "ironcal/ellipsoid_fit.h"
#include "ironcal/export.h"
#include "ironcal/log_csv.h"
#include "ironcal/metrics.h"
#include "ironcal/pipeline.h"
#include "ironcal/rotation.h"
#include "ironcal/simulator.h"
#include "ironcal/smoother/smoother.h"

namespace py = pybind11;
using namespace ironcal;
using namespace ironcal::py_bind;

namespace {

// Python's calibrate and calibrate_joint: the command's defaults
// (RunOptions), changed only where asked.
RunOptions run_options(Method method, const CalibratorConfig& config, std::optional<double> mag_time_offset,
                       const smoother::SmootherSettings& smoother_config, bool inflate_sigma, bool unit_check) {
  RunOptions o;
  o.method = method;
  o.config = config;
  if (mag_time_offset) {
    o.estimate_time_offset = false;
    o.config.mag_time_offset = *mag_time_offset;
  }
  o.smoother = smoother_config;
  o.inflate_sigma = inflate_sigma;
  o.unit_check = unit_check;
  return o;
}

}  // namespace

PYBIND11_MODULE(_ironcal, m) {
  m.doc() = "ironcal: real-time magnetometer calibration (C++ core)";
  bind_configs(m);

  py::class_<MahonyFilter>(m, "MahonyFilter", "Improved Mahony filter, one IMU sample at a time.")
      .def(py::init<const MahonyConfig&>(), py::arg("config") = MahonyConfig())
      .def("update", &MahonyFilter::update, py::arg("t"), py::arg("gyr"), py::arg("acc"))
      .def("attitude_at", [](const MahonyFilter& f, double t) { return quat_to_wxyz(f.attitude_at(t)); })
      .def("rotation_at", [](const MahonyFilter& f, double t) { return quat_to_wxyz(f.rotation_at(t)); },
           "The rotation the gyro measured (less the rest-estimated bias, no accelerometer corrections) at t, "
           "w x y z: what the EKF's dR is taken from.")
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
      .def_property_readonly("initialized", &MagEkf::initialized)
      .def_property_readonly("determined", &MagEkf::determined,
                             "Whether the estimate stands on the data (calibrate() uses it), not on the prior.")
      .def_property_readonly("converged", &MagEkf::converged, "Whether every 1-σ of V is below init_sigma_V.");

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
                                              "gyr in rad/s, acc in m/s², mag in µT; W, V (µT) and covariance as Calibrator's.\n"
                                              "Started afresh at each change of surroundings its frontend detects (restarts).")
      .def(py::init<const smoother::SmootherConfig&>(), py::arg("config") = smoother::SmootherConfig())
      .def("update_imu", &smoother::SlidingWindowSmoother::update_imu, py::arg("t"), py::arg("gyr"), py::arg("acc"))
      .def("update_mag", &smoother::SlidingWindowSmoother::update_mag, py::arg("t"), py::arg("mag"))
      .def("finish", &smoother::SlidingWindowSmoother::finish)
      .def("calibrate", &smoother::SlidingWindowSmoother::calibrate, py::arg("mag"),
           "W⁻¹(mag − V) in µT: the window's estimate once a solve has warmed up and fits the window's\n"
           "readings better than the frontend EKF's calibration (window_output), else the frontend's.")
      .def_property_readonly("window_output", &smoother::SlidingWindowSmoother::window_output,
                             "Whether calibrate() uses the window's estimate (else the frontend EKF's).")
      .def_property_readonly("W", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().W; })
      .def_property_readonly("V", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().V; })
      .def_property_readonly("covariance", [](const smoother::SlidingWindowSmoother& s) -> py::object {
        const auto e = s.estimate();
        return e.cov_wV ? py::cast(*e.cov_wV) : py::none();
      })
      .def_property_readonly("gyro_bias", [](const smoother::SlidingWindowSmoother& s) { return s.estimate().gyro_bias; })
      .def_property_readonly("has_estimate", &smoother::SlidingWindowSmoother::has_estimate)
      .def_property_readonly("restarts", &smoother::SlidingWindowSmoother::restarts,
                             "Windows started afresh at a change the frontend detected (0: one window throughout).")
      .def_property_readonly("restarted_at", &smoother::SlidingWindowSmoother::restarted_at,
                             "s: the current window's first keyframe (-inf without a restart).");

  py::class_<smoother::OnlineCalibrator>(
      m, "OnlineCalibrator",
      "The online pair (online.h): the EKF updates per sample, the Ceres window runs beside it (a worker\n"
      "thread by default) and hands its W, V back. Units as Calibrator's. update_imu / update_mag never\n"
      "block on the worker; feed() takes whole arrays (rows of a log) with the GIL released; finish() ends\n"
      "the stream (waits for the worker's last solve and applies it).")
      .def(py::init([](const py::object& config) {
             if (config.is_none()) return new smoother::OnlineCalibrator();
             return new smoother::OnlineCalibrator(config.cast<smoother::OnlineConfig>());
           }),
           py::arg("config") = py::none())
      .def("update_imu", &smoother::OnlineCalibrator::update_imu, py::arg("t"), py::arg("gyr"), py::arg("acc"))
      .def("update_mag", &smoother::OnlineCalibrator::update_mag, py::arg("t"), py::arg("mag"))
      .def("feed",
           [](smoother::OnlineCalibrator& oc, const py::object& t, const py::object& gyr, const py::object& acc,
              const py::object& mag) {
             const SensorLog log = make_log(t, gyr, acc, mag, py::none());
             Eigen::MatrixXd cal = Eigen::MatrixXd::Constant(static_cast<Eigen::Index>(log.size()), 3, NAN);
             {
               py::gil_scoped_release release;
               for (std::size_t i = 0; i < log.size(); ++i) {
                 if (log.has_imu[i]) oc.update_imu(log.t[i], log.gyr[i], log.acc[i]);
                 if (!log.has_mag[i]) continue;
                 oc.update_mag(log.t[i], log.mag[i]);
                 if (oc.ekf().initialized()) cal.row(static_cast<Eigen::Index>(i)) = oc.calibrate(log.mag[i]).transpose();
               }
             }
             return cal;
           },
           py::arg("t"), py::arg("gyr"), py::arg("acc"), py::arg("mag"),
           "Rows of a log (as calibrate's arrays) in order; returns (N, 3) calibrated readings with the EKF's\n"
           "calibration at each row (NaN where none).")
      .def("finish", &smoother::OnlineCalibrator::finish, py::call_guard<py::gil_scoped_release>())
      .def("calibrate", &smoother::OnlineCalibrator::calibrate, py::arg("mag"),
           "W⁻¹(mag − V) in µT with the EKF's current calibration.")
      .def_property_readonly("W", [](const smoother::OnlineCalibrator& c) { return c.ekf().W(); })
      .def_property_readonly("V", [](const smoother::OnlineCalibrator& c) { return c.ekf().V(); })
      .def_property_readonly("sigma_V", [](const smoother::OnlineCalibrator& c) { return c.ekf().sigma_V(); })
      .def_property_readonly("covariance", [](const smoother::OnlineCalibrator& c) { return c.ekf().P(); })
      .def_property_readonly("counts", [](const smoother::OnlineCalibrator& c) {
        const CalibrationResult::HandBacks h = c.counts();
        py::dict d;
        d["keyframes"] = h.keyframes;
        d["dropped"] = h.dropped;
        d["waiting"] = h.waiting;
        d["solves"] = h.solves;
        d["warming"] = h.warming;
        d["offered"] = h.offered;
        d["refused"] = h.refused;
        d["failed"] = h.failed;
        d["applied"] = h.applied;
        d["stale"] = h.stale;
        d["rejected"] = h.rejected;
        return d;
      }, "What went between the EKF and the window (the result's hand_backs).");

  m.def("_calibrate",
        [](const py::object& t, const py::object& gyr, const py::object& acc, const py::object& mag,
           const std::string& method, const CalibratorConfig& config, std::optional<double> mag_time_offset,
           const smoother::SmootherSettings& smoother_config, const py::object& ref_q, bool hold_reference,
           bool history, bool inflate_sigma, bool unit_check, double t_start, double t_end, bool hand_back) {
          const SensorLog whole = make_log(t, gyr, acc, mag, ref_q);
          RunOptions o = run_options(method_from_name(method), config, mag_time_offset, smoother_config,
                                     inflate_sigma, unit_check);
          o.hold_reference_attitude = hold_reference;
          o.record_history = history;
          o.t_start = t_start;
          o.t_end = t_end;
          o.hand_back = hand_back;
          Run run;
          {
            py::gil_scoped_release release;
            run = calibrate(whole, o);
          }
          return result_for_python(run, run.rows(whole), "");
        });
  m.def("_calibrate_joint",
        [](const py::list& logs, const std::vector<std::string>& names, const CalibratorConfig& config,
           std::optional<double> mag_time_offset, const smoother::SmootherSettings& smoother_config, bool inflate_sigma,
           bool unit_check) {
          std::vector<SensorLog> in;
          for (std::size_t j = 0; j < logs.size(); ++j) {
            const py::tuple l = logs[j].cast<py::tuple>();
            if (l.size() != 5) fail("each log must be (t, gyr, acc, mag, ref_q)");
            try {
              in.push_back(make_log(l[0], l[1], l[2], l[3], l[4]));
            } catch (const std::invalid_argument& e) {
              fail(names.at(j) + ": " + e.what());
            }
          }
          const RunOptions o =
              run_options(Method::kBatch, config, mag_time_offset, smoother_config, inflate_sigma, unit_check);
          Run run;
          {
            py::gil_scoped_release release;
            run = calibrate_joint(in, names, o);
          }
          return result_for_python(run, *run.in_range, "");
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
    if (f.cov_wV) {
      d["cov_wV"] = Eigen::MatrixXd(*f.cov_wV);
    } else {
      d["cov_wV"] = py::none();
    }
    return d;
  }, py::arg("mag"), py::arg("field_strength") = py::none(),
        "Ellipsoid fit (Li & Griffiths' algebraic fit refining to a geometric fit weighted by coverage) → W, V,\n"
        "field strength, gauge and cov_wV (9×9, [W11 W22 W33 W12 W13 W23, V]; None if singular).");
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
    py::dict d = log_dict(log);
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
      CalibrationOptions o;
      o.unit_check = unit_check;
      check_log(log, o);  // the command's checks
    } catch (const UnitError& e) {
      fail(path + ": " + e.what() + " (time_unit=, gyro_unit=, acc_unit=, mag_unit=; unit_check=False)");
    } catch (const std::invalid_argument& e) {
      fail(e.what());
    }
    py::dict d = log_dict(log);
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
