"""NumPy twins of the OpenMM forces (double precision) and the bonded Hessian blocks.

Pure functions of arrays: positions (n, 3) [b] in, forces (n, 3) [κ/b²] out.
"""

from __future__ import annotations

import math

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


#: Values of ``model.bending_form``.
BENDING_FORMS = ("harmonic", "cosine")


def _bending_form(form: str) -> str:
    if form not in BENDING_FORMS:
        raise ValueError(f"bending form must be one of {', '.join(BENDING_FORMS)}, got {form!r}")
    return form


def _bond_pairs(x: np.ndarray):
    """Consecutive bond vectors u = R_i, v = R_{i+1} of every triplet, their lengths and cos θ."""
    R = np.diff(x, axis=1)
    u, v = R[:, :-1], R[:, 1:]
    lu = np.linalg.norm(u, axis=2)
    lv = np.linalg.norm(v, axis=2)
    c = np.einsum("mik,mik->mi", u, v) / (lu * lv)
    return u, v, lu, lv, c


def bending_energy(pos: np.ndarray, beads: int, kappa: float = 1.0, b: float = 1.0, form: str = "harmonic") -> float:
    """Bending energy [κ/b] of all filaments.

    ``"harmonic"`` (paper eq. 2): U = (κ/2b³) Σ |r_i − 2r_{i+1} + r_{i+2}|²;
    ``"cosine"``: U = (κ/b) Σ (1 − cos θ_i), θ_i the angle between bonds i and i + 1.
    Both equal (κ/b) Σ (1 − cos θ_i) when every bond has length b.
    """
    x = _as_chains(pos, beads)
    if _bending_form(form) == "harmonic":
        c = x[:, :-2] - 2.0 * x[:, 1:-1] + x[:, 2:]
        return float(0.5 * kappa / b**3 * np.sum(c * c))
    return float(kappa / b * np.sum(1.0 - _bond_pairs(x)[4]))


def bending_forces(pos: np.ndarray, beads: int, kappa: float = 1.0, b: float = 1.0, form: str = "harmonic") -> np.ndarray:
    """Bending forces −∂U/∂r of :func:`bending_energy`, shape (n, 3)."""
    x = _as_chains(pos, beads)
    g = np.zeros_like(x)  # gradient of |c|²/2 (harmonic), of cos θ (cosine)
    if _bending_form(form) == "harmonic":
        c = x[:, :-2] - 2.0 * x[:, 1:-1] + x[:, 2:]
        g[:, :-2] += c
        g[:, 1:-1] -= 2.0 * c
        g[:, 2:] += c
        return (-(kappa / b**3) * g).reshape(-1, 3)
    u, v, lu, lv, c = _bond_pairs(x)
    uh, vh = u / lu[..., None], v / lv[..., None]
    gu = (vh - c[..., None] * uh) / lu[..., None]  # ∂cos θ/∂u
    gv = (uh - c[..., None] * vh) / lv[..., None]  # ∂cos θ/∂v
    # u = r_{i+1} − r_i, v = r_{i+2} − r_{i+1};  U = (κ/b)(1 − cos θ), so F = (κ/b) ∇cos θ
    g[:, :-2] -= gu
    g[:, 1:-1] += gu - gv
    g[:, 2:] += gv
    return ((kappa / b) * g).reshape(-1, 3)


def cosine_bending_hessian_blocks(pos: np.ndarray, beads: int, kappa: float = 1.0, b: float = 1.0) -> np.ndarray:
    """Hessian of (κ/b)(1 − cos θ) of every triplet, shape (n_triplets, 3, 3, 3, 3).

    Entry [t, a, :, c, :] is the 3×3 block ∂²U_t/∂r_a∂r_c for the beads a, c ∈ {0, 1, 2}
    of triplet t (beads i, i + 1, i + 2).  With u = r₁ − r₀, v = r₂ − r₁, û, v̂ unit,
    c = û·v̂ and P_u = I − ûû:

        ∂²c/∂u² = [−(v̂û + ûv̂) + 3c ûû − c I]/|u|²,
        ∂²c/∂u∂v = [P_u − v̂v̂ + c ûv̂]/(|u||v|)   (i.e. I − ûû − v̂v̂ + c ûv̂),
        ∂²c/∂v² = [−(ûv̂ + v̂û) + 3c v̂v̂ − c I]/|v|²,

    mapped to the beads by u = r₁ − r₀, v = r₂ − r₁.
    """
    x = _as_chains(pos, beads)
    u, v, lu, lv, c = _bond_pairs(x)
    u, v, lu, lv, c = (a.reshape((-1,) + a.shape[2:]) for a in (u, v, lu, lv, c))
    uh, vh = u / lu[:, None], v / lv[:, None]
    eye = np.eye(3)[None]
    cc = c[:, None, None]
    uu = uh[:, :, None] * uh[:, None, :]
    vv = vh[:, :, None] * vh[:, None, :]
    uv = uh[:, :, None] * vh[:, None, :]
    vu = np.swapaxes(uv, 1, 2)
    Cuu = (-(vu + uv) + 3.0 * cc * uu - cc * eye) / (lu * lu)[:, None, None]
    Cvv = (-(uv + vu) + 3.0 * cc * vv - cc * eye) / (lv * lv)[:, None, None]
    Cuv = (eye - uu - vv + cc * uv) / (lu * lv)[:, None, None]
    Cvu = np.swapaxes(Cuv, 1, 2)
    k = -kappa / b  # U = (κ/b)(1 − c)
    out = np.empty((len(c), 3, 3, 3, 3))
    out[:, 0, :, 0] = k * Cuu
    out[:, 0, :, 1] = k * (Cuv - Cuu)
    out[:, 0, :, 2] = -k * Cuv
    out[:, 1, :, 0] = k * (Cvu - Cuu)
    out[:, 1, :, 1] = k * (Cuu - Cuv - Cvu + Cvv)
    out[:, 1, :, 2] = k * (Cuv - Cvv)
    out[:, 2, :, 0] = -k * Cvu
    out[:, 2, :, 1] = k * (Cvu - Cvv)
    out[:, 2, :, 2] = k * Cvv
    return out


def bending_matrix_sparse(beads: int, kappa: float = 1.0, b: float = 1.0):
    """The constant bending stiffness K (beads × beads, pentadiagonal) as a ``scipy.sparse`` CSR
    matrix, F_bend = −K x per coordinate: K = (κ/b³) DᵀD with D the second difference."""
    import scipy.sparse as sp

    if beads < 3:
        return sp.csr_matrix((beads, beads))
    D = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(beads - 2, beads), format="csr")
    return ((kappa / b**3) * (D.T @ D)).tocsr()


def bending_matrix(beads: int, kappa: float = 1.0, b: float = 1.0) -> np.ndarray:
    """The constant bending stiffness K (beads × beads) of the harmonic form, F_bend = −K x per coordinate (dense)."""
    return bending_matrix_sparse(beads, kappa, b).toarray()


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


# --------------------------------------------------------------------------- state checks
def bond_strains(pos: np.ndarray, beads: int, b: float = 1.0) -> np.ndarray:
    """Bond strains |l − b|/b of every filament, shape (filaments, beads − 1)."""
    x = _as_chains(pos, beads)
    d = x[:, 1:] - x[:, :-1]
    return np.abs(np.sqrt(np.einsum("ijk,ijk->ij", d, d)) - b) / b  # (2x np.linalg.norm's speed: a per-step check)


def cross_filament_gap(pos: np.ndarray, beads: int) -> float:
    """Smallest distance between the axis-aligned bounding boxes of two different filaments [b].

    A lower bound of the distance of every pair of beads of different filaments (0 when two
    boxes overlap; ``inf`` for one filament).  O(n + m²) for m filaments of ``beads`` beads.
    """
    x = _as_chains(pos, beads)
    m = x.shape[0]
    if m < 2:
        return math.inf
    xt = np.ascontiguousarray(x.transpose(2, 0, 1))  # (3, m, N): contiguous reductions, 4x faster at m = 100
    lo, hi = xt.min(axis=2), xt.max(axis=2)  # (3, m)
    d2 = np.zeros((m, m))
    for a in range(3):  # squared gap of the boxes along each axis, summed
        g = np.maximum(lo[a][:, None] - hi[a][None, :], lo[a][None, :] - hi[a][:, None])
        np.maximum(g, 0.0, out=g)
        g *= g
        d2 += g
    d2[np.diag_indices(m)] = math.inf
    return math.sqrt(float(d2.min()))


def closest_cross_pair(pos: np.ndarray, filament_index: np.ndarray, cutoff: float):
    """The closest pair of beads of *different* filaments closer than ``cutoff``.

    Returns ``(i, j, distance)`` with bead indices i < j (of equally close pairs the one with
    the lowest indices), or None when no such pair exists.
    """
    from scipy.spatial import cKDTree

    pos = np.asarray(pos, dtype=np.float64)
    fi = np.asarray(filament_index)
    pairs = cKDTree(pos).query_pairs(cutoff, output_type="ndarray")
    if len(pairs) == 0:
        return None
    cross = pairs[fi[pairs[:, 0]] != fi[pairs[:, 1]]]
    if len(cross) == 0:
        return None
    cross = np.sort(cross, axis=1)
    d = np.linalg.norm(pos[cross[:, 0]] - pos[cross[:, 1]], axis=1)
    tie = np.flatnonzero(d <= d.min() * (1 + 1e-9) + 1e-12)  # ties: the lowest bead indices
    k = tie[np.lexsort((cross[tie, 1], cross[tie, 0]))[0]]
    return int(cross[k, 0]), int(cross[k, 1]), float(d[k])
