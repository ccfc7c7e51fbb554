"""Trajectory observables of sedimenting filaments: pure functions of arrays.

Conventions: lengths in b, times in γ₀b³/κ, velocities in κ/(γ₀b²); the field
points along −z and the filaments start along x.  Arrays of bead positions are
laid out filament by filament (bead ``k·N + i`` is bead i of filament k), as in
:mod:`openmm_sedim.model.modes`.  No function modifies its inputs.

Shapes use ``T`` frames, ``F`` filaments, ``N`` beads per filament, ``M`` modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from openmm_sedim.analysis.arrays import _as_array, _split_filaments, _time
from openmm_sedim.analysis import timeseries as ts
from openmm_sedim.analysis.timeseries import _linfit


# ----------------------------------------------------------------------------- centre of mass
def com_positions(positions, beads_per_filament: int) -> np.ndarray:
    """Centre of mass of each filament (all beads equal), shape (..., F, 3) float64 [b].

    ``positions``: (..., n_beads, 3) [b], e.g. (T, n_beads, 3).
    """
    return _split_filaments(positions, beads_per_filament).mean(axis=-2)


def com_velocities_fd(time, com) -> np.ndarray:
    """COM velocity by finite differences in time, shape (T, F, 3) float64 [κ/(γ₀b²)].

    Second-order central differences inside, first-order one-sided at the ends
    (:func:`numpy.gradient`, non-uniform spacing allowed).  ``time``: (T,), T ≥ 2;
    ``com``: (T, F, 3).
    """
    com = _as_array(com, "com", ndim=(3,), last=3)
    t = _time(time, com.shape[0])
    if len(t) < 2:
        raise ValueError("time: finite differences need at least 2 frames")
    return np.gradient(com, t, axis=0, edge_order=1)


def com_velocities_from_beads(velocities, beads_per_filament: int) -> np.ndarray:
    """COM velocity from stored bead velocities, shape (..., F, 3) [κ/(γ₀b²)]."""
    return _split_filaments(velocities, beads_per_filament, "velocities").mean(axis=-2)


def horizontal_drift(vcom):
    """Sideways (horizontal) drift of each filament.

    Parameters
    ----------
    vcom : array_like, shape (..., F, 3) [κ/(γ₀b²)]

    Returns
    -------
    speed : ndarray (..., F)
        |v_xy|, the horizontal COM speed.
    direction : ndarray (..., F)
        atan2(v_y, v_x) [rad] in (−π, π] (0 along +x).
    """
    v = _as_array(vcom, "vcom", last=3)
    return np.hypot(v[..., 0], v[..., 1]), np.arctan2(v[..., 1], v[..., 0])


# ----------------------------------------------------------------------------- helix
@dataclass(frozen=True)
class HelixFit:
    """Least-squares helix x = x_c + R cos(ωt + φ), y = y_c + R sin(ωt + φ), z = z₀ + v_z t.

    Attributes (σ = one standard error from the fit covariance, s²·(JᵀJ)⁻¹ with
    s² the residual variance; propagated linearly for derived quantities)
    ----------
    radius, radius_err : float [b]
    pitch, pitch_err : float [b]
        Vertical distance per turn, 2π|v_z|/|ω|.
    omega, omega_err : float [1/time]
        Signed angular frequency of the horizontal motion (> 0 counter-clockwise seen from +z).
    alpha, alpha_err : float [rad]
        Helix angle as read from the paper (α ≈ 4π/9 "defined by the ratio of pitch
        and radius"): α = atan(pitch / (2πR)), the angle between the path and the
        horizontal plane (π/2 for a straight vertical fall).  The complementary angle
        to the z axis is ``alpha_axis = π/2 − α = atan(2πR / pitch)``.
    vz, vz_err : float [κ/(γ₀b²)]
        Vertical COM velocity.
    centre : tuple (x_c, y_c) [b]
    turns : float
        Number of turns covered by the fitted data, |ω|Δt/2π (fits below ~0.5 turns are poor).
    rms_residual : float [b]
        RMS horizontal residual.
    """

    radius: float
    radius_err: float
    pitch: float
    pitch_err: float
    omega: float
    omega_err: float
    alpha: float
    alpha_err: float
    vz: float
    vz_err: float
    centre: tuple[float, float]
    turns: float
    rms_residual: float

    @property
    def alpha_axis(self) -> float:
        """Angle between the path and the z axis, atan(2πR/pitch) [rad]."""
        return 0.5 * math.pi - self.alpha


def fit_helix(time, path) -> HelixFit:
    """Fit a helix with vertical axis to a COM path.

    Parameters
    ----------
    time : array_like (T,) [γ₀b³/κ], T ≥ 6, strictly increasing.
    path : array_like (T, 3) [b]

    Method: an algebraic (Kåsa) circle fit of the xy points and a linear fit of the
    unwrapped polar angle give the starting point of a nonlinear least-squares fit
    (:func:`scipy.optimize.least_squares`) of the 5 horizontal parameters; v_z is a
    separate linear fit of z(t).  Errors from the fit covariance (see :class:`HelixFit`).
    """
    p = _as_array(path, "path", ndim=(2,), last=3)
    t = _time(time, p.shape[0])
    if len(t) < 6:
        raise ValueError(f"path: a helix fit needs at least 6 points, got {len(t)}")
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    # Kåsa circle fit: x² + y² = 2 a x + 2 b y + c.
    A = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    (a, b, c), *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    R0 = math.sqrt(max(c + a * a + b * b, 0.0))
    ang = np.unwrap(np.arctan2(y - b, x - a))
    w0, ph0, _ = _linfit(t, ang)
    t0 = t[0]

    def resid(q):
        xc, yc, R, w, ph = q
        th = w * (t - t0) + ph
        return np.concatenate([xc + R * np.cos(th) - x, yc + R * np.sin(th) - y])

    q0 = np.array([a, b, R0, float(w0), float(ph0 + w0 * t0)])
    sol = optimize.least_squares(resid, q0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    xc, yc, R, w, ph = sol.x
    if R < 0:
        R = -R
    m, k = 2 * len(t), 5
    s2 = float(np.sum(sol.fun**2)) / (m - k)
    J = sol.jac
    try:
        cov = np.linalg.inv(J.T @ J) * s2
        err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        err = np.full(5, np.nan)
    sR, sw = float(err[2]), float(err[3])
    vz, _, svz = _linfit(t, z)
    vz, svz = float(vz), float(svz)
    aw = abs(w)
    pitch = 2 * math.pi * abs(vz) / aw if aw > 0 else math.inf
    spitch = pitch * math.hypot(svz / vz if vz else 0.0, sw / aw if aw else 0.0)
    ratio = abs(vz) / (aw * R) if aw * R > 0 else math.inf  # = pitch/(2πR)
    alpha = math.atan(ratio)
    rel = math.sqrt((svz / vz if vz else 0.0) ** 2 + (sw / aw if aw else 0.0) ** 2 + (sR / R if R else 0.0) ** 2)
    salpha = ratio / (1 + ratio * ratio) * rel if math.isfinite(ratio) else 0.0
    return HelixFit(
        radius=float(R), radius_err=sR, pitch=float(pitch), pitch_err=float(spitch),
        omega=float(w), omega_err=sw, alpha=float(alpha), alpha_err=float(salpha),
        vz=vz, vz_err=svz, centre=(float(xc), float(yc)),
        turns=float(aw * (t[-1] - t[0]) / (2 * math.pi)),
        rms_residual=float(math.sqrt(np.mean(sol.fun**2) * 2)),
    )


#: Largest relative difference between a helix fit's |ω| and the χ₂,⊥ rotation rate for the
#: fit to be accepted (:func:`accepted_helix`): the COM of a rotating shape circles at the
#: shape's rotation rate, so a fit at another rate has found a wrong minimum or an irregular path.
HELIX_OMEGA_RTOL = 0.2


def accepted_helix(time, path, omega: float, rtol: float = HELIX_OMEGA_RTOL) -> tuple[HelixFit | None, str]:
    """The helix of a rotating shape's COM path, or None with the reason why not.

    The one acceptance rule for helix fits (``analyze`` and the B sweep): a fit is
    attempted when ω (the χ₂,⊥ rotation rate over the same frames) is finite, the
    frames cover at least half a turn (|ω|·Δt ≥ π) and there are at least 6 of them;
    it is accepted when its own |ω| agrees with |ω| within ``rtol`` (relative).

    Parameters
    ----------
    time : array_like (T,) [γ₀b³/κ], the frames to fit (e.g. the stationary part)
    path : array_like (T, 3) [b], the COM path over those frames
    omega : float [1/time], the χ₂,⊥ rotation rate (:func:`rotation_frequency`)
    rtol : float, relative tolerance of the ω agreement

    Returns
    -------
    (HelixFit, "") when accepted; (None, "") when no fit was attempted (no rotation,
    too few frames or turns); (None, reason) when the fit failed or was rejected.
    """
    t = np.asarray(time, dtype=np.float64)
    w = float(omega)
    if not math.isfinite(w) or len(t) < 6 or abs(w) * (t[-1] - t[0]) < math.pi:
        return None, ""
    try:
        fit = fit_helix(t, path)
    except ValueError as exc:  # includes numpy's LinAlgError and a degenerate path
        return None, f"fit failed: {exc}"
    if abs(abs(fit.omega) - abs(w)) <= rtol * abs(w):
        return fit, ""
    return None, (f"rejected: its omega {fit.omega:.3g} disagrees with the chi2perp rotation {w:.3g} "
                  f"(path not a clean helix)")


def combine_helix_fits(fits) -> HelixFit:
    """One helix from the accepted fits of independent runs (noise seeds) of the same state.

    Each quantity is the mean over the runs; its error combines in quadrature the
    seed-to-seed standard error s/√n (s the sample standard deviation, n ≥ 2) and the
    fit errors of the mean √(Σσ_k²)/n, so it is never below either.  The sense of
    rotation is random (mirror symmetry), so ``omega`` is the mean |ω| (≥ 0).  ``centre``
    is NaN (the runs drift apart), ``turns`` the fewest of the runs, ``rms_residual``
    the largest.  One fit is returned unchanged.

    Parameters
    ----------
    fits : sequence of HelixFit, at least one
    """
    fits = tuple(fits)
    if not fits:
        raise ValueError("fits: need at least one helix fit to combine")
    if len(fits) == 1:
        return fits[0]
    n = len(fits)

    def mean_err(vals, errs):
        v = np.asarray(vals, dtype=np.float64)
        e = np.asarray(errs, dtype=np.float64)
        return float(v.mean()), float(math.sqrt(v.var(ddof=1) / n + float(np.sum(e * e)) / (n * n)))

    R, sR = mean_err([f.radius for f in fits], [f.radius_err for f in fits])
    P, sP = mean_err([f.pitch for f in fits], [f.pitch_err for f in fits])
    w, sw = mean_err([abs(f.omega) for f in fits], [f.omega_err for f in fits])
    a, sa = mean_err([f.alpha for f in fits], [f.alpha_err for f in fits])
    vz, svz = mean_err([f.vz for f in fits], [f.vz_err for f in fits])
    return HelixFit(
        radius=R, radius_err=sR, pitch=P, pitch_err=sP, omega=w, omega_err=sw, alpha=a, alpha_err=sa,
        vz=vz, vz_err=svz, centre=(math.nan, math.nan), turns=float(min(f.turns for f in fits)),
        rms_residual=float(max(f.rms_residual for f in fits)),
    )


# ----------------------------------------------------------------------------- stationarity
def default_windows(frames: int) -> tuple:
    """The default ``windows`` of :func:`shape_stationary_start`: ((max(5, T // 10), 2),)."""
    return ((max(5, int(frames) // 10), 2),)


def shape_stationary_start(chi, noise_floor: float = 0.0, windows=None, rtol: float = ts.STATIONARY_RTOL):
    """First frame from which one filament's shape is stationary, or None.

    The one stationarity test of a filament (``analyze`` and the B sweep): χ₂,z, χ₄,z and
    |χ₂,⊥| pass :func:`openmm_sedim.analysis.timeseries.stationary_start` (running means
    within rtol·|m| + atol of the last window's, then no drift between the two halves),
    with atol = rtol·(largest |χ₂,z|, |χ₄,z|, |χ₂,⊥| of the run) for all three and, for |χ₂,⊥|,
    2 a_D more (a_D = ``noise_floor``, the r.m.s. amplitude the noise gives a mode).  For
    each (window, min_windows) of ``windows`` in turn the first that succeeds is used:
    a long window lets a state that oscillates (the flipping cycle above B₂*, period
    ~2000) count as statistically stationary.

    Parameters
    ----------
    chi : array_like (T, M ≥ 5, 3), mode amplitudes of one filament [b^(3/2)]
    noise_floor : float ≥ 0 [b^(3/2)]
    windows : sequence of (int, int), frames and least number of windows; default
        :func:`default_windows` (T)
    rtol : float, default :data:`openmm_sedim.analysis.timeseries.STATIONARY_RTOL`

    Returns
    -------
    int or None
    """
    c = _as_array(chi, "chi", ndim=(3,), last=3)
    T = c.shape[0]
    if c.shape[1] < 5:
        raise ValueError(f"chi: needs modes 0 … 4, got {c.shape[1]}")
    if T < 2:
        return None
    amps = np.stack([c[:, 2, 2], c[:, 4, 2], np.hypot(c[:, 2, 0], c[:, 2, 1])], axis=1)
    scale = float(np.max(np.abs(amps)))
    base = rtol * scale + 1e-12
    atol = np.array([base, base, base + 2.0 * float(noise_floor)])
    for w, mw in (default_windows(T) if windows is None else windows):
        s = ts.stationary_start(amps, window=max(2, int(w)), rtol=rtol, atol=atol, min_windows=int(mw))
        if s is not None:
            return s
    return None


# ----------------------------------------------------------------------------- settling plane
def settling_plane_axis(chi0) -> np.ndarray:
    """Horizontal unit vector e_∥ of each filament's settling plane, shape (F, 3).

    The settling plane is spanned by the field (z) and the initial filament axis,
    taken as the direction of χ₁ in frame 0 projected on xy.  ``chi0``: (F, M, 3),
    the mode amplitudes of frame 0 (M ≥ 2).  A filament whose χ₁ has no horizontal
    part (vertical start) gets e_∥ = e_x.  The sign is fixed so that e_∥ points along
    the initial χ₁ (i.e. from the first to the last bead).
    """
    c = _as_array(chi0, "chi0", ndim=(3,), last=3)
    if c.shape[1] < 2:
        raise ValueError("chi0: needs at least modes 0 and 1")
    h = c[:, 1, :].copy()
    h[:, 2] = 0.0
    norm = np.linalg.norm(h, axis=1)
    scale = np.max(np.abs(c[:, 1, :]), axis=1)
    bad = norm <= 1e-12 * np.maximum(scale, 1e-300)
    e = np.where(bad[:, None], np.array([1.0, 0.0, 0.0]), h / np.where(bad, 1.0, norm)[:, None])
    return e


def plane_components(chi, e_par):
    """Split mode amplitudes into settling-plane and out-of-plane parts.

    Parameters
    ----------
    chi : array_like (..., F, M, 3) [b^(3/2)]
    e_par : array_like (F, 3)
        Horizontal in-plane unit vectors from :func:`settling_plane_axis`.

    Returns
    -------
    in_plane_h : ndarray (..., F, M)
        χₙ · e_∥, the horizontal component in the settling plane.
    in_plane_z : ndarray (..., F, M)
        χₙ,z (also in the plane).
    out_of_plane : ndarray (..., F, M)
        χₙ · e_⊥ with e_⊥ = e_z × e_∥, normal to the settling plane.
    """
    c = _as_array(chi, "chi", last=3)
    e = _as_array(e_par, "e_par", ndim=(2,), last=3)
    if c.ndim < 3 or c.shape[-3] != e.shape[0]:
        raise ValueError(f"e_par: needs one vector per filament ({c.shape[-3:-2]}), got {e.shape}")
    e_perp = np.cross(np.array([0.0, 0.0, 1.0]), e)
    return (
        np.einsum("...fmc,fc->...fm", c, e),
        c[..., 2].copy(),
        np.einsum("...fmc,fc->...fm", c, e_perp),
    )


# ----------------------------------------------------------------------------- rotation
def rotation_frequency(time, chi, n: int = 2, start: int = 0):
    """Rotation frequency ω about z from the unwrapped phase of χ_{n,⊥} = χ_{n,x} + iχ_{n,y}.

    Parameters
    ----------
    time : (T,) [γ₀b³/κ]
    chi : (T, F, M, 3) mode amplitudes.
    n : int
        Mode (2 for χ_{2,⊥}, 1 for the axis direction χ₁).
    start : int
        First frame used (e.g. the stationary start).

    Returns
    -------
    omega : ndarray (F,) [1/time]
        Slope of a least-squares line through the unwrapped phase (> 0 counter-clockwise).
    omega_err : ndarray (F,)
        Standard error of the slope (residual based; NaN with < 3 frames).

    The phase is meaningless where |χ_{n,⊥}| is at noise level; then ω is noise.
    """
    c = _as_array(chi, "chi", ndim=(4,), last=3)
    t = _time(time, c.shape[0])
    if not 0 <= n < c.shape[2]:
        raise ValueError(f"n: mode index must be in [0, {c.shape[2]}), got {n!r}")
    if not 0 <= start <= len(t) - 2:
        raise ValueError(f"start: need at least 2 frames after start, got start={start} of {len(t)}")
    phase = np.unwrap(np.arctan2(c[start:, :, n, 1], c[start:, :, n, 0]), axis=0)
    k, _, se = _linfit(t[start:], phase)
    return k, se
