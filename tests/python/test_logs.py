"""Flight logs: the shared PX4 ULogs, DataFlash logs and ROS 1 / ROS 2 bags
written from a shared BROAD trial (read back through pymavlink and rosbags),
the vehicle calibration undone and re-applied, the vehicles' parameters, the
world magnetic model, and the installed `ironcal` command on all of them."""

import json
import os
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest

import ironcal
from ironcal import command, field_model, logs
from ironcal.logs import _dataflash, _px4

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import flightlog_writers as fw  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
ULOG = ROOT / "tests" / "data" / "ulog"
TRIAL = ROOT / "tests" / "data" / "broad02_slow_rotation_35-85s.csv"
SHARED_ULOG = ROOT.parent / "shared" / "data" / "ulog"


def ulogs():
    found = sorted(ULOG.glob("*.ulg"))
    if SHARED_ULOG.is_dir():
        names = {p.name for p in found}
        found += sorted(p for p in SHARED_ULOG.glob("*.ulg") if p.name not in names)
    return found


def ironcal_cmd(*args, rc=None):
    exe = shutil.which("ironcal")
    assert exe, "the installed ironcal command is not on PATH (pip install .)"
    p = subprocess.run([exe, *map(str, args)], capture_output=True, text=True)
    assert rc is None or p.returncode == rc, f"ironcal {' '.join(map(str, args))}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    return p


@pytest.fixture(scope="module")
def trial():
    return ironcal.load_csv(TRIAL)


# ---- ULog -------------------------------------------------------------------

@pytest.mark.parametrize("path", ulogs(), ids=lambda p: p.name)
def test_every_ulog_reads_with_each_magnetometer_its_source_and_rate(path):
    got = logs.load_logs(path)
    assert got and logs.detect_format(path) == "ulog"
    for lg in got:
        i = lg.info
        assert i["format"] == "ulog" and i["device"] and i["mag_source"] and i["mag_rate_hz"] > 0
        assert i["imu_rate_hz"] > 100 and "undone" in i
        assert np.all(np.diff(lg.t) > 0)
        m = lg.mag[~np.isnan(lg.mag[:, 0])]
        assert len(m) > 0 and np.all(np.isfinite(m))


def test_the_small_ulog_magnetometer_topic_is_the_raw_device_bit_for_bit():
    path = next(p for p in ulogs() if p.name == "sample_log_small.ulg")
    lg = logs.load_log(path)  # the prime device first
    assert lg.info["device"] == 592905 and lg.info["mag_source"] == "vehicle_magnetometer[0]"
    assert lg.info["vehicle_calibration"]["applied"] == "nothing"
    assert "RMS 0 uT as logged" in lg.info["vehicle_calibration"]["how"]
    assert 45 < np.nanmean(np.linalg.norm(lg.mag, axis=1)) < 46  # not the 0.8 G the offsets would give
    assert {x.info["device"] for x in logs.load_logs(path)} == {592905, 589858}


def test_the_old_ulog_magnetometer_inside_sensor_combined_is_undone_and_reapplied_exactly():
    # the whole log where the shared data are at hand, else its first 25 s
    path = max((p for p in ulogs() if p.name in ("sample.ulg", "sample_first25s.ulg")), key=lambda p: p.name == "sample.ulg")
    lg = logs.load_log(path)
    assert lg.info["mag_source"] == "sensor_combined[0].magnetometer_ga"
    assert 90 < lg.info["mag_rate_hz"] < 100  # one reading per magnetometer time, not per IMU row
    assert lg.info["vehicle_calibration"]["applied"] == "px4" and "CAL_MAG0" in lg.info["undone"]
    cal = lg.info["px4"]
    from pyulog import ULog

    d = ULog(str(path)).get_dataset("sensor_combined").data
    logged = np.column_stack([d[f"magnetometer_ga[{k}]"] for k in range(3)]).astype(np.float64) * 100.0
    raw_sensor = lg.mag[~np.isnan(lg.mag[:, 0])] @ cal.rotation  # body frame back to the sensor's
    again = cal.correct(raw_sensor)
    # Every re-applied reading is a logged one, to float32 precision (~1e-7 relative).
    uniq = np.unique(logged, axis=0)
    near = np.min(np.linalg.norm(again[:200, None, :] - uniq[None, :, :], axis=2), axis=1)
    assert near.max() < 1e-5


def test_px4_parameters_applied_with_px4s_formula_give_ironcals_calibrated_readings():
    rng = np.random.default_rng(3)
    params = {"CAL_MAG1_ID": 1234, "CAL_MAG1_ROT": 6, "CAL_MAG1_XOFF": 0.1, "CAL_MAG1_YOFF": -0.2,
              "CAL_MAG1_ZOFF": 0.05, "CAL_MAG1_XSCALE": 1.02, "CAL_MAG1_YSCALE": 0.98, "CAL_MAG1_ZSCALE": 1.01,
              "CAL_MAG1_XODIAG": 0.01, "CAL_MAG1_YODIAG": -0.02, "CAL_MAG1_ZODIAG": 0.005}
    cal = _px4.find_calibration(params, 1234)
    assert cal.index == 1 and np.allclose(cal.rotation, _px4.euler_dcm(0, 0, 270))
    raw = rng.normal(0, 40, (50, 3))
    assert np.allclose(cal.undo(cal.correct(raw)), raw, atol=1e-12)
    W = np.array([[1.05, 0.02, -0.01], [0.02, 0.97, 0.03], [-0.01, 0.03, 0.99]])
    V = np.array([12.0, -30.0, 5.0])
    p = cal.parameters(W, V)
    S = np.diag([p["CAL_MAG1_XSCALE"], p["CAL_MAG1_YSCALE"], p["CAL_MAG1_ZSCALE"]])
    S[0, 1] = S[1, 0] = p["CAL_MAG1_XODIAG"]
    S[0, 2] = S[2, 0] = p["CAL_MAG1_YODIAG"]
    S[1, 2] = S[2, 1] = p["CAL_MAG1_ZODIAG"]
    off = np.array([p["CAL_MAG1_XOFF"], p["CAL_MAG1_YOFF"], p["CAL_MAG1_ZOFF"]]) * 100.0
    px4 = (raw - off) @ S.T @ cal.rotation.T  # PX4: R·S·(raw − off), raw in the sensor frame
    assert np.allclose(px4, ironcal.apply(W, V, raw @ cal.rotation.T), atol=1e-9)


def test_a_truncated_or_garbage_ulog_is_a_clear_error(tmp_path):
    src = next(p for p in ulogs() if p.name == "sample_log_small.ulg").read_bytes()
    bad = tmp_path / "garbage.ulg"
    bad.write_bytes(src[:16] + bytes(range(256)) * 4)
    with pytest.raises(ValueError, match="garbage.ulg"):
        logs.load_logs(bad)
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(src[: len(src) // 2])  # a log cut off mid-flight reads up to the cut
    half = logs.load_logs(cut)
    assert half and all(np.all(np.diff(lg.t) > 0) for lg in half)


@pytest.mark.parametrize("name", ["log.ulg", "LOG.BIN", "flight.bag", "rosbag2.db3", "rosbag2.mcap"])
def test_a_file_named_as_a_flight_log_that_is_not_one_is_named_so(tmp_path, name):
    # Not read as a CSV ("binary data, not a CSV log"): the error says which
    # format the name promised, from Python and from the command.
    bad = tmp_path / name
    bad.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ValueError, match=r"named as .*but it does not begin with that format's header"):
        logs.load_logs(bad)
    (tmp_path / "empty.ulg").write_bytes(b"")
    with pytest.raises(ValueError, match="but it is empty"):
        logs.detect_format(tmp_path / "empty.ulg")
    r = ironcal_cmd("calibrate", bad, rc=2)
    assert "does not begin with that format's header" in r.stderr, r.stderr


IMU_CAL = {"SENS_BOARD_ROT": 4, "SENS_BOARD_X_OFF": 0.7, "SENS_BOARD_Y_OFF": -2.9, "CAL_GYRO0_XOFF": 0.012,
           "CAL_GYRO0_YOFF": -0.03, "CAL_GYRO0_ZOFF": 0.005, "CAL_ACC0_XOFF": 0.15, "CAL_ACC0_YOFF": -0.2,
           "CAL_ACC0_ZOFF": 0.1, "CAL_ACC0_XSCALE": 0.99, "CAL_ACC0_YSCALE": 1.01, "CAL_ACC0_ZSCALE": 0.975}


def _float32_close(got, want, what):
    ok = ~np.isnan(want[:, 0])
    assert np.array_equal(ok, ~np.isnan(got[:, 0])), what
    assert np.allclose(got[ok], want[ok], rtol=2e-6, atol=2e-6 * np.abs(want[ok]).max()), what


def test_ulog_raw_gyro_and_accelerometer_are_used_when_faster_with_px4s_correction(trial, tmp_path):
    path = tmp_path / "raw_imu.ulg"
    fw.write_ulog(path, trial, params=IMU_CAL, raw_imu=True, combined_every=4)
    lg = logs.load_log(path)
    i = lg.info
    assert i["imu_source"] == "sensor_gyro[0]+sensor_accel[0]" and i["imu_rate_hz"] == pytest.approx(285.71, rel=1e-3)
    assert i["imu_other_sources"] == {"sensor_combined[0]": pytest.approx(71.43, rel=1e-3)}
    assert "CAL_GYRO0 offsets" in i["imu_calibration"] and "CAL_ACC0 offsets and scales" in i["imu_calibration"]
    assert len(lg.t) == len(trial.t)
    for got, want, what in ((lg.gyr, trial.gyr, "gyr"), (lg.acc, trial.acc, "acc"), (lg.mag, trial.mag, "mag")):
        _float32_close(got, want, what)  # the board frame back to the body frame, float32 as logged
    # At the same rate, what PX4 corrected itself; with thermal compensation
    # on, the raw topics cannot be corrected and say why.
    fw.write_ulog(path, trial, params=IMU_CAL, raw_imu=True, combined_every=1)
    assert logs.load_log(path).info["imu_source"] == "sensor_combined[0]"
    fw.write_ulog(path, trial, params={**IMU_CAL, "TC_G_ENABLE": 1}, raw_imu=True, combined_every=4)
    i = logs.load_log(path).info
    assert i["imu_source"] == "sensor_combined[0]"
    assert "TC_G_ENABLE is on" in i["imu_other_sources"]["sensor_gyro[0]+sensor_accel[0]"]


def test_ulog_with_tagged_logging_and_appended_data_reads_every_row(trial, tmp_path):
    plain, variant = tmp_path / "plain.ulg", tmp_path / "variant.ulg"
    fw.write_ulog(plain, trial)
    fw.write_ulog(variant, trial, tagged=[(2_000_000, 3, "tagged message"), (9_000_000, 7, "another")], append_at=20.0)
    from pyulog import ULog

    u = ULog(str(variant))
    assert u.has_data_appended and sum(len(v) for v in u.logged_messages_tagged.values()) == 2
    a, b = logs.load_log(plain), logs.load_log(variant)
    assert "hardfault dump" in b.info["appended"] and "appended" not in a.info
    for k in ("t", "gyr", "acc", "mag"):
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    # The command on the log and on the CSV of the rows it reads: the same result.
    csv = tmp_path / "rows.csv"
    command.write_rows_csv(str(csv), b)
    ironcal_cmd("calibrate", csv, "--json", tmp_path / "csv.json", rc=0)
    p = ironcal_cmd("calibrate", variant, "--json", tmp_path / "ulg.json", rc=0)
    assert "appended" in p.stdout
    want, got = _json(tmp_path / "csv.json"), _json(tmp_path / "ulg.json")
    for k in ("W", "V", "field_strength", "mag_time_offset"):
        assert np.allclose(got[k], want[k], rtol=1e-9, atol=0), k


# ---- DataFlash ----------------------------------------------------------------

OFS = np.array([120.0, -340.0, 75.0])  # mG, as ArduPilot logs them (whole mG)
MOT = np.array([3.0, -2.0, 5.0])
D = np.array([[1.03, 0.02, -0.01], [0.02, 0.97, 0.015], [-0.01, 0.015, 1.01]])


def test_dataflash_rows_are_the_trials_rows_as_the_format_holds_them(trial, tmp_path):
    path = tmp_path / "trial.bin"
    fw.write_dataflash(path, trial)
    assert logs.detect_format(path) == "dataflash"
    lg = logs.load_log(path)
    q = fw.quantized(trial)
    for k in ("t", "gyr", "acc", "mag"):
        assert np.array_equal(getattr(lg, k), getattr(q, k), equal_nan=True), k
    assert lg.info["undone"].startswith("nothing") and lg.info["mag_rate_hz"] == pytest.approx(285.7, abs=0.1)


def test_dataflash_offsets_motor_compensation_and_diagonals_are_undone_and_reapply_to_the_logged(trial, tmp_path):
    path = tmp_path / "corrected.bin"
    fw.write_dataflash(path, trial, ofs=OFS, mot=MOT, D=D, scale=1.02)
    lg = logs.load_log(path)
    assert all(w in lg.info["undone"] for w in ("OfsX", "MOX", "DIA", "SCALE"))
    q = fw.quantized(trial)
    ok = ~np.isnan(q.mag[:, 0])
    # The raw readings back, to the log's precision (0.5 mG rounding, through D⁻¹/s).
    assert np.max(np.abs(lg.mag[ok] - q.mag[ok])) < 0.06
    a = lg.info["ardupilot"]
    again = _dataflash.apply(lg.mag[ok] / _dataflash.MILLIGAUSS, a["ofs_mG"], a["mot_mG"], a["D"], a["scale"])
    assert np.max(np.abs(again - a["logged_mG"])) < 1e-9


def test_ardupilot_parameters_applied_with_ardupilots_formula_give_ironcals_calibrated_readings():
    rng = np.random.default_rng(4)
    W = np.array([[1.05, 0.02, -0.01], [0.02, 0.97, 0.03], [-0.01, 0.03, 0.99]])
    V = np.array([12.0, -30.0, 5.0])
    for inst in (0, 1, 2):
        p = _dataflash.parameters(W, V, inst)
        x = _dataflash.suffix(inst)
        assert f"COMPASS_OFS{x}_X" in p and f"COMPASS_DIA{x}_Z" in p and p["COMPASS_MOTCT"] == 0
        Dp, s = _dataflash.correction(p, inst)
        ofs = np.array([p[f"COMPASS_OFS{x}_{a}"] for a in "XYZ"])
        raw_mG = rng.normal(0, 400, (40, 3))
        ap = _dataflash.apply(raw_mG, ofs, np.zeros(3), Dp, s) * 0.1  # ArduPilot: D·(s·(raw + ofs)) + 0
        assert np.allclose(ap, ironcal.apply(W, V, raw_mG * 0.1), atol=1e-9)


def test_a_dataflash_log_cut_mid_message_reads_every_whole_message(trial, tmp_path):
    path = tmp_path / "cut.bin"
    fw.write_dataflash(path, trial, truncate=7)
    lg = logs.load_log(path)
    q = fw.quantized(trial)
    n = len(lg.t)
    assert n >= len(q.t) - 1
    assert np.array_equal(lg.gyr[: n - 1], q.gyr[: n - 1], equal_nan=True)


# ---- ROS ----------------------------------------------------------------------

@pytest.mark.parametrize("version,storage", [(1, None), (2, "sqlite3"), (2, "mcap")])
def test_ros_bags_give_the_trials_rows(trial, tmp_path, monkeypatch, version, storage):
    path = tmp_path / ("trial.bag" if version == 1 else f"trial_{storage}")
    fw.write_ros(path, trial, version, storage or "sqlite3")
    assert logs.detect_format(path) == f"ros{version}"
    lg = logs.load_log(path)
    assert lg.info["imu_source"] == "/imu/data" and lg.info["device"] == "/imu/mag"
    q = fw.ros_quantized(trial)
    for k in ("t", "gyr", "acc", "mag"):
        assert np.array_equal(getattr(lg, k), getattr(q, k), equal_nan=True), k
    assert np.allclose(lg.mag, trial.mag, rtol=1e-15, atol=0)
    with pytest.raises(ValueError, match="no IMU topic /nope"):
        logs.load_logs(path, topics={"imu": "/nope"})
    # A long bag is read by two processes, each a stretch of its time: the same rows.
    from ironcal.logs import _ros

    monkeypatch.setattr(_ros, "_PARALLEL_FROM", 0)
    two = logs.load_log(path, jobs=2)
    for k in ("t", "gyr", "acc", "mag"):
        assert np.array_equal(getattr(two, k), getattr(lg, k), equal_nan=True), k
    # A forked process reads a ROS 1 bag through the parent's open reader
    # (not opening it again), with a file handle of its own.
    reader = _ros._open(_ros._bag_path(str(path), f"ros{version}"))
    own = getattr(reader.readers[0], "bio", None)
    monkeypatch.setattr(_ros, "_INHERITED", reader)
    inherited = _ros._inherited_ros1(_ros._bag_path(str(path), f"ros{version}"))
    assert (inherited is reader) == (version == 1)
    if version == 1:
        assert reader.readers[0].bio is not own and not reader.readers[0].bio.closed
        own.close()  # the parent's handle, replaced (a forked process keeps its parent's open)
    reader.close()
    p = ironcal_cmd("calibrate", path, "--time-unit", "ms", rc=1)
    assert "--time-unit is for CSV logs" in p.stderr


# ---- the world magnetic model -----------------------------------------------------

# NOAA's published test values for WMM2020 (WMM2020_TEST_VALUES.txt): date,
# height (km), latitude, longitude, declination (°), inclination (°), F (nT).
WMM2020 = [
    (2020.0, 28, 89, -121, -112.41, 88.46, 56102.7),
    (2020.0, 65, 43, 93, 0.71, 63.87, 55348.7),
    (2020.5, 6, -36, -137, 20.16, -52.21, 41630.3),
    (2021.0, 74, -57, 3, -22.29, -59.07, 27814.7),
    (2022.5, 0, -13, -59, -16.65, -13.41, 23389.8),
    (2023.5, 11, 34, 0, 1.08, 46.69, 42335.9),
    (2024.5, 77, -18, 138, 4.63, -47.71, 47296.1),
]


@pytest.mark.parametrize("row", WMM2020, ids=lambda r: f"{r[0]}_{r[2]}_{r[3]}")
def test_the_field_model_gives_the_models_published_test_values(row):
    year, h, lat, lon, dec, inc, F = row
    e = field_model.expected_field(lat, lon, h * 1000.0, year)
    assert e["model"] == "WMM2020"
    assert e["field_strength"] * 1000.0 == pytest.approx(F, abs=0.15)
    assert e["inclination"] == pytest.approx(inc, abs=0.015)
    assert e["declination"] == pytest.approx(dec, abs=0.015)


def test_field_model_dates_and_places_are_checked():
    assert field_model.decimal_year("2024-07-02") == pytest.approx(2024.5, abs=0.003)
    with pytest.raises(ValueError, match="World Magnetic Model covers"):
        field_model.expected_field(0, 0, 0, 2031.0)
    with pytest.raises(ValueError, match="LAT,LON"):
        field_model.parse_location("95,10")


# ---- the installed command ------------------------------------------------------------

def _json(p):
    with open(p) as f:
        return json.load(f)


@pytest.mark.parametrize("path", ulogs(), ids=lambda p: p.name)
def test_the_command_on_every_ulog_ends_usable_or_not_with_a_reason(path, tmp_path):
    out = tmp_path / "r.json"
    p = ironcal_cmd("calibrate", path, "--json", out)
    assert p.returncode in (0, 3), p.stderr
    found = logs.load_logs(path)
    for lg in found:
        r = _json(command._per_device(str(out), lg.info["device"], len(found) > 1))
        assert r["source"]["device"] == lg.info["device"] and r["source"]["mag_source"]
        assert r["usable"] or r["message"]
        assert "magnetometer" in p.stdout and "undone" in p.stdout


def test_flight_logs_give_the_same_result_as_the_csv_of_the_same_rows(trial, tmp_path):
    trial = ironcal.Log(*(a[trial.t < 60.0] for a in (trial.t, trial.gyr, trial.acc, trial.mag)))  # 25 s: 5 rest, 20 moving
    q = fw.quantized(trial)
    csv = tmp_path / "q.csv"
    command.write_rows_csv(str(csv), q)
    ref = ironcal_cmd("calibrate", csv, "--json", tmp_path / "csv.json", rc=0)
    assert "magnetometer" not in ref.stdout.split("\n")[0]
    want = _json(tmp_path / "csv.json")
    bin_path = tmp_path / "q.bin"
    fw.write_dataflash(bin_path, trial)
    ironcal_cmd("calibrate", bin_path, "--json", tmp_path / "bin.json", rc=0)
    got = _json(tmp_path / "bin.json")
    for k in ("W", "V", "field_strength", "mag_time_offset"):
        assert np.allclose(got[k], want[k], rtol=1e-9, atol=0), k
    # ROS: the trial's float64 values, t in ns, the magnetometer in tesla
    csv2 = tmp_path / "ros.csv"
    command.write_rows_csv(str(csv2), fw.ros_quantized(trial))
    ironcal_cmd("calibrate", csv2, "--json", tmp_path / "csv2.json", rc=0)
    want2 = _json(tmp_path / "csv2.json")
    for version, storage in ((1, None), (2, "sqlite3"), (2, "mcap")):
        bag = tmp_path / (f"t.bag" if version == 1 else f"t_{storage}")
        fw.write_ros(bag, trial, version, storage or "sqlite3")
        ironcal_cmd("calibrate", bag, "--json", tmp_path / "bag.json", rc=0)
        got = _json(tmp_path / "bag.json")
        for k in ("W", "V", "field_strength"):
            assert np.allclose(got[k], want2[k], rtol=1e-9, atol=0), (bag.name, k)


def test_several_magnetometers_each_calibrated_and_a_disagreeing_one_named(trial, tmp_path):
    q = fw.quantized(trial)
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    turned = q.mag @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T  # mounted 10° off in yaw
    path = tmp_path / "three.bin"
    fw.write_dataflash(path, trial, instances=(0, 1, 2), mags={1: turned})
    p = ironcal_cmd("calibrate", path, "--json", tmp_path / "r.json", "--vehicle-params", tmp_path / "v.parm")
    assert p.returncode == 0, p.stdout + p.stderr
    for inst in (0, 1, 2):
        r = _json(tmp_path / f"r.{inst}.json")
        assert r["usable"] and r["source"]["device"] == inst
        text = (tmp_path / f"v.{inst}.parm").read_text()
        assert f"COMPASS_OFS{_dataflash.suffix(inst)}_X," in text
    assert "inconsistent compass: magnetometer 1" in p.stdout
    assert "inconsistent compass: magnetometer 0" not in p.stdout


def test_the_command_with_the_field_model_as_the_gauge(tmp_path):
    path = next(p for p in ulogs() if p.name == "sample_px4_events.ulg")
    p = ironcal_cmd("calibrate", path, "--field-strength", "model", "--json", tmp_path / "r.json")
    assert p.returncode in (0, 3)
    r = _json(tmp_path / "r.json")
    e = r["expected_field"]
    assert e["model"].startswith("WMM") and 40 < e["field_strength"] < 55
    assert r["field_strength"] == pytest.approx(e["field_strength"], rel=1e-9)
    assert "expected field" in p.stdout
    # a CSV log with --location
    p = ironcal_cmd("calibrate", TRIAL, "--field-strength", "model", "--location", "45.2,5.7", "--date", "2023-01-01",
                    "--json", tmp_path / "c.json")
    assert p.returncode == 0, p.stderr
    assert _json(tmp_path / "c.json")["field_strength"] == pytest.approx(
        field_model.expected_field(45.2, 5.7, 0.0, "2023-01-01")["field_strength"], rel=1e-9)


def test_a_window_that_never_starts_reports_the_prior_on_the_data_not_zeros(tmp_path):
    # The simulated flight barely turns: the smoother's frontend never knows V
    # to 2 µT; the result is the prior, with the data's field strength and RMS.
    path = next(p for p in ulogs() if p.name == "sample_px4_events.ulg")
    ironcal_cmd("calibrate", path, "--json", tmp_path / "ekf.json", rc=3)
    p = ironcal_cmd("calibrate", path, "--method", "smoother", "--json", tmp_path / "sw.json", rc=3)
    ekf, sw = _json(tmp_path / "ekf.json"), _json(tmp_path / "sw.json")
    assert "the window never started" in sw["message"]
    assert sw["field_strength"] == pytest.approx(ekf["field_strength"], rel=1e-9) and sw["field_strength"] > 40
    assert sw["rms_before"] == pytest.approx(ekf["rms_before"], rel=1e-12) and sw["rms_before"] > 0
    assert "field strength 0.000" not in p.stdout
