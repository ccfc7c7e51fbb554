"""Instabilities of a single sedimenting filament: the thresholds B₁* and B₂*.

* **B₁* — out-of-plane instability of the planar shape.**  The stationary planar
  shape (V/U in the xz plane, reached deterministically from a straight start) is
  mirror symmetric under y → −y, so the Jacobian J = ∂(H·F)/∂r of the bead
  velocities splits into an in-plane (x, z) block and an out-of-plane (y) block.
  The y block has two exact zero modes (translation along y, rotation about the
  field axis z); its other eigenvalues decide the stability against out-of-plane
  perturbations.  σ(B) = max Re λ of that block; B₁* is where σ crosses zero.
  J is computed by central finite differences of the full H(r)·F(r) (including
  ∂H/∂r), so this is an exact linear stability analysis of the bead model.
* **B₂* — transient W shape.**  From a straight start, planar and deterministic, the
  shape passes through a W (centre above its neighbours) before settling into the U
  when B > B₂*.  :func:`w_transient` records χ(t) along that transient.  χ₄,z alone
  is *not* an order parameter: the first velocity profile of a straight chain
  already has a φ₄ component, so max χ₄,z > 0 at every B > 0.  B₂* is the zero
  crossing of the signed W indicator, the largest centre curvature −z''(0)·L along
  the transient (:func:`openmm_sedim.experiments.single_filament.transient_point`,
  :func:`openmm_sedim.experiments.single_filament.central_curvature`).

All functions build their own single-filament model from a few arguments, so
sweeps are cheap (seconds per B).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.model.build import build_model
from openmm_sedim.model.modes import mode_amplitudes
from openmm_sedim.config.params import Config, Mobility, config_from_dict, merge


def single_filament_config(B: float, beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                           tolerance: float = 1e-6, noise: float = 0.0, seed: int = 1, time: float = 1e4,
                           radius: float | None = None, overrides: dict | None = None) -> Config:
    """Config of one straight filament along x in a field B (deterministic unless ``noise`` > 0).

    ``radius``: ``hydrodynamics.radius`` (None: the default b/2).  ``overrides``: a nested dict
    of further config keys merged over the result (validated), e.g.
    ``{"hydrodynamics": {"radius": 0.3}, "model": {"bending_form": "cosine"}}``.
    """
    hydro = {"mobility": mobility} if radius is None else {"mobility": mobility, "radius": float(radius)}
    return config_from_dict(merge({
        "model": {"beads": beads, "field": float(B), "bond_stiffness": bond_stiffness},
        "hydrodynamics": hydro,
        "noise": {"amplitude": noise, "seed": seed},
        "integrator": {"tolerance": tolerance},
        "run": {"time": time, "report_interval": time},
    }, overrides or {}))


def relax_planar(B: float, beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                 rtol: float = 1e-7, chunk: float = 1000.0, t_max: float = 1e5, overrides: dict | None = None,
                 start: np.ndarray | None = None, newton: bool = False):
    """Stationary planar shape from a straight start (no noise).

    Runs in chunks until the bead velocities are a rigid translation to ``rtol``
    (max |v_i − v̄| / |v̄|).  ``overrides``: see :func:`single_filament_config`.

    ``start``: positions (N, 3) of a planar shape close to the stationary one, e.g. the
    stationary shape at a nearby B: then no time stepping, the stationary shape is solved
    for by :func:`planar_newton` to ``rtol`` (the same state: σ(2180) from the shape
    relaxed at 2172 agrees with a fresh relaxation; 0.2 s instead of ~20 s of CPU).
    Newton from the straight chain does not converge (the stiff bonds make the
    bending nonlinear at first step), so a first shape always comes from time stepping.
    ``newton=True`` (no ``start``): time-step with a looser tolerance (10⁻⁵) in chunks of
    :data:`NEWTON_CHUNK` and try :func:`planar_newton` after each, up to
    :data:`NEWTON_T_MAX`, then fall back to the plain relaxation (N = 31, B = 2172:
    Newton converged after t = 600, 16 s instead of 54 s; σ equal to 2.5·10⁻⁶ relative at rtol = 10⁻⁷).

    Returns ``(positions (N, 3), simulation)`` (the simulation holds the positions).
    """
    sim = SedimentationSimulation(build_model(single_filament_config(B, beads, mobility, bond_stiffness, tolerance=1e-7,
                                                                     overrides=overrides)))
    if start is not None:
        state = sim.capture_state()
        state["positions"] = planar_newton(sim.dynamics, start, rtol=rtol)[0]
        sim.restore_state(state)
        return sim.positions.copy(), sim
    if newton:
        quick = SedimentationSimulation(build_model(single_filament_config(
            B, beads, mobility, bond_stiffness, tolerance=1e-5, overrides=overrides)))
        while quick.time < NEWTON_T_MAX:
            quick.run(NEWTON_CHUNK)
            try:
                pos = planar_newton(quick.dynamics, quick.positions, rtol=rtol)[0]
            except RuntimeError:
                continue
            state = sim.capture_state()
            state["positions"] = pos
            sim.restore_state(state)
            return sim.positions.copy(), sim
    while sim.time < t_max:
        sim.run(chunk)
        v = sim.velocities()
        vbar = v.mean(axis=0)
        if np.abs(v - vbar).max() <= rtol * max(float(np.linalg.norm(vbar)), 1e-300):
            break
    return sim.positions.copy(), sim


#: Chunk and limit of the time stepping before Newton in :func:`relax_planar` (``newton=True``).
NEWTON_CHUNK = 300.0
NEWTON_T_MAX = 6000.0


def planar_newton(dynamics, pos0: np.ndarray, rtol: float = 1e-10, maxiter: int = 25, eps: float = 1e-6,
                  symmetric: bool = True):
    """Stationary planar shape by Newton's method: v_i(r) = V for every bead, r in the xz plane.

    Unknowns the x and z of the N beads, V = (V_x, V_z) and a rotation rate Ω about y;
    equations the 2N in-plane components of v_i − V − Ω ŷ × (r_i − r̄), the centroid
    held at its start (the two translation zero modes) and no rotation about y relative
    to the start, Σ_i (ŷ × (r⁰_i − r̄⁰))·(r_i − r⁰_i) = 0 (near the straight chain a
    rotation about y costs nothing to first order, so without this the Jacobian is
    singular there).  A stationary shape has Ω = 0; a solution with |Ω|·L > rtol·|V| is
    refused (a tilted start converges to a tilted shape that turns back at the rate Ω).
    ``symmetric``: first project the start on the mirror symmetry of the planar V/U about
    its vertical midplane (bead i ↔ N − 1 − i, x → −x), which Newton then keeps: no
    tilt, Ω = 0 to round-off.  (Beyond B₂* planar shapes may break that symmetry; pass
    ``symmetric=False`` there.)  The Jacobian ∂v/∂r in the plane (including ∂H/∂r) is taken by central
    differences of ``dynamics.velocity`` with step ``eps`` [b]; each step is halved (up
    to 10 times) until the residual norm decreases.  Converged when
    max |v_i − V − Ω ŷ × (r_i − r̄)| ≤ rtol·|V|.

    Returns ``(positions (N, 3), V (3,), iterations, relative residual)``; raises
    RuntimeError when not converged or when ``pos0`` is not planar (|y| > 1e-9).
    """
    pos = np.array(pos0, dtype=np.float64)
    if np.abs(pos[:, 1]).max() > 1e-9:
        raise RuntimeError("planar_newton: the start is not in the xz plane")
    pos[:, 1] = 0.0
    n = len(pos)
    if symmetric:  # project on the mirror symmetry x → −x (bead i ↔ N − 1 − i) about the centroid
        c = pos.mean(axis=0)
        m = pos[::-1] - c
        m[:, 0] *= -1.0
        pos = 0.5 * (pos + c + m)
    q0 = pos[:, [0, 2]]
    c0 = q0.mean(axis=0)
    rot0 = np.stack([q0[:, 1] - c0[1], -(q0[:, 0] - c0[0])], axis=1)  # ŷ × (r⁰ − r̄⁰) in (x, z)
    m = 2 * n + 3

    def positions(u):
        p = np.zeros((n, 3))
        p[:, [0, 2]] = u[:2 * n].reshape(n, 2)
        return p

    def rigid(u):
        q = u[:2 * n].reshape(n, 2)
        c = q.mean(axis=0)
        return u[2 * n:2 * n + 2] + u[2 * n + 2] * np.stack([q[:, 1] - c[1], -(q[:, 0] - c[0])], axis=1)

    def residual(u):
        p = positions(u)
        v = dynamics.velocity(p)[:, [0, 2]]
        q = u[:2 * n].reshape(n, 2)
        R = np.concatenate([(v - rigid(u)).reshape(-1), q.mean(axis=0) - c0, [np.sum(rot0 * (q - q0))]])
        return R, v

    u = np.concatenate([q0.reshape(-1), dynamics.velocity(pos)[:, [0, 2]].mean(axis=0), [0.0]])
    L = float(np.sum(np.linalg.norm(np.diff(q0, axis=0), axis=1)))
    rel = float("inf")
    for it in range(1, int(maxiter) + 1):
        R, v = residual(u)
        scale = max(float(np.linalg.norm(u[2 * n:2 * n + 2])), 1e-300)
        rel = float(np.abs(R[:2 * n]).max()) / scale
        if rel <= rtol:
            if abs(u[2 * n + 2]) * L > rtol * scale:
                raise RuntimeError(f"planar_newton: the solution rotates about y (Ω = {u[2 * n + 2]:.3g}): not stationary")
            return positions(u), np.array([u[2 * n], 0.0, u[2 * n + 1]]), it - 1, rel
        J = np.zeros((m, m))
        for k in range(2 * n):  # ∂v/∂(x, z) by central differences, and the rigid part analytically below
            du = np.zeros(m)
            du[k] = eps
            J[:2 * n, k] = (residual(u + du)[1] - residual(u - du)[1]).reshape(-1) / (2 * eps)
        q = u[:2 * n].reshape(n, 2)
        c = q.mean(axis=0)
        w = u[2 * n + 2]
        # −∂[Ω ŷ × (r_i − r̄)]/∂(x_j, z_j): Ω (z, −x) with the centroid removed
        center = np.eye(n) - 1.0 / n
        J[0:2 * n:2, 1:2 * n:2] -= w * center  # ∂/∂z of Ω (z_i − z̄) in the x rows
        J[1:2 * n:2, 0:2 * n:2] += w * center  # ∂/∂x of −Ω (x_i − x̄) in the z rows
        J[:2 * n, 2 * n:2 * n + 2] = -np.tile(np.eye(2), (n, 1))
        J[:2 * n, 2 * n + 2] = -np.stack([q[:, 1] - c[1], -(q[:, 0] - c[0])], axis=1).reshape(-1)
        J[2 * n:2 * n + 2, :2 * n] = np.tile(np.eye(2), (1, n)) / n
        J[2 * n + 2, :2 * n] = rot0.reshape(-1)
        step = np.linalg.solve(J, R)
        norm = float(np.linalg.norm(R))
        for _ in range(10):  # backtracking
            trial = u - step
            if float(np.linalg.norm(residual(trial)[0])) < norm:
                break
            step = 0.5 * step
        u = trial
    raise RuntimeError(f"planar_newton: not converged to {rtol:g} in {maxiter} iterations (relative residual {rel:.3g})")


def velocity_jacobian(dynamics, pos: np.ndarray, component: int | None, eps: float = 1e-6) -> np.ndarray:
    """Jacobian of the bead velocities H(r)·F(r) by central differences of ``dynamics.velocity``.

    ``component`` = c ∈ {0, 1, 2}: the block ∂v_{i,c}/∂r_{j,c}, shape (n, n).
    ``component=None``: the full Jacobian ∂v/∂r, shape (3n, 3n), ordered bead by bead
    (x, y, z of bead 0, then bead 1, ...) like the dense mobility.  Truncation error
    O(eps²), round-off O(1e-16/eps) relative.
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    comps = range(3) if component is None else (component,)
    cols = [(j, c) for j in range(n) for c in comps]
    J = np.empty((n * len(comps), len(cols)))
    for k, (j, c) in enumerate(cols):
        p = pos.copy()
        p[j, c] += eps
        vp = dynamics.velocity(p)
        p[j, c] -= 2 * eps
        vm = dynamics.velocity(p)
        d = (vp - vm) / (2 * eps)
        J[:, k] = d.reshape(-1) if component is None else d[:, component]
    return J


@dataclass(frozen=True)
class OutOfPlaneSpectrum:
    """Out-of-plane stability of the stationary planar shape at one B.

    Attributes
    ----------
    B : float
    eigenvalues : ndarray complex (N − 2,), sorted by decreasing real part [1/time]
    sigma : float
        Largest real part (> 0: unstable) [1/time].
    zero_mode_residual : float
        ‖J q‖ for the two symmetry zero modes q (a check of the numerics).
    chi2z : float
        χ₂,z of the planar shape.
    positions : ndarray (N, 3) or None
        The stationary planar shape the spectrum belongs to [b].
    """

    B: float
    eigenvalues: np.ndarray
    sigma: float
    zero_mode_residual: float
    chi2z: float
    positions: np.ndarray | None = None


def out_of_plane_eigenvalues(dynamics, pos: np.ndarray, eps: float = 1e-6):
    """Eigenvalues of the out-of-plane (y) Jacobian block at a planar shape, zero modes removed.

    The two symmetry zero modes (translation along y, rotation about z) are
    projected out; what remains decides the stability against out-of-plane
    perturbations.  The one implementation of that spectrum: used for a freshly
    relaxed state (:func:`out_of_plane_spectrum`) and for any given planar state
    (:func:`openmm_sedim.experiments.single_filament.quick_stability_point`).

    Parameters
    ----------
    dynamics : the simulation's ``Dynamics`` (``velocity(pos)``)
    pos : (N, 3) planar positions (y ≈ 0) [b]
    eps : float, finite-difference step [b]

    Returns
    -------
    eigenvalues : ndarray complex (N − 2,), by decreasing real part [1/time]
    residual : float, ‖J q‖/‖J‖ of the two zero modes (a check of the numerics)
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    J = velocity_jacobian(dynamics, pos, component=1, eps=eps)
    x = pos[:, 0] - pos[:, 0].mean()
    Q, _ = np.linalg.qr(np.stack([np.ones(n), x], axis=1))  # translation y, rotation about z
    resid = float(np.linalg.norm(J @ Q) / np.linalg.norm(J))
    full, _ = np.linalg.qr(np.concatenate([Q, np.eye(n)], axis=1))
    Qp = full[:, 2:n]
    lam = np.linalg.eigvals(Qp.T @ J @ Qp)
    return lam[np.argsort(-lam.real)], resid


def out_of_plane_spectrum(B: float, beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                          eps: float = 1e-6, overrides: dict | None = None,
                          start: np.ndarray | None = None, newton: bool = False) -> OutOfPlaneSpectrum:
    """Eigenvalues of the out-of-plane block of the Jacobian at the planar stationary shape.

    ``overrides``, ``start``, ``newton``: see :func:`single_filament_config` and :func:`relax_planar`.
    """
    pos, sim = relax_planar(B, beads, mobility, bond_stiffness, overrides=overrides, start=start, newton=newton)
    if np.abs(pos[:, 1]).max() > 1e-9:
        raise RuntimeError("relax_planar left the xz plane; the stationary shape is not planar")
    lam, resid = out_of_plane_eigenvalues(sim.dynamics, pos, eps=eps)
    chi2z = float(mode_amplitudes(pos, beads)[0, 2, 2])
    return OutOfPlaneSpectrum(float(B), lam, float(lam[0].real), resid, chi2z, pos)


@dataclass(frozen=True)
class WTransient:
    """The planar transient from a straight start at one B.

    Attributes
    ----------
    B : float
    time : ndarray (frames,)
    chi : ndarray (frames, 7, 3) mode amplitudes
    chi4z_max : float
        Largest χ₄,z along the transient (> 0 at every B: not a W criterion by itself).
    t_max : float
        When it occurs.
    """

    B: float
    time: np.ndarray
    chi: np.ndarray
    chi4z_max: float
    t_max: float


def planar_transient(B: float, T: float = 2000.0, frames: int = 400, beads: int = 31, mobility: Mobility = "rpy",
                     bond_stiffness: float = 100.0, overrides: dict | None = None):
    """Deterministic transient from a straight start: ``(times (frames+1,), positions (frames+1, N, 3))``.

    ``overrides``: further config keys, see :func:`single_filament_config`.
    """
    sim = SedimentationSimulation(build_model(single_filament_config(B, beads, mobility, bond_stiffness,
                                                                     overrides=overrides)))
    times = np.linspace(0.0, T, frames + 1)
    P = np.empty((frames + 1, beads, 3))
    P[0] = sim.positions
    for k, t in enumerate(times[1:], start=1):  # one run, sampled at the frame times
        sim.run_until(t)
        P[k] = sim.positions
    return times, P


def w_transient(B: float, T: float = 2000.0, frames: int = 400, beads: int = 31, mobility: Mobility = "rpy",
                bond_stiffness: float = 100.0) -> WTransient:
    """χ(t) of the deterministic planar transient from straight, sampled at ``frames`` times."""
    times, P = planar_transient(B, T, frames, beads, mobility, bond_stiffness)
    chi = mode_amplitudes(P, beads)[:, 0]
    k = int(np.argmax(chi[:, 4, 2]))
    return WTransient(float(B), times, chi, float(chi[k, 4, 2]), float(times[k]))


def zero_crossing(x, y) -> float:
    """First x where y changes sign from < 0 to ≥ 0 (linear interpolation), or NaN."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    for i in range(len(x) - 1):
        if y[i] < 0 <= y[i + 1]:
            return float(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))
    return float("nan")
