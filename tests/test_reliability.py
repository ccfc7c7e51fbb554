"""Reliability: checkpoints, kill -9 and resume, crash-safe outputs, blow-up detection.

The crash tests start ``python -m openmm_sedim run`` in a subprocess, kill it with
SIGKILL at a (seeded) random moment after its first checkpoint, check that the
outputs open in h5py, mdtraj and MDAnalysis with every reported frame intact,
resume, and compare with an uninterrupted run of the same seed: positions equal
bit for bit, every frame exactly once.  Two filaments, noise on, so the RNG state
and the inter-filament forces are exercised.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
import warnings

import h5py
import numpy as np
import pytest
import tomli_w

from openmm_sedim.app import cli
from openmm_sedim.config import params
from openmm_sedim.io.checkpoint import load_checkpoint, save_checkpoint
from openmm_sedim.io.h5md import clear_write_flags, open_h5md, read_positions, read_trajectory
from openmm_sedim.app.runner import resume_job, run_job

SMALL = {
    "model": {"beads": 11, "filaments": 2, "field": 1000.0},
    "initial": {"separation": 6.0},
    "noise": {"amplitude": 1e-4, "seed": 7},
    "integrator": {"tolerance": 1e-5},
    "run": {"time": 60.0, "report_interval": 0.5, "checkpoint_interval": 20},
}
ENV = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONWARNINGS="ignore")


def _cfg(**sections):
    d = {k: dict(v) for k, v in SMALL.items()}
    for sec, kv in sections.items():
        d.setdefault(sec, {}).update(kv)
    return d


def _write(tmp_path, d, name="small.toml"):
    p = tmp_path / name
    p.write_text(tomli_w.dumps(d))
    return str(p)


def _quiet(msg):
    pass


def _h5(path):
    with open_h5md(path) as f:
        g = f["particles/all/position"]
        return g["step"][:], g["time"][:], g["value"][:], f["observables/com_position/value"][:]


def _dcd_frames(path, natoms):
    """Frames of a DCD as float32 (frames, natoms, 3), from the raw bytes (header count)."""
    from openmm_sedim.io.dcd import dcd_layout

    with open(path, "rb") as fh:
        header, count, atoms = dcd_layout(fh)
        assert atoms == natoms
        fh.seek(header)
        raw = np.frombuffer(fh.read(count * 3 * (4 * natoms + 8)), dtype="<f4").reshape(count, 3, natoms + 2)
    return raw[:, :, 1:-1].transpose(0, 2, 1)


def _reference(tmp_path, d, name="ref"):
    out = str(tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run_job(params.config_from_dict(d), out, progress=False, plot=False, log=_quiet)
    return out


def _start(config_path, out, env=ENV):
    return subprocess.Popen(
        [sys.executable, "-m", "openmm_sedim", "run", config_path, "--out", out, "--no-progress", "--no-plot"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )


def _wait_for_checkpoint(proc, out, timeout=60.0):
    ck = os.path.join(out, "checkpoint.npz")
    t0 = time.monotonic()
    while not os.path.exists(ck):
        if proc.poll() is not None:
            raise AssertionError(f"run ended before its first checkpoint: {proc.stderr.read().decode()}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("no checkpoint appeared")
        time.sleep(0.01)


def _assert_same_run(a, b, natoms):
    sa, ta, pa, ca = _h5(os.path.join(a, "trajectory.h5md"))
    sb, tb, pb, cb = _h5(os.path.join(b, "trajectory.h5md"))
    assert len(ta) == len(tb)
    np.testing.assert_array_equal(ta, tb)  # each frame exactly once, same times
    np.testing.assert_array_equal(sa, sb)
    assert np.array_equal(pa, pb), f"max |Δr| = {np.abs(pa - pb).max()}"  # bit for bit
    assert np.array_equal(ca, cb)
    assert np.all(np.diff(ta) > 0)
    np.testing.assert_array_equal(_dcd_frames(os.path.join(a, "trajectory.dcd"), natoms),
                                  _dcd_frames(os.path.join(b, "trajectory.dcd"), natoms))
    ka, kb = load_checkpoint(os.path.join(a, "checkpoint.npz")), load_checkpoint(os.path.join(b, "checkpoint.npz"))
    assert np.array_equal(ka["positions"], kb["positions"]) and ka["time"] == kb["time"] and ka["step"] == kb["step"]


def _assert_h5md_clients_agree(h5, pdb, t, p):
    """MDAnalysis and pyh5md read the committed frames ``t``, ``p`` of a killed run's H5MD
    file exactly as h5py does (MDAnalysis: positions in Å = 10 b, times in ps = γ₀b³/κ).

    pyh5md opens the file as the killed writer left it (``swmr=True``); MDAnalysis opens
    files by name only, so it reads a copy whose "open for writing" flags were cleared
    (what ``h5clear -s`` or ``clear_write_flags`` does, the README says so).
    """
    import MDAnalysis as mda
    import pyh5md

    n = len(t)
    with pyh5md.File(h5, "r", swmr=True) as f:
        el = pyh5md.element(f.particles_group("all"), "position")
        np.testing.assert_array_equal(el.time[:n], t)
        np.testing.assert_array_equal(el.value[:n], p)
    copy = os.path.join(os.path.dirname(h5), "copy.h5md")
    shutil.copy(h5, copy)
    clear_write_flags(copy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(pdb, copy)
    # MDAnalysis counts len(position/value), which includes frames whose clock a kill cut
    # off; iterating it yields exactly the committed frames
    assert len(u.trajectory) >= n
    seen = 0
    for k, ts in enumerate(u.trajectory):
        assert ts.time == t[k]
        np.testing.assert_allclose(ts.positions, 10.0 * p[k], rtol=1e-6, atol=1e-4)
        seen += 1
    assert seen == n
    u.trajectory.close()
    os.unlink(copy)


def _assert_readable(out, natoms):
    """The outputs of a killed run open in h5py, MDAnalysis, pyh5md and mdtraj; frames agree."""
    import MDAnalysis as mda
    import mdtraj

    h5 = os.path.join(out, "trajectory.h5md")
    dcd, pdb = os.path.join(out, "trajectory.dcd"), os.path.join(out, "topology.pdb")
    s, t, p, _ = _h5(h5)  # SWMR read works on a file a killed writer left open
    assert len(t) >= 1 and np.all(np.isfinite(p)) and np.all(np.diff(t) > 0)
    tr = read_trajectory(h5)  # the package's reader: the committed frames
    assert len(tr.time) >= 1
    np.testing.assert_array_equal(tr.time, t[:len(tr.time)])  # a prefix of the clocks
    np.testing.assert_array_equal(tr.positions, p[:len(tr.time)])
    _assert_h5md_clients_agree(h5, pdb, tr.time, tr.positions)
    t, p = tr.time, tr.positions
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = mdtraj.load(dcd, top=pdb)
        u = mda.Universe(pdb, dcd)
        n_mda = len(u.trajectory)
        last_mda = u.trajectory[n_mda - 1].positions.copy() if n_mda else None
    frames = _dcd_frames(dcd, natoms)
    assert traj.n_frames == n_mda == len(frames)
    # the two files are flushed one after the other: a kill in between leaves one a batch ahead
    n = min(len(frames), len(t))
    assert n >= 1
    np.testing.assert_allclose(traj.xyz[:n] * 10.0, frames[:n], rtol=1e-6, atol=1e-5)  # mdtraj: float32 nm
    np.testing.assert_allclose(frames[:n], p[:n] * 10.0, rtol=1e-6, atol=1e-4)  # float32 Å of float64 b
    np.testing.assert_allclose(last_mda, frames[-1], rtol=0, atol=1e-5)
    # a plain (non-SWMR) open works once the flags are cleared, as --resume does
    copy = os.path.join(out, "copy.h5")
    shutil.copy(h5, copy)
    clear_write_flags(copy)
    with h5py.File(copy, "r") as f:
        assert f["particles/all/position/value"].shape[0] >= len(t)
    os.unlink(copy)


# ---------------------------------------------------------------------- checkpoints
def test_checkpoints_do_not_change_the_trajectory(tmp_path):
    d = _cfg(run={"time": 20.0})
    a = _reference(tmp_path, _cfg(run={"time": 20.0, "checkpoint_interval": 0}), "none")
    b = _reference(tmp_path, _cfg(run={"time": 20.0, "checkpoint_interval": 1}), "every")
    c = _reference(tmp_path, d, "some")
    for x in (b, c):
        pa, pb = _h5(os.path.join(a, "trajectory.h5md"))[2], _h5(os.path.join(x, "trajectory.h5md"))[2]
        assert np.array_equal(pa, pb)
    assert load_checkpoint(os.path.join(a, "checkpoint.npz"))["reason"] == "end"  # written at the end even with 0


def test_checkpoint_round_trip(tmp_path):
    rng = np.random.Generator(np.random.PCG64(3))
    rng.standard_normal(5)
    state = {
        "positions": np.random.default_rng(1).standard_normal((6, 3)),
        "time": 0.1 + 0.2, "step": 17, "integrator": {"dt": 1 / 3, "last_dt": 2 ** -30, "n_accepted": 3, "n_rejected": 1},
        "integrator_name": "rosenbrock", "rng": rng.bit_generator.state, "field": 1000.0,
        "next_time_report": {"trajectory.h5md": 0.5}, "next_step_report": {}, "frames": {"trajectory.h5md": 2},
    }
    p = str(tmp_path / "c.npz")
    save_checkpoint(p, state, "x = 1\n", "periodic")
    back = load_checkpoint(p)
    assert np.array_equal(back["positions"], state["positions"])
    for k in ("time", "step", "integrator", "rng", "next_time_report", "frames"):
        assert back[k] == state[k]
    r2 = np.random.Generator(np.random.PCG64(0))
    r2.bit_generator.state = back["rng"]
    assert np.array_equal(r2.standard_normal(4), rng.standard_normal(4))
    assert not [f for f in os.listdir(tmp_path) if ".tmp" in f]


# ---------------------------------------------------------------------- kill -9 and resume
# The CPU platform's neighbour list (used by the cutoff Yukawa force) is rebuilt
# when atoms have moved far enough since the last build, so the summation order,
# hence the last bits of the forces, depends on the history: a resumed CPU run
# with the Yukawa force is bit-identical only when the resume happens to fall on
# a rebuild.  The CPU cases therefore run without it (yukawa_strength = 0 adds
# no nonbonded force); the Reference platform rebuilds every time and is exact.
NO_YUKAWA = {"model": {"yukawa_strength": 0.0}, "initial": {"separation": 20.0}}
PLATFORMS = [
    pytest.param({"run": {"platform": "Reference"}}, {}, id="Reference"),
    pytest.param({"run": {"platform": "CPU", "threads": 1}, **NO_YUKAWA}, {}, id="CPU-threads1"),
    pytest.param({"run": {"platform": "CPU", "threads": 0}, **NO_YUKAWA}, {"OPENMM_CPU_THREADS": "1"}, id="CPU-OPENMM_CPU_THREADS"),
]


@pytest.mark.parametrize("over,env", PLATFORMS)
def test_kill9_then_resume_is_bit_identical(tmp_path, over, env):
    seed = {"Reference": 11, "CPU": 12}[over["run"]["platform"]] + len(env)
    rest = {k: v for k, v in over.items() if k != "run"}
    # Longer than SMALL (which takes ~0.5 s of wall on an idle machine), and the kill at most
    # 0.25 s after the first checkpoint, so that it lands before the end-of-run checkpoint
    # (the CPU cases, without Yukawa, would collide at t ≈ 113).
    run = dict(SMALL["run"], time=100.0)
    d = _cfg(run=dict(run, **over["run"]), **rest)
    ref_d = _cfg(run=dict(run, platform=over["run"]["platform"], threads=1), **rest)
    cfg_path = _write(tmp_path, d)
    out = str(tmp_path / "killed")
    proc = _start(cfg_path, out, env=dict(ENV, **env))
    _wait_for_checkpoint(proc, out)
    time.sleep(random.Random(seed).uniform(0.0, 0.25))
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it was killed: make the run longer"
    natoms = 2 * 11
    _assert_readable(out, natoms)
    ck = load_checkpoint(os.path.join(out, "checkpoint.npz"))
    assert ck["reason"] == "periodic" and ck["step"] % 20 == 0
    # resume in a subprocess too (the environment, e.g. OPENMM_CPU_THREADS, applies to it)
    res = subprocess.run([sys.executable, "-m", "openmm_sedim", "run", "--resume", out, "--no-progress", "--no-plot"],
                         env=dict(ENV, **env), capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert "resuming" in res.stderr
    ref = _reference(tmp_path, ref_d)
    _assert_same_run(out, ref, natoms)
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:  # cleanly closed: plain open works
        assert f["particles/all/position/time"].shape[0] == int(run["time"] / run["report_interval"]) + 1


def test_sigterm_saves_state_and_resume_continues(tmp_path):
    cfg_path = _write(tmp_path, _cfg())
    out = str(tmp_path / "term")
    proc = _start(cfg_path, out)
    _wait_for_checkpoint(proc, out)
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err.decode()
    assert b"SIGTERM" in err and b"Traceback" not in err
    ck = load_checkpoint(os.path.join(out, "checkpoint.npz"))
    # the SIGTERM handler replaced the periodic checkpoint (step 20, waited for above) by the state at the signal
    assert ck["reason"] == "interrupt" and ck["step"] >= 20
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:  # closed cleanly on SIGTERM
        assert len(f["particles/all/position/time"]) == ck["frames"]["trajectory.h5md"]
    resume_job(out, progress=False, plot=False, log=_quiet)
    _assert_same_run(out, _reference(tmp_path, _cfg()), 22)


def test_resume_extends_and_changes_settings(tmp_path):
    a = _reference(tmp_path, _cfg(run={"time": 10.0}), "a")
    r = resume_job(a, {"run": {"time": 20.0}}, progress=False, plot=False, log=_quiet)
    assert r.sim_time == 20.0 and r.frames == 41
    _assert_same_run(a, _reference(tmp_path, _cfg(run={"time": 20.0}), "b"), 22)
    assert params.load_config(os.path.join(a, "config.toml")).run.time == 20.0
    # changed integrator settings: allowed, the run goes on (not bit-identical by design)
    r = resume_job(a, {"run": {"time": 25.0}, "integrator": {"tolerance": 1e-6}}, progress=False, plot=False, log=_quiet)
    assert r.frames == 51
    t = read_positions(os.path.join(a, "trajectory.h5md"))[0]
    np.testing.assert_allclose(t, np.arange(51) * 0.5, rtol=0, atol=1e-12)


def test_resume_refuses_structural_changes(tmp_path, capsys):
    a = _reference(tmp_path, _cfg(run={"time": 2.0}), "a")
    for arg, key in (("model.beads=12", "model.beads"), ("run.report_interval=0.25", "run.report_interval")):
        assert cli.main(["run", "--resume", a, "--set", arg, "--no-progress", "--no-plot"]) == 2
        err = capsys.readouterr().err
        assert key in err and "Traceback" not in err


def test_truncated_outputs_resume_exactly_once(tmp_path):
    """Frames written after the checkpoint (and a half-written DCD frame) are dropped on resume."""
    a = _reference(tmp_path, _cfg(run={"time": 10.0, "checkpoint_interval": 10}), "a")
    ck = load_checkpoint(os.path.join(a, "checkpoint.npz"))
    # pretend the run died after a periodic checkpoint: rewind the checkpoint to an earlier state
    b = _reference(tmp_path, _cfg(run={"time": 4.0, "checkpoint_interval": 10}), "b")
    shutil.copy(os.path.join(b, "checkpoint.npz"), os.path.join(a, "checkpoint.npz"))
    with open(os.path.join(a, "trajectory.dcd"), "ab") as fh:
        fh.write(b"\x00" * 37)  # a torn frame
    assert ck["frames"]["trajectory.h5md"] == 21
    resume_job(a, {"run": {"time": 10.0}}, progress=False, plot=False, log=_quiet)
    _assert_same_run(a, _reference(tmp_path, _cfg(run={"time": 10.0, "checkpoint_interval": 10}), "c"), 22)


# ---------------------------------------------------------------------- blow-ups
def _run_cli(tmp_path, d, capsys, name="run"):
    cfg = _write(tmp_path, d, f"{name}.toml")
    out = str(tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli.main(["run", cfg, "--out", out, "--no-progress", "--no-plot"])
    return rc, capsys.readouterr().err, out


def _assert_blowup(rc, err, out, cause):
    assert rc == 3, err
    assert "Traceback" not in err
    line = [x for x in err.splitlines() if "run stopped" in x][0]
    assert f"{cause}:" in line and "t = " in line and "filament " in line, line
    ck = load_checkpoint(os.path.join(out, "checkpoint.npz"))
    assert ck["reason"] == "blowup" and ck["blowup"]["cause"] == cause
    assert np.all(np.isfinite(ck["positions"])) and ck["time"] <= ck["blowup"]["time"]
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
        assert len(f["particles/all/position/time"]) == ck["frames"]["trajectory.h5md"]
        assert np.all(np.isfinite(f["particles/all/position/value"][:]))
    return ck


def test_oseen_blows_up_with_exit_3_and_resumes_with_rpy(tmp_path, capsys):
    d = {"model": {"beads": 31}, "hydrodynamics": {"mobility": "oseen"},
         "integrator": {"method": "euler", "dt": 0.002}, "run": {"time": 30.0, "report_interval": 1.0}}
    rc, err, out = _run_cli(tmp_path, d, capsys)
    ck = _assert_blowup(rc, err, out, "bond_strain")
    assert "Oseen" in err and ck["time"] < 5.0  # the indefinite mode grows within a few time units
    assert "bad_positions" in ck
    rc = cli.main(["run", "--resume", out, "--set", 'hydrodynamics.mobility="rpy"', "--no-progress", "--no-plot"])
    assert rc == 0, capsys.readouterr().err
    t = read_positions(os.path.join(out, "trajectory.h5md"))[0]
    np.testing.assert_allclose(t, np.arange(31.0), atol=1e-9)  # each frame once


def _inject_nan_forces(monkeypatch, after: int, bead: int) -> None:
    """``Dynamics.forces`` returns NaN on ``bead`` from its ``after``-th call on."""
    from openmm_sedim.engine.dynamics import Dynamics

    orig, calls = Dynamics.forces, []

    def forces(self, pos):
        F = orig(self, pos)
        calls.append(1)
        if len(calls) > after:
            F[bead] = np.nan
        return F

    monkeypatch.setattr(Dynamics, "forces", forces)


NAN_PATHS = [("free", "auto"), ("rpy", "dense"), ("rpy", "numba"), ("oseen", "dense"), ("oseen", "numba")]


@pytest.mark.parametrize("integrator", ["euler", "rosenbrock"])
@pytest.mark.parametrize("mobility, method", NAN_PATHS[1:])
def test_nan_forces_raise_blowup_in_the_engine(monkeypatch, mobility, method, integrator):
    """NaN forces on filament 1 (injected) of a two-filament run: ``BlowUpError("nan")`` naming
    filament 1 and the time of the last good state, on the dense and the numba product (once a
    ConfigError from the numba input check, or a misleading dt_min / filament 0 on the dense path)."""
    from openmm_sedim.engine.simulation import SedimentationSimulation
    from openmm_sedim.errors import BlowUpError
    from openmm_sedim.model.build import build_model

    _inject_nan_forces(monkeypatch, 30, 15)  # bead 4 of filament 1
    cfg = params.config_from_dict({
        "model": {"beads": 11, "filaments": 2}, "hydrodynamics": {"mobility": mobility, "method": method},
        "initial": {"separation": 20.0}, "integrator": {"method": integrator, "dt": 0.002}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Oseen: not positive definite for a straight chain of 11 beads
        sim = SedimentationSimulation(build_model(cfg))
        assert sim.dynamics._dense == (method == "dense")
        with pytest.raises(BlowUpError) as info:
            sim.run_until(10.0)
    exc, good = info.value, sim.last_good
    assert exc.cause == "nan" and exc.filament == 1 and "forces of bead 15" in str(exc), exc
    assert exc.time == good["time"] and 0 < good["step"] <= 30 and np.all(np.isfinite(good["positions"]))


@pytest.mark.parametrize("mobility, method", NAN_PATHS)
def test_nan_blowup_names_the_filament(tmp_path, capsys, monkeypatch, mobility, method):
    """A force that turns NaN on filament 1 (injected) stops the run with exit 3, naming filament 1,
    with the last good state in the checkpoint (RPY and Oseen on the dense and the numba paths)."""
    _inject_nan_forces(monkeypatch, 30, 15)  # bead 4 of filament 1
    d = {"model": {"beads": 11, "filaments": 2}, "hydrodynamics": {"mobility": mobility, "method": method},
         "initial": {"separation": 20.0}, "integrator": {"method": "euler", "dt": 0.002},
         "run": {"time": 1.0, "report_interval": 0.01}}
    rc, err, out = _run_cli(tmp_path, d, capsys)
    ck = _assert_blowup(rc, err, out, "nan")
    assert "filament 1)" in err and ck["blowup"]["filament"] == 1 and 0 < ck["step"] < 30
    assert "forces of bead 15" in err


def test_dt_min_blowup_names_a_filament(tmp_path, capsys):
    d = {"model": {"beads": 31, "filaments": 2}, "hydrodynamics": {"mobility": "oseen"}, "noise": {"amplitude": 1e-6},
         "initial": {"separation": 30.0}, "integrator": {"dt_min": 1e-5},
         "run": {"time": 30.0, "report_interval": 1.0, "max_bond_strain": 1000.0}}
    _assert_blowup(*_run_cli(tmp_path, d, capsys), "dt_min")


def test_overlap_blowup(tmp_path, capsys):
    d = {"model": {"beads": 11, "filaments": 2, "yukawa_strength": 0.0}, "initial": {"separation": 1.0},
         "run": {"time": 10.0, "report_interval": 1.0, "min_distance": 0.9}}
    rc, err, out = _run_cli(tmp_path, d, capsys)
    _assert_blowup(rc, err, out, "overlap")
    assert "filaments 0 and 1" in err


def test_indefinite_mobility_in_thermal_run(tmp_path, capsys, monkeypatch):
    """The config refuses kT > 0 with Oseen; a mobility that turns indefinite mid-run still stops cleanly."""
    from openmm_sedim.hydro import tensors as mob
    from openmm_sedim.engine.dynamics import Dynamics

    monkeypatch.setattr(Dynamics, "mobility_matrix", lambda self, pos: mob.mobility_matrix(pos, "oseen"))
    d = {"model": {"beads": 11, "filaments": 2}, "noise": {"kT": 1e-3}, "integrator": {"method": "theta", "dt": 0.01}, "initial": {"separation": 20.0},
         "run": {"time": 5.0, "report_interval": 1.0}}
    _assert_blowup(*_run_cli(tmp_path, d, capsys), "mobility_indefinite")


# ---------------------------------------------------------------------- crash-safe artefacts
def test_final_artefacts_are_atomic(tmp_path, monkeypatch):
    """A figure that fails half-way leaves the previous shape.png untouched and no temporary."""
    import matplotlib.figure

    from openmm_sedim.analysis.figure import plot_run_summary

    a = _reference(tmp_path, _cfg(run={"time": 2.0}), "a")
    t, pos = read_positions(os.path.join(a, "trajectory.h5md"))
    png = os.path.join(a, "shape.png")
    plot_run_summary(t, pos, 11, png)
    before = open(png, "rb").read()

    def broken(self, fname, **kw):
        with open(fname, "wb") as fh:
            fh.write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(OSError):
        plot_run_summary(t, pos, 11, png)
    assert open(png, "rb").read() == before
    assert not [f for f in os.listdir(a) if ".tmp" in f]


@pytest.mark.parametrize("bad,cause,filament", [(np.nan, "nan", 1), (np.inf, "nan", 1), (-np.inf, "nan", 0),
                                                (None, "bond_strain", 1)])
def test_check_state_names_the_cause_and_the_filament(bad, cause, filament):
    """check_state's fast test (the largest bond strain, NaN or inf for a non-finite bead) passes a
    good state and sends each bad one to the message of its cause: non-finite positions before strain."""
    from openmm_sedim import SedimentationSimulation, build_model, config_from_dict
    from openmm_sedim.errors import BlowUpError

    sim = SedimentationSimulation(build_model(config_from_dict({"model": {"filaments": 2, "beads": 11}})))
    sim.check_state()
    pos = sim.positions.copy()
    bead = 11 * filament + 4
    if bad is None:
        pos[bead, 1] += 0.9  # bonds 3-4 and 4-5 strained by ~0.35 and more than the default 0.5
        pos[bead, 0] += 0.9
    else:
        pos[bead, 2] = bad
    sim.positions = pos
    with pytest.raises(BlowUpError) as info:
        sim.check_state()
    assert info.value.cause == cause and info.value.filament == filament


def test_max_bond_strain_is_the_largest_of_bond_strains():
    """The numba per-step twin equals kernels.bond_strains(...).max() to round-off, and is NaN or inf
    for a NaN or infinite bead, wherever it sits."""
    from openmm_sedim.engine.dynamics import max_bond_strain
    from openmm_sedim.model import kernels

    rng = np.random.default_rng(3)
    for m, N in ((1, 31), (4, 7), (2, 3)):
        pos = np.cumsum(rng.standard_normal((m * N, 3)) * 0.6, axis=0)
        assert max_bond_strain(pos, N) == pytest.approx(kernels.bond_strains(pos, N).max(), rel=1e-15, abs=0)
        for bead in (0, m * N // 2, m * N - 1):
            for v, check in ((np.nan, np.isnan), (np.inf, np.isposinf)):
                bad = pos.copy()
                bad[bead, 1] = v
                assert check(max_bond_strain(bad, N)) or (v == np.inf and np.isnan(max_bond_strain(bad, N)))


def test_all_finite_is_the_entrywise_test():
    from openmm_sedim.engine.dynamics import all_finite

    x = np.ones((31, 3))
    assert all_finite(x)
    for v in (np.nan, np.inf, -np.inf):
        y = x.copy()
        y[7, 2] = v
        assert not all_finite(y)
    huge = np.full((4, 3), 1e308)  # the sum overflows: the entrywise test decides
    with np.errstate(over="ignore"):
        assert all_finite(huge)
        huge[0, 0] = np.inf
        assert not all_finite(huge)
