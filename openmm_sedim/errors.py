"""Project exceptions.

Every error a user can cause by input is a :class:`ConfigError` that names the
offending key and the allowed range; the CLI turns it into exit code 2.  A run
that becomes unphysical raises :class:`BlowUpError` (exit code 3).
"""

from __future__ import annotations


class SedimError(Exception):
    """Base class of all openmm_sedim errors."""


class ConfigError(SedimError, ValueError):
    """Invalid configuration or argument.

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
        Simulated time [γ₀b³/κ] of the last good state.
    filament : int or None
        Index of the filament where the problem was detected, if any.
    """

    def __init__(self, cause: str, message: str, time: float, filament: int | None = None):
        self.cause = cause
        self.time = time
        self.filament = filament
        where = "" if filament is None else f", filament {filament}"
        super().__init__(f"{cause}: {message} (t = {time:.6g}{where})")
