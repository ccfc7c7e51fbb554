"""The thresholds B₁*, B₂* of one filament under each reading of the paper's model.

The project's thresholds (B₁* = 2185.87, B₂* ≈ 3240 at N = 31) are both ≈ 1.8× the paper's
(≈ 1200, ≈ 1800) while their ratio matches, so a global factor in B or in the
hydrodynamic coupling is the first suspect.  A :class:`Reading` is one variant of the
model (number of beads at fixed L, bead radius, Oseen or RPY, bond stiffness, bending
form) or of the definition of B (L = (N − 1) b or N b); :func:`b1_star` and
:func:`b2_star` locate the thresholds of a reading by root finding:

* **B₁*** — the root of σ(B), the largest real part of the out-of-plane Jacobian block
  at the stationary planar shape (:class:`PlanarBranch`: the planar relative equilibrium of
  :mod:`openmm_sedim.experiments.relative_equilibria`, spectrum by
  :func:`openmm_sedim.experiments.stability.out_of_plane_eigenvalues`);
* **B₂*** — the root of the W indicator, the largest centre curvature −z''(0)·L along the
  deterministic planar transient from straight
  (:func:`openmm_sedim.experiments.single_filament.transient_point`).

Both are located by :func:`openmm_sedim.experiments.roots.find_threshold`: a geometric bracket search from a guess,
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
from dataclasses import asdict, dataclass

import numpy as np

from openmm_sedim.config.params import Mobility
from openmm_sedim.experiments import stability
from openmm_sedim.experiments.relative_equilibria import RelativeEquilibrium, RelativeEquilibriumProblem
from openmm_sedim.experiments.roots import Root, find_threshold
from openmm_sedim.experiments.single_filament import transient_point
from openmm_sedim.model.modes import mode_amplitudes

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


class PlanarBranch:
    """σ(B) of one reading along its planar branch (the planar, mirror-symmetric relative equilibria).

    Each stationary planar shape is solved for directly by
    :meth:`~openmm_sedim.experiments.relative_equilibria.RelativeEquilibriumProblem.planar`
    (symmetric-subspace Newton, marching in B): the first one from the straight chain at
    B = 1 (N = 31 to B ≈ 2200 in ~2 s of CPU, N = 101 in ~80 s), or from ``seed`` (positions
    (N, 3) of a planar shape at a nearby B, e.g. another reading's) when given; every later
    B from the state of the nearest B computed so far (in log B).  σ is the largest real
    part of the out-of-plane spectrum of that shape
    (:func:`openmm_sedim.experiments.stability.out_of_plane_eigenvalues`).
    ``states`` maps B to the :class:`~openmm_sedim.experiments.relative_equilibria.RelativeEquilibrium`,
    ``shapes`` B to its positions.
    """

    def __init__(self, reading: Reading = BASELINE, seed=None):
        r = reading
        self.reading = reading
        self.seed = None if seed is None else np.asarray(seed, dtype=np.float64)
        self.problem = RelativeEquilibriumProblem(r.beads, r.mobility, r.bond_stiffness, overrides=r.overrides())
        self.states: dict[float, RelativeEquilibrium] = {}

    @property
    def shapes(self) -> dict:
        return {B: s.positions for B, s in self.states.items()}

    def state(self, B: float) -> RelativeEquilibrium:
        """The planar relative equilibrium at B (cached)."""
        B = float(B)
        if B in self.states:
            return self.states[B]
        P = self.problem
        if self.states:
            near = min(self.states, key=lambda b: abs(math.log(b / B)))
            re = P.planar(B, start=self.states[near])
        elif self.seed is not None:
            try:
                re = P.planar(B, start=RelativeEquilibrium(B, self.seed, P.velocity(self.seed, B).mean(axis=0), 0.0,
                                                           math.nan, 0))
            except RuntimeError:
                re = P.planar(B)
        else:
            re = P.planar(B)
        self.states[B] = re
        return re

    def spectrum(self, B: float) -> stability.OutOfPlaneSpectrum:
        """Out-of-plane spectrum of the planar shape at B."""
        re = self.state(B)
        dyn = self.problem.dynamics
        dyn.set_field(float(B))
        lam, resid = stability.out_of_plane_eigenvalues(dyn, re.positions)
        chi2z = float(mode_amplitudes(re.positions, len(re.positions))[0, 2, 2])
        return stability.OutOfPlaneSpectrum(float(B), lam, float(lam[0].real), resid, chi2z, re.positions)

    def sigma(self, B: float) -> float:
        """σ(B): largest real part of the out-of-plane spectrum of the planar shape [1/time]."""
        return self.spectrum(B).sigma


def sigma(B: float, reading: Reading = BASELINE) -> float:
    """σ(B) of a reading from a fresh planar branch (see :class:`PlanarBranch` for repeated B) [1/time]."""
    return PlanarBranch(reading).sigma(B)


def w_indicator(B: float, reading: Reading = BASELINE, T: float = 1500.0, frames: int = 300) -> float:
    """The W indicator max −z''(0)·L of the planar transient of a reading (> 0: a W forms)."""
    return transient_point(B, T=T, frames=frames, beads=reading.beads, mobility=reading.mobility,
                           overrides=_with_bonds(reading)).w_max


def _with_bonds(reading: Reading) -> dict:
    o = reading.overrides()
    o["model"]["bond_stiffness"] = float(reading.bond_stiffness)
    return o


def b1_star(reading: Reading = BASELINE, guess: float = 2200.0, rtol: float = 1e-6, log=None,
            branch: PlanarBranch | None = None, bracket: tuple | None = None) -> Root:
    """B₁* of a reading: the root of σ(B) to ± ``rtol`` relative, in the project's B
    (multiply by ``reading.B_factor()`` for its own).

    The one B₁* of the package: :func:`~openmm_sedim.experiments.roots.find_threshold`
    (bracket search from ``guess`` in steps of ×1.3, or the given ``bracket``, then Brent)
    on :meth:`PlanarBranch.sigma`.  ``branch``: a :class:`PlanarBranch` of this reading to
    evaluate σ on (keeps its shapes, e.g. seeded with another reading's shape); a fresh one
    by default.  Baseline (N = 31): 2185.8686 (``python -c "from openmm_sedim.experiments.readings
    import b1_star; print(b1_star())"``), the planar → drifting pitchfork of ``openmm-sedim bifurcation``.
    """
    branch = PlanarBranch(reading) if branch is None else branch
    return find_threshold(branch.sigma, guess, rtol, log=log, bracket=bracket)


def b2_star(reading: Reading = BASELINE, guess: float = 3240.0, rtol: float = 1e-3, T: float = 1500.0,
            frames: int = 300, log=None, bracket: tuple | None = None) -> Root:
    """B₂* of a reading: the root of the W indicator (:func:`w_indicator`, the transient to ``T``
    sampled at ``frames`` times) to ± ``rtol`` relative, in the project's B (bracket search from
    ``guess`` or the given ``bracket``, then Brent: :func:`~openmm_sedim.experiments.roots.find_threshold`)."""
    return find_threshold(lambda B: w_indicator(B, reading, T, frames), guess, rtol, log=log, bracket=bracket)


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
