"""Mobility tensors: the paper's Oseen form, Rotne–Prager–Yamakawa, free draining.

All functions are pure and vectorised over pairs (no Python loop).  Positions are
an array of shape ``(n, 3)`` in units of b; the returned mobility is the dense
``(3n, 3n)`` matrix H in units of 1/γ₀, ordered bead by bead (x, y, z of bead 0,
then bead 1, ...), so that the bead velocities are ``(H @ F.ravel()).reshape(n, 3)``.

Conventions (``docs/conventions.md``):

* Oseen, the paper's eq. 6:
  H_ij = δ_ij I/γ₀ + (1 − δ_ij) (3b / 8γ₀ r_ij)(I + r̂r̂).
  With the bead diameter equal to b this is *not* positive definite for a straight
  chain of ≥ 7 beads (smallest eigenvalue → 1 − (3/2) ln 2 ≈ −0.040).
* RPY (default), bead radius a = b/2 so that the self term is I/γ₀:
  r ≥ 2a: (1/8πηr)[(1 + 2a²/3r²) I + (1 − 2a²/r²) r̂r̂],
  r < 2a: (1/6πηa)[(1 − 9r/32a) I + (3r/32a) r̂r̂].
* Free draining: H = I/γ₀.

Bead radius (config ``hydrodynamics.radius``): the viscosity η = γ₀/(3πb) is held
fixed, so a bead of radius a has the friction 6πηa = (2a/b) γ₀ and the self
mobility 1/(6πηa); the far field 1/(8πηr) does not depend on a.  For the Oseen
form a sets the self term only: eq. 6 with the bead diameter 2a in place of b,
δ_ij I/(6πηa) + (1 − δ_ij)(1/8πηr)(I + r̂r̂) (:func:`oseen_parameters`).
Changing γ₀ instead at fixed self mobility would multiply H by a constant, i.e.
rescale time only: the shapes and the thresholds are the same either way.
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.units import BEAD_RADIUS, BOND_LENGTH, GAMMA0, VISCOSITY

#: Names accepted by :func:`mobility_matrix`.
MOBILITIES = ("rpy", "oseen", "free")


def _pairs(pos: np.ndarray):
    """Pair separations r_ij = r_i − r_j, distances and unit vectors (diagonal r̂ = 0).

    ``pos`` is (n, 3) or a batch (..., n, 3).
    """
    pos = np.asarray(pos, dtype=np.float64)
    rij = pos[..., :, None, :] - pos[..., None, :, :]
    r = np.sqrt(np.einsum("...ijk,...ijk->...ij", rij, rij))
    n = pos.shape[-2]
    r_safe = r + np.eye(n)  # avoid 0/0 on the diagonal
    rhat = rij / r_safe[..., None]
    return r, r_safe, rhat


def _assemble(a_coef: np.ndarray, b_coef: np.ndarray, rhat: np.ndarray) -> np.ndarray:
    """Blocks a_ij I + b_ij r̂r̂ laid out as a (..., 3n, 3n) matrix (built in place, no transpose copy)."""
    n = a_coef.shape[-1]
    rt = np.swapaxes(rhat, -1, -2)  # rt[..., i, α, j] = r̂_ij,α
    out = (b_coef[..., :, None, :, None] * rt[..., :, :, :, None]) * rhat[..., :, None, :, :]  # (..., n, 3, n, 3)
    for k in range(3):
        out[..., :, k, :, k] += a_coef
    return out.reshape(out.shape[:-4] + (3 * n, 3 * n))


def oseen_tensor(pos: np.ndarray, gamma0: float = GAMMA0, b: float = BOND_LENGTH) -> np.ndarray:
    """The paper's Oseen mobility (eq. 6), shape (3n, 3n) [1/γ₀] (or (..., 3n, 3n) for a batch).

    Coincident beads of different index (r = 0) are not allowed.
    """
    r, r_safe, rhat = _pairs(pos)
    n = r.shape[-1]
    off = ~np.eye(n, dtype=bool)
    if np.any(r[..., off] == 0.0):
        raise ValueError("oseen_tensor: two beads coincide (r = 0); the Oseen tensor diverges there")
    c = np.where(off, 3.0 * b / (8.0 * gamma0 * r_safe), 0.0)
    a_coef = c + np.eye(n) / gamma0
    return _assemble(a_coef, c, rhat)


def rpy_tensor(pos: np.ndarray, a: float = BEAD_RADIUS, eta: float = VISCOSITY) -> np.ndarray:
    """Rotne–Prager–Yamakawa mobility with the overlap correction, shape (3n, 3n).

    ``pos`` may be a batch (..., n, 3) of independent bead sets (→ (..., 3n, 3n)),
    e.g. the self-mobility blocks of all filaments at once.

    Positive definite for every configuration.  With the defaults a = b/2 and
    η = γ₀/(3πb) the self term is I/γ₀ and the far field equals the Oseen tensor.
    """
    r, r_safe, rhat = _pairs(pos)
    far = r >= 2.0 * a
    inv_r2 = 1.0 / (r_safe * r_safe)
    c_far = 1.0 / (8.0 * np.pi * eta * r_safe)
    a_far = c_far * (1.0 + 2.0 * a * a / 3.0 * inv_r2)
    b_far = c_far * (1.0 - 2.0 * a * a * inv_r2)
    c_near = 1.0 / (6.0 * np.pi * eta * a)
    a_near = c_near * (1.0 - 9.0 * r / (32.0 * a))
    b_near = c_near * (3.0 * r / (32.0 * a))
    a_coef = np.where(far, a_far, a_near)
    b_coef = np.where(far, b_far, b_near)
    return _assemble(a_coef, b_coef, rhat)


def free_draining_tensor(pos: np.ndarray, gamma0: float = GAMMA0) -> np.ndarray:
    """Free-draining mobility H = I/γ₀, shape (3n, 3n) (or (..., 3n, 3n) for a batch)."""
    pos = np.asarray(pos)
    n = pos.shape[-2]
    return np.broadcast_to(np.eye(3 * n) / gamma0, pos.shape[:-2] + (3 * n, 3 * n)).copy()


def oseen_parameters(radius: float = BEAD_RADIUS) -> tuple:
    """``(gamma0, b)`` of :func:`oseen_tensor` for a bead radius a: (6πηa, 2a) = ((2a/b) γ₀, 2a).

    Self term 1/(6πηa), pair term 3(2a)/(8·6πηa·r) = 1/(8πηr) whatever a; a = b/2
    gives exactly (γ₀, b), the paper's eq. 6.
    """
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
        raise ValueError(f"radius must be a finite number > 0, got {radius!r}")
    scale = radius / BEAD_RADIUS
    return GAMMA0 * scale, BOND_LENGTH * scale


def mobility_matrix(pos: np.ndarray, kind: str = "rpy", radius: float = BEAD_RADIUS) -> np.ndarray:
    """Dense mobility of the named kind (``"rpy"``, ``"oseen"`` or ``"free"``) for bead radius ``radius`` [b].

    ``radius`` is not used by ``"free"``.
    """
    if kind == "rpy":
        return rpy_tensor(pos, a=radius)
    if kind == "oseen":
        g, b = oseen_parameters(radius)
        return oseen_tensor(pos, gamma0=g, b=b)
    if kind == "free":
        return free_draining_tensor(pos)
    raise ValueError(f"hydrodynamics.mobility: unknown mobility {kind!r}; allowed: {', '.join(MOBILITIES)}")


def chain_band_blocks(pos: np.ndarray, beads: int, kind: str = "rpy", reach: int = 1,
                      radius: float = BEAD_RADIUS) -> list[np.ndarray]:
    """The 3×3 mobility blocks H_{i,i+d}, d = 0 … ``reach``, of chains of ``beads`` beads.

    ``pos`` (m·beads, 3) holds whole chains.  Returns a list whose entry d has shape
    (m, beads − d, 3, 3), taken from :func:`mobility_matrix` of the pairs (i, i + d) of
    each chain: the banded "local mobility" that preconditions the implicit
    integrators' Krylov solve (``reach = 1``: self and nearest neighbours).
    """
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or beads < 1 or pos.shape[0] % beads:
        raise ValueError(f"pos must have shape (chains*{beads}, 3), got {pos.shape}")
    if int(reach) < 0:
        raise ValueError(f"reach must be ≥ 0, got {reach}")
    x = pos.reshape(-1, beads, 3)
    out = [np.repeat(mobility_matrix(x[:, :1], kind, radius).reshape(-1, 1, 3, 3), beads, axis=1)]
    for d in range(1, min(int(reach), beads - 1) + 1):
        pairs = np.stack([x[:, :-d], x[:, d:]], axis=2)  # (m, beads − d, 2, 3)
        out.append(mobility_matrix(pairs, kind, radius)[..., :3, 3:])
    return out


def apply_mobility(pos: np.ndarray, forces: np.ndarray, kind: str = "rpy", radius: float = BEAD_RADIUS) -> np.ndarray:
    """Bead velocities H·F for forces of shape (n, 3); dense reference path."""
    forces = np.asarray(forces, dtype=np.float64)
    if kind == "free":
        return forces / GAMMA0
    H = mobility_matrix(pos, kind, radius)
    return (H @ forces.reshape(-1)).reshape(forces.shape)


def min_eigenvalue(H: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric mobility matrix."""
    return float(np.linalg.eigvalsh(H)[0])


def is_positive_definite(H: np.ndarray) -> bool:
    """True if the symmetric matrix H admits a Cholesky factorisation."""
    try:
        np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return False
    return True
