"""The driver: ties a Model, an integrator and an OpenMM Context together.

:class:`SedimentationSimulation` builds nothing physical itself.  It exposes the
attributes OpenMM's stock reporters read (``topology``, ``system``, ``context``,
``integrator.getStepSize()``, ``currentStep``), so ``DCDReporter`` and
``StateDataReporter`` attach unchanged to ``reporters``.  Reporters of this
package are triggered by simulated time instead (attribute ``time_interval``)::

    report every time-triggered reporter at t = 0
    while t < t_end:
        last_good = capture_state()                           # kept for a blow-up
        h_limit = t_end − t, or (no dense output) the next report time − t
        r, h = integrator.advance(dynamics, r, t, h_limit)   # accepted step
        r += noise.increment(r, h)                            # if any (theta: inside advance)
        t += h; currentStep += 1
        check the state (NaN/Inf, bond strain, overlaps)      # every step
        report step-triggered reporters whose step has come (OpenMM protocol)
        report time-triggered reporters whose time has come   # (dense output: at their
                                                              #  times inside the step)
        checkpointer.after_step(simulation)                   # if one is attached
        stop here if a signal asked for it (stop_requested)

``capture_state()`` / ``restore_state()`` hold everything the trajectory depends
on (positions, time, step, integrator and RNG state, the next report times), so
a restored simulation continues bit for bit (see :mod:`openmm_sedim.io.checkpoint`).
A :class:`BlowUpError` leaves the state of the step before it in ``last_good``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
import warnings
from typing import Any

import numpy as np

from openmm_sedim.hydro import tensors as mob
from openmm_sedim.model import kernels
from openmm_sedim.engine.dynamics import Dynamics, make_context, max_bond_strain
from openmm_sedim.errors import BlowUpError
from openmm_sedim.engine.integrators import Integrator, make_integrator
from openmm_sedim.engine.noise import Noise
from openmm_sedim.model.build import Model

_TIME_EPS = 1e-9


class StopRequested(Exception):
    """A signal (SIGTERM, SIGINT) asked the run to stop after the current step."""

    def __init__(self, signame: str, time: float):
        self.signame = signame
        self.time = time
        super().__init__(f"stopped by {signame} at t = {time:.6g}")


def reporter_key(index: int, reporter) -> str:
    """Stable name of a reporter in a checkpoint (its ``name`` or position and class)."""
    return getattr(reporter, "name", None) or f"{index}:{type(reporter).__name__}"


class SedimentationSimulation:
    """Overdamped hydrodynamic simulation of a :class:`~openmm_sedim.model.build.Model`.

    Parameters
    ----------
    model : Model
    integrator : ExplicitEuler, RosenbrockW, ThetaMaruyama or BDF, optional
        Default: from ``model.config.integrator``.  An integrator with
        ``stochastic = True`` (ThetaMaruyama) receives the noise source and puts the
        increment inside its linear solve; otherwise the driver adds it after the step.
    platform : str, optional
        OpenMM platform (default ``model.config.run.platform``).
    threads : int, optional
        CPU platform threads and threads of the matrix-free mobility product (default
        ``model.config.run.threads``).
    """

    def __init__(self, model: Model, integrator: Integrator | None = None, platform: str | None = None,
                 threads: int | None = None):
        cfg = model.config
        self.model = model
        self.config = cfg
        self.topology = model.topology
        self.system = model.system
        threads = cfg.run.threads if threads is None else threads
        self.context = make_context(model.system, platform or cfg.run.platform, threads)
        # capabilities (stochastic, dense output) are looked up at run time, so the attribute is duck-typed
        self.integrator: Any = integrator if integrator is not None else make_integrator(cfg.integrator, cfg.noise)
        self.dynamics = Dynamics(model, self.context, cfg.hydrodynamics.mobility, cfg.hydrodynamics.method, threads)
        mask = np.repeat(np.array([k == "flexible" for k in model.kinds]), model.beads)
        self.noise = Noise(cfg.noise.amplitude, cfg.noise.kT, cfg.noise.seed, mask)
        self.positions = np.array(model.positions, dtype=np.float64)
        self.time = 0.0
        self.currentStep = 0
        self.reporters: list = []
        self._next_step_report: dict = {}
        self._next_time_report: dict = {}
        self._velocity_cache: tuple[tuple[int, float], np.ndarray] | None = None
        #: The dense-output frame of the step just taken: ((step, t_r), positions, velocity cache), shared by
        #: the time-triggered reporters due at the same t_r (one interpolation and one H·F for all of them).
        self._frame: tuple[tuple[int, float], np.ndarray, Any] | None = None
        self.checkpointer: Any = None  # object with after_step(simulation), e.g. checkpoint.Checkpointer
        self.stop_requested = None  # set to a signal name to stop after the current step
        self.last_good: dict[str, Any] | None = None  # capture_state() before the step in progress
        self.context.setPositions(self.positions)
        self.mobility_min_eigenvalue = self._check_mobility()
        #: Report time-triggered frames by the integrator's dense output (interpolation
        #: inside accepted steps) instead of clipping steps to the report times: on for
        #: an integrator with ``interpolate`` (Rosenbrock-W) in a run without noise.
        self.dense_output = hasattr(self.integrator, "interpolate") and not self.noise.active

    # ------------------------------------------------------------------ checks
    def _check_mobility(self):
        """Warn (at start) when the mobility at the initial state is not positive definite."""
        if self.dynamics.mobility != "oseen" or self.model.n_beads > 3000:
            return None
        lam = mob.min_eigenvalue(mob.mobility_matrix(self.positions, "oseen", self.dynamics.radius))
        if lam <= 0.0:
            warnings.warn(
                f"the paper's Oseen mobility is not positive definite for the initial configuration "
                f"(smallest eigenvalue {lam:.4f} γ₀⁻¹): the mode with negative mobility grows and the "
                f"run will likely blow up; mobility = \"rpy\" is positive definite for every configuration",
                RuntimeWarning,
                stacklevel=3,
            )
        return lam

    def check_state(self) -> None:
        """Raise :class:`BlowUpError` when the state is unphysical."""
        pos = self.positions
        run = self.config.run
        oseen = " (the paper's Oseen mobility is indefinite; use mobility = \"rpy\")" if self.dynamics.mobility == "oseen" else ""
        # (every bead is on a bond, so a NaN or infinite position makes the largest strain NaN or inf:
        # the fast test passes only for a finite state; the slow path below says what is wrong)
        if not max_bond_strain(np.asarray(pos, dtype=np.float64), self.model.beads) <= run.max_bond_strain:
            if not np.all(np.isfinite(pos)):
                bad = int(self.model.filament_index[np.where(~np.isfinite(pos).all(axis=1))[0][0]])
                raise BlowUpError("nan", "positions are NaN or infinite" + oseen, self.time, bad)
            strain = kernels.bond_strains(pos, self.model.beads)
            k, i = np.unravel_index(np.argmax(strain), strain.shape)
            raise BlowUpError(
                "bond_strain",
                f"bond {i}–{i + 1} strained by {strain[k, i]:.3g} > run.max_bond_strain = {run.max_bond_strain:g}" + oseen,
                self.time,
                int(k),
            )
        # (no pair of beads can be closer than the gap between their filaments' bounding boxes)
        if (self.model.n_filaments > 1 and run.min_distance > 0
                and kernels.cross_filament_gap(pos, self.model.beads) <= run.min_distance):
            fi = self.model.filament_index
            hit = kernels.closest_cross_pair(pos, fi, run.min_distance)
            if hit is not None:
                a, b, d = hit
                raise BlowUpError(
                    "overlap",
                    f"beads {a} and {b} of filaments {fi[a]} and {fi[b]} are {d:.3g} b apart "
                    f"(< run.min_distance = {run.min_distance:g})",
                    self.time,
                    int(fi[a]),
                )

    # ------------------------------------------------------------------ state access
    def set_field(self, B: float) -> None:
        """Change the field strength B in the live context (the only mutable physics)."""
        self.dynamics.set_field(B)
        self._velocity_cache = None
        self._frame = None

    def velocities(self) -> np.ndarray:
        """Deterministic bead velocities H·F at the current positions, (n, 3) float64."""
        if self._velocity_cache is None or self._velocity_cache[0] != (self.currentStep, self.time):
            try:
                v = self.dynamics.velocity(self.positions)
            except BlowUpError as exc:  # non-finite forces or velocities at the current state
                if math.isfinite(exc.time):
                    raise
                raise BlowUpError(exc.cause, blowup_message(exc), self.time, exc.filament) from None
            self._velocity_cache = ((self.currentStep, self.time), v)
        return self._velocity_cache[1]

    def com_positions(self) -> np.ndarray:
        """Centre of mass (bead centroid) of every filament, (n_filaments, 3)."""
        return self._centroids(self.positions)

    def com_velocities(self) -> np.ndarray:
        """Centre-of-mass velocity of every filament from H·F, (n_filaments, 3)."""
        return self._centroids(self.velocities())

    def _centroids(self, x: np.ndarray) -> np.ndarray:
        """Mean over each filament's beads of ``x`` (n, 3): ``.mean(axis=1)`` of the (filaments, beads, 3)
        view as NumPy computes it (``np.add.reduce``, then the division by the count), without its wrapper."""
        m = self.model
        return np.add.reduce(x.reshape(m.n_filaments, m.beads, 3), axis=1) / m.beads

    def _sync_context(self) -> None:
        self.context.setPositions(self.positions)
        self.context.setTime(self.time)

    # ------------------------------------------------------------------ reporters
    def _describe(self, r):
        d = r.describeNextReport(self)
        if isinstance(d, dict):
            return d["steps"], d
        steps = d[0]
        inc = [name for name, flag in zip(("positions", "velocities", "forces", "energy"), d[1:5]) if flag]
        return steps, {"steps": steps, "include": inc}

    def _report_step(self, r, desc) -> None:
        self._sync_context()
        inc = set(desc.get("include", ()))
        if "velocities" in inc:
            self.context.setVelocities(self.velocities())
        state = self.context.getState(
            getPositions="positions" in inc,
            getVelocities="velocities" in inc,
            getForces="forces" in inc,
            getEnergy="energy" in inc,
        )
        r.report(self, state)

    def _time_reporters(self):
        return [r for r in self.reporters if getattr(r, "time_interval", None)]

    def _step_reporters(self):
        return [r for r in self.reporters if not getattr(r, "time_interval", None)]

    def report_now(self) -> None:
        """Call every time-triggered reporter at the current state."""
        for r in self._time_reporters():
            r.report(self, None)
            self._next_time_report[id(r)] = self.time + r.time_interval

    def _schedule(self) -> None:
        for r in self._step_reporters():
            if id(r) not in self._next_step_report:
                steps, desc = self._describe(r)
                self._next_step_report[id(r)] = (self.currentStep + steps, desc)
        for r in self._time_reporters():
            if id(r) not in self._next_time_report:
                k = math.floor(self.time / r.time_interval + _TIME_EPS) + 1
                self._next_time_report[id(r)] = k * r.time_interval

    # ------------------------------------------------------------------ stepping
    def _one_step(self, dt_limit: float) -> None:
        if getattr(self.integrator, "stochastic", False):  # noise inside its linear solve
            new, h = self.integrator.advance(self.dynamics, self.positions, self.time, dt_limit, noise=self.noise)
        else:
            new, h = self.integrator.advance(self.dynamics, self.positions, self.time, dt_limit)
            if self.noise.active:
                new = new + self.noise.increment(self.dynamics, self.positions, h, self.time)
        self.positions = new
        self.time += h
        self.currentStep += 1
        self._velocity_cache = None
        self._frame = None
        self.check_state()

    def _guarded_step(self, dt_limit: float) -> None:
        """One step; on a blow-up, name the time and the filament if the raiser could not."""
        good = self.last_good = self.capture_state()
        try:
            self._one_step(dt_limit)
        except BlowUpError as exc:
            if exc.filament is not None and math.isfinite(exc.time):
                raise
            time = exc.time if math.isfinite(exc.time) else good["time"]
            filament = exc.filament if exc.filament is not None else self._blame(exc.cause)
            raise BlowUpError(exc.cause, blowup_message(exc), time, filament) from None

    def _blame(self, cause: str):
        """The filament most likely responsible for a blow-up raised without one, or None.

        ``mobility_indefinite``: the filament carrying most of the eigenvector of
        the smallest mobility eigenvalue.  Otherwise (``dt_min``, ``nan``): the
        filament with the largest explicit (Euler–Heun) local error estimate
        |v(r + h v) − v(r)| h/2 at the last good state.
        """
        good = self.last_good
        if good is None or self.model.n_filaments == 1:
            return 0
        pos = good["positions"]
        nf, N = self.model.n_filaments, self.model.beads
        try:
            if cause == "mobility_indefinite":
                w, v = np.linalg.eigh(self.dynamics.mobility_matrix(pos))
                weight = (v[:, 0] ** 2).reshape(nf, N * 3).sum(axis=1)
            else:
                h = float(good["integrator"].get("dt", 1e-3))
                v0 = self.dynamics.velocity(pos)
                v1 = self.dynamics.velocity(pos + h * v0)
                e = (0.5 * h * (v1 - v0)).reshape(nf, N * 3)
                weight = np.where(np.isfinite(e).all(axis=1), np.sqrt(np.mean(e * e, axis=1)), np.inf)
            return int(np.argmax(weight))
        except Exception:  # the diagnosis must never hide the blow-up itself
            return None

    # ------------------------------------------------------------------ checkpoint state
    def capture_state(self) -> dict:
        """Everything the trajectory depends on, plus the frames each reporter wrote.

        Keys: positions (copy, float64), time, step, integrator (``get_state()``),
        integrator_name, rng (bit-generator state), field, next_time_report and
        next_step_report (by reporter key), frames (by reporter key).
        """
        keys = {id(r): reporter_key(i, r) for i, r in enumerate(self.reporters)}
        return {
            "positions": np.array(self.positions, dtype=np.float64, copy=True),
            "time": self.time,
            "step": self.currentStep,
            "integrator": dict(self.integrator.get_state()),
            "integrator_name": getattr(self.integrator, "name", type(self.integrator).__name__),
            "rng": self.noise.get_state(),
            "field": float(self.dynamics.B),
            "next_time_report": {keys[i]: t for i, t in self._next_time_report.items() if i in keys},
            "next_step_report": {keys[i]: d[0] for i, d in self._next_step_report.items() if i in keys},
            "frames": {keys[id(r)]: int(r.n_frames) for r in self.reporters if hasattr(r, "n_frames")},
        }

    def restore_state(self, state: dict, integrator: bool = True) -> None:
        """Continue from ``capture_state()`` output (reporters must already be attached).

        ``integrator=False`` keeps the integrator's own settings and trial step
        (used when the integrator settings changed on resume); only its counters
        are restored.
        """
        pos = np.asarray(state["positions"], dtype=np.float64)
        if pos.shape != self.positions.shape:
            raise ValueError(f"checkpoint positions have shape {pos.shape}, the model {self.positions.shape}")
        self.positions = pos.copy()
        self.time = float(state["time"])
        self.currentStep = int(state["step"])
        ist = dict(state["integrator"])
        if integrator:
            self.integrator.set_state(ist)
        else:
            self.integrator.n_accepted = int(ist.get("n_accepted", 0))
            self.integrator.n_rejected = int(ist.get("n_rejected", 0))
        self.noise.set_state(state["rng"])
        if float(state.get("field", self.dynamics.B)) != self.dynamics.B:
            self.set_field(float(state["field"]))
        self._velocity_cache = None
        self._frame = None
        self._next_time_report = {}
        self._next_step_report = {}
        nt, ns = state.get("next_time_report", {}), state.get("next_step_report", {})
        for i, r in enumerate(self.reporters):
            key = reporter_key(i, r)
            if getattr(r, "time_interval", None):
                if key in nt:
                    self._next_time_report[id(r)] = float(nt[key])
            elif key in ns:
                self._next_step_report[id(r)] = (int(ns[key]), self._describe(r)[1])
        self._sync_context()

    def _after_step(self) -> None:
        for r in self._step_reporters():
            due, desc = self._next_step_report[id(r)]
            if self.currentStep >= due:
                self._report_step(r, desc)
                steps, desc = self._describe(r)
                self._next_step_report[id(r)] = (self.currentStep + steps, desc)
        for r in self._time_reporters():
            while self.time >= self._next_time_report[id(r)] - _TIME_EPS * r.time_interval:
                t_r = self._next_time_report[id(r)]
                if self.dense_output and t_r < self.time - _TIME_EPS * max(1.0, t_r):
                    self._report_interpolated(r, t_r)
                else:
                    r.report(self, None)
                    t_r = self.time
                k = round(t_r / r.time_interval) + 1
                self._next_time_report[id(r)] = k * r.time_interval
        if self.checkpointer is not None:
            self.checkpointer.after_step(self)
        if self.stop_requested:
            raise StopRequested(self.stop_requested, self.time)

    def _report_interpolated(self, r, t_r: float) -> None:
        """Call a time-triggered reporter at t_r inside the step just taken, with the
        integrator's dense output there; the state of the step is restored afterwards.
        Reporters due at the same t_r share the interpolated positions and their H·F
        (:attr:`_frame`, dropped at the next step)."""
        pos, t, cache = self.positions, self.time, self._velocity_cache
        key = (self.currentStep, t_r)
        if self._frame is None or self._frame[0] != key:
            theta = 1.0 - (t - t_r) / self.integrator.last_dt
            self._frame = (key, self.integrator.interpolate(self.dynamics, theta), None)
        try:
            self.positions = self._frame[1]
            self.time = t_r
            self._velocity_cache = self._frame[2]
            r.report(self, None)
        finally:
            self._frame = (key, self._frame[1], self._velocity_cache)
            self.positions, self.time, self._velocity_cache = pos, t, cache

    def step(self, steps: int) -> None:
        """Take ``steps`` integrator steps (of adaptive length for Rosenbrock)."""
        self._schedule()
        for _ in range(int(steps)):
            self._guarded_step(math.inf if self.dense_output else self._dt_limit(math.inf))
            self._after_step()

    def _dt_limit(self, t_end: float) -> float:
        limit = t_end - self.time
        for t in self._next_time_report.values():
            limit = min(limit, t - self.time)
        return limit

    def run_until(self, t_end: float, progress: Callable[[float], None] | None = None) -> None:
        """Advance to simulated time ``t_end``, hitting every report time exactly.

        ``progress`` is an optional callable ``progress(time)`` called after each step.
        """
        self._schedule()
        while self.time < t_end - _TIME_EPS * max(1.0, abs(t_end)):
            limit = t_end - self.time if self.dense_output else self._dt_limit(t_end)
            self._guarded_step(limit)
            if abs(self.time - t_end) < _TIME_EPS * max(1.0, abs(t_end)):
                self.time = t_end
            for r in self._time_reporters():
                t_r = self._next_time_report[id(r)]
                if abs(self.time - t_r) < _TIME_EPS * max(1.0, t_r):
                    self.time = t_r
            self._after_step()
            if progress is not None:
                progress(self.time)

    def run(self, duration: float, progress: Callable[[float], None] | None = None) -> None:
        """Advance the simulated time by ``duration``."""
        self.run_until(self.time + duration, progress)


def blowup_message(exc: BlowUpError) -> str:
    """The message of a :class:`BlowUpError` without its cause prefix and time suffix."""
    text = str(exc)
    prefix = f"{exc.cause}: "
    if text.startswith(prefix):
        text = text[len(prefix):]
    cut = text.rfind(" (t = ")
    return text[:cut] if cut >= 0 else text
