"""Single-filament sweeps over the field strength B: thresholds, stationary shapes, helices.

Three independent views of the same transitions (paper Sec. 3.1, Figs. 1–3 and the
addendum figure), each a pure function of B and a few settings:

* :func:`stability_point` — linear stability of the stationary planar shape
  (:func:`openmm_sedim.experiments.stability.out_of_plane_spectrum`): σ(B), the largest real part
  of the out-of-plane Jacobian block, and the imaginary part of that eigenvalue, on a grid
  (for the figures; **B₁*** is the root of σ(B), :func:`openmm_sedim.experiments.readings.b1_star`).
* :func:`transient_point` — the deterministic planar transient from straight:
  max χ₄,z (as :func:`openmm_sedim.experiments.stability.w_transient`) and a signed W indicator,
  the largest centre curvature −z''(0)·L along the transient (> 0 only when the
  centre bead rises above its neighbours, i.e. a real W forms).  **B₂*** is the root
  of the W indicator (:func:`openmm_sedim.experiments.readings.b2_star`).  (max χ₄,z itself is > 0 at every B > 0: the first
  velocity profile of a straight chain already has a φ₄ component, so it has no
  zero crossing; it is reported, not used for B₂*.)
* :func:`noisy_point` — a run with weak isotropic noise D (paper: symmetry breaking
  only), continued in chunks until the shape is stationary (see
  :func:`openmm_sedim.analysis.filament.shape_stationary_start`) or ``t_max``: stationary χ₂,z, |χ₂,⊥|, χ₄,z with 66 %
  block intervals, the transient max χ₄,z (the paper's black crosses), ω from the
  χ₂,⊥ phase, sideways drift and, for rotating shapes, the helix fit of the COM path.

Units (``docs/conventions.md``): b = κ = γ₀ = 1, time γ₀b³/κ, χ in b^(3/2), velocities κ/(γ₀b²).
Frequencies are also given in units of ω₂ = κζ₂⁴/γ with γ = γ₀/b the friction per
length and ζ₂ = 4.7300407/L, L = (N − 1) b: ω₂ = (4.7300407/30)⁴ = 6.18e-4 for N = 31
(the relaxation rate of the free–free bending mode 2 of the free-draining continuum
rod; this is our reading of the paper's "frequency of the second mode").

Classification of the noisy runs (stated in :class:`NoisyPoint`):

* noise floor a_D = √(D/ω₂): r.m.s. amplitude of a mode relaxing at rate ω₂ under
  the noise D (each χ component receives variance 2D·b per unit time);
* **out of plane** when the lower end of the 66 % interval of the stationary
  |χ₂,⊥| exceeds 10 a_D;
* **rotating** when out of plane and |ω| > 3 σ_ω and the stationary window covers at
  least half a turn (|ω|·Δt ≥ π).  σ_ω is the residual-based error of the phase
  slope (it ignores correlations, so the half-turn condition is the robust one).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from openmm_sedim.analysis import filament as filobs
from openmm_sedim.config.params import Mobility
from openmm_sedim.analysis import timeseries as ts
from openmm_sedim.experiments import stability
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.model.build import build_model
from openmm_sedim.model.modes import FREE_FREE_ROOTS, beam_modes, mode_amplitudes

__all__ = [
    "omega2",
    "seed_for",
    "StabilityPoint",
    "stability_point",
    "quick_stability_point",
    "central_curvature",
    "TransientPoint",
    "transient_point",
    "NoisyPoint",
    "noisy_point",
    "GrowthCheck",
    "out_of_plane_growth",
    "Thresholds",
    "thresholds",
    "SweepResult",
    "seed_helix",
    "sweep",
    "TABLE_COLUMNS",
    "table_rows",
]


# ----------------------------------------------------------------------------- units and seeds
def omega2(beads: int = 31) -> float:
    """ω₂ = κζ₂⁴/γ [1/time] with γ = γ₀/b = 1, ζ₂ = 4.7300407/L, L = (N − 1) b.

    6.18e-4 for N = 31.
    """
    L = float(beads - 1)
    return (FREE_FREE_ROOTS[0] / L) ** 4


def seed_for(B: float, base: int = 1) -> int:
    """Noise seed of the run at field ``B``: a hash of (base, round(1000 B)), in [0, 2⁶³)."""
    ss = np.random.SeedSequence([int(base), int(round(1000.0 * float(B)))])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


# ----------------------------------------------------------------------------- (a) linear stability
@dataclass(frozen=True)
class StabilityPoint:
    """Out-of-plane linear stability of the stationary planar shape at one B.

    Attributes
    ----------
    B : float
    sigma : float
        Largest real part of the out-of-plane Jacobian block (> 0: unstable) [1/time].
    sigma_imag : float
        Imaginary part of that (dominant) eigenvalue [1/time] (0: a real, non-oscillating mode).
    second : float
        Real part of the next eigenvalue [1/time].
    chi2z : float
        χ₂,z of the planar shape [b^(3/2)].
    zero_mode_residual : float
        ‖J q‖/‖J‖ for the two symmetry zero modes (numerical check, ~1e-10).
    method : str
        "relaxed" (:func:`stability.out_of_plane_spectrum`, relaxed to 1e-7) or
        "transient-end" (:func:`quick_stability_point`: state at the end of a short
        deterministic run; approximate).
    """

    B: float
    sigma: float
    sigma_imag: float
    second: float
    chi2z: float
    zero_mode_residual: float
    method: str = "relaxed"


def stability_point(B: float, beads: int = 31, mobility: Mobility = "rpy") -> StabilityPoint:
    """σ(B) from :func:`openmm_sedim.experiments.stability.out_of_plane_spectrum` (5–90 s per B at N = 31)."""
    s = stability.out_of_plane_spectrum(B, beads=beads, mobility=mobility)
    lam = s.eigenvalues
    return StabilityPoint(float(B), float(lam[0].real), float(lam[0].imag),
                          float(lam[1].real) if len(lam) > 1 else math.nan,
                          s.chi2z, s.zero_mode_residual, "relaxed")


def quick_stability_point(B: float, T: float = 600.0, beads: int = 31, mobility: Mobility = "rpy") -> StabilityPoint:
    """Approximate σ(B) at the planar state reached at t = T from straight (tolerance 1e-6).

    For ``--quick`` only: the shape is not relaxed to a stationary state (the planar
    transient of N = 31 settles within ~600 for B ≲ 3000, much later above), so σ is
    approximate; the full sweep uses :func:`stability_point`.
    """
    sim = SedimentationSimulation(build_model(stability.single_filament_config(B, beads, mobility)))
    sim.run_until(T)
    lam, resid = stability.out_of_plane_eigenvalues(sim.dynamics, sim.positions)
    chi2z = float(mode_amplitudes(sim.positions, beads)[0, 2, 2])
    return StabilityPoint(float(B), float(lam[0].real), float(lam[0].imag), float(lam[1].real),
                          chi2z, resid, "transient-end")


# ----------------------------------------------------------------------------- (b) planar W transient
def central_curvature(positions, beads: int, half_width: int = 3) -> np.ndarray:
    """Signed W indicator −z''(0)·L of each frame, shape (T,) [dimensionless].

    z''(0) is the second derivative at the filament's midpoint of a parabola fitted
    (least squares) to z(s) of the 2·half_width + 1 (N odd) or 2·half_width (N even)
    central beads, s in b.  > 0 when the centre is a local maximum of z (the middle
    of a W); < 0 at the bottom of a V or U.  ``positions``: (T, N, 3) [b], one filament.
    """
    p = np.asarray(positions, dtype=np.float64)
    N = int(beads)
    s = np.arange(N) - 0.5 * (N - 1)
    sel = np.flatnonzero(np.abs(s) <= half_width)
    A = np.stack([np.ones(len(sel)), s[sel], s[sel] ** 2], axis=1)
    z = p[:, sel, 2]  # (T, k)
    coef = np.linalg.lstsq(A, z.T, rcond=None)[0]  # (3, T)
    return -2.0 * coef[2] * (N - 1)


@dataclass(frozen=True)
class TransientPoint:
    """Deterministic planar transient from a straight start at one B.

    Attributes
    ----------
    B : float
    chi4z_max, t_chi4z_max : float
        Largest χ₄,z [b^(3/2)] along the transient and its time (as stability.w_transient).
    w_max, t_w_max : float
        Largest W indicator −z''(0)·L (frames t > 0) and its time; > 0: a W forms.
    chi2z_end, chi4z_end : float
        χ₂,z and χ₄,z at the end of the transient [b^(3/2)].
    time : ndarray (frames + 1,)
    chi4z, w : ndarray (frames + 1,) the two series
    """

    B: float
    chi4z_max: float
    t_chi4z_max: float
    w_max: float
    t_w_max: float
    chi2z_end: float
    chi4z_end: float
    time: np.ndarray = field(repr=False)
    chi4z: np.ndarray = field(repr=False)
    w: np.ndarray = field(repr=False)


def transient_point(B: float, T: float = 1500.0, frames: int = 300, beads: int = 31,
                    mobility: Mobility = "rpy", overrides: dict | None = None) -> TransientPoint:
    """Run the planar transient from straight (no noise, tolerance 1e-6) to T; 3–8 s per B.

    ``overrides``: further config keys (:func:`openmm_sedim.experiments.stability.single_filament_config`).
    """
    times, P = stability.planar_transient(B, T, frames, beads, mobility, overrides=overrides)
    chi = mode_amplitudes(P, beads)[:, 0]  # (T, 7, 3)
    c4 = chi[:, 4, 2]
    w = central_curvature(P, beads)
    k4 = int(np.argmax(c4))
    kw = 1 + int(np.argmax(w[1:]))
    return TransientPoint(float(B), float(c4[k4]), float(times[k4]), float(w[kw]), float(times[kw]),
                          float(chi[-1, 2, 2]), float(c4[-1]), times, c4, w)


# ----------------------------------------------------------------------------- (c) noisy runs
@dataclass(frozen=True)
class NoisyPoint:
    """A noisy single-filament run at one B, summarised.

    Stationary values are (mean, 66 % half-width) over the stationary part from
    :func:`openmm_sedim.analysis.filament.shape_stationary_start`, or over the second half
    when ``stationary`` is False.

    Attributes
    ----------
    B, D : float  field, noise diffusion constant [b²/time]
    seed : int
    t_end : float  simulated time [γ₀b³/κ]
    stationary : bool
    t_stationary : float  start of the stationary part (NaN if none)
    chi2z, chi2perp, chi4z : (float, float) [b^(3/2)]
    chi4z_max, t_chi4z_max : float  largest χ₄,z of the run and its time (paper's crosses)
    omega, omega_err : float  rotation frequency from the χ₂,⊥ phase [1/time]; NaN when not out of plane
    omega_over_omega2, omega_over_omega2_err : float  the same in units of ω₂
    turns : float  |ω|·Δt/2π over the stationary part
    drift : (float, float)  sideways COM speed |v_xy| [κ/(γ₀b²)] (deterministic H·F)
    vz : (float, float)  vertical COM velocity [κ/(γ₀b²)]
    chi1z : (float, float)  χ₁,z, the tilt that makes an asymmetric U rotate [b^(3/2)]
    noise_floor : float  a_D = √(D/ω₂) [b^(3/2)]
    out_of_plane : bool  stationary |χ₂,⊥| − half-width > 10 a_D
    rotating : bool  out of plane, |ω| > 3 σ_ω and ≥ half a turn in the stationary part
    helix : filament.HelixFit or None  fit of the stationary COM path when rotating, accepted by
        :func:`openmm_sedim.analysis.filament.accepted_helix` (its ω agrees with the χ₂,⊥ rotation)
    helix_note : str  why a rotating run has no helix ("" when it has one or is not rotating)
    wall_s : float  wall time [s]
    time, chi, com : ndarrays (T,), (T, 7, 3), (T, 3)  the recorded frames
    """

    B: float
    D: float
    seed: int
    t_end: float
    stationary: bool
    t_stationary: float
    chi2z: tuple
    chi2perp: tuple
    chi4z: tuple
    chi4z_max: float
    t_chi4z_max: float
    omega: float
    omega_err: float
    omega_over_omega2: float
    omega_over_omega2_err: float
    turns: float
    drift: tuple
    vz: tuple
    chi1z: tuple
    noise_floor: float
    out_of_plane: bool
    rotating: bool
    helix: filobs.HelixFit | None
    wall_s: float
    time: np.ndarray = field(repr=False)
    chi: np.ndarray = field(repr=False)
    com: np.ndarray = field(repr=False)
    helix_note: str = ""


def _mean_hw(x, start: int) -> tuple:
    m, hw, _ = ts.stationary_mean(x, start=start, n_blocks=10, confidence=0.66)
    return float(m), float(hw)


def noisy_point(B: float, D: float = 1e-6, seed: int | None = None, base_seed: int = 1,
                t_min: float = 6000.0, t_max: float = 40000.0, chunk: float = 2000.0,
                frame_dt: float = 10.0, min_turns: float = 2.0, window_times=(1000.0, 4000.0),
                min_windows=(5, 3), tolerance: float = 1e-5, beads: int = 31,
                mobility: Mobility = "rpy") -> NoisyPoint:
    """Noisy run from straight at field B, continued in chunks until stationary (or ``t_max``).

    After ``t_min``, and then after every ``chunk``,
    :func:`openmm_sedim.analysis.filament.shape_stationary_start` (the test ``analyze``
    uses, with windows of ``window_times``) is applied to all frames so far; the run
    stops when a stationary part exists and,
    if the shape rotates, covers at least ``min_turns`` turns (for the helix fit).

    Parameters
    ----------
    B : float
    D : float  noise diffusion constant (config ``noise.amplitude``) [b²/time]
    seed : int, optional  default :func:`seed_for` (B, base_seed)
    t_min, t_max, chunk, frame_dt : float [γ₀b³/κ]
    window_times, min_windows : windows [γ₀b³/κ] tried in turn and the least number of
        each (see :func:`openmm_sedim.analysis.filament.shape_stationary_start`); the long
        window lets the flipping cycle above B₂* (period ~2000) count as stationary
    tolerance : float  Rosenbrock local error tolerance [b]

    Returns
    -------
    NoisyPoint
    """
    import time as _time

    wall0 = _time.perf_counter()
    seed = seed_for(B, base_seed) if seed is None else int(seed)
    cfg = stability.single_filament_config(B, beads, mobility, tolerance=tolerance, noise=D, seed=seed, time=t_max)
    sim = SedimentationSimulation(build_model(cfg))
    w2 = omega2(beads)
    floor = math.sqrt(D / w2) if D > 0 else 0.0
    P, V, T = [sim.positions.copy()], [sim.com_velocities()[0].copy()], [0.0]
    s0 = None
    t_next_check = min(t_min, t_max)
    while True:
        while T[-1] < t_next_check - 1e-9:  # loop over frames
            t = min(T[-1] + frame_dt, t_next_check)
            sim.run_until(t)
            P.append(sim.positions.copy())
            V.append(sim.com_velocities()[0].copy())
            T.append(sim.time)
        time = np.asarray(T)
        chi = mode_amplitudes(np.asarray(P), beads)[:, 0]
        dt = time[1] - time[0]
        s0 = filobs.shape_stationary_start(chi, floor, [(int(round(wt / dt)), mw) for wt, mw in zip(window_times, min_windows)])
        done = s0 is not None
        if done:
            perp = np.hypot(chi[s0:, 2, 0], chi[s0:, 2, 1])
            if np.mean(perp) > 10 * floor:
                w, _ = filobs.rotation_frequency(time, chi[:, None], n=2, start=s0)
                if abs(w[0]) * (time[-1] - time[s0]) / (2 * math.pi) < min_turns and abs(w[0]) * (time[-1] - time[s0]) >= 0.5 * math.pi:
                    done = False  # rotating but too few turns for a helix fit yet
        if done or T[-1] >= t_max - 1e-9:
            break
        t_next_check = min(T[-1] + chunk, t_max)

    time = np.asarray(T)
    pos = np.asarray(P)
    vcom = np.asarray(V)
    chi = mode_amplitudes(pos, beads)[:, 0]
    com = pos.mean(axis=1)
    stationary = s0 is not None
    start = s0 if stationary else len(time) // 2
    perp = np.hypot(chi[:, 2, 0], chi[:, 2, 1])
    speed, _ = filobs.horizontal_drift(vcom)
    chi2perp = _mean_hw(perp, start)
    out_of_plane = bool(chi2perp[0] - (chi2perp[1] if np.isfinite(chi2perp[1]) else 0.0) > 10 * floor)
    k4 = int(np.argmax(chi[:, 4, 2]))
    omega = omega_err = math.nan
    turns = 0.0
    rotating = False
    helix, helix_note = None, ""
    if out_of_plane and len(time) - start >= 3:
        w, se = filobs.rotation_frequency(time, chi[:, None], n=2, start=start)
        omega, omega_err = float(w[0]), float(se[0])
        turns = abs(omega) * (time[-1] - time[start]) / (2 * math.pi)
        rotating = bool(abs(omega) > 3 * omega_err and turns >= 0.5)
        if rotating:
            helix, helix_note = filobs.accepted_helix(time[start:], com[start:], omega)
    return NoisyPoint(
        B=float(B), D=float(D), seed=seed, t_end=float(time[-1]), stationary=stationary,
        t_stationary=float(time[s0]) if stationary else math.nan,
        chi2z=_mean_hw(chi[:, 2, 2], start), chi2perp=chi2perp, chi4z=_mean_hw(chi[:, 4, 2], start),
        chi4z_max=float(chi[k4, 4, 2]), t_chi4z_max=float(time[k4]),
        omega=omega, omega_err=omega_err, omega_over_omega2=omega / w2, omega_over_omega2_err=omega_err / w2,
        turns=float(turns), drift=_mean_hw(speed, start), vz=_mean_hw(vcom[:, 2], start),
        chi1z=_mean_hw(chi[:, 1, 2], start), noise_floor=floor, out_of_plane=out_of_plane, rotating=rotating,
        helix=helix, wall_s=_time.perf_counter() - wall0, time=time, chi=chi, com=com, helix_note=helix_note,
    )


# ----------------------------------------------------------------------------- cross-check: growth
@dataclass(frozen=True)
class GrowthCheck:
    """Growth of an out-of-plane perturbation of the relaxed planar shape (deterministic).

    Attributes
    ----------
    B : float
    rate, rate_err : float  slope of ln(thickness) over the fit window and its standard error [1/time]
    sigma : float  σ(B) of the same relaxed shape [1/time]
    time, thickness : ndarray (T,)  thickness = r.m.s. of y_i − (a + b x_i) (rigid y-translation
        and rotation about z removed) [b]
    """

    B: float
    rate: float
    rate_err: float
    sigma: float
    time: np.ndarray = field(repr=False)
    thickness: np.ndarray = field(repr=False)


def out_of_plane_growth(B: float, amplitude: float = 1e-4, t_fit: tuple = (400.0, 2000.0), frames: int = 100,
                        beads: int = 31, mobility: Mobility = "rpy") -> GrowthCheck:
    """Perturb the relaxed planar shape by ``amplitude``·√L·φ₂(s) along y and measure the growth.

    The perturbation excites every even out-of-plane mode; after the stable ones
    have decayed (|Re λ₂| ≳ 0.017 at B ≈ 3000) the thickness grows as e^{σt} while
    it stays small (linear regime: 1e-4 → 1.2e-3 b at B = 3000 over t = 2000).  Compares
    the dynamics with the linear stability of the same relaxed state.  The amplitude
    must be well above the integrator tolerance of :func:`stability.relax_planar`
    (1e-7 b per step): with 1e-6 the measured rate is 8 % too high, with 1e-4 it
    agrees with σ to 0.5 %.  ~20–40 s at N = 31.
    """
    pos, sim = stability.relax_planar(B, beads, mobility)
    lam, _ = stability.out_of_plane_eigenvalues(sim.dynamics, pos)
    phi2 = beam_modes(beads, 3)[2]
    state = sim.capture_state()
    p = pos.copy()
    p[:, 1] += amplitude * math.sqrt(beads - 1) * phi2
    state["positions"] = p
    sim.restore_state(state)
    t0 = sim.time
    times = t0 + np.linspace(0.0, t_fit[1], frames + 1)
    thick = np.empty(frames + 1)

    def thickness(q):
        A = np.stack([np.ones(beads), q[:, 0]], axis=1)
        r = q[:, 1] - A @ np.linalg.lstsq(A, q[:, 1], rcond=None)[0]
        return math.sqrt(float(np.mean(r * r)))

    thick[0] = thickness(sim.positions)
    for k, t in enumerate(times[1:], start=1):  # loop over frames
        sim.run_until(t)
        thick[k] = thickness(sim.positions)
    tt = times - t0
    sel = tt >= t_fit[0]
    A = np.stack([np.ones(sel.sum()), tt[sel]], axis=1)
    y = np.log(thick[sel])
    coef, res, *_ = np.linalg.lstsq(A, y, rcond=None)
    r = y - A @ coef
    s2 = float(r @ r) / max(len(y) - 2, 1)
    err = math.sqrt(s2 / float(np.sum((tt[sel] - tt[sel].mean()) ** 2)))
    return GrowthCheck(float(B), float(coef[1]), err, float(lam[0].real), tt, thick)


# ----------------------------------------------------------------------------- noisy-run brackets
@dataclass(frozen=True)
class Thresholds:
    """Where the noisy runs of a sweep change regime (grid brackets, not thresholds).

    The thresholds themselves are roots: B₁* of σ(B) and B₂* of the W indicator
    (:func:`openmm_sedim.experiments.readings.b1_star`, :func:`~openmm_sedim.experiments.readings.b2_star`).

    Attributes
    ----------
    out_of_plane_bracket : (float, float)  (largest planar B below the first out-of-plane B, that B)
        of the noisy runs; NaN where absent
    out_of_plane_range : (float, float)  smallest and largest B with out-of-plane noisy shapes
    rotation_bracket, rotation_range : the same for rotation
    """

    out_of_plane_bracket: tuple
    out_of_plane_range: tuple
    rotation_bracket: tuple
    rotation_range: tuple


def _bracket(B: np.ndarray, flag: np.ndarray) -> tuple:
    if not flag.any():
        return (math.nan, math.nan), (math.nan, math.nan)
    i = int(np.argmax(flag))
    lo = float(B[i - 1]) if i > 0 else math.nan
    return (lo, float(B[i])), (float(B[flag].min()), float(B[flag].max()))


def thresholds(noisy: list) -> Thresholds:
    """The regime brackets of the noisy runs (sorted by B; may be empty), :class:`Thresholds`."""
    nan2 = (math.nan, math.nan)
    if noisy:
        Bn = np.array([p.B for p in noisy])
        ob, orng = _bracket(Bn, np.array([p.out_of_plane for p in noisy]))
        rb, rrng = _bracket(Bn, np.array([p.rotating for p in noisy]))
    else:
        ob = orng = rb = rrng = nan2
    return Thresholds(ob, orng, rb, rrng)


# ----------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class SweepResult:
    """All per-B results of :func:`sweep` (tuples sorted by B) and the noisy-run brackets.

    ``helix_runs``: (B, runs) for each B whose noisy run rotates, ``runs`` the
    :class:`NoisyPoint` of every seed (the first is the one in ``noisy``); empty
    when one seed per B was run.
    """

    B: tuple
    stability: tuple
    transient: tuple
    noisy: tuple
    thresholds: Thresholds
    helix_runs: tuple = ()


def seed_helix(runs) -> tuple[filobs.HelixFit | None, int]:
    """The helix of one state from the runs of several seeds: (combined fit or None, fits used).

    The accepted fits of ``runs`` (:class:`NoisyPoint`) are combined by
    :func:`openmm_sedim.analysis.filament.combine_helix_fits`, so the error bars
    include the seed-to-seed spread.
    """
    fits = [r.helix for r in runs if r.helix is not None]
    return (filobs.combine_helix_fits(fits) if fits else None), len(fits)


def _sweep_point(task):
    """One point of :func:`sweep`: ``(kind, B, kwargs)`` → the point (a module function, so it pickles)."""
    kind, B, kw = task
    return {"stability": stability_point, "quick_stability": quick_stability_point,
            "transient": transient_point, "noisy": noisy_point}[kind](B, **kw)


def _serial(func, items) -> list:
    return [func(x) for x in items]


def sweep(B_values: Sequence[float], D: float = 1e-6, base_seed: int = 1, t_max: float = 40000.0, quick: bool = False,
          stability_on: bool = True, transient_on: bool = True, noisy_on: bool = True,
          noisy_kwargs: dict | None = None, transient_kwargs: dict | None = None, helix_seeds: int = 1,
          log: Callable[[str], None] | None = None, mapper: Callable[..., list] | None = None) -> SweepResult:
    """Run (a) σ(B), (b) the planar transient and (c) the noisy run for every B.

    ``quick``: σ from :func:`quick_stability_point` instead of a full relaxation.
    ``helix_seeds``: where the noisy run rotates, run that many seeds in all (the extra
    ones with :func:`seed_for` (B, base_seed + k), k = 1 …) and report the helix of
    :func:`seed_helix`, whose errors include the seed-to-seed spread.
    ``log``: optional callable(str) for progress lines.
    ``mapper``: ``mapper(func, items) -> list`` in order, e.g. over a Dask cluster
    (``openmm_sedim.app.sweep.client_mapper``); default a loop in this process.  Every
    point is a pure function of its B and settings, so the result does not depend on it.
    """
    B_values = sorted(float(b) for b in B_values)
    log = log or (lambda s: None)
    run = mapper or _serial
    tk = dict(transient_kwargs or {})
    nk = dict(D=D, t_max=t_max, **(noisy_kwargs or {}))
    kinds: list[tuple[str, dict]] = ([("quick_stability" if quick else "stability", {})] if stability_on else []) + \
        ([("transient", tk)] if transient_on else []) + ([("noisy", dict(nk, base_seed=base_seed))] if noisy_on else [])
    tasks = [(kind, B, kw) for B in B_values for kind, kw in kinds]
    results = dict(zip([(kind, B) for kind, B, _ in tasks], run(_sweep_point, tasks)))
    stab, trans, noisy = [], [], []
    for B in B_values:  # loop over field strengths
        if stability_on:
            p = results[("quick_stability" if quick else "stability", B)]
            stab.append(p)
            log(f"B = {B:g}: sigma = {p.sigma:.4g} (Im {p.sigma_imag:.2g}), chi2z = {p.chi2z:.4g}")
        if transient_on:
            q = results[("transient", B)]
            trans.append(q)
            log(f"B = {B:g}: transient max chi4z = {q.chi4z_max:.4g} at t = {q.t_chi4z_max:g}, "
                f"W indicator {q.w_max:.4g} at t = {q.t_w_max:g}")
        if noisy_on:
            r = results[("noisy", B)]
            noisy.append(r)
            log(f"B = {B:g}: noisy t = {r.t_end:g} ({'stationary from %g' % r.t_stationary if r.stationary else 'NOT stationary'}), "
                f"chi2z = {r.chi2z[0]:.4g}, |chi2perp| = {r.chi2perp[0]:.4g}, chi4z = {r.chi4z[0]:.4g}, "
                f"omega/omega2 = {r.omega_over_omega2:.3g}, {r.wall_s:.1f} s")
    helix_runs = []
    if noisy_on and int(helix_seeds) > 1:
        rotating = [r for r in noisy if r.rotating]
        extra = [("noisy", r.B, dict(nk, seed=seed_for(r.B, base_seed + k))) for r in rotating for k in range(1, int(helix_seeds))]
        more = iter(run(_sweep_point, extra))
        for r in rotating:  # loop over the rotating states
            runs = [r] + [next(more) for _ in range(1, int(helix_seeds))]
            helix_runs.append((r.B, tuple(runs)))
            h, n = seed_helix(runs)
            log(f"B = {r.B:g}: helix over {n} of {len(runs)} seeds: "
                + (f"R = {h.radius:.4g} ± {h.radius_err:.2g}" if h is not None else "no accepted fit")
                + " (per seed: " + ", ".join(f"{q.helix.radius:.4g} ± {q.helix.radius_err:.2g}" if q.helix is not None
                                             else (q.helix_note or "none") for q in runs) + ")")
    th = thresholds(noisy)
    return SweepResult(tuple(B_values), tuple(stab), tuple(trans), tuple(noisy), th, tuple(helix_runs))


#: Columns of :func:`table_rows` (name, unit).
TABLE_COLUMNS = (
    ("B", "1"), ("sigma", "1/time"), ("sigma_imag", "1/time"), ("sigma_method", ""),
    ("trans_chi4z_max", "b^(3/2)"), ("trans_t_chi4z_max", "time"), ("trans_w_max", "1"), ("trans_t_w_max", "time"),
    ("t_end", "time"), ("stationary", "0/1"), ("t_stationary", "time"),
    ("chi2z", "b^(3/2)"), ("chi2z_hw", "b^(3/2)"), ("chi2perp", "b^(3/2)"), ("chi2perp_hw", "b^(3/2)"),
    ("chi4z", "b^(3/2)"), ("chi4z_hw", "b^(3/2)"), ("chi4z_max", "b^(3/2)"), ("t_chi4z_max", "time"),
    ("chi1z", "b^(3/2)"), ("chi1z_hw", "b^(3/2)"),
    ("omega", "1/time"), ("omega_err", "1/time"), ("omega_over_omega2", "1"), ("omega_over_omega2_err", "1"),
    ("turns", "1"), ("drift", "kappa/(gamma0*b^2)"), ("drift_hw", "kappa/(gamma0*b^2)"),
    ("vz", "kappa/(gamma0*b^2)"), ("vz_hw", "kappa/(gamma0*b^2)"),
    ("out_of_plane", "0/1"), ("rotating", "0/1"),
    ("helix_radius", "b"), ("helix_radius_err", "b"), ("helix_pitch", "b"), ("helix_pitch_err", "b"),
    ("helix_alpha", "rad"), ("helix_alpha_err", "rad"), ("helix_omega", "1/time"), ("helix_omega_err", "1/time"),
    ("helix_turns", "1"), ("helix_seeds", "1"), ("seed", "1"), ("wall_s", "s"),
)


def table_rows(result: SweepResult) -> list:
    """One dict per B with the keys of :data:`TABLE_COLUMNS` (NaN / "" where not computed).

    The helix columns are :func:`seed_helix` over every seed run at that B
    (``helix_seeds`` of them had an accepted fit); the other noisy-run columns are
    those of the first seed (``seed``).
    """
    nan = math.nan
    by = lambda seq: {p.B: p for p in seq}  # noqa: E731
    S, Tr, Nz = by(result.stability), by(result.transient), by(result.noisy)
    H = dict(result.helix_runs)
    rows = []
    for B in result.B:
        row: dict[str, float | str] = {k: nan for k, _ in TABLE_COLUMNS}
        row["B"] = B
        row["sigma_method"] = ""
        if B in S:
            s = S[B]
            row.update(sigma=s.sigma, sigma_imag=s.sigma_imag, sigma_method=s.method)
        if B in Tr:
            q = Tr[B]
            row.update(trans_chi4z_max=q.chi4z_max, trans_t_chi4z_max=q.t_chi4z_max,
                       trans_w_max=q.w_max, trans_t_w_max=q.t_w_max)
        if B in Nz:
            r = Nz[B]
            row.update(
                t_end=r.t_end, stationary=int(r.stationary), t_stationary=r.t_stationary,
                chi2z=r.chi2z[0], chi2z_hw=r.chi2z[1], chi2perp=r.chi2perp[0], chi2perp_hw=r.chi2perp[1],
                chi4z=r.chi4z[0], chi4z_hw=r.chi4z[1], chi4z_max=r.chi4z_max, t_chi4z_max=r.t_chi4z_max,
                chi1z=r.chi1z[0], chi1z_hw=r.chi1z[1],
                omega=r.omega, omega_err=r.omega_err, omega_over_omega2=r.omega_over_omega2,
                omega_over_omega2_err=r.omega_over_omega2_err, turns=r.turns,
                drift=r.drift[0], drift_hw=r.drift[1], vz=r.vz[0], vz_hw=r.vz[1],
                out_of_plane=int(r.out_of_plane), rotating=int(r.rotating), seed=r.seed, wall_s=r.wall_s,
            )
            h, n = seed_helix(H.get(B, (r,)))
            if h is not None:
                row.update(helix_radius=h.radius, helix_radius_err=h.radius_err, helix_pitch=h.pitch,
                           helix_pitch_err=h.pitch_err, helix_alpha=h.alpha, helix_alpha_err=h.alpha_err,
                           helix_omega=h.omega, helix_omega_err=h.omega_err, helix_turns=h.turns, helix_seeds=n)
        rows.append(row)
    return rows
