"""Output files: DCD + PDB in mdtraj, the H5MD layout, stock OpenMM reporters."""

from __future__ import annotations

import os

import h5py
import mdtraj
import numpy as np
import openmm.app as app
import pytest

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
    for name in ("config.toml", "topology.pdb", "trajectory.dcd", "trajectory.h5"):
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
    with h5py.File(os.path.join(out, "trajectory.h5"), "r") as f:
        pos = f["particles/all/position/value"][:]
    np.testing.assert_allclose(traj.xyz, pos, atol=1e-5)
    pdb = mdtraj.load(os.path.join(out, "topology.pdb"))
    assert pdb.n_frames == 1 and pdb.topology.n_chains == NF


def test_h5md_layout(run_dir):
    out, cfg, _ = run_dir
    with h5py.File(os.path.join(out, "trajectory.h5"), "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "openmm_sedim"
        assert "version" in f["h5md/creator"].attrs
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
        units_of = {
            "particles/all/position/value": units.UNIT_LENGTH,
            "particles/all/velocity/value": units.UNIT_VELOCITY,
            "observables/com_position/value": units.UNIT_LENGTH,
            "observables/com_velocity/value": units.UNIT_VELOCITY,
            "particles/all/position/time": units.UNIT_TIME,
        }
        for path, unit in units_of.items():
            assert f[path].attrs["unit"] == unit, path
        for path in ("particles/all/position/value", "particles/all/velocity/value",
                     "observables/com_position/value", "observables/com_velocity/value"):
            assert "unit" in f[path].attrs  # every value dataset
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


def test_h5md_frame0_velocities_and_com(run_dir):
    """Frame 0 is the initial state; every frame's velocity is H·F at its
    positions (recomputed with the independent reference); COM observables are
    the bead centroids and their mean velocities."""
    out, cfg, res = run_dir
    with h5py.File(os.path.join(out, "trajectory.h5"), "r") as f:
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
