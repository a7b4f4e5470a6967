"""The `ironcal` command end to end: input layouts and units, output forms
(exports applied with each tool's own formula reproduce the calibrated data),
plots, failure messages and the paper's experiments in short mode."""

import gzip
import json
import os
import pathlib
import re
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CLI = pathlib.Path(os.environ.get("IRONCAL_CLI", ROOT / "build" / "ironcal"))
LOG = ROOT / "tests" / "data" / "broad34_attached_magnet_40-100s.csv"
PIECE = ["--t-start", "46", "--t-end", "70", "--field-strength", "44.3", "--mag-time-offset", "0.0125"]


def run(*args, rc=0):
    if not CLI.exists():
        pytest.fail(f"{CLI} not built (tools/build.sh, or set IRONCAL_CLI)")
    p = subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True)
    assert rc is None or p.returncode == rc, f"ironcal {' '.join(map(str, args))}: exit {p.returncode}\n{p.stdout}\n{p.stderr}"
    return p


@pytest.fixture(scope="module")
def native():
    """Columns of the shipped log (native layout: s, rad/s, m/s^2, uT)."""
    with open(LOG) as f:
        header = f.readline().strip().split(",")
    data = np.genfromtxt(LOG, delimiter=",", skip_header=1)
    return header, data


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    run("calibrate", LOG, *PIECE, "--json", d / "r.json")
    return json.loads((d / "r.json").read_text())


def write(path, header, rows, opener=open):
    with opener(path, "wt") as f:
        f.write(",".join(header) + "\n")
        np.savetxt(f, rows, delimiter=",", fmt="%.10g")


def same_calibration(a, b, tol=1e-6):
    assert np.allclose(a["W"], b["W"], atol=tol), (a["W"], b["W"])
    assert np.allclose(a["V"], b["V"], atol=tol * 100), (a["V"], b["V"])


# Each layout holds the same data in other columns and units; t in s.
SCALE = {"s": 1.0, "ms": 1e3, "us": 1e6, "ns": 1e9, "rad/s": 1.0, "deg/s": 180 / np.pi, "m/s^2": 1.0,
         "g": 1 / 9.80665, "uT": 1.0, "nT": 1e3, "mG": 10.0, "G": 0.01, "T": 1e-6}


@pytest.mark.parametrize("time_unit,gyro_unit,acc_unit,mag_unit", [
    ("ms", "deg/s", "g", "nT"),
    ("us", "rad/s", "m/s^2", "mG"),
    ("ns", "deg/s", "m/s^2", "G"),
    ("s", "rad/s", "g", "T"),
])
def test_other_columns_and_units_give_the_same_calibration(tmp_path, native, reference, time_unit, gyro_unit,
                                                            acc_unit, mag_unit):
    header, data = native
    cols = {name: data[:, header.index(name)] for name in ["t", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz"]}
    names = {"t": "stamp", "gx": "wx", "gy": "wy", "gz": "wz", "ax": "fx", "ay": "fy", "az": "fz",
             "mx": "bx", "my": "by", "mz": "bz"}
    unit = {"t": time_unit, "g": gyro_unit, "a": acc_unit, "m": mag_unit}
    # Shuffled column order, an extra column, foreign names.
    order = ["mz", "t", "ax", "gy", "extra", "my", "gz", "az", "gx", "mx", "ay"]
    out = np.column_stack([np.zeros(len(data)) if k == "extra" else cols[k] * SCALE[unit[k[0]]] for k in order])
    path = tmp_path / "foreign.csv.gz"
    write(path, [names.get(k, k) for k in order], out, opener=gzip.open)
    r = run("calibrate", path, "--columns", ",".join(f"{k}={v}" for k, v in names.items()),
            "--time-unit", time_unit, "--gyro-unit", gyro_unit, "--acc-unit", acc_unit, "--mag-unit", mag_unit,
            "--t-start", repr(float(PIECE[1])), "--t-end", repr(float(PIECE[3])), *PIECE[4:], "--json", tmp_path / "r.json")
    if (time_unit, gyro_unit, acc_unit, mag_unit) != ("s", "rad/s", "m/s^2", "uT"):
        assert "units read as" in r.stderr
    same_calibration(json.loads((tmp_path / "r.json").read_text()), reference)


def test_xio_unit_headers_are_detected(tmp_path, native, reference):
    header, data = native
    c = lambda n: data[:, header.index(n)]
    deg, g = 180 / np.pi, 1 / 9.80665
    hdr = ["Time (s)"] + [f"Gyroscope {a} (deg/s)" for a in "XYZ"] + [f"Accelerometer {a} (g)" for a in "XYZ"] + \
          [f"Magnetometer {a} (uT)" for a in "XYZ"]
    rows = np.column_stack([c("t")] + [c(k) * deg for k in ["gx", "gy", "gz"]] + [c(k) * g for k in ["ax", "ay", "az"]] +
                           [c(k) for k in ["mx", "my", "mz"]])
    write(tmp_path / "xio.csv", hdr, rows)
    r = run("calibrate", tmp_path / "xio.csv", *PIECE, "--json", tmp_path / "r.json")
    assert "units read as time s, gyro deg/s, accelerometer g, magnetometer uT" in r.stderr
    same_calibration(json.loads((tmp_path / "r.json").read_text()), reference)


def read_params(path, sep):
    out = {}
    for line in pathlib.Path(path).read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        parts = line.split(sep)
        name, value = (parts[2], parts[3]) if sep == "\t" else (parts[0], parts[1])
        out[name] = float(value)
    return out


def numbers_in(text, name):
    m = re.search(name + r"\s*=\s*[\[{]([^\]}]*)[\]}]", text)
    return np.array([float(x) for x in re.split(r"[,;\s]+", m.group(1).strip()) if x])


@pytest.mark.parametrize("method", ["ekf", "batch", "ellipsoid"])
def test_exports_applied_with_each_tools_formula_give_the_calibrated_data(tmp_path, native, method):
    header, data = native
    ex = {f: tmp_path / f"cal.{f}" for f in ["fusion", "matlab", "ardupilot", "px4"]}
    run("calibrate", LOG, *PIECE, "--method", method, "--output", tmp_path / "out.csv", "--json", tmp_path / "r.json",
        "--export", ",".join(f"{k}={v}" for k, v in ex.items()))
    out = np.genfromtxt(tmp_path / "out.csv", delimiter=",", names=True, dtype=None, encoding=None)
    t = data[:, header.index("t")]
    sel = (t >= 46) & (t <= 70)
    raw = data[sel][:, [header.index(k) for k in ["mx", "my", "mz"]]]
    fin = np.column_stack([out["fin_mx"], out["fin_my"], out["fin_mz"]])
    assert len(fin) == len(raw)
    ok = np.isfinite(raw).all(axis=1)
    assert ok.sum() > 1000
    raw, fin = raw[ok], fin[ok]

    # x-io Fusion: calibrated = softIronMatrix * (uncalibrated - hardIronOffset), row-major matrix.
    text = ex["fusion"].read_text()
    S = numbers_in(text, "softIronMatrix").reshape(3, 3)
    h = numbers_in(text, "hardIronOffset")
    np.testing.assert_allclose((raw - h) @ S.T, fin, atol=1e-5)
    # MATLAB magcal: C = (D - b) * A.
    text = ex["matlab"].read_text()
    A = numbers_in(text, "A").reshape(3, 3)
    b = numbers_in(text, "b")
    np.testing.assert_allclose((raw - b) @ A, fin, atol=1e-5)
    # ArduPilot: field (mGauss) += OFS; field = M * field.
    p = read_params(ex["ardupilot"], ",")
    ofs = np.array([p["COMPASS_OFS_X"], p["COMPASS_OFS_Y"], p["COMPASS_OFS_Z"]])
    M = np.array([[p["COMPASS_DIA_X"], p["COMPASS_ODI_X"], p["COMPASS_ODI_Y"]],
                  [p["COMPASS_ODI_X"], p["COMPASS_DIA_Y"], p["COMPASS_ODI_Z"]],
                  [p["COMPASS_ODI_Y"], p["COMPASS_ODI_Z"], p["COMPASS_DIA_Z"]]])
    np.testing.assert_allclose(((raw * 10.0 + ofs) @ M.T) / 10.0, fin, atol=1e-5)
    # PX4: corrected = S * (data - OFF), gauss.
    p = read_params(ex["px4"], "\t")
    off = np.array([p["CAL_MAG0_XOFF"], p["CAL_MAG0_YOFF"], p["CAL_MAG0_ZOFF"]])
    S = np.array([[p["CAL_MAG0_XSCALE"], p["CAL_MAG0_XODIAG"], p["CAL_MAG0_YODIAG"]],
                  [p["CAL_MAG0_XODIAG"], p["CAL_MAG0_YSCALE"], p["CAL_MAG0_ZODIAG"]],
                  [p["CAL_MAG0_YODIAG"], p["CAL_MAG0_ZODIAG"], p["CAL_MAG0_ZSCALE"]]])
    np.testing.assert_allclose(((raw * 0.01 - off) @ S.T) * 100.0, fin, atol=1e-5)
    # The JSON carries the same parameters.
    j = json.loads((tmp_path / "r.json").read_text())
    assert j["exports"]["px4"]["CAL_MAG0_XOFF"] == pytest.approx(off[0], rel=1e-8)
    assert j["quality"]["verdict"] in ("good", "limited")


def test_plots_are_written(tmp_path):
    sim = tmp_path / "sim.csv"
    run("simulate", sim, "--motion", "figure8", "--duration", "30", "--rest", "10")
    d = tmp_path / "plots"
    d.mkdir()
    r = run("calibrate", sim, "--field-strength", "52.6", "--mag-time-offset", "0", "--plot", d)
    for name in ["sphere.png", "parameters.png", "static_drift.png"]:
        assert (d / name).stat().st_size > 20000, name
    assert "plots:" in r.stdout
    # A batch result has no W, V history: two plots, and the output says why.
    r = run("calibrate", sim, "--method", "batch", "--field-strength", "52.6", "--plot", d)
    assert "no W, V history" in r.stdout


@pytest.mark.parametrize("args,rc,message", [
    (["calibrate", LOG, "--export", "qgc=x.params"], 1, "unknown export format 'qgc'"),
    (["calibrate", LOG, "--export", "px4"], 1, "format=PATH"),
    (["calibrate", LOG, "--t-start", "46", "--t-end", "50", "--plot", str(LOG) + "/dir"], 2, "cannot create"),
    (["calibrate", LOG, "--json", str(LOG) + "/r.json"], 2, "does not exist"),
    (["calibrate", LOG, "--export", "px4=/nonexistent-dir/x.params"], 2, "does not exist"),
    (["calibrate", LOG, "--t-start", "500"], 2, "the log spans 40"),
    (["calibrate", LOG, "--feild-strength", "44"], 1, "did you mean --field-strength?"),
    (["calibrate", LOG, "--columns", "mag_x=a"], 1, "unknown field 'mag_x'"),
    (["calibrat", LOG], 1, "did you mean calibrate?"),
    (["calibrate", LOG, "--method", "kalman"], 1, "unknown method 'kalman'"),
    (["reproduce", "--experiment", "speed"], 1, "unknown experiment 'speed'"),
    (["reproduce", "--short", "yes"], 1, "--short takes on or off"),
    (["calibrate", LOG, "--method", "smoother", "--window-solve-every", "2.5"], 1, "a whole number >= 1"),
    (["calibrate", LOG, "--method", "smoother", "--window-solve-every", "0"], 1, "a whole number >= 1"),
    (["calibrate", LOG, "--window-solve-every", "4"], 1, "goes with --method smoother"),
    (["calibrate", LOG, "--method", "smoother", "--soft-iron-model", "scale"], 1, "goes with --method batch"),
    (["calibrate", LOG, "--method", "batch", "--soft-iron-model", "sphere"], 1,
     "expected auto, full, diagonal or scale"),
    (["calibrate", LOG, "--random-walk", "1e-5"], 1, "--random-walk needs 2 comma-separated numbers"),
    (["calibrate", LOG, "--random-walk", "0,1e-3"], 1, "two positive numbers (W, V) or off"),
    (["calibrate", LOG, "--random-walk", "1e-5,nan"], 1, "needs a finite number"),
])
def test_failure_messages(args, rc, message):
    r = run(*args, rc=rc)
    assert message in r.stderr


def test_garbage_and_truncated_files_are_refused_with_a_reason(tmp_path):
    (tmp_path / "bin.csv").write_bytes(bytes(range(256)) * 40)
    r = run("calibrate", tmp_path / "bin.csv", rc=2)
    assert "ironcal:" in r.stderr and len(r.stderr.splitlines()) <= 3
    text = LOG.read_text().splitlines()
    (tmp_path / "cut.csv").write_text("\n".join(text[:3000]) + "\n" + text[3000][:25])
    r = run("calibrate", tmp_path / "cut.csv", "--method", "ellipsoid", rc=None)
    assert "truncated last line dropped" in r.stderr


def test_reproduce_short_mode_prints_each_table_beside_the_paper():
    r = run("reproduce", "--short", "on")
    out = r.stdout
    for marker in ["1. Convenience", "2. Accuracy and speed", "3. Stability", "71.12", "0.42", "4.12", "11.10"]:
        assert marker in out
    # Convenience: on each motion the ellipsoid fit fails (not usable, or a calibration error far
    # above the EKF's).
    for motion in ["phone_call", "walking", "shaking"]:
        line = next(l for l in out.splitlines() if l.strip().startswith(motion))
        errors = [float(x) for x in re.findall(r"\[\s*([0-9.]+)\]", line)]
        if line.split()[2] == "failed":  # the ellipsoid column
            assert len(errors) == 2, line
        else:
            assert len(errors) == 3, line
            assert errors[1] < 0.2 * errors[0], line
    # Stability with 0.5 deg/s bias: the filter-fed EKF drifts less than the gyro-only one.
    line = next(l for l in out.splitlines() if re.match(r"\s+0\.5\s", l))
    filt, gyro = (float(x) for x in line.split()[1:3])
    assert filt < gyro, line


def test_stream_gives_the_in_memory_per_row_output_in_bounded_memory(tmp_path):

    args = [LOG, "--field-strength", "44.3", "--mag-time-offset", "0.0125"]
    run("calibrate", *args, "--output", tmp_path / "mem.csv")
    run("calibrate", *args, "--stream", "on", "--output", tmp_path / "stream.csv", "--json", tmp_path / "s.json")
    mem = np.genfromtxt(tmp_path / "mem.csv", delimiter=",", names=True, dtype=None, encoding=None)
    st = np.genfromtxt(tmp_path / "stream.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert len(mem) == len(st)
    for k in ["cal_mx", "cal_my", "cal_mz"]:
        np.testing.assert_array_equal(mem[k], st[k])
    assert list(mem["status"]) == list(st["status"])
    j = json.loads((tmp_path / "s.json").read_text())
    assert j["usable"] and "streamed" in j["message"]
    # Standard input, and memory that does not grow with the log: a 300 000-row
    # log streams in a few MB where loading it takes tens.
    sim = tmp_path / "big.csv"
    run("simulate", sim, "--motion", "walking", "--duration", "3000")

    def peak_kb(*a, stdin=None):
        code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL,"
                " stderr=subprocess.DEVNULL); print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)")
        p = subprocess.run(["python3", "-c", code, str(CLI), *map(str, a)], capture_output=True, text=True,
                           stdin=open(stdin) if stdin else None, check=True)
        return int(p.stdout.strip())

    streamed = peak_kb("calibrate", "-", "--stream", "on", "--mag-time-offset", "0", stdin=sim)
    loaded = peak_kb("calibrate", sim, "--mag-time-offset", "0")
    assert streamed < 20_000 and streamed < loaded / 5, (streamed, loaded)


def test_stream_refuses_what_needs_the_whole_log():
    assert "time-offset search" in run("calibrate", LOG, "--stream", "on", rc=1).stderr
    assert "online methods" in run("calibrate", LOG, "--stream", "on", "--method", "batch", rc=1).stderr


def test_time_in_the_wrong_unit_names_the_unit_on_every_path(tmp_path, native):
    header, data = native
    us = data.copy()
    us[:, 0] *= 1e6  # µs in a column read as seconds
    write(tmp_path / "us.csv", header, us)
    for extra in ([], ["--stream", "on", "--mag-time-offset", "0"]):
        p = run("calibrate", tmp_path / "us.csv", *extra, rc=2)
        assert "time given in us or ns" in p.stderr, p.stderr
    # Forced through: every row still has a status, and the run is refused.
    p = run("calibrate", tmp_path / "us.csv", "--unit-check", "off", "--output", tmp_path / "rows.csv", rc=3)
    with open(tmp_path / "rows.csv") as f:
        rows = list(csv_rows(f))
    assert len(rows) == len(us)
    assert all(r["status"] and r["imu_status"] for r in rows)
    assert not any(r["status"] == "no_mag" and r["imu_status"] == "no_imu" for r in rows)


def csv_rows(f):
    import csv
    return csv.DictReader(f)


def test_no_export_for_an_unusable_result_unless_forced(tmp_path):
    # BROAD 11 piece: slow translation, too little rotation to determine V.
    log = ROOT / "tests" / "data" / "broad11_slow_translation_40-70s.csv"
    out = tmp_path / "x.params"
    p = run("calibrate", log, "--export", f"px4={out}", "--json", tmp_path / "r.json", rc=3)
    assert not out.exists()
    assert "export files not written" in p.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert not r["usable"] and r["W"] == [[1, 0, 0], [0, 1, 0], [0, 0, 1]] and r["V"] == [0, 0, 0]
    assert r["sigma_V"] == [100, 100, 100]  # the prior's own σ, not the rejected estimate's
    run("calibrate", log, "--export", f"px4={out}", "--export-unusable", "on", rc=3)
    assert out.read_text().startswith("# NOT USABLE:")


def test_raw_figures_do_not_depend_on_the_method(tmp_path):
    raw = set()
    for m in ("ekf", "gyro-ekf", "ellipsoid", "batch"):
        run("calibrate", LOG, "--method", m, "--json", tmp_path / f"{m}.json", rc=None)
        r = json.loads((tmp_path / f"{m}.json").read_text())
        raw.add((round(r["rms_before"], 9), round(r["world_rms_angle_deg_raw"], 9)))
    assert len(raw) == 1, raw


def test_batch_over_a_magnet_put_on_is_the_calibration_with_the_magnet(tmp_path):
    # The shipped piece, no flags: 5 s of rest, the magnet put on at rest
    # (45 s), then motion. The batch's result is the magnet's calibration,
    # judged from the change; the rest's rows keep the prior (raw readings).
    run("calibrate", LOG, "--method", "batch", "--json", tmp_path / "b.json", "--output", tmp_path / "rows.csv")
    run("calibrate", LOG, "--method", "ekf", "--json", tmp_path / "e.json")
    b = json.loads((tmp_path / "b.json").read_text())
    e = json.loads((tmp_path / "e.json").read_text())
    assert b["usable"], b["message"]
    assert [c["kind"] for c in b["change_events"]][:1] == ["reopened"]
    assert 45.0 < b["judged_from_s"] < 47.0
    assert "the surroundings changed within the log" in b["message"]
    assert np.linalg.norm(np.subtract(b["V"], e["V"])) < 0.5, (b["V"], e["V"])  # the magnet's hard iron, ~14 uT
    assert np.linalg.norm(b["V"]) > 10.0
    rows = np.genfromtxt(tmp_path / "rows.csv", delimiter=",", names=True)
    raw = np.genfromtxt(LOG, delimiter=",", names=True)
    rest = (rows["t"] < 44.0) & np.isfinite(rows["cal_mx"])
    assert rest.sum() > 1000
    np.testing.assert_allclose(rows["cal_mx"][rest], raw["mx"][rest], atol=1e-6)


def _json_equal(a, b, path=""):
    """Exact equality of two JSON-shaped values (NumPy arrays as lists)."""
    if isinstance(b, np.ndarray):
        b = b.tolist()
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(set(a) ^ set(b))}"
        for k in a:
            _json_equal(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _json_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float) and np.isnan(b):
        pytest.fail(f"{path}: JSON number where Python has NaN")
    else:
        # JSON writes NaN as null; the Python result keeps the NaN.
        if a is None and isinstance(b, float) and np.isnan(b):
            return
        assert a == b and type(a) is type(b), f"{path}: {a!r} (command) != {b!r} (Python)"


@pytest.mark.parametrize("method", ["ekf", "gyro-ekf", "ellipsoid", "smoother", "batch", "online"])
def test_command_and_python_give_bit_identical_results_with_the_defaults(tmp_path, method):
    # No options beyond the method: the same defaults (time offset "auto"
    # included) through the same library entry, the same result description.
    import ironcal

    log = ROOT / "tests" / "data" / "broad02_slow_rotation_35-85s.csv"
    if method in ("smoother", "online"):  # a solve per keyframe: the first 25 s (of 50) keep the suite short
        lines = log.read_text().splitlines(keepends=True)
        piece = tmp_path / "piece.csv"
        piece.write_text("".join(lines[0:1] + [ln for ln in lines[1:] if float(ln.split(",", 1)[0]) < 60.0]))
        log = piece
    p = run("calibrate", log, "--method", method, "--json", tmp_path / "r.json", "--output", tmp_path / "rows.csv",
            rc=None)
    assert p.returncode in (0, 3), p.stderr
    cmd = json.loads((tmp_path / "r.json").read_text())
    g = ironcal.load_csv(log)
    r = ironcal.calibrate(g.t, g.gyr, g.acc, g.mag, method=method, ref_q=g.ref_q)
    py = r.to_dict()
    assert cmd.pop("units") == r.units
    cmd.pop("log"), py.pop("log")
    if cmd["solver"] is not None:  # wall-clock time differs run to run
        cmd["solver"].pop("time_s"), py["solver"].pop("time_s")
    _json_equal(cmd, py)
    rows = np.genfromtxt(tmp_path / "rows.csv", delimiter=",", skip_header=1, usecols=(0, 1, 2, 3))
    np.testing.assert_array_equal(rows[:, 0], r.t)
    np.testing.assert_array_equal(rows[:, 1:4], r.cal)  # bit for bit, NaN where empty
    status = np.genfromtxt(tmp_path / "rows.csv", delimiter=",", skip_header=1, usecols=(7,), dtype=str)
    assert [s if s != "no_mag" else "absent" for s in status] == list(r.mag_status)


@pytest.mark.parametrize("option,walks", [("off", (None, None)), ("2e-5,3e-3", (2e-5, 3e-3))])
def test_the_random_walk_option_is_the_ekfs_config(tmp_path, option, walks):
    # --random-walk sets EkfConfig's w_random_walk and V_random_walk (off:
    # unset, W and V constant): the command and Python with that config agree
    # bit for bit, and the result is not the default's.
    import ironcal

    log = ROOT / "tests" / "data" / "broad02_slow_rotation_35-85s.csv"
    run("calibrate", log, "--random-walk", option, "--json", tmp_path / "r.json")
    run("calibrate", log, "--json", tmp_path / "default.json")
    cmd = json.loads((tmp_path / "r.json").read_text())
    default = json.loads((tmp_path / "default.json").read_text())
    config = ironcal.CalibratorConfig()
    assert (config.ekf.w_random_walk, config.ekf.V_random_walk) == (1e-5, 1e-4)  # the documented default
    config.ekf.w_random_walk, config.ekf.V_random_walk = walks
    g = ironcal.load_csv(log)
    r = ironcal.calibrate(g.t, g.gyr, g.acc, g.mag, config=config, ref_q=g.ref_q)
    py = r.to_dict()
    for key in ("W", "V", "sigma_W", "sigma_V"):
        np.testing.assert_array_equal(np.asarray(cmd[key]), np.asarray(py[key]), err_msg=key)
    assert cmd["sigma_V"] != default["sigma_V"]


@pytest.mark.parametrize("method", ["ekf", "gyro-ekf", "ellipsoid", "smoother", "batch", "online"])
def test_the_demos_run_the_shipped_log_whole_with_no_flags_gives_the_magnets_calibration(tmp_path, method):
    # What tools/demo.sh runs, a user's first run: the whole shipped piece of
    # trial 34 (rest without the magnet, the magnet put on at rest, motion),
    # no options beyond the method. Measured: V within 0.2 uT of the batch's
    # [-1.67, 0.70, 13.70] uT and 2.99-3.05 deg against 14.0 deg raw, the
    # ellipsoid fit (which does not know of the change) 1.0 uT and 3.31 deg.
    p = run("calibrate", LOG, "--method", method, "--json", tmp_path / "r.json", rc=None)
    assert p.returncode in (0, 3), p.stderr
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["usable"], r["message"]
    assert np.linalg.norm(np.subtract(r["V"], [-1.67, 0.70, 13.70])) < (1.5 if method == "ellipsoid" else 0.5), r["V"]
    assert r["world_rms_angle_deg_raw"] > 13.5
    assert r["world_rms_angle_deg_after"] < (3.6 if method == "ellipsoid" else 3.2), r["world_rms_angle_deg_after"]


def test_help_and_version():
    h = run("calibrate", "--help").stdout
    assert h.startswith("usage: ironcal calibrate LOG.csv") and "--field-strength UT" in h and "--export-unusable" in h
    assert "exit codes: 0 done, 1 usage" in run("--help").stdout
    assert re.fullmatch(r"ironcal \d+\.\d+\.\d+\n", run("--version").stdout)


def test_outputs_are_checked_before_the_run(tmp_path):
    # The whole shared-log run would take a while; the bad path fails at once, writing nothing.
    p = run("calibrate", LOG, "--output", tmp_path / "rows.csv", "--json", tmp_path / "missing" / "r.json", rc=2)
    assert "does not exist" in p.stderr and not (tmp_path / "rows.csv").exists() and p.stdout == ""
    run("calibrate", LOG, *PIECE, "--plot", tmp_path / "new" / "plots", rc=None)
    assert (tmp_path / "new" / "plots" / "result.json").exists()  # created


@pytest.mark.parametrize("form", ["bom", "tab", "semicolon", "quoted"])
def test_other_csv_dialects_are_read(tmp_path, form):
    text = LOG.read_text()
    lines = text.splitlines()[:6000]
    if form == "bom":
        out = "\ufeff" + "\n".join(lines)
    elif form == "tab":
        out = "\n".join(l.replace(",", "\t") for l in lines)
    elif form == "semicolon":
        out = "\n".join(l.replace(",", ";") for l in lines)
    else:
        out = "\n".join([",".join(f'"{h}"' for h in lines[0].split(","))] + lines[1:])
    (tmp_path / "x.csv").write_text(out + "\n", encoding="utf-8")
    (tmp_path / "ref.csv").write_text("\n".join(lines) + "\n")
    a = run("calibrate", tmp_path / "x.csv", "--mag-time-offset", "0", "--json", tmp_path / "a.json", rc=None)
    b = run("calibrate", tmp_path / "ref.csv", "--mag-time-offset", "0", "--json", tmp_path / "b.json", rc=None)
    assert a.returncode == b.returncode in (0, 3), a.stderr
    ja, jb = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert ja["V"] == jb["V"] and ja["samples_used"] == jb["samples_used"] > 1000


def test_a_decimal_comma_is_named(tmp_path):
    (tmp_path / "x.csv").write_text("t;gx;gy;gz;ax;ay;az;mx;my;mz\n0;0,1;0;0;0;0;9,8;20;0;-40\n")
    assert "decimal comma" in run("calibrate", tmp_path / "x.csv", rc=2).stderr


def test_readme_documents_every_report_field():
    # The README's JSON table names every field of the result description (and no other).
    import ironcal

    text = (ROOT / "README.md").read_text()
    table = text[text.index("| key | meaning |"):text.index("`--output` writes one row per input row")]
    documented = set()
    for line in table.splitlines()[2:]:
        if line.startswith("|"):
            first = line.split("|")[1]
            documented |= set(re.findall(r"`([A-Za-z_][A-Za-z_0-9]*)", first))
    log = ironcal.simulate("figure8", duration=10.0)
    r = ironcal.calibrate(log.t, log.gyr, log.acc, log.mag, mag_time_offset=0.0)
    fields = set(r.fields()) - {"log"} | {"units"}  # units: the JSON's, Python's r.units
    assert fields - documented == set(), "fields missing from the README's table"
    assert documented - fields == set(), "README names fields the report does not have"
