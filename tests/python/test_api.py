"""The Python API: batch vs streaming, the Ceres batch vs scipy, and bad input."""
import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

import ironcal
from conftest import DATA, TABLE2_V, TABLE2_W, distort, rows


def stream(log, config):
    cal = ironcal.Calibrator(config)
    out = np.full((len(log.t), 3), np.nan)
    for i in range(len(log.t)):
        if not np.isnan(log.gyr[i]).all():
            cal.update_imu(log.t[i], log.gyr[i], log.acc[i])
        if not np.isnan(log.mag[i]).all():
            cal.update_mag(log.t[i], log.mag[i])
            if cal.ekf.initialized:
                out[i] = cal.calibrate(log.mag[i])
    return cal, out


def test_streaming_and_batch_give_identical_results(broad02):
    log = distort(rows(broad02, 35.0, 60.0), TABLE2_W, TABLE2_V)
    cfg = ironcal.CalibratorConfig()
    cfg.ekf.field_strength = 44.3
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, config=cfg, mag_time_offset=0.0)
    cal, out = stream(log, cfg)
    # The same C++ loop, called row by row from Python: bit-identical, except
    # that the whole-log result holds |Bc| = F over all the readings it used
    # (the streaming EKF at its last epoch): W differs by a scale only.
    np.testing.assert_array_equal(r.V, cal.V)
    np.testing.assert_allclose(r.W / np.cbrt(np.linalg.det(r.W)), cal.W / np.cbrt(np.linalg.det(cal.W)),
                               rtol=1e-12, atol=1e-12)
    assert abs(np.cbrt(np.linalg.det(r.W) / np.linalg.det(cal.W)) - 1) < 0.01
    np.testing.assert_array_equal(r.cal, out)
    assert r.usable
    assert cal.ekf.determined and cal.ekf.converged
    # A tenth of a second in (at rest), the estimate is the prior's: not determined.
    first, _ = stream(distort(rows(broad02, 35.0, 35.1), TABLE2_W, TABLE2_V), cfg)
    assert first.ekf.initialized and not first.ekf.determined and not first.ekf.converged


def test_history_ends_at_the_result(broad02):
    log = distort(rows(broad02, 35.0, 60.0), TABLE2_W, TABLE2_V)
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, field_strength=44.3, history=True, mag_time_offset=0.0)
    h = r.history
    assert h["w"].shape == (len(log.t), 6) and h["V"].shape == (len(log.t), 3)
    last = np.where(~np.isnan(h["V"][:, 0]))[0][-1]
    np.testing.assert_allclose(h["V"][last], r.V, rtol=0, atol=1e-12)
    # The history holds the filter's own σ; the result's carries the inflation
    # for correlated residuals, which real readings have.
    assert r.sigma_inflation > 1.5
    np.testing.assert_allclose(h["sigma_V"][last] * r.sigma_inflation, r.sigma_V, rtol=1e-12)
    # The σ of V shrinks as the motion reveals it.
    first = np.where(~np.isnan(h["V"][:, 0]))[0][0]
    assert (h["sigma_V"][last] < 0.1 * h["sigma_V"][first]).all()


def test_result_fields_and_methods(broad02):
    log = distort(rows(broad02, 35.0, 85.0), TABLE2_W, TABLE2_V)
    for method in ["ekf", "gyro-ekf", "ellipsoid", "batch"]:
        r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method=method, field_strength=44.3, ref_q=log.ref_q)
        assert r.usable, (method, r.message)
        assert r.cal.shape == (len(log.t), 3)
        assert len(r.mag_status) == len(log.t)
        assert r.samples_used + r.samples_skipped == int((~np.isnan(log.mag).all(axis=1)).sum())
        assert r.rms_after < 1.3 * 0.85, method
        assert r.world_rms_angle_deg_after < 3.0
    rb = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="batch", field_strength=44.3)
    assert rb.gyro_bias.shape == (3,)
    tq = rb.trajectory_q
    assert tq.shape == (len(rb.trajectory_t), 4) and len(tq) > 900  # 20 Hz over 50 s
    np.testing.assert_allclose(np.linalg.norm(tq, axis=1), 1.0, atol=1e-12)
    assert np.linalg.norm(rb.earth_field) == pytest.approx(44.3, abs=0.1)
    assert abs(rb.earth_field[0]) < 0.01  # heading gauge: no east component
    assert 0.008 < rb.mag_time_offset < 0.016


def test_configs_mirror_cpp_defaults():
    e = ironcal.EkfConfig()
    assert e.sigma_m == pytest.approx(np.sqrt(0.7), rel=1e-5)
    assert e.field_strength is None and e.init_window == 600.0
    assert ironcal.MahonyConfig().kp_scale == 0.1 and ironcal.MahonyConfig().ki == 0.0
    c = ironcal.EkfConfig(sigma_m=1.5, field_strength=44.3)
    assert c.sigma_m == 1.5 and c.field_strength == 44.3
    assert "sigma_m=1.5" in repr(c)
    with pytest.raises(TypeError, match="unknown field 'sigma'"):
        ironcal.EkfConfig(sigma=1.0)
    with pytest.raises(ValueError, match=r"EkfConfig.sigma_m must be > 0 \(got -1"):
        ironcal.EkfConfig(sigma_m=-1.0).validate()


def test_ceres_oracle_batch_agrees_with_scipy():
    # A small problem both can state exactly: attitudes held at the truth,
    # keyframe readings only, no robust loss, time offset and bias held. The
    # unknowns are m_e, w, V; residuals: magnetometer, the w and V priors,
    # the field-strength and heading-free gauge (|m_e| = F). Every keyframe
    # weighs 1 (full_weight_rate 0), as the SciPy cost below states it.
    log = ironcal.simulate("phone_call", duration=10.0, seed=2, mag_rate=20.0, imu_rate=100.0)
    sc = ironcal.SmootherSettings(attach_readings=False, loss=ironcal.Loss.NONE,
                                keyframe_rate=20.0, full_weight_rate=0.0)
    F = 52.6
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="batch", field_strength=F,
                          smoother_config=sc, ref_q=log.ref_q, hold_reference_attitude=True,
                          mag_time_offset=0.0)
    assert r.usable, r.message
    # The readings the batch used (the first 0.2 s wait for the filter's initial tilt).
    m = np.isin(r.mag_status, ["used", "initialized"])
    assert m.sum() > 190
    Bp, q = log.mag[m], log.ref_q[m]
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # SciPy is scalar-last
    e = ironcal.EkfConfig()
    sm = ironcal.EkfConfig().sigma_m

    def W_of(w):
        return np.array([[w[0], w[3], w[4]], [w[3], w[1], w[5]], [w[4], w[5], w[2]]])

    def residuals(p):
        m_e, w, V = p[:3], p[3:9], p[9:]
        Bc = np.einsum("nji,j->ni", R, m_e)  # R_esᵀ·m_e
        res = ((Bc @ W_of(w).T + V - Bp) / sm).ravel()
        prior = np.r_[(w[:3] - 1) / e.sigma_w0_diag, w[3:] / e.sigma_w0_offdiag, V / e.sigma_V0]
        gauge = (np.linalg.norm(m_e) - F) * 1e3 / F
        return np.r_[res, prior, gauge]

    x0 = np.r_[0.0, 30.0, -43.0, 1, 1, 1, 0, 0, 0, 0, 0, 0]
    s = least_squares(residuals, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    # Both minimise the same cost: SciPy to round-off, the batch until an
    # iteration lowers chi2 by less than 0.01 (its stop rule, a last step of
    # ~0.1 sigma and the estimate far closer). So they agree to the 0.005 sigma
    # the design states for that rule, sigma from the Jacobian at SciPy's
    # optimum (measured here: 0.001 sigma).
    sd = np.sqrt(np.diag(np.linalg.inv(s.jac.T @ s.jac)))
    assert np.all(np.abs(r.V - s.x[9:]) <= 0.005 * sd[9:]), ((r.V - s.x[9:]) / sd[9:])
    w_batch = r.W[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    assert np.all(np.abs(w_batch - s.x[3:9]) <= 0.005 * sd[3:9]), ((w_batch - s.x[3:9]) / sd[3:9])


def test_ellipsoid_fit_is_the_optimum_of_its_stated_objective_with_its_covariance():
    # The design's objective, in SciPy: min sum w_i (|W^-1 (Bp - V)| / F - 1)^2, w_i = 1 / the
    # readings in the reading's cell of a 20 x 20 equal-area grid of directions.
    from scipy.optimize import least_squares
    log = ironcal.simulate("figure8", duration=20.0, seed=5)
    m = log.mag[~np.isnan(log.mag).all(axis=1)]
    f = ironcal.ellipsoid_fit(m, 52.6)
    W, V = np.asarray(f["W"]), np.asarray(f["V"])
    u = np.linalg.solve(W, (m - V).T).T
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    a = np.clip(((np.arctan2(u[:, 1], u[:, 0]) + np.pi) / (2 * np.pi) * 20).astype(int), 0, 19)
    e = np.clip(((u[:, 2] + 1) / 2 * 20).astype(int), 0, 19)
    _, inv, cnt = np.unique(a * 20 + e, return_inverse=True, return_counts=True)
    sw = np.sqrt(1.0 / cnt[inv])
    iu = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])

    def residual(p):
        Wp = np.zeros((3, 3))
        Wp[iu] = p[:6]
        Wp[iu[1], iu[0]] = p[:6]
        return sw * (np.linalg.norm(np.linalg.solve(Wp, (m - p[6:]).T), axis=0) / 52.6 - 1.0)

    s = least_squares(residual, np.r_[W[iu], V], x_scale="jac")
    sd = np.sqrt(np.diag(np.asarray(f["cov_wV"])))
    assert np.all(np.abs(s.x - np.r_[W[iu], V]) <= 0.05 * sd), (s.x - np.r_[W[iu], V]) / sd
    # The σ of V: the spread of V over noise draws is of that size (the C++ test runs 30 draws).
    assert np.all((sd[6:] > 0.02) & (sd[6:] < 0.5)), sd


def test_batch_soft_iron_model_in_python_and_in_the_result():
    # 6 s of a phone call, hard iron only: too little motion for nine parameters.
    log = ironcal.simulate("phone_call", duration=6.0, seed=2, W=np.eye(3))
    args = (log.t, log.gyr, log.acc, log.mag)
    auto = ironcal.calibrate(*args, method="batch", field_strength=52.6)
    sc = ironcal.SmootherSettings()
    sc.soft_iron_model = ironcal.SoftIronModel.DIAGONAL
    diag = ironcal.calibrate(*args, method="batch", field_strength=52.6, smoother_config=sc)
    assert auto.soft_iron_model in ("scale", "diagonal") and auto.chi2_anisotropy is not None
    assert diag.soft_iron_model == "diagonal" and diag.chi2_anisotropy is None
    W = np.asarray(diag.W)
    assert np.abs(W[[0, 0, 1], [1, 2, 2]]).max() < 1e-5


def test_ellipsoid_fit_apply_and_loader(broad02):
    log = ironcal.simulate("figure8", duration=30.0, sigma_m=0.0)
    m = log.mag[~np.isnan(log.mag).all(axis=1)]
    f = ironcal.ellipsoid_fit(m, 52.6)
    np.testing.assert_allclose(f["W"], log.truth["W"], atol=1e-9)
    np.testing.assert_allclose(f["V"], log.truth["V"], atol=1e-7)
    cal = ironcal.apply(f["W"], f["V"], m)
    np.testing.assert_allclose(np.linalg.norm(cal, axis=1), 52.6, atol=1e-7)
    assert broad02.t.shape == (14286,) and broad02.ref_q.shape == (14286, 4)
    with pytest.raises(ValueError, match="at least 10 points"):
        ironcal.ellipsoid_fit(m[:5])
    with pytest.raises(ValueError, match="cannot open"):
        ironcal.load_csv(DATA / "missing.csv")


@pytest.fixture
def small():
    log = ironcal.simulate("figure8", duration=2.0)
    return log.t, log.gyr, log.acc, log.mag


def test_loader_reads_other_layouts_and_units(tmp_path):
    p = tmp_path / "xio.csv"
    p.write_text("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
                 "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)\n"
                 "0,180,0,0,0,0,1,15,0.4,-41\n")
    log = ironcal.load_csv(p)
    assert log.gyr[0, 0] == pytest.approx(np.pi) and log.acc[0, 2] == pytest.approx(9.80665)
    q = tmp_path / "custom.csv"
    q.write_text("ms,wx,wy,wz,fx,fy,fz,bx,by,bz\n1500,0,0,0,0,0,9.8,20000,0,-40000\n")
    cols = dict(zip(["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"], q.read_text().split("\n")[0].split(",")))
    log = ironcal.load_csv(q, columns=cols, time_unit="ms", mag_unit="nT")
    assert log.t[0] == 1.5 and log.mag[0, 0] == pytest.approx(20.0)
    with pytest.raises(ValueError, match="likely unit mistake.*nT or mG"):
        ironcal.load_csv(q, columns=cols, time_unit="ms")


def test_bad_input_raises_value_error_naming_the_argument(small):
    t, gyr, acc, mag = small
    cases = [
        ((t, gyr[:, :2], acc, mag), r"gyr must have shape \(N, 3\) \(got \(\d+, 2\)\)"),
        ((t, gyr, acc[:-1], mag), r"acc has \d+ rows but t has \d+"),
        ((t, gyr, acc, mag.astype(str)), r"mag must hold numbers"),
        ((t.reshape(-1, 1), gyr, acc, mag), r"t must have shape \(N,\)"),
        ((np.r_[t[:5], t[3], t[6:]], gyr, acc, mag), r"t\[5\] = .* is not after t\[4\]"),
        ((np.where(np.arange(len(t)) == 7, np.nan, t), gyr, acc, mag), r"t\[7\] is not finite"),
    ]
    bad_mag = mag.copy()
    bad_mag[10, 1] = np.inf
    cases.append(((t, gyr, acc, bad_mag), r"mag\[10\] is not finite"))
    half = mag.copy()
    half[12, 0] = np.nan
    cases.append(((t, gyr, acc, half), r"mag\[12\] is not finite"))
    for args, msg in cases:
        with pytest.raises(ValueError, match=msg):
            ironcal.calibrate(*args)
    with pytest.raises(ValueError, match="method must be one of"):
        ironcal.calibrate(t, gyr, acc, mag, method="kalman")
    with pytest.raises(ValueError, match="mag_time_offset"):
        ironcal.calibrate(t, gyr, acc, mag, mag_time_offset="later")
    with pytest.raises(ValueError, match="W is singular"):
        ironcal.apply(np.zeros((3, 3)), np.zeros(3), mag[~np.isnan(mag).all(axis=1)])
    with pytest.raises(ValueError, match="duration must be > 0"):
        ironcal.simulate("figure8", duration=-1.0)


def test_absent_rows_are_nan_rows(small):
    t, gyr, acc, mag = small
    r = ironcal.calibrate(t, gyr, acc, mag)
    assert r.usable
    gone = mag.copy()
    gone[::2] = np.nan  # every other row has no magnetometer reading
    r2 = ironcal.calibrate(t, gyr, acc, gone)
    assert r2.mag_status[0] == "absent" and np.isnan(r2.cal[0]).all()
    assert r2.samples_used + r2.samples_skipped == int((~np.isnan(gone).all(axis=1)).sum())


def test_streaming_smoother_and_filter():
    log = ironcal.simulate("figure8", duration=12.0)
    sw = ironcal.SlidingWindowSmoother(ironcal.SmootherConfig(attach_readings=False))
    f = ironcal.MahonyFilter()
    for i in range(len(log.t)):
        if not np.isnan(log.gyr[i]).all():
            sw.update_imu(log.t[i], log.gyr[i], log.acc[i])
            f.update(log.t[i], log.gyr[i], log.acc[i])
        if not np.isnan(log.mag[i]).all():
            sw.update_mag(log.t[i], log.mag[i])
    sw.finish()
    assert sw.has_estimate
    assert np.linalg.norm(sw.V - log.truth["V"]) < 0.5
    assert sw.covariance.shape == (9, 9)
    q = f.q_es
    assert q.shape == (4,) and abs(np.linalg.norm(q) - 1) < 1e-12


def test_streaming_smoother_starts_afresh_when_a_magnet_is_put_on():
    # A magnet put on at 30 s, in motion: the frontend re-opens, the window restarts there, and its
    # V is the new hard iron.
    log = ironcal.simulate("figure8", duration=60.0, seed=4)
    dV = np.array([12.0, -6.0, 9.0])
    sw = ironcal.SlidingWindowSmoother()
    used = {}
    for i in range(len(log.t)):
        if not np.isnan(log.gyr[i]).all():
            sw.update_imu(log.t[i], log.gyr[i], log.acc[i])
        if not np.isnan(log.mag[i]).all():
            sw.update_mag(log.t[i], log.mag[i] + (dV if log.t[i] >= 30.0 else 0.0))
            used[log.t[i]] = sw.window_output
    sw.finish()
    assert sw.restarts >= 1
    assert 29.5 < sw.restarted_at < 32.0
    # From the restart (once the change is detected) the output is the frontend's until the new window
    # spans 2 s of keyframes (warm_up) and fits better, then the window's.
    assert used[max(t for t in used if t < 30.0)]
    t_back = min(t for t in used if t > 30.0 and not used[t])
    assert t_back < 32.0
    assert not any(used[t] for t in used if t_back <= t < sw.restarted_at + 2.0)
    assert used[max(used)]
    assert sw.has_estimate
    assert np.linalg.norm(sw.V - (log.truth["V"] + dV)) < 0.5


def test_result_carries_the_quality_report_and_exports(broad02):
    r = ironcal.calibrate(broad02.t, broad02.gyr, broad02.acc, broad02.mag, field_strength=44.3,
                          mag_time_offset=0.0125)
    q = r.quality
    assert q["verdict"] in ("good", "limited")
    assert q["rms_residual"] == pytest.approx(r.rms_after)
    assert 0.0 < q["coverage"] <= 1.0
    assert q["heading_sigma_deg_rms"] is not None and q["heading_sigma_deg_rms"] > 0.0
    assert r.cov_wV.shape == (9, 9)
    np.testing.assert_allclose(np.sqrt(np.diag(r.cov_wV))[6:], r.sigma_V, rtol=1e-9)
    # PX4: S (data - OFF) in gauss reproduces W^-1 (Bp - V).
    p = ironcal.export_parameters(r.W, r.V, r.field_strength, "px4")
    off = np.array([p["CAL_MAG0_XOFF"], p["CAL_MAG0_YOFF"], p["CAL_MAG0_ZOFF"]])
    np.testing.assert_allclose(off * 100.0, r.V)
    assert p["CAL_MAG0_XODIAG"] == pytest.approx(np.linalg.inv(r.W)[0, 1])
    with pytest.raises(ValueError, match="unknown export format"):
        ironcal.export_parameters(r.W, r.V, r.field_strength, "qgc")


def test_change_detection_reports_events_and_can_be_turned_off():
    s = ironcal.simulate("figure8", duration=120.0, seed=4)
    mag = s.mag.copy()
    after = s.t >= 60.0
    mag[after] += np.array([12.0, -6.0, 9.0])
    r = ironcal.calibrate(s.t, s.gyr, s.acc, mag, field_strength=52.6, mag_time_offset=0.0)
    kinds = [e["kind"] for e in r.change_events]
    assert kinds[:2] == ["reopened", "accepted"]
    assert 60.0 < r.change_events[0]["t"] < 62.0
    np.testing.assert_allclose(r.V, s.truth["V"] + [12.0, -6.0, 9.0], atol=0.3)
    cfg = ironcal.CalibratorConfig()
    cfg.change.enabled = False
    r_off = ironcal.calibrate(s.t, s.gyr, s.acc, mag, field_strength=52.6, mag_time_offset=0.0, config=cfg)
    assert r_off.change_events == []
    assert np.linalg.norm(r_off.V - (s.truth["V"] + [12.0, -6.0, 9.0])) > 1.0
    bad = ironcal.ChangeDetectionConfig()
    bad.hold = 0.0
    cfg.change = bad
    with pytest.raises(ValueError, match="ChangeDetectionConfig"):
        ironcal.calibrate(s.t, s.gyr, s.acc, mag, config=cfg)


def test_integer_arrays_are_converted_as_documented():
    log = ironcal.simulate("figure8", duration=20.0, seed=3)
    mag = np.round(log.mag)  # whole µT: representable as integers
    rows = ~np.isnan(mag).any(axis=1)
    c = ironcal.calibrate(log.t[rows], log.gyr[rows], log.acc[rows], mag[rows].astype(np.int32), mag_time_offset=0.0)
    d = ironcal.calibrate(log.t[rows], log.gyr[rows], log.acc[rows], mag[rows], mag_time_offset=0.0)
    np.testing.assert_array_equal(c.V, d.V)
    np.testing.assert_array_equal(c.cal, d.cal)


def test_result_repr_is_one_line():
    log = ironcal.simulate("figure8", duration=20.0, seed=3)
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, mag_time_offset=0.0)
    assert "\n" not in repr(r) and len(repr(r)) < 300 and "usable=True" in repr(r)
    assert r.units["V"] == "uT" and "quality" in r.fields()


def test_smoother_settings_have_one_place():
    log = ironcal.simulate("figure8", duration=20.0, seed=3)
    sc = ironcal.SmootherConfig()
    sc.frontend.ekf.sigma_m = 2.0
    with pytest.raises(ValueError, match="give config= and mag_time_offset="):
        ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, method="batch", smoother_config=sc)


def test_result_copies_and_pickles():
    import copy
    import pickle

    log = ironcal.simulate("figure8", duration=10.0, seed=3)
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, mag_time_offset=0.0)
    for c in (copy.deepcopy(r), pickle.loads(pickle.dumps(r))):
        np.testing.assert_array_equal(c.V, r.V)
        np.testing.assert_array_equal(c.cal, r.cal)
        assert c.units == r.units and c.quality["verdict"] == r.quality["verdict"]
