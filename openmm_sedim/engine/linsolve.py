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
  O(N) memory) and the sparse K_k, right-preconditioned by the sparse LU of
  I + g H_loc K_k, where H_loc keeps only the self and nearest-neighbour blocks of
  the mobility (block bandwidth 3, so the factor is O(N) in time and memory).
  Stops when the RMS residual per coordinate is below ``atol`` (the integrator
  passes a fraction of its local error tolerance, divided by the step); one
  iteration costs one mobility product.  No dense 3N×3N matrix is built.

:func:`make_linear_solver` picks the Krylov solver for filaments of at least
:data:`~openmm_sedim.engine.dynamics.LONG_FILAMENT_BEADS` beads whose mobility
product is matrix-free; ``tests/test_linsolve.py`` holds the two equal.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg as sla

from openmm_sedim.engine.dynamics import LONG_FILAMENT_BEADS, block_sparse, bonded_hessian_sparse, harmonic_bending_sparse
from openmm_sedim.hydro import tensors as mob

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


_getrs = sla.get_lapack_funcs("getrs", dtype=np.float64)


class LinearSolveError(RuntimeError):
    """The iterative solve did not reach its tolerance within :data:`GMRES_MAX_ITER` iterations."""


def _flexible_index(dyn) -> np.ndarray:
    sl = dyn.model.filament_slices()
    if not dyn.flexible:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([np.arange(sl[k].start, sl[k].stop) for k in dyn.flexible])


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
        self._lu = None

    def factor(self, dyn, pos: np.ndarray, g: float) -> None:
        """:meth:`jacobian` at ``pos``, then :meth:`refactor` at ``g``."""
        self.jacobian(dyn, pos)
        self.refactor(g)

    def jacobian(self, dyn, pos: np.ndarray) -> None:
        """Form the blocks H_kk K_k at ``pos`` (kept for later :meth:`refactor` calls)."""
        self.n_jacobian += 1
        self._idx = _flexible_index(dyn)
        self._all_flexible = len(self._idx) == dyn.model.n_beads
        self._HK = None
        if dyn.flexible:
            H, K = dyn.flexible_blocks(pos)
            self._HK = np.matmul(H, K)

    def refactor(self, g: float) -> None:
        """LU-factor I + g H_kk K_k with the blocks of the last :meth:`jacobian`."""
        self.g = float(g)
        self.n_factor += 1
        self._lu = None
        if self._HK is None:
            return
        M = self._HK * self.g
        M += np.eye(M.shape[-1])
        self._lu = sla.lu_factor(M, check_finite=False)

    def solve(self, rhs: np.ndarray, atol: float | None = None) -> np.ndarray:
        """x with M x = rhs (exact up to round-off; ``atol`` is ignored)."""
        self.n_solve += 1
        out = np.array(rhs, dtype=np.float64, copy=True)
        if self._lu is not None:
            lu, piv = self._lu
            # the flexible rows: a view of out when every bead is flexible, else a copy written back below
            b = (out if self._all_flexible else out[self._idx]).reshape(lu.shape[0], lu.shape[1])
            # LAPACK getrs per block, as scipy.linalg.lu_solve calls it, without its per-call batch wrapper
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
        self._bend: tuple[tuple[int, int, float], Any] | None = None  # (key, sparse harmonic bending Hessian)

    def factor(self, dyn, pos: np.ndarray, g: float) -> None:
        """:meth:`jacobian` at ``pos``, then :meth:`refactor` at ``g``."""
        self.jacobian(dyn, pos)
        self.refactor(g)

    def jacobian(self, dyn, pos: np.ndarray) -> None:
        """Fix the operator at ``pos``: the sparse K_k, the positions of the mobility
        product and the banded H_loc K_k of the preconditioner."""
        self.n_jacobian += 1
        self._dyn = dyn
        self._idx = _flexible_index(dyn)
        self._pos = np.array(pos, dtype=np.float64, copy=True)
        self._HK_loc = None
        if not dyn.flexible:
            return
        N = dyn.model.beads
        x = self._pos[self._idx]
        m = len(x) // N
        K_bend = None
        if dyn.bending_form == "harmonic":  # the constant bending part, assembled once
            key = (m, N, dyn.kappa)
            if self._bend is None or self._bend[0] != key:
                self._bend = (key, harmonic_bending_sparse(m, N, dyn.kappa))
            K_bend = self._bend[1]
        self._K = bonded_hessian_sparse(x, N, dyn.k_bond, dyn.kappa, dyn.bending_form, K_bend)
        band = mob.chain_band_blocks(x, N, dyn.mobility, self.reach, dyn.radius)
        rows, cols, blocks = [], [], []
        for d, Bd in enumerate(band):
            i = (np.arange(m)[:, None] * N + np.arange(N - d)[None, :]).ravel()
            Bd = Bd.reshape(-1, 3, 3)
            rows += [i, i + d] if d else [i]
            cols += [i + d, i] if d else [i]
            blocks += [Bd, Bd.transpose(0, 2, 1)] if d else [Bd]
        H_loc = block_sparse(np.concatenate(rows), np.concatenate(cols), np.concatenate(blocks), m * N)
        self._HK_loc = (H_loc @ self._K).tocsc()
        sl = dyn.model.filament_slices()
        self._single = dyn.model.n_filaments == 1
        self._slices = [sl[k] for k in dyn.flexible]

    def refactor(self, g: float) -> None:
        """Sparse LU of the preconditioner I + g H_loc K_k of the last :meth:`jacobian`
        (the operator itself is matrix-free: only g changes)."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        self.g = float(g)
        self.n_factor += 1
        if self._HK_loc is None:
            return
        P = sp.identity(self._HK_loc.shape[0], format="csc") + self.g * self._HK_loc
        self._P = splu(P.tocsc(), permc_spec="NATURAL")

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
        return self._P.solve(r)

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
