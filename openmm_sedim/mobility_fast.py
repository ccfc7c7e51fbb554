"""Fast mobility products H·F and a Krylov square root H^{1/2}·z for thermal noise.

Every fast path here has a dense twin in :mod:`openmm_sedim.mobility` and a test
(``tests/test_mobility_fast.py``) that holds them equal:

======================  =========================  ====================  ===================
path                    function                   memory / time         agrees with dense
======================  =========================  ====================  ===================
dense                   ``mobility.apply_mobility``  O(N²) / O(N²)        (reference)
numba, pair loop        :func:`rpy_apply`,           O(N) / O(N²)         ≤ 1e-12 relative
                        :func:`oseen_apply`
FMM (``fmm3dpy``)       :func:`rpy_apply_fmm`,       O(N) / O(N log N)    ~ ``eps`` relative L2
                        :func:`oseen_apply_fmm`      to O(N)
dispatcher              :func:`mobility_apply`       —                    —
======================  =========================  ====================  ===================

Positions are arrays of shape ``(n, 3)`` [b], forces ``(n, 3)`` [κ/b²], the
returned bead velocities ``(n, 3)`` [κ/(γ₀b²)], exactly as
``mobility.apply_mobility(pos, forces, kind)``.  Inputs are never modified.
The kernels follow ``shared/CONVENTIONS.md``:

* RPY, r ≥ 2a: (1/8πηr)[(1 + 2a²/3r²) I + (1 − 2a²/r²) r̂r̂];
  r < 2a: (1/6πηa)[(1 − 9r/32a) I + (3r/32a) r̂r̂]; self term I/(6πηa).
* Oseen (paper eq. 6): δ_ij I/γ₀ + (1 − δ_ij)(3b/8γ₀r)(I + r̂r̂).

**numba.**  One serial loop over the pairs i < j (each pair once, both
velocities updated), ``@njit(cache=True, fastmath=False)``, so the result does
not depend on the machine's vector width.  The kernels are compiled on first
use (about a second) and cached on disk afterwards; :func:`warmup` compiles them
ahead of a timed loop.  ``parallel=True`` selects a threaded kernel
(``numba.prange`` over rows, each pair visited twice); it is compiled only
when asked for.  Without numba every numba path falls back to the dense
reference with a :class:`RuntimeWarning`.

**FMM.**  For N ≳ 10⁴ beads.  The RPY far field is the Stokeslet plus a
potential (source) dipole,

    H_far(r) = (1/8πη) [ (I + r̂r̂)/r + (2a²/3) (I − 3r̂r̂)/r³ ],

which is (1/8πη)(1 + (a²/3)∇²) of the Stokeslet, since ∇²[(I + r̂r̂)/r] =
2(I − 3r̂r̂)/r³.  The Stokeslet sum is one ``fmm3dpy.stfmm3d`` call; the
dipole term is the gradient of the Laplace potential of dipoles with
moments F_j, (I − 3r̂r̂)/r³ · F = ∇ₓ[F·(x − y)/r³], one ``fmm3dpy.lfmm3d``
call.  Pairs closer than 2a are then corrected exactly (subtract the far
form, add the overlap form) from a ``scipy.spatial.cKDTree`` neighbour list,
and the self term is added.  The kernel normalisation of the installed
``fmm3dpy`` (with or without 1/4π) is measured once on two beads, so the code
does not rely on a version's convention.  Accuracy: the relative L2 error of the
velocities against the dense (or numba) path is below ``eps``: measured ~1e-4 /
~3e-7 / ~5e-11 for eps = 1e-3 / 1e-6 / 1e-9 on bundles of 2·10³ – 3·10⁴ beads
(below ~10³ beads fmm3dpy sums directly, error ~1e-14).  Speed: on one core
with the pip build of fmm3dpy (~0.24 ms per bead) it beats the numba loop only
for N ≳ 2·10⁵ beads; see ``scripts/bench_scaling.py``.  Beads that
coincide exactly (r = 0) are skipped by the FMM and handled by the correction;
beads closer than ~1e-12 b but not coincident lose precision to cancellation.

**Lanczos.**  :func:`lanczos_sqrt_apply` computes y ≈ H^{1/2} z from
products with H only (Chow & Saad, SIAM J. Sci. Comput. 36, A1 (2014)):
y_m = ‖z‖ V_m T_m^{1/2} e₁ from m Lanczos steps, stopped when successive
iterates change by less than ``tol`` relative.  y has covariance H when z is
standard normal, the same as the Cholesky route L·z, but it is a different
vector for the same z.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Callable

import numpy as np

from . import mobility as _dense
from .errors import ConfigError, MobilityError
from .units import BEAD_RADIUS, BOND_LENGTH, GAMMA0, VISCOSITY

try:  # numba is a hard dependency, but keep the package importable without it
    import numba as _numba
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba = None
    HAVE_NUMBA = False
    prange = range

    def njit(*args, **kwargs):  # noqa: D401 - a no-op stand-in for numba.njit
        """Stand-in for ``numba.njit`` that returns the function unchanged."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f


#: ``method`` values accepted by :func:`mobility_apply`.
METHODS = ("auto", "dense", "numba", "fmm")

#: Bead count from which ``method="auto"`` uses the numba pair loop instead of the
#: dense build + matvec.  Measured with ``scripts/bench_scaling.py`` (one core, AMD
#: EPYC): numba is faster at every size (31 beads: dense 0.10 ms, numba 0.014 ms;
#: 124 beads: 1.2 ms vs 0.042 ms); below this count the dense path is kept only
#: so that tiny systems and tests never pay numba's cache load (~0.2 s once).
#: ``"auto"`` never picks the FMM: numba is faster up to N ~ 2·10⁵ on one core.
AUTO_NUMBA_MIN_BEADS = 64

#: Default FMM precision ``eps`` of :func:`rpy_apply_fmm` / :func:`oseen_apply_fmm`.
FMM_EPS = 1e-6

_warned_no_numba = False


# --------------------------------------------------------------------------- #
# input checks
# --------------------------------------------------------------------------- #
def _as_array_n3(x, name: str) -> np.ndarray:
    """A float64, C-contiguous *copy* of ``x`` with shape (n, 3); errors name ``name``."""
    try:
        arr = np.array(x, dtype=np.float64, order="C", copy=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(name, f"must be a real array of shape (n, 3): {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ConfigError(name, f"must have shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(name, "contains NaN or inf")
    return arr


def _check_pair(pos, forces) -> tuple[np.ndarray, np.ndarray]:
    p = _as_array_n3(pos, "pos")
    f = _as_array_n3(forces, "forces")
    if f.shape != p.shape:
        raise ConfigError("forces", f"shape {f.shape} does not match pos shape {p.shape}")
    return p, f


def _check_positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(name, f"must be a positive number, got {value!r}") from None
    if not (v > 0.0 and math.isfinite(v)):
        raise ConfigError(name, f"must be a positive finite number, got {value!r}")
    return v


def _fallback_warning() -> None:
    global _warned_no_numba
    if not _warned_no_numba:
        warnings.warn(
            "numba is not importable; mobility_fast falls back to the dense O(N²)-memory "
            "path (pip install numba)",
            RuntimeWarning,
            stacklevel=3,
        )
        _warned_no_numba = True


# --------------------------------------------------------------------------- #
# numba kernels: serial, each pair once
# --------------------------------------------------------------------------- #
# Layout: structure of arrays, P = pos.T, Fc = forces.T, out and scratch of shape
# (3, n), C-contiguous.  Row i is one pass over the views [i+1:] indexed from 0
# (an index from i+1 blocks LLVM's vectoriser): the pair terms of j > i are
# computed once, added to out[:, j] (vectorised) and stored in ``scratch`` for the
# sum into out[:, i] (4 partial sums per component, in a fixed order).  No
# fastmath, so the summation order is fixed by this code, not by the compiler.
@njit(cache=True, fastmath=False, error_model="numpy")
def _row_sum(scratch, i):  # pragma: no cover - compiled
    """Σ_{j>i} scratch[:, j] with 4 interleaved partial sums per component."""
    cx = scratch[0, i + 1:]
    cy = scratch[1, i + 1:]
    cz = scratch[2, i + 1:]
    m = cx.shape[0]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    b0 = 0.0
    b1 = 0.0
    b2 = 0.0
    b3 = 0.0
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    c3 = 0.0
    nb = m // 4
    for k in range(nb):
        j = 4 * k
        a0 += cx[j]
        a1 += cx[j + 1]
        a2 += cx[j + 2]
        a3 += cx[j + 3]
        b0 += cy[j]
        b1 += cy[j + 1]
        b2 += cy[j + 2]
        b3 += cy[j + 3]
        c0 += cz[j]
        c1 += cz[j + 1]
        c2 += cz[j + 2]
        c3 += cz[j + 3]
    for j in range(4 * nb, m):
        a0 += cx[j]
        b0 += cy[j]
        c0 += cz[j]
    return (a0 + a1) + (a2 + a3), (b0 + b1) + (b2 + b3), (c0 + c1) + (c2 + c3)


@njit(cache=True, fastmath=False, error_model="numpy")
def _rpy_row(P, Fc, out, scratch, i, a, eta):  # pragma: no cover - compiled
    """Pairs (i, j > i) of the RPY product: out[:, j] += H_ji F_i, scratch[:, j] = H_ij F_j."""
    c_self = 1.0 / (6.0 * math.pi * eta * a)
    c_far = 1.0 / (8.0 * math.pi * eta)
    two_a = 2.0 * a
    k1 = 2.0 * a * a / 3.0
    k2 = 2.0 * a * a
    near_lin = 9.0 / (32.0 * a)
    near_rr = 3.0 / (32.0 * a)
    xi = P[0, i]
    yi = P[1, i]
    zi = P[2, i]
    fxi = Fc[0, i]
    fyi = Fc[1, i]
    fzi = Fc[2, i]
    x = P[0, i + 1:]
    y = P[1, i + 1:]
    z = P[2, i + 1:]
    fx = Fc[0, i + 1:]
    fy = Fc[1, i + 1:]
    fz = Fc[2, i + 1:]
    ox = out[0, i + 1:]
    oy = out[1, i + 1:]
    oz = out[2, i + 1:]
    cx = scratch[0, i + 1:]
    cy = scratch[1, i + 1:]
    cz = scratch[2, i + 1:]
    for j in range(x.shape[0]):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r = math.sqrt(dx * dx + dy * dy + dz * dz)
        inv_r = 1.0 / r  # inf at r = 0, then unused (error_model="numpy")
        inv_r2 = inv_r * inv_r
        far = r >= two_a
        # block = A I + Bd d dᵀ with d = r_i − r_j unnormalised (Bd = B/r²)
        A = c_far * inv_r * (1.0 + k1 * inv_r2) if far else c_self * (1.0 - near_lin * r)
        Bd = c_far * inv_r * (1.0 - k2 * inv_r2) * inv_r2 if far else (c_self * near_rr * inv_r if r > 0.0 else 0.0)
        fxj = fx[j]
        fyj = fy[j]
        fzj = fz[j]
        dfj = Bd * (dx * fxj + dy * fyj + dz * fzj)
        dfi = Bd * (dx * fxi + dy * fyi + dz * fzi)
        cx[j] = A * fxj + dfj * dx
        cy[j] = A * fyj + dfj * dy
        cz[j] = A * fzj + dfj * dz
        ox[j] = ox[j] + (A * fxi + dfi * dx)
        oy[j] = oy[j] + (A * fyi + dfi * dy)
        oz[j] = oz[j] + (A * fzi + dfi * dz)
    return 0


@njit(cache=True, fastmath=False, error_model="numpy")
def _rpy_kernel(P, Fc, a, eta, out, scratch):  # pragma: no cover - compiled
    """out = H(RPY)·F in the (3, n) layout, each pair once.  Returns 0."""
    n = P.shape[1]
    c_self = 1.0 / (6.0 * math.pi * eta * a)
    for k in range(3):
        for i in range(n):
            out[k, i] = c_self * Fc[k, i]
    for i in range(n - 1):
        _rpy_row(P, Fc, out, scratch, i, a, eta)
        sx, sy, sz = _row_sum(scratch, i)
        out[0, i] += sx
        out[1, i] += sy
        out[2, i] += sz
    return 0


@njit(cache=True, fastmath=False, error_model="numpy")
def _oseen_row(P, Fc, out, scratch, i, gamma0, b):  # pragma: no cover - compiled
    """Pairs (i, j > i) of the Oseen product; returns the number of coincident beads j."""
    c = 3.0 * b / (8.0 * gamma0)
    xi = P[0, i]
    yi = P[1, i]
    zi = P[2, i]
    fxi = Fc[0, i]
    fyi = Fc[1, i]
    fzi = Fc[2, i]
    x = P[0, i + 1:]
    y = P[1, i + 1:]
    z = P[2, i + 1:]
    fx = Fc[0, i + 1:]
    fy = Fc[1, i + 1:]
    fz = Fc[2, i + 1:]
    ox = out[0, i + 1:]
    oy = out[1, i + 1:]
    oz = out[2, i + 1:]
    cx = scratch[0, i + 1:]
    cy = scratch[1, i + 1:]
    cz = scratch[2, i + 1:]
    n_zero = 0
    for j in range(x.shape[0]):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = dx * dx + dy * dy + dz * dz
        n_zero += r2 == 0.0
        inv_r = 1.0 / math.sqrt(r2)
        A = c * inv_r
        Bd = A * inv_r * inv_r
        fxj = fx[j]
        fyj = fy[j]
        fzj = fz[j]
        dfj = Bd * (dx * fxj + dy * fyj + dz * fzj)
        dfi = Bd * (dx * fxi + dy * fyi + dz * fzi)
        cx[j] = A * fxj + dfj * dx
        cy[j] = A * fyj + dfj * dy
        cz[j] = A * fzj + dfj * dz
        ox[j] = ox[j] + (A * fxi + dfi * dx)
        oy[j] = oy[j] + (A * fyi + dfi * dy)
        oz[j] = oz[j] + (A * fzi + dfi * dz)
    return n_zero


@njit(cache=True, fastmath=False, error_model="numpy")
def _oseen_kernel(P, Fc, gamma0, b, out, scratch):  # pragma: no cover - compiled
    """out = H(Oseen)·F in the (3, n) layout; returns −1, or the index i of a bead
    that coincides with a later bead (the Oseen tensor diverges there)."""
    n = P.shape[1]
    for k in range(3):
        for i in range(n):
            out[k, i] = Fc[k, i] / gamma0
    for i in range(n - 1):
        if _oseen_row(P, Fc, out, scratch, i, gamma0, b) > 0:
            return i
        sx, sy, sz = _row_sum(scratch, i)
        out[0, i] += sx
        out[1, i] += sy
        out[2, i] += sz
    return -1


@functools.lru_cache(maxsize=None)
def _parallel_kernels():
    """Threaded row-wise kernels (each pair visited twice), compiled on first request."""

    @njit(cache=True, fastmath=False, parallel=True)
    def rpy_rows(pos, forces, a, eta, out):  # pragma: no cover - compiled
        n = pos.shape[0]
        c_self = 1.0 / (6.0 * math.pi * eta * a)
        c_far = 1.0 / (8.0 * math.pi * eta)
        two_a = 2.0 * a
        a2 = a * a
        for i in prange(n):
            ux = c_self * forces[i, 0]
            uy = c_self * forces[i, 1]
            uz = c_self * forces[i, 2]
            for j in range(n):
                if j == i:
                    continue
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                r = math.sqrt(dx * dx + dy * dy + dz * dz)
                if r >= two_a:
                    inv_r = 1.0 / r
                    inv_r2 = inv_r * inv_r
                    A = c_far * inv_r * (1.0 + (2.0 * a2 / 3.0) * inv_r2)
                    Bd = c_far * inv_r * (1.0 - 2.0 * a2 * inv_r2) * inv_r2
                else:
                    A = c_self * (1.0 - 9.0 * r / (32.0 * a))
                    Bd = c_self * 3.0 / (32.0 * a) / r if r > 0.0 else 0.0
                df = Bd * (dx * forces[j, 0] + dy * forces[j, 1] + dz * forces[j, 2])
                ux += A * forces[j, 0] + df * dx
                uy += A * forces[j, 1] + df * dy
                uz += A * forces[j, 2] + df * dz
            out[i, 0] = ux
            out[i, 1] = uy
            out[i, 2] = uz
        return 0

    @njit(cache=True, fastmath=False, parallel=True)
    def oseen_rows(pos, forces, gamma0, b, out):  # pragma: no cover - compiled
        n = pos.shape[0]
        c = 3.0 * b / (8.0 * gamma0)
        bad = np.zeros(n, dtype=np.int64)
        for i in prange(n):
            ux = forces[i, 0] / gamma0
            uy = forces[i, 1] / gamma0
            uz = forces[i, 2] / gamma0
            for j in range(n):
                if j == i:
                    continue
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                dz = pos[i, 2] - pos[j, 2]
                r2 = dx * dx + dy * dy + dz * dz
                if r2 == 0.0:
                    bad[i] = 1
                    continue
                inv_r = 1.0 / math.sqrt(r2)
                A = c * inv_r
                df = A * inv_r * inv_r * (dx * forces[j, 0] + dy * forces[j, 1] + dz * forces[j, 2])
                ux += A * forces[j, 0] + df * dx
                uy += A * forces[j, 1] + df * dy
                uz += A * forces[j, 2] + df * dz
            out[i, 0] = ux
            out[i, 1] = uy
            out[i, 2] = uz
        for i in range(n):
            if bad[i]:
                return i
        return -1

    return rpy_rows, oseen_rows


# --------------------------------------------------------------------------- #
# public numba products
# --------------------------------------------------------------------------- #
def rpy_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    a: float = BEAD_RADIUS,
    eta: float = VISCOSITY,
    parallel: bool = False,
) -> np.ndarray:
    """RPY bead velocities H·F, matrix-free (numba pair loop).

    Twin of ``mobility.rpy_tensor(pos, a, eta) @ forces.ravel()``, equal to it to
    ~1e-14 relative; overlapping beads (r < 2a) use the overlap form.

    Parameters
    ----------
    pos : array_like, shape (n, 3)
        Bead positions [b].
    forces : array_like, shape (n, 3)
        Forces on the beads [κ/b²].
    a : float
        Hydrodynamic bead radius [b]; default b/2.
    eta : float
        Viscosity [γ₀/b]; default γ₀/(3πb), so that the self mobility is 1/γ₀.
    parallel : bool
        Use the threaded kernel (numba threads, each pair visited twice) instead
        of the serial symmetric loop.  Default False (one core).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].  Memory O(n), time O(n²).
    """
    p, f = _check_pair(pos, forces)
    a = _check_positive(a, "a")
    eta = _check_positive(eta, "eta")
    if not HAVE_NUMBA:
        _fallback_warning()
        return (_dense.rpy_tensor(p, a=a, eta=eta) @ f.reshape(-1)).reshape(f.shape)
    if parallel:
        out = np.empty_like(f)
        _parallel_kernels()[0](p, f, a, eta, out)
        return out
    P, Fc = np.ascontiguousarray(p.T), np.ascontiguousarray(f.T)
    out = np.empty_like(P)
    _rpy_kernel(P, Fc, a, eta, out, np.empty_like(P))
    return out.T.copy()


def oseen_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    gamma0: float = GAMMA0,
    b: float = BOND_LENGTH,
    parallel: bool = False,
) -> np.ndarray:
    """The paper's Oseen bead velocities H·F (eq. 6), matrix-free (numba pair loop).

    Twin of ``mobility.oseen_tensor(pos, gamma0, b) @ forces.ravel()``.

    Parameters
    ----------
    pos : array_like, shape (n, 3)
        Bead positions [b]; no two beads may coincide.
    forces : array_like, shape (n, 3)
        Forces on the beads [κ/b²].
    gamma0 : float
        Bead friction [γ₀]; default 1.
    b : float
        Bond length, which sets the Oseen prefactor 3b/(8γ₀r) [b]; default 1.
    parallel : bool
        Use the threaded kernel instead of the serial symmetric loop.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].

    Raises
    ------
    ValueError
        If two beads coincide (r = 0), where the Oseen tensor diverges.
    """
    p, f = _check_pair(pos, forces)
    gamma0 = _check_positive(gamma0, "gamma0")
    b = _check_positive(b, "b")
    if not HAVE_NUMBA:
        _fallback_warning()
        return (_dense.oseen_tensor(p, gamma0=gamma0, b=b) @ f.reshape(-1)).reshape(f.shape)
    if parallel:
        out = np.empty_like(f)
        bad = _parallel_kernels()[1](p, f, gamma0, b, out)
    else:
        P, Fc = np.ascontiguousarray(p.T), np.ascontiguousarray(f.T)
        out = np.empty_like(P)
        bad = _oseen_kernel(P, Fc, gamma0, b, out, np.empty_like(P))
        out = out.T.copy()
    if bad >= 0:
        raise ValueError(
            f"oseen_apply: bead {bad} coincides with another bead (r = 0); the Oseen tensor diverges there"
        )
    return out


def warmup(parallel: bool = False) -> float:
    """Compile (or load from the on-disk cache) the numba kernels; returns the seconds it took.

    Call this before a timed loop so that the first product does not carry the
    compile time.  A no-op returning 0 without numba.
    """
    import time

    if not HAVE_NUMBA:
        return 0.0
    t0 = time.perf_counter()
    p = np.array([[0.0, 0.0, 0.0], [0.7, 0.0, 0.0], [3.0, 0.5, 0.0]])
    f = np.ones_like(p)
    rpy_apply(p, f)
    oseen_apply(p, f)
    if parallel:
        rpy_apply(p, f, parallel=True)
        oseen_apply(p, f, parallel=True)
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- #
# dense blocks (numba twin of mobility.rpy_tensor for a batch of bead sets)
# --------------------------------------------------------------------------- #
@njit(cache=True, fastmath=False)
def _rpy_blocks_kernel(X, a, eta, out):  # pragma: no cover - compiled
    m, n, _ = X.shape
    c_near = 1.0 / (6.0 * math.pi * eta * a)
    for k in range(m):
        for i in range(n):
            for al in range(3):
                for be in range(3):
                    out[k, 3 * i + al, 3 * i + be] = c_near if al == be else 0.0
            for j in range(i + 1, n):
                d0 = X[k, i, 0] - X[k, j, 0]
                d1 = X[k, i, 1] - X[k, j, 1]
                d2 = X[k, i, 2] - X[k, j, 2]
                r = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                if r >= 2.0 * a:
                    c = 1.0 / (8.0 * math.pi * eta * r)
                    A = c * (1.0 + 2.0 * a * a / (3.0 * r * r))
                    B = c * (1.0 - 2.0 * a * a / (r * r))
                elif r > 0.0:
                    A = c_near * (1.0 - 9.0 * r / (32.0 * a))
                    B = c_near * (3.0 * r / (32.0 * a))
                else:
                    A = c_near
                    B = 0.0
                inv = 1.0 / r if r > 0.0 else 0.0
                u0, u1, u2 = d0 * inv, d1 * inv, d2 * inv
                u = (u0, u1, u2)
                for al in range(3):
                    for be in range(3):
                        v = B * u[al] * u[be]
                        if al == be:
                            v += A
                        out[k, 3 * i + al, 3 * j + be] = v
                        out[k, 3 * j + be, 3 * i + al] = v
    return 0


def rpy_blocks(pos: np.ndarray, a: float = BEAD_RADIUS, eta: float = VISCOSITY) -> np.ndarray:
    """Dense RPY matrices of a batch of independent bead sets, (m, n, 3) → (m, 3n, 3n).

    The numba twin of ``mobility.rpy_tensor`` on a batch (e.g. the self-mobility
    blocks of all filaments, needed by the implicit integrator's Jacobian);
    ``tests/test_mobility_fast.py`` holds them equal.  Falls back to the dense
    NumPy path without numba.  Coincident beads get the r → 0 limit I/(6πηa).
    """
    X = np.ascontiguousarray(pos, dtype=np.float64)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ConfigError("pos", f"must have shape (m, n, 3), got {X.shape}")
    a = _check_positive(a, "a")
    eta = _check_positive(eta, "eta")
    if not HAVE_NUMBA:
        _fallback_warning()
        return _dense.rpy_tensor(X, a, eta)
    m, n, _ = X.shape
    out = np.empty((m, 3 * n, 3 * n))
    _rpy_blocks_kernel(X, a, eta, out)
    return out


# --------------------------------------------------------------------------- #
# FMM products
# --------------------------------------------------------------------------- #
def _import_fmm3dpy():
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
    fmm3dpy = _import_fmm3dpy()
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
        raise ConfigError("eps", f"FMM precision must lie in [1e-15, 1), got {eps!r}")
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
    fmm3dpy = _import_fmm3dpy()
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
    fmm3dpy = _import_fmm3dpy()
    if len(p) > 1 and len(np.unique(p, axis=0)) < len(p):
        raise ValueError("oseen_apply_fmm: two beads coincide (r = 0); the Oseen tensor diverges there")
    vel = f / gamma0
    if len(p) > 1:
        vel += (3.0 * b / (8.0 * gamma0)) * _fmm_stokeslet(fmm3dpy, np.ascontiguousarray(p.T), np.ascontiguousarray(f.T), eps)
    return vel


# --------------------------------------------------------------------------- #
# dispatcher
# --------------------------------------------------------------------------- #
def mobility_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    kind: str = "rpy",
    method: str = "auto",
    eps: float = FMM_EPS,
) -> np.ndarray:
    """Bead velocities H·F of the named mobility by the named method.

    Parameters
    ----------
    pos, forces : array_like, shape (n, 3)
        Bead positions [b] and forces [κ/b²].
    kind : {"rpy", "oseen", "free"}
        Mobility (project defaults: a = b/2, η = γ₀/(3πb), γ₀ = b = 1).
    method : {"auto", "dense", "numba", "fmm"}
        ``"dense"``: ``mobility.apply_mobility`` (builds the (3n, 3n) matrix);
        ``"numba"``: :func:`rpy_apply` / :func:`oseen_apply`;
        ``"fmm"``: :func:`rpy_apply_fmm` / :func:`oseen_apply_fmm` (needs fmm3dpy);
        ``"auto"``: dense below :data:`AUTO_NUMBA_MIN_BEADS` beads, numba from there
        (dense if numba is not importable).
    eps : float
        FMM precision, used only by ``method="fmm"``.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].
    """
    if kind not in _dense.MOBILITIES:
        raise ConfigError("hydrodynamics.mobility", f"unknown mobility {kind!r}; allowed: {', '.join(_dense.MOBILITIES)}")
    if method not in METHODS:
        raise ConfigError("method", f"unknown mobility method {method!r}; allowed: {', '.join(METHODS)}")
    if kind == "free":
        p, f = _check_pair(pos, forces)
        return f / GAMMA0
    if method == "auto":
        n = len(np.asarray(pos))
        method = "numba" if (HAVE_NUMBA and n >= AUTO_NUMBA_MIN_BEADS) else "dense"
    if method == "dense":
        p, f = _check_pair(pos, forces)
        return _dense.apply_mobility(p, f, kind)
    if method == "numba":
        return rpy_apply(pos, forces) if kind == "rpy" else oseen_apply(pos, forces)
    return rpy_apply_fmm(pos, forces, eps=eps) if kind == "rpy" else oseen_apply_fmm(pos, forces, eps=eps)


# --------------------------------------------------------------------------- #
# Krylov square root
# --------------------------------------------------------------------------- #
def _sqrt_tridiagonal_e1(alpha: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """T^{1/2} e₁ for the symmetric tridiagonal T with diagonal alpha, off-diagonal beta."""
    from scipy.linalg import eigh_tridiagonal

    if len(alpha) == 1:
        if alpha[0] < 0.0:
            raise MobilityError("lanczos_sqrt_apply: the operator is not positive definite (Rayleigh quotient < 0)")
        return np.array([math.sqrt(alpha[0])])
    w, s = eigh_tridiagonal(alpha, beta)
    if w[0] < 0.0:
        raise MobilityError(
            f"lanczos_sqrt_apply: the operator is not positive definite (Ritz value {w[0]:.3e} < 0); "
            "H^{1/2} does not exist (the paper's Oseen tensor is indefinite for straight chains of >= 7 beads)"
        )
    return s @ (np.sqrt(w) * s[0, :])


def lanczos_sqrt_apply(
    matvec: Callable[[np.ndarray], np.ndarray],
    z: np.ndarray,
    tol: float = 1e-6,
    max_iter: int = 100,
    reorthogonalize: bool = True,
) -> tuple[np.ndarray, int, float]:
    """y ≈ H^{1/2} z from products with a symmetric positive-definite H (Lanczos).

    After m Lanczos steps started from v₁ = z/‖z‖, y_m = ‖z‖ V_m T_m^{1/2} e₁
    (Chow & Saad 2014).  Iteration stops at the first m with
    ‖y_m − y_{m−1}‖ / ‖y_m‖ < tol, at an invariant subspace (exact), or at max_iter.
    The change is computed from the small coefficient vectors (V_m is orthonormal),
    so only one product with V_m is formed, at the end.

    Parameters
    ----------
    matvec : callable
        ``matvec(x) -> H x`` for arrays of the shape of ``z``, e.g.
        ``lambda F: mobility_apply(pos, F)`` with z of shape (n, 3).  Must not
        modify its argument (it receives a fresh array each call anyway).
    z : array_like
        Vector to multiply, any shape (typically (n, 3) standard normal).  For
        thermal noise y has covariance E[y yᵀ] = H, the same as Cholesky's L z.
    tol : float
        Relative change of successive iterates at which to stop (> 0).
    max_iter : int
        Largest number of Lanczos steps (≥ 1); memory is O(max_iter · z.size).
    reorthogonalize : bool
        Fully re-orthogonalise each Lanczos vector (default True; costs
        O(m · z.size) per step, small beside a mobility product).

    Returns
    -------
    y : numpy.ndarray, shape of z
        ≈ H^{1/2} z, in the units of z times those of H^{1/2}.
    n_iter : int
        Number of products with H performed.
    error_estimate : float
        ‖y_m − y_{m−1}‖ / ‖y_m‖ at the last step (0 at an invariant subspace); not
        converged if it is ≥ tol (a :class:`RuntimeWarning` is issued then).

    Raises
    ------
    MobilityError
        If a Ritz value is negative (H is not positive definite).
    """
    tol = _check_positive(tol, "tol")
    if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
        raise ConfigError("max_iter", f"must be an integer >= 1, got {max_iter!r}")
    z = np.array(z, dtype=np.float64, copy=True)
    if z.size == 0:
        raise ConfigError("z", "must not be empty")
    if not np.all(np.isfinite(z)):
        raise ConfigError("z", "contains NaN or inf")
    shape = z.shape
    zf = z.reshape(-1)
    dim = zf.size
    znorm = float(np.linalg.norm(zf))
    if znorm == 0.0:
        return np.zeros(shape), 0, 0.0
    m_max = min(int(max_iter), dim)
    V = np.empty((m_max, dim))
    alpha = np.empty(m_max)
    beta = np.empty(m_max)
    V[0] = zf / znorm
    c_prev = None
    err = math.inf
    m = 0
    for k in range(m_max):
        w = np.asarray(matvec(V[k].reshape(shape).copy()), dtype=np.float64).reshape(-1)
        if w.size != dim:
            raise ConfigError("matvec", f"returned {w.size} values for an input of {dim}")
        m = k + 1
        alpha[k] = float(V[k] @ w)
        w = w - alpha[k] * V[k]
        if k > 0:
            w -= beta[k - 1] * V[k - 1]
        if reorthogonalize:
            w -= V[:m].T @ (V[:m] @ w)
        beta[k] = float(np.linalg.norm(w))
        c = _sqrt_tridiagonal_e1(alpha[:m], beta[: m - 1])
        if c_prev is not None:
            diff = c.copy()
            diff[:-1] -= c_prev
            err = float(np.linalg.norm(diff) / np.linalg.norm(c))
        c_prev = c
        # invariant subspace: the Krylov space holds the exact answer
        scale = max(abs(alpha[k]), beta[k - 1] if k > 0 else 0.0, 1e-300)
        if beta[k] <= 1e-14 * scale:
            err = 0.0
            break
        if err < tol:
            break
        if m < m_max:
            V[m] = w / beta[k]
    if err >= tol:
        warnings.warn(
            f"lanczos_sqrt_apply: not converged after {m} iterations (relative change {err:.2e} >= tol {tol:.1e})",
            RuntimeWarning,
            stacklevel=2,
        )
    y = znorm * (c_prev @ V[:m])
    return y.reshape(shape), m, err
