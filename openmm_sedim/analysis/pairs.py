"""Observables of filament pairs: distances, Δv, bending asymmetry Δ, angle between the planes.
"""

from __future__ import annotations

import numpy as np

from openmm_sedim.analysis.arrays import _as_array, _split_filaments


# ----------------------------------------------------------------------------- pairs
def pair_indices(n_filaments: int) -> np.ndarray:
    """Pairs (i, j), i < j, shape (P, 2) int, in row-major order (01, 02, …, 12, …)."""
    i, j = np.triu_indices(int(n_filaments), k=1)
    return np.stack([i, j], axis=1)


def neighbour_pairs(com, k: int = 2) -> np.ndarray:
    """Pairs (i, j), i < j, shape (P, 2) int, in which j is one of the ``k`` nearest
    filaments of i (or i of j) in the first or the last frame; sorted row-major.

    ``com``: (T, F, 3) [b].  With F ≤ k + 1 these are all pairs; otherwise at most
    2kF pairs instead of F(F − 1)/2, the ones whose hydrodynamic coupling is
    strongest at the start or at the end.  Ties go to the smaller index.
    """
    c = _as_array(com, "com", ndim=(3,), last=3)
    F = c.shape[1]
    if not (isinstance(k, (int, np.integer)) and k >= 1):
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    if F <= k + 1:
        return pair_indices(F)
    keep = np.zeros((F, F), dtype=bool)
    for frame in (c[0], c[-1]):
        d = pairwise_distances(frame)
        np.fill_diagonal(d, np.inf)
        near = np.argsort(d, axis=1, kind="stable")[:, :k]
        keep[np.repeat(np.arange(F), k), near.ravel()] = True
    keep |= keep.T
    i, j = np.nonzero(np.triu(keep, 1))
    return np.stack([i, j], axis=1)


def pairwise_distances(com) -> np.ndarray:
    """COM distances between all filaments, shape (..., F, F) [b].  ``com``: (..., F, 3)."""
    c = _as_array(com, "com", last=3)
    d = c[..., :, None, :] - c[..., None, :, :]
    return np.sqrt(np.einsum("...k,...k->...", d, d))


def delta_v(com, vcom, i: int = 0, j: int = 1) -> np.ndarray:
    """Δv = v_lower,z − v_upper,z of filaments i and j, shape (T,) [κ/(γ₀b²)].

    The project's one Δv convention (the paper's Δv_cm = v¹ − v², as
    :func:`openmm_sedim.engine.rigid.pair_delta_v` and
    :func:`openmm_sedim.theory.continuum.delta_v_far_field`): "upper" is the filament
    with the larger COM z in each frame; both settle towards −z, so **Δv > 0 is
    attraction** (the upper filament sinks faster and the gap closes).
    ``com``, ``vcom``: (T, F, 3).
    """
    c = _as_array(com, "com", ndim=(3,), last=3)
    v = _as_array(vcom, "vcom", ndim=(3,), last=3)
    if c.shape != v.shape:
        raise ValueError(f"vcom: shape {v.shape} differs from com {c.shape}")
    up_i = c[:, i, 2] >= c[:, j, 2]
    dv = v[:, j, 2] - v[:, i, 2]  # lower − upper when i is the upper one
    return np.where(up_i, dv, -dv)


def z_extent(positions, beads_per_filament: int) -> np.ndarray:
    """A = max z − min z of each filament, shape (..., F) [b]."""
    r = _split_filaments(positions, beads_per_filament)
    z = r[..., 2]
    return z.max(axis=-1) - z.min(axis=-1)


def bending_asymmetry(positions, beads_per_filament: int, i: int = 0, j: int = 1, b: float = 1.0) -> np.ndarray:
    """Δ = (A_upper − A_lower)/(L/2), A the z-extent, L = (N − 1) b; shape (...,) dimensionless.

    "Upper" = the filament of larger COM z in each frame.  ``positions``: (..., n_beads, 3).
    """
    r = _split_filaments(positions, beads_per_filament)
    z = r[..., 2]
    A = z.max(axis=-1) - z.min(axis=-1)
    zc = z.mean(axis=-1)
    L = (beads_per_filament - 1) * float(b)
    up_i = zc[..., i] >= zc[..., j]
    dA = A[..., i] - A[..., j]
    return np.where(up_i, dA, -dA) / (0.5 * L)


def plane_normals(positions, beads_per_filament: int, straight_tol: float = 1e-3) -> np.ndarray:
    """Unit normal of each filament's principal plane, shape (..., F, 3).

    The normal is the least-variance direction of the centred bead positions (SVD).
    For a nearly straight filament (σ₂/σ₁ < ``straight_tol``, σ the singular values)
    that direction is undefined; the normal is then taken as that of the vertical
    plane through the filament axis, e_axis × e_z (normalised; e_x × e_z's sign
    convention), which is the settling plane of a straight filament.  A vertical
    straight filament keeps the SVD normal.  The sign of a normal is arbitrary.
    """
    r = _split_filaments(positions, beads_per_filament)
    rc = r - r.mean(axis=-2, keepdims=True)
    _, s, vh = np.linalg.svd(rc, full_matrices=False)
    n_svd = vh[..., 2, :]
    axis = vh[..., 0, :]
    n_vert = np.cross(axis, np.array([0.0, 0.0, 1.0]))
    nv = np.linalg.norm(n_vert, axis=-1, keepdims=True)
    straight = (s[..., 1] < straight_tol * s[..., 0])[..., None] & (nv > 1e-6)
    return np.where(straight, n_vert / np.where(nv > 0, nv, 1.0), n_svd)


def plane_angle(positions, beads_per_filament: int, i: int = 0, j: int = 1, straight_tol: float = 1e-3) -> np.ndarray:
    """Angle θ between the principal planes of filaments i and j, shape (...,) [degrees] in [0, 90].

    θ = arccos |n_i · n_j| with the normals of :func:`plane_normals`.  For two planes
    that contain z this is the relative rotation about the field axis.
    """
    return plane_angles(positions, beads_per_filament, np.array([[i, j]]), straight_tol)[..., 0]


def plane_angles(positions, beads_per_filament: int, pairs, straight_tol: float = 1e-3) -> np.ndarray:
    """:func:`plane_angle` of every pair of ``pairs`` (P, 2), shape (..., P) [degrees]; normals computed once."""
    n = plane_normals(positions, beads_per_filament, straight_tol)
    pr = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    c = np.abs(np.einsum("...pk,...pk->...p", n[..., pr[:, 0], :], n[..., pr[:, 1], :]))
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))
