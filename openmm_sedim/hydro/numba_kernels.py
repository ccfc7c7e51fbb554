"""Matrix-free numba pair-loop products H·F (RPY, Oseen) and numba dense RPY blocks.

Each has the dense twin :func:`openmm_sedim.hydro.tensors.apply_mobility`, held equal in tests.
"""

from __future__ import annotations

import functools
import math
import os
import warnings

import numpy as np

from openmm_sedim.hydro import tensors as _dense
from openmm_sedim.units import BEAD_RADIUS, BOND_LENGTH, GAMMA0, VISCOSITY

try:  # numba is a hard dependency, but keep the package importable without it
    import numba as _numba
    from numba import njit, prange

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only where numba is absent
    _numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False
    prange = range  # type: ignore[misc]

    def njit(*args, **kwargs):  # type: ignore[no-redef]  # noqa: D401 - a no-op stand-in for numba.njit
        """Stand-in for ``numba.njit`` that returns the function unchanged."""
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f

_warned_no_numba = False


# --------------------------------------------------------------------------- #
# input checks
# --------------------------------------------------------------------------- #
def _as_array_n3(x, name: str, copy: bool = True) -> np.ndarray:
    """A float64, C-contiguous *copy* of ``x`` with shape (n, 3) (``copy=False``: ``x`` itself when
    it already is one, for callers that only read it); errors name ``name``."""
    try:
        arr = np.array(x, dtype=np.float64, order="C", copy=True if copy else None)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a real array of shape (n, 3): {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: must have shape (n, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def _check_pair(pos, forces, copy: bool = True) -> tuple[np.ndarray, np.ndarray]:
    p = _as_array_n3(pos, "pos", copy)
    f = _as_array_n3(forces, "forces", copy)
    if f.shape != p.shape:
        raise ValueError(f"forces: shape {f.shape} does not match pos shape {p.shape}")
    return p, f


def _check_positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a positive number, got {value!r}") from None
    if not (v > 0.0 and math.isfinite(v)):
        raise ValueError(f"{name}: must be a positive finite number, got {value!r}")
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


#: ``OMP_WAIT_POLICY`` set (unless already in the environment) before numba starts its OpenMP
#: threads: idle workers then sleep instead of spinning.  Spinning workers take the second core
#: from everything between two products (the OpenMM force call, the block LUs and solves): 100
#: filaments × 31 beads on 2 cores ran ~5 % faster with it (``run.threads = 2``, /tmp probe,
#: 3 × 3 interleaved runs, 0.578 s against 0.607 s).  The products themselves keep their speed
#: (1.90–1.98× on 2 threads at 3100 beads either way); below
#: :data:`~openmm_sedim.hydro.dispatch.PARALLEL_MIN_BEADS` the serial kernel runs anyway.
OMP_WAIT_POLICY = "PASSIVE"


@functools.lru_cache(maxsize=None)
def _parallel_kernels():
    """Threaded twins of the serial kernels, compiled on first request.

    Each pair is still visited once: ``prange`` runs over T threads, thread t takes the
    rows i whose block ⌊i/T⌋ is even with i mod T = t, or odd with i mod T = T − 1 − t
    (a zigzag that balances the triangular work), accumulates into its own (3, n)
    buffer with the serial row kernels, and the T buffers are summed in a fixed order.
    The result depends on T only through that order (≤ 1e-15 relative).

    Sets :data:`OMP_WAIT_POLICY` first (only effective before the OpenMP runtime starts, which
    numba does at its first threaded launch; an ``OMP_WAIT_POLICY`` already set is kept).
    """
    os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)

    @njit(cache=True, fastmath=False, parallel=True, error_model="numpy")
    def rpy_rows(P, Fc, a, eta, outs, scratch):  # pragma: no cover - compiled
        T = outs.shape[0]
        n = P.shape[1]
        for t in prange(T):
            out = outs[t]
            sc = scratch[t]
            out[:, :] = 0.0
            for i in range(n - 1):
                r = i % T
                if (r if (i // T) % 2 == 0 else T - 1 - r) != t:
                    continue
                _rpy_row(P, Fc, out, sc, i, a, eta)
                sx, sy, sz = _row_sum(sc, i)
                out[0, i] += sx
                out[1, i] += sy
                out[2, i] += sz
        return 0

    @njit(cache=True, fastmath=False, parallel=True, error_model="numpy")
    def oseen_rows(P, Fc, gamma0, b, outs, scratch):  # pragma: no cover - compiled
        T = outs.shape[0]
        n = P.shape[1]
        bad = np.full(T, -1, dtype=np.int64)
        for t in prange(T):
            out = outs[t]
            sc = scratch[t]
            out[:, :] = 0.0
            for i in range(n - 1):
                r = i % T
                if (r if (i // T) % 2 == 0 else T - 1 - r) != t:
                    continue
                if _oseen_row(P, Fc, out, sc, i, gamma0, b) > 0:
                    if bad[t] < 0:
                        bad[t] = i
                    continue
                sx, sy, sz = _row_sum(sc, i)
                out[0, i] += sx
                out[1, i] += sy
                out[2, i] += sz
        first = -1
        for t in range(T):
            if bad[t] >= 0 and (first < 0 or bad[t] < first):
                first = bad[t]
        return first

    return rpy_rows, oseen_rows


def usable_cpus() -> int:
    """Cores this process may use (its affinity mask where the OS has one, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS, Windows
        return os.cpu_count() or 1


def resolve_threads(threads: int) -> int:
    """The thread count that ``run.threads`` (or a ``threads`` argument) stands for: itself when
    positive, every usable core (:func:`usable_cpus`) for 0 — the one reading of 0 for the numba
    products here and the block solver's thread pool (:mod:`openmm_sedim.engine.linsolve`)."""
    threads = int(threads)
    return threads if threads > 0 else usable_cpus()


def _threads(threads: int) -> int:
    """Numba threads for a product: :func:`resolve_threads`, at most numba's maximum (``NUMBA_NUM_THREADS``)."""
    top = _numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # set by numba at import
    return min(resolve_threads(threads), top)


def _run_parallel(kernel, P, Fc, c1, c2, threads: int):
    T = _threads(threads)
    outs = np.empty((T,) + P.shape)
    scratch = np.empty((T,) + P.shape)
    prev = _numba.get_num_threads()
    _numba.set_num_threads(T)
    try:
        flag = kernel(P, Fc, c1, c2, outs, scratch)
    finally:
        _numba.set_num_threads(prev)
    return outs.sum(axis=0), flag


# --------------------------------------------------------------------------- #
# public numba products
# --------------------------------------------------------------------------- #
def rpy_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    a: float = BEAD_RADIUS,
    eta: float = VISCOSITY,
    parallel: bool = False,
    threads: int = 0,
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
        Use the threaded kernel (numba threads, each pair still visited once, one
        output buffer per thread) instead of the serial loop.  Default False (one core).
    threads : int
        Threads of the parallel kernel (0: numba's default; 1: the serial kernel).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].  Memory O(n), time O(n²).
    """
    p, f = _check_pair(pos, forces, copy=False)  # read only: the kernels take transposed copies
    a = _check_positive(a, "a")
    eta = _check_positive(eta, "eta")
    if not HAVE_NUMBA:
        _fallback_warning()
        return (_dense.rpy_tensor(p, a=a, eta=eta) @ f.reshape(-1)).reshape(f.shape)
    return rpy_product(p, f, a, eta, parallel, threads)


def rpy_product(p: np.ndarray, f: np.ndarray, a: float, eta: float, parallel: bool = False,
                threads: int = 0) -> np.ndarray:
    """:func:`rpy_apply` without its input checks, for a caller that has made them once: ``p`` and
    ``f`` float64 arrays of one shape (n, 3), finite, ``a`` and ``eta`` positive floats, numba
    importable (the same kernels and bits; ~6 µs less a call at 31 beads, a third of the call)."""
    P, Fc = np.ascontiguousarray(p.T), np.ascontiguousarray(f.T)
    if parallel and threads != 1:
        out, _ = _run_parallel(_parallel_kernels()[0], P, Fc, a, eta, threads)
        out += Fc / (6.0 * math.pi * eta * a)  # the self term
        return out.T.copy()
    out = np.empty_like(P)
    _rpy_kernel(P, Fc, a, eta, out, np.empty_like(P))
    return out.T.copy()


def oseen_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    gamma0: float = GAMMA0,
    b: float = BOND_LENGTH,
    parallel: bool = False,
    threads: int = 0,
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
    threads : int
        Threads of the parallel kernel (0: numba's default; 1: the serial kernel).

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].

    Raises
    ------
    ValueError
        If two beads coincide (r = 0), where the Oseen tensor diverges.
    """
    p, f = _check_pair(pos, forces, copy=False)  # read only: the kernels take transposed copies
    gamma0 = _check_positive(gamma0, "gamma0")
    b = _check_positive(b, "b")
    if not HAVE_NUMBA:
        _fallback_warning()
        return (_dense.oseen_tensor(p, gamma0=gamma0, b=b) @ f.reshape(-1)).reshape(f.shape)
    return oseen_product(p, f, gamma0, b, parallel, threads)


def oseen_product(p: np.ndarray, f: np.ndarray, gamma0: float, b: float, parallel: bool = False,
                  threads: int = 0) -> np.ndarray:
    """:func:`oseen_apply` without its input checks (as :func:`rpy_product`); still raises the
    ``ValueError`` of coincident beads, which only the kernel can see."""
    P, Fc = np.ascontiguousarray(p.T), np.ascontiguousarray(f.T)
    if parallel and threads != 1:
        out, bad = _run_parallel(_parallel_kernels()[1], P, Fc, gamma0, b, threads)
        out += Fc / gamma0  # the self term
        out = out.T.copy()
    else:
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
        raise ValueError(f"pos: must have shape (m, n, 3), got {X.shape}")
    a = _check_positive(a, "a")
    eta = _check_positive(eta, "eta")
    if not HAVE_NUMBA:
        _fallback_warning()
        return _dense.rpy_tensor(X, a, eta)
    m, n, _ = X.shape
    out = np.empty((m, 3 * n, 3 * n))
    _rpy_blocks_kernel(X, a, eta, out)
    return out
