"""Trajectory observables of sedimenting filaments: pure functions of arrays.

Conventions: lengths in b, times in γ₀b³/κ, velocities in κ/(γ₀b²); the field
points along −z and the filaments start along x.  Arrays of bead positions are
laid out filament by filament (bead ``k·N + i`` is bead i of filament k), as in
:mod:`openmm_sedim.modes`.  No function modifies its inputs.

Shapes use ``T`` frames, ``F`` filaments, ``N`` beads per filament, ``M`` modes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from .errors import ConfigError

__all__ = [
    "com_positions",
    "com_velocities_fd",
    "com_velocities_from_beads",
    "horizontal_drift",
    "HelixFit",
    "fit_helix",
    "settling_plane_axis",
    "plane_components",
    "rotation_frequency",
    "stationary_start",
    "stationary_mean",
    "pairwise_distances",
    "pair_indices",
    "upper_minus_lower_vz",
    "z_extent",
    "bending_asymmetry",
    "plane_normals",
    "plane_angle",
    "bundles",
    "period_autocorr",
    "phase_shifts",
]


# ----------------------------------------------------------------------------- helpers
def _as_array(x, name: str, ndim: tuple[int, ...] | None = None, last: int | None = None) -> np.ndarray:
    """float64 view/copy of ``x``, validated; errors name the argument."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConfigError(key=name, message=f"must be a numeric array ({exc})") from None
    if ndim is not None and a.ndim not in ndim:
        raise ConfigError(key=name, message=f"expected {' or '.join(map(str, ndim))} dimensions, got shape {a.shape}")
    if last is not None and (a.ndim == 0 or a.shape[-1] != last):
        raise ConfigError(key=name, message=f"last axis must have length {last}, got shape {a.shape}")
    return a


def _split_filaments(positions, beads_per_filament: int, name: str = "positions") -> np.ndarray:
    """(..., n_beads, 3) -> (..., F, N, 3) view."""
    pos = _as_array(positions, name, last=3)
    if pos.ndim < 2:
        raise ConfigError(key=name, message=f"expected shape (..., n_beads, 3), got {pos.shape}")
    N = beads_per_filament
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 2:
        raise ConfigError(key="beads_per_filament", message=f"must be an integer >= 2, got {N!r}")
    n = pos.shape[-2]
    if n == 0 or n % N:
        raise ConfigError(key="beads_per_filament", message=f"{n} beads are not a whole number of filaments of {N} beads")
    return pos.reshape(pos.shape[:-2] + (n // N, int(N), 3))


def _time(time, frames: int, name: str = "time") -> np.ndarray:
    t = _as_array(time, name, ndim=(1,))
    if len(t) != frames:
        raise ConfigError(key=name, message=f"has {len(t)} entries but the data has {frames} frames")
    if frames > 1 and not np.all(np.diff(t) > 0):
        raise ConfigError(key=name, message="must be strictly increasing")
    return t


def _linfit(t: np.ndarray, y: np.ndarray):
    """Least-squares y = a + k t along axis 0 for y of shape (T, ...); returns k, a, stderr(k)."""
    T = len(t)
    tm = t.mean()
    dt = t - tm
    sxx = np.dot(dt, dt)
    ym = y.mean(axis=0)
    k = np.tensordot(dt, y - ym, axes=(0, 0)) / sxx
    a = ym - k * tm
    res = y - (a + k * t.reshape((T,) + (1,) * (y.ndim - 1)))
    if T > 2:
        s2 = np.sum(res * res, axis=0) / (T - 2)
        se = np.sqrt(s2 / sxx)
    else:
        se = np.full(np.shape(k), np.nan)
    return k, a, se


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
        raise ConfigError(key="time", message="finite differences need at least 2 frames")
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
        raise ConfigError(key="path", message=f"a helix fit needs at least 6 points, got {len(t)}")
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
        raise ConfigError(key="chi0", message="needs at least modes 0 and 1")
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
        raise ConfigError(key="e_par", message=f"needs one vector per filament ({c.shape[-3:-2]}), got {e.shape}")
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
        raise ConfigError(key="n", message=f"mode index must be in [0, {c.shape[2]}), got {n!r}")
    if not 0 <= start <= len(t) - 2:
        raise ConfigError(key="start", message=f"need at least 2 frames after start, got start={start} of {len(t)}")
    phase = np.unwrap(np.arctan2(c[start:, :, n, 1], c[start:, :, n, 0]), axis=0)
    k, _, se = _linfit(t[start:], phase)
    return k, se


# ----------------------------------------------------------------------------- stationarity
def stationary_start(series, window: int, rtol: float = 0.02, atol: float = 1e-6, min_windows: int = 2):
    """First frame from which a signal is steady, or None.

    The series is steady from frame k when every running mean over ``window``
    frames starting at k' ≥ k lies within ``atol + rtol·|m_end|`` of m_end, the mean
    of the last window, and at least ``min_windows·window`` frames remain.

    Parameters
    ----------
    series : array_like (T,) or (T, K)
        K signals are tested together (the latest start of them is returned).
    window : int ≥ 1, frames.

    Returns
    -------
    int or None
    """
    x = _as_array(series, "series", ndim=(1, 2))
    if x.ndim == 1:
        x = x[:, None]
    T = x.shape[0]
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 1:
        raise ConfigError(key="window", message=f"must be an integer >= 1, got {window!r}")
    if T < min_windows * window:
        return None
    cs = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    run = (cs[window:] - cs[:-window]) / window  # (T - window + 1, K)
    m_end = run[-1]
    ok = np.all(np.abs(run - m_end) <= atol + rtol * np.abs(m_end), axis=1)
    # First k such that ok[k:] all True.
    bad = np.flatnonzero(~ok)
    k = 0 if len(bad) == 0 else int(bad[-1]) + 1
    if T - k < min_windows * window:
        return None
    return k


def stationary_mean(series, start: int = 0, n_blocks: int = 10, confidence: float = 0.66):
    """Mean of a stationary segment with a block-averaging confidence interval.

    The frames ``series[start:]`` are cut into ``n_blocks`` equal consecutive blocks
    (a remainder at the start is dropped); the standard error is the standard
    deviation of the block means / √n_blocks, and the half-width of the interval is
    that error times the Student-t quantile for n_blocks − 1 degrees of freedom at
    the two-sided ``confidence`` (default 0.66, the paper's 66 % interval).

    Parameters
    ----------
    series : (T,) or (T, K)

    Returns
    -------
    mean, half_width, stderr : float or ndarray (K,)
    """
    x = _as_array(series, "series", ndim=(1, 2))
    seg = x[start:]
    if not 2 <= n_blocks:
        raise ConfigError(key="n_blocks", message=f"must be >= 2, got {n_blocks!r}")
    if not 0.0 < confidence < 1.0:
        raise ConfigError(key="confidence", message=f"must be in (0, 1), got {confidence!r}")
    nb = n_blocks if len(seg) >= n_blocks else len(seg)
    if nb < 2:
        m = seg.mean(axis=0) if len(seg) else np.full(x.shape[1:], np.nan)
        nan = np.full(np.shape(m), np.nan)
        return m, nan, nan
    size = len(seg) // nb
    seg = seg[len(seg) - nb * size:]
    blocks = seg.reshape((nb, size) + seg.shape[1:]).mean(axis=1)
    mean = seg.mean(axis=0)
    se = blocks.std(axis=0, ddof=1) / math.sqrt(nb)
    q = stats.t.ppf(0.5 + 0.5 * confidence, nb - 1)
    return mean, q * se, se


# ----------------------------------------------------------------------------- pairs
def pair_indices(n_filaments: int) -> np.ndarray:
    """Pairs (i, j), i < j, shape (P, 2) int, in row-major order (01, 02, …, 12, …)."""
    i, j = np.triu_indices(int(n_filaments), k=1)
    return np.stack([i, j], axis=1)


def pairwise_distances(com) -> np.ndarray:
    """COM distances between all filaments, shape (..., F, F) [b].  ``com``: (..., F, 3)."""
    c = _as_array(com, "com", last=3)
    d = c[..., :, None, :] - c[..., None, :, :]
    return np.sqrt(np.einsum("...k,...k->...", d, d))


def upper_minus_lower_vz(com, vcom, i: int = 0, j: int = 1) -> np.ndarray:
    """Δv = v_upper,z − v_lower,z of filaments i and j, shape (T,) [κ/(γ₀b²)].

    "Upper" is the filament with the larger COM z in each frame.  Sedimentation is
    along −z, so Δv < 0 means the upper filament sinks faster (the gap closes).
    ``com``, ``vcom``: (T, F, 3).
    """
    c = _as_array(com, "com", ndim=(3,), last=3)
    v = _as_array(vcom, "vcom", ndim=(3,), last=3)
    if c.shape != v.shape:
        raise ConfigError(key="vcom", message=f"shape {v.shape} differs from com {c.shape}")
    up_i = c[:, i, 2] >= c[:, j, 2]
    dv = v[:, i, 2] - v[:, j, 2]
    return np.where(up_i, dv, -dv)


def z_extent(positions, beads_per_filament: int) -> np.ndarray:
    """A = max z − min z of each filament, shape (..., F) [b]."""
    r = _split_filaments(positions, beads_per_filament)
    z = r[..., 2]
    return z.max(axis=-1) - z.min(axis=-1)


def bending_asymmetry(positions, beads_per_filament: int, i: int = 0, j: int = 1, b: float = 1.0) -> np.ndarray:
    """Δ = (A_upper − A_lower)/(L/2), A the z-extent, L = (N − 1) b; shape (...,) dimensionless.

    "Upper" = the filament of larger COM z in each frame.  ``positions``: (..., n_beads, 3).
    """
    r = _split_filaments(positions, beads_per_filament)
    z = r[..., 2]
    A = z.max(axis=-1) - z.min(axis=-1)
    zc = z.mean(axis=-1)
    L = (beads_per_filament - 1) * float(b)
    up_i = zc[..., i] >= zc[..., j]
    dA = A[..., i] - A[..., j]
    return np.where(up_i, dA, -dA) / (0.5 * L)


def plane_normals(positions, beads_per_filament: int, straight_tol: float = 1e-3) -> np.ndarray:
    """Unit normal of each filament's principal plane, shape (..., F, 3).

    The normal is the least-variance direction of the centred bead positions (SVD).
    For a nearly straight filament (σ₂/σ₁ < ``straight_tol``, σ the singular values)
    that direction is undefined; the normal is then taken as that of the vertical
    plane through the filament axis, e_axis × e_z (normalised; e_x × e_z's sign
    convention), which is the settling plane of a straight filament.  A vertical
    straight filament keeps the SVD normal.  The sign of a normal is arbitrary.
    """
    r = _split_filaments(positions, beads_per_filament)
    rc = r - r.mean(axis=-2, keepdims=True)
    _, s, vh = np.linalg.svd(rc, full_matrices=False)
    n_svd = vh[..., 2, :]
    axis = vh[..., 0, :]
    n_vert = np.cross(axis, np.array([0.0, 0.0, 1.0]))
    nv = np.linalg.norm(n_vert, axis=-1, keepdims=True)
    straight = (s[..., 1] < straight_tol * s[..., 0])[..., None] & (nv > 1e-6)
    return np.where(straight, n_vert / np.where(nv > 0, nv, 1.0), n_svd)


def plane_angle(positions, beads_per_filament: int, i: int = 0, j: int = 1, straight_tol: float = 1e-3) -> np.ndarray:
    """Angle θ between the principal planes of filaments i and j, shape (...,) [degrees] in [0, 90].

    θ = arccos |n_i · n_j| with the normals of :func:`plane_normals`.  For two planes
    that contain z this is the relative rotation about the field axis.
    """
    n = plane_normals(positions, beads_per_filament, straight_tol)
    c = np.abs(np.einsum("...k,...k->...", n[..., i, :], n[..., j, :]))
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


# ----------------------------------------------------------------------------- n filaments
def bundles(com, threshold: float):
    """Bundles: connected components of filaments whose COMs are closer than ``threshold``.

    Parameters
    ----------
    com : (..., F, 3) [b]
    threshold : float > 0 [b]

    Returns
    -------
    labels : ndarray (..., F) int
        Component label of each filament = smallest filament index in its component.
    n_bundles : ndarray (...) int
        Number of components (1 = all filaments in one bundle).

    Transitive closure by repeated boolean squaring of the adjacency matrix,
    vectorised over frames (⌈log₂ F⌉ matrix products).
    """
    thr = float(threshold)
    if not thr > 0:
        raise ConfigError(key="threshold", message=f"must be > 0, got {threshold!r}")
    d = pairwise_distances(com)
    F = d.shape[-1]
    reach = (d < thr) | np.eye(F, dtype=bool)
    for _ in range(max(1, math.ceil(math.log2(max(F, 2))))):
        reach = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
    labels = np.argmax(reach, axis=-1)
    n_b = np.sum(labels == np.arange(F), axis=-1)
    return labels, n_b


def period_autocorr(time, series, min_corr: float = 0.3, refine: bool = True):
    """Period of each signal from its autocorrelation (FFT), NaN if not periodic.

    Parameters
    ----------
    time : (T,), uniformly spaced (relative deviation < 1e-6).
    series : (T,) or (T, K)
    min_corr : float
        The maximum of the first positive lobe of the normalised autocorrelation
        after its first zero crossing must exceed this value to count as a period.

    refine : bool
        Refine the autocorrelation estimate P₀ by the maximum of a floating-mean
        Lomb–Scargle periodogram (variance explained by a least-squares sinusoid)
        on a fine frequency grid in [0.8, 1.25]/P₀ (the autocorrelation alone is
        biased by a few 0.1 % for records of a few periods).

    Returns
    -------
    period : float or ndarray (K,) [time]
        Lag of that maximum, refined by a parabola through the three points around
        it, then (``refine``) by the periodogram maximum.
    """
    x = _as_array(series, "series", ndim=(1, 2))
    one = x.ndim == 1
    if one:
        x = x[:, None]
    t = _time(time, x.shape[0])
    T = len(t)
    if T < 8:
        raise ConfigError(key="series", message=f"need at least 8 frames, got {T}")
    dt = np.diff(t)
    if np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean():
        raise ConfigError(key="time", message="period detection needs uniformly spaced frames")
    h = dt.mean()
    y = x - x.mean(axis=0)
    nfft = 1 << int(math.ceil(math.log2(2 * T)))
    fy = np.fft.rfft(y, n=nfft, axis=0)
    ac = np.fft.irfft(fy * np.conj(fy), n=nfft, axis=0)[:T]
    ac = ac / (T - np.arange(T))[:, None]  # unbiased
    with np.errstate(invalid="ignore", divide="ignore"):
        ac = ac / ac[0]
    out = np.full(x.shape[1], np.nan)
    usable = T * 3 // 4  # avoid the noisy tail of the unbiased estimate
    for k in range(x.shape[1]):  # loop over signals (filaments), not frames
        a = ac[:usable, k]
        if not np.isfinite(a[0]):
            continue
        neg = np.flatnonzero(a < 0)
        if len(neg) == 0:
            continue
        # The first positive lobe after the first zero crossing holds the period.
        pos = np.flatnonzero(a[neg[0]:] > 0)
        if len(pos) == 0:
            continue
        p0 = neg[0] + pos[0]
        after = np.flatnonzero(a[p0:] < 0)
        p1 = p0 + after[0] if len(after) else usable
        m = p0 + int(np.argmax(a[p0:p1]))
        if a[m] < min_corr or m >= usable - 1 or m <= 0:
            continue
        y0, y1, y2 = a[m - 1], a[m], a[m + 1]
        den = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / den if den != 0 else 0.0
        p_ac = (m + shift) * h
        if refine:
            # Maximise the variance explained by a least-squares sinusoid c + a cos 2πft + b sin 2πft
            # (a floating-mean Lomb–Scargle periodogram) on a fine grid of f around 1/p_ac.
            f = np.linspace(0.8, 1.25, 901) / p_ac
            arg = 2 * np.pi * np.outer(f, t - t[0])
            C, S = np.cos(arg), np.sin(arg)
            C -= C.mean(axis=1, keepdims=True)
            S -= S.mean(axis=1, keepdims=True)
            cc, ss, cs = np.sum(C * C, 1), np.sum(S * S, 1), np.sum(C * S, 1)
            cy, sy = C @ y[:, k], S @ y[:, k]
            pw = (ss * cy * cy - 2 * cs * cy * sy + cc * sy * sy) / (cc * ss - cs * cs)
            j = int(np.argmax(pw))
            if 0 < j < len(f) - 1:
                y0, y1, y2 = pw[j - 1], pw[j], pw[j + 1]
                den = y0 - 2 * y1 + y2
                fj = f[j] + (0.5 * (y0 - y2) / den if den != 0 else 0.0) * (f[1] - f[0])
                p_ac = 1.0 / fj
        out[k] = p_ac
    return float(out[0]) if one else out


def phase_shifts(time, series, period: float) -> np.ndarray:
    """Phase of each signal's fundamental relative to signal 0, shape (K,) [rad] in (−π, π].

    φ_k = arg Σ_t (x_k(t) − x̄_k) e^{−2πi t/period} over the largest whole number of
    periods at the end of the data; returns φ_k − φ₀ wrapped.  Positive = signal k
    leads signal 0.  ``series``: (T, K).
    """
    x = _as_array(series, "series", ndim=(2,))
    t = _time(time, x.shape[0])
    P = float(period)
    if not (np.isfinite(P) and P > 0):
        raise ConfigError(key="period", message=f"must be finite and > 0, got {period!r}")
    span = t[-1] - t[0]
    n_per = math.floor(span / P)
    if n_per < 1:
        raise ConfigError(key="period", message=f"data span {span:g} is shorter than one period {P:g}")
    sel = t >= t[-1] - n_per * P
    ts, xs = t[sel], x[sel]
    xs = xs - xs.mean(axis=0)
    c = np.exp(-2j * np.pi * ts / P) @ xs
    ph = np.angle(c)
    return np.angle(np.exp(1j * (ph - ph[0])))
