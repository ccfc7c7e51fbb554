"""Time-triggered reporters (attribute ``time_interval``) and the progress bar.

They follow OpenMM's ``report(simulation, state)`` protocol, but are called by
:class:`~openmm_sedim.driver.SedimentationSimulation` at t = 0, Δ, 2Δ, …
(``time_interval`` = Δ) and read the driver's float64 ``positions`` directly.
Stock step-triggered OpenMM reporters attach to the same list.
"""

from __future__ import annotations

import openmm.app as app
import openmm.unit as u

from .h5md import H5MDWriter


class H5MDReporter:
    """Writes positions, H·F velocities and centre-of-mass observables to H5MD."""

    def __init__(self, path: str, time_interval: float, simulation, parameters: dict):
        m = simulation.model
        self.time_interval = float(time_interval)
        self.writer = H5MDWriter(path, m.n_beads, m.n_filaments, m.filament_index, parameters)

    def report(self, simulation, state) -> None:
        self.writer.append(
            simulation.currentStep,
            simulation.time,
            simulation.positions,
            simulation.velocities(),
            simulation.com_positions(),
            simulation.com_velocities(),
        )

    def close(self) -> None:
        self.writer.close()


class DCDTimeReporter:
    """DCD frames every ``time_interval`` (header time step = the interval)."""

    def __init__(self, path: str, time_interval: float, topology: app.Topology):
        self.time_interval = float(time_interval)
        self._out = open(path, "wb")
        self._dcd = app.DCDFile(self._out, topology, self.time_interval * u.picoseconds, 0, 1)

    def report(self, simulation, state) -> None:
        self._dcd.writeModel(simulation.positions * u.nanometers)
        self._out.flush()

    def close(self) -> None:
        if not self._out.closed:
            self._out.close()


class ProgressBar:
    """tqdm bar over simulated time with ETA (to stderr)."""

    def __init__(self, t_start: float, t_end: float, enabled: bool = True):
        from tqdm import tqdm

        self._t = t_start
        self._bar = tqdm(
            total=t_end, initial=t_start, unit="τ", unit_scale=False, disable=not enabled,
            bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}, {postfix}]",
            dynamic_ncols=True, mininterval=0.5,
        )

    def __call__(self, time: float, dt: float | None = None) -> None:
        self._bar.update(time - self._t)
        self._t = time
        if dt is not None:
            self._bar.set_postfix_str(f"dt={dt:.3g}", refresh=False)

    def close(self) -> None:
        self._bar.close()
