"""``ironcal fleet`` and ``ironcal simulate-fleet`` (see `ironcal.fleet`)."""
from __future__ import annotations

import sys

FLEET_HELP = """usage: ironcal fleet LOG|DIR|PATTERN|MANIFEST.csv ... [fleet options] [calibrate options]
Calibrate every log with the same calibrate options on Dask (an embedded
cluster on 127.0.0.1, one single-threaded worker process per core, unless
--scheduler is given); a table of the results and a report per device.

fleet options:
  --out DIR                 results: DIR/fleet.parquet, DIR/fleet.csv, DIR/devices.json,
                            DIR/results/ (one record per log; a rerun skips what is there) (default fleet)
  --manifest M.csv          logs and their devices (columns path, device); also accepted as a LOG
  --device-pattern REGEX    the device from each log's path (group 'device', else the first group)
  --workers N               embedded cluster: worker processes (default: one per core)
  --scheduler ADDRESS       an existing Dask scheduler (tcp://... or tls://...) instead
  --tls-ca-file F, --tls-cert F, --tls-key F
                            TLS to the scheduler (else Dask's configuration's security)
  --timeout S               per log (default 600); a timed-out log is recorded and retried by a rerun
  --threads N               Ceres threads per log (default 1: one per worker)
  --progress on|off         progress bar on stderr (default on)
  --joint on|off            then one calibration per device from its logs together (the batch over
                            them; split where the device's calibration changed): DIR/joint.parquet (default off)

Every other option goes to each log's `ironcal calibrate` (--json, --output,
--plot, --export and --vehicle-params are refused: the results are in DIR).
Exit status: 0 if every log gave a result, 2 if some failed.
"""

SIM_HELP = """usage: ironcal simulate-fleet OUT_DIR [options]
A simulated fleet: devices with their own W, V, logs of every kind of motion
(gzip CSV), OUT_DIR/manifest.csv (path, device) and OUT_DIR/truth.csv.

options:
  --devices N               (default 10)
  --logs-per-device N       (default 20)
  --duration S              each log's length (default 180)
  --changing N              devices whose W, V change halfway through their logs (default 2)
  --seed N                  (default 1)
"""

_FLEET = {"out", "manifest", "device-pattern", "workers", "scheduler", "tls-ca-file", "tls-cert", "tls-key",
          "timeout", "threads", "progress", "joint"}


def _fail(msg: str) -> int:
    print(f"ironcal: {msg}", file=sys.stderr)
    return 1


def _number(opts: dict, k: str, default, kind=float, minimum=0):
    if k not in opts:
        return default
    try:
        v = kind(opts[k])
    except (TypeError, ValueError):
        raise ValueError(f"--{k}: expected a {'whole ' if kind is int else ''}number, got {opts[k]!r}")
    if not v >= minimum:
        raise ValueError(f"--{k}: at least {minimum}, got {opts[k]}")
    return v


def fleet(args: list) -> int:
    from . import fleet as fl
    from .command import _split

    pos, opts = _split(args)
    if ("help", None) in opts:
        print(FLEET_HELP, end="")
        return 0
    own = {k: v for k, v in opts if k in _FLEET}
    for k, v in opts:
        if v is None:
            return _fail(f"--{k} needs a value")
    passed = []
    for k, v in opts:
        if k not in _FLEET:
            passed += [f"--{k}", v]
    logs = pos + ([own["manifest"]] if "manifest" in own else [])
    if not logs:
        return _fail("fleet needs logs: files, folders, glob patterns or a manifest (ironcal fleet --help)")
    try:
        security = fl.tls_security(own.get("tls-ca-file"), own.get("tls-cert"), own.get("tls-key"))
        if security is not None and "scheduler" not in own:
            raise ValueError("TLS options go with --scheduler (the embedded cluster listens on 127.0.0.1 only)")
        for k in ("progress", "joint"):
            if own.get(k, "on") not in ("on", "off"):
                raise ValueError(f"--{k}: on or off")
        res = fl.calibrate_many(logs, passed, out=own.get("out", "fleet"), scheduler=own.get("scheduler"),
                                security=security, workers=_number(own, "workers", None, int, 1),
                                timeout=_number(own, "timeout", 600.0, float, 1e-3), device_pattern=own.get("device-pattern"),
                                progress=own.get("progress", "on") == "on", threads=_number(own, "threads", 1, int),
                                joint=own.get("joint") == "on")
    except ValueError as e:
        return _fail(str(e))
    fl.print_report(res)
    return 2 if any(r.get("error") for r in res.rows) else 0


def simulate_fleet(args: list) -> int:
    from . import fleet as fl
    from .command import _split

    pos, opts = _split(args)
    if ("help", None) in opts:
        print(SIM_HELP, end="")
        return 0
    if len(pos) != 1:
        return _fail("simulate-fleet needs OUT_DIR (ironcal simulate-fleet --help)")
    o = dict(opts)
    unknown = set(o) - {"devices", "logs-per-device", "duration", "changing", "seed"}
    if unknown:
        return _fail(f"simulate-fleet: unknown option --{sorted(unknown)[0]}")
    try:
        man = fl.simulate_fleet(pos[0], devices=_number(o, "devices", 10, int, 1),
                                logs_per_device=_number(o, "logs-per-device", 20, int, 1),
                                duration=_number(o, "duration", 180.0, float, 1.0), seed=_number(o, "seed", 1, int),
                                changing=_number(o, "changing", 2, int))
    except ValueError as e:
        return _fail(str(e))
    print(f"simulate-fleet: {man} (and truth.csv beside it)")
    return 0


def main(argv: list) -> int:
    return fleet(argv[1:]) if argv[0] == "fleet" else simulate_fleet(argv[1:])
