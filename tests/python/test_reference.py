"""The C++ filter and EKF against the independent NumPy reference
(ironcal.reference), sample by sample."""
import numpy as np
import pytest

import ironcal
from ironcal import reference
from conftest import TABLE2_V, TABLE2_W, distort, rows


def compare(log, config, rtol, rtol_end=1e-9):
    cpp = ironcal.run_calibrator(log.t, log.gyr, log.acc, log.mag, config)
    ref = reference.run_calibrator(log.t, log.gyr, log.acc, log.mag, config)
    assert cpp["mag_status"] == ref["mag_status"]
    assert cpp["imu_status"] == ref["imu_status"]
    started = ~np.isnan(cpp["x"][:, 0])
    assert started.sum() > 100
    assert np.array_equal(started, ~np.isnan(ref["x"][:, 0]))
    np.testing.assert_allclose(cpp["q_es"], ref["q_es"], rtol=0, atol=1e-12)
    x_c, x_r = cpp["x"][started], ref["x"][started]
    P_c, P_r = cpp["P"][started], ref["P"][started]
    # Relative to the size of each row's state and covariance (elementwise
    # relative error is meaningless for off-diagonal terms near zero).
    ex = np.abs(x_c - x_r).max(axis=1) / np.abs(x_r).max(axis=1)
    eP = np.abs(P_c - P_r).max(axis=(1, 2)) / np.abs(P_r).max(axis=(1, 2))
    assert ex.max() < rtol, f"state differs by {ex.max():.2e} (row {ex.argmax()})"
    assert eP.max() < rtol, f"covariance differs by {eP.max():.2e} (row {eP.argmax()})"
    tail = slice(int(0.9 * len(ex)), None)
    assert ex[tail].max() < rtol_end and eP[tail].max() < rtol_end, (ex[tail].max(), eP[tail].max())
    return ex.max(), eP.max()


def configs():
    plain = ironcal.CalibratorConfig()
    plain.ekf.init_window = None  # plain EKF start (paper)
    plain.ekf.full_weight_rate = 0.0  # and every reading weighs 1 (paper)
    window = ironcal.CalibratorConfig()  # default: start-up window
    gated = ironcal.CalibratorConfig(mag_time_offset=0.012)
    gated.ekf.chi2_gate = 16.27
    gated.ekf.V_random_walk = 0.01
    return {"plain": plain, "window": window, "offset+gate+walk": gated}


# Same float64 maths in another order (Eigen vs NumPy, the window's 13×13
# moment matrix vs explicit sums, Eigen's vs Shepperd's quaternion of a
# matrix): differences start at ~1e-16 and stay below 1e-9 through the plain
# EKF recursion. The start-up window's first solves are ill-conditioned — a
# few epochs, or a rest, leave V nearly free: condition numbers of the
# normal matrix up to ~1e9 — so there the two solutions agree only to
# cond·ε ≈ 1e-7..1e-6 (measured up to 2.5e-6 in P on BROAD's rest); that
# difference then travels through the recursion and decays slowly as data
# arrive (measured 2e-12..4e-8 over the last 10 % of the simulated logs,
# 4e-7 in P on the BROAD piece).
TOLERANCE = {"plain": (1e-9, 1e-9), "window": (1e-5, 1e-6), "offset+gate+walk": (1e-5, 1e-6)}


@pytest.mark.parametrize("name", list(configs()))
def test_real_broad_log_sample_by_sample(broad02, name):
    log = distort(rows(broad02, 35.0, 52.0), TABLE2_W, TABLE2_V)  # 5 s rest, then motion
    compare(log, configs()[name], *TOLERANCE[name])


@pytest.mark.parametrize("scenario", ["figure8", "phone_call", "walking"])
@pytest.mark.parametrize("name", list(configs()))
def test_simulated_logs_sample_by_sample(scenario, name):
    log = ironcal.simulate(scenario, duration=12.0, seed=3, gyro_bias=(0.005, -0.003, 0.004))
    compare(log, configs()[name], *TOLERANCE[name])


def test_gyro_only_filter_matches():
    log = ironcal.simulate("shaking", duration=6.0, seed=4)
    cfg = ironcal.CalibratorConfig()
    cfg.filter.use_accelerometer = False
    compare(log, cfg, *TOLERANCE["window"])
