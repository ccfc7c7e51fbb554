"""Independent NumPy reference of the model's energies, forces and mobilities.

Written from ``shared/CONVENTIONS.md`` and the paper, deliberately *without*
importing any kernel of :mod:`openmm_sedim` (no ``forces.*_forces``, no
``mobility.*_tensor``): plain loops over bonds, triplets and pairs, so that the
tests compare two implementations that share nothing but the formulas.

Units: b = κ = γ₀ = 1 unless given; η = γ₀/(3πb); RPY bead radius a = b/2.
Positions are arrays (n_filaments·N, 3), filament by filament.
"""

from __future__ import annotations

import math

import numpy as np

GAMMA0 = 1.0
B_LEN = 1.0
ETA = GAMMA0 / (3.0 * math.pi * B_LEN)
A_RPY = 0.5 * B_LEN


# ----------------------------------------------------------------------------- forces
def bond_energy_forces(pos, beads, k_bond, b=1.0):
    """U_b = (k_b/2) Σ (|r_{i+1} − r_i| − b)², and F = −∇U, by a loop over bonds."""
    pos = np.asarray(pos, dtype=np.float64)
    F = np.zeros_like(pos)
    U = 0.0
    for start in range(0, len(pos), beads):
        for i in range(start, start + beads - 1):
            d = pos[i + 1] - pos[i]
            l = math.sqrt(d @ d)
            U += 0.5 * k_bond * (l - b) ** 2
            f = k_bond * (l - b) * d / l  # pulls i towards i+1 when stretched
            F[i] += f
            F[i + 1] -= f
    return U, F


def bending_energy_forces(pos, beads, kappa, b=1.0):
    """U = (κ/2b³) Σ |r_i − 2 r_{i+1} + r_{i+2}|² (paper eq. 2), F = −∇U."""
    pos = np.asarray(pos, dtype=np.float64)
    F = np.zeros_like(pos)
    U = 0.0
    k = kappa / b**3
    for start in range(0, len(pos), beads):
        for i in range(start, start + beads - 2):
            c = pos[i] - 2.0 * pos[i + 1] + pos[i + 2]
            U += 0.5 * k * (c @ c)
            F[i] -= k * c
            F[i + 1] += 2.0 * k * c
            F[i + 2] -= k * c
    return U, F


def cosine_bending_energy_forces(pos, beads, kappa, b=1.0):
    """U = (κ/b) Σ (1 − cos θ_i), θ_i the angle between bonds i and i+1, F = −∇U, by a loop.

    With u = r_{i+1} − r_i, v = r_{i+2} − r_{i+1}: ∂cos θ/∂u = (v/|v| − cos θ u/|u|)/|u|.
    """
    pos = np.asarray(pos, dtype=np.float64)
    F = np.zeros_like(pos)
    U = 0.0
    k = kappa / b
    for start in range(0, len(pos), beads):
        for i in range(start, start + beads - 2):
            u = pos[i + 1] - pos[i]
            v = pos[i + 2] - pos[i + 1]
            lu, lv = math.sqrt(u @ u), math.sqrt(v @ v)
            c = (u @ v) / (lu * lv)
            U += k * (1.0 - c)
            dc_du = (v / lv - c * u / lu) / lu
            dc_dv = (u / lu - c * v / lv) / lv
            # F = −∇U = +k ∇c;  ∂u/∂r_i = −1, ∂u/∂r_{i+1} = ∂v/∂r_{i+2} = 1, ∂v/∂r_{i+1} = −1
            F[i] -= k * dc_du
            F[i + 1] += k * (dc_du - dc_dv)
            F[i + 2] += k * dc_dv
    return U, F


def field_energy_forces(pos, beads, B, kappa=1.0, b=1.0):
    """Per-bead force f = Bκ/(N L²) along −z with L = (N − 1) b; U = f Σ z_i."""
    pos = np.asarray(pos, dtype=np.float64)
    L = (beads - 1) * b
    f = B * kappa / (beads * L * L)
    F = np.zeros_like(pos)
    F[:, 2] = -f
    return f * pos[:, 2].sum(), F


def yukawa_energy_forces(pos, beads, eps, lam, rc):
    """Force-shifted Yukawa between beads of different filaments, r < r_c.

    U(r) = ε [y(r) − y(r_c) − (r − r_c) y'(r_c)],  y = e^{−r/λ}/r,
    y'(r) = −e^{−r/λ} (1/(λ r) + 1/r²);  F_i = −ε [y'(r) − y'(r_c)] r̂_ij.
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)

    def y(r):
        return math.exp(-r / lam) / r

    def dy(r):
        return -math.exp(-r / lam) * (1.0 / (lam * r) + 1.0 / r**2)

    F = np.zeros_like(pos)
    U = 0.0
    for i in range(n):
        for j in range(i + 1, n):
            if i // beads == j // beads:
                continue
            d = pos[i] - pos[j]
            r = math.sqrt(d @ d)
            if r >= rc:
                continue
            U += eps * (y(r) - y(rc) - (r - rc) * dy(rc))
            f = -eps * (dy(r) - dy(rc)) * d / r
            F[i] += f
            F[j] -= f
    return U, F


def numerical_forces(energy, pos, h=1e-6):
    """−∇U by central differences (to check the reference against its own energy)."""
    pos = np.array(pos, dtype=np.float64)
    F = np.zeros_like(pos)
    for i in range(pos.shape[0]):
        for k in range(3):
            p = pos.copy()
            p[i, k] += h
            up = energy(p)
            p[i, k] -= 2 * h
            um = energy(p)
            F[i, k] = -(up - um) / (2 * h)
    return F


# ----------------------------------------------------------------------------- mobility
def _pair_block(r_vec, kind, a=A_RPY, eta=ETA, gamma0=GAMMA0, b=B_LEN):
    r = math.sqrt(r_vec @ r_vec)
    e = r_vec / r
    ee = np.outer(e, e)
    eye = np.eye(3)
    if kind == "oseen":  # the paper's eq. 6: 3b/(8γ₀r) = 1/(8πηr) whatever the bead radius
        return 3.0 * b / (8.0 * gamma0 * r) * (eye + ee)
    if kind == "rpy":
        if r >= 2 * a:
            return (1.0 / (8 * math.pi * eta * r)) * ((1 + 2 * a * a / (3 * r * r)) * eye + (1 - 2 * a * a / (r * r)) * ee)
        return (1.0 / (6 * math.pi * eta * a)) * ((1 - 9 * r / (32 * a)) * eye + (3 * r / (32 * a)) * ee)
    if kind == "free":
        return np.zeros((3, 3))
    raise ValueError(kind)


def mobility(pos, kind, a=A_RPY):
    """Dense (3n, 3n) mobility, bead-major ordering, by a double loop over beads.

    Bead radius ``a`` at the fixed viscosity η: self term I/(6πηa) for rpy and oseen
    (= I/γ₀ at a = b/2), I/γ₀ for free draining; the Oseen pair term does not depend on a.
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    H = np.zeros((3 * n, 3 * n))
    for i in range(n):
        if kind in ("rpy", "oseen"):
            H[3 * i:3 * i + 3, 3 * i:3 * i + 3] = np.eye(3) / (6 * math.pi * ETA * a)
        else:
            H[3 * i:3 * i + 3, 3 * i:3 * i + 3] = np.eye(3) / GAMMA0
        for j in range(n):
            if j != i:
                H[3 * i:3 * i + 3, 3 * j:3 * j + 3] = _pair_block(pos[i] - pos[j], kind, a=a)
    return H


def total_forces(pos, beads, cfg_model):
    """Sum of all terms for a ``ModelParams``-like object (attributes by name)."""
    m = cfg_model
    F = bond_energy_forces(pos, beads, m.bond_stiffness)[1]
    bend = cosine_bending_energy_forces if getattr(m, "bending_form", "harmonic") == "cosine" else bending_energy_forces
    F = F + bend(pos, beads, m.bending)[1]
    F = F + field_energy_forces(pos, beads, m.field, m.bending)[1]
    if len(pos) > beads and m.yukawa_strength > 0:
        F = F + yukawa_energy_forces(pos, beads, m.yukawa_strength, m.yukawa_screening, m.yukawa_cutoff)[1]
    return F


def velocities(pos, beads, cfg_model, kind, a=A_RPY):
    """Deterministic bead velocities H·F from the reference (bead radius ``a``)."""
    F = total_forces(pos, beads, cfg_model)
    return (mobility(pos, kind, a) @ F.reshape(-1)).reshape(F.shape)


def filament_positions(n_filaments, beads, rng, jitter=0.1, spacing=1.5):
    """Random multi-filament configuration: roughly straight filaments along x,
    stacked ``spacing`` apart in z with random in-plane offsets, each bead
    displaced by a normal jitter of ``jitter`` b (bond lengths ≠ b, bent)."""
    out = []
    for k in range(n_filaments):
        x = np.zeros((beads, 3))
        x[:, 0] = np.arange(beads) - 0.5 * (beads - 1)
        x[:, 0] += rng.uniform(-3, 3)
        x[:, 1] += rng.uniform(-1, 1)
        x[:, 2] = -k * spacing
        out.append(x + jitter * rng.standard_normal((beads, 3)))
    return np.concatenate(out)
