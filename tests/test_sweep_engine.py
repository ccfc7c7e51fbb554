"""The sweep engine (openmm_sedim.app.sweep) on a 2-worker LocalCluster: results, kill -9 of a
worker, kill -9 of the client and resume, blown-up points, bad sweep files.

Every point is a tiny run (N = 11 beads, t ≤ 30) on the Reference platform, so a point
run by the engine is compared bit for bit with ``openmm-sedim run`` of the same
configuration.  One cluster serves the whole module.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import warnings

import h5py
import numpy as np
import pandas as pd
import pytest
import tomli_w

from openmm_sedim.analysis.pipeline import analyze_run
from openmm_sedim.app import cli
from openmm_sedim.app.sweep import read_results, run_point, run_sweep, sweep_client
from openmm_sedim.app.sweep_spec import load_sweep
from openmm_sedim.io.h5md import TRAJECTORY_NAME

BASE = {"model": {"beads": 11}, "noise": {"amplitude": 1e-6}, "run": {"time": 20.0, "report_interval": 1.0}}
# two filaments with noise, as the kill -9 tests of test_reliability: RNG state and pair forces resumed
LONG = {"model": {"beads": 11, "filaments": 2, "field": 1000.0}, "initial": {"separation": 10.0},
        "noise": {"amplitude": 1e-4}, "integrator": {"tolerance": 1e-5},
        "run": {"time": 30.0, "report_interval": 0.5, "checkpoint_interval": 20}}


def _quiet(msg):
    pass


@pytest.fixture(scope="module")
def client():
    with sweep_client(workers=2, log=_quiet, dashboard_address=None) as c:
        yield c


def _write(path, d):
    path.write_text(tomli_w.dumps(d))
    return str(path)


def _positions(run_dir):
    with h5py.File(os.path.join(run_dir, TRAJECTORY_NAME), "r") as f:
        return f["particles/all/position/time"][:], f["particles/all/position/value"][:]


def _standalone(tmp_path, point_dir, name="alone"):
    """``openmm-sedim run`` of a point's config.toml; its trajectory must equal the point's bit for bit."""
    out = str(tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli.main(["run", os.path.join(point_dir, "config.toml"), "--out", out, "--no-progress", "--no-plot"])
    assert rc == 0
    ta, pa = _positions(point_dir)
    tb, pb = _positions(out)
    np.testing.assert_array_equal(ta, tb)
    assert np.array_equal(pa, pb), f"max |dr| = {np.abs(pa - pb).max()}"
    return out


def test_six_points_on_two_workers(tmp_path, client):
    spec = _write(tmp_path / "s.toml", {"base": BASE, "sweep": {"grid": {"model.field": [195.0, 1000.0, 3000.0],
                                                                          "noise.seed": [1, 2]}}})
    out = str(tmp_path / "out")
    df = run_sweep(spec, out, client=client, progress=False, log=_quiet)
    assert list(df["point"]) == [f"p{i:05d}" for i in range(6)]
    assert list(df.columns[:4]) == ["point", "model.field", "noise.seed", "status"]
    assert list(df["model.field"]) == [195.0, 195.0, 1000.0, 1000.0, 3000.0, 3000.0]
    assert list(df["noise.seed"]) == [1, 2] * 3
    assert (df["status"] == "done").all() and df["cause"].isna().all()
    assert (df["sim_time"] == 20.0).all() and (df["frames"] == 21).all()
    assert np.all(np.isfinite(df["chi2z_0"])) and np.all(df["wall_s"] > 0)
    # the stored table is the returned one; the stored sweep is the same sweep
    pd.testing.assert_frame_equal(read_results(out), df)
    assert load_sweep(os.path.join(out, "sweep.toml")).fingerprint() == load_sweep(spec).fingerprint()
    prov = json.load(open(os.path.join(out, "provenance.json")))
    assert prov["version"] and "git_commit" in prov and prov["sessions"][0]["to_run"] == 6
    # the χ₂,z the engine recorded is that of the point's own trajectory, and a standalone run is the same run
    alone = _standalone(tmp_path, os.path.join(out, "points", "p00003"))
    an = analyze_run(alone, plots=False)
    row = df.iloc[3]
    assert row["chi2z_0"] == an.stationary[0]["chi2z"][0] and row["chi4z_hw_0"] == an.stationary[0]["chi4z"][1]
    assert row["omega_0"] == an.omega[0] and row["chi2z_end_0"] == an.chi[-1, 0, 2, 2]
    # a rerun into the same directory runs nothing
    again = run_sweep(spec, out, client=client, progress=False, log=_quiet)
    pd.testing.assert_frame_equal(again, df)


def test_kill9_of_a_worker_mid_point(tmp_path, client):
    spec = _write(tmp_path / "s.toml", {"base": LONG, "sweep": {"grid": {"noise.seed": [1, 2, 3, 4]}}})
    out = str(tmp_path / "out")
    box = []
    th = threading.Thread(target=lambda: box.append(run_sweep(spec, out, client=client, progress=False, log=_quiet)))
    th.start()
    victim, t0 = None, time.monotonic()
    while victim is None and time.monotonic() - t0 < 60:
        for k in range(4):
            d = os.path.join(out, "points", f"p{k:05d}")
            if os.path.exists(os.path.join(d, "checkpoint.npz")) and not os.path.exists(os.path.join(d, "record.json")):
                victim = k
                break
        time.sleep(0.01)
    assert victim is not None, "no point reached its first checkpoint"
    pids = client.run(os.getpid)
    addr = [w for w, keys in client.processing().items() if any(k[1] == victim for k in map(tuple, keys))]
    assert len(addr) == 1
    os.kill(pids[addr[0]], signal.SIGKILL)
    th.join(120)
    df = box[0]
    assert list(df["point"]) == [f"p{k:05d}" for k in range(4)]  # every point exactly once
    assert (df["status"] == "done").all()
    row = df.iloc[victim]
    assert row["resumed"], "the killed point finished before the kill: make LONG longer"
    assert row["worker"] != addr[0] or row["pid"] != pids[addr[0]]
    _standalone(tmp_path, os.path.join(out, "points", f"p{victim:05d}"))
    client.wait_for_workers(2, timeout=60)


def test_resume_after_kill9_of_the_client(tmp_path, client):
    spec = _write(tmp_path / "s.toml", {"base": LONG, "sweep": {"grid": {"noise.seed": [1, 2, 3, 4, 5, 6]}},
                                        "analysis": {"record": []}})
    out = str(tmp_path / "out")
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen([sys.executable, "-m", "openmm_sedim", "sweep", spec, "--out", out, "--no-progress",
                             "--scheduler", client.scheduler.address], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0, before = time.monotonic(), pd.DataFrame()
    while len(before) == 0:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() - t0 < 90, "no point finished"
        time.sleep(0.05)
        try:
            before = read_results(out)
        except OSError:
            continue
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert 0 < len(before) < 6
    # resume from the command line, the sweep read back from DIR/sweep.toml
    assert cli.main(["sweep", "--resume", "--out", out, "--scheduler", client.scheduler.address, "--no-progress"]) == 0
    df = read_results(out)
    assert list(df["point"]) == [f"p{k:05d}" for k in range(6)] and (df["status"] == "done").all()
    kept = df.set_index("point").loc[before["point"]]
    assert list(kept["started"]) == list(before["started"]) and list(kept["pid"]) == list(before["pid"])  # not rerun
    prov = json.load(open(os.path.join(out, "provenance.json")))
    assert [s["to_run"] for s in prov["sessions"]][0] == 6 and len(prov["sessions"]) == 2


def test_blown_up_point_is_recorded_as_failed(tmp_path, client, capsys):
    base = {"model": {"beads": 11}, "integrator": {"method": "euler", "dt": 0.01},
            "run": {"time": 5.0, "report_interval": 1.0}}
    spec = _write(tmp_path / "s.toml", {"keep": "summary", "base": base, "sweep": {"grid": {"model.field": [1000.0, 1e7]}}})
    out = str(tmp_path / "out")
    df = run_sweep(spec, out, client=client, progress=False, log=_quiet)
    ok, bad = df.iloc[0], df.iloc[1]
    assert ok["status"] == "done" and bad["status"] == "failed"
    assert bad["cause"] == "bond_strain" and "bond_strain" in bad["message"] and "t = " in bad["message"]
    # keep = "summary": a finished point keeps its config and record only, a failed one its last good state
    assert sorted(os.listdir(os.path.join(out, "points", "p00000"))) == ["config.toml", "record.json"]
    assert os.path.exists(os.path.join(out, "points", "p00001", "checkpoint.npz"))
    # the same point alone: exit code 3
    assert cli.main(["run", os.path.join(out, "points", "p00001", "config.toml"), "--out", str(tmp_path / "alone"),
                     "--no-progress", "--no-plot"]) == 3
    capsys.readouterr()
    # a rerun does not retry it; --retry-failed does (and it blows up again)
    again = run_sweep(spec, out, client=client, resume=True, progress=False, log=_quiet)
    assert again.iloc[1]["started"] == bad["started"] and again.iloc[1]["pid"] == bad["pid"]
    time.sleep(1.1)  # started has a resolution of 1 s
    retried = run_sweep(spec, out, client=client, resume=True, retry_failed=True, progress=False, log=_quiet)
    assert retried.iloc[1]["status"] == "failed" and retried.iloc[1]["started"] != bad["started"]
    assert retried.iloc[0]["started"] == ok["started"]


BAD = [
    ({"sweep": {"grid": {"model.feild": [1.0]}}}, ['sweep.grid."model.feild"', "unknown key"]),
    ({"sweep": {"grid": {"model.field": []}}}, ['sweep.grid."model.field"', "empty list"]),
    ({"sweep": {"grid": {"model.field": [100.0, [1.0, 2.0]]}}}, ["model.field", "point p00001", "must be a number"]),
    ({"sweep": {"grid": {"model.field": 100.0}}}, ['sweep.grid."model.field"', "must be a list"]),
    ({"sweep": {"grid": {"model.beads": [11, 2]}}}, ["model.beads", "point p00001", "out of range"]),
    ({"sweep": {"zip": {"model.field": [1.0, 2.0], "noise.seed": [1]}}}, ['sweep.zip."noise.seed"', "has 1 values"]),
    ({"sweep": {"grid": {"model.field": [1.0]}, "zip": {"model.field": [2.0]}}}, ['sweep.zip."model.field"', "also in sweep.grid"]),
    ({"keep": "summary", "analysis": {"plots": True}}, ["analysis.plots", "keep"]),
    ({"analysis": {"record": ["helix", "bogus"]}}, ["analysis.record", "bogus"]),
    ({"base": "preset:nope"}, ["base", "unknown preset"]),
    ({"sweeps": {}}, ["sweeps", "unknown key"]),
]


@pytest.mark.parametrize("spec,words", BAD, ids=[str(i) for i in range(len(BAD))])
def test_bad_sweep_files_exit_2_and_write_nothing(tmp_path, capsys, spec, words):
    d = {"base": BASE, **spec} if "base" not in spec else dict(spec)
    path = _write(tmp_path / "bad.toml", d)
    out = tmp_path / "out"
    assert cli.main(["sweep", path, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert "Traceback" not in err and not out.exists()


def test_bad_cluster_arguments_exit_2(tmp_path, capsys):
    path = _write(tmp_path / "s.toml", {"base": BASE})
    out = tmp_path / "out"
    for args, word in ((["--workers", "0"], "--workers"), (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
                       (["--resume"], "--resume")):
        assert cli.main(["sweep", path, "--out", str(out), "--no-progress", *args]) == 2
        assert word in capsys.readouterr().err and not out.exists()
    # OpenMM CPU threads beyond what a worker of the local cluster gets
    cpu = _write(tmp_path / "cpu.toml", {"base": {**BASE, "run": {**BASE["run"], "platform": "CPU", "threads": 2}}})
    assert cli.main(["sweep", cpu, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "run.threads" in err and "--threads-per-worker" in err and not out.exists()


def test_run_point_returns_an_existing_record(tmp_path):
    d = tmp_path / "points" / "p0"
    d.mkdir(parents=True)
    (d / "record.json").write_text(json.dumps({"point": "p0", "status": "done"}))
    assert run_point({"id": "p0", "dir": str(d), "config": None, "values": {}}) == {"point": "p0", "status": "done"}


def test_readme_sweep_example_is_a_valid_sweep(tmp_path):
    text = open(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "README.md")).read()
    block = text.split("## Sweeps", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    spec = load_sweep(_write_text(tmp_path / "readme.toml", block))
    assert len(spec.points) == 6 and spec.keys == ("model.field", "noise.seed", "noise.amplitude")
    assert spec.points[5].config.model.field == 2750.0 and spec.points[5].config.noise.seed == 2


def _write_text(path, text):
    path.write_text(text)
    return str(path)


def _fail_on_three(x):
    if x == 3:
        raise ValueError("three")
    return x * x


def test_map_points_keeps_order_and_raises_the_task_error(client):
    from openmm_sedim.app.sweep import map_points

    assert map_points(_fail_on_three, [5, 1, 4, 2], client=client) == [25, 1, 16, 4]
    with pytest.raises(ValueError, match="three"):
        map_points(_fail_on_three, [1, 3, 2], client=client, retries=0)


def test_library_mapper_gives_the_serial_table(client):
    """fixed_shape_table rows mapped over the cluster equal the serial rows (BLAS threads may differ: rtol 1e-6)."""
    from openmm_sedim.app.sweep import client_mapper
    from openmm_sedim.theory.continuum import fixed_shape_table

    serial = fixed_shape_table(11, [0.5, 1.0], [3.0, 6.0])
    mapped = fixed_shape_table(11, [0.5, 1.0], [3.0, 6.0], mapper=client_mapper(client))
    assert list(mapped) == list(serial)
    for k in serial:
        np.testing.assert_allclose(mapped[k], serial[k], rtol=1e-6, atol=0)
