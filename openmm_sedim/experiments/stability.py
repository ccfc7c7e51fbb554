"""Instabilities of a single sedimenting filament: the thresholds B₁* and B₂*.

* **B₁* — out-of-plane instability of the planar shape.**  The stationary planar
  shape (V/U in the xz plane, reached deterministically from a straight start) is
  mirror symmetric under y → −y, so the Jacobian J = ∂(H·F)/∂r of the bead
  velocities splits into an in-plane (x, z) block and an out-of-plane (y) block.
  The y block has two exact zero modes (translation along y, rotation about the
  field axis z); its other eigenvalues decide the stability against out-of-plane
  perturbations.  σ(B) = max Re λ of that block; B₁* is its root
  (:func:`openmm_sedim.experiments.readings.b1_star`).
  J is computed by central finite differences of the full H(r)·F(r) (including
  ∂H/∂r), so this is an exact linear stability analysis of the bead model.
* **B₂* — transient W shape.**  From a straight start, planar and deterministic, the
  shape passes through a W (centre above its neighbours) before settling into the U
  when B > B₂*.  :func:`w_transient` records χ(t) along that transient.  χ₄,z alone
  is *not* an order parameter: the first velocity profile of a straight chain
  already has a φ₄ component, so max χ₄,z > 0 at every B > 0.  B₂* is the root
  of the signed W indicator (:func:`openmm_sedim.experiments.readings.b2_star`), the largest centre curvature −z''(0)·L along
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
        "noise": {"amplitude": noise, "seed": seed} if noise > 0 else {},  # a seed without noise is refused
        "integrator": {"tolerance": tolerance},
        "run": {"time": time, "report_interval": time},
    }, overrides or {}))


def relax_planar(B: float, beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                 rtol: float = 1e-7, chunk: float = 1000.0, t_max: float = 1e5, overrides: dict | None = None):
    """Stationary planar shape from a straight start by time stepping (no noise).

    Runs in chunks until the bead velocities are a rigid translation to ``rtol``
    (max |v_i − v̄| / |v̄|).  ``overrides``: see :func:`single_filament_config`.
    The time-stepping reference; the planar shape solved for directly (Newton, the
    one planar steady-shape solver) is
    :meth:`openmm_sedim.experiments.relative_equilibria.RelativeEquilibriumProblem.planar`.

    Returns ``(positions (N, 3), simulation)`` (the simulation holds the positions).
    """
    sim = SedimentationSimulation(build_model(single_filament_config(B, beads, mobility, bond_stiffness, tolerance=1e-7,
                                                                     overrides=overrides)))
    while sim.time < t_max:
        sim.run(chunk)
        v = sim.velocities()
        vbar = v.mean(axis=0)
        if np.abs(v - vbar).max() <= rtol * max(float(np.linalg.norm(vbar)), 1e-300):
            break
    return sim.positions.copy(), sim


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
                          eps: float = 1e-6, overrides: dict | None = None) -> OutOfPlaneSpectrum:
    """Eigenvalues of the out-of-plane block of the Jacobian at the planar shape relaxed by time stepping.

    ``overrides``: see :func:`single_filament_config`.  (The same spectrum at the planar shape
    solved for by Newton, much faster: :class:`openmm_sedim.experiments.readings.PlanarBranch`.)
    """
    pos, sim = relax_planar(B, beads, mobility, bond_stiffness, overrides=overrides)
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
