"""Collective sedimentation of two and three flexible filaments (Figs. 5–7 of the paper).

Each experiment runs the engine in memory (:class:`~openmm_sedim.engine.simulation.SedimentationSimulation`,
Reference platform, double precision), samples the state at a fixed time grid with the
deterministic H·F velocities, and reduces the frames with the pure functions of
:mod:`openmm_sedim.analysis`.  No files are written here.

Conventions
-----------
* Reduced units: lengths [b], times [γ₀b³/κ], velocities [κ/(γ₀b²)].  The field is along −z.
* Two filaments: filament 0 is the **upper** one (COM at z = 0), filament 1 the lower one
  (z = −d), both initially straight along x (the paper's Fig. 6 set-up); a rotation θ turns
  the lower filament about z.
* **Δv = v_z(lower) − v_z(upper)**, the sign of :func:`openmm_sedim.theory.continuum.delta_v_far_field`
  and :func:`openmm_sedim.engine.rigid.pair_delta_v`: both settle towards −z, so **Δv > 0 is
  attraction** (the upper filament is faster, the paper's v_upper > v_lower), computed by
  :func:`openmm_sedim.analysis.pairs.delta_v` (also ``analyze``'s ``dv`` column).
* Δ = (A_upper − A_lower)/(L/2) with A the z extent (:func:`openmm_sedim.analysis.pairs.bending_asymmetry`);
  Δ > 0: the upper filament is more bent (the paper's finding).
* "Quasi-stationary" Δv(d) (:func:`pair_sweep`): one run per initial separation d₀; the shapes
  relax for ``t_relax`` (≈ 5 τ, τ ≈ 2000 the V-shape relaxation time at B = 195), then Δv, Δ
  and d are averaged over ``t_window``.  The pair keeps approaching meanwhile; the point is
  reported at the *measured* mean d of the window, and flagged ``quasi_static = False`` when
  d moved by more than ``max_drift``·d₀ from the start to the end of the window.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from openmm_sedim.analysis import pairs as pairobs
from openmm_sedim.analysis import timeseries as ts
from openmm_sedim.theory.continuum import common_prefactor, delta_v_far_field, fit_power_law
from openmm_sedim.errors import ConfigError
from openmm_sedim.config.params import Config, config_from_dict, merge
from openmm_sedim.experiments.trajectory import Trajectory, simulate


def pair_config(B: float, d: float, theta_deg: float = 0.0, beads: int = 31, overrides: dict | None = None) -> Config:
    """Config of two straight filaments along x: upper at z = 0, lower at z = −d turned by θ about z.

    ``d`` [b], ``theta_deg`` [degrees]; ``overrides`` is a nested dict merged over the result
    (e.g. ``{"hydrodynamics": {"mobility": "oseen"}}``).
    """
    base = {
        "model": {"beads": int(beads), "filaments": 2, "field": float(B)},
        "initial": {"separation": float(d), "rotation": [0.0, float(theta_deg)]},
    }
    return config_from_dict(merge(base, overrides or {}))


# ----------------------------------------------------------------------------- observables
def min_bead_distance(positions, beads: int) -> np.ndarray:
    """Smallest distance between beads of different filaments, per pair.

    ``positions``: (T, F·N, 3) [b].  Returns (T, P) [b], pairs in :func:`observables.pair_indices` order.
    """
    r = np.asarray(positions, dtype=np.float64)
    F = r.shape[1] // beads
    x = r.reshape(r.shape[0], F, beads, 3)
    out = []
    for i, j in pairobs.pair_indices(F):
        diff = x[:, i, :, None, :] - x[:, j, None, :, :]
        out.append(np.sqrt(np.einsum("tabk,tabk->tab", diff, diff)).min(axis=(1, 2)))
    return np.stack(out, axis=1)


def axis_angles(chi) -> np.ndarray:
    """Unwrapped azimuth of each filament's axis χ₁ in the xy plane, (T, F) [degrees].

    ``chi``: (T, F, M ≥ 2, 3).  Its time derivative is the rotation rate about z
    (> 0 counter-clockwise seen from +z).
    """
    c = np.asarray(chi, dtype=np.float64)
    return np.degrees(np.unwrap(np.arctan2(c[:, :, 1, 1], c[:, :, 1, 0]), axis=0))


def _contact_stop(beads: int, d_contact: float):
    def stop(sim):
        c = sim.com_positions()
        d = float(np.linalg.norm(c[0] - c[1]))
        return f"contact: COM distance {d:.3g} < {d_contact:g}" if d < d_contact else None
    return stop


# ----------------------------------------------------------------------------- Δv(d)
#: Columns of :meth:`PairSweep.rows`, with units.
PAIR_COLUMNS = (
    ("B", "1"), ("d0_over_L", "1"), ("d", "b"), ("d_over_L", "1"),
    ("dv", "kappa/(gamma0*b^2)"), ("dv_sem", "kappa/(gamma0*b^2)"), ("asym", "1"),
    ("chi2z_upper", "b^(3/2)"), ("chi2z_lower", "b^(3/2)"), ("vz_upper", "kappa/(gamma0*b^2)"),
    ("drift", "1"), ("quasi_static", "bool"), ("wall_s", "s"),
)


@dataclass(frozen=True)
class PairPoint:
    """Quasi-stationary state of one co-planar pair (see the module docstring).

    Attributes
    ----------
    B, d0 : float, field and initial COM separation [b]
    d : float, mean COM distance over the window [b]
    dv, dv_sem : float, mean Δv = v_z(lower) − v_z(upper) and its block standard error [κ/(γ₀b²)]
    asym : float, mean Δ (dimensionless, > 0: upper more bent)
    chi2z : ndarray (2,), mean χ₂,z of (upper, lower) [b^(3/2)]
    vz_upper : float, settling velocity of the upper filament [κ/(γ₀b²)]
    drift : float, (d₀ − d_end)/d₀
    quasi_static : bool, drift ≤ max_drift and no contact (after a contact d, dv, Δ are those of the frame where the run stopped)
    wall : float [s]
    trajectory : Trajectory or None (kept when asked for)
    """

    B: float
    d0: float
    d: float
    dv: float
    dv_sem: float
    asym: float
    chi2z: np.ndarray
    vz_upper: float
    drift: float
    quasi_static: bool
    wall: float
    trajectory: Trajectory | None = None


def pair_point(B: float, d0: float, t_relax: float = 10000.0, t_window: float = 2000.0, frames: int = 21,
               max_drift: float = 0.15, d_contact: float = 15.0, beads: int = 31, overrides: dict | None = None,
               keep: bool = False) -> PairPoint:
    """Run one co-planar pair from d₀ and measure its quasi-stationary Δv, Δ, d.

    Parameters
    ----------
    B : float, field strength; d0 : float, initial COM separation [b]
    t_relax, t_window : float [γ₀b³/κ], relaxation time before and length of the averaging window
    frames : int ≥ 4, frames in the window
    max_drift : float, largest (d₀ − d_end)/d₀ still called quasi-static
    d_contact : float [b], the run stops (point not quasi-static) when the COM distance drops below it
    overrides : dict, merged over :func:`pair_config`; keep : keep the Trajectory
    """
    if frames < 4:
        raise ConfigError("frames", f"must be >= 4, got {frames!r}")
    cfg = pair_config(B, d0, 0.0, beads, overrides)
    # Frames on one grid from t = 0 (so that a contact during the relaxation is caught);
    # the window is the last ``frames`` of them.
    step = t_window / (frames - 1)
    t_end = t_relax + t_window
    tr = simulate(cfg, t_end, step, t_record=t_end - step * math.floor(t_end / step + 1e-9),
                  stop=_contact_stop(beads, d_contact))
    N = tr.beads
    win = slice(-frames, None) if tr.stopped is None else slice(-1, None)
    com, vcom = tr.com[win], tr.vcom[win]
    dv = pairobs.delta_v(com, vcom, 0, 1)
    asym = pairobs.bending_asymmetry(tr.positions[win], N, 0, 1)
    d = pairobs.pairwise_distances(com)[:, 0, 1]
    chi2z = tr.chi[win][:, :, 2, 2]
    contact = tr.stopped is not None
    nb = min(5, len(dv)) if len(dv) >= 2 else 2
    if len(dv) >= 2:
        _, _, se = ts.stationary_mean(dv, n_blocks=nb)
    else:
        se = math.nan
    drift = (d0 - float(d[-1])) / d0
    return PairPoint(
        B=float(B), d0=float(d0), d=float(d.mean()), dv=float(dv.mean()), dv_sem=float(se),
        asym=float(asym.mean()), chi2z=chi2z.mean(axis=0), vz_upper=float(vcom[:, 0, 2].mean()),
        drift=float(drift), quasi_static=bool(not contact and drift <= max_drift),
        wall=tr.wall_time, trajectory=tr if keep else None,
    )


@dataclass(frozen=True)
class PairSweep:
    """Δv and Δ against d for several B (the paper's Fig. 6a–b).

    Arrays are indexed [B, d₀] with shapes (nB, nd) unless stated.

    Attributes
    ----------
    B : ndarray (nB,); d0_over_L : ndarray (nd,); L : float [b]
    d : mean COM distance [b]; dv, dv_sem [κ/(γ₀b²)] (> 0 attraction); asym : Δ [1]
    chi2z : (nB, nd, 2) mean χ₂,z (upper, lower) [b^(3/2)]; vz_upper [κ/(γ₀b²)]
    drift : (d₀ − d_end)/d₀; quasi_static : bool; wall [s]
    fit_from : float, exponents and χ₂,z^(eff) use quasi-static points with d/L ≥ fit_from
    exponent, prefactor : (nB,), |Δv| ≈ prefactor·(d/L)^exponent (NaN with < 2 points)
    chi2z_eff : (nB,), χ₂,z^(eff) = √δ with δ the geometric-mean ratio of Δv to
        ``delta_v_far_field(1, d, L, kernel="oseen")`` over the fitted points [b^(3/2)]
    chi2z_far : (nB,), the measured mean χ₂,z of the pair at the largest d [b^(3/2)], for comparison
    """

    B: np.ndarray
    d0_over_L: np.ndarray
    L: float
    d: np.ndarray
    dv: np.ndarray
    dv_sem: np.ndarray
    asym: np.ndarray
    chi2z: np.ndarray
    vz_upper: np.ndarray
    drift: np.ndarray
    quasi_static: np.ndarray
    wall: np.ndarray
    fit_from: float
    exponent: np.ndarray
    prefactor: np.ndarray
    chi2z_eff: np.ndarray
    chi2z_far: np.ndarray

    def rows(self) -> list[dict]:
        """One dict per (B, d₀) with the keys of :data:`PAIR_COLUMNS`."""
        out = []
        for a, B in enumerate(self.B):
            for k, x0 in enumerate(self.d0_over_L):
                out.append({
                    "B": float(B), "d0_over_L": float(x0), "d": self.d[a, k], "d_over_L": self.d[a, k] / self.L,
                    "dv": self.dv[a, k], "dv_sem": self.dv_sem[a, k], "asym": self.asym[a, k],
                    "chi2z_upper": self.chi2z[a, k, 0], "chi2z_lower": self.chi2z[a, k, 1],
                    "vz_upper": self.vz_upper[a, k], "drift": self.drift[a, k],
                    "quasi_static": bool(self.quasi_static[a, k]), "wall_s": self.wall[a, k],
                })
        return out


def _pair_task(task) -> PairPoint:
    B, d0, kw = task
    return pair_point(B, d0, **kw)


def pair_sweep(B_values: Sequence[float] = (60.0, 195.0, 500.0),
               d_over_L_values: Sequence[float] = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0), fit_from: float = 3.0,
               beads: int = 31, progress: Callable[[PairPoint], None] | None = None,
               mapper: Callable[..., Iterable[Any]] | None = None, **point_kw: Any) -> PairSweep:
    """Quasi-stationary Δv(d), Δ(d) of co-planar pairs for each B and initial d₀/L.

    Parameters
    ----------
    B_values : sequence of float; d_over_L_values : sequence of float, initial d₀/L
    fit_from : float, smallest d/L of the power-law fit and the χ₂,z^(eff) fit
    progress : callable(PairPoint), optional, called for each run (in grid order, once it is done)
    mapper : ``mapper(func, items) -> list`` in order (e.g. ``openmm_sedim.app.sweep.client_mapper``
        for a Dask cluster); default a loop in this process
    point_kw : passed to :func:`pair_point` (t_relax, t_window, frames, max_drift, overrides, …)

    Returns
    -------
    PairSweep
    """
    Bs = np.asarray(B_values, dtype=np.float64)
    xs = np.asarray(d_over_L_values, dtype=np.float64)
    if Bs.ndim != 1 or xs.ndim != 1 or len(Bs) == 0 or len(xs) == 0 or np.any(xs <= 0):
        raise ConfigError("d_over_L_values", "need non-empty lists of B and of d/L > 0")
    L = float(beads - 1)
    shape = (len(Bs), len(xs))
    arr = {k: np.full(shape, np.nan) for k in ("d", "dv", "dv_sem", "asym", "vz_upper", "drift", "wall")}
    chi = np.full(shape + (2,), np.nan)
    qs = np.zeros(shape, dtype=bool)
    grid = [(a, k) for a in range(len(Bs)) for k in range(len(xs))]
    tasks = [(float(Bs[a]), float(xs[k]) * L, dict(point_kw, beads=beads)) for a, k in grid]
    points = mapper(_pair_task, tasks) if mapper else map(_pair_task, tasks)  # lazy: progress as each ends
    for (a, k), p in zip(grid, points):
        for name in arr:
            arr[name][a, k] = getattr(p, name)
        chi[a, k] = p.chi2z
        qs[a, k] = p.quasi_static
        if progress is not None:
            progress(p)
    expo = np.full(len(Bs), np.nan)
    pref = np.full(len(Bs), np.nan)
    ceff = np.full(len(Bs), np.nan)
    cfar = np.full(len(Bs), np.nan)
    for a in range(len(Bs)):
        x = arr["d"][a] / L
        sel = qs[a] & (x >= fit_from) & (arr["dv"][a] > 0)
        if sel.sum() >= 2:
            expo[a], pref[a] = fit_power_law(x[sel], arr["dv"][a][sel])
            theory = delta_v_far_field(1.0, arr["d"][a][sel], L, kernel="oseen")
            ceff[a] = math.sqrt(common_prefactor(arr["dv"][a][sel], theory))
        good = np.isfinite(arr["d"][a])
        if good.any():
            cfar[a] = float(np.mean(chi[a, int(np.nanargmax(np.where(good, arr["d"][a], -np.inf)))]))
    return PairSweep(B=Bs, d0_over_L=xs, L=L, chi2z=chi, quasi_static=qs, fit_from=float(fit_from),
                     exponent=expo, prefactor=pref, chi2z_eff=ceff, chi2z_far=cfar, **arr)


# ----------------------------------------------------------------------------- contact distance
@dataclass(frozen=True)
class ContactResult:
    """The bound co-planar pair after the approach.

    Attributes
    ----------
    B, d0 : float [1], [b]
    min_bead_distance : float, smallest inter-filament bead distance at the end [b]
    com_distance : float, COM distance at the end [b]
    dv_end : float, |Δv| at the end [κ/(γ₀b²)] (≈ 0 when bound)
    asym : float, Δ at the end
    time : float, simulated time [γ₀b³/κ]
    converged : bool, |Δv| < dv_tol at the end
    """

    B: float
    d0: float
    min_bead_distance: float
    com_distance: float
    dv_end: float
    asym: float
    time: float
    converged: bool


def contact_distance(B: float, d0: float = 12.0, t_max: float = 200000.0, check: float = 2000.0,
                     dv_tol: float = 1e-8, beads: int = 31, overrides: dict | None = None) -> ContactResult:
    """Let a co-planar pair close from d₀ until the Yukawa repulsion holds it; measure the gap.

    The run stops once |Δv| < ``dv_tol`` at two consecutive checks (every ``check`` time
    units) or at ``t_max``.  This is the model's "minimal effective distance" (the paper: ≈ 5 b).
    """
    cfg = pair_config(B, d0, 0.0, beads, overrides)
    calm = {"n": 0}

    def stop(sim):
        v = sim.com_velocities()
        calm["n"] = calm["n"] + 1 if abs(v[1, 2] - v[0, 2]) < dv_tol else 0
        return "bound" if calm["n"] >= 2 else None

    tr = simulate(cfg, t_max, check, stop=stop)
    last = tr.positions[-1:]
    com, vcom = tr.com[-1:], tr.vcom[-1:]
    dv = float(pairobs.delta_v(com, vcom)[0])
    return ContactResult(
        B=float(B), d0=float(d0), min_bead_distance=float(min_bead_distance(last, tr.beads)[0, 0]),
        com_distance=float(pairobs.pairwise_distances(com)[0, 0, 1]), dv_end=abs(dv),
        asym=float(pairobs.bending_asymmetry(last, tr.beads)[0]), time=float(tr.time[-1]),
        converged=tr.stopped is not None,
    )


# ----------------------------------------------------------------------------- rotated pair
@dataclass(frozen=True)
class RotatedPair:
    """A pair initially rotated by θ about z (the paper's Fig. 6c–d).

    Attributes
    ----------
    B, theta0 : float, field and initial angle [degrees]; d0 : float [b]
    time : ndarray (T,) [γ₀b³/κ]
    theta : ndarray (T,), angle between the principal planes [degrees] (:func:`observables.plane_angle`)
    axis_angle : ndarray (T, 2), unwrapped azimuth of χ₁ of (upper, lower) [degrees]
    omega : ndarray (T, 2), rotation rate about z, d(axis_angle)/dt [rad/(γ₀b³/κ)]
    dv : ndarray (T,), Δv = v_z(lower) − v_z(upper) [κ/(γ₀b²)] (> 0 attraction)
    d : ndarray (T,), COM distance [b]; gap : ndarray (T,), smallest bead distance [b]
    t_contact : float, first time with d < d_contact (NaN if none) [γ₀b³/κ]
    theta_contact : float, θ at t_contact (NaN if none) [degrees]
    omega_approach : ndarray (2,), mean ω of (upper, lower) before contact [rad/time]
        (the whole run when there is no contact), from the net change of axis_angle
    """

    B: float
    theta0: float
    d0: float
    time: np.ndarray
    theta: np.ndarray
    axis_angle: np.ndarray
    omega: np.ndarray
    dv: np.ndarray
    d: np.ndarray
    gap: np.ndarray
    t_contact: float
    theta_contact: float
    omega_approach: np.ndarray

    def rows(self) -> list[dict]:
        """One dict per frame: time, theta, axis angles, omega, dv, d, gap."""
        return [{"time": self.time[i], "theta": self.theta[i],
                 "axis_upper": self.axis_angle[i, 0], "axis_lower": self.axis_angle[i, 1],
                 "omega_upper": self.omega[i, 0], "omega_lower": self.omega[i, 1],
                 "dv": self.dv[i], "d": self.d[i], "gap": self.gap[i]} for i in range(len(self.time))]


def rotated_pair(B: float = 195.0, theta_deg: float = 18.0, d: float = 30.0, t_end: float = 12000.0,
                 interval: float = 100.0, d_contact: float = 10.0, beads: int = 31,
                 overrides: dict | None = None) -> RotatedPair:
    """Two straight filaments, upper at z = 0 along x, lower at z = −d turned by θ; run and reduce.

    Parameters
    ----------
    B : float; theta_deg : float [degrees]; d : float, initial COM separation [b]
    t_end, interval : float [γ₀b³/κ]; d_contact : float [b], COM distance that counts as contact
    """
    cfg = pair_config(B, d, theta_deg, beads, overrides)
    tr = simulate(cfg, t_end, interval)
    N = tr.beads
    com, vcom = tr.com, tr.vcom
    ang = axis_angles(tr.chi)
    omega = np.gradient(np.radians(ang), tr.time, axis=0)
    dist = pairobs.pairwise_distances(com)[:, 0, 1]
    theta = pairobs.plane_angle(tr.positions, N, 0, 1)
    hit = np.flatnonzero(dist < d_contact)
    if len(hit):
        k = int(hit[0])
        t_c, th_c = float(tr.time[k]), float(theta[k])
    else:
        k = len(tr.time) - 1
        t_c = th_c = math.nan
    span = tr.time[k] - tr.time[0]
    om = np.radians(ang[k] - ang[0]) / span if span > 0 else np.full(2, np.nan)
    return RotatedPair(
        B=float(B), theta0=float(theta_deg), d0=float(d), time=tr.time, theta=theta, axis_angle=ang,
        omega=omega, dv=pairobs.delta_v(com, vcom), d=dist,
        gap=min_bead_distance(tr.positions, N)[:, 0], t_contact=t_c, theta_contact=th_c, omega_approach=om,
    )
