"""Many logs calibrated on Dask, a table of the results, and a report per device.

``calibrate_many(logs, options)`` runs ``ironcal calibrate LOG OPTIONS`` for
every log on a ``dask.distributed`` cluster: an embedded ``LocalCluster``
(one process per core, one thread each, listening on 127.0.0.1 only) unless
a ``client`` or a ``scheduler`` address is given — the same code path either
way. Each task runs the installed command in a child process, so a result is
the command's own (identical to running it on that log alone), and a log that
crashes the calibration or runs past ``timeout`` cannot take a worker down.

Results are never lost: each log's record (its table rows and the command's
JSON) is written to ``OUT/results/KEY.json`` as soon as it arrives, where KEY
hashes the log's content, the options and the ironcal version. A rerun skips
every log whose record exists; a timed-out log or one whose worker died is
recorded with its error and tried again by the next run. ``OUT/fleet.parquet``
and ``OUT/fleet.csv`` hold one row per log and magnetometer; ``OUT/devices.json``
the per-device report (see `device_report`).
"""
from __future__ import annotations

import csv
import dataclasses
import glob
import hashlib
import json
import os
import re
import subprocess
import sys
import time
from typing import Iterable, Optional, Sequence

import numpy as np

# Files a directory walk takes as logs (a ROS 2 bag directory is taken whole).
LOG_SUFFIXES = (".csv", ".csv.gz", ".ulg", ".bin", ".bag", ".db3", ".mcap")
# Options `calibrate_many` sets itself, or that would write files per log.
_REFUSED = {"json", "output", "plot", "export", "vehicle-params"}
def _version() -> str:
    try:
        from importlib.metadata import version

        return version("ironcal")
    except Exception:  # not installed as a package (a source tree on the path)
        return "unknown"


# Part of every result's key: a new version's results are not taken for an old one's.
VERSION_KEY = "ironcal-" + _version()

# Column order of the table (Parquet and CSV).
COLUMNS = [
    "path", "content_hash", "device", "magnetometer", "method", "usable", "verdict", "reasons",
    "W11", "W22", "W33", "W12", "W13", "W23", "V_x", "V_y", "V_z",
    "sigma_W11", "sigma_W22", "sigma_W33", "sigma_W12", "sigma_W13", "sigma_W23",
    "sigma_V_x", "sigma_V_y", "sigma_V_z", "field_strength", "rms_after", "time_offset_s",
    "changes_within", "judged_from_s", "exit_code", "run_time_s", "error", "worker", "key",
]
_W_IDX = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)]


@dataclasses.dataclass
class LogEntry:
    path: str
    device: Optional[str] = None  # from the manifest or the path pattern


def read_manifest(path: str) -> list:
    """A manifest CSV with the columns ``path`` and ``device`` (paths relative
    to the manifest's folder)."""
    base = os.path.dirname(os.path.abspath(path))
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or "path" not in rows[0]:
        raise ValueError(f"{path}: a manifest needs a header with 'path' (and 'device')")
    return [LogEntry(os.path.normpath(os.path.join(base, r["path"])), (r.get("device") or None)) for r in rows]


def _is_manifest(path: str) -> bool:
    if not path.endswith(".csv") or not os.path.isfile(path):
        return False
    with open(path, newline="", errors="replace") as f:
        head = f.readline(4096).strip().lower().split(",")
    return bool(head) and head[0] == "path"


def _walk(folder: str) -> list:
    out = []
    for root, dirs, files in os.walk(folder):
        if "metadata.yaml" in files:  # a ROS 2 bag directory
            out.append(root)
            dirs[:] = []
            continue
        dirs.sort()
        for f in sorted(files):
            p = os.path.join(root, f)
            # a table whose first column is "path" (a manifest, a truth table) is not a log
            if f.endswith(LOG_SUFFIXES) and not _is_manifest(p):
                out.append(p)
    return out


def expand(logs, device_pattern: Optional[str] = None) -> list:
    """Log entries from paths, folders (walked for LOG_SUFFIXES; a CSV whose
    header starts with ``path`` is a table, not a log), glob patterns and
    manifests;
    ``device_pattern`` (a regex; its group ``device``, else its first group,
    else the whole match) names the device of each log from its path where
    no manifest does."""
    if isinstance(logs, (str, os.PathLike)):
        logs = [logs]
    entries = []
    for item in logs:
        if isinstance(item, LogEntry):
            entries.append(item)
            continue
        item = os.fspath(item)
        if _is_manifest(item):
            entries += read_manifest(item)
        elif os.path.isdir(item) and not os.path.exists(os.path.join(item, "metadata.yaml")):
            entries += [LogEntry(p) for p in _walk(item)]
        elif os.path.exists(item):
            entries.append(LogEntry(item))
        else:
            hits = sorted(glob.glob(item, recursive=True))
            if not hits:
                raise ValueError(f"{item}: no such log, folder or pattern")
            entries += [LogEntry(p) for p in hits]
    if device_pattern:
        rx = re.compile(device_pattern)
        for e in entries:
            if e.device is None:
                m = rx.search(e.path)
                if m:
                    e.device = m.groupdict().get("device") or (m.group(1) if rx.groups else m.group(0))
    seen, unique = set(), []
    for e in entries:
        k = os.path.abspath(e.path)
        if k not in seen:
            seen.add(k)
            unique.append(e)
    return unique


def content_hash(path: str) -> str:
    """SHA-256 of the log's bytes (of a bag directory: its files' names and
    bytes, in sorted order)."""
    h = hashlib.sha256()
    files = [path] if os.path.isfile(path) else sorted(
        os.path.join(r, f) for r, _, fs in os.walk(path) for f in fs)
    for p in files:
        if len(files) > 1:
            h.update(os.path.relpath(p, path).encode() + b"\0")
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()


def result_key(digest: str, options: Sequence[str]) -> str:
    return hashlib.sha256("\0".join([VERSION_KEY, digest] + list(options)).encode()).hexdigest()[:24]


def _array(doc: dict, key: str, shape: tuple) -> np.ndarray:
    """doc[key] as floats of that shape; NaN where absent (an ellipsoid fit
    has no σ) or not numbers."""
    try:
        a = np.asarray(doc.get(key), dtype=float)
    except (TypeError, ValueError):
        a = np.empty(0)
    return a if a.shape == shape else np.full(shape, np.nan)


def _rows_of(doc: dict) -> dict:
    """The table's values from one calibrate JSON."""
    q = doc.get("quality") or {}
    W, sW = _array(doc, "W", (3, 3)), _array(doc, "sigma_W", (3, 3))
    V, sV = _array(doc, "V", (3,)), _array(doc, "sigma_V", (3,))
    row = {
        "method": doc.get("method"), "usable": bool(doc.get("usable")), "verdict": q.get("verdict"),
        "reasons": "; ".join(q.get("reasons") or []) or (doc.get("message") or ""),
        "field_strength": doc.get("field_strength"), "rms_after": doc.get("rms_after"),
        "time_offset_s": doc.get("mag_time_offset"),
        # The change detector's re-openings not rolled back: surroundings
        # that changed within the log (the result describes the last ones,
        # from judged_from_s).
        "changes_within": sum({"reopened": 1, "rolled_back": -1}.get(e.get("kind"), 0)
                              for e in doc.get("change_events") or []),
        "judged_from_s": doc.get("judged_from_s"),
        "magnetometer": str((doc.get("source") or {}).get("device", "")) or None,
    }
    for (i, j) in _W_IDX:
        row[f"W{i + 1}{j + 1}"] = float(W[i, j])
        row[f"sigma_W{i + 1}{j + 1}"] = float(sW[i, j])
    for k, a in enumerate("xyz"):
        row[f"V_{a}"] = float(V[k])
        row[f"sigma_V_{a}"] = float(sV[k])
    return row


def calibrate_one(path: str, options: Sequence[str], timeout: Optional[float] = None) -> dict:
    """``ironcal calibrate PATH OPTIONS`` in a child process: its exit code,
    the JSON of each magnetometer, the run time and, on failure, the error
    (the command's last message). Runs on a worker."""
    import socket
    import tempfile

    t0 = time.perf_counter()
    rec = {"exit_code": None, "docs": [], "error": None, "final": True, "worker": socket.gethostname()}
    with tempfile.TemporaryDirectory(prefix="ironcal-fleet-") as tmp:
        out = os.path.join(tmp, "result.json")
        argv = ["calibrate", path, *options, "--json", out]
        # What the installed command would run: the C++ command itself when
        # the Python layer adds nothing (a CSV log), which spares each task
        # an interpreter's start (0.4 s, as long as calibrating a 3-minute log).
        from .command import cxx_command

        cmd = cxx_command(argv) or [sys.executable, "-m", "ironcal.command", *argv]
        # Its own process group: a timeout ends the command and whatever it
        # started (a flight log's Python front runs the C++ command in turn).
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        try:
            _, stderr = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, 9)
            p.communicate()
            rec.update(error=f"timed out after {timeout:g} s", final=False)
        else:
            rec["exit_code"] = p.returncode
            for f in sorted(os.listdir(tmp)):
                if f.endswith(".json"):
                    with open(os.path.join(tmp, f)) as fh:
                        rec["docs"].append(json.load(fh))
            if p.returncode not in (0, 3) or not rec["docs"]:
                lines = [ln for ln in (stderr or "").strip().splitlines() if ln.strip()]
                rec["error"] = lines[-1] if lines else f"exit code {p.returncode}, no result"
                if p.returncode < 0:  # killed by a signal: not the log's fault
                    rec["final"] = False
    rec["run_time_s"] = time.perf_counter() - t0
    return rec


def _table_rows(entry: LogEntry, digest: str, key: str, rec: dict) -> list:
    base = {"path": entry.path, "content_hash": digest, "device": entry.device, "exit_code": rec.get("exit_code"),
            "run_time_s": rec.get("run_time_s"), "error": rec.get("error"), "worker": rec.get("worker"), "key": key}
    if not rec.get("docs"):
        return [dict({c: None for c in COLUMNS}, **base, usable=False)]
    return [dict({c: None for c in COLUMNS}, **base, **_rows_of(d)) for d in rec["docs"]]


class _Progress:
    def __init__(self, total: int, enabled: bool, what: str = "calibrate"):
        self.total, self.done, self.failed, self.enabled = total, 0, 0, enabled
        self.what = "logs" if what == "calibrate" else "joint calibrations"
        self.t0 = time.perf_counter()

    def step(self, failed: bool) -> None:
        self.done += 1
        self.failed += bool(failed)
        if not self.enabled:
            return
        width = 30
        n = int(width * self.done / max(1, self.total))
        rate = 60.0 * self.done / max(1e-9, time.perf_counter() - self.t0)
        sys.stderr.write(f"\rfleet: [{'#' * n}{'.' * (width - n)}] {self.done}/{self.total} {self.what}, "
                         f"{self.failed} failed, {rate:.1f}/min")
        if self.done == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def local_cluster(workers: Optional[int] = None, dashboard: bool = True):
    """The embedded cluster: one single-threaded worker process per core,
    scheduler and dashboard on 127.0.0.1 only."""
    import dask
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    # The workers' statistical profiler (a sample every 10 ms) and a system
    # monitor every 0.5 s take CPU from the tasks on a machine with a worker
    # per core; the dashboard's profile page is the only thing lost.
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.admin.system-monitor.interval": "2s"}):
        return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address="127.0.0.1:8787" if dashboard else None, silence_logs=40)


def tls_security(ca_file: Optional[str], cert: Optional[str], key: Optional[str]):
    """Dask TLS security from certificate files; None when none are given
    (then Dask's configuration decides, e.g. ``distributed.comm.tls.*``)."""
    if not (ca_file or cert or key):
        return None
    if not (ca_file and cert and key):
        raise ValueError("TLS needs all three of --tls-ca-file, --tls-cert and --tls-key")
    from distributed.security import Security

    return Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key, require_encryption=True)


@dataclasses.dataclass
class FleetResult:
    rows: list             # one dict per log and magnetometer, COLUMNS
    table: Optional[str]   # the Parquet file
    csv: Optional[str]
    devices: dict          # device_report
    computed: int          # logs calibrated by this run
    skipped: int           # logs whose result was already there
    wall_s: float
    joint: list = dataclasses.field(default_factory=list)  # joint=True: one row per group, JOINT_COLUMNS


def _record(out: str, sub: str, key: str, rec: dict) -> None:
    """Written whole or not at all (a rename), as soon as it arrives."""
    tmp = os.path.join(out, sub, key + ".json.part")
    with open(tmp, "w") as fh:
        json.dump(rec, fh)
    os.replace(tmp, os.path.join(out, sub, key + ".json"))


def _stored(out: str, sub: str, key: str) -> Optional[dict]:
    """A record a previous run finished (not a timeout, not a lost worker)."""
    have = os.path.join(out, sub, key + ".json")
    if not os.path.exists(have):
        return None
    with open(have) as f:
        rec = json.load(f)
    return rec if rec.get("final", True) else None


def _run(client, tasks: list, progress, what: str) -> dict:
    """tasks: (key, function, args); {key: record} as each finishes."""
    from distributed import as_completed

    futs = {client.submit(fn, *args, key=f"{what}-{key}", pure=False, retries=progress["retries"]): key
            for key, fn, args in tasks}
    bar = _Progress(len(tasks), progress["on"], what)
    done = {}
    for f in as_completed(futs):
        key = futs[f]
        try:
            rec = f.result()
        except Exception as err:  # KilledWorker, a lost connection ...
            rec = {"error": f"{type(err).__name__}: {err}", "docs": [], "final": False,
                   "exit_code": None, "run_time_s": None, "worker": None}
        done[key] = rec
        progress["store"](key, rec)
        bar.step(bool(rec.get("error")))
    return done


def calibrate_many(logs, options: Sequence[str] = (), out: str = "fleet", client=None, scheduler: Optional[str] = None,
                   security=None, workers: Optional[int] = None, timeout: Optional[float] = 600.0,
                   device_pattern: Optional[str] = None, progress: bool = True, threads: int = 1,
                   retries: int = 0, joint: bool = False) -> FleetResult:
    """Calibrate every log with the same ``calibrate`` options (a list of
    command-line words, e.g. ``["--method", "batch"]``) on Dask; see the
    module's description. ``threads``: Ceres threads per task (one per
    worker thread). ``retries``: Dask's retries of a task whose worker died.
    ``joint``: then, per device (and magnetometer), one calibration from its
    logs together (`joint_groups`; ``ironcal calibrate A B ... --joint on``)
    into OUT/joint.parquet, OUT/joint.csv and the device report."""
    from distributed import Client

    options = list(options)
    given = {o[2:] for o in options if o.startswith("--")}
    bad = sorted(given & _REFUSED)
    if bad:
        raise ValueError(f"--{bad[0]}: calibrate_many writes each log's JSON itself (OUT/results); "
                         "per-log files are not taken")
    if "joint" in given:
        raise ValueError("--joint: calibrate_many calibrates each log alone, then (joint=True) each device's together")
    if "threads" not in given:
        options += ["--threads", str(threads)]
    entries = expand(logs, device_pattern)
    for sub in ("results", "joint"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    t_start = time.perf_counter()
    todo, records = [], {}
    for e in entries:
        try:
            digest = content_hash(e.path)
        except OSError as err:
            records[e.path] = (e, None, None, {"error": f"cannot read: {err}", "docs": [], "final": True})
            continue
        key = result_key(digest, options)
        rec = _stored(out, "results", key)
        if rec is not None:
            records[e.path] = (e, digest, key, rec)
        else:
            todo.append((e, digest, key))

    own_cluster = own_client = None
    joint_rows = []
    try:
        def connect():
            nonlocal client, own_client, own_cluster
            if client is None:
                if scheduler:
                    client = own_client = Client(scheduler, security=security)
                else:
                    own_cluster = local_cluster(workers)
                    client = own_client = Client(own_cluster)
                if progress:
                    print(f"fleet: scheduler {client.scheduler.address}; dashboard "
                          f"{client.dashboard_link or 'not available (pip install bokeh)'}", file=sys.stderr)
            return client

        if todo:
            if progress:
                print(f"fleet: {len(todo)} logs to calibrate ({len(records)} already done)", file=sys.stderr)
            by_key = {key: (e, digest) for e, digest, key in todo}

            def store(key, rec):
                e, digest = by_key[key]
                rec["path"], rec["options"] = e.path, options
                _record(out, "results", key, rec)
                records[e.path] = (e, digest, key, rec)

            _run(connect(), [(key, calibrate_one, (e.path, options, timeout)) for e, digest, key in todo],
                 {"on": progress, "retries": retries, "store": store}, "calibrate")
        rows = []
        for e in entries:
            if e.path in records:
                e0, digest, key, rec = records[e.path]
                rows += _table_rows(e0, digest, key, rec)
        report = device_report(rows)
        if joint:
            joint_rows = _joint_step(rows, report, options, out, connect, timeout, progress, retries)
    finally:
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    for r in joint_rows:
        rep = report.get(r["group"])
        if rep is not None:
            rep.setdefault("joint", []).append({k: r[k] for k in ("logs", "paths", "usable", "verdict", "V_x", "V_y",
                                                                  "V_z", "sigma_V_x", "sigma_V_y", "sigma_V_z",
                                                                  "error")})
    table, csv_path = write_table(rows, out)
    if joint:
        write_table(joint_rows, out, "joint", JOINT_COLUMNS)
    with open(os.path.join(out, "devices.json"), "w") as f:
        json.dump(report, f, indent=2)
    return FleetResult(rows, table, csv_path, report, len(todo), len(entries) - len(todo),
                       time.perf_counter() - t_start, joint_rows)


JOINT_COLUMNS = ["group", "device", "magnetometer", "logs", "paths"] + [c for c in COLUMNS if c not in (
    "path", "content_hash", "device", "magnetometer", "worker")]


def joint_groups(rows: list, report: dict) -> list:
    """What a fleet calibrates jointly: per device (and magnetometer), the
    logs that gave a result (usable or not: a gentle log adds what it
    determines), in path order, split where the device report found a
    change of calibration confirmed by a later log; each stretch of two or
    more logs is one group."""
    groups = {}
    for r in rows:
        if r.get("error") or r.get("device") is None:
            continue
        name = str(r.get("device")) + (f"/{r['magnetometer']}" if r.get("magnetometer") else "")
        groups.setdefault(name, []).append(r)
    out = []
    for name, rs in groups.items():
        cuts = {c["path"] for c in (report.get(name) or {}).get("changes", []) if c.get("confirmed")}
        stretch = []
        for r in rs:
            if r["path"] in cuts and stretch:
                out.append((name, stretch))
                stretch = []
            stretch.append(r)
        out.append((name, stretch))
    return [(n, s) for n, s in out if len(s) >= 2]


def calibrate_joint_paths(paths: list, options: Sequence[str], magnetometer: Optional[str],
                          timeout: Optional[float]) -> dict:
    """``ironcal calibrate P1 P2 ... --joint on`` in a child process (as
    `calibrate_one`). Runs on a worker."""
    extra = ["--joint", "on"] + (["--magnetometer", magnetometer] if magnetometer else [])
    return calibrate_one(paths[0], list(paths[1:]) + list(options) + extra, timeout)


def _joint_step(rows, report, options, out, connect, timeout, progress, retries) -> list:
    # The joint problem is the batch's: other methods' options are dropped.
    opts, skip = [], False
    for o in options:
        if skip:
            skip = False
            continue
        if o == "--method":
            skip = True
            continue
        opts.append(o)
    groups = joint_groups(rows, report)
    tasks, recs, meta = [], {}, {}
    for name, rs in groups:
        paths = [r["path"] for r in rs]
        mag = rs[0].get("magnetometer")
        key = hashlib.sha256("\0".join([VERSION_KEY, "joint", mag or ""] + [r["content_hash"] for r in rs] + opts)
                             .encode()).hexdigest()[:24]
        meta[key] = (name, rs)
        rec = _stored(out, "joint", key)
        if rec is not None:
            recs[key] = rec
        else:
            tasks.append((key, calibrate_joint_paths, (paths, opts, mag, timeout)))
    if tasks:
        if progress:
            print(f"fleet: {len(tasks)} joint calibrations ({len(recs)} already done)", file=sys.stderr)

        def store(key, rec):
            rec["paths"], rec["options"] = [r["path"] for r in meta[key][1]], opts
            _record(out, "joint", key, rec)
            recs[key] = rec

        _run(connect(), tasks, {"on": progress, "retries": retries, "store": store}, "joint")
    out_rows = []
    for key, (name, rs) in meta.items():
        rec = recs[key]
        base = {"group": name, "device": rs[0].get("device"), "magnetometer": rs[0].get("magnetometer"),
                "logs": len(rs), "paths": ";".join(r["path"] for r in rs), "exit_code": rec.get("exit_code"),
                "run_time_s": rec.get("run_time_s"), "error": rec.get("error"), "key": key}
        doc = rec["docs"][0] if rec.get("docs") else None
        row = dict({c: None for c in JOINT_COLUMNS}, **base)
        if doc is not None:
            row.update({k: v for k, v in _rows_of(doc).items() if k in JOINT_COLUMNS and k != "magnetometer"})
        else:
            row["usable"] = False
        out_rows.append(row)
    return out_rows


def write_table(rows: list, out: str, name: str = "fleet", columns: Sequence[str] = COLUMNS) -> tuple:
    """OUT/NAME.parquet (pyarrow) and OUT/NAME.csv, in the columns given."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {c: [r.get(c) for r in rows] for c in columns}
    types = {c: pa.string() for c in ("path", "content_hash", "device", "magnetometer", "method", "verdict",
                                      "reasons", "error", "worker", "key", "group", "paths")}
    types["usable"] = pa.bool_()
    types["exit_code"] = pa.int32()
    types["logs"] = pa.int32()
    t = pa.table({c: pa.array(cols[c], type=types.get(c, pa.float64())) for c in columns})
    pq_path = os.path.join(out, f"{name}.parquet")
    pq.write_table(t, pq_path)
    csv_path = os.path.join(out, f"{name}.csv")
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        for r in rows:
            w.writerow({c: ("" if r.get(c) is None else r.get(c)) for c in columns})
    return pq_path, csv_path


# Two calibrations disagree when some V or W entry differs by more than
# CHANGE_SIGMAS combined σ and by more than the floor (the σ of a good log
# can be far below what a remounted part changes, and below the spread of
# real flights).
CHANGE_SIGMAS = 4.0
CHANGE_FLOOR_V = 1.0     # µT
CHANGE_FLOOR_W = 0.02
_ENTRIES = ["V_x", "V_y", "V_z"] + [f"W{i + 1}{j + 1}" for i, j in _W_IDX]


def _disagree(x, sx, ref, sref):
    """Entries where calibration x (σ sx) and ref (σ sref) disagree, and the
    differences."""
    floor = np.array([CHANGE_FLOOR_V] * 3 + [CHANGE_FLOOR_W] * 6)
    sig = np.sqrt(np.nan_to_num(sx, nan=0.0) ** 2 + np.nan_to_num(sref, nan=0.0) ** 2)
    d = x - ref
    return (np.abs(d) > CHANGE_SIGMAS * sig) & (np.abs(d) > floor), d, sig


def _nanmedian(S):
    """Column medians ignoring NaN; NaN for an all-NaN column, quietly."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(S, axis=0)


def device_report(rows: list) -> dict:
    """Per device (and magnetometer), its usable logs in path order (the
    manifest's, else the names'): the spread of their calibrations (standard
    deviation of each V and W entry), the **changes** — a log that disagrees
    with the device's calibration so far, followed by one that agrees with it
    (new surroundings from that log on) — and the **outliers**, a log that
    disagrees with both the logs before and after it."""
    groups = {}
    for r in rows:
        if r.get("device") is None and r.get("magnetometer") is None:
            continue
        name = str(r.get("device")) + (f"/{r['magnetometer']}" if r.get("magnetometer") else "")
        groups.setdefault(name, []).append(r)
    out = {}
    for name, rs in groups.items():
        ok = [r for r in rs if r.get("usable") and all(np.isfinite(r[c]) for c in _ENTRIES)]
        rep = {"logs": len(rs), "usable": len(ok), "changes": [], "outliers": []}
        out[name] = rep
        if not ok:
            continue
        X = np.array([[r[c] for c in _ENTRIES] for r in ok])
        S = np.array([[np.nan if r.get("sigma_" + c) is None else r["sigma_" + c] for c in _ENTRIES] for r in ok])
        rep["median"] = dict(zip(_ENTRIES, np.median(X, axis=0).tolist()))
        rep["spread"] = dict(zip(_ENTRIES, X.std(axis=0).tolist()))
        regime = [0]
        i = 1
        while i < len(ok):
            ref, sref = np.median(X[regime], axis=0), _nanmedian(S[regime])
            bad, d, sig = _disagree(X[i], S[i], ref, sref)
            if not bad.any():
                regime.append(i)
                i += 1
                continue
            worst = int(np.argmax(np.where(bad, np.abs(d) / np.maximum(sig, 1e-12), 0.0)))
            item = {"path": ok[i]["path"], "entries": [n for n, b in zip(_ENTRIES, bad) if b], "worst": _ENTRIES[worst],
                    "difference": float(d[worst]), "sigma": float(sig[worst])}
            nxt = i + 1 < len(ok)
            if nxt and not _disagree(X[i + 1], S[i + 1], ref, sref)[0].any():
                rep["outliers"].append(item)  # the next log agrees with the old regime again
                i += 1
                continue
            if nxt and _disagree(X[i + 1], S[i + 1], X[i], S[i])[0].any():
                rep["outliers"].append(item)  # the next log agrees with neither
                i += 1
                continue
            item["after"] = ok[i - 1]["path"]
            item["confirmed"] = nxt  # the last log's change is seen only once
            rep["changes"].append(item)
            regime = [i]
            i += 1
    return out


def print_report(res: FleetResult, file=sys.stdout) -> None:
    rows = res.rows
    n_err = sum(1 for r in rows if r.get("error"))
    n_ok = sum(1 for r in rows if r.get("usable"))
    print(f"fleet: {len(rows)} results ({res.computed} logs calibrated now, {res.skipped} already done) in "
          f"{res.wall_s:.1f} s: {n_ok} usable, {len(rows) - n_ok - n_err} not usable, {n_err} failed", file=file)
    for r in rows:
        if r.get("error"):
            print(f"  failed: {r['path']}: {r['error']}", file=file)
    for name, rep in res.devices.items():
        line = f"  device {name}: {rep['logs']} logs, {rep['usable']} usable"
        if "spread" in rep:
            s = rep["spread"]
            line += f"; spread of V {s['V_x']:.2f} {s['V_y']:.2f} {s['V_z']:.2f} uT"
        print(line, file=file)
        for kind in ("changes", "outliers"):
            for c in rep[kind]:
                what = "calibration changed from" if kind == "changes" else "disagrees with the logs around it:"
                print(f"    {what} {c['path']} ({c['worst']} {c['difference']:+.3f}, "
                      f"{c['difference'] / max(c['sigma'], 1e-12):+.1f} sigma; {', '.join(c['entries'])})"
                      + ("" if c.get("confirmed", True) else " [the last log: not confirmed by a later one]"),
                      file=file)
    for r in res.joint:
        if r.get("error"):
            print(f"  joint {r['group']} ({r['logs']} logs): failed: {r['error']}", file=file)
            continue
        print(f"  joint {r['group']} ({r['logs']} logs): {r['verdict']}, V [{r['V_x']:.2f}, {r['V_y']:.2f}, "
              f"{r['V_z']:.2f}] uT (1-sigma {r['sigma_V_x']:.2f}, {r['sigma_V_y']:.2f}, {r['sigma_V_z']:.2f}), "
              f"field {r['field_strength']:.2f} uT", file=file)
    print(f"  table: {res.table} and {res.csv}; per device: {os.path.join(os.path.dirname(res.table), 'devices.json')}"
          + (f"; joint: {os.path.join(os.path.dirname(res.table), 'joint.parquet')}" if res.joint else ""), file=file)


def simulate_fleet(out: str, devices: int = 10, logs_per_device: int = 20, duration: float = 180.0, seed: int = 1,
                   changing: int = 2, imu_rate: float = 100.0, mag_rate: float = 100.0) -> str:
    """A simulated fleet: ``devices`` devices with their own W, V, each with
    ``logs_per_device`` logs of every kind of motion (gzip CSV); the last
    ``changing`` devices get a new V and W (a new payload) from their second
    half of logs on. Writes OUT/manifest.csv (path, device) and OUT/truth.csv
    (path, device, motion, changed, W, V); returns the manifest's path."""
    from . import simulate

    rng = np.random.default_rng(seed)
    motions = ["figure8", "phone_call", "walking", "shaking", "figure8", "walking", "static", "vibration"]
    os.makedirs(out, exist_ok=True)
    man, truth = [], []
    for d in range(devices):
        name = f"vehicle{d:03d}"
        W, V = _random_iron(rng)
        for k in range(logs_per_device):
            changed = d >= devices - changing and k >= logs_per_device // 2
            if changed and k == logs_per_device // 2:
                W2, V2 = _random_iron(rng)
                W, V = 0.5 * (W + W2), V + V2 / 2
            motion = motions[(d + k) % len(motions)]
            lg = simulate(motion, duration=duration, seed=int(rng.integers(1 << 30)), imu_rate=imu_rate,
                          mag_rate=mag_rate, W=W, V=V)
            rel = os.path.join(name, f"log{k:03d}.csv.gz")
            os.makedirs(os.path.join(out, name), exist_ok=True)
            _write_csv_gz(os.path.join(out, rel), lg)
            man.append({"path": rel, "device": name})
            truth.append({"path": rel, "device": name, "motion": motion, "changed": int(changed),
                          **{f"W{i + 1}{j + 1}": W[i, j] for i, j in _W_IDX},
                          **{f"V_{a}": V[i] for i, a in enumerate("xyz")}})
    for fname, rows in (("manifest.csv", man), ("truth.csv", truth)):
        with open(os.path.join(out, fname), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return os.path.join(out, "manifest.csv")


def _random_iron(rng) -> tuple:
    A = rng.normal(0.0, 0.08, (3, 3))
    W = np.eye(3) + 0.5 * (A + A.T)
    W += (1.0 - np.linalg.eigvalsh(W).min() + 0.6) * np.eye(3) * (np.linalg.eigvalsh(W).min() < 0.6)
    V = rng.normal(0.0, 20.0, 3)
    return W, V


def _write_csv_gz(path: str, lg) -> None:
    import gzip

    cols = np.column_stack([lg.t, lg.gyr, lg.acc, lg.mag])
    text = np.char.mod("%.9g", cols)
    text[np.isnan(cols)] = ""
    with gzip.open(path, "wt", compresslevel=6) as f:
        f.write("t,gx,gy,gz,ax,ay,az,mx,my,mz\n")
        f.write("\n".join(",".join(r) for r in text.tolist()))
        f.write("\n")
