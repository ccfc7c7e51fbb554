"""The run job: configuration in, run directory out.

``run_job`` validates everything before it creates a file, then writes into the
run directory::

    config.toml       the resolved configuration (atomically)
    topology.pdb      one chain per filament, bonds as CONECT records
    trajectory.dcd    frames every run.report_interval (VMD, mdtraj)
    trajectory.h5     H5MD: positions, H·F velocities, COM observables, parameters
    shape.png         final shape and χ₂,z(t)
"""

from __future__ import annotations

import os
import sys
import time as _time
from dataclasses import dataclass

import numpy as np
import openmm
import openmm.app as app
import openmm.unit as u

from .driver import SedimentationSimulation
from .errors import ConfigError
from .fileio import write_text_atomic
from .model import build_model
from .reporters import DCDTimeReporter, H5MDReporter, ProgressBar

RUN_MARKERS = ("config.toml", "trajectory.h5", "trajectory.dcd")


@dataclass
class RunResult:
    """What a finished run reports."""

    out_dir: str
    steps: int
    rejected: int
    sim_time: float
    wall_time: float
    frames: int
    simulation: SedimentationSimulation


def check_output_dir(out_dir: str, force: bool = False) -> None:
    """Refuse an output directory that already holds a run (unless ``force``)."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise ConfigError("--out", f"{out_dir} exists and is not a directory")
    if os.path.isdir(out_dir) and not force:
        found = [m for m in RUN_MARKERS if os.path.exists(os.path.join(out_dir, m))]
        if found:
            raise ConfigError("--out", f"{out_dir} already holds a run ({', '.join(found)}); use --force to overwrite or --resume to continue it")


def parameters_attrs(config, model) -> dict:
    """Attributes stored under /parameters of the H5MD file."""
    return {
        "config_toml": config.to_toml(),
        "system_xml": openmm.XmlSerializer.serialize(model.system),
        "beads_per_filament": model.beads,
        "n_filaments": model.n_filaments,
        "field_B": config.model.field,
        "mobility": config.hydrodynamics.mobility,
        "bond_length": 1.0,
        "integrator": config.integrator.method,
    }


def run_job(config, out_dir: str, progress: bool = True, force: bool = False, plot: bool = True, log=None) -> RunResult:
    """Run one simulation described by ``config`` into ``out_dir``.

    Validation (config, initial positions, platform) happens before anything is
    written; an existing run in ``out_dir`` is refused unless ``force``.
    """
    log = log or (lambda msg: print(msg, file=sys.stderr))
    check_output_dir(out_dir, force)
    model = build_model(config)  # may raise ConfigError (e.g. initial.positions)
    sim = SedimentationSimulation(model)
    os.makedirs(out_dir, exist_ok=True)
    for name in RUN_MARKERS + ("shape.png", "topology.pdb"):
        p = os.path.join(out_dir, name)
        if os.path.exists(p):
            os.unlink(p)
    write_text_atomic(os.path.join(out_dir, "config.toml"), config.to_toml())
    with open(os.path.join(out_dir, "topology.pdb"), "w") as fh:
        app.PDBFile.writeFile(model.topology, model.positions * u.nanometers, fh)
    dt_rep = config.run.report_interval
    h5 = H5MDReporter(os.path.join(out_dir, "trajectory.h5"), dt_rep, sim, parameters_attrs(config, model))
    dcd = DCDTimeReporter(os.path.join(out_dir, "trajectory.dcd"), dt_rep, model.topology)
    sim.reporters += [h5, dcd]
    bar = ProgressBar(0.0, config.run.time, enabled=progress)
    t0 = _time.perf_counter()
    try:
        sim.report_now()
        sim.run_until(config.run.time, progress=lambda t: bar(t, sim.integrator.last_dt))
    finally:
        bar.close()
        h5.close()
        dcd.close()
    wall = _time.perf_counter() - t0
    frames = h5.writer.n_frames
    if plot:
        from .h5md import read_positions
        from .plotting import plot_run_summary

        t, pos = read_positions(os.path.join(out_dir, "trajectory.h5"))
        m = config.model
        plot_run_summary(
            t, pos, model.beads, os.path.join(out_dir, "shape.png"),
            title=f"{model.n_filaments} filament(s), N = {model.beads}, B = {m.field:g}, {config.hydrodynamics.mobility}",
        )
    log(
        f"done: t = {sim.time:g} in {sim.currentStep} steps ({sim.integrator.n_rejected} rejected), "
        f"{frames} frames, {wall:.2f} s wall -> {out_dir}"
    )
    return RunResult(out_dir, sim.currentStep, sim.integrator.n_rejected, sim.time, wall, frames, sim)


def final_chi2z(result: RunResult) -> np.ndarray:
    """χ₂,z of every filament at the end of a run (for summaries)."""
    from .modes import mode_amplitudes

    return mode_amplitudes(result.simulation.positions, result.simulation.model.beads)[:, 2, 2]
