"""The linear solves of the linearly implicit integrators: (I + g H_kk K_k) x = b.

:class:`~openmm_sedim.engine.integrators.RosenbrockW`,
:class:`~openmm_sedim.engine.integrators.ThetaMaruyama` and
:class:`~openmm_sedim.engine.bdf.BDF` hold one of these solvers (composition):
``jacobian(dyn, pos)`` fixes the matrix at the positions ``pos``, ``refactor(g)``
factors it at the scalar g (γh for Rosenbrock, h/2 for θ = ½, h/α_k for BDF;
``factor(dyn, pos, g)`` does both), ``solve(rhs)`` returns x for a right-hand
side of shape (n, 3).  BDF keeps one Jacobian over many steps and refactors
only when g changes.  The matrix is block-diagonal over the
flexible filaments (H_kk the filament's self mobility, K_k the Hessian of its
bond + bending energy); the rows of frozen and rigid filaments are the identity.

* :class:`DirectSolver` — dense blocks, LU-factored in one batched call: the
  reference.  Memory O(N²) per filament.
* :class:`KrylovSolver` — matrix-free: restarted GMRES on the product
  x ↦ x + g H_kk (K_k x) with the package's mobility product (numba pair loop,
  O(N) memory) and the sparse K_k, right-preconditioned by the banded LU (LAPACK
  gbtrf) of I + g H_loc K_k, where H_loc keeps the mobility blocks of the
  :data:`PRECONDITIONER_REACH` nearest neighbours on each side (block bandwidth of
  H_loc K: reach + 2, so the factor is O(N reach²) in time, O(N reach) in memory;
  :func:`banded_product` forms it in band storage).  The operator is formed at every
  :meth:`~KrylovSolver.jacobian`; the preconditioner is kept over Jacobian updates
  and changes of g by the rule of :data:`PRECONDITIONER_MAX_DRIFT` (it only speeds
  GMRES up, the solution is the current operator's to the GMRES tolerance) and is
  part of the integrator's checkpoint state (:meth:`~KrylovSolver.get_state`).
  Stops when the RMS residual per coordinate is below ``atol`` (the integrator
  passes a fraction of its local error tolerance, divided by the step); one
  iteration costs one mobility product.  No dense 3N×3N matrix is built.

:func:`make_linear_solver` picks the Krylov solver for filaments of at least
:data:`~openmm_sedim.engine.dynamics.LONG_FILAMENT_BEADS` beads whose mobility
product is matrix-free; ``tests/test_linsolve.py`` holds the two equal.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import scipy.linalg as sla

from openmm_sedim.engine.dynamics import LONG_FILAMENT_BEADS, bonded_hessian_csr, bonded_hessian_sparse
from openmm_sedim.hydro import tensors as mob
from openmm_sedim.hydro.numba_kernels import njit, resolve_threads

if TYPE_CHECKING:
    from openmm_sedim.config.params import MobilityMethod

#: ``linear_solver`` values accepted by :func:`make_linear_solver`.
LINEAR_SOLVERS = ("auto", "direct", "krylov")
#: Neighbours on each side whose mobility blocks the banded preconditioner keeps.
#: Iterations to a relative residual of 1e-8 (N = 300, B = 1000, g = 0.1 … 30):
#: 76–102 with nearest neighbours only, 12–15 with 4, 8–9 with 8, 5–6 with 16
#: (``scripts/bench_scaling.py --krylov``); the banded LU costs O(N reach²).
PRECONDITIONER_REACH = 8
#: GMRES restart length and the total iteration cap of one solve.
GMRES_RESTART = 40
GMRES_MAX_ITER = 400
#: The preconditioner is kept over Jacobian updates and changes of g (GMRES solves the current
#: operator with any preconditioner, so the solution changes only within its tolerance):
#: H_loc K is rebuilt at the current positions when its :meth:`KrylovSolver.drift` exceeds
#: PRECONDITIONER_MAX_DRIFT, or when a solve since it was built took more than
#: PRECONDITIONER_MAX_ITERATIONS iterations; its LU is redone when g leaves
#: [g_P / PRECONDITIONER_G_RATIO, g_P × PRECONDITIONER_G_RATIO] (g_P: the g of the LU).
#: One filament, B = 1000, ROS2 tol 1e-4, N = 1000, steady (h ≈ 94;
#: ``scripts/bench_scaling.py``'s ``implicit_step_cost(1, 1000, 3.0)`` with this constant set):
#: a step costs 7.6 products with MAX_DRIFT = 1 (4.6 product calls), 9.8 with 0.1, 8.9 with 10,
#: 13.4 rebuilding at every step (4.5 calls).
PRECONDITIONER_MAX_DRIFT = 1.0
PRECONDITIONER_MAX_ITERATIONS = 10
PRECONDITIONER_G_RATIO = 2.0
#: The keys of :meth:`KrylovSolver.get_state` (the checkpoint holds them with the integrator's state).
PRECONDITIONER_STATE = ("precond_pos", "precond_g", "precond_slow")


_getrf, _getrs, _gbtrf, _gbtrs = sla.get_lapack_funcs(("getrf", "getrs", "gbtrf", "gbtrs"), dtype=np.float64)

#: Blocks from which :class:`DirectSolver` splits the product H_kk K_k and the LU factorizations
#: (getrf; both release the GIL) over the threads of ``run.threads``, in contiguous ranges of blocks,
#: each block computed as in one thread (the same bits).  Below it a hand-off to a thread costs about
#: as much as a block (~50 µs for 93 × 93).
THREADED_MIN_BLOCKS = 8


@functools.lru_cache(maxsize=None)
def _pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="openmm_sedim-linsolve")


def _threads_of(dyn) -> int:
    """Threads of ``dyn``'s block work (``run.threads`` read by :func:`~openmm_sedim.hydro.numba_kernels.resolve_threads`)."""
    return resolve_threads(getattr(dyn, "threads", 1))


def run_blocks(work: Callable[[int, int], None], n: int, threads: int) -> None:
    """Call ``work(lo, hi)`` on contiguous ranges covering blocks 0 … n − 1: in this thread alone when
    threads == 1 or n < :data:`THREADED_MIN_BLOCKS`, else on min(threads, n) ranges of near-equal size,
    the first in this thread and the others in a thread pool (``work`` must release the GIL to gain)."""
    if threads <= 1 or n < THREADED_MIN_BLOCKS:
        work(0, n)
        return
    T = min(int(threads), n)
    edges = [n * t // T for t in range(T + 1)]
    futures = [_pool(T - 1).submit(work, edges[t], edges[t + 1]) for t in range(1, T)]
    work(edges[0], edges[1])
    for f in futures:
        f.result()


@functools.lru_cache(maxsize=8)
def _diagonal(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The index arrays of the diagonal of an n × n matrix, made once (read only)."""
    i = np.arange(n)
    i.setflags(write=False)
    return i, i


@njit(cache=True, nogil=True, fastmath=False)
def _csr_times_blocks(indptr, indices, data, H, out, lo, hi):  # pragma: no cover - compiled
    """out[k] = K_k H_k for the blocks k = lo … hi − 1, with K = diag(K_0, K_1, …) in CSR form
    (n = H.shape[1] rows per block) and H of shape (blocks, n, n): each row of out is the sum of
    the rows of H that the row of K selects, in the order of K's entries."""
    n = H.shape[1]
    for k in range(lo, hi):
        base = k * n
        for i in range(n):
            row = out[k, i]
            for x in range(n):
                row[x] = 0.0
            for p in range(indptr[base + i], indptr[base + i + 1]):
                h = H[k, indices[p] - base]
                v = data[p]
                for x in range(n):
                    row[x] += v * h[x]
    return 0


class LinearSolveError(RuntimeError):
    """The iterative solve did not reach its tolerance within :data:`GMRES_MAX_ITER` iterations."""


class DirectSolver:
    """Dense per-filament blocks M_k = I + g H_kk K_k, LU-factored in one batched call per :meth:`refactor`."""

    name = "direct"

    def __init__(self):
        self.g: float | None = None
        self.n_jacobian = 0
        self.n_factor = 0
        self.n_solve = 0
        self.n_iterations = 0  # no iterations: kept for a uniform report
        self._HK = None
        self._KH: np.ndarray | None = None  # the buffer of K_k H_kk, reused by every jacobian() of the same shape
        self._lu = None
        self._threads = 1  # of the blocks (run_blocks), from the Dynamics of the last jacobian()

    def factor(self, dyn, pos: np.ndarray, g: float) -> None:
        """:meth:`jacobian` at ``pos``, then :meth:`refactor` at ``g``."""
        self.jacobian(dyn, pos)
        self.refactor(g)

    def jacobian(self, dyn, pos: np.ndarray) -> None:
        """Form the blocks H_kk K_k at ``pos`` (kept for later :meth:`refactor` calls).

        H_kk and K_k are symmetric, so H_kk K_k = (K_k H_kk)ᵀ: the product is formed as K_k H_kk
        from the sparse K (:func:`~openmm_sedim.engine.dynamics.bonded_hessian_csr`, ≤ 15 entries
        per row) into a buffer kept between calls, and held as the transposed view, which is the
        column-major layout LAPACK factors without a copy."""
        self.n_jacobian += 1
        self._idx = dyn.flexible_index
        self._all_flexible = len(self._idx) == dyn.model.n_beads
        self._threads = _threads_of(dyn)
        self._HK = None
        if dyn.flexible:
            H = np.ascontiguousarray(dyn.flexible_mobility(pos), dtype=np.float64)
            pos = np.asarray(pos, dtype=np.float64)
            data, indices, indptr = bonded_hessian_csr(pos if self._all_flexible else pos[self._idx], dyn.model.beads,
                                                       dyn.k_bond, dyn.kappa, dyn.bending_form)
            if self._KH is None or self._KH.shape != H.shape:
                self._KH = np.empty(H.shape)
            KH = self._KH

            def product(lo: int, hi: int) -> None:
                _csr_times_blocks(indptr, indices, data, H, KH, lo, hi)

            run_blocks(product, len(KH), self._threads)
            self._HK = KH.transpose(0, 2, 1)

    def refactor(self, g: float) -> None:
        """LU-factor I + g H_kk K_k with the blocks of the last :meth:`jacobian`."""
        self.g = float(g)
        self.n_factor += 1
        self._lu = None
        if self._HK is None:
            return
        HK, g = self._HK, self.g
        diag = _diagonal(HK.shape[-1])
        # M_k = I + g H_kk K_k, LAPACK getrf per block, as scipy.linalg.lu_factor calls it, without its
        # batch wrapper (the same factors; 1.2-2.2x less time for 1-100 blocks of 93 x 93); column-major,
        # as getrs reads them
        lu: list[Any] = [None] * len(HK)
        piv: list[Any] = [None] * len(HK)

        def factor(lo: int, hi: int) -> None:
            for k in range(lo, hi):
                M = HK[k] * g  # column-major, as HK[k] is
                M[diag] += 1.0  # + I (3x faster than M += eye on a column-major M)
                lu[k], piv[k] = _getrf(M, overwrite_a=1)[:2]

        run_blocks(factor, len(HK), self._threads)
        self._lu = (lu, piv)

    def restore(self, dyn, pos: np.ndarray, g: float | None) -> None:
        """The state of a checkpoint: :meth:`jacobian` at ``pos``, then :meth:`refactor` at ``g`` (if not None)."""
        self.jacobian(dyn, pos)
        if g is not None:
            self.refactor(g)

    def get_state(self) -> dict:
        """Nothing beyond the operator: the factors are a function of (pos, g)."""
        return {}

    def set_state(self, state: dict) -> None:
        """Nothing to keep (see :meth:`get_state`)."""

    def solve(self, rhs: np.ndarray, atol: float | None = None) -> np.ndarray:
        """x with M x = rhs (exact up to round-off; ``atol`` is ignored)."""
        self.n_solve += 1
        out = np.array(rhs, dtype=np.float64, copy=True)
        if self._lu is not None:
            lu, piv = self._lu
            # the flexible rows: a view of out when every bead is flexible, else a copy written back below
            b = (out if self._all_flexible else out[self._idx]).reshape(len(lu), lu[0].shape[0])
            # LAPACK getrs per block, as scipy.linalg.lu_solve calls it, without its per-call batch wrapper
            # (one thread: a block's substitution, ~8 µs for 93 × 93, is mostly the wrapper, which holds
            # the GIL; on 2 threads 100 blocks took longer than on one)
            for k in range(len(lu)):
                b[k] = _getrs(lu[k], piv[k], b[k])[0]
            if not self._all_flexible:
                out[self._idx] = b.reshape(-1, 3)
        return out


class KrylovSolver:
    """Preconditioned GMRES on the matrix-free product (see the module docstring)."""

    name = "krylov"

    def __init__(self, reach: int = PRECONDITIONER_REACH, restart: int = GMRES_RESTART, max_iter: int = GMRES_MAX_ITER):
        self.reach = int(reach)
        self.restart = int(restart)
        self.max_iter = int(max_iter)
        self.g: float | None = None
        self.n_jacobian = 0
        self.n_factor = 0
        self.n_solve = 0
        self.n_iterations = 0  # total GMRES iterations (= mobility products) over all solves
        self.last_iterations = 0
        self.n_band = 0  # builds of the preconditioner's H_loc K
        self.n_lu = 0  # LU factorizations of the preconditioner
        self._HK_loc: Any = None  # H_loc K in LAPACK band storage (gbtrf's layout)
        self._kl = 0  # its half-bandwidth
        self._P: Any = None  # (lu, piv) of I + g_P H_loc K
        self._P_pos: Any = None  # flexible positions of H_loc K
        self._P_g: Any = None  # g of the LU
        self._P_mu = 0.0  # self mobility at the build (for drift())
        self._P_slow = False  # a solve since the last build took more than PRECONDITIONER_MAX_ITERATIONS
        self._pending: Any = None  # preconditioner state from set_state(), built at the next jacobian()

    def factor(self, dyn, pos: np.ndarray, g: float) -> None:
        """:meth:`jacobian` at ``pos``, then :meth:`refactor` at ``g``."""
        self.jacobian(dyn, pos)
        self.refactor(g)

    def jacobian(self, dyn, pos: np.ndarray) -> None:
        """Fix the operator at ``pos`` (the sparse K_k and the positions of the mobility
        product); rebuild the preconditioner's H_loc K_k at ``pos`` when the rule says so."""
        self.n_jacobian += 1
        self._operator(dyn, pos)
        if self._pending is not None:
            self._restore_preconditioner()

    def refactor(self, g: float) -> None:
        """Set g of the operator I + g H K; rebuild or refactor the preconditioner by the
        rule of :data:`PRECONDITIONER_MAX_DRIFT` (the operator itself is matrix-free)."""
        self.g = float(g)
        self.n_factor += 1
        if not self._dyn.flexible:
            return
        if self._HK_loc is None or self._P_slow or self.drift(self.g) > PRECONDITIONER_MAX_DRIFT:
            self._build_band()
            self._factor_preconditioner(self.g)
        elif not self._P_g / PRECONDITIONER_G_RATIO <= self.g <= self._P_g * PRECONDITIONER_G_RATIO:
            self._factor_preconditioner(self.g)

    def drift(self, g: float) -> float:
        """How far the kept H_loc K is from the operator's positions: g μ₀ k_b times the largest
        change of a bond direction or of a bond length (μ₀ the self mobility).  Either change
        moves the stiff bond blocks of K by ~k_b × it, an error of g μ₀ k_b × it in the
        preconditioned operator (the stiff modes have eigenvalues ~g μ₀ k_b); translations do
        not count."""
        N = self._dyn.model.beads
        b = np.diff(self._pos[self._idx].reshape(-1, N, 3), axis=1)
        bp = np.diff(self._P_pos.reshape(-1, N, 3), axis=1)
        lb, lp = np.linalg.norm(b, axis=2), np.linalg.norm(bp, axis=2)
        if not lb.size:
            return 0.0
        turn = float(np.max(np.linalg.norm(b / lb[..., None] - bp / lp[..., None], axis=2)))
        return g * self._P_mu * self._dyn.k_bond * max(turn, float(np.max(np.abs(lb - lp))))

    # ------------------------------------------------------------------ preconditioner
    def _drop_preconditioner(self) -> None:
        """Forget the kept H_loc K and its LU (the next :meth:`refactor` builds them anew)."""
        self._HK_loc = self._P = self._P_pos = self._P_g = None

    def _operator(self, dyn, pos: np.ndarray) -> None:
        if getattr(self, "_dyn", dyn) is not dyn:  # another system: nothing of the old preconditioner applies
            self._drop_preconditioner()
        self._dyn = dyn
        self._idx = dyn.flexible_index
        self._pos = np.array(pos, dtype=np.float64, copy=True)
        if not dyn.flexible:
            self._drop_preconditioner()
            return
        N = dyn.model.beads
        x = self._pos[self._idx]
        self._K = bonded_hessian_sparse(x, N, dyn.k_bond, dyn.kappa, dyn.bending_form)
        sl = dyn.model.filament_slices()
        self._single = dyn.model.n_filaments == 1
        self._slices = [sl[k] for k in dyn.flexible]
        if self._P_pos is not None and self._P_pos.shape != x.shape:
            self._drop_preconditioner()

    def _build_band(self, x: np.ndarray | None = None) -> None:
        """H_loc K_k at the flexible positions ``x`` (default: the operator's); the LU is due."""
        dyn = self._dyn
        N = dyn.model.beads
        K = self._K
        if x is None:
            x = self._pos[self._idx]
        else:
            K = bonded_hessian_sparse(x, N, dyn.k_bond, dyn.kappa, dyn.bending_form)
        band = mob.chain_band_blocks(x, N, dyn.mobility, self.reach, dyn.radius)
        self._P_mu = float(np.max(band[0][..., 0, 0]))
        self._HK_loc, self._kl = banded_product(band, K)
        self._P_pos = np.array(x, copy=True)
        self._P_g = None
        self._P = None
        self._P_slow = False
        self.n_band += 1

    def _factor_preconditioner(self, g: float) -> None:
        """Banded LU (LAPACK gbtrf) of I + g H_loc K."""
        kl = self._kl
        ab = g * self._HK_loc
        ab[2 * kl] += 1.0
        lu, piv, info = _gbtrf(ab, kl, kl, overwrite_ab=1)
        if info != 0:
            raise LinearSolveError(f"the preconditioner I + g H_loc K is singular (gbtrf info {info}) at g = {g:g}")
        self._P = (lu, piv)
        self._P_g = float(g)
        self.n_lu += 1

    def _restore_preconditioner(self) -> None:
        st, self._pending = self._pending, None
        if st.get("precond_pos") is None or not self._dyn.flexible:
            return
        self._build_band(np.asarray(st["precond_pos"], dtype=np.float64))
        if st.get("precond_g") is not None:
            self._factor_preconditioner(float(st["precond_g"]))
        self._P_slow = bool(st.get("precond_slow", False))

    def restore(self, dyn, pos: np.ndarray, g: float | None) -> None:
        """Rebuild the state of a checkpoint: the operator at ``pos`` and ``g``, the
        preconditioner from :meth:`set_state` (no rebuild rule applied)."""
        self._operator(dyn, pos)
        if self._pending is not None:
            self._restore_preconditioner()
        if g is not None:
            self.g = float(g)
            if dyn.flexible and self._P is None:  # a state without the preconditioner's: build it here
                self._build_band()
                self._factor_preconditioner(self.g)

    def get_state(self) -> dict:
        """What the next solves depend on besides the operator: the positions of H_loc K,
        g of its LU and the pending-rebuild flag (flat, for the integrator's checkpoint state)."""
        if self._pending is not None:
            return dict(self._pending)
        return {"precond_pos": None if self._P_pos is None else self._P_pos.copy(), "precond_g": self._P_g,
                "precond_slow": self._P_slow}

    def set_state(self, state: dict) -> None:
        """Keep ``get_state()`` output; the preconditioner is built from it at the next
        :meth:`jacobian` or :meth:`restore`."""
        self._pending = {k: state.get(k) for k in PRECONDITIONER_STATE}
        self._drop_preconditioner()
        self._P_slow = False

    # ------------------------------------------------------------------ operator
    def _mobility(self, F: np.ndarray) -> np.ndarray:
        """H_kk F_k of every flexible filament, F of shape (n_flexible_beads, 3)."""
        dyn = self._dyn
        if self._single:
            return dyn.apply_mobility(self._pos, F)
        from openmm_sedim.hydro.dispatch import mobility_apply

        method: MobilityMethod = "auto" if dyn.method == "dense" else dyn.method
        out = np.empty_like(F)
        N = dyn.model.beads
        for j, s in enumerate(self._slices):
            part = slice(j * N, (j + 1) * N)
            out[part] = F[part] if dyn.mobility == "free" else mobility_apply(self._pos[s], F[part], dyn.mobility, method, radius=dyn.radius, threads=dyn.threads)
        return out

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(I + g H K) x for a flat vector over the flexible beads."""
        F = (self._K @ x).reshape(-1, 3)
        return x + self.g * self._mobility(F).reshape(-1)

    def precondition(self, r: np.ndarray) -> np.ndarray:
        """(I + g H_loc K)⁻¹ r for a flat vector over the flexible beads."""
        lu, piv = self._P
        return _gbtrs(lu, self._kl, self._kl, r, piv)[0]

    # ------------------------------------------------------------------ solve
    def solve(self, rhs: np.ndarray, atol: float | None = None) -> np.ndarray:
        """x with (I + g H K) x = rhs to an RMS residual per coordinate ≤ ``atol``
        (default 1e-10 × the RMS of ``rhs``).  Raises :class:`LinearSolveError` when
        GMRES does not converge within ``max_iter`` iterations."""
        self.n_solve += 1
        out = np.array(rhs, dtype=np.float64, copy=True)
        if not len(self._idx):
            return out
        b = out[self._idx].reshape(-1)
        n = b.size
        if atol is None:
            atol = 1e-10 * math.sqrt(float(b @ b) / n)
        x, its = gmres(self.apply, self.precondition, b, atol * math.sqrt(n), self.restart, self.max_iter)
        self.last_iterations = its
        self.n_iterations += its
        if its > PRECONDITIONER_MAX_ITERATIONS:
            self._P_slow = True
        out[self._idx] = x.reshape(-1, 3)
        return out


def gmres(apply, precondition, b: np.ndarray, atol: float, restart: int = GMRES_RESTART,
          max_iter: int = GMRES_MAX_ITER) -> tuple[np.ndarray, int]:
    """Right-preconditioned restarted GMRES (modified Gram–Schmidt, Givens rotations).

    Solves A x = b with ``apply(v) = A v`` and ``precondition(v) ≈ A⁻¹ v`` from x₀ = 0
    until ‖b − A x‖₂ ≤ ``atol``.  Returns (x, iterations); raises
    :class:`LinearSolveError` past ``max_iter`` iterations.  Deterministic: the same
    inputs give the same bits.
    """
    x = np.zeros_like(b)
    r = b.copy()
    beta = float(np.linalg.norm(r))
    its = 0
    while beta > atol:
        m = restart
        V = np.empty((m + 1, b.size))
        Z = np.empty((m, b.size))
        Hh = np.zeros((m + 1, m))
        cs, sn = np.zeros(m), np.zeros(m)
        gvec = np.zeros(m + 1)
        gvec[0] = beta
        V[0] = r / beta
        k = 0
        for j in range(m):
            if its >= max_iter:
                break
            its += 1
            Z[j] = precondition(V[j])
            w = apply(Z[j])
            for i in range(j + 1):
                Hh[i, j] = float(w @ V[i])
                w -= Hh[i, j] * V[i]
            Hh[j + 1, j] = float(np.linalg.norm(w))
            if Hh[j + 1, j] > 0.0:
                V[j + 1] = w / Hh[j + 1, j]
            for i in range(j):  # earlier rotations on the new column
                t = cs[i] * Hh[i, j] + sn[i] * Hh[i + 1, j]
                Hh[i + 1, j] = -sn[i] * Hh[i, j] + cs[i] * Hh[i + 1, j]
                Hh[i, j] = t
            d = math.hypot(Hh[j, j], Hh[j + 1, j])
            cs[j], sn[j] = (1.0, 0.0) if d == 0.0 else (Hh[j, j] / d, Hh[j + 1, j] / d)
            Hh[j, j] = d
            Hh[j + 1, j] = 0.0
            gvec[j + 1] = -sn[j] * gvec[j]
            gvec[j] = cs[j] * gvec[j]
            k = j + 1
            if abs(gvec[j + 1]) <= atol or Hh[j, j] == 0.0:
                break
        if k == 0:
            break
        y = sla.solve_triangular(Hh[:k, :k], gvec[:k], check_finite=False)
        x += y @ Z[:k]
        if abs(gvec[k]) <= atol:
            return x, its
        if its >= max_iter:
            raise LinearSolveError(f"GMRES: residual {abs(gvec[k]):.3g} > {atol:.3g} after {its} iterations")
        r = b - apply(x)  # restart from the true residual
        beta = float(np.linalg.norm(r))
    return x, its


def banded_product(band: list[np.ndarray], K) -> tuple[np.ndarray, int]:
    """H_loc K in LAPACK band storage (gbtrf's layout, kl extra rows on top), and kl.

    ``band`` are the mobility blocks H_{i,i+d}, d = 0 … R, of m chains of N beads
    (:func:`~openmm_sedim.hydro.tensors.chain_band_blocks`, shape (m, N − d, 3, 3)); K is
    sparse, block-diagonal over the chains with block bandwidth ≤ 2 (the bonded Hessian).
    The product has block bandwidth W = R + 2, so kl = 3W + 2.  Each of the 2R + 1 block
    diagonals of H_loc multiplies the five of K at once (one batched matmul); no sparse
    product, no sparse H_loc.
    """
    R = len(band) - 1
    m, N = band[0].shape[:2]
    n = m * N
    W = R + 2
    kl = 3 * W + 2
    H5 = np.zeros((m, N, 2 * R + 1, 3, 3))  # H5[:, i, R + d] = H(i, i + d)
    H5[:, :, R] = band[0]
    for d in range(1, R + 1):
        H5[:, :N - d, R + d] = band[d]
        H5[:, d:, R - d] = band[d].transpose(0, 1, 3, 2)
    Hb = H5.reshape(n, 2 * R + 1, 3, 3)
    coo = K.tocoo()
    bi, bj = coo.row // 3, coo.col // 3
    if coo.nnz and int(np.max(np.abs(bj - bi))) > 2:
        raise ValueError("K must have block bandwidth ≤ 2")
    Kt = np.zeros((n + 2 * R, 3, 5, 3))  # Kt[R + k, a, 2 + e, b] = K(k, k + e)[a, b], padded by R beads
    Kt[R + bi, coo.row % 3, 2 + bj - bi, coo.col % 3] = coo.data
    Kt = Kt.reshape(n + 2 * R, 3, 15)
    C = np.zeros((n, 3, 2 * W + 1, 3))  # C[j, a, W + c, b] = (H_loc K)(j, j + c)[a, b]
    for d in range(-R, R + 1):
        C[:, :, W + d - 2:W + d + 3, :] += np.matmul(Hb[:, R + d], Kt[R + d:R + d + n]).reshape(n, 3, 5, 3)
    ab = np.zeros((3 * kl + 1, 3 * n))
    for c in range(-W, W + 1):  # fixed block offset c and (a, b): one band row, columns strided by 3
        j0, j1 = max(0, -c), min(n, n - c)
        if j1 <= j0:
            continue
        for a in range(3):
            for b in range(3):
                ab[2 * kl + a - b - 3 * c, 3 * (j0 + c) + b:3 * (j1 + c):3] = C[j0:j1, a, W + c, b]
    return ab, kl


def make_linear_solver(dyn, kind: str = "auto"):
    """A :class:`DirectSolver` or :class:`KrylovSolver` for ``dyn``.

    ``"auto"``: Krylov when the filaments have at least :data:`LONG_FILAMENT_BEADS`
    beads and the mobility product is matrix-free (no dense H), else direct.
    """
    if kind not in LINEAR_SOLVERS:
        raise ValueError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {kind!r}")
    if kind == "auto":
        kind = "krylov" if (dyn.model.beads >= LONG_FILAMENT_BEADS and dyn.matrix_free) else "direct"
    return KrylovSolver() if kind == "krylov" else DirectSolver()
