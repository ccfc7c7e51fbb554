"""Imposed filament shapes built from the beam modes.

A filament of N beads (contour length L = (N − 1) b) is placed on the curve

    r(s) = s e_x + χ₂,z φ₂(s) e_z + χ₄,z φ₄(s) e_z,    s_i = (i − (N − 1)/2) b,

with φₙ the *sampled, grid-normalised* eigenfunctions of ``docs/conventions.md``
(:func:`openmm_sedim.model.modes.beam_modes`), then rotated by ``rotation_deg`` about the z
axis through its bead centroid and translated so that its bead centroid (the plain
mean of the bead positions, i.e. the centre of mass of equal beads) is ``center``.

Note that the beads keep the arc-length spacing of the x coordinate only: a bent
shape has bonds slightly longer than b (relative strain ~ (χ φₙ')²/2).  That is why
the frozen-shape experiments use the bending force of the shape alone, never the
bond force (see :mod:`openmm_sedim.engine.rigid`).

All functions are pure; lengths are in b, mode amplitudes in b^(3/2).
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.model.modes import beam_modes

__all__ = ["imposed_shape", "stacked_pair"]


def _finite(value, key: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{key}: must be finite, got {value!r}")
    return v


def _vector3(value, key: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: must be three real numbers [x, y, z], got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{key}: must be three finite numbers [x, y, z], got {value!r}")
    return v


def imposed_shape(
    beads: int,
    chi2z: float = 0.0,
    chi4z: float = 0.0,
    center=(0.0, 0.0, 0.0),
    rotation_deg: float = 0.0,
    b: float = 1.0,
) -> np.ndarray:
    """Bead positions of a filament with imposed mode amplitudes χ₂,z and χ₄,z.

    Parameters
    ----------
    beads : int
        Number of beads N ≥ 3 (a bendable filament).
    chi2z, chi4z : float
        Imposed amplitudes of modes 2 (V shape) and 4 (W shape) along z [b^(3/2)].
        A positive χ₂,z (φ₂ > 0 at the ends) bends the ends up: a V opening towards +z.
    center : sequence of 3 floats
        Bead centroid (plain mean of the bead positions) of the result [b].
    rotation_deg : float
        Rotation about the z axis through the centroid [degrees], applied before
        the translation (x → x cos θ − … , the usual right-handed sense).
    b : float
        Bead spacing along the arc-length coordinate [b].

    Returns
    -------
    ndarray, shape (beads, 3), float64 [b]
    """
    if isinstance(beads, bool) or not isinstance(beads, (int, np.integer)) or beads < 3:
        raise ValueError(f"beads: an imposed shape needs an integer number of beads >= 3, got {beads!r}")
    chi2z = _finite(chi2z, "chi2z")
    chi4z = _finite(chi4z, "chi4z")
    theta = math.radians(_finite(rotation_deg, "rotation"))
    b = _finite(b, "b")
    if b <= 0.0:
        raise ValueError(f"b: bond length must be > 0, got {b!r}")
    c = _vector3(center, "center")
    beads = int(beads)
    phi = beam_modes(beads, n_modes=5, b=b)  # (5, N)
    s = (np.arange(beads) - 0.5 * (beads - 1)) * b
    r = np.zeros((beads, 3))
    r[:, 0] = s
    r[:, 2] = chi2z * phi[2] + chi4z * phi[4]
    r -= r.mean(axis=0)
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    rot = np.array([[cos_t, -sin_t, 0.0], [sin_t, cos_t, 0.0], [0.0, 0.0, 1.0]])
    return r @ rot.T + c


def stacked_pair(
    beads: int,
    d: float,
    chi2z: float = 0.0,
    chi4z: float = 0.0,
    rotation_deg: float = 0.0,
    b: float = 1.0,
) -> np.ndarray:
    """Two identical imposed shapes, the second a distance ``d`` above the first along z.

    Parameters
    ----------
    beads, chi2z, chi4z, rotation_deg, b
        As in :func:`imposed_shape` (the same for both filaments).
    d : float
        Centroid separation along +z [b], > 0.  Filament 0 (beads 0 … N−1) is the
        lower one with centroid at −d/2 ẑ, filament 1 the upper one at +d/2 ẑ.

    Returns
    -------
    ndarray, shape (2·beads, 3), float64 [b]
    """
    d = _finite(d, "d")
    if d <= 0.0:
        raise ValueError(f"d: separation must be > 0, got {d!r}")
    lower = imposed_shape(beads, chi2z, chi4z, (0.0, 0.0, -0.5 * d), rotation_deg, b)
    upper = imposed_shape(beads, chi2z, chi4z, (0.0, 0.0, 0.5 * d), rotation_deg, b)
    return np.concatenate([lower, upper])
