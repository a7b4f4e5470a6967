"""The `ironcal` command installed with the Python package.

It is the C++ command (shipped inside the package, ``ironcal/_bin/ironcal``)
with flight logs added: ``ironcal calibrate flight.ulg`` reads the log with
`ironcal.logs`, and runs the C++ command on each magnetometer's rows (written
losslessly to a temporary CSV) with the same options, so a flight log gives
the same W, V, report, JSON, per-row CSV, exports and plots as a CSV of the
same rows. CSV logs and the other commands (distort, simulate, reproduce) go
to the C++ command unchanged.

Options for flight logs (every other option is the C++ command's):

  --magnetometer DEV|all   which device (device id, instance or topic; default all)
  --imu-topic T, --mag-topic T[,T...]   ROS bags (default: found by message type)
  --location LAT,LON[,ALT] where the log was recorded (default: its first GPS fix)
  --date YYYY-MM-DD        when (default: the GPS time, else today)
  --field-strength model   the World Magnetic Model's field strength as the gauge
  --vehicle-params OUT     the result in the vehicle's own parameters (PX4 CAL_MAGn_*,
                           ArduPilot COMPASS_*), for the matching device

Several magnetometers: each is calibrated on its own; an output path is
given per device as PATH with ``.DEVICE`` before its extension; after them,
the consistency check (heading and dip each calibrated device gives along
the log). Exit status: 2 if any device had bad input, 3 if any result is
not usable, else 0.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import numpy as np

_OWN = {"magnetometer", "imu-topic", "mag-topic", "location", "date", "vehicle-params"}
_PATH_OPTIONS = ("json", "output", "plot", "vehicle-params")
_CSV_LAYOUT = {"columns", "time-unit", "gyro-unit", "acc-unit", "mag-unit"}


def binary() -> str:
    """The C++ command: IRONCAL_CLI, else the one inside the package."""
    exe = os.environ.get("IRONCAL_CLI") or os.path.join(os.path.dirname(os.path.abspath(__file__)), "_bin", "ironcal")
    if not os.path.exists(exe):
        raise SystemExit(f"ironcal: the C++ command is missing ({exe}); reinstall the package (pip install .)")
    return exe


def _split(argv: list) -> tuple:
    """(positionals, [(option, value)] in order) of `calibrate`'s arguments;
    every option takes a value, --help / -h none."""
    pos, opts = [], []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("--help", "-h"):
            opts.append(("help", None))
        elif a.startswith("--") and len(a) > 2:
            if i + 1 >= len(argv):
                opts.append((a[2:], None))  # the C++ command names the missing value
            else:
                opts.append((a[2:], argv[i + 1]))
                i += 1
        else:
            pos.append(a)
        i += 1
    return pos, opts


def write_rows_csv(path: str, log) -> None:
    """The log's rows in the native CSV layout, every value exact (%.17g),
    an empty cell where a row has no reading."""
    cols = np.column_stack([log.t, log.gyr, log.acc, log.mag])
    text = np.char.mod("%.17g", cols)
    text[np.isnan(cols)] = ""
    with open(path, "w") as f:
        f.write("t,gx,gy,gz,ax,ay,az,mx,my,mz\n")
        f.write("\n".join(",".join(r) for r in text.tolist()))
        f.write("\n")


def _per_device(path: str, device, several: bool) -> str:
    if not several:
        return path
    root, ext = os.path.splitext(path)
    tag = str(device).strip("/").replace("/", "_")
    return f"{root}.{tag}{ext}"


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items() if not k.startswith("_")}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 16 else f"array{list(x.shape)}"
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    if hasattr(x, "__dataclass_fields__"):
        return type(x).__name__
    return x


def source_report(log) -> dict:
    """What `Log.info` says, for the JSON's ``source`` and the printed summary."""
    info = log.info
    keep = ("format", "device", "mag_source", "mag_rate_hz", "imu_source", "imu_rate_hz", "imu_calibration",
            "imu_other_sources", "other_sources", "appended",
            "calibration_parameters", "vehicle_calibration", "undone", "not_undone", "units", "skipped", "gps",
            "t0", "stamps_missing", "dev_id")
    return jsonable({k: info[k] for k in keep if k in info})


def _print_source(name: str, rep: dict, expected) -> None:
    print(f"{name}: {rep['format']} log, magnetometer {rep['device']}: {rep['mag_source']} at {rep['mag_rate_hz']} Hz, "
          f"IMU {rep['imu_source']} at {rep['imu_rate_hz']} Hz")
    if rep.get("vehicle_calibration"):
        print(f"  on-board calibration: {rep['vehicle_calibration']['applied']} ({rep['vehicle_calibration']['how']})")
    print(f"  undone: {rep['undone']}" + (f"; not undone: {rep['not_undone']}" if rep.get("not_undone") else ""))
    if rep.get("imu_calibration"):
        print(f"  IMU {rep['imu_calibration']}")
    if rep.get("appended"):
        print(f"  {rep['appended']}")
    sk = rep.get("skipped", {})
    n = {k: sum(v.values()) for k, v in sk.items()}
    if any(n.values()):
        print(f"  readings taken out: {json.dumps(sk)}")
    if expected:
        print(f"  expected field ({expected['model']}, {expected['lat']:.5f}, {expected['lon']:.5f}, "
              f"{expected['date']:.2f}): {expected['field_strength']:.2f} uT, inclination {expected['inclination']:.2f} deg, "
              f"declination {expected['declination']:.2f} deg")
    sys.stdout.flush()


def _expected(log, location, date):
    from .field_model import expected_field, parse_location

    gps = log.info.get("gps")
    if location is not None:
        lat, lon, alt = parse_location(location)
    elif gps:
        lat, lon, alt = gps["lat"], gps["lon"], gps["alt_m"]
    else:
        return None
    when = date
    if when is None and gps and gps.get("time_utc"):
        import datetime as dt

        when = dt.datetime.fromtimestamp(gps["time_utc"], dt.timezone.utc)
    return expected_field(lat, lon, alt, when)


DIP_WARNING_DEG = 10.0
FIELD_WARNING = 0.25


def compare_with_model(res: dict, expected: dict) -> dict:
    """The measured field strength and dip (the report's, from the final
    calibration) beside the model's; a warning past DIP_WARNING_DEG or
    FIELD_WARNING (fraction) of difference."""
    dip = (res.get("quality") or {}).get("dip_deg")
    F = res.get("field_strength")
    out = {"measured_field_strength": F, "measured_inclination": dip, "warnings": []}
    if dip is not None and abs(dip - expected["inclination"]) > DIP_WARNING_DEG:
        out["warnings"].append(f"dip {dip:.1f} deg against the model's {expected['inclination']:.1f}: the magnetometer's "
                               "axes may not be the IMU's (a mounting rotation not in the log's parameters), or the "
                               "site is disturbed")
    if F and abs(F - expected["field_strength"]) > FIELD_WARNING * expected["field_strength"]:
        out["warnings"].append(f"field strength {F:.1f} uT against the model's {expected['field_strength']:.1f}: a "
                               "disturbed site (indoors, near steel) or a scale error")
    return out


def calibrate_flight_log(path: str, opts: list) -> int:
    from . import logs

    own = {k: v for k, v in opts if k in _OWN}
    passed = [(k, v) for k, v in opts if k not in _OWN]
    layout = [k for k, _ in passed if k in _CSV_LAYOUT]
    if layout:
        print(f"ironcal: --{layout[0]} is for CSV logs; a {path} reader knows its format's units and fields",
              file=sys.stderr)
        return 1
    topics = {}
    if "imu-topic" in own:
        topics["imu"] = own["imu-topic"]
    if "mag-topic" in own:
        topics["mag"] = own["mag-topic"].split(",")
    try:
        all_logs = logs.load_logs(path, topics=topics or None)
    except (ValueError, OSError) as e:
        print(f"ironcal: {e}", file=sys.stderr)
        return 2
    want = own.get("magnetometer", "all")
    chosen = [lg for lg in all_logs if want == "all" or str(lg.info.get("device")) == want]
    if not chosen:
        print(f"ironcal: {path}: no magnetometer {want} (there are "
              f"{', '.join(str(lg.info.get('device')) for lg in all_logs)})", file=sys.stderr)
        return 1
    several = len(chosen) > 1
    codes, results = [], []
    with tempfile.TemporaryDirectory(prefix="ironcal-") as tmp:
        for lg in chosen:
            dev = lg.info.get("device")
            name = f"{path} [magnetometer {dev}]"
            try:
                expected = _expected(lg, own.get("location"), own.get("date"))
            except ValueError as e:
                print(f"ironcal: {e}", file=sys.stderr)
                return 1
            args = []
            json_path = None
            for k, v in passed:
                if k == "field-strength" and v == "model":
                    if expected is None:
                        print("ironcal: --field-strength model needs --location (the log has no GPS fix)",
                              file=sys.stderr)
                        return 1
                    v = repr(expected["field_strength"])
                if k in _PATH_OPTIONS and v is not None:
                    v = _per_device(v, dev, several)
                if k == "json":
                    json_path = v
                if k == "export" and v is not None:
                    v = ",".join(f"{p.split('=', 1)[0]}={_per_device(p.split('=', 1)[1], dev, several)}"
                                 if "=" in p else p for p in v.split(","))
                args += [f"--{k}"] + ([] if v is None else [v])
            csv = os.path.join(tmp, f"rows{len(codes)}.csv")
            write_rows_csv(csv, lg)
            rep = source_report(lg)
            _print_source(name, rep, expected)
            own_json = json_path or os.path.join(tmp, f"result{len(codes)}.json")
            cmd = [binary(), "calibrate", csv, "--log-name", name] + args + ([] if json_path else ["--json", own_json])
            rc = subprocess.run(cmd).returncode
            codes.append(rc)
            if rc in (0, 3) and os.path.exists(own_json):
                with open(own_json) as f:
                    res = json.load(f)
                res["source"] = rep
                res["expected_field"] = expected
                if expected:
                    cmp = compare_with_model(res, expected)
                    res["expected_field"] = dict(expected, **cmp)
                    dip = cmp["measured_inclination"]
                    print(f"  measured beside the model: field strength {res['field_strength']:.2f} uT (model "
                          f"{expected['field_strength']:.2f}), dip "
                          f"{'n/a' if dip is None else format(dip, '.2f')} deg (model {expected['inclination']:.2f})")
                    for w in cmp["warnings"]:
                        print(f"  warning: {w}")
                if json_path:
                    with open(json_path, "w") as f:
                        json.dump(res, f, indent=2)
                results.append((lg, res))
                if "vehicle-params" in own and res.get("usable"):
                    out = _per_device(own["vehicle-params"], dev, several)
                    write_vehicle_params(out, lg, np.asarray(res["W"]), np.asarray(res["V"]))
                elif "vehicle-params" in own:
                    print(f"ironcal: vehicle parameters not written for magnetometer {dev}: the result is not usable",
                          file=sys.stderr)
    if several:
        report_consistency(results)
    if 2 in codes or 1 in codes:
        return max(c for c in codes if c in (1, 2))
    return 3 if any(c != 0 for c in codes) else 0


def vehicle_parameters(log, W, V) -> dict:
    """The result as the vehicle's own parameters for the log's device."""
    from .logs import _dataflash

    info = log.info
    if info.get("format") == "ulog":
        cal = info.get("px4")
        if cal is None:
            raise ValueError(f"magnetometer {info.get('device')}: no CAL_MAGn_ID in the log matches it")
        return cal.parameters(W, V)
    if info.get("format") == "dataflash":
        return _dataflash.parameters(W, V, int(info["device"]))
    raise ValueError(f"{info.get('format')} logs carry no vehicle parameters")


def write_vehicle_params(path: str, log, W, V) -> None:
    try:
        p = vehicle_parameters(log, W, V)
    except ValueError as e:
        print(f"ironcal: vehicle parameters not written: {e}", file=sys.stderr)
        return
    with open(path, "w") as f:
        if log.info["format"] == "ulog":
            f.write("# PX4 parameters (QGroundControl .params: vehicle, component, name, value, type)\n")
            for k, v in p.items():
                f.write(f"1\t1\t{k}\t{v!r}\t{6 if isinstance(v, int) else 9}\n")
        else:
            f.write("# ArduPilot parameters (Mission Planner .parm)\n")
            for k, v in p.items():
                f.write(f"{k},{v!r}\n")
    print(f"  vehicle parameters: {path}")


def headings_and_dips(log, W, V):
    """Per magnetometer reading: time, tilt-compensated heading (°, from the
    accelerometer's up) and dip (°) of the calibrated field."""
    from . import apply

    ok = ~np.isnan(log.mag[:, 0])
    t = log.t[ok]
    acc = log.acc.copy()
    have = ~np.isnan(acc[:, 0])
    for k in range(3):  # the accelerometer at each magnetometer row, from its neighbours
        acc[:, k] = np.interp(log.t, log.t[have], acc[have, k])
    up = acc[ok] / np.linalg.norm(acc[ok], axis=1, keepdims=True)
    b = apply(np.asarray(W), np.asarray(V), log.mag[ok])
    bh = b - (b * up).sum(axis=1, keepdims=True) * up
    # A horizontal reference: the body x axis projected on the horizontal plane.
    x = np.array([1.0, 0.0, 0.0]) - up[:, :1] * up
    y = np.cross(up, x)
    heading = np.degrees(np.arctan2((bh * y).sum(axis=1), (bh * x).sum(axis=1)))
    dip = np.degrees(np.arcsin(np.clip(-(b * up).sum(axis=1) / np.linalg.norm(b, axis=1), -1, 1)))
    return t, heading, dip


HEADING_LIMIT_DEG = 5.0
DIP_LIMIT_DEG = 3.0


def consistency(results: list) -> dict:
    """Each usable device's median |difference| from the others' heading and
    dip along the log (at its readings, the others interpolated); a device
    beyond HEADING_LIMIT_DEG or DIP_LIMIT_DEG from the majority is named."""
    series = {}
    for lg, res in results:
        if res.get("usable"):
            series[str(lg.info.get("device"))] = (headings_and_dips(lg, res["W"], res["V"]), lg.info.get("t0"))
    out = {"devices": list(series), "pairs": [], "inconsistent": []}
    names = list(series)
    if len(names) < 2:
        out["note"] = "fewer than two usable magnetometers: nothing to compare"
        return out
    dev_h = {n: [] for n in names}
    dev_d = {n: [] for n in names}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            (ta, ha, da), t0a = series[a]
            (tb, hb, db), t0b = series[b]
            # the same clock: t is from each log's first reading; t0 in µs / ns ticks
            shift = 0.0 if t0a is None or t0b is None else (t0b - t0a) * (1e-6 if results[0][0].info["format"] in (
                "ulog", "dataflash") else 1e-9)
            tb_a = tb + shift
            lo, hi = max(ta[0], tb_a[0]), min(ta[-1], tb_a[-1])
            sel = (ta >= lo) & (ta <= hi)
            if sel.sum() < 3:
                continue
            hb_i = np.degrees(np.unwrap(np.radians(hb)))
            dh = (ha[sel] - np.interp(ta[sel], tb_a, hb_i) + 180.0) % 360.0 - 180.0
            dd = da[sel] - np.interp(ta[sel], tb_a, db)
            mh, md = float(np.median(np.abs(dh))), float(np.median(np.abs(dd)))
            out["pairs"].append({"a": a, "b": b, "heading_deg": mh, "dip_deg": md, "readings": int(sel.sum())})
            for n in (a, b):
                dev_h[n].append(mh)
                dev_d[n].append(md)
    for n in names:
        if dev_h[n] and (min(dev_h[n]) > HEADING_LIMIT_DEG or min(dev_d[n]) > DIP_LIMIT_DEG):
            out["inconsistent"].append(n)
    if len(names) == 2 and out["inconsistent"]:
        out["note"] = "two devices disagree: which one is wrong cannot be told from two"
    return out


def report_consistency(results: list) -> None:
    c = consistency(results)
    print("magnetometers compared (median |difference| along the log):")
    for p in c["pairs"]:
        print(f"  {p['a']} vs {p['b']}: heading {p['heading_deg']:.2f} deg, dip {p['dip_deg']:.2f} deg "
              f"({p['readings']} readings)")
    if c.get("note"):
        print(f"  {c['note']}")
    for n in c["inconsistent"]:
        print(f"  inconsistent compass: magnetometer {n} (beyond {HEADING_LIMIT_DEG} deg heading or "
              f"{DIP_LIMIT_DEG} deg dip from every other)")


_FLIGHT_HELP = __doc__.split("Options for flight logs (every other option is the C++ command's):")[1].split(
    "Several magnetometers")[0]


def calibrate_joint_flight_logs(paths: list, opts: list) -> int:
    """``calibrate A B ... --joint on`` where some log is a flight log: each
    log's magnetometer (--magnetometer, else its only one) written to a
    temporary CSV, the C++ command's joint batch over them, the JSON's log
    names and sources those of the flight logs."""
    from . import logs

    own = {k: v for k, v in opts if k in _OWN}
    bad = [k for k in own if k not in ("magnetometer",)] + [k for k, _ in opts if k in _CSV_LAYOUT]
    if bad:
        print(f"ironcal: --{bad[0]} is not taken by a joint calibration of flight logs", file=sys.stderr)
        return 1
    passed = [(k, v) for k, v in opts if k not in _OWN]
    want = own.get("magnetometer")
    with tempfile.TemporaryDirectory(prefix="ironcal-") as tmp:
        csvs, names, sources = [], [], []
        for k, path in enumerate(paths):
            try:
                found = logs.load_logs(path)
            except (ValueError, OSError) as e:
                print(f"ironcal: {e}", file=sys.stderr)
                return 2
            chosen = [lg for lg in found if want is None or str(lg.info.get("device")) == want]
            if len(chosen) != 1:
                have = ", ".join(str(lg.info.get("device")) for lg in found)
                print(f"ironcal: {path}: {'no' if not chosen else 'several'} magnetometer"
                      f"{' ' + want if want else 's'} ({have}); choose one with --magnetometer", file=sys.stderr)
                return 1
            lg = chosen[0]
            dev = lg.info.get("device")
            csv = os.path.join(tmp, f"log{k}.csv")
            write_rows_csv(csv, lg)
            csvs.append(csv)
            names.append(path if dev is None or lg.info.get("format") == "csv" else f"{path} [magnetometer {dev}]")
            sources.append(source_report(lg) if lg.info.get("format") != "csv" else {"format": "csv"})
        user_json = dict(passed).get("json")
        own_json = os.path.join(tmp, "result.json")
        args = []
        for k, v in passed:
            if k != "json":
                args += [f"--{k}"] + ([] if v is None else [v])
        cmd = [binary(), "calibrate", *csvs, "--log-name", "joint calibration of " + " ".join(names), *args,
               "--json", own_json]
        p = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
        out = p.stdout
        for c, n in zip(csvs, names):
            out = out.replace(c, n)
        sys.stdout.write(out)
        if user_json and os.path.exists(own_json):
            with open(own_json) as f:
                res = json.load(f)
            for part, n, src in zip(res.get("joint_logs", []), names, sources):
                part["log"] = n
                part["source"] = src
            with open(user_json, "w") as f:
                json.dump(res, f, indent=2)
        return p.returncode


_PYTHON_COMMANDS = """
commands of the Python package:
  fleet          many logs on Dask, a table of results, a report per device (ironcal fleet --help)
  simulate-fleet a simulated fleet of devices and logs (ironcal simulate-fleet --help)
"""


def cxx_command(argv: list):
    """The C++ command line that does all ``ironcal ARGV`` asks, when the
    Python layer adds nothing to it (a CSV log without flight-log or
    field-model options, the C++ command's other commands); else None."""
    if not argv or argv[0] in ("fleet", "simulate-fleet", "--help", "-h", "help"):
        return None
    if argv[0] == "calibrate" and len(argv) >= 2:
        from .logs import detect_format

        pos, opts = _split(argv[1:])
        if ("help", None) in opts:
            return None
        for p in pos:
            if p != "-" and os.path.exists(p):
                try:
                    if detect_format(p) != "csv":
                        return None
                except ValueError:
                    return None
        if any(k in _OWN for k, _ in opts) or ("field-strength", "model") in opts:
            return None
    return [binary()] + argv


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cxx = cxx_command(argv)
    if cxx is not None:
        return subprocess.run(cxx).returncode
    if argv and argv[0] in ("fleet", "simulate-fleet"):
        from . import fleet_command

        return fleet_command.main(argv)
    if not argv or argv[0] in ("--help", "-h", "help"):
        rc = subprocess.run([binary()] + argv).returncode
        print(_PYTHON_COMMANDS, end="", file=sys.stdout if argv else sys.stderr)
        return rc
    if len(argv) >= 2 and argv[0] == "calibrate":
        pos, opts = _split(argv[1:])
        if dict(opts).get("joint") == "on" and len(pos) >= 2 and all(os.path.exists(p) for p in pos):
            from .logs import detect_format

            try:
                if any(detect_format(p) != "csv" for p in pos):
                    return calibrate_joint_flight_logs(pos, opts)
            except ValueError as e:
                print(f"ironcal: {e}", file=sys.stderr)
                return 2
        if ("help", None) in opts:
            rc = subprocess.run([binary(), "calibrate", "--help"]).returncode
            print("\nflight logs (ULog, DataFlash, ROS 1/2 bags), read by the Python package:" + _FLIGHT_HELP.rstrip())
            return rc
        if len(pos) == 1 and pos[0] != "-" and os.path.exists(pos[0]):
            from .logs import detect_format

            try:
                fmt = detect_format(pos[0])
            except ValueError as e:
                print(f"ironcal: {e}", file=sys.stderr)
                return 2
            if fmt != "csv":
                return calibrate_flight_log(pos[0], opts)
            bad = [k for k, _ in opts if k in _OWN] + [k for k, v in opts if k == "field-strength" and v == "model"]
            if bad:
                if any(k == "field-strength" for k in bad) or "location" in bad or "date" in bad:
                    return _csv_with_model(argv, pos[0], opts)
                print(f"ironcal: --{bad[0]} is for flight logs (ULog, DataFlash, ROS bags)", file=sys.stderr)
                return 1
    return subprocess.run([binary()] + argv).returncode


def _csv_with_model(argv, path, opts) -> int:
    """A CSV with --location / --date: the field model's strength as the
    gauge (--field-strength model), the rest to the C++ command."""
    from .field_model import expected_field, parse_location

    own = dict(opts)
    if "location" not in own:
        print("ironcal: --field-strength model needs --location for a CSV log", file=sys.stderr)
        return 1
    try:
        e = expected_field(*parse_location(own["location"]), own.get("date"))
    except ValueError as err:
        print(f"ironcal: {err}", file=sys.stderr)
        return 1
    print(f"{path}: expected field ({e['model']}, {e['date']:.2f}): {e['field_strength']:.2f} uT, inclination "
          f"{e['inclination']:.2f} deg")
    sys.stdout.flush()
    args = []
    for k, v in opts:
        if k in ("location", "date"):
            continue
        if k == "field-strength" and v == "model":
            v = repr(e["field_strength"])
        args += [f"--{k}"] + ([] if v is None else [v])
    return subprocess.run([binary(), "calibrate", path] + args).returncode


if __name__ == "__main__":
    sys.exit(main())
