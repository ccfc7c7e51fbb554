"""Tests of openmm_sedim.analysis on synthetic run directories (H5MD and DCD+PDB)."""

from __future__ import annotations

import csv
import math

import h5py
import numpy as np
import pytest

from openmm_sedim.analysis import pipeline
from openmm_sedim.analysis import summary
from openmm_sedim.io import rundir
from openmm_sedim.model import modes
from openmm_sedim.errors import ConfigError

N = 31


def _spun_helix_positions(t, omega=0.3, R=2.0, vz=-1.5):
    """One bent filament turning about z at ω while its COM runs on a helix (radius R)."""
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    shape = np.stack([s, 0.5 * P[2], 1.5 * P[2] + 0.3 * P[4]], axis=1)
    shape = shape - shape.mean(axis=0)
    c, sn = np.cos(omega * t), np.sin(omega * t)
    rot = np.zeros((len(t), 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -sn, sn, c, 1.0
    com = np.stack([R * c, R * sn, vz * t], axis=1)
    return np.einsum("tij,bj->tbi", rot, shape) + com[:, None, :]


def _two_filament_positions(t):
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    lower = np.stack([s, np.zeros(N), 2.0 * P[2]], axis=1)
    upper = np.stack([s, np.zeros(N), 1.0 * P[2]], axis=1)
    ez = np.array([0.0, 0.0, 1.0])
    a = lower[None] + (-1.0 * t)[:, None, None] * ez
    b = upper[None] + (40.0 - 1.2 * t)[:, None, None] * ez
    return np.concatenate([a, b], axis=1)


def _write_h5md(path, t, pos, F, vel=None, engine_com=True):
    with h5py.File(path, "w") as f:
        f.create_group("h5md").attrs["version"] = [1, 1]
        f["h5md"].create_group("creator").attrs.update({"name": "test", "version": "0"})
        g = f.create_group("particles/all/position")
        g["step"] = np.arange(len(t)) * 10
        g["time"] = t
        g["value"] = pos
        g["value"].attrs["unit"] = "b"
        if vel is not None:
            gv = f.create_group("particles/all/velocity")
            gv["step"], gv["time"], gv["value"] = np.arange(len(t)) * 10, t, vel
        f["particles/all/filament"] = np.repeat(np.arange(F), N).astype(np.int32)
        p = f.create_group("parameters")
        p.attrs.update({"beads_per_filament": N, "n_filaments": F, "field_B": 1000.0, "mobility": "rpy", "bond_length": 1.0,
                        "config_toml": "[run]\nreport_interval = 0.5\n"})
        if engine_com:
            o = f.create_group("observables/com_position")
            o["step"], o["time"] = np.arange(len(t)) * 10, t
            o["value"] = np.full((len(t), F, 3), 123.0)  # sentinel: must not be overwritten
            o["value"].attrs["unit"] = "b"


@pytest.fixture
def helix_run(tmp_path):
    t = np.arange(160) * 0.5
    pos = _spun_helix_positions(t)
    _write_h5md(tmp_path / "trajectory.h5md", t, pos, 1)
    return tmp_path, t, pos


@pytest.fixture
def pair_run(tmp_path):
    t = np.arange(40) * 0.5
    pos = _two_filament_positions(t)
    _write_h5md(tmp_path / "trajectory.h5md", t, pos, 2, engine_com=False)
    return tmp_path, t, pos


def _read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_load_run_h5(helix_run):
    d, t, pos = helix_run
    run = rundir.load_run(d)
    assert run.beads_per_filament == N and run.n_filaments == 1
    np.testing.assert_array_equal(run.time, t)
    np.testing.assert_array_equal(run.positions, pos)
    assert run.positions.dtype == np.float64 and run.velocities is None
    np.testing.assert_array_equal(run.step, np.arange(len(t)) * 10)


def test_load_run_errors(tmp_path):
    with pytest.raises(ConfigError) as e:
        rundir.load_run(tmp_path)
    assert e.value.key == "RUN_DIR" and "trajectory.h5md" in e.value.message
    with pytest.raises(ConfigError):
        rundir.load_run(tmp_path / "missing")
    (tmp_path / "trajectory.h5md").write_bytes(b"not hdf5")
    with pytest.raises(ConfigError):
        rundir.load_run(tmp_path)


def test_analyze_single_helix(helix_run):
    d, t, pos = helix_run
    res = pipeline.analyze_run(d)
    T = len(t)
    # modes.csv: T·F·7 rows, columns as specified, content = mode_amplitudes.
    header, rows = _read_csv(d / "modes.csv")
    assert header == ["time", "filament", "mode", "x", "y", "z"]
    assert rows.shape == (T * 1 * 7, 6)
    chi = modes.mode_amplitudes(pos, N)
    np.testing.assert_allclose(rows[:, 3:].reshape(T, 1, 7, 3), chi, rtol=1e-15, atol=1e-13)
    np.testing.assert_array_equal(rows[:7, 2], np.arange(7))
    # observables.csv: one row per frame.
    header, rows = _read_csv(d / "observables.csv")
    assert header[0] == "time" and rows.shape[0] == T
    for name in ("com_z_0", "vcom_z_0", "chi2z_0", "chi2perp_abs_0", "chi4z_0", "drift_speed_0"):
        assert name in header
    np.testing.assert_allclose(rows[:, header.index("chi2z_0")], chi[:, 0, 2, 2], atol=1e-13)
    # Rotation, stationarity, helix.
    assert res.omega[0] == pytest.approx(0.3, rel=1e-8)
    assert res.omega1[0] == pytest.approx(0.3, rel=1e-8)
    assert res.stationary_start[0] == 0
    m, hw = res.stationary[0]["chi2z"]
    assert m == pytest.approx(chi[0, 0, 2, 2], rel=1e-10) and hw < 1e-10
    h = res.helix[0]
    assert h is not None
    assert h.radius == pytest.approx(2.0, rel=1e-3)  # COM velocity by finite differences is not used here
    assert h.pitch == pytest.approx(2 * math.pi * 1.5 / 0.3, rel=1e-6)
    # Drift speed ωR (central differences of a circle: ωR·sin(ωh)/(ωh)).
    h_dt = 0.5
    assert res.stationary[0]["drift_speed"][0] == pytest.approx(0.3 * 2.0 * math.sin(0.3 * h_dt) / (0.3 * h_dt), rel=1e-3)
    # H5MD observables: new ones added with units, engine's com_position untouched.
    with h5py.File(d / "trajectory.h5md", "r") as f:
        o = f["observables"]
        np.testing.assert_array_equal(o["com_position/value"][()], 123.0)
        labels = {"com_velocity": "nm ps-1", "drift_speed": "nm ps-1", "mode_amplitudes": None, "chi2z": None,
                  "chi2perp_abs": None, "chi4z": None}  # b^(3/2) has no label in the H5MD unit grammar
        for name, label in labels.items():
            assert set(o[name]) == {"step", "time", "value"}
            assert "reduced_unit" in o[name]["value"].attrs
            assert o[name]["value"].attrs.get("unit") == label, name
            assert o[name]["time"].attrs["unit"] == "ps"
            assert o[name]["value"].shape[0] == T
        np.testing.assert_allclose(o["mode_amplitudes/value"][()], chi, atol=1e-13)
        np.testing.assert_array_equal(o["chi2z/step"][()], np.arange(T) * 10)
        assert not [k for k in o if k.startswith(".tmp")]
    # Plots.
    for name in ("amplitudes.png", "snapshots.png", "com_paths.png"):
        assert (d / name).stat().st_size > 1000
    assert not list(d.glob(".*tmp"))
    text = summary.summary_text(res)
    assert "chi2z" in text and "helix" in text and "omega" in text
    # Running it twice is fine (the analysis groups are replaced, the engine's kept).
    pipeline.analyze_run(d, plots=False)


def test_analyze_pair_and_dcd_twin(pair_run, tmp_path_factory):
    d, t, pos = pair_run
    res = pipeline.analyze_run(d)
    header, rows = _read_csv(d / "modes.csv")
    assert rows.shape == (len(t) * 2 * 7, 6)
    # pairs.csv, long format: one row per frame and pair
    header, prow = _read_csv(d / "pairs.csv")
    assert header == ["time", "i", "j", "d", "dv", "asym", "theta"] and prow.shape[0] == len(t)
    np.testing.assert_array_equal(prow[:, 0], t)
    np.testing.assert_array_equal(prow[:, 1:3], [[0, 1]] * len(t))
    P = modes.beam_modes(N)
    np.testing.assert_allclose(prow[:, 3], 40.0 - 0.2 * t - P[2].mean(), atol=1e-12)
    np.testing.assert_allclose(prow[:, 4], 0.2, atol=1e-12)  # the gap closes: Δv > 0
    Al = 2.0 * (P[2].max() - P[2].min())
    np.testing.assert_allclose(prow[:, 5], -0.5 * Al / 15.0, atol=1e-12)
    np.testing.assert_allclose(prow[:, 6], 0.0, atol=1e-6)
    header, _ = _read_csv(d / "observables.csv")
    assert not [c for c in header if c.startswith(("d_", "dv_"))]  # per-filament columns only
    assert (d / "dv_vs_d.png").is_file()
    assert "pair 0-1" in summary.summary_text(res)
    rec = summary.summary_record(res)  # the sweep's row: from the pair table
    assert rec["dv_end_01"] == pytest.approx(0.2, abs=1e-12) and rec["d_end_01"] == pytest.approx(prow[-1, 3])
    with h5py.File(d / "trajectory.h5md", "r") as f:
        assert f["observables/d/value"].shape == (len(t), 1)
        assert "com_position" in f["observables"]

    # The same run as DCD + PDB (written with mdtraj, positions in nm = b).
    import mdtraj

    d2 = tmp_path_factory.mktemp("dcd_run")
    top = mdtraj.Topology()
    for _ in range(2):
        ch = top.add_chain()
        for i in range(N):
            res_ = top.add_residue("FIL", ch)
            top.add_atom("C", mdtraj.element.carbon, res_)
    traj = mdtraj.Trajectory(pos.astype(np.float32), top)
    traj.save_dcd(str(d2 / "trajectory.dcd"))
    traj[0].save_pdb(str(d2 / "topology.pdb"))
    (d2 / "config.toml").write_text("[run]\nreport_interval = 0.5\n[model]\nbeads = 31\n")
    res2 = pipeline.analyze_run(d2, plots=False)
    assert res2.run.n_filaments == 2 and res2.run.beads_per_filament == N
    np.testing.assert_allclose(res2.run.time, t)
    # float32 storage in Å: |Δr| ≲ 6e-8·|r|, so χ agrees to ~1e-5 of its scale.
    scale = np.max(np.abs(res.chi))
    np.testing.assert_allclose(res2.chi, res.chi, atol=2e-6 * scale)
    _, rows2 = _read_csv(d2 / "modes.csv")
    assert rows2.shape == (len(t) * 2 * 7, 6)


def test_analysis_does_not_modify_inputs(helix_run):
    """load_run output is used read-only: analysing twice gives identical arrays."""
    d, t, pos = helix_run
    run = rundir.load_run(d)
    for a in (run.time, run.positions):
        a.setflags(write=False)
    from openmm_sedim.analysis import filament as filobs

    chi = modes.mode_amplitudes(run.positions, N)
    com = filobs.com_positions(run.positions, N)
    filobs.com_velocities_fd(run.time, com)
    filobs.rotation_frequency(run.time, chi)
    filobs.fit_helix(run.time, com[:, 0])
    np.testing.assert_array_equal(run.positions, pos)


def test_analyze_three_filaments_periodic_bundle(tmp_path):
    """Three filaments with χ_{2,z} = 1 + 0.3 cos(2πt/P + φ_k) sitting within L of each other."""
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    t = np.arange(200) * 0.5
    period = 10.0
    shifts = np.array([0.0, 2.0, -2.0])
    amp = 1.0 + 0.3 * np.cos(2 * math.pi * t[:, None] / period + shifts)  # (T, 3)
    pos = np.zeros((len(t), 3 * N, 3))
    for k in range(3):  # loop over 3 filaments to build the test data only
        pos[:, k * N:(k + 1) * N, 0] = s
        pos[:, k * N:(k + 1) * N, 1] = 5.0 * k
        pos[:, k * N:(k + 1) * N, 2] = amp[:, k, None] * P[2] - 0.5 * t[:, None]
    _write_h5md(tmp_path / "trajectory.h5md", t, pos, 3)
    res = pipeline.analyze_run(tmp_path, plots=False)
    np.testing.assert_allclose(res.period, period, rtol=2e-3)
    np.testing.assert_allclose(res.phase_shift, shifts, atol=0.02)
    np.testing.assert_array_equal(res.columns["n_bundles"], 1.0)
    np.testing.assert_array_equal(res.columns["n_single"], 0.0)
    np.testing.assert_array_equal(res.columns["largest_bundle"], 3.0)
    np.testing.assert_array_equal(res.pairs, [[0, 1], [0, 2], [1, 2]])  # 3 filaments: every pair is a neighbour pair
    for name in ("d", "dv", "asym", "theta"):
        assert res.pair_values[name].shape == (len(t), 3)
    dz = (amp[:, 0] - amp[:, 2]) * P[2].mean()
    np.testing.assert_allclose(res.pair_values["d"][:, 1], np.hypot(10.0, dz), atol=1e-12)
    _, rows = _read_csv(tmp_path / "modes.csv")
    assert rows.shape == (len(t) * 3 * 7, 6)
    assert "periodic" in summary.summary_text(res)


def test_transient_then_steady_is_detected(tmp_path):
    """χ_{2,z} = 2(1 − e^{−t/τ}), τ = 20, 300 frames: the running means (window 30) are within 1 % of
    the end value plus 1 % of the amplitude (STATIONARY_RTOL, tolerance 0.04) from t = τ ln(2·0.518/0.04)
    ≈ 65, where the mean of the rest is still 6.5e-3 low; the drift test then moves the start on to
    t = 156, where the two halves agree within its floor (1 % of the tolerance): the mean is within 2e-4 of 2."""
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    t = np.arange(300) * 1.0
    tau = 20.0
    a = 2.0 * (1 - np.exp(-t / tau))
    pos = np.zeros((len(t), N, 3))
    pos[:, :, 0] = s
    pos[:, :, 2] = a[:, None] * P[2] - t[:, None]
    _write_h5md(tmp_path / "trajectory.h5md", t, pos, 1)
    res = pipeline.analyze_run(tmp_path, plots=False)
    k = res.stationary_start[0]
    assert k is not None
    assert 150.0 <= t[k] <= 160.0
    m, hw = res.stationary[0]["chi2z"]
    assert abs(m - 2.0) < 2e-4


def test_helix_fit_disagreeing_with_the_rotation_is_rejected(tmp_path):
    """A COM path circling at a rate unrelated to the shape's rotation (ω_path = ω/3) is not
    reported as the filament's helix: the fit's ω must match the χ₂,⊥ rotation within
    HELIX_OMEGA_RTOL, else a note says why it was dropped."""
    t = np.arange(160) * 0.5
    shape_spin = _spun_helix_positions(t, omega=0.3, R=0.0)
    slow = _spun_helix_positions(t, omega=0.1, R=2.0)
    com_slow = slow.mean(axis=1) - shape_spin.mean(axis=1)
    pos = shape_spin + com_slow[:, None, :]
    _write_h5md(tmp_path / "trajectory.h5md", t, pos, 1)
    res = pipeline.analyze_run(tmp_path, plots=False)
    assert res.omega[0] == pytest.approx(0.3, rel=1e-6)
    assert res.helix[0] is None
    assert any("helix fit of filament 0 rejected" in n for n in res.notes)
