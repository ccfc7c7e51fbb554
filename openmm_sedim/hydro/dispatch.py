"""Fast mobility products H·F and a Krylov square root H^{1/2}·z for thermal noise.

Every fast path here has a dense twin in :mod:`openmm_sedim.hydro.tensors` and a test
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
The kernels follow ``docs/conventions.md``:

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
from typing import TYPE_CHECKING, Callable

import numpy as np

from openmm_sedim.hydro import tensors as _dense
from openmm_sedim.units import BEAD_RADIUS, GAMMA0, VISCOSITY
from openmm_sedim.hydro.fmm import FMM_EPS, oseen_apply_fmm, rpy_apply_fmm
from openmm_sedim.hydro import numba_kernels as nk

if TYPE_CHECKING:
    from openmm_sedim.config.params import Mobility, MobilityMethod


#: ``method`` values accepted by :func:`mobility_apply`.
METHODS = ("auto", "dense", "numba", "fmm")

#: Bead count from which ``method="auto"`` uses the numba pair loop instead of the
#: dense build + matvec.  numba is faster at every size: one product at fresh
#: positions (the dense path must rebuild H each time) costs 0.15 / 0.51 / 2.1 /
#: 8.1 ms dense against 0.051 / 0.014 / 0.062 / 0.14 ms numba at 11 / 31 / 62 / 124
#: beads (one core, load ~3: absolute times ~1.5-2x an idle machine's; the 11-bead
#: numba figure is call overhead).  Below this count the dense path is kept only so
#: that tiny test systems never pay numba's cache load (~0.2 s once per process).
#: ``"auto"`` never picks the FMM: numba is faster up to N ~ 2·10⁵ on one core.
AUTO_NUMBA_MIN_BEADS = 8
#: Bead count from which ``threads != 1`` selects the threaded numba kernel.  Below it
#: the serial loop (≤ 0.1 ms) is kept: threads would cost more than they save, and
#: small systems then give the same bits for every thread setting (as the dense path
#: did before numba served them).
PARALLEL_MIN_BEADS = 1000


# --------------------------------------------------------------------------- #
# dispatcher
# --------------------------------------------------------------------------- #
def _check_choice(kind: str, method: str) -> None:
    if kind not in _dense.MOBILITIES:
        raise ValueError(f"hydrodynamics.mobility: unknown mobility {kind!r}; allowed: {', '.join(_dense.MOBILITIES)}")
    if method not in METHODS:
        raise ValueError(f"method: unknown mobility method {method!r}; allowed: {', '.join(METHODS)}")


def _resolve(n: int, method: str, threads: int) -> tuple[str, bool]:
    """The method that ``method`` stands for at ``n`` beads ("auto": numba from
    :data:`AUTO_NUMBA_MIN_BEADS` beads when importable, else dense), and whether the threaded
    numba kernel runs (``threads`` ≠ 1 from :data:`PARALLEL_MIN_BEADS` beads)."""
    if method == "auto":
        method = "numba" if (nk.HAVE_NUMBA and n >= AUTO_NUMBA_MIN_BEADS) else "dense"
    return method, threads != 1 and n >= PARALLEL_MIN_BEADS


def mobility_apply(
    pos: np.ndarray,
    forces: np.ndarray,
    kind: Mobility = "rpy",
    method: MobilityMethod = "auto",
    eps: float = FMM_EPS,
    radius: float = BEAD_RADIUS,
    threads: int = 1,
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
    radius : float
        Bead radius a [b] of ``"rpy"`` and ``"oseen"`` (see
        :func:`openmm_sedim.hydro.tensors.oseen_parameters`); not used by ``"free"``.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        Bead velocities [κ/(γ₀b²)].
    """
    _check_choice(kind, method)
    if kind == "free":
        p, f = nk._check_pair(pos, forces)
        return f / GAMMA0
    try:
        n = len(pos)
    except TypeError:  # not a sequence: the input checks below say so
        n = 0
    path, parallel = _resolve(n, method, threads)
    if path == "dense":
        p, f = nk._check_pair(pos, forces)
        return _dense.apply_mobility(p, f, kind, radius)
    if kind == "rpy":
        if path == "numba":
            return nk.rpy_apply(pos, forces, a=radius, parallel=parallel, threads=threads)
        return rpy_apply_fmm(pos, forces, a=radius, eps=eps)
    g, b = _dense.oseen_parameters(radius)
    if path == "numba":
        return nk.oseen_apply(pos, forces, gamma0=g, b=b, parallel=parallel, threads=threads)
    return oseen_apply_fmm(pos, forces, gamma0=g, b=b, eps=eps)


def mobility_product(
    n: int,
    kind: Mobility = "rpy",
    method: MobilityMethod = "auto",
    eps: float = FMM_EPS,
    radius: float = BEAD_RADIUS,
    threads: int = 1,
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """:func:`mobility_apply` for a fixed system of ``n`` beads, its choices made once.

    Returns ``product(pos, forces)``.  For the numba paths (the default from
    :data:`AUTO_NUMBA_MIN_BEADS` beads) it calls the kernels directly, without
    :func:`mobility_apply`'s per-call checks and choices (the same bits, ~7 µs less a call: a
    velocity of a 31-bead filament costs ~24 µs in all), so the caller must pass float64 arrays of
    shape (n, 3) with finite entries, as :class:`~openmm_sedim.engine.dynamics.Dynamics` does; the
    other paths call :func:`mobility_apply` as it is.  The arguments are checked here, with the
    errors of :func:`mobility_apply`.
    """
    _check_choice(kind, method)
    resolved, parallel = _resolve(n, method, threads)
    if kind == "free" or resolved != "numba" or not nk.HAVE_NUMBA:
        return functools.partial(mobility_apply, kind=kind, method=method, eps=eps, radius=radius, threads=threads)
    if kind == "rpy":
        a = nk._check_positive(radius, "radius")
        return functools.partial(nk.rpy_product, a=a, eta=VISCOSITY, parallel=parallel, threads=threads)
    g, b = _dense.oseen_parameters(radius)
    return functools.partial(nk.oseen_product, gamma0=float(g), b=float(b), parallel=parallel, threads=threads)
