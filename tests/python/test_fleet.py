"""ironcal.fleet and `ironcal fleet`: many logs on Dask, results never lost."""
import json
import os
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from distributed import Client, LocalCluster  # noqa: E402

from ironcal import fleet  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "data")
SAMPLE_CSV = os.path.join(DATA, "broad02_slow_rotation_35-85s.csv")
SAMPLE_ULOG = os.path.join(DATA, "ulog", "sample_first25s.ulg")


def ironcal_cmd(*args, **kw):
    return subprocess.run([sys.executable, "-m", "ironcal.command", *args], capture_output=True, text=True, **kw)


def strip_times(doc):
    """A result without the run-time figures (solver time), which vary run to run."""
    if isinstance(doc, dict):
        return {k: strip_times(v) for k, v in doc.items() if k != "time_s"}
    if isinstance(doc, list):
        return [strip_times(v) for v in doc]
    return doc


@pytest.fixture(scope="module")
def small_fleet(tmp_path_factory):
    """4 devices × 4 logs of 25 s; the last device's W, V change at its third log."""
    d = tmp_path_factory.mktemp("fleet")
    man = fleet.simulate_fleet(str(d), devices=4, logs_per_device=4, duration=25.0, seed=3, changing=1)
    return d, man


@pytest.fixture(scope="module")
def cluster():
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as c, Client(c) as client:
        yield client


def test_expand_walks_folders_reads_manifests_and_names_devices(small_fleet, tmp_path):
    d, man = small_fleet
    from_man = fleet.expand(man)
    assert len(from_man) == 16 and {e.device for e in from_man} == {f"vehicle{k:03d}" for k in range(4)}
    walked = fleet.expand(str(d), device_pattern=r"(vehicle\d+)/")
    assert [os.path.abspath(e.path) for e in walked] == [os.path.abspath(e.path) for e in from_man]
    assert [e.device for e in walked] == [e.device for e in from_man]
    named = fleet.expand(os.path.join(str(d), "vehicle001", "*.csv.gz"), device_pattern=r"(?P<device>vehicle\d+)")
    assert len(named) == 4 and {e.device for e in named} == {"vehicle001"}
    with pytest.raises(ValueError, match="no such log"):
        fleet.expand(str(tmp_path / "missing*.ulg"))


def test_a_fleet_gives_every_log_a_row_and_a_rerun_skips_them(small_fleet, cluster, tmp_path):
    d, man = small_fleet
    out = str(tmp_path / "out")
    r1 = fleet.calibrate_many(man, ["--method", "ekf"], out=out, client=cluster, progress=False)
    assert r1.computed == 16 and r1.skipped == 0
    assert len(r1.rows) == 16 and not any(r["error"] for r in r1.rows)
    import pyarrow.parquet as pq

    t = pq.read_table(r1.table)
    assert t.num_rows == 16 and t.column_names == fleet.COLUMNS
    assert np.allclose(t.column("V_x").to_numpy(zero_copy_only=False), [r["V_x"] for r in r1.rows], equal_nan=True)
    # Against the truth: the moving logs' V is found.
    truth = {row.split(",")[0]: row.split(",") for row in open(os.path.join(str(d), "truth.csv")).read().split()[1:]}
    moving = [r for r in r1.rows if r["usable"] and r["verdict"] == "good"]
    assert len(moving) >= 4
    for r in moving:
        rel = os.path.relpath(r["path"], str(d))
        V_true = np.array([float(x) for x in truth[rel][-3:]])
        assert np.linalg.norm(np.array([r["V_x"], r["V_y"], r["V_z"]]) - V_true) < 1.5, (rel, r["verdict"])
    r2 = fleet.calibrate_many(man, ["--method", "ekf"], out=out, client=cluster, progress=False)
    assert r2.computed == 0 and r2.skipped == 16
    assert [strip_times(a) for a in r2.rows] == [strip_times(a) for a in r1.rows]
    # Other options: other results, not the stored ones.
    r3 = fleet.calibrate_many(fleet.expand(man)[:2], ["--method", "ellipsoid"], out=out, client=cluster,
                              progress=False)
    assert r3.computed == 2 and {r["method"] for r in r3.rows} == {"ellipsoid"}


def test_each_result_is_the_commands_own(tmp_path, cluster):
    logs = [SAMPLE_CSV, SAMPLE_ULOG]
    opts = ["--method", "batch", "--threads", "1"]
    res = fleet.calibrate_many(logs, opts, out=str(tmp_path / "out"), client=cluster, progress=False)
    assert not any(r["error"] for r in res.rows)
    for path in logs:
        alone = tmp_path / "alone.json"
        p = ironcal_cmd("calibrate", path, *opts, "--json", str(alone))
        assert p.returncode in (0, 3), p.stderr
        recs = [json.load(open(os.path.join(str(tmp_path / "out"), "results", r["key"] + ".json")))
                for r in res.rows if r["path"] == path]
        docs = recs[0]["docs"]
        mine = sorted(str(tmp_path / f) for f in os.listdir(tmp_path) if f.startswith("alone") and f.endswith(".json"))
        assert len(mine) == len(docs)
        for f, doc in zip(mine, docs):
            assert strip_times(json.load(open(f))) == strip_times(doc)
            os.remove(f)


def test_a_change_within_a_log_is_in_its_row(tmp_path, cluster):
    # The shipped piece of trial 34: a magnet put on at rest, 5 s in. Every
    # method that watches for changes says so, and from when its result holds.
    log = os.path.join(DATA, "broad34_attached_magnet_40-100s.csv")
    clean = SAMPLE_CSV
    for method in ("ekf", "batch"):
        res = fleet.calibrate_many([log, clean], ["--method", method, "--threads", "1"], out=str(tmp_path / method),
                                   client=cluster, progress=False)
        row = {r["path"]: r for r in res.rows}
        assert row[log]["changes_within"] == 1, (method, row[log])
        assert 45.0 < row[log]["judged_from_s"] < 52.0, (method, row[log]["judged_from_s"])
        assert row[clean]["changes_within"] == 0, (method, row[clean])


def test_bad_logs_and_timeouts_are_rows_and_nothing_else_is_lost(small_fleet, cluster, tmp_path):
    d, man = small_fleet
    garbage = tmp_path / "garbage.csv"
    garbage.write_bytes(os.urandom(3000))
    truncated = tmp_path / "truncated.ulg"
    truncated.write_bytes(open(SAMPLE_ULOG, "rb").read()[:5000])
    good = [e.path for e in fleet.expand(man)[:3]]
    out = str(tmp_path / "out")
    res = fleet.calibrate_many(good + [str(garbage), str(truncated)], [], out=out, client=cluster, progress=False)
    by = {r["path"]: r for r in res.rows}
    assert by[str(garbage)]["error"] and by[str(garbage)]["exit_code"] == 2
    assert by[str(truncated)]["error"]
    assert all(not by[p]["error"] and by[p]["exit_code"] in (0, 3) for p in good)
    # A bad log's error is its result: the rerun does not try it again.
    again = fleet.calibrate_many(good + [str(garbage)], [], out=out, client=cluster, progress=False)
    assert again.computed == 0
    # A timeout is recorded, and tried again by the next run.
    slow = [e.path for e in fleet.expand(man)[3:5]]
    t = fleet.calibrate_many(slow, ["--method", "batch"], out=out, client=cluster, progress=False, timeout=0.01)
    assert all("timed out" in r["error"] for r in t.rows)
    t2 = fleet.calibrate_many(slow, ["--method", "batch"], out=out, client=cluster, progress=False)
    assert t2.computed == 2 and not any(r["error"] for r in t2.rows)


def test_a_worker_killed_mid_run_loses_nothing(small_fleet, tmp_path):
    d, man = small_fleet
    out = str(tmp_path / "out")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as c, Client(c) as client:
        pids = client.run(os.getpid)
        killed = []

        def kill_one():
            results = os.path.join(out, "results")
            deadline = time.time() + 120
            while time.time() < deadline:
                if os.path.isdir(results) and len(os.listdir(results)) >= 2:
                    pid = sorted(pids.values())[0]
                    os.kill(pid, 9)
                    killed.append(pid)
                    return
                time.sleep(0.05)

        th = threading.Thread(target=kill_one)
        th.start()
        res = fleet.calibrate_many(man, ["--method", "batch"], out=out, client=client, progress=False)
        th.join()
        assert killed, "no worker was killed"
        assert len(res.rows) == 16 and not any(r["error"] for r in res.rows), [r["error"] for r in res.rows]
        # The nanny starts another worker; the run may end before it has
        # registered (the surviving worker finishing the rest), so wait for it.
        client.wait_for_workers(2, timeout=60)
        assert len(set(client.run(os.getpid).values()) - set(pids.values())) >= 1


def test_device_report_names_the_change_and_an_outlier():
    def row(path, V, sV=0.1):
        r = {"path": path, "device": "d", "magnetometer": None, "usable": True}
        for k, a in enumerate("xyz"):
            r[f"V_{a}"], r[f"sigma_V_{a}"] = V[k], sV
        for n in ("W11", "W22", "W33"):
            r[n], r["sigma_" + n] = 1.0, 0.005
        for n in ("W12", "W13", "W23"):
            r[n], r["sigma_" + n] = 0.0, 0.005
        return r

    V = np.array([10.0, -5.0, 20.0])
    rows = [row(f"log{k}", V + 0.05 * k) for k in range(4)]
    rows.insert(2, row("log_outlier", V + [6.0, 0, 0]))
    rows += [row(f"new{k}", V + [0, 8.0, 0]) for k in range(3)]
    rep = fleet.device_report(rows)["d"]
    assert [c["path"] for c in rep["changes"]] == ["new0"] and rep["changes"][0]["after"] == "log3"
    assert rep["changes"][0]["worst"] == "V_y" and rep["changes"][0]["confirmed"]
    assert [c["path"] for c in rep["outliers"]] == ["log_outlier"]
    quiet = fleet.device_report([row(f"log{k}", V + 0.05 * k) for k in range(5)])["d"]
    assert quiet["changes"] == [] and quiet["outliers"] == []


def test_the_simulated_changing_device_is_reported(small_fleet, cluster, tmp_path):
    d, man = small_fleet
    res = fleet.calibrate_many(man, ["--method", "batch"], out=str(tmp_path / "out"), client=cluster, progress=False)
    changed = {k for k, rep in res.devices.items() if rep["changes"]}
    assert "vehicle003" in changed, json.dumps(res.devices, indent=1)
    assert changed <= {"vehicle003"}, json.dumps(res.devices, indent=1)


def test_tls_scheduler_is_the_same_path(small_fleet, tmp_path):
    pytest.importorskip("cryptography")
    from distributed.security import Security

    sec = Security.temporary()
    d, man = small_fleet
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      security=sec, protocol="tls://") as c:
        assert c.scheduler_address.startswith("tls://127.0.0.1")
        res = fleet.calibrate_many(fleet.expand(man)[:2], [], out=str(tmp_path / "out"), scheduler=c.scheduler_address,
                                   security=sec, progress=False)
        assert len(res.rows) == 2 and not any(r["error"] for r in res.rows)


def test_fleet_command_end_to_end(small_fleet, tmp_path):
    d, man = small_fleet
    sub = tmp_path / "two"
    os.makedirs(sub / "vehicle000")
    for f in sorted(os.listdir(os.path.join(str(d), "vehicle000")))[:2]:
        shutil.copy(os.path.join(str(d), "vehicle000", f), sub / "vehicle000" / f)
    out = tmp_path / "out"
    p = ironcal_cmd("fleet", str(sub), "--out", str(out), "--device-pattern", r"(vehicle\d+)", "--workers", "2",
                    "--method", "ekf")
    assert p.returncode == 0, p.stderr
    assert "dashboard" in p.stderr and "127.0.0.1" in p.stderr
    assert "2 results" in p.stdout and "device vehicle000: 2 logs" in p.stdout
    assert (out / "fleet.parquet").exists() and (out / "fleet.csv").exists() and (out / "devices.json").exists()
    p = ironcal_cmd("fleet", str(sub), "--out", str(out), "--json", "x.json")
    assert p.returncode == 1 and "--json" in p.stderr
    p = ironcal_cmd("fleet", "--out", str(out))
    assert p.returncode == 1 and "needs logs" in p.stderr
    p = ironcal_cmd("fleet", str(sub), "--tls-cert", "c.pem")
    assert p.returncode == 1 and "TLS" in p.stderr
    p = ironcal_cmd("simulate-fleet", str(tmp_path / "sim"), "--devices", "1", "--logs-per-device", "1",
                    "--duration", "5")
    assert p.returncode == 0 and (tmp_path / "sim" / "manifest.csv").exists()
    p = ironcal_cmd("simulate-fleet", str(tmp_path / "sim"), "--devices", "0")
    assert p.returncode == 1 and "at least 1" in p.stderr


def turned_pair(tmp_path):
    """The shipped trial 02 piece (it turns about the sensor's x axis only)
    and the same readings from a sensor mounted turned 90 deg about z (it
    turns about y), both distorted with the same W, V: each alone leaves a
    column of W poorly determined, the two together do not."""
    import ironcal

    src = ironcal.load_csv(SAMPLE_CSV)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    W = np.array([[1.1, 0.05, -0.02], [0.05, 0.95, 0.03], [-0.02, 0.03, 1.02]])
    V = np.array([-8.0, 12.0, -30.0])
    paths = []
    os.makedirs(tmp_path / "dev", exist_ok=True)
    for k, rot in enumerate((np.eye(3), R)):
        lg = ironcal.Log(src.t, src.gyr @ rot.T, src.acc @ rot.T, (src.mag @ rot.T) @ W.T + V)
        path = str(tmp_path / "dev" / f"log{k}.csv")
        from ironcal.command import write_rows_csv

        write_rows_csv(path, lg)
        paths.append(path)
    return paths, W, V


def test_joint_calibration_determines_what_no_single_gentle_log_does(tmp_path, cluster):
    import ironcal

    paths, W, V = turned_pair(tmp_path)
    res = fleet.calibrate_many([str(tmp_path / "dev")], ["--method", "batch"], out=str(tmp_path / "out"),
                               client=cluster, progress=False, device_pattern=r"/(dev)/", joint=True)
    alone = {r["path"]: r for r in res.rows}
    assert all(alone[p]["verdict"] != "good" for p in paths)
    assert len(res.joint) == 1
    j = res.joint[0]
    assert j["logs"] == 2 and j["verdict"] == "good" and not j["error"]
    assert j["sigma_W11"] < 0.5 * alone[paths[0]]["sigma_W11"]
    assert j["sigma_W22"] < 0.5 * alone[paths[1]]["sigma_W22"]
    assert os.path.exists(tmp_path / "out" / "joint.parquet")
    assert res.devices["dev"]["joint"][0]["logs"] == 2
    # The Python API: the same problem, the same answer as the command's.
    logs = [ironcal.load_csv(p) for p in paths]
    r = ironcal.calibrate_joint(logs, names=paths)
    assert [p["log"] for p in r.joint_logs] == paths
    assert np.allclose(r.V, [j["V_x"], j["V_y"], j["V_z"]], atol=1e-6)
    assert r.cal.shape[0] == sum(lg.t.size for lg in logs)
    # A rerun finds the joint result stored.
    again = fleet.calibrate_many([str(tmp_path / "dev")], ["--method", "batch"], out=str(tmp_path / "out"),
                                 client=cluster, progress=False, device_pattern=r"/(dev)/", joint=True)
    assert again.computed == 0 and again.joint[0]["V_x"] == j["V_x"]


def test_joint_from_the_command(tmp_path):
    paths, W, V = turned_pair(tmp_path)
    p = ironcal_cmd("calibrate", *paths, "--joint", "on", "--json", str(tmp_path / "j.json"))
    assert p.returncode == 0, p.stderr
    doc = json.load(open(tmp_path / "j.json"))
    assert doc["method"] == "batch" and len(doc["joint_logs"]) == 2
    assert doc["quality"]["verdict"] == "good"
    p = ironcal_cmd("calibrate", *paths, "--joint", "on", "--method", "ekf")
    assert p.returncode == 1 and "batch" in p.stderr
    p = ironcal_cmd("calibrate", paths[0], "--joint", "on")
    assert p.returncode == 1 and "two or more" in p.stderr
    # A flight log (one magnetometer) with a CSV: named in the result.
    p = ironcal_cmd("calibrate", SAMPLE_ULOG, paths[0], "--joint", "on", "--json", str(tmp_path / "f.json"))
    assert p.returncode in (0, 3), p.stderr
    doc = json.load(open(tmp_path / "f.json"))
    assert doc["joint_logs"][0]["log"] == f"{SAMPLE_ULOG} [magnetometer 262144]"
    assert doc["joint_logs"][0]["source"]["format"] == "ulog" and doc["joint_logs"][1]["log"] == paths[0]
    p = ironcal_cmd("calibrate", SAMPLE_ULOG, paths[0], "--joint", "on", "--magnetometer", "7")
    assert p.returncode == 1 and "no magnetometer 7" in p.stderr
