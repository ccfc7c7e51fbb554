"""What clients read from a run directory: the committed-frame rule of the H5MD reader,
DCD-only analysis with the DCD's own frame times, and the notes of a killed run."""

from __future__ import annotations

import os
import shutil

import h5py
import numpy as np
import pytest

from openmm_sedim.analysis import pipeline
from openmm_sedim.app import cli
from openmm_sedim.app.runner import resume_job, run_job
from openmm_sedim.config import params
from openmm_sedim.io import rundir
from openmm_sedim.io.h5md import ENGINE_SERIES, committed_frames, read_trajectory

T_END, DT_REP = 40.0, 0.5
FRAMES = int(T_END / DT_REP) + 1


def _quiet(msg):
    pass


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """A short single-filament run at B = 3000 (it sediments at a steady |v_z| after a few τ)."""
    out = tmp_path_factory.mktemp("run") / "run"
    cfg = params.config_from_dict({
        "model": {"beads": 11, "field": 3000.0},
        "run": {"time": T_END, "report_interval": DT_REP, "checkpoint_interval": 0},
    })
    run_job(cfg, str(out), progress=False, plot=False, log=_quiet)
    return out


def _copy_run(src, dst, names):
    dst.mkdir()
    for name in names:
        shutil.copy(src / name, dst / name)
    return dst


def _kill_between_values_and_clocks(path, extra=1):
    """Fabricate what a kill between the two stages of a frame write leaves: every value
    dataset ``extra`` frames longer than the clocks (the extra values are garbage)."""
    with h5py.File(path, "r+") as f:
        for name in ENGINE_SERIES:
            v = f[name]["value"]
            n = v.shape[0]
            v.resize((n + extra,) + v.shape[1:])
            v[n:] = 1e300


def test_analyze_skips_frames_whose_clock_was_not_written(real_run, tmp_path):
    """issue 9: 'time has N entries but the data has N+1 frames' — every reader counts only
    committed frames: load_run (analyze), resume, and the MDAnalysis-facing value length
    is the only thing left one longer."""
    d = _copy_run(real_run, tmp_path / "killed", ["trajectory.h5md", "config.toml", "checkpoint.npz",
                                                    "trajectory.dcd", "topology.pdb"])
    h5 = d / "trajectory.h5md"
    _kill_between_values_and_clocks(h5)
    with h5py.File(h5, "r") as f:
        assert f["particles/all/position/value"].shape[0] == FRAMES + 1
        assert f["particles/all/position/time"].shape[0] == FRAMES
        assert committed_frames(f) == FRAMES
    tr = read_trajectory(str(h5))
    assert tr.positions.shape[0] == tr.velocities.shape[0] == len(tr.time) == FRAMES and tr.uncommitted == 1
    assert np.all(np.abs(tr.positions) < 1e6)
    run = rundir.load_run(d)
    assert run.positions.shape[0] == len(run.time) == FRAMES
    assert any("written only in part" in n for n in run.notes)
    res = pipeline.analyze_run(d, plots=False)
    assert res.chi.shape[0] == FRAMES
    assert any("written only in part" in n for n in res.notes)
    with h5py.File(h5, "r") as f:  # analysis tables have the committed length
        assert f["observables/chi2z/value"].shape[0] == FRAMES
    import MDAnalysis as mda

    u = mda.Universe(str(d / "topology.pdb"), str(h5))  # counts the values, iterates the committed frames
    assert len(u.trajectory) == FRAMES + 1
    np.testing.assert_array_equal([ts.time for ts in u.trajectory], tr.time)
    u.trajectory.close()


def test_resume_drops_uncommitted_frames_and_stale_observables(real_run, tmp_path):
    """Resume counts committed frames, cuts the rest, and removes what an earlier analyze
    added to /observables (it described the old frames); after a longer run and a new
    analyze every /observables group has the new length (MDAnalysis reads each per frame)."""
    d = _copy_run(real_run, tmp_path / "resumed", ["trajectory.h5md", "config.toml", "checkpoint.npz",
                                                     "trajectory.dcd", "topology.pdb"])
    pipeline.analyze_run(d, plots=False)
    _kill_between_values_and_clocks(d / "trajectory.h5md")
    resume_job(str(d), {"run": {"time": T_END + 10.0}}, progress=False, plot=False, log=_quiet)
    n = FRAMES + int(10.0 / DT_REP)
    with h5py.File(d / "trajectory.h5md", "r") as f:
        assert sorted(f["observables"]) == ["com_position", "com_velocity"]
        assert committed_frames(f) == n == f["particles/all/position/value"].shape[0]
    pipeline.analyze_run(d, plots=False)
    with h5py.File(d / "trajectory.h5md", "r") as f:
        for name in f["observables"]:
            assert f["observables"][name]["value"].shape[0] == n, name


def test_dcd_only_analysis_uses_the_dcd_times(real_run, tmp_path):
    """A directory with only trajectory.dcd + topology.pdb gives the same t and stationary v_z
    as the H5MD route (on main: t = frame index, v_z 1/DT_REP = 2× too large)."""
    h5_dir = _copy_run(real_run, tmp_path / "h5", ["trajectory.h5md"])
    dcd_dir = _copy_run(real_run, tmp_path / "dcd", ["trajectory.dcd", "topology.pdb"])
    a = pipeline.analyze_run(h5_dir, plots=False)
    b = pipeline.analyze_run(dcd_dir, plots=False)
    np.testing.assert_array_equal(b.run.time, a.run.time)  # exact: the DCD title states the interval
    assert b.run.times_known and "title" in b.run.time_source
    vz_a, vz_b = a.stationary[0]["vcom_z"][0], b.stationary[0]["vcom_z"][0]
    assert vz_a < 0
    # H·F velocities vs finite differences of float32 positions of a steadily sinking filament
    assert vz_b == pytest.approx(vz_a, rel=1e-3)


def test_dcd_without_known_times_refuses_velocities_and_rates(tmp_path):
    """A DCD whose writer stored no time step (mdtraj: placeholder DELTA = 1) and no
    config.toml: the analysis says so and computes no velocities, ω or helix."""
    import mdtraj

    from openmm_sedim.model import modes

    N = 11
    t = np.arange(30) * 0.5
    s = modes.bead_arclength(N)
    pos = np.zeros((len(t), N, 3))
    pos[:, :, 0] = s
    pos[:, :, 2] = 0.2 * modes.beam_modes(N)[2] - 0.1 * t[:, None]
    top = mdtraj.Topology()
    ch = top.add_chain()
    for _ in range(N):
        top.add_atom("C", mdtraj.element.carbon, top.add_residue("FIL", ch))
    traj = mdtraj.Trajectory(pos.astype(np.float32), top)
    traj.save_dcd(str(tmp_path / "trajectory.dcd"))
    traj[0].save_pdb(str(tmp_path / "topology.pdb"))
    run = rundir.load_run(tmp_path)
    assert not run.times_known and run.time_source is None
    np.testing.assert_array_equal(run.time, np.arange(len(t)))
    res = pipeline.analyze_run(tmp_path, plots=False)
    assert np.all(np.isnan(res.vcom)) and np.isnan(res.omega[0]) and res.helix[0] is None
    assert np.isnan(res.stationary[0]["vcom_z"][0])
    assert any("does not record its frame times" in n for n in res.notes)
    # with the run's config.toml the frame interval is known again
    (tmp_path / "config.toml").write_text("[run]\nreport_interval = 0.5\n")
    run = rundir.load_run(tmp_path)
    assert run.times_known and "config.toml" in run.time_source
    np.testing.assert_array_equal(run.time, t)


def test_analyze_killed_run_prints_a_one_line_note(real_run, tmp_path, capsys):
    """A file a killed writer left flagged open: analyze still works, and says in one line
    (no UserWarning with a source line) why the observables were not added to it."""
    d = _copy_run(real_run, tmp_path / "flagged", ["trajectory.h5md"])
    with open(d / "trajectory.h5md", "r+b") as fh:  # set the superblock's "open for SWMR writing" flags
        from openmm_sedim.io.h5md import lookup3

        head = bytearray(fh.read(64))
        n = 12 + 4 * head[9]
        head[11] = 0x05
        head[n:n + 4] = int.to_bytes(lookup3(bytes(head[:n])), 4, "little")
        fh.seek(0)
        fh.write(head[:n + 4])
    with pytest.raises(OSError):
        h5py.File(d / "trajectory.h5md", "r+").close()
    rc = cli.main(["analyze", str(d), "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 0
    assert "Warning" not in err and "warnings.warn" not in err and ".py:" not in err, err
    notes = [line for line in out.splitlines() if "observables not added" in line]
    assert len(notes) == 1 and "--resume" in notes[0]


def test_legacy_trajectory_name_is_still_read(real_run, tmp_path):
    """Run directories of earlier versions hold ``trajectory.h5``: analyze reads them."""
    d = tmp_path / "old"
    d.mkdir()
    shutil.copy(real_run / "trajectory.h5md", d / "trajectory.h5")
    run = rundir.load_run(d)
    assert run.source.name == "trajectory.h5" and len(run.time) == FRAMES


def test_pdb_topology_tells_30_filaments_apart(tmp_path):
    """Past 26 filaments chain ids used to repeat and every residue number was 1: now
    residue number = filament + 1, one segment id per filament, in MDAnalysis and mdtraj."""
    import MDAnalysis as mda
    import mdtraj

    from openmm_sedim.io.pdb import write_topology_pdb
    from openmm_sedim.model.build import build_model

    F, N = 30, 4
    model = build_model(params.config_from_dict({"model": {"beads": N, "filaments": F}, "initial": {"separation": 5.0}}))
    p = str(tmp_path / "topology.pdb")
    write_topology_pdb(p, model.topology, model.positions)
    u = mda.Universe(p)
    assert len(u.segments) == F and len(u.residues) == F
    assert list(u.residues.resids) == list(range(1, F + 1))
    for k, seg in enumerate(u.segments):
        assert seg.segid == f"F{k}"
        np.testing.assert_array_equal(seg.atoms.indices, np.arange(k * N, (k + 1) * N))
    np.testing.assert_allclose(u.atoms.positions, 10.0 * model.positions, atol=1e-3)  # Å, 10 per bond
    traj = mdtraj.load(p)
    top = traj.topology
    assert top.n_chains == F and top.n_residues == F
    assert [r.resSeq for r in top.residues] == list(range(1, F + 1))
    assert len({c.chain_id for c in top.chains}) == F  # 62 one-character ids before they repeat
    assert top.n_bonds == F * (N - 1)


def _many_filaments_run(d, F=50, N=11, T=40, spacing=100.0):
    """Synthetic run directory: F straight filaments on a 10-wide grid ``spacing`` b apart
    (far apart: no bundle), each sinking at its own speed, written by the package's writer."""
    from openmm_sedim.io.h5md import H5MDWriter

    d.mkdir()
    t = np.arange(T) * 0.5
    x = np.arange(N) - (N - 1) / 2
    grid = np.stack([(np.arange(F) % 10) * spacing, (np.arange(F) // 10) * spacing], axis=1)
    speed = -1.0 - 0.01 * np.arange(F)
    w = H5MDWriter(str(d / "trajectory.h5md"), F * N, F, np.repeat(np.arange(F), N),
                   {"beads_per_filament": N, "n_filaments": F})
    for k in range(T):
        pos = np.zeros((F, N, 3))
        pos[:, :, 0] = grid[:, :1] + x
        pos[:, :, 1] = grid[:, 1:]
        pos[:, :, 2] = speed[:, None] * t[k]
        vel = np.zeros_like(pos)
        vel[:, :, 2] = speed[:, None]
        w.append(k, t[k], pos.reshape(-1, 3), vel.reshape(-1, 3), pos.mean(axis=1), vel.mean(axis=1))
    w.close()
    return t


def test_analysis_of_50_filaments_stays_one_screen(tmp_path, capsys):
    """50 filaments: on main 1483 summary lines, 5652 observables.csv columns, '50 bundles'.
    Now: neighbour pairs only (each filament's 2 nearest, first/last frame) in a long-format
    pairs.csv, per-filament columns only in observables.csv, a summary under 40 lines, and
    single filaments are not bundles; --all-pairs gives every pair."""
    import csv

    F, N = 50, 11
    d = tmp_path / "many"
    t = _many_filaments_run(d, F, N)
    rc = cli.main(["analyze", str(d), "--no-plots"])
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    assert len(lines) <= 40, out
    assert "bundles (groups of >= 2 filaments with COM distances < L): 0 at start" in out
    assert "single filaments: 50 at start, 50 at end" in out
    with open(d / "observables.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert len(header) == 1 + 15 * F + 3  # time, 15 per-filament observables, the bundle census
    with open(d / "pairs.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time", "i", "j", "d", "dv", "asym", "theta"]
    pairs = {(int(r[1]), int(r[2])) for r in rows[1:]}
    assert len(rows) - 1 == len(t) * len(pairs)
    assert F - 1 <= len(pairs) <= 2 * 2 * F
    # on the grid the nearest neighbours are 100 b apart along a row or column
    dist = {(int(r[1]), int(r[2])): float(r[3]) for r in rows[1:len(pairs) + 1]}
    assert max(dist.values()) == pytest.approx(100.0, abs=1e-9)
    with open(d / "stationary.csv", newline="") as fh:
        assert len(list(csv.reader(fh))) == F + 1
    res = pipeline.analyze_run(d, plots=False, all_pairs=True)
    assert len(res.pairs) == F * (F - 1) // 2
    rc = cli.main(["analyze", str(d), "--no-plots", "--all-pairs"])
    out = capsys.readouterr().out
    assert rc == 0 and len(out.splitlines()) <= 40 and f"{F * (F - 1) // 2} all pairs, table pairs.csv" in out


def test_force_clears_earlier_runs_and_analyses(tmp_path, capsys):
    """run --force removes every file a run or an analysis wrote (the list in
    analysis.writers.ANALYSIS_FILES), so no stale modes.csv or PNG sits next to a new run."""
    from openmm_sedim.analysis.writers import ANALYSIS_FILES

    out = tmp_path / "r"
    args = ["run", "--out", str(out), "--no-progress", "--set", "run.time=20", "--set", "run.report_interval=5",
            "--set", "model.filaments=2", "--set", "model.beads=7", "--set", "model.field=100"]
    assert cli.main(args) == 0
    assert cli.main(["analyze", str(out)]) == 0
    def listing():  # without the hidden run-directory lock file
        return {p.name for p in out.iterdir() if not p.name.startswith(".")}

    written = listing()
    assert set(ANALYSIS_FILES.values()) <= written  # the list covers what analyze writes ...
    assert written - set(ANALYSIS_FILES.values()) == {"config.toml", "topology.pdb", "trajectory.dcd",
                                                       "trajectory.h5md", "checkpoint.npz", "shape.png"}
    (out / "trajectory.h5").write_bytes(b"legacy")  # ... and a trajectory of an earlier version
    assert cli.main(args[:-6] + ["--force", "--no-plot"]) == 0
    capsys.readouterr()
    assert listing() == {"config.toml", "topology.pdb", "trajectory.dcd",
                                               "trajectory.h5md", "checkpoint.npz"}


def test_dcd_only_analyze_prints_only_its_summary(real_run, tmp_path, capfd):
    """mdtraj's C DCD reader prints 'dcdplugin) ...' lines on file descriptor 1; analyze
    silences them so that its stdout is the summary alone."""
    d = _copy_run(real_run, tmp_path / "dcd", ["trajectory.dcd", "topology.pdb"])
    assert cli.main(["analyze", str(d), "--no-plots"]) == 0
    out, err = capfd.readouterr()
    assert "dcdplugin" not in out and "dcdplugin" not in err
    assert out.splitlines()[0].startswith(f"{d / 'trajectory.dcd'}: {FRAMES} frames")
