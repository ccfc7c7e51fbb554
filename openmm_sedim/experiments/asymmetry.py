"""Which of two stacked filaments bends more, and why (the paper: the upper one; Llopis
et al. 2007: the lower one).

:func:`asymmetry_map` gives Δ(d, B) = (A_upper − A_lower)/(L/2) of co-planar pairs at their
quasi-stationary state (:func:`openmm_sedim.experiments.pairs.pair_point`; Δ > 0: the upper
filament is more bent).  :func:`bending_drive` is the mechanism: at a state of the pair it
splits the bending rate dχ₂,z/dt of each filament into the part driven by its own forces
(H_kk F_k) and the part driven by the flow of the other filament (H_kj F_j), the latter
further into the other's field force (its sedimentation Stokeslets) and its internal
(bond + bending) forces.  In a quasi-stationary pair the two parts cancel; the filament
with the larger cross drive is held more bent.

The bending rate of a filament is the time derivative of its χ₂,z as defined by
:func:`openmm_sedim.model.modes.mode_amplitudes`: dχ₂,z/dt = Σ_i w_i φ₂(s_i)(v_{i,z} − v̄_z),
trapezoid weights w_i, the sampled grid-normalised φ₂ and the weighted mean v̄_z (a
vertical translation does not bend).  Units: χ in b^(3/2), rates b^(3/2) per γ₀b³/κ.
"""

from __future__ import annotations

import numpy as np

from openmm_sedim.experiments.pairs import pair_point
from openmm_sedim.hydro.tensors import mobility_matrix
from openmm_sedim.model import kernels
from openmm_sedim.model.modes import beam_modes, trapezoid_weights
from openmm_sedim.units import contour_length

__all__ = ["DRIVE_KEYS", "ASYMMETRY_COLUMNS", "bending_drive", "pair_asymmetry_point", "asymmetry_map"]

#: Keys of :func:`bending_drive` ("upper"/"lower" × self / cross / cross_field / cross_internal).
DRIVE_KEYS = tuple(f"{w}_{p}" for w in ("upper", "lower") for p in ("self", "cross", "cross_field", "cross_internal"))


def _phi2_rate(vel: np.ndarray, beads: int) -> float:
    """dχ₂,z/dt of one filament from its bead velocities (the time derivative of
    :func:`~openmm_sedim.model.modes.mode_amplitudes`: weighted centroid velocity removed)."""
    w = trapezoid_weights(beads)
    phi2 = beam_modes(beads, 3)[2]
    vz = vel[:, 2] - np.sum(w * vel[:, 2]) / np.sum(w)
    return float(np.sum(w * phi2 * vz))


def bending_drive(positions, beads: int, B: float, k_bond: float = 100.0, kappa: float = 1.0,
                  mobility: str = "rpy", radius: float = 0.5, bending_form: str = "harmonic") -> dict:
    """Bending rates of the two filaments of a pair split by the origin of the flow.

    ``positions``: (2N, 3), filament 0 the upper one, filament 1 the lower one [b].
    Returns a dict with the keys :data:`DRIVE_KEYS` [b^(3/2)/time]: ``*_self`` from the
    filament's own forces, ``*_cross`` from the other's, which is ``*_cross_field`` (its
    field force) + ``*_cross_internal`` (its bond and bending forces).
    """
    pos = np.asarray(positions, dtype=np.float64)
    N = int(beads)
    if pos.shape != (2 * N, 3):
        raise ValueError(f"positions must have shape (2*{N}, 3), got {pos.shape}")
    L = contour_length(N)
    F_field = kernels.field_forces(2 * N, B, kappa / (N * L * L))
    F_int = kernels.bond_forces(pos, N, k_bond) + kernels.bending_forces(pos, N, kappa, form=bending_form)
    H = mobility_matrix(pos, mobility, radius).reshape(2 * N, 3, 2 * N, 3)
    sl = (slice(0, N), slice(N, 2 * N))
    out = {}
    for k, name in ((0, "upper"), (1, "lower")):
        j = 1 - k
        Hkk = H[sl[k], :, sl[k], :].reshape(3 * N, 3 * N)
        Hkj = H[sl[k], :, sl[j], :].reshape(3 * N, 3 * N)
        rate = lambda v: _phi2_rate(v.reshape(N, 3), N)  # noqa: E731
        out[f"{name}_self"] = rate(Hkk @ (F_field + F_int)[sl[k]].reshape(-1))
        out[f"{name}_cross_field"] = rate(Hkj @ F_field[sl[j]].reshape(-1))
        out[f"{name}_cross_internal"] = rate(Hkj @ F_int[sl[j]].reshape(-1))
        out[f"{name}_cross"] = out[f"{name}_cross_field"] + out[f"{name}_cross_internal"]
    return out


#: Keys of :func:`pair_asymmetry_point` rows (then the :data:`DRIVE_KEYS`).
ASYMMETRY_COLUMNS = ("B", "d0_over_L", "d_over_L", "dv", "dv_sem", "asym", "chi2z_upper", "chi2z_lower", "quasi_static")


def pair_asymmetry_point(B: float, d0_over_L: float, beads: int = 31, **point_kw) -> dict:
    """One co-planar pair (:func:`pair_point` from d₀ = d0_over_L·L; ``point_kw``: t_relax,
    t_window, …): its quasi-stationary Δv and Δ and the :func:`bending_drive` at its last frame.

    Returns a dict with the keys :data:`ASYMMETRY_COLUMNS` and :data:`DRIVE_KEYS`.
    """
    L = float(beads - 1)
    p = pair_point(float(B), float(d0_over_L) * L, beads=beads, keep=True, **point_kw)
    assert p.trajectory is not None  # keep=True
    drive = bending_drive(p.trajectory.positions[-1], beads, float(B))
    return {"B": float(B), "d0_over_L": float(d0_over_L), "d_over_L": p.d / L, "dv": p.dv, "dv_sem": p.dv_sem,
            "asym": p.asym, "chi2z_upper": float(p.chi2z[0]), "chi2z_lower": float(p.chi2z[1]),
            "quasi_static": bool(p.quasi_static), **drive}


def asymmetry_map(B_values=(60.0, 195.0, 500.0), d_over_L=(1.5, 2.0, 4.0, 8.0), beads: int = 31, mapper=map,
                  **point_kw) -> list:
    """Δ(d, B) of co-planar pairs and the bending drive: :func:`pair_asymmetry_point` for every
    (B, d₀/L); ``mapper(f, items)`` runs them (builtin ``map``: serially).  Rows in grid order."""
    import functools

    items = [(float(B), float(x)) for B in B_values for x in d_over_L]
    return list(mapper(functools.partial(_asym_item, beads=beads, **point_kw), items))


def _asym_item(item, beads, **point_kw):
    return pair_asymmetry_point(item[0], item[1], beads=beads, **point_kw)
