"""Fast-multipole mobility products H·F (``fmm3dpy``): Stokeslet + source dipole far field, exact near-field correction.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from openmm_sedim.errors import MobilityError
from openmm_sedim.units import BEAD_RADIUS, BOND_LENGTH, GAMMA0, VISCOSITY
from openmm_sedim.hydro.numba_kernels import _check_pair, _check_positive

#: Default FMM precision ``eps`` of :func:`rpy_apply_fmm` / :func:`oseen_apply_fmm`.
FMM_EPS = 1e-6


# --------------------------------------------------------------------------- #
# FMM products
# --------------------------------------------------------------------------- #
def import_fmm3dpy():
    """The ``fmm3dpy`` module, or an ImportError saying how to install it."""
    try:
        import fmm3dpy
    except ImportError as exc:
        raise ImportError(
            "the FMM mobility path needs fmm3dpy: pip install fmm3dpy "
            "(or pip install 'openmm_sedim[fmm]')"
        ) from exc
    return fmm3dpy


@functools.lru_cache(maxsize=None)
def _fmm_normalisation() -> tuple[float, float]:
    """Factors (s_stokes, s_dipole) by which fmm3dpy's kernels exceed the bare ones.

    Bare kernels: Stokeslet (I/r + d dᵀ/r³)·σ and Laplace dipole gradient
    (I − 3r̂r̂)/r³ · μ.  Measured on two beads, so the code works whether the
    installed fmm3dpy includes 1/(8π), 1/(4π) or neither.
    """
    fmm3dpy = import_fmm3dpy()
    src = np.array([[0.0, 1.3], [0.0, 0.4], [0.0, -0.7]])  # (3, 2)
    d = src[:, 0] - src[:, 1]
    r = float(np.linalg.norm(d))
    q = np.array([[0.3, 0.0], [-0.2, 0.0], [0.9, 0.0]])  # only bead 1 carries a charge
    sig = q[:, 0]
    st = fmm3dpy.stfmm3d(eps=1e-14, sources=src, stoklet=q, ifppreg=1)
    u = np.asarray(st.pot).reshape(3, -1)[:, 1]
    bare_st = sig / r + d * (d @ sig) / r**3
    lp = fmm3dpy.lfmm3d(eps=1e-14, sources=src, dipvec=q, pg=2)
    g = np.asarray(lp.grad).reshape(3, -1)[:, 1]
    rh = -d / r  # from source 0 to target 1
    bare_lp = (sig - 3.0 * rh * (rh @ sig)) / r**3
    s_st = float(u @ bare_st / (bare_st @ bare_st))
    s_lp = float(g @ bare_lp / (bare_lp @ bare_lp))
    if not (np.allclose(u, s_st * bare_st, rtol=1e-8) and np.allclose(g, s_lp * bare_lp, rtol=1e-8)):
        raise MobilityError(
            "fmm3dpy's Stokeslet/Laplace-dipole kernels are not of the expected form "
            "up to a constant; the FMM mobility path cannot be used with this fmm3dpy version"
        )
    return s_st, s_lp


def _fmm_stokeslet(fmm3dpy, src_T: np.ndarray, f_T: np.ndarray, eps: float) -> np.ndarray:
    """Bare Stokeslet sum Σ_{j≠i} (I/r + d dᵀ/r³) F_j at every bead, shape (n, 3)."""
    s_st, _ = _fmm_normalisation()
    out = fmm3dpy.stfmm3d(eps=eps, sources=src_T, stoklet=f_T, ifppreg=1)
    return np.asarray(out.pot).reshape(3, -1).T / s_st


def _fmm_dipole(fmm3dpy, src_T: np.ndarray, f_T: np.ndarray, eps: float) -> np.ndarray:
    """Bare dipole sum Σ_{j≠i} (I − 3r̂r̂)/r³ F_j at every bead, shape (n, 3)."""
    _, s_lp = _fmm_normalisation()
    out = fmm3dpy.lfmm3d(eps=eps, sources=src_T, dipvec=f_T, pg=2)
    return np.asarray(out.grad).reshape(3, -1).T / s_lp


def _check_eps(eps: float) -> float:
    e = _check_positive(eps, "eps")
    if not (1e-15 <= e < 1.0):
        raise ValueError(f"eps: FMM precision must lie in [1e-15, 1), got {eps!r}")
    return e


def rpy_apply_fmm(
    pos: np.ndarray,
    forces: np.ndarray,
    a: float = BEAD_RADIUS,
    eta: float = VISCOSITY,
    eps: float = FMM_EPS,
) -> np.ndarray:
    """RPY bead velocities H·F by the fast multipole method (``fmm3dpy``) + exact near field.

    Far field (all pairs, by FMM): (1/8πη)[Stokeslet + (2a²/3)·source dipole], the
    exact RPY form for r ≥ 2a.  Pairs with r < 2a are corrected exactly from a
    cKDTree neighbour list; the self term I/(6πηa) is added.

    Parameters
    ----------
    pos : array_like, shape (n, 3)
        Bead positions [b].
    forces : array_like, shape (n, 3)
        Forces [κ/b²].
    a, eta : float
        Bead radius [b] and viscosity [γ₀/b], as in :func:`rpy_apply`.
    eps : float
        Requested FMM precision (relative); default :data:`FMM_EPS`.  The relative
        L2 error of the velocities against the dense path is ≲ eps.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].  Memory O(n), time ~O(n) (O(n log n)).

    Raises
    ------
    ImportError
        If fmm3dpy is not installed (``pip install fmm3dpy`` or ``openmm_sedim[fmm]``).
    """
    p, f = _check_pair(pos, forces)
    a = _check_positive(a, "a")
    eta = _check_positive(eta, "eta")
    eps = _check_eps(eps)
    fmm3dpy = import_fmm3dpy()
    n = len(p)
    c_self = 1.0 / (6.0 * math.pi * eta * a)
    if n == 1:
        return c_self * f
    src_T = np.ascontiguousarray(p.T)
    f_T = np.ascontiguousarray(f.T)
    c_far = 1.0 / (8.0 * math.pi * eta)
    vel = c_far * (_fmm_stokeslet(fmm3dpy, src_T, f_T, eps) + (2.0 * a * a / 3.0) * _fmm_dipole(fmm3dpy, src_T, f_T, eps))
    vel += c_self * f
    _rpy_near_correction(p, f, a, eta, vel)
    return vel


def _near_pairs(p: np.ndarray, cutoff: float) -> np.ndarray:
    """Index pairs (i < j) with |r_i − r_j| < cutoff, shape (m, 2)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(p)
    pairs = tree.query_pairs(cutoff, output_type="ndarray")
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    d = p[pairs[:, 0]] - p[pairs[:, 1]]
    keep = np.einsum("ij,ij->i", d, d) < cutoff * cutoff  # strict r < cutoff, as the dense path
    return pairs[keep]


def _rpy_near_correction(p, f, a, eta, vel) -> None:
    """vel += Σ_{r_ij < 2a} (H_near − H_far) F_j, in place (vel is our own array)."""
    pairs = _near_pairs(p, 2.0 * a)
    if len(pairs) == 0:
        return
    i, j = pairs[:, 0], pairs[:, 1]
    d = p[i] - p[j]
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    c_self = 1.0 / (6.0 * math.pi * eta * a)
    c_far = 1.0 / (8.0 * math.pi * eta)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_r = np.where(r > 0.0, 1.0 / r, 0.0)
    rhat = d * inv_r[:, None]
    # the FMM skipped exactly coincident pairs, so nothing to subtract there
    a_far = np.where(r > 0.0, c_far * inv_r * (1.0 + 2.0 * a * a / 3.0 * inv_r**2), 0.0)
    b_far = np.where(r > 0.0, c_far * inv_r * (1.0 - 2.0 * a * a * inv_r**2), 0.0)
    a_near = c_self * (1.0 - 9.0 * r / (32.0 * a))
    b_near = c_self * (3.0 * r / (32.0 * a))
    da = a_near - a_far
    db = b_near - b_far
    fj, fi = f[j], f[i]
    add_i = da[:, None] * fj + (db * np.einsum("ij,ij->i", rhat, fj))[:, None] * rhat
    add_j = da[:, None] * fi + (db * np.einsum("ij,ij->i", rhat, fi))[:, None] * rhat
    np.add.at(vel, i, add_i)
    np.add.at(vel, j, add_j)


def oseen_apply_fmm(
    pos: np.ndarray,
    forces: np.ndarray,
    gamma0: float = GAMMA0,
    b: float = BOND_LENGTH,
    eps: float = FMM_EPS,
) -> np.ndarray:
    """The paper's Oseen bead velocities H·F by the Stokes FMM (``fmm3dpy``).

    v_i = F_i/γ₀ + (3b/8γ₀) Σ_{j≠i} (I/r + d dᵀ/r³) F_j.  No near correction is
    needed (the Oseen form holds at every r > 0).

    Parameters
    ----------
    pos : array_like, shape (n, 3)
        Bead positions [b]; no two beads may coincide.
    forces : array_like, shape (n, 3)
        Forces [κ/b²].
    gamma0, b : float
        Bead friction and bond length, as in :func:`oseen_apply`.
    eps : float
        Requested FMM precision (relative).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].
    """
    p, f = _check_pair(pos, forces)
    gamma0 = _check_positive(gamma0, "gamma0")
    b = _check_positive(b, "b")
    eps = _check_eps(eps)
    fmm3dpy = import_fmm3dpy()
    if len(p) > 1 and len(np.unique(p, axis=0)) < len(p):
        raise ValueError("oseen_apply_fmm: two beads coincide (r = 0); the Oseen tensor diverges there")
    vel = f / gamma0
    if len(p) > 1:
        vel += (3.0 * b / (8.0 * gamma0)) * _fmm_stokeslet(fmm3dpy, np.ascontiguousarray(p.T), np.ascontiguousarray(f.T), eps)
    return vel
