"""The thresholds B₁*, B₂* of one filament under each reading of the paper's model.

The project's thresholds (B₁* ≈ 2170, B₂* ≈ 3240 at N = 31) are both ≈ 1.8× the paper's
(≈ 1200, ≈ 1800) while their ratio matches, so a global factor in B or in the
hydrodynamic coupling is the first suspect.  A :class:`Reading` is one variant of the
model (number of beads at fixed L, bead radius, Oseen or RPY, bond stiffness, bending
form) or of the definition of B (L = (N − 1) b or N b); :func:`b1_star` and
:func:`b2_star` locate the thresholds of a reading by root finding:

* **B₁*** — the root of σ(B), the largest real part of the out-of-plane Jacobian block
  at the stationary planar shape (:func:`openmm_sedim.experiments.stability.out_of_plane_spectrum`);
* **B₂*** — the root of the W indicator, the largest centre curvature −z''(0)·L along the
  deterministic planar transient from straight
  (:func:`openmm_sedim.experiments.single_filament.transient_point`).

Both are located by :func:`find_threshold`: a geometric bracket search from a guess,
then Brent's method (:func:`scipy.optimize.brentq`) to a stated relative tolerance in B —
a root, not an interpolation between grid points.

**B is computed in the project's convention** (B = N f L²/κ with L = (N − 1) b).  The
reading ``length = "N"`` (L = N b in the definition of B) describes the same physical
filament with a different number, so its thresholds are the project's times
(N/(N − 1))² exactly (:meth:`Reading.B_factor`); no run is needed for it.

All B here are dimensionless; rates in 1/time (γ₀b³/κ)⁻¹.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from openmm_sedim.config.params import Mobility
from openmm_sedim.experiments import stability
from openmm_sedim.experiments.single_filament import transient_point

__all__ = ["Reading", "BASELINE", "Root", "find_threshold", "PlanarBranch", "sigma", "b1_star", "b2_star",
           "hypothesis_readings"]

LENGTHS = ("N-1", "N")


@dataclass(frozen=True)
class Reading:
    """One reading of the paper's model.

    Attributes
    ----------
    name : str  label used in tables
    beads : int  N (L = (N − 1) b in the model; b is the unit of length)
    mobility : {"rpy", "oseen"}
    radius : float  hydrodynamic bead radius a [b] (``hydrodynamics.radius``)
    bond_stiffness : float  k_b [κ/b³]
    bending_form : {"harmonic", "cosine"}  (``model.bending_form``)
    length : {"N-1", "N"}  the L used in B = N f L²/κ
    """

    name: str = "baseline"
    beads: int = 31
    mobility: Mobility = "rpy"
    radius: float = 0.5
    bond_stiffness: float = 100.0
    bending_form: str = "harmonic"
    length: str = "N-1"

    def __post_init__(self):
        if self.length not in LENGTHS:
            raise ValueError(f"length must be one of {', '.join(LENGTHS)}, got {self.length!r}")

    def overrides(self) -> dict:
        """The config keys of this reading beyond those of ``single_filament_config``."""
        return {"hydrodynamics": {"radius": float(self.radius)}, "model": {"bending_form": self.bending_form}}

    def B_factor(self) -> float:
        """This reading's B per unit of the project's B: (N/(N − 1))² for L = N b, else 1."""
        N = self.beads
        return (N / (N - 1.0)) ** 2 if self.length == "N" else 1.0

    def settings(self) -> dict:
        """Plain dict of the fields (for tables and JSON)."""
        return asdict(self)


#: The project's model (docs/conventions.md): N = 31, RPY with a = b/2, k_b = 100, eq. 2 bending.
BASELINE = Reading()


@dataclass(frozen=True)
class Root:
    """A threshold located by :func:`find_threshold`.

    Attributes
    ----------
    value : float  the root [B]
    bracket : (float, float)  final bracket (f < 0 at the lower end, f ≥ 0 at the upper) [B]
    rtol : float  the relative tolerance asked for (|bracket| ≤ rtol·value at the end)
    evaluations : tuple of (B, f(B)), in the order they were computed
    """

    value: float
    bracket: tuple
    rtol: float
    evaluations: tuple = field(repr=False)


def find_threshold(f, guess: float, rtol: float = 1e-3, step: float = 1.3, max_steps: int = 12,
                   lo_limit: float = 1.0, log=None) -> Root:
    """Root of a function that changes sign from < 0 (below) to ≥ 0 (above) near ``guess``.

    Bracket search: f(guess), then geometric steps of ``step`` up (if f < 0) or down
    (if f ≥ 0) until the sign changes (at most ``max_steps``, never below ``lo_limit``);
    then Brent's method on the bracket to ``xtol = rtol·guess``, so the root is known
    to ± rtol relative.  Raises RuntimeError when no sign change is found.  ``log``:
    optional callable(str) told every evaluation.
    """
    from scipy.optimize import brentq

    if not (guess > 0 and step > 1 and rtol > 0):
        raise ValueError("find_threshold: needs guess > 0, step > 1 and rtol > 0")
    evals = []
    memo: dict[float, float] = {}

    def g(B):
        B = float(B)
        if B in memo:  # brentq evaluates the bracket ends again
            return memo[B]
        v = memo[B] = float(f(B))
        if not math.isfinite(v):
            raise RuntimeError(f"find_threshold: f({B:g}) = {v!r}")
        evals.append((float(B), v))
        if log is not None:
            log(f"f({B:.6g}) = {v:.6g}")
        return v

    B0, f0 = float(guess), g(guess)
    lo = hi = None
    B, fB = B0, f0
    for _ in range(int(max_steps)):  # bracket search
        Bn = B * step if f0 < 0 else B / step
        if Bn < lo_limit:
            break
        fn = g(Bn)
        if (fn < 0) != (fB < 0):
            lo, hi = (B, Bn) if f0 < 0 else (Bn, B)
            break
        B, fB = Bn, fn
    if lo is None:
        raise RuntimeError(f"find_threshold: no sign change from B = {guess:g} in {max_steps} steps of ×{step:g} "
                           f"(evaluations: {evals})")
    xtol = rtol * float(guess)
    root = brentq(g, lo, hi, xtol=xtol)
    below = [b for b, v in evals if v < 0 and b <= root]
    above = [b for b, v in evals if v >= 0 and b >= root]
    br = (max(below) if below else lo, min(above) if above else hi)
    return Root(float(root), br, float(rtol), tuple(evals))


class PlanarBranch:
    """σ(B) of one reading along its planar branch, warm-started.

    The first stationary shape comes from time stepping and Newton
    (:func:`openmm_sedim.experiments.stability.relax_planar` with ``newton=True``, ~16 s at
    N = 31) unless a ``seed`` shape is given (positions (N, 3), e.g. another reading's shape at a
    nearby B); every later B starts Newton (:func:`~openmm_sedim.experiments.stability.planar_newton`)
    from the shape of the nearest B computed so far (in log B), falling back to time
    stepping if Newton fails.  ``shapes`` maps B to the stationary positions.
    """

    def __init__(self, reading: Reading = BASELINE, seed=None):
        self.reading = reading
        self.seed = seed
        self.shapes: dict[float, np.ndarray] = {}

    def start(self, B: float):
        if self.shapes:
            near = min(self.shapes, key=lambda b: abs(math.log(b / B)))
            return self.shapes[near]
        return self.seed

    def spectrum(self, B: float):
        r = self.reading
        kw: dict = dict(beads=r.beads, mobility=r.mobility, bond_stiffness=r.bond_stiffness, overrides=r.overrides())
        start = self.start(B)
        try:
            s = stability.out_of_plane_spectrum(B, start=start, newton=True, **kw)
        except RuntimeError:
            if start is None:
                raise
            s = stability.out_of_plane_spectrum(B, newton=True, **kw)
        assert s.positions is not None  # out_of_plane_spectrum always returns its shape
        self.shapes[float(B)] = s.positions
        return s

    def sigma(self, B: float) -> float:
        """σ(B): largest real part of the out-of-plane spectrum of the planar shape [1/time]."""
        return self.spectrum(B).sigma


def sigma(B: float, reading: Reading = BASELINE) -> float:
    """σ(B) of a reading from a fresh relaxation (see :class:`PlanarBranch` for repeated B) [1/time]."""
    return PlanarBranch(reading).sigma(B)


def w_indicator(B: float, reading: Reading = BASELINE, T: float = 1500.0, frames: int = 300) -> float:
    """The W indicator max −z''(0)·L of the planar transient of a reading (> 0: a W forms)."""
    return transient_point(B, T=T, frames=frames, beads=reading.beads, mobility=reading.mobility,
                           overrides=_with_bonds(reading)).w_max


def _with_bonds(reading: Reading) -> dict:
    o = reading.overrides()
    o["model"]["bond_stiffness"] = float(reading.bond_stiffness)
    return o


def b1_star(reading: Reading = BASELINE, guess: float = 2200.0, rtol: float = 1e-3, log=None,
            branch: PlanarBranch | None = None) -> Root:
    """B₁* of a reading, in the project's B (multiply by ``reading.B_factor()`` for its own).

    ``branch``: a :class:`PlanarBranch` of this reading to evaluate σ on (keeps its shapes,
    e.g. seeded with another reading's shape); a fresh one by default.
    """
    branch = PlanarBranch(reading) if branch is None else branch
    return find_threshold(branch.sigma, guess, rtol, log=log)


def b2_star(reading: Reading = BASELINE, guess: float = 3240.0, rtol: float = 1e-3, T: float = 1500.0,
            frames: int = 300, log=None) -> Root:
    """B₂* of a reading (root of the W indicator), in the project's B."""
    return find_threshold(lambda B: w_indicator(B, reading, T, frames), guess, rtol, log=log)


def hypothesis_readings(quick: bool = False) -> list:
    """The readings of hypothesis 1 of the reproduction (issue 12), baseline first.

    Full: L = N b; a/b = 0.3, 0.4, 0.75, 1; Oseen with a = 0.4 b, 0.45 b (the straight
    31-bead Oseen chain is positive definite from a ≤ 0.45 b) and the paper's a = b/2 (its
    indefinite mode is axial, in the plane; the out-of-plane y block that decides B₁* is
    positive definite, and the planar shape is found by Newton, not by time stepping);
    N = 21, 41, 61; k_b = 1, 10; the cosine bending form.  ``quick``: L = N b, a = 0.3 b,
    cosine.
    """
    R = Reading
    full = [
        BASELINE,
        R("L = N b", length="N"),
        R("a = 0.3 b", radius=0.3), R("a = 0.4 b", radius=0.4), R("a = 0.75 b", radius=0.75), R("a = b", radius=1.0),
        R("Oseen, a = 0.4 b", mobility="oseen", radius=0.4), R("Oseen, a = 0.45 b", mobility="oseen", radius=0.45),
        R("Oseen, a = b/2 (eq. 6)", mobility="oseen", radius=0.5),
        R("N = 21", beads=21), R("N = 41", beads=41), R("N = 61", beads=61),
        R("k_b = 1", bond_stiffness=1.0), R("k_b = 10", bond_stiffness=10.0),
        R("cosine bending", bending_form="cosine"),
    ]
    if quick:
        keep = {"baseline", "L = N b", "a = 0.3 b", "cosine bending"}
        return [r for r in full if r.name in keep]
    return full
