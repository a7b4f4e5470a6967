// Python bindings, configs: every config struct field by field (a test
// reads the C++ structs and checks that none is missing), and UpdateStatus.
#include "convert.h"

#include "ironcal/calibrator.h"
#include "ironcal/smoother/smoother.h"

namespace ironcal::py_bind {
namespace {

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

}  // namespace

void bind_configs(py::module_& m) {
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

  py::enum_<SoftIronModel>(m, "SoftIronModel",
                                     "The soft-iron model (batch; the EKF's output): AUTO (the simplest the data support), FULL\n"
                                     "(symmetric W), DIAGONAL, SCALE (W = s*I); smoother.h.")
      .value("AUTO", SoftIronModel::kAuto)
      .value("FULL", SoftIronModel::kFull)
      .value("DIAGONAL", SoftIronModel::kDiagonal)
      .value("SCALE", SoftIronModel::kScale);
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
      .def_readwrite("full_weight_rate", &EkfConfig::full_weight_rate)
      .def_readwrite("init_window", &EkfConfig::init_window)
      .def_readwrite("init_solve_every", &EkfConfig::init_solve_every)
      .def_readwrite("init_sigma_V", &EkfConfig::init_sigma_V)
      .def_readwrite("soft_iron_model", &EkfConfig::soft_iron_model)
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
  py::class_<smoother::SmootherSettings> ss(m, "SmootherSettings",
                                         "Ceres smoother settings: keyframes, weights, loss, solver, window (smoother.h).");
  config_class(ss);
  ss.def_readwrite("frontend_chi2_gate", &smoother::SmootherSettings::frontend_chi2_gate)
      .def_readwrite("keyframe_rate", &smoother::SmootherSettings::keyframe_rate)
      .def_readwrite("attach_readings", &smoother::SmootherSettings::attach_readings)
      .def_readwrite("gyro_noise", &smoother::SmootherSettings::gyro_noise)
      .def_readwrite("rotation_floor", &smoother::SmootherSettings::rotation_floor)
      .def_readwrite("sigma_gravity", &smoother::SmootherSettings::sigma_gravity)
      .def_readwrite("sigma_bias", &smoother::SmootherSettings::sigma_bias)
      .def_readwrite("sigma_time_offset", &smoother::SmootherSettings::sigma_time_offset)
      .def_readwrite("loss", &smoother::SmootherSettings::loss)
      .def_readwrite("full_weight_rate", &smoother::SmootherSettings::full_weight_rate)
      .def_readwrite("loss_scale", &smoother::SmootherSettings::loss_scale)
      .def_readwrite("max_iterations", &smoother::SmootherSettings::max_iterations)
      .def_readwrite("soft_iron_model", &smoother::SmootherSettings::soft_iron_model)
      .def_readwrite("num_threads", &smoother::SmootherSettings::num_threads)
      .def_readwrite("window_length", &smoother::SmootherSettings::window_length)
      .def_readwrite("window_iterations", &smoother::SmootherSettings::window_iterations)
      .def_readwrite("window_solve_every", &smoother::SmootherSettings::window_solve_every)
      .def_readwrite("warm_up", &smoother::SmootherSettings::warm_up)
      .def_readwrite("warm_up_V_sigma_ratio", &smoother::SmootherSettings::warm_up_V_sigma_ratio)
      .def_readwrite("frontend_V_prior_scale", &smoother::SmootherSettings::frontend_V_prior_scale)
      .def_readwrite("progress", &smoother::SmootherSettings::progress)
      .def("validate", &smoother::SmootherSettings::validate);
  py::class_<smoother::SmootherConfig, smoother::SmootherSettings> sc(
      m, "SmootherConfig", "SmootherSettings with the frontend they run on (the streaming SlidingWindowSmoother's).");
  config_class(sc);
  sc.def_readwrite("frontend", &smoother::SmootherConfig::frontend)
      .def_readwrite("estimate_time_offset", &smoother::SmootherConfig::estimate_time_offset)
      .def("validate", &smoother::SmootherConfig::validate);

  py::enum_<smoother::WorkerMode>(m, "WorkerMode",
                                  "Where the online pair's window runs: THREAD (a worker thread, the real-time\n"
                                  "arrangement) or SYNCHRONOUS (in the caller's thread at each keyframe: the same\n"
                                  "result run to run).")
      .value("THREAD", smoother::WorkerMode::kThread)
      .value("SYNCHRONOUS", smoother::WorkerMode::kSynchronous);
  py::class_<smoother::OnlineConfig> oc(m, "OnlineConfig",
                                        "The online pair (online.h): the EKF's config (calibrator), the window's\n"
                                        "(smoother), hand_back, worker mode and queue length.");
  config_class(oc);
  oc.def_readwrite("calibrator", &smoother::OnlineConfig::calibrator)
      .def_readwrite("smoother", &smoother::OnlineConfig::smoother)
      .def_readwrite("estimate_time_offset", &smoother::OnlineConfig::estimate_time_offset)
      .def_readwrite("hand_back", &smoother::OnlineConfig::hand_back)
      .def_readwrite("worker", &smoother::OnlineConfig::worker)
      .def_readwrite("queue_keyframes", &smoother::OnlineConfig::queue_keyframes)
      .def_readwrite("worker_nice", &smoother::OnlineConfig::worker_nice)
      .def("validate", &smoother::OnlineConfig::validate);
}

}  // namespace ironcal::py_bind
