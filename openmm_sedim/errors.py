"""Project exceptions.

::

    SedimError                      root: ``except SedimError`` catches every error of this package
    ├── ConfigError (ValueError)    bad user input: a config key, a CLI argument (exit code 2)
    ├── BlowUpError                 a run left the physical regime (exit code 3, last good state saved)
    ├── CheckpointError (ValueError) a checkpoint file is missing, unreadable or not ours
    └── MobilityError               a mobility operator is unusable (not positive definite)

Who raises what:

* the configuration layer (:mod:`openmm_sedim.config.params`) and the app layer
  (:mod:`openmm_sedim.app`) raise :class:`ConfigError`, naming the offending key
  or argument and the allowed range, *before* any kernel sees the value;
* pure kernels (``hydro``, ``model.modes``/``shapes``/``initial``, the
  observables in ``analysis``, ``theory``, ``engine.rigid``) raise plain
  ``ValueError``/``TypeError`` whose message starts with the argument's name;
* the engine raises :class:`BlowUpError` when the state, the forces or the
  velocities become unphysical (non-finite, a bond over-strained, an overlap,
  an indefinite mobility, a step below ``integrator.dt_min``).
"""

from __future__ import annotations


class SedimError(Exception):
    """Base class of all openmm_sedim errors."""


class ConfigError(SedimError, ValueError):
    """Invalid user input: a configuration key or a command-line argument.

    Parameters
    ----------
    key : str
        Dotted name of the offending key, e.g. ``"model.beads"`` or ``"--out"``.
    message : str
        What is wrong and what is allowed.
    """

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(f"{key}: {message}")


class CheckpointError(SedimError, ValueError):
    """A checkpoint file is missing, unreadable or does not fit the run."""


class MobilityError(SedimError):
    """A mobility tensor is unusable (e.g. not positive definite where it must be)."""


class BlowUpError(SedimError):
    """The simulation left the physical regime.

    Attributes
    ----------
    cause : str
        Short machine-readable cause (``"nan"``, ``"bond_strain"``, ``"overlap"``,
        ``"mobility_indefinite"``, ``"dt_min"``).
    time : float
        Simulated time [γ₀b³/κ] of the state where the problem was found: the
        start of the step that could not be taken (non-finite forces, ``dt_min``),
        or the end of the step whose result is unphysical (NaN positions, bond
        strain, overlap).  A raiser that does not know the time (the equation of
        motion) passes ``nan``; the driver fills it in.
    filament : int or None
        Index of the filament where the problem was detected, if any.
    saved, checkpoint : str or None
        Set by :func:`openmm_sedim.app.runner.run_job` once the last good state is
        saved: where it is and how to continue (``saved``), the file (``checkpoint``).
    """

    saved: str | None = None
    checkpoint: str | None = None

    def __init__(self, cause: str, message: str, time: float, filament: int | None = None):
        self.cause = cause
        self.time = time
        self.filament = filament
        where = "" if filament is None else f", filament {filament}"
        super().__init__(f"{cause}: {message} (t = {time:.6g}{where})")
