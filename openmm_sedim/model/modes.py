"""Free–free beam eigenfunctions and the mode amplitudes χₙ of a bead chain.

Conventions (``docs/conventions.md``):

* Arc length s ∈ [−L/2, L/2] with L = (N − 1) b; bead i sits at
  s_i = (i − (N − 1)/2) b.
* φ₀ = 1/√L (translation), φ₁ = √(12/L³) s (rotation) and, for n ≥ 2, the
  free–free beam eigenfunctions with the exact roots ζₙL of cos x cosh x = 1
  (4.7300407, 7.8532046, 10.9956078, 14.1371655, 17.2787597 for n = 2…6; the
  paper's (2n − 1)π/2 is the asymptote):

  - even n: φₙ(s) = [cosh ζs / cosh(ζL/2) + cos ζs / cos(ζL/2)] / √L,
  - odd n:  φₙ(s) = [sinh ζs / sinh(ζL/2) + sin ζs / sin(ζL/2)] / √L.

  The factor 1/√L is the *analytic* normalisation: for these functions the
  bracket has mean square exactly 1 over [−L/2, L/2] (a property of the free–free
  roots), so ∫ φₙ² ds = 1.  ``tests/test_modes.py`` checks it by quadrature.
* χₙ = ∫ r(s) φₙ(s) ds, discretised with the trapezoid rule on the bead grid
  (weights w_i = b, b/2 at the two end beads); each φₙ is sampled at the beads
  and rescaled so that Σ w_i φₙ(s_i)² = 1; r is taken relative to the
  filament's weighted centroid for n ≥ 1 (n = 0 uses absolute positions).
  The sampled functions are orthogonal on the grid only to ~1–2 % (modes 2 and 4
  overlap by 0.0115 at N = 31) — a property of the definition, not an error.

All functions are pure: inputs are never modified.  Lengths are in b.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.optimize import brentq


__all__ = [
    "FREE_FREE_ROOTS",
    "free_free_root",
    "eigenfunction",
    "trapezoid_weights",
    "beam_modes",
    "mode_amplitudes",
    "chi_perp",
]


@functools.lru_cache(maxsize=None)
def free_free_root(n: int) -> float:
    """ζₙL, the (n − 1)-th positive root of cos x cosh x = 1, for mode n ≥ 2 [dimensionless].

    Solved with :func:`scipy.optimize.brentq` on f(x) = cos x − 1/cosh x (the
    same roots, without overflow) in a bracket of ±0.3 around the asymptote
    (2n − 1)π/2, where |f| ≥ sin 0.3 − 1/cosh 4.4 > 0 with opposite signs.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n: free-free roots exist for integer n >= 2, got {n!r}")
    x0 = (2 * int(n) - 1) * math.pi / 2.0
    f = lambda x: math.cos(x) - 1.0 / math.cosh(x)  # noqa: E731
    return float(brentq(f, x0 - 0.3, x0 + 0.3, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))


#: ζₙL for n = 2…6, indexed by n − 2: (4.7300407, 7.8532046, 10.9956078, 14.1371655, 17.2787597).
FREE_FREE_ROOTS: tuple[float, ...] = tuple(free_free_root(n) for n in range(2, 7))


def _cosh_ratio(k: np.ndarray | float, s: np.ndarray, half: float) -> np.ndarray:
    """cosh(k s)/cosh(k h) without overflow, |s| ≤ h."""
    a = np.abs(s)
    return np.exp(k * (a - half)) * (1.0 + np.exp(-2.0 * k * a)) / (1.0 + np.exp(-2.0 * k * half))


def _sinh_ratio(k: np.ndarray | float, s: np.ndarray, half: float) -> np.ndarray:
    """sinh(k s)/sinh(k h) without overflow, |s| ≤ h, h > 0."""
    a = np.abs(s)
    return np.sign(s) * np.exp(k * (a - half)) * (1.0 - np.exp(-2.0 * k * a)) / (1.0 - np.exp(-2.0 * k * half))


def _check_length(L: float, name: str = "L") -> float:
    L = float(L)
    if not np.isfinite(L) or L <= 0.0:
        raise ValueError(f"{name}: contour length must be finite and > 0, got {L!r}")
    return L


def eigenfunction(n: int, s: np.ndarray, L: float) -> np.ndarray:
    """Continuum normalised eigenfunction φₙ(s) on s ∈ [−L/2, L/2].

    Parameters
    ----------
    n : int
        Mode index ≥ 0 (0 translation, 1 rotation, ≥ 2 free–free beam bending).
    s : array_like, any shape
        Arc length [b], measured from the filament's midpoint.  Values outside
        [−L/2, L/2] are not allowed.
    L : float
        Contour length [b].

    Returns
    -------
    ndarray, same shape as ``s``, float64 [b^(−1/2)]
        φₙ(s), with ∫ φₙ² ds = 1 (analytic normalisation, see module docstring).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"n: mode index must be an integer >= 0, got {n!r}")
    L = _check_length(L)
    s = np.asarray(s, dtype=np.float64)
    half = 0.5 * L
    if np.any(np.abs(s) > half * (1.0 + 1e-12)):
        raise ValueError(f"s: arc length must lie in [-L/2, L/2] = [{-half}, {half}]")
    if n == 0:
        return np.full(s.shape, 1.0 / math.sqrt(L))
    if n == 1:
        return math.sqrt(12.0 / L**3) * s
    k = free_free_root(int(n)) / L
    if n % 2 == 0:
        phi = _cosh_ratio(k, s, half) + np.cos(k * s) / math.cos(k * half)
    else:
        phi = _sinh_ratio(k, s, half) + np.sin(k * s) / math.sin(k * half)
    return phi / math.sqrt(L)


def _check_beads(beads, name: str = "beads") -> int:
    if isinstance(beads, bool) or not isinstance(beads, (int, np.integer)) or beads < 2:
        raise ValueError(f"{name}: a filament needs an integer number of beads >= 2, got {beads!r}")
    return int(beads)


def _check_b(b: float) -> float:
    b = float(b)
    if not np.isfinite(b) or b <= 0.0:
        raise ValueError(f"b: bond length must be finite and > 0, got {b!r}")
    return b


def trapezoid_weights(beads: int, b: float = 1.0) -> np.ndarray:
    """Trapezoid weights on the bead grid, shape (beads,) float64 [b].

    w_i = b, and b/2 at the two end beads; Σ w_i = L = (N − 1) b.
    """
    beads = _check_beads(beads)
    b = _check_b(b)
    w = np.full(beads, b)
    w[0] = w[-1] = 0.5 * b
    return w


def bead_arclength(beads: int, b: float = 1.0) -> np.ndarray:
    """Arc length of each bead s_i = (i − (N − 1)/2) b, shape (beads,) float64 [b]."""
    beads = _check_beads(beads)
    b = _check_b(b)
    return (np.arange(beads) - 0.5 * (beads - 1)) * b


@functools.lru_cache(maxsize=64)
def _beam_modes_cached(beads: int, n_modes: int, b: float) -> np.ndarray:
    s = bead_arclength(beads, b)
    w = trapezoid_weights(beads, b)
    L = (beads - 1) * b
    phi = np.stack([eigenfunction(n, s, L) for n in range(n_modes)])  # loop over modes only
    norm = np.sqrt(np.einsum("i,ni->n", w, phi * phi))
    phi = phi / norm[:, None]
    phi.setflags(write=False)
    return phi


def beam_modes(beads: int, n_modes: int = 7, b: float = 1.0) -> np.ndarray:
    """Sampled, grid-normalised mode functions, shape (n_modes, beads) float64 [b^(−1/2)].

    Row n is φₙ sampled at s_i = (i − (N − 1)/2) b and rescaled so that
    Σ_i w_i φₙ(s_i)² = 1 with the trapezoid weights of :func:`trapezoid_weights`.
    A fresh writable copy is returned.
    """
    beads = _check_beads(beads)
    b = _check_b(b)
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ValueError(f"n_modes: number of modes must be an integer >= 1, got {n_modes!r}")
    return _beam_modes_cached(beads, int(n_modes), b).copy()


def mode_amplitudes(positions: np.ndarray, beads_per_filament: int, n_modes: int = 7, b: float = 1.0) -> np.ndarray:
    """Mode amplitudes χₙ of every filament (and frame).

    Parameters
    ----------
    positions : array_like, shape (n_beads, 3) or (n_frames, n_beads, 3) [b]
        Bead positions, filament by filament (n_beads = n_filaments · N).
        Not modified.
    beads_per_filament : int
        N, beads of each filament.
    n_modes : int
        Number of modes n = 0 … n_modes − 1 (default 7).
    b : float
        Bond length [b] used for the grid s_i and the weights.

    Returns
    -------
    ndarray, float64 [b^(3/2)]
        Shape (n_filaments, n_modes, 3) or (n_frames, n_filaments, n_modes, 3):
        χₙ = Σ_i w_i r_i φₙ(s_i), with r taken relative to the filament's weighted
        centroid Σ w_i r_i / Σ w_i for n ≥ 1; χ₀ uses absolute positions
        (χ₀ = √L · centroid).
    """
    N = _check_beads(beads_per_filament, "beads_per_filament")
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim not in (2, 3) or pos.shape[-1] != 3:
        raise ValueError(f"positions: expected shape (n_beads, 3) or (n_frames, n_beads, 3), got {pos.shape}")
    n_beads = pos.shape[-2]
    if n_beads == 0 or n_beads % N != 0:
        raise ValueError(f"beads_per_filament: {n_beads} beads are not a whole number of filaments of {N} beads")
    phi = beam_modes(N, n_modes, b)  # (M, N)
    w = trapezoid_weights(N, b)  # (N,)
    r = pos.reshape(pos.shape[:-2] + (n_beads // N, N, 3))  # view, read only use
    centroid = np.einsum("i,...ic->...c", w, r) / w.sum()  # (..., F, 3)
    wphi = w[None, :] * phi  # (M, N)
    raw = np.einsum("ni,...ic->...nc", wphi, r)  # (..., F, M, 3)
    # Subtracting the centroid for n >= 1: Σ w φ (r − c) = Σ w φ r − c Σ w φ.
    corr = wphi.sum(axis=1)  # (M,)
    corr[0] = 0.0
    chi = raw - corr[:, None] * centroid[..., None, :]
    return chi


def chi_perp(chi: np.ndarray, n: int = 2) -> np.ndarray:
    """Complex horizontal amplitude χ_{n,⊥} = χ_{n,x} + i χ_{n,y}.

    Parameters
    ----------
    chi : array_like, shape (..., n_modes, 3)
        Mode amplitudes from :func:`mode_amplitudes`.
    n : int
        Mode index (default 2).

    Returns
    -------
    ndarray, shape (...), complex128 [b^(3/2)]
    """
    chi = np.asarray(chi)
    if chi.ndim < 2 or chi.shape[-1] != 3:
        raise ValueError(f"chi: expected shape (..., n_modes, 3), got {chi.shape}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n < chi.shape[-2]:
        raise ValueError(f"n: mode index must be in [0, {chi.shape[-2]}), got {n!r}")
    return chi[..., n, 0].astype(np.float64) + 1j * chi[..., n, 1].astype(np.float64)
