"""Output files: DCD + PDB in mdtraj, the H5MD layout, stock OpenMM reporters."""

from __future__ import annotations

import os

import h5py
import mdtraj
import numpy as np
import openmm.app as app
import pytest

import openmm_sedim
import reference as ref
from openmm_sedim.config import params
from openmm_sedim import units
from openmm_sedim.engine.integrators import ExplicitEuler
from openmm_sedim.io.reporters import DCDTimeReporter
from openmm_sedim.app.runner import run_job

N, NF, T, DT_REP = 9, 2, 2.0, 0.5
FRAMES = int(T / DT_REP) + 1  # frame 0 at t = 0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """One short run of two 9-bead filaments (RPY, Yukawa on, Rosenbrock) shared by
    the tests of this module; returns (directory, config, RunResult)."""
    out = tmp_path_factory.mktemp("run")
    cfg = params.config_from_dict({
        "model": {"beads": N, "filaments": NF, "field": 3000.0, "yukawa_cutoff": 6.0},
        "initial": {"separation": 3.0, "offset": [[0.0, 0.0], [1.0, 0.5]]},
        "run": {"time": T, "report_interval": DT_REP},
    })
    res = run_job(cfg, str(out), progress=False, plot=False, log=lambda m: None)
    return str(out), cfg, res


def test_run_directory_contents(run_dir):
    out, cfg, res = run_dir
    for name in ("config.toml", "topology.pdb", "trajectory.dcd", "trajectory.h5md"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    assert res.frames == FRAMES and res.sim_time == pytest.approx(T)
    assert params.load_config(os.path.join(out, "config.toml")) == cfg


def test_dcd_and_pdb_load_in_mdtraj(run_dir):
    out, _, _ = run_dir
    traj = mdtraj.load(os.path.join(out, "trajectory.dcd"), top=os.path.join(out, "topology.pdb"))
    assert traj.n_frames == FRAMES
    assert traj.n_atoms == N * NF
    top = traj.topology
    assert top.n_chains == NF  # one chain per filament
    assert top.n_bonds == NF * (N - 1)
    for chain in top.chains:
        idx = sorted(a.index for a in chain.atoms)
        assert len(idx) == N
        bonds = {tuple(sorted((b[0].index, b[1].index))) for b in top.bonds if b[0].index in idx}
        assert bonds == {(i, i + 1) for i in idx[:-1]}
    # same frames as the H5MD file (DCD is float32 in Å; mdtraj returns nm = b)
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
        pos = f["particles/all/position/value"][:]
    np.testing.assert_allclose(traj.xyz, pos, atol=1e-5)
    pdb = mdtraj.load(os.path.join(out, "topology.pdb"))
    assert pdb.n_frames == 1 and pdb.topology.n_chains == NF


def test_h5md_layout(run_dir):
    out, cfg, _ = run_dir
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "openmm_sedim"
        assert f["h5md/creator"].attrs["version"] == openmm_sedim.__version__  # the one version source
        for name in ("position", "velocity"):
            g = f[f"particles/all/{name}"]
            assert g["value"].shape == (FRAMES, N * NF, 3) and g["value"].dtype == np.float64
            assert g["step"].shape == (FRAMES,) and g["time"].shape == (FRAMES,)
        for name in ("com_position", "com_velocity"):
            g = f[f"observables/{name}"]
            assert g["value"].shape == (FRAMES, NF, 3) and g["value"].dtype == np.float64
            assert g["time"].shape == (FRAMES,)
        fi = f["particles/all/filament"]
        assert fi.dtype == np.int32
        np.testing.assert_array_equal(fi[:], np.repeat(np.arange(NF), N))
        # reduced unit and its OpenMM label in the H5MD unit grammar (b = "nm", γ₀b³/κ = "ps")
        units_of = {
            "particles/all/position/value": (units.UNIT_LENGTH, "nm"),
            "particles/all/velocity/value": (units.UNIT_VELOCITY, "nm ps-1"),
            "observables/com_position/value": (units.UNIT_LENGTH, "nm"),
            "observables/com_velocity/value": (units.UNIT_VELOCITY, "nm ps-1"),
            "particles/all/position/time": (units.UNIT_TIME, "ps"),
            "observables/com_position/time": (units.UNIT_TIME, "ps"),
        }
        for path, (reduced, label) in units_of.items():
            assert f[path].attrs["reduced_unit"] == reduced, path
            assert f[path].attrs["unit"] == label, path
        box = f["particles/all/box"]  # H5MD 1.1: required; open boundaries
        assert box.attrs["dimension"] == 3 and list(box.attrs["boundary"]) == ["none"] * 3
        assert "edges" not in box
        par = f["parameters"].attrs
        for key in ("config_toml", "system_xml", "beads_per_filament", "n_filaments", "field_B",
                    "mobility", "bond_length", "conventions"):
            assert key in par, key
        assert par["beads_per_filament"] == N and par["n_filaments"] == NF
        assert par["field_B"] == 3000.0 and par["mobility"] == "rpy"
        assert params.config_from_dict(params.tomllib.loads(par["config_toml"])) == cfg
        t = f["particles/all/position/time"][:]
        np.testing.assert_allclose(t, np.arange(FRAMES) * DT_REP, atol=1e-12)
        np.testing.assert_array_equal(f["observables/com_position/time"][:], t)
        steps = f["particles/all/position/step"][:]
        assert steps[0] == 0 and np.all(np.diff(steps) > 0)


def test_h5md_chunks_group_frames_up_to_the_chunk_size(run_dir):
    """A time series is chunked by many frames for small systems (one chunk write per 88 frames of 31
    beads, not one per frame) and by one frame from ~2700 beads on."""
    from openmm_sedim.io.h5md import CHUNK_BYTES, CHUNK_MAX_FRAMES, chunk_frames

    assert chunk_frames((31, 3)) == CHUNK_BYTES // (8 * 93) == 88
    assert chunk_frames((1, 3)) == CHUNK_MAX_FRAMES and chunk_frames((3100, 3)) == 1
    out, _, _ = run_dir
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
        for name, n in (("particles/all/position", N * NF), ("particles/all/velocity", N * NF),
                        ("observables/com_position", NF), ("observables/com_velocity", NF)):
            assert f[f"{name}/value"].chunks == (chunk_frames((n, 3)), n, 3)
        assert chunk_frames((N * NF, 3)) == 151  # 18 beads: 432 B a frame


def test_h5md_frame0_velocities_and_com(run_dir):
    """Frame 0 is the initial state; every frame's velocity is H·F at its
    positions (recomputed with the independent reference); COM observables are
    the bead centroids and their mean velocities."""
    out, cfg, res = run_dir
    with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
        pos = f["particles/all/position/value"][:]
        vel = f["particles/all/velocity/value"][:]
        cpos = f["observables/com_position/value"][:]
        cvel = f["observables/com_velocity/value"][:]
    np.testing.assert_array_equal(pos[0], res.simulation.model.positions)
    for k in range(FRAMES):
        v = ref.velocities(pos[k], N, cfg.model, "rpy")
        np.testing.assert_allclose(vel[k], v, rtol=1e-9, atol=1e-12 * np.abs(v).max())
    np.testing.assert_allclose(cpos, pos.reshape(FRAMES, NF, N, 3).mean(axis=2), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(cvel, vel.reshape(FRAMES, NF, N, 3).mean(axis=2), rtol=1e-12, atol=1e-15)
    # the filaments really moved (sedimenting along −z)
    assert np.all(cpos[-1, :, 2] < cpos[0, :, 2])


def test_stock_dcd_reporter_writes_the_same_frames(simulation_factory, tmp_path):
    """OpenMM's own DCDReporter (every 10 steps) attached to ``sim.reporters`` with
    explicit Euler dt = 0.002, next to the time-triggered reporter every 0.02."""
    sim = simulation_factory(integrator_obj=ExplicitEuler(0.002),
                             model=dict(beads=N, filaments=NF, field=1000.0), initial=dict(separation=4.0))
    p_time, p_stock = str(tmp_path / "time.dcd"), str(tmp_path / "stock.dcd")
    mine = DCDTimeReporter(p_time, 0.02, sim.topology)
    stock = app.DCDReporter(p_stock, 10)
    sim.reporters += [mine, stock]
    sim.run_until(0.2)
    mine.close()
    del sim.reporters[:]
    stock._out.close()
    top = mdtraj.Topology.from_openmm(sim.topology)
    a = mdtraj.load_dcd(p_time, top=top)
    b = mdtraj.load_dcd(p_stock, top=top)
    assert sim.currentStep == 100
    assert a.n_frames == b.n_frames == 10
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_allclose(a.xyz[-1], sim.positions, atol=1e-6)


def test_h5md_opens_in_mdanalysis_and_agrees_with_h5py(run_dir):
    """MDAnalysis reads trajectory.h5md by its extension (no format=): n frames, positions
    10× the stored b (its nm → Å conversion: one bond = 10 Å, as in the DCD), times in
    "ps" = γ₀b³/κ unchanged, velocities 10× (nm/ps → Å/ps), frame for frame."""
    import MDAnalysis as mda

    out, _, _ = run_dir
    h5, pdb = os.path.join(out, "trajectory.h5md"), os.path.join(out, "topology.pdb")
    with h5py.File(h5, "r") as f:
        pos = f["particles/all/position/value"][:]
        vel = f["particles/all/velocity/value"][:]
        t = f["particles/all/position/time"][:]
    u = mda.Universe(pdb, h5)
    assert len(u.trajectory) == FRAMES and u.atoms.n_atoms == N * NF
    assert u.trajectory.units["length"] == "nm" and u.trajectory.units["time"] == "ps"
    for k, ts in enumerate(u.trajectory):
        assert ts.frame == k and ts.dimensions is None  # open boundaries
        assert ts.time == pytest.approx(t[k], rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(ts.positions, 10.0 * pos[k], rtol=1e-6, atol=1e-5)  # MDAnalysis keeps float32
        np.testing.assert_allclose(ts.velocities, 10.0 * vel[k], rtol=1e-5, atol=1e-6 * np.abs(vel[k]).max())
    u.trajectory.close()
    u2 = mda.Universe(pdb, h5, format="H5MD", convert_units=False)  # the stored numbers, in b
    np.testing.assert_allclose(u2.trajectory[FRAMES - 1].positions, pos[-1], rtol=1e-6, atol=1e-6)
    u2.trajectory.close()


def test_h5md_opens_in_pyh5md(run_dir):
    import pyh5md

    out, _, _ = run_dir
    h5 = os.path.join(out, "trajectory.h5md")
    with h5py.File(h5, "r") as f:
        pos = f["particles/all/position/value"][:]
        t = f["particles/all/position/time"][:]
        steps = f["particles/all/position/step"][:]
    with pyh5md.File(h5, "r") as f:
        assert f["h5md/creator"].attrs["name"] == "openmm_sedim"
        part = f.particles_group("all")
        el = pyh5md.element(part, "position")
        assert el.element_type == "TimeElement"
        assert el.value.attrs["unit"] == "nm" and el.time.attrs["unit"] == "ps"
        np.testing.assert_array_equal(el.value[:], pos)
        np.testing.assert_array_equal(el.time[:], t)
        np.testing.assert_array_equal(el.step[:], steps)
        for k in range(FRAMES):
            np.testing.assert_array_equal(el.get_by_idx(k), pos[k])
        vel = pyh5md.element(part, "velocity")
        np.testing.assert_array_equal(vel.time[:], t)  # shares the position clock
        com = pyh5md.element(f["observables"], "com_position")
        np.testing.assert_array_equal(com.time[:], t)


def test_dcd_header_records_the_frame_times(run_dir):
    """The DCD states its frame interval: in its header (MDAnalysis's dt) and exactly in its
    first title line, which load_run reads on a DCD-only directory."""
    import MDAnalysis as mda

    from openmm_sedim.io import dcd

    out, _, _ = run_dir
    p = os.path.join(out, "trajectory.dcd")
    h = dcd.read_header(p)
    assert h.n_frames == FRAMES and h.first_step == 0 and h.step_interval == 1
    assert h.timestep == pytest.approx(DT_REP, rel=1e-6)  # float32 in AKMA units
    times, source = dcd.frame_times(h, FRAMES)
    np.testing.assert_array_equal(times, np.arange(FRAMES) * DT_REP)  # exact, from the title
    assert "title" in source
    u = mda.Universe(os.path.join(out, "topology.pdb"), p)
    assert u.trajectory.dt == pytest.approx(DT_REP, rel=1e-6)
    u.trajectory.close()


def test_reporters_buffer_frames_until_flush_or_checkpoint(simulation_factory, tmp_path):
    """Frames wait in memory until FLUSH_SECONDS of wall time pass, a checkpoint is
    written (its flush hook runs first) or the reporter closes; the files then hold
    exactly the frames the reporters count."""
    from openmm_sedim.io.checkpoint import Checkpointer
    from openmm_sedim.io.dcd import dcd_layout
    from openmm_sedim.io.h5md import committed_frames, open_h5md
    from openmm_sedim.io.reporters import H5MDReporter

    sim = simulation_factory(model=dict(beads=5))
    h5 = H5MDReporter(str(tmp_path / "t.h5md"), 0.1, sim, {}, flush_seconds=3600.0)
    dcd = DCDTimeReporter(str(tmp_path / "t.dcd"), 0.1, sim.topology, flush_seconds=3600.0)

    def on_disk():
        with open_h5md(h5.writer.path) as f:
            n_h5 = committed_frames(f)
        with open(tmp_path / "t.dcd", "rb") as fh:
            return n_h5, dcd_layout(fh)[1]

    for r in (h5, dcd):
        r.report(sim, None)
        r.report(sim, None)
    assert (h5.n_frames, dcd.n_frames) == (2, 2) and on_disk() == (0, 0)
    ck = Checkpointer(str(tmp_path / "c.npz"), 0, "", flush=lambda: (h5.flush(), dcd.flush()))
    ck.save(sim.capture_state(), "periodic")
    assert on_disk() == (2, 2)
    h5.report(sim, None)
    dcd.report(sim, None)
    assert on_disk() == (2, 2)
    h5.close()
    dcd.close()
    with h5py.File(tmp_path / "t.h5md", "r") as f:
        assert len(f["particles/all/position/time"]) == 3
    with open(tmp_path / "t.dcd", "rb") as fh:
        assert dcd_layout(fh)[1] == 3
    quick = H5MDReporter(str(tmp_path / "q.h5md"), 0.1, sim, {}, flush_seconds=0.0)
    quick.report(sim, None)  # flush_seconds = 0: written at once
    with open_h5md(quick.writer.path) as f:
        assert committed_frames(f) == 1
    quick.close()


def test_dcd_records_are_the_bytes_of_openmm_dcdfile(tmp_path):
    """``io.dcd.dcd_records`` (the frames DCDTimeReporter writes in one batch) gives, byte for byte, the
    frame records of OpenMM's own ``app.DCDFile.writeModel`` (positions in b = nm, no unit cell)."""
    import openmm.unit as u
    from openmm_sedim.io.dcd import dcd_layout, dcd_records

    top = app.Topology()
    chain = top.addChain()
    for _ in range(7):
        top.addAtom("C", app.element.carbon, top.addResidue("BEA", chain))
    P = np.random.default_rng(3).normal(scale=40.0, size=(4, 7, 3))
    path = tmp_path / "stock.dcd"
    with open(path, "w+b") as fh:
        dcd = app.DCDFile(fh, top, 1.0 * u.picoseconds)
        for p in P:
            dcd.writeModel(p * u.nanometers)
        fh.flush()
        header = dcd_layout(fh)[0]
        fh.seek(header)
        stock = fh.read()
    assert len(stock) == 4 * 3 * (4 * 7 + 8)
    assert dcd_records(P) == stock
    assert dcd_records(P[:1]) == stock[:len(stock) // 4]
    with pytest.raises(ValueError, match="positions: must have shape"):
        dcd_records(P[0])


class _Frame:
    """Time-triggered reporter that keeps (time, positions, velocities, com positions, com velocities)."""

    def __init__(self, interval):
        self.time_interval = interval
        self.frames = []

    def report(self, simulation, state):
        self.frames.append((simulation.time, simulation.positions, simulation.velocities(),
                            simulation.com_positions(), simulation.com_velocities()))


def test_reporters_due_together_share_one_interpolated_frame(simulation_factory):
    """Two reporters every 0.5 and one every 0.3 on a BDF run of two filaments: the two read the same
    interpolated positions and one H·F evaluation per report time (the force evaluations are the
    integrator's plus one per distinct frame time), each velocity is H·F at its frame's positions bit for
    bit, the centres of mass are NumPy's ``mean`` over each filament's beads bit for bit, and the state
    after the frames is the step's (the frame at 6.0 is the last step's end, not an interpolation)."""
    sim = simulation_factory(model=dict(beads=N, filaments=NF, field=1000.0), initial=dict(separation=4.0))
    assert sim.integrator.name == "bdf" and sim.dense_output
    a, b, c = _Frame(0.5), _Frame(0.5), _Frame(0.3)
    sim.reporters += [a, b, c]
    sim.run_until(0.1)  # a few steps before the frames are counted
    evals, rhs = sim.dynamics.n_force_evals, sim.integrator.n_rhs
    sim.run_until(6.0)
    times = {round(t, 9) for t, *_ in a.frames + c.frames}
    assert len(a.frames) == 12 and len(c.frames) == 20 and len(times) == 28  # 1.5, 3.0, 4.5 and 6.0 are shared
    assert sim.dynamics.n_force_evals - evals == sim.integrator.n_rhs - rhs + len(times)
    for fa, fb in zip(a.frames, b.frames):
        assert fa[0] == fb[0] and fa[1] is fb[1] and fa[2] is fb[2]
    dyn = sim.dynamics
    for t, pos, vel, cpos, cvel in a.frames + c.frames:
        np.testing.assert_array_equal(vel, dyn.velocity(pos))
        np.testing.assert_array_equal(cpos, pos.reshape(NF, N, 3).mean(axis=1))
        np.testing.assert_array_equal(cvel, vel.reshape(NF, N, 3).mean(axis=1))
    assert sim.time == 6.0 and not any(sim.positions is f[1] for f in a.frames + c.frames if f[0] < 6.0)
    np.testing.assert_array_equal(sim.velocities(), dyn.velocity(sim.positions))
