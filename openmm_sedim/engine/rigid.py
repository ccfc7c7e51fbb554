"""Frozen and rigid kinematics of bead bodies in a viscous fluid.

Two ways to keep a filament's shape, both pure NumPy in double precision:

* **frozen** (:func:`frozen_velocities`): the bead velocities are the free ones,
  v = H·F, and each body then moves by the least-squares rigid motion of its own
  bead velocities (:func:`rigid_body_fit`).  The force distribution inside a body
  matters: the bending force of a bent shape (zero net force and torque, a force
  dipole) gives the d⁻² relative velocity of the paper's Fig. 4 and appendix B.
* **constrained rigid** (:func:`constrained_rigid_velocities`): the rigid-multibead
  mobility problem.  Constraint forces λ on the beads of each body (zero net force
  and torque per body) make every body move rigidly; all bodies and free beads are
  coupled through H.  Only the net force and torque on a body matter here, so a
  force dipole does nothing and the relative velocity of two identical shapes comes
  from the field alone (the "different drag" mechanism), decaying faster than d⁻².

Units (``docs/conventions.md``): positions [b], forces [κ/b²], H [1/γ₀] as the dense
(3n, 3n) matrix of :func:`openmm_sedim.hydro.tensors.mobility_matrix` (bead-major,
x, y, z of bead 0 first), velocities [κ/(γ₀ b²)], angular velocities [κ/(γ₀ b³)].

A straight rod has no moment of inertia (and no rotational resistance) about its
own axis: its spin about that axis is undetermined.  Both solvers return the
minimum-norm answer (no spin about the axis) through a pseudo-inverse with the
relative cut-off :data:`RCOND`; a round-off-straight rod has a relative eigenvalue
~10⁻¹⁶ there, and a bent shape with amplitude χ has ~χ²/L³ (10⁻¹⁰ for χ = 10⁻³,
L = 30), so the cut-off only removes true degeneracies.
"""

from __future__ import annotations

import numpy as np

from openmm_sedim.model.kernels import bending_forces, field_forces
from openmm_sedim.hydro.tensors import mobility_matrix
from openmm_sedim.model.shapes import stacked_pair
from openmm_sedim.units import KAPPA, contour_length

__all__ = [
    "RCOND",
    "rigid_body_fit",
    "rigid_body_operator",
    "frozen_velocities",
    "constrained_rigid_velocities",
    "pair_delta_v",
]

#: Relative eigenvalue cut-off of the pseudo-inverses that remove the spin of a rod.
RCOND = 1e-12

#: Kinematic modes offered by :func:`pair_delta_v`.
PAIR_MODES = ("frozen", "rigid")


# --------------------------------------------------------------------------- helpers
def _positions(x, key: str, n: int | None = None) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = "(m, 3)" if n is None else f"({n}, 3)"
        raise ValueError(f"{key}: expected shape {want}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{key}: contains non-finite values")
    return a


def _bodies(bodies, n: int) -> list[np.ndarray]:
    """Validate a sequence of disjoint, non-empty bead index arrays."""
    out = []
    seen = np.zeros(n, dtype=bool)
    for k, idx in enumerate(bodies):
        idx = np.asarray(idx)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"bodies[{k}]: expected a non-empty 1-d integer index array, got {idx!r}")
        if idx.min() < 0 or idx.max() >= n:
            raise ValueError(f"bodies[{k}]: indices must lie in [0, {n}), got {idx.min()}..{idx.max()}")
        if np.any(seen[idx]) or len(np.unique(idx)) != idx.size:
            raise ValueError(f"bodies[{k}]: a bead belongs to more than one body (or is repeated)")
        seen[idx] = True
        out.append(idx)
    return out


def _mobility(H, n: int) -> np.ndarray:
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3 * n, 3 * n):
        raise ValueError(f"H: expected shape ({3 * n}, {3 * n}) for {n} beads, got {H.shape}")
    return H


def _skew(rho: np.ndarray) -> np.ndarray:
    """Matrices M_i (m, 3, 3) with M_i ω = ω × ρ_i (M_i = −[ρ_i]ₓ, so M_iᵀ F = ρ_i × F)."""
    m = len(rho)
    S = np.zeros((m, 3, 3))
    x, y, z = rho[:, 0], rho[:, 1], rho[:, 2]
    # ω × ρ = −ρ × ω = M ω with M = −[ρ]ₓ
    S[:, 0, 1], S[:, 0, 2] = z, -y
    S[:, 1, 0], S[:, 1, 2] = -z, x
    S[:, 2, 0], S[:, 2, 1] = y, -x
    return S


def _checked_inputs(pos, forces, H, bodies):
    """Validated (pos, F, H, groups) and the unconstrained velocities H·F, (n, 3)."""
    pos = _positions(pos, "pos")
    n = len(pos)
    F = _positions(forces, "forces", n)
    H = _mobility(H, n)
    groups = _bodies(bodies, n)
    return pos, F, H, groups, (H @ F.reshape(-1)).reshape(n, 3)


def rigid_body_operator(pos: np.ndarray) -> np.ndarray:
    """The matrix K (3m, 6) with bead velocities K·[U, Ω] = U + Ω × (r_i − c), c the centroid.

    Parameters
    ----------
    pos : array_like, shape (m, 3) [b]

    Returns
    -------
    ndarray, shape (3m, 6), float64; columns 0–2 [1], columns 3–5 [b].
    Its transpose maps bead forces to the net force and the torque about c.
    """
    pos = _positions(pos, "pos")
    rho = pos - pos.mean(axis=0)
    m = len(pos)
    K = np.zeros((m, 3, 6))
    K[:, :, :3] = np.eye(3)
    K[:, :, 3:] = _skew(rho)
    return K.reshape(3 * m, 6)


def _sym_pinv(A: np.ndarray, rcond: float = RCOND) -> np.ndarray:
    """Pseudo-inverse of a symmetric matrix: eigenvalues with |λ| ≤ rcond·max|λ| are dropped.

    Negative eigenvalues are kept (inverted), so an indefinite Oseen H_rr still gives the
    exact solution of the resistance problem where it is regular.
    """
    A = 0.5 * (A + A.T)
    w, V = np.linalg.eigh(A)
    keep = np.abs(w) > rcond * np.abs(w).max(initial=0.0)
    inv = np.zeros_like(w)
    inv[keep] = 1.0 / w[keep]
    return (V * inv) @ V.T


# --------------------------------------------------------------------------- fit
def rigid_body_fit(pos, vel, weights=None):
    """Least-squares rigid motion of one body's bead velocities.

    Minimises Σ_i w_i |v_i − U − Ω × (r_i − c)|² with c = Σ w_i r_i / Σ w_i.
    Because Σ w_i (r_i − c) = 0 the translation decouples: U is the weighted mean
    velocity; Ω solves J Ω = Σ w_i (r_i − c) × (v_i − U) with the inertia tensor
    J = Σ w_i (|ρ_i|² I − ρ_i ρ_iᵀ).  For a straight rod J is singular (no inertia
    about the axis) and Ω is the minimum-norm solution (no spin about the axis),
    via a pseudo-inverse with relative cut-off :data:`RCOND`.

    Parameters
    ----------
    pos : array_like, shape (m, 3) [b]
        Bead positions of the body.  Not modified.
    vel : array_like, shape (m, 3) [velocity]
        Bead velocities to fit.  Not modified.
    weights : array_like, shape (m,), optional
        Positive weights w_i (default: all equal, i.e. equal bead masses).

    Returns
    -------
    U : ndarray (3,)
        Velocity of the (weighted) centroid [velocity].
    Omega : ndarray (3,)
        Angular velocity [velocity/b].
    vel_rigid : ndarray (m, 3)
        U + Ω × (r_i − c) [velocity].
    """
    pos = _positions(pos, "pos")
    vel = _positions(vel, "vel", len(pos))
    m = len(pos)
    if weights is None:
        w = np.ones(m)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (m,) or not np.all(np.isfinite(w)) or np.any(w <= 0.0):
            raise ValueError(f"weights: expected {m} finite positive numbers, got shape {w.shape}")
    wsum = w.sum()
    c = w @ pos / wsum
    U = w @ vel / wsum
    rho = pos - c
    dv = vel - U
    ang = np.einsum("i,ij->j", w, np.cross(rho, dv))
    J = np.einsum("i,i->", w, np.einsum("ij,ij->i", rho, rho)) * np.eye(3) - np.einsum("i,ij,ik->jk", w, rho, rho)
    Omega = _sym_pinv(J) @ ang
    return U, Omega, U + np.cross(Omega, rho)


# --------------------------------------------------------------------------- frozen
def frozen_velocities(pos, forces, H, bodies) -> np.ndarray:
    """Bead velocities with every body moving by the rigid fit of its free velocities.

    v = H·F for all beads; then, for each body k (an index array), its beads'
    velocities are replaced by :func:`rigid_body_fit` of them (equal weights).
    Beads not in any body keep v = H·F.

    Parameters
    ----------
    pos : array_like, shape (n, 3) [b]
    forces : array_like, shape (n, 3) [κ/b²]
    H : array_like, shape (3n, 3n) [1/γ₀]
        Dense mobility at ``pos`` (e.g. :func:`openmm_sedim.hydro.tensors.mobility_matrix`).
    bodies : sequence of 1-d integer arrays
        Disjoint bead index sets, one per frozen body.

    Returns
    -------
    ndarray, shape (n, 3), float64 [κ/(γ₀ b²)]
    """
    pos, F, H, groups, vel = _checked_inputs(pos, forces, H, bodies)
    for idx in groups:
        vel[idx] = rigid_body_fit(pos[idx], vel[idx])[2]
    return vel


# --------------------------------------------------------------------------- rigid
def constrained_rigid_velocities(pos, forces, H, bodies) -> np.ndarray:
    """Bead velocities of rigid bodies (and free beads) coupled through H.

    The rigid-multibead mobility problem.  Unknowns: a constraint force λ_i on
    every bead of a body, and [U_k, Ω_k] of every body.  Equations:

        H_rr (F_r + λ) + H_rf F_f = K W      (bead velocities of each body are rigid)
        Kᵀ λ = 0                               (λ has no net force, no torque per body)

    with K = diag(K_k) the rigid-body operators (:func:`rigid_body_operator`, torque
    about each body's bead centroid) and W = [U_1, Ω_1, U_2, …].  Eliminating λ:
    N W = Kᵀ H_rr⁻¹ (H F)_r with the resistance N = Kᵀ H_rr⁻¹ K; for rigid beads only,
    the right side is Kᵀ F_r, the net force and torque.  H_rr is solved by LU (it
    need not be positive definite, e.g. Oseen); N by a symmetric pseudo-inverse
    (cut-off :data:`RCOND`), which gives a straight rod no spin about its axis.
    Free beads move with v_f = H_f· (F + λ), λ = 0 on them.

    Parameters
    ----------
    pos : array_like, shape (n, 3) [b]
    forces : array_like, shape (n, 3) [κ/b²]
    H : array_like, shape (3n, 3n) [1/γ₀]
    bodies : sequence of 1-d integer arrays
        Disjoint bead index sets, one per rigid body.  A body of one bead is a free
        bead with no torque (allowed, but pointless).

    Returns
    -------
    ndarray, shape (n, 3), float64 [κ/(γ₀ b²)]
        Rigid beads: exactly U_k + Ω_k × (r_i − c_k); free beads: H·(F + λ).
    """
    pos, F, H, groups, vel = _checked_inputs(pos, forces, H, bodies)
    n = len(pos)
    if not groups:
        return vel
    rig = np.concatenate(groups)
    dof = (3 * rig[:, None] + np.arange(3)).reshape(-1)  # rows/cols of the rigid beads in H
    nb = len(groups)
    K = np.zeros((3 * len(rig), 6 * nb))
    row = 0
    for k, idx in enumerate(groups):
        K[row:row + 3 * len(idx), 6 * k:6 * k + 6] = rigid_body_operator(pos[idx])
        row += 3 * len(idx)
    Hrr = H[np.ix_(dof, dof)]
    Y = np.linalg.solve(Hrr, np.column_stack([K, vel[rig].reshape(-1)]))
    YK, Yb = Y[:, :-1], Y[:, -1]
    W = _sym_pinv(K.T @ YK) @ (K.T @ Yb)
    v_rig = K @ W
    lam = np.zeros(3 * n)
    lam[dof] = YK @ W - Yb  # λ = H_rr⁻¹ (K W − (H F)_r)
    free = np.ones(n, dtype=bool)
    free[rig] = False
    if np.any(free):
        fdof = (3 * np.flatnonzero(free)[:, None] + np.arange(3)).reshape(-1)
        vel[free] += (H[fdof] @ lam).reshape(-1, 3)
    vel[rig] = v_rig.reshape(-1, 3)
    return vel


# --------------------------------------------------------------------------- experiment
def pair_delta_v(
    beads: int,
    d: float,
    chi2z: float,
    chi4z: float = 0.0,
    *,
    mode: str = "frozen",
    mobility: str = "rpy",
    B: float = 195.0,
    kappa: float = KAPPA,
    rotation_deg: float = 0.0,
    b: float = 1.0,
) -> float:
    """Relative settling velocity of two identical imposed shapes stacked along z.

    Filament 0 has its bead centroid at −d/2 ẑ, filament 1 (the upper one) at
    +d/2 ẑ (:func:`openmm_sedim.model.shapes.stacked_pair`).  Forces: the uniform field
    f = Bκ/(N L²) along −z on every bead plus the *bending* force of the imposed
    shape (no bond force: the imposed shape stretches bonds slightly and that
    force would swamp the effect).  The instantaneous bead velocities come from
    :func:`frozen_velocities` (``mode="frozen"``) or
    :func:`constrained_rigid_velocities` (``mode="rigid"``) with the dense mobility
    of kind ``mobility``, all in float64.

    Sign convention: Δv = v_z(lower) − v_z(upper) = −d(d)/dt, the rate at which the
    gap closes.  Both filaments settle towards −z, so **Δv > 0 means the upper one is
    faster: attraction** (the paper's Δv_cm = v¹_cm − v²_cm with 1 the lower filament).

    Parameters
    ----------
    beads : int
        Beads per filament N.
    d : float
        Centroid separation [b].
    chi2z, chi4z : float
        Imposed mode amplitudes [b^(3/2)].
    mode : {"frozen", "rigid"}
    mobility : {"rpy", "oseen", "free"}
    B : float
        Field strength B = N f L²/κ [1].  The frozen Δv does not depend on it
        (identical shapes under a uniform force settle equally fast); the rigid Δv
        is proportional to it.
    kappa : float
        Bending rigidity [κ].
    rotation_deg : float
        Rotation of both shapes about z [degrees].
    b : float
        Bond length [b].

    Returns
    -------
    float
        Δv [κ/(γ₀ b²)].
    """
    if mode not in PAIR_MODES:
        raise ValueError(f"mode: unknown kinematics {mode!r}; allowed: {', '.join(PAIR_MODES)}")
    pos = stacked_pair(beads, d, chi2z, chi4z, rotation_deg, b)
    N = int(beads)
    L = contour_length(N, b)
    F = field_forces(2 * N, B, kappa / (N * L * L)) + bending_forces(pos, N, kappa, b)
    H = mobility_matrix(pos, mobility)
    bodies = [np.arange(N), np.arange(N, 2 * N)]
    solve = frozen_velocities if mode == "frozen" else constrained_rigid_velocities
    vel = solve(pos, F, H, bodies)
    return float(vel[:N, 2].mean() - vel[N:, 2].mean())
