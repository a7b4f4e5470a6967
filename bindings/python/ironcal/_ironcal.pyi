"""
ironcal: real-time magnetometer calibration (C++ core)
"""
from __future__ import annotations
import collections.abc
import numpy
import numpy.typing
import typing
__all__: list[str] = ['Calibrator', 'CalibratorConfig', 'ChangeDetectionConfig', 'EkfConfig', 'Loss', 'MagEkf', 'MahonyConfig', 'MahonyFilter', 'OnlineCalibrator', 'OnlineConfig', 'SlidingWindowSmoother', 'SmootherConfig', 'SmootherSettings', 'SoftIronModel', 'UpdateStatus', 'WorkerMode', 'apply', 'ellipsoid_fit', 'export_parameters', 'status_name']
class UpdateStatus:
    """
    What happened to one sample (every update returns one and counts it).
    
    Members:
    
      USED : the sample entered the estimate
    
      USED_GYRO_ONLY : IMU: gyro integrated, accelerometer not used (|a| implausible)
    
      INITIALIZED : the sample initialised the estimator
    
      SKIPPED_NON_FINITE : a NaN or Inf in the sample or its time
    
      SKIPPED_TIME_NOT_INCREASING : t <= the previous t of the same stream (backwards or duplicate)
    
      SKIPPED_REPEATED : magnetometer value identical to the previous one (held, not new)
    
      SKIPPED_NOT_INITIALIZED : magnetometer before the attitude filter is initialised
    
      GAP_REINITIALIZED : IMU: gap > max_gap; attitude re-initialised from the accelerometer
    
      GATED_DISTURBANCE : magnetometer: innovation failed the chi-square gate
    
      SATURATED : IMU: a gyro or accelerometer component at the sensor's range (clipped)
    
      SKIPPED_STUCK : IMU: the same six values as the last stuck_samples samples (not live)
    
      SKIPPED_IMPLAUSIBLE : magnetometer: calibrated magnitude outside the earth-field range, or raw > 0.1 T
    
      NUMERICAL_FAILURE : innovation covariance not positive definite; state unchanged
    
      ABSENT : per-row results only: the row had no reading of this sensor
    """
    ABSENT: typing.ClassVar[UpdateStatus]
    GAP_REINITIALIZED: typing.ClassVar[UpdateStatus]
    GATED_DISTURBANCE: typing.ClassVar[UpdateStatus]
    INITIALIZED: typing.ClassVar[UpdateStatus]
    NUMERICAL_FAILURE: typing.ClassVar[UpdateStatus]
    SATURATED: typing.ClassVar[UpdateStatus]
    SKIPPED_IMPLAUSIBLE: typing.ClassVar[UpdateStatus]
    SKIPPED_NON_FINITE: typing.ClassVar[UpdateStatus]
    SKIPPED_NOT_INITIALIZED: typing.ClassVar[UpdateStatus]
    SKIPPED_REPEATED: typing.ClassVar[UpdateStatus]
    SKIPPED_STUCK: typing.ClassVar[UpdateStatus]
    SKIPPED_TIME_NOT_INCREASING: typing.ClassVar[UpdateStatus]
    USED: typing.ClassVar[UpdateStatus]
    USED_GYRO_ONLY: typing.ClassVar[UpdateStatus]
    __members__: typing.ClassVar[dict[str, UpdateStatus]]
    @typing.overload
    def __eq__(self, other: UpdateStatus) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: UpdateStatus) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class MahonyConfig:
    """
    Improved Mahony filter settings (see mahony.h).
    """
    adaptive_kp: bool
    rest_bias_estimation: bool
    use_accelerometer: bool
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def acc_max(self) -> float:
        ...
    @acc_max.setter
    def acc_max(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def acc_min(self) -> float:
        ...
    @acc_min.setter
    def acc_min(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def acc_range(self) -> float:
        ...
    @acc_range.setter
    def acc_range(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def bias_tau(self) -> float:
        ...
    @bias_tau.setter
    def bias_tau(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def gyro_range(self) -> float:
        ...
    @gyro_range.setter
    def gyro_range(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def init_samples(self) -> int:
        ...
    @init_samples.setter
    def init_samples(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def ki(self) -> float:
        ...
    @ki.setter
    def ki(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def kp_scale(self) -> float:
        ...
    @kp_scale.setter
    def kp_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_gap(self) -> float:
        ...
    @max_gap.setter
    def max_gap(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rest_acc(self) -> float:
        ...
    @rest_acc.setter
    def rest_acc(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rest_gyro(self) -> float:
        ...
    @rest_gyro.setter
    def rest_gyro(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def rest_time(self) -> float:
        ...
    @rest_time.setter
    def rest_time(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def stuck_samples(self) -> int:
        ...
    @stuck_samples.setter
    def stuck_samples(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class SoftIronModel:
    """
    The soft-iron model (batch; the EKF's output): AUTO (the simplest the data support), FULL
    (symmetric W), DIAGONAL, SCALE (W = s*I); smoother.h.
    
    Members:
    
      AUTO
    
      FULL
    
      DIAGONAL
    
      SCALE
    """
    AUTO: typing.ClassVar[SoftIronModel]
    DIAGONAL: typing.ClassVar[SoftIronModel]
    FULL: typing.ClassVar[SoftIronModel]
    SCALE: typing.ClassVar[SoftIronModel]
    __members__: typing.ClassVar[dict[str, SoftIronModel]]
    @typing.overload
    def __eq__(self, other: SoftIronModel) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: SoftIronModel) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class EkfConfig:
    """
    12-state EKF settings (see ekf.h).
    """
    soft_iron_model: SoftIronModel
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def V0(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @V0.setter
    def V0(self, arg0: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> None:
        ...
    @property
    def V_random_walk(self) -> float | None:
        ...
    @V_random_walk.setter
    def V_random_walk(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
    @property
    def attitude_noise(self) -> float:
        ...
    @attitude_noise.setter
    def attitude_noise(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def chi2_gate(self) -> float | None:
        ...
    @chi2_gate.setter
    def chi2_gate(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
    @property
    def field_strength(self) -> float | None:
        ...
    @field_strength.setter
    def field_strength(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
    @property
    def full_weight_rate(self) -> float:
        ...
    @full_weight_rate.setter
    def full_weight_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def gyro_noise(self) -> float:
        ...
    @gyro_noise.setter
    def gyro_noise(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def init_sigma_V(self) -> float:
        ...
    @init_sigma_V.setter
    def init_sigma_V(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def init_solve_every(self) -> int:
        ...
    @init_solve_every.setter
    def init_solve_every(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def init_window(self) -> float | None:
        ...
    @init_window.setter
    def init_window(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
    @property
    def rotation_scale_noise(self) -> float:
        ...
    @rotation_scale_noise.setter
    def rotation_scale_noise(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_V0(self) -> float:
        ...
    @sigma_V0.setter
    def sigma_V0(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_m(self) -> float:
        ...
    @sigma_m.setter
    def sigma_m(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_w0_diag(self) -> float:
        ...
    @sigma_w0_diag.setter
    def sigma_w0_diag(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_w0_offdiag(self) -> float:
        ...
    @sigma_w0_offdiag.setter
    def sigma_w0_offdiag(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def w0(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[6, 1]"]:
        ...
    @w0.setter
    def w0(self, arg0: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[6, 1]"]) -> None:
        ...
    @property
    def w_random_walk(self) -> float | None:
        ...
    @w_random_walk.setter
    def w_random_walk(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
class ChangeDetectionConfig:
    """
    Persistent-change detection, re-opening and rollback (see calibrator.h).
    """
    enabled: bool
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def hold(self) -> float:
        ...
    @hold.setter
    def hold(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def long_tau(self) -> float:
        ...
    @long_tau.setter
    def long_tau(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def min_nis(self) -> float:
        ...
    @min_nis.setter
    def min_nis(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def nis_cap(self) -> float:
        ...
    @nis_cap.setter
    def nis_cap(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def quiet_sigma(self) -> float:
        ...
    @quiet_sigma.setter
    def quiet_sigma(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def ratio(self) -> float:
        ...
    @ratio.setter
    def ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def settle(self) -> float:
        ...
    @settle.setter
    def settle(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def short_tau(self) -> float:
        ...
    @short_tau.setter
    def short_tau(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class CalibratorConfig:
    """
    Filter + EKF pipeline settings (see calibrator.h).
    """
    change: ChangeDetectionConfig
    ekf: EkfConfig
    filter: MahonyConfig
    skip_repeated_mag: bool
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def field_max(self) -> float:
        ...
    @field_max.setter
    def field_max(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def field_min(self) -> float:
        ...
    @field_min.setter
    def field_min(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def mag_time_offset(self) -> float:
        ...
    @mag_time_offset.setter
    def mag_time_offset(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_mag_gap(self) -> float:
        ...
    @max_mag_gap.setter
    def max_mag_gap(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
class Loss:
    """
    Members:
    
      NONE
    
      HUBER
    
      CAUCHY
    """
    CAUCHY: typing.ClassVar[Loss]
    HUBER: typing.ClassVar[Loss]
    NONE: typing.ClassVar[Loss]
    __members__: typing.ClassVar[dict[str, Loss]]
    @typing.overload
    def __eq__(self, other: Loss) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: Loss) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class SmootherSettings:
    """
    Ceres smoother settings: keyframes, weights, loss, solver, window (smoother.h).
    """
    attach_readings: bool
    loss: Loss
    progress: bool
    soft_iron_model: SoftIronModel
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def frontend_V_prior_scale(self) -> float:
        ...
    @frontend_V_prior_scale.setter
    def frontend_V_prior_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def frontend_chi2_gate(self) -> float | None:
        ...
    @frontend_chi2_gate.setter
    def frontend_chi2_gate(self, arg0: typing.SupportsFloat | typing.SupportsIndex | None) -> None:
        ...
    @property
    def full_weight_rate(self) -> float:
        ...
    @full_weight_rate.setter
    def full_weight_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def gyro_noise(self) -> float:
        ...
    @gyro_noise.setter
    def gyro_noise(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def keyframe_rate(self) -> float:
        ...
    @keyframe_rate.setter
    def keyframe_rate(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def loss_scale(self) -> float:
        ...
    @loss_scale.setter
    def loss_scale(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def max_iterations(self) -> int:
        ...
    @max_iterations.setter
    def max_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def num_threads(self) -> int:
        ...
    @num_threads.setter
    def num_threads(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def rotation_floor(self) -> float:
        ...
    @rotation_floor.setter
    def rotation_floor(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_bias(self) -> float:
        ...
    @sigma_bias.setter
    def sigma_bias(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_gravity(self) -> float:
        ...
    @sigma_gravity.setter
    def sigma_gravity(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def sigma_time_offset(self) -> float:
        ...
    @sigma_time_offset.setter
    def sigma_time_offset(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def warm_up(self) -> float:
        ...
    @warm_up.setter
    def warm_up(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def warm_up_V_sigma_ratio(self) -> float:
        ...
    @warm_up_V_sigma_ratio.setter
    def warm_up_V_sigma_ratio(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def window_iterations(self) -> int:
        ...
    @window_iterations.setter
    def window_iterations(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def window_length(self) -> float:
        ...
    @window_length.setter
    def window_length(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> None:
        ...
    @property
    def window_solve_every(self) -> int:
        ...
    @window_solve_every.setter
    def window_solve_every(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class SmootherConfig(SmootherSettings):
    """
    SmootherSettings with the frontend they run on (the streaming SlidingWindowSmoother's).
    """
    estimate_time_offset: bool
    frontend: CalibratorConfig
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
class WorkerMode:
    """
    Where the online pair's window runs: THREAD (a worker thread, the real-time
    arrangement) or SYNCHRONOUS (in the caller's thread at each keyframe: the same
    result run to run).
    
    Members:
    
      THREAD
    
      SYNCHRONOUS
    """
    SYNCHRONOUS: typing.ClassVar[WorkerMode]
    THREAD: typing.ClassVar[WorkerMode]
    __members__: typing.ClassVar[dict[str, WorkerMode]]
    @typing.overload
    def __eq__(self, other: WorkerMode) -> bool:
        ...
    @typing.overload
    def __eq__(self, other: typing.Any) -> bool:
        ...
    def __getstate__(self) -> int:
        ...
    def __hash__(self) -> int:
        ...
    def __index__(self) -> int:
        ...
    def __init__(self, value: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __int__(self) -> int:
        ...
    @typing.overload
    def __ne__(self, other: WorkerMode) -> bool:
        ...
    @typing.overload
    def __ne__(self, other: typing.Any) -> bool:
        ...
    def __repr__(self) -> str:
        ...
    def __setstate__(self, state: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    def __str__(self) -> str:
        ...
    @property
    def name(self) -> str:
        ...
    @property
    def value(self) -> int:
        ...
class OnlineConfig:
    """
    The online pair (online.h): the EKF's config (calibrator), the window's
    (smoother), hand_back, worker mode and queue length.
    """
    calibrator: CalibratorConfig
    estimate_time_offset: bool
    hand_back: bool
    smoother: SmootherSettings
    worker: WorkerMode
    def __init__(self, **kwargs) -> None:
        ...
    def __repr__(self) -> str:
        ...
    def validate(self) -> None:
        ...
    @property
    def queue_keyframes(self) -> int:
        ...
    @queue_keyframes.setter
    def queue_keyframes(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
    @property
    def worker_nice(self) -> int:
        ...
    @worker_nice.setter
    def worker_nice(self, arg0: typing.SupportsInt | typing.SupportsIndex) -> None:
        ...
class MahonyFilter:
    """
    Improved Mahony filter, one IMU sample at a time.
    """
    def __init__(self, config: MahonyConfig = ...) -> None:
        ...
    def attitude_at(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[4, 1]"]:
        ...
    def kp_for(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> float:
        ...
    def rotation_at(self, arg0: typing.SupportsFloat | typing.SupportsIndex) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[4, 1]"]:
        """
        The rotation the gyro measured (less the rest-estimated bias, no accelerometer corrections) at t, w x y z: what the EKF's dR is taken from.
        """
    def update(self, t: typing.SupportsFloat | typing.SupportsIndex, gyr: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], acc: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    @property
    def gyro_bias(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def initialized(self) -> bool:
        ...
    @property
    def q_es(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[4, 1]"]:
        ...
class MagEkf:
    """
    The 12-state EKF; outputs in the configured gauge.
    """
    def __init__(self, config: EkfConfig = ...) -> None:
        ...
    def calibrate(self, Bp: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    def predict(self, dR: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"], dt: typing.SupportsFloat | typing.SupportsIndex, extra_var_theta: typing.SupportsFloat | typing.SupportsIndex = 0.0) -> bool:
        ...
    def update(self, Bp: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    @property
    def Bc(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def P(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[12, 12]"]:
        ...
    @property
    def P_internal(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[12, 12]"]:
        ...
    @property
    def V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def W(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def converged(self) -> bool:
        """
        Whether every 1-σ of V is below init_sigma_V.
        """
    @property
    def determined(self) -> bool:
        """
        Whether the estimate stands on the data (calibrate() uses it), not on the prior.
        """
    @property
    def initialized(self) -> bool:
        ...
    @property
    def sigma_V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def sigma_W(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def x_internal(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[12, 1]"]:
        ...
class Calibrator:
    """
    Streaming filter + EKF, one sample at a time (IMU and magnetometer asynchronous, each
    in time order). Units: t in s, gyr in rad/s, acc in m/s², mag in µT.
    """
    def __init__(self, config: CalibratorConfig = ...) -> None:
        ...
    def calibrate(self, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        """
        W⁻¹(mag − V) in µT with the current estimate (the prior W0, V0 until V is determined).
        """
    def update_imu(self, t: typing.SupportsFloat | typing.SupportsIndex, gyr: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], acc: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        """
        One IMU sample: t (s), gyr (3,) rad/s, acc (3,) m/s². Returns its UpdateStatus; never raises.
        """
    def update_mag(self, t: typing.SupportsFloat | typing.SupportsIndex, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        """
        One raw magnetometer reading: t (s, the reading's stamp), mag (3,) µT. Returns its UpdateStatus;
        never raises.
        """
    @property
    def V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        """
        Hard iron V (3,), µT.
        """
    @property
    def W(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        """
        Soft iron W (3, 3), the result's gauge.
        """
    @property
    def covariance(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[12, 12]"]:
        """
        12×12 covariance, state order [Bc (µT), W11 W22 W33 W12 W13 W23, V (µT)].
        """
    @property
    def ekf(self) -> MagEkf:
        """
        The EKF (W, V, covariance, determined()).
        """
    @property
    def filter(self) -> MahonyFilter:
        """
        The attitude filter (q_es [w x y z], gyro_bias rad/s).
        """
class SlidingWindowSmoother:
    """
    Streaming Ceres sliding window over keyframes (smoother.h). Units: t in s,
    gyr in rad/s, acc in m/s², mag in µT; W, V (µT) and covariance as Calibrator's.
    Started afresh at each change of surroundings its frontend detects (restarts).
    """
    def __init__(self, config: SmootherConfig = ...) -> None:
        ...
    def calibrate(self, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        """
        W⁻¹(mag − V) in µT: the window's estimate once a solve has warmed up and fits the window's
        readings better than the frontend EKF's calibration (window_output), else the frontend's.
        """
    def finish(self) -> None:
        ...
    def update_imu(self, t: typing.SupportsFloat | typing.SupportsIndex, gyr: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], acc: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    def update_mag(self, t: typing.SupportsFloat | typing.SupportsIndex, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    @property
    def V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def W(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def covariance(self) -> typing.Any:
        ...
    @property
    def gyro_bias(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def has_estimate(self) -> bool:
        ...
    @property
    def restarted_at(self) -> float:
        """
        s: the current window's first keyframe (-inf without a restart).
        """
    @property
    def restarts(self) -> int:
        """
        Windows started afresh at a change the frontend detected (0: one window throughout).
        """
    @property
    def window_output(self) -> bool:
        """
        Whether calibrate() uses the window's estimate (else the frontend EKF's).
        """
class OnlineCalibrator:
    """
    The online pair (online.h): the EKF updates per sample, the Ceres window runs beside it (a worker
    thread by default) and hands its W, V back. Units as Calibrator's. update_imu / update_mag never
    block on the worker; feed() takes whole arrays (rows of a log) with the GIL released; finish() ends
    the stream (waits for the worker's last solve and applies it).
    """
    def __init__(self, config: typing.Any = None) -> None:
        ...
    def calibrate(self, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        """
        W⁻¹(mag − V) in µT with the EKF's current calibration.
        """
    def feed(self, t: typing.Any, gyr: typing.Any, acc: typing.Any, mag: typing.Any) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[m, n]"]:
        """
        Rows of a log (as calibrate's arrays) in order; returns (N, 3) calibrated readings with the EKF's
        calibration at each row (NaN where none).
        """
    def finish(self) -> None:
        ...
    def update_imu(self, t: typing.SupportsFloat | typing.SupportsIndex, gyr: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], acc: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    def update_mag(self, t: typing.SupportsFloat | typing.SupportsIndex, mag: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"]) -> UpdateStatus:
        ...
    @property
    def V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
    @property
    def W(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 3]"]:
        ...
    @property
    def counts(self) -> dict:
        """
        What went between the EKF and the window (the result's hand_backs).
        """
    @property
    def covariance(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[12, 12]"]:
        ...
    @property
    def sigma_V(self) -> typing.Annotated[numpy.typing.NDArray[numpy.float64], "[3, 1]"]:
        ...
def _calibrate(arg0: typing.Any, arg1: typing.Any, arg2: typing.Any, arg3: typing.Any, arg4: str, arg5: CalibratorConfig, arg6: typing.SupportsFloat | typing.SupportsIndex | None, arg7: SmootherSettings, arg8: typing.Any, arg9: bool, arg10: bool, arg11: bool, arg12: bool, arg13: typing.SupportsFloat | typing.SupportsIndex, arg14: typing.SupportsFloat | typing.SupportsIndex, arg15: bool) -> tuple:
    ...
def _calibrate_joint(arg0: list, arg1: collections.abc.Sequence[str], arg2: CalibratorConfig, arg3: typing.SupportsFloat | typing.SupportsIndex | None, arg4: SmootherSettings, arg5: bool, arg6: bool) -> tuple:
    ...
def _load_csv(arg0: str, arg1: collections.abc.Mapping[str, str], arg2: str | None, arg3: str | None, arg4: str | None, arg5: str | None, arg6: bool) -> dict:
    ...
def _run_calibrator(arg0: typing.Any, arg1: typing.Any, arg2: typing.Any, arg3: typing.Any, arg4: CalibratorConfig) -> dict:
    ...
def _simulate(arg0: str, arg1: typing.SupportsFloat | typing.SupportsIndex, arg2: typing.SupportsFloat | typing.SupportsIndex, arg3: typing.SupportsInt | typing.SupportsIndex, arg4: typing.SupportsFloat | typing.SupportsIndex, arg5: typing.SupportsFloat | typing.SupportsIndex, arg6: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], arg7: typing.SupportsFloat | typing.SupportsIndex, arg8: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"] | None, arg9: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"] | None, arg10: typing.SupportsFloat | typing.SupportsIndex, arg11: typing.SupportsFloat | typing.SupportsIndex) -> dict:
    ...
def apply(W: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"], V: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], mag: typing.Any) -> numpy.typing.NDArray[numpy.float64]:
    """
    W⁻¹(mag − V) row by row (NaN rows stay NaN).
    """
def ellipsoid_fit(mag: typing.Any, field_strength: typing.SupportsFloat | typing.SupportsIndex | None = None) -> dict:
    """
    Ellipsoid fit (Li & Griffiths' algebraic fit refining to a geometric fit weighted by coverage) → W, V,
    field strength, gauge and cov_wV (9×9, [W11 W22 W33 W12 W13 W23, V]; None if singular).
    """
def export_parameters(W: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 3]"], V: typing.Annotated[numpy.typing.ArrayLike, numpy.float64, "[3, 1]"], field_strength: typing.SupportsFloat | typing.SupportsIndex, format: str) -> dict:
    """
    The calibration as another tool's parameters (format: fusion, matlab, ardupilot, px4), in its
    names and units; conventions in the README and io/include/ironcal/export.h.
    """
def status_name(arg0: UpdateStatus) -> str:
    ...
