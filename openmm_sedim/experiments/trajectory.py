"""In-memory runs of the engine sampled on a fixed time grid (no files).
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from openmm_sedim.analysis import filament as filobs
from openmm_sedim.config.params import Config
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.errors import ConfigError
from openmm_sedim.model.build import build_model
from openmm_sedim.model.modes import mode_amplitudes


# ----------------------------------------------------------------------------- running
@dataclass(frozen=True)
class Trajectory:
    """Frames of an in-memory run.

    Attributes
    ----------
    time : ndarray (T,) [γ₀b³/κ]
    positions : ndarray (T, F·N, 3) float64 [b]
    velocities : ndarray (T, F·N, 3) float64, deterministic H·F [κ/(γ₀b²)]
    beads : int, N
    n_filaments : int, F
    wall_time : float [s]
    stopped : str or None
        Why the run ended before ``t_end`` (the ``stop`` callback's message), else None.
    """

    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    beads: int
    n_filaments: int
    wall_time: float
    stopped: str | None = None

    @property
    def com(self) -> np.ndarray:
        """COM positions, (T, F, 3) [b]."""
        return filobs.com_positions(self.positions, self.beads)

    @property
    def vcom(self) -> np.ndarray:
        """COM velocities from H·F, (T, F, 3) [κ/(γ₀b²)]."""
        return filobs.com_velocities_from_beads(self.velocities, self.beads)

    @property
    def chi(self) -> np.ndarray:
        """Mode amplitudes χₙ, n = 0…6, (T, F, 7, 3) [b^(3/2)]."""
        return mode_amplitudes(self.positions, self.beads, 7)


def simulate(config: Config, t_end: float, interval: float, t_record: float = 0.0,
             stop: Callable[[SedimentationSimulation], str | None] | None = None) -> Trajectory:
    """Run ``config`` to ``t_end`` in memory, keeping frames every ``interval`` from ``t_record``.

    Parameters
    ----------
    config : Config
    t_end, interval, t_record : float [γ₀b³/κ]
        Frames at t_record + k·interval ≤ t_end (and t = t_record itself).
    stop : callable(sim) -> str or None, optional
        Checked at every frame; a string ends the run early (stored as ``stopped``).
    """
    if not (interval > 0 and t_end > 0 and 0 <= t_record <= t_end):
        raise ConfigError("interval", f"need interval > 0 and 0 <= t_record <= t_end, got {interval!r}, {t_record!r}, {t_end!r}")
    sim = SedimentationSimulation(build_model(config))
    n = int(math.floor((t_end - t_record) / interval + 1e-9))
    grid = t_record + interval * np.arange(n + 1)
    times, pos, vel = [], [], []
    stopped = None
    t0 = _time.perf_counter()
    for t in grid:
        if t > sim.time:
            sim.run_until(float(t))
        times.append(sim.time)
        pos.append(sim.positions.copy())
        vel.append(sim.velocities().copy())
        if stop is not None:
            stopped = stop(sim)
            if stopped:
                break
    return Trajectory(
        time=np.asarray(times), positions=np.asarray(pos), velocities=np.asarray(vel),
        beads=sim.model.beads, n_filaments=sim.model.n_filaments,
        wall_time=_time.perf_counter() - t0, stopped=stopped,
    )
