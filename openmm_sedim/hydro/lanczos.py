"""Krylov (Lanczos) square root y ≈ H^{1/2}·z from products with H only (Chow & Saad 2014), for thermal noise.
"""

from __future__ import annotations
import math
import warnings
from typing import Callable

import numpy as np
from openmm_sedim.errors import MobilityError
from openmm_sedim.hydro.numba_kernels import _check_positive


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
        raise ValueError(f"max_iter: must be an integer >= 1, got {max_iter!r}")
    z = np.array(z, dtype=np.float64, copy=True)
    if z.size == 0:
        raise ValueError("z: must not be empty")
    if not np.all(np.isfinite(z)):
        raise ValueError("z: contains NaN or inf")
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
    c_prev: np.ndarray | None = None
    err = math.inf
    m = 0
    for k in range(m_max):
        w = np.asarray(matvec(V[k].reshape(shape).copy()), dtype=np.float64).reshape(-1)
        if w.size != dim:
            raise ValueError(f"matvec: returned {w.size} values for an input of {dim}")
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
    assert c_prev is not None  # m_max >= 1: the loop ran
    y = znorm * (c_prev @ V[:m])
    return y.reshape(shape), m, err
