"""NumPy twins of the OpenMM forces (double precision) and the bonded Hessian blocks.

Pure functions of arrays: positions (n, 3) [b] in, forces (n, 3) [κ/b²] out.
"""

from __future__ import annotations

import numpy as np


# --------------------------------------------------------------------------- NumPy kernels
def _as_chains(pos: np.ndarray, beads: int) -> np.ndarray:
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] % beads:
        raise ValueError(f"positions must have shape (filaments*{beads}, 3), got {pos.shape}")
    return pos.reshape(-1, beads, 3)


def bond_forces(pos: np.ndarray, beads: int, k_bond: float, b: float = 1.0) -> np.ndarray:
    """Harmonic bond forces, shape (n, 3)."""
    x = _as_chains(pos, beads)
    R = np.diff(x, axis=1)
    lR = np.linalg.norm(R, axis=2, keepdims=True)
    t = k_bond * (lR - b) * R / lR  # tension along each bond
    F = np.zeros_like(x)
    F[:, :-1] += t
    F[:, 1:] -= t
    return F.reshape(-1, 3)


def bending_forces(pos: np.ndarray, beads: int, kappa: float = 1.0, b: float = 1.0) -> np.ndarray:
    """Bending forces −∂U/∂r of U = (κ/2b³) Σ |r_i − 2r_{i+1} + r_{i+2}|², shape (n, 3)."""
    x = _as_chains(pos, beads)
    c = x[:, :-2] - 2.0 * x[:, 1:-1] + x[:, 2:]
    g = np.zeros_like(x)  # gradient
    g[:, :-2] += c
    g[:, 1:-1] -= 2.0 * c
    g[:, 2:] += c
    return (-(kappa / b**3) * g).reshape(-1, 3)


def bending_matrix(beads: int, kappa: float = 1.0, b: float = 1.0) -> np.ndarray:
    """The constant bending stiffness K (beads × beads) with F_bend = −K x per coordinate."""
    D = np.zeros((beads - 2, beads))
    i = np.arange(beads - 2)
    D[i, i], D[i, i + 1], D[i, i + 2] = 1.0, -2.0, 1.0
    return (kappa / b**3) * D.T @ D


def field_forces(n: int, B: float, field_scale: float) -> np.ndarray:
    """Uniform external force, shape (n, 3)."""
    F = np.zeros((n, 3))
    F[:, 2] = -B * field_scale
    return F


def bond_hessian_blocks(pos: np.ndarray, beads: int, k_bond: float, b: float = 1.0) -> np.ndarray:
    """3×3 Hessian blocks of the bond energy, one per bond, shape (n_bonds, 3, 3).

    For a bond R with length l: K = k_b [R̂R̂ + (1 − b/l)(I − R̂R̂)].  The full Hessian
    has +K on the two diagonal blocks and −K on the off-diagonal ones.
    """
    x = _as_chains(pos, beads)
    R = np.diff(x, axis=1).reshape(-1, 3)
    l = np.linalg.norm(R, axis=1)
    u = R / l[:, None]
    uu = u[:, :, None] * u[:, None, :]
    eye = np.eye(3)[None]
    return k_bond * (uu + (1.0 - b / l)[:, None, None] * (eye - uu))
