"""Bifurcation diagram of one sedimenting filament: every relative-equilibrium branch in B.

Driver of :mod:`openmm_sedim.experiments.relative_equilibria` (the equations) and
:mod:`openmm_sedim.experiments.continuation` (the method):

1. the planar branch from B = ``B_start`` (a nearly straight chain; B = 0 itself is
   degenerate — tilting the straight chain is a zero mode — and the tilt rate grows
   like B², −1.3·10⁻⁶ at B = 10 for N = 31) to ``B_max``;
2. at every branch point (a symmetry-breaking pitchfork) the new branch is followed
   (:meth:`Continuation.switch`), with the broken symmetry watched by a signed
   indicator (:func:`symmetry_indicators`): out-of-plane amplitude, rotation rate ω or
   in-plane drift.  When the indicator changes sign the branch has come back to a
   symmetric state — it ends on another symmetric branch there (e.g. the drifting
   deck chair ends on a planar W branch).  For a planar meeting state the planar
   shape there is solved (projection onto the plane, then Newton) and its branch is
   continued in both directions; the meeting pitchfork is then located on it as an
   ordinary branch point.  (A rotating branch that comes back to ω = 0 ends there;
   its meeting branch is not followed.);
3. folds, branch points and Hopf points on every branch are located to ≪ 10⁻⁶
   relative in B (:class:`Continuation`).

4. with ``orbits_B_max``, the relative periodic orbits born at every Hopf point
   (:mod:`openmm_sedim.experiments.periodic_orbits`: the small orbit at two amplitudes,
   then pseudo-arclength in B with Floquet multipliers and the located changes of
   stability) — :func:`orbit_families`.

:func:`write_outputs` writes ``branches.csv``, ``bifurcations.json`` and
``diagram.png``, and ``orbits.csv`` when orbits were computed.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from openmm_sedim.config.params import Mobility
from openmm_sedim.experiments.continuation import Branch, Continuation
from openmm_sedim.experiments.relative_equilibria import OBSERVABLES, RelativeEquilibriumProblem, observables
from openmm_sedim.model.modes import mode_amplitudes

__all__ = ["symmetry_indicators", "Diagram", "planar_branch", "compute_diagram", "branch_rows",
           "CSV_COLUMNS", "default_sweep_csv", "write_outputs",
           "ROTATION_HINT", "ROTATION_ONSET_NOTE", "rotation_onset_from_orbits"]

#: Columns of ``branches.csv``.
CSV_COLUMNS = ("B", "branch") + OBSERVABLES + ("max_re_lambda", "stable")

#: Typical size of each indicator (to compare them): b^(3/2), 1/time, κ/(γ₀b²).
_INDICATOR_SCALE = {"out_of_plane": 1.0, "rotation": 1e-3, "in_plane_drift": 1e-2}


def symmetry_indicators(problem: RelativeEquilibriumProblem, u: np.ndarray) -> dict:
    """Signed measures of the three broken symmetries of a state.

    With ê the horizontal unit vector along r_{N−1} − r_0 and n̂ = ẑ × ê:
    ``out_of_plane`` = χ₂ · n̂ (0 for a shape in a vertical plane; even under the
    end swap), ``rotation`` = ω, ``in_plane_drift`` = V · ê (both odd under the end swap).
    """
    r, V, w = problem.unpack(u)
    e = r[-1] - r[0]
    e = np.array([e[0], e[1], 0.0]) / math.hypot(e[0], e[1])
    n = np.array([-e[1], e[0], 0.0])
    chi2 = mode_amplitudes(r, len(r))[0, 2]
    return {"out_of_plane": float(chi2 @ n), "rotation": float(w), "in_plane_drift": float(V @ e)}


def _broken(problem, parent_u, child_u) -> str:
    """The indicator that is ≈ 0 on the parent and largest on the child."""
    ip, ic = symmetry_indicators(problem, parent_u), symmetry_indicators(problem, child_u)
    cands = {k: abs(ic[k]) / s for k, s in _INDICATOR_SCALE.items() if abs(ip[k]) / s < 1e-6}
    return max(cands, key=lambda k: cands[k]) if cands else "out_of_plane"


def _kind_name(problem, u) -> str:
    o = observables(*problem.unpack(u))
    if abs(o["omega"]) > 1e-9:
        return "rotating"
    if abs(symmetry_indicators(problem, u)["out_of_plane"]) > 1e-6:
        return "drifting"
    return "planar"


@dataclass(frozen=True)
class Diagram:
    """All branches and the located bifurcations.

    Attributes
    ----------
    branches : list of Branch
    events : list of dict  {"B", "kind" (fold | pitchfork | hopf), "branches" [names], "frequency" (hopf)}
    B1_star : float  first branch point of the planar branch (planar → drifting), as located by the
        continuation; the package's B₁* is :func:`openmm_sedim.experiments.readings.b1_star`
        (the root of σ(B)), which it equals to ~10⁻⁹ relative (N = 31: 2185.868624 both)
    rotation_onset : dict or None  the first pitchfork whose new branch rotates (ω ≠ 0), or with
        ``rotation_hint`` the pitchfork of orbits of :func:`rotation_onset_from_orbits` if lower
    settings : dict
    wall_s : float
    orbits : list of OrbitBranch  the relative periodic orbit families (empty unless asked for)
    orbit_rows : list of dict  one :func:`~openmm_sedim.experiments.periodic_orbits.orbit_row` per orbit
    orbits_wall_s : float  the part of ``wall_s`` spent on them
    """

    branches: list
    events: list
    B1_star: float
    rotation_onset: dict | None
    settings: dict
    wall_s: float
    orbits: list = field(default_factory=list)
    orbit_rows: list = field(default_factory=list)
    orbits_wall_s: float = 0.0


def planar_branch(problem: RelativeEquilibriumProblem, continuation: Continuation, B_start: float, B_max: float,
                  stop=None, log=None) -> Branch:
    """The planar branch from ``B_start`` up to ``B_max``.

    The first state is the planar relative equilibrium at ``B_start``
    (:meth:`RelativeEquilibriumProblem.planar`: symmetric-subspace Newton marching from the
    straight chain), then pseudo-arclength continuation.
    """
    re = problem.planar(B_start)
    u = problem.pack(re.positions, re.V, re.omega)
    up = np.zeros(problem.size + 1)
    up[-1] = 1.0
    start = continuation.point(u, B_start, u, up)
    return continuation.run(start, "planar", B_start, B_max, stop=stop, log=log)


def _planar_projection(problem, u) -> np.ndarray:
    """u rotated so that its end-to-end vector lies along x, with y, V_y and ω set to 0."""
    r, V, _ = problem.unpack(u)
    e = r[-1] - r[0]
    c, s = e[0] / math.hypot(e[0], e[1]), e[1] / math.hypot(e[0], e[1])
    R = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    r2, V2 = r @ R.T, R @ V
    r2[:, 1] = 0.0
    V2[1] = 0.0
    return problem.pack(r2 - r2.mean(axis=0), V2, 0.0)


def _join(minus: Branch, plus: Branch, name: str) -> Branch:
    br = Branch(name, list(reversed(minus.points)) + plus.points[1:])
    br.bifurcations = minus.bifurcations + plus.bifurcations
    br.end = f"{minus.end} | {plus.end}"
    return br


def compute_diagram(beads: int = 31, mobility: Mobility = "rpy", B_max: float = 1e4, B_start: float = 10.0,
                    radius: float | None = None, max_branches: int = 8, max_steps: int = 300,
                    log: Callable[[str], None] | None = None, orbits_B_max: float | None = None,
                    rotation_hint: float | None = None) -> Diagram:
    """Continue every branch reachable from the planar one (see the module docstring); with
    ``orbits_B_max`` also the relative periodic orbits born at the Hopf points, up to that B
    (:func:`orbit_families`); with ``rotation_hint`` the onset of rotation as a pitchfork of orbits
    below that B (:func:`rotation_onset_from_orbits`; it replaces a rotating pitchfork of relative
    equilibria in ``rotation_onset`` only if it lies lower)."""
    log = log or (lambda s: None)
    wall0 = time.perf_counter()
    P = RelativeEquilibriumProblem(beads, mobility, radius=radius)
    C = Continuation(P)
    planar = planar_branch(P, C, B_start, B_max, log=log)
    branches = [planar]
    events: list = []
    known: list = []  # B of every located point already handled

    def is_known(B):
        return any(abs(B - k) <= 1e-6 * max(abs(k), 1.0) for k in known)

    def add_events(br):
        for b in br.bifurcations:
            if b.kind == "branch_point" or is_known(b.B):
                continue
            known.append(b.B)
            ev = {"B": b.B, "kind": b.kind, "branches": [br.name]}
            if b.kind == "hopf":
                ev["frequency"] = b.frequency
                ev["period"] = 2 * math.pi / b.frequency
            events.append(ev)

    def name_for(kind):
        n = sum(1 for b in branches if b.name.split("-")[0] == kind)
        return kind if n == 0 else f"{kind}-{n + 1}"

    queue = [(b, planar) for b in planar.bifurcations if b.kind == "branch_point"]
    add_events(planar)
    rotation_onset = None
    while queue and len(branches) < max_branches:
        bp, parent = queue.pop(0)
        if is_known(bp.B):
            continue
        known.append(bp.B)
        first = C.switch(bp)
        which = _broken(P, bp.point.u, first.u)
        child = C.run(first, name_for(_kind_name(P, first.u)), B_start, B_max, max_steps=max_steps,
                      indicator=lambda u, k=which: symmetry_indicators(P, u)[k], log=log)
        branches.append(child)
        ev = {"B": bp.B, "kind": "pitchfork", "branches": [parent.name, child.name], "breaks": which}
        events.append(ev)
        if which == "rotation" and (rotation_onset is None or bp.B < rotation_onset["B"]):
            rotation_onset = ev
        add_events(child)
        queue += [(b, child) for b in child.bifurcations if b.kind == "branch_point"]
        if child.end == "symmetric" and which == "out_of_plane" and len(branches) < max_branches:
            # the child came back to a planar state: solve that planar state and continue its branch
            lo, hi = sorted((child.points[-2].B, child.points[-1].B))
            Bm = 0.5 * (lo + hi)
            re = P.solve(_planar_projection(P, child.points[-1].u), Bm)
            u = P.pack(re.positions, re.V, re.omega)
            name = name_for("planar")
            runs = []
            for sign in (-1.0, 1.0):
                d = np.zeros(P.size + 1)
                d[-1] = sign
                runs.append(C.run(C.point(u, Bm, u, d), name, B_start, B_max, max_steps=max_steps, log=log))
            sym = _join(runs[0], runs[1], name)
            branches.append(sym)
            bps = [b for b in sym.bifurcations if b.kind == "branch_point"]
            meet = min(bps, key=lambda b: abs(b.B - Bm)) if bps else None
            if meet is not None and lo - 0.01 * (hi - lo) - 1e-3 * Bm <= meet.B <= hi + 1e-3 * Bm:
                known.append(meet.B)
                events.append({"B": meet.B, "kind": "pitchfork", "branches": [sym.name, child.name], "breaks": which})
            add_events(sym)
            queue += [(b, sym) for b in bps if not is_known(b.B)]
    events.sort(key=lambda e: e["B"])
    B1 = next((e["B"] for e in events if e["kind"] == "pitchfork" and e["branches"][0] == "planar"), math.nan)
    settings: dict = {"beads": beads, "mobility": mobility, "radius": P.model.config.hydrodynamics.radius,
                      "B_max": B_max, "B_start": B_start,
                      "bond_stiffness": P.model.config.model.bond_stiffness, "newton_tol": C.tol, "fd_eps": P.eps}
    if rotation_hint is not None:
        onset = rotation_onset_from_orbits(beads, mobility, radius, rotation_hint, log=log)
        settings["rotation_onset"] = {"B_hint": rotation_hint, "rtol": onset["rtol"], "wall_s": onset["wall_s"]}
        if rotation_onset is None or onset["B"] < rotation_onset["B"]:
            rotation_onset = onset
    if orbits_B_max is None:
        return Diagram(branches, events, float(B1), rotation_onset, settings, time.perf_counter() - wall0)
    wall1 = time.perf_counter()
    families, rows = orbit_families(P, branches, orbits_B_max, log=log)
    settings["orbits"] = {"B_max": orbits_B_max,
                          "integration_tolerance": families[0].settings["tolerance"] if families else None,
                          "newton_tol": families[0].settings["newton_tol"] if families else None}
    now = time.perf_counter()
    return Diagram(branches, events, float(B1), rotation_onset, settings, now - wall0, families, rows, now - wall1)


#: Amplitudes [b] (max-norm of the critical mode) of the two first orbits of a family at its Hopf point.
#: N = 31, the Hopf point at B = 3917.335: with (0.1, 0.2) (orbits at B − B_H = 0.003 and 0.011, radial
#: multipliers 0.9996 and 0.9987) the secant corrector failed at the next step down to h = 10⁻⁵, its residual
#: stalling at ~10⁻⁶, and whether it got through after halvings depended on the forces' round-off (it did
#: with the triplet bending form, not with the pair springs); (0.2, 0.4) needs no halving
#: (``tests/test_periodic_orbits.py``, validate: 4 orbits to B = 3918).
HOPF_AMPLITUDES = (0.2, 0.4)


def orbit_families(re_problem: RelativeEquilibriumProblem, branches: list, B_max: float, log=None,
                   max_steps: int = 60) -> tuple[list, list]:
    """The relative periodic orbits born at every Hopf point of ``branches``, continued in B up to
    ``B_max``: (list of :class:`~openmm_sedim.experiments.periodic_orbits.OrbitBranch`, rows of
    :data:`~openmm_sedim.experiments.periodic_orbits.ORBIT_COLUMNS`)."""
    from openmm_sedim.experiments import periodic_orbits as po

    log = log or (lambda s: None)
    cfg = re_problem.model.config
    P, _ = po.filament_orbit_problem(re_problem.beads, cfg.hydrodynamics.mobility, cfg.model.bond_stiffness,
                                     radius=cfg.hydrodynamics.radius)
    families: list = []
    rows: list = []
    for br in branches:
        for b in br.bifurcations:
            if b.kind != "hopf" or any(abs(f.settings["hopf_B"] - b.B) <= 1e-6 * b.B for f in families):
                continue
            name = f"orbits-{len(families) + 1}" if families else "orbits"
            first, second = (po.hopf_orbit(P, re_problem, b.point.u, b.B, a) for a in HOPF_AMPLITUDES)
            log(f"{name}: born at the Hopf point B = {b.B:.10g} of {br.name} (T = {first.period:.6g})")
            fam = po.continue_orbits(P, first, second, B_max, name=name, max_steps=max_steps, log=log)
            fam.parent = br.name
            fam.settings = {"hopf_B": b.B, "tolerance": P.tolerance, "newton_tol": po.TOLERANCE, "flows": P.n_flows}
            families.append(fam)
            rows += [po.orbit_row(P, o, name) for o in fam.orbits]
    return families, rows


#: B near which the runs of N = 31 rotate (the ``helix`` preset's field): the default hint of
#: :func:`rotation_onset_from_orbits` (``openmm-sedim bifurcation --rotation-onset``).
ROTATION_HINT = 8000.0

#: ``rotation_onset`` of ``bifurcations.json`` when no rotating relative equilibrium was found and the
#: orbit route was not asked for.
ROTATION_ONSET_NOTE = ("no pitchfork of relative equilibria up to B_max gives a rotating branch; the onset of "
                       "rotation by relative periodic orbits (a symmetry-breaking pitchfork of orbits) is "
                       "computed with --rotation-onset [B_HINT] (minutes; see README, Bifurcation analysis)")


def rotation_onset_from_orbits(beads: int = 31, mobility: Mobility = "rpy", radius: float | None = None,
                               B_hint: float = ROTATION_HINT, rtol: float = 5e-7, record: float = 8000.0,
                               log: Callable[[str], None] | None = None) -> dict:
    """The onset of rotation as a symmetry-breaking pitchfork of relative periodic orbits, near and below
    ``B_hint`` (where the runs rotate): the ``rotation_onset`` entry of ``bifurcations.json``.

    1. a time-stepping run of the ``helix`` preset (its noise, its time) with ``beads``, ``mobility``,
       ``radius`` and the field ``B_hint``; from its last state
       :func:`~openmm_sedim.experiments.periodic_orbits.orbit_from_run` (the deterministic flow for
       ``record``) gives the stable rotating orbit there (RuntimeError if it does not rotate);
    2. the non-rotating partner with the spatio-temporal symmetry Φ_{T/2}(x) = R_φ S x + Δ: the candidate
       S (:func:`~openmm_sedim.experiments.periodic_orbits.filament_symmetries`) that the rotating orbit
       breaks least (:func:`~openmm_sedim.experiments.periodic_orbits.mirror_guess`), then symmetric
       shooting at ``B_hint`` from that guess;
    3. :func:`~openmm_sedim.experiments.periodic_orbits.locate_orbit_pitchfork`: down in B by factors
       1.002 until the odd multiplier λ of the half map is above −1, then Brent on −λ − 1 to ± ``rtol``
       relative.

    Returns {"B", "kind": "orbit pitchfork (rotation)", "branches", "period" (the whole orbit's, at B),
    "multiplier" (λ there), "tolerance" [B] and "rtol" (= tolerance/B), "B_brent" (Brent's root, to
    ± ``brent_rtol``·B/2), "bracket" (evaluated points around it), "slope" (d(−λ − 1)/dB, a line through the
    evaluations within 10⁻⁴·B), "noise_B" (the largest deviation from that line, at least
    :data:`~openmm_sedim.experiments.periodic_orbits.FLOQUET_RTOL`, over the slope), "fd_step",
    "fd_bias_B" (the shift of the root by the truncation error of the central difference quotients,
    quadratic in the step, from λ at 3× the step), "symmetry", "rotating_orbit" (B, period, rotation per period,
    |μ|max), "evaluations", "integrations", "wall_s"}.  B = B_brent + fd_bias_B and
    tolerance = brent_rtol·B_brent/2 + noise_B + |fd_bias_B|/2.
    """
    from openmm_sedim.config import params
    from openmm_sedim.engine.simulation import SedimentationSimulation
    from openmm_sedim.experiments import periodic_orbits as po
    from openmm_sedim.model.build import build_model

    log = log or (lambda s: None)
    wall0 = time.perf_counter()
    hydro: dict = {"mobility": mobility}
    if radius is not None:
        hydro["radius"] = radius
    cfg = params.load_config(params.preset_path("helix"), {"model": {"beads": beads, "field": float(B_hint)},
                                                           "hydrodynamics": hydro})
    sim = SedimentationSimulation(build_model(cfg))
    sim.run_until(cfg.run.time)
    log(f"rotation onset: helix preset at B = {B_hint:g} run to t = {sim.time:g}")
    P, _ = po.filament_orbit_problem(beads, mobility, cfg.model.bond_stiffness, radius=cfg.hydrodynamics.radius)
    rot = P.floquet(po.orbit_from_run(P, sim.positions, float(B_hint), record), k=4)
    log(f"rotation onset: orbit of the run at B = {B_hint:g}: T = {rot.period:.8g}, phi = {rot.rotation:.6g}, "
        f"|mu|max = {rot.max_multiplier:.4g}")
    if abs(rot.rotation) < po.ROTATION_TOL:
        raise RuntimeError(f"the run's orbit at B = {B_hint:g} does not rotate (phi = {rot.rotation:.3g}): "
                           "give a B_HINT where the runs rotate")
    candidates = []
    for name, sym in po.filament_symmetries(beads).items():
        Ps, _ = po.filament_orbit_problem(beads, mobility, cfg.model.bond_stiffness, radius=cfg.hydrodynamics.radius,
                                          symmetry=sym)
        u, defect = po.mirror_guess(Ps, rot)
        log(f"rotation onset: symmetry {name}: defect of the rotating orbit {defect:.4g} b")
        candidates.append((defect, name, Ps, u))
    _, name, Ps, u = min(candidates, key=lambda c: c[0])
    start = Ps.solve(u, float(B_hint))
    pf = po.locate_orbit_pitchfork(Ps, [start], guess=float(B_hint), step=1.002, rtol=rtol, log=log)
    lam = po.critical_reflected_multiplier(pf.orbit)
    lo, hi = pf.root.bracket
    # slope and scatter of f = −λ − 1 from a line through the evaluations near the root
    ev = sorted(pf.root.evaluations, key=lambda e: abs(e[0] - pf.B))
    near = [e for e in ev if abs(e[0] - pf.B) <= 1e-4 * pf.B]
    near = near if len(near) >= 3 else ev[:3]
    Bs, fs = np.array([e[0] for e in near]) - pf.B, np.array([e[1] for e in near])
    slope, icpt = np.polyfit(Bs, fs, 1)
    scatter = max(float(np.max(np.abs(fs - (icpt + slope * Bs)))), po.FLOQUET_RTOL)
    # the bias of the central differences (quadratic in the step h): λ at 3h; f = −λ − 1 and the h → 0
    # value λ₀ = λ(h) + (λ(h) − λ(3h))/8, so the h → 0 root lies (λ(h) − λ(3h))/8/slope higher
    coarse = po.critical_reflected_multiplier(Ps.floquet(pf.orbit, 4, fd_step=3 * po.PITCHFORK_FD_STEP, central=True))
    bias_B = float((lam - coarse) / 8.0 / slope)
    noise_B = float(scatter / abs(slope))
    B = pf.B + bias_B
    tolerance = 0.5 * rtol * pf.B + noise_B + 0.5 * abs(bias_B)
    return {"B": B, "kind": "orbit pitchfork (rotation)", "branches": ["orbits-symmetric", "orbits-rotating"],
            "period": 2.0 * pf.orbit.period, "multiplier": lam, "tolerance": tolerance, "rtol": tolerance / B,
            "B_brent": pf.B, "brent_rtol": rtol, "bracket": [lo, hi], "slope": float(slope),
            "noise_B": noise_B, "fd_step": po.PITCHFORK_FD_STEP, "fd_bias_B": bias_B, "symmetry": name,
            "rotating_orbit": {"B": rot.B, "period": rot.period, "rotation": rot.rotation,
                               "max_multiplier": rot.max_multiplier},
            "evaluations": len(pf.root.evaluations), "integrations": P.n_flows + Ps.n_flows,
            "wall_s": time.perf_counter() - wall0}


def branch_rows(problem_beads: int, diagram: Diagram) -> list:
    """One dict per branch point with the keys of :data:`CSV_COLUMNS`, sorted by branch then arclength."""
    rows = []
    for br in diagram.branches:
        for p in br.points:
            n = 3 * problem_beads
            r, V, w = p.u[:n].reshape(-1, 3), p.u[n:n + 3], float(p.u[n + 3])
            o = observables(r, V, w)
            rows.append({"B": p.B, "branch": br.name, **o, "max_re_lambda": p.max_re, "stable": int(p.stable)})
    return rows


def default_sweep_csv(beads: int, mobility: str):
    """The repository's noisy sweep (``data/single_filament/single_filament.csv``, N = 31, RPY) when it
    matches the settings and exists beside the package; else None."""
    path = Path(__file__).resolve().parents[2] / "data" / "single_filament" / "single_filament.csv"
    return path if (beads == 31 and mobility == "rpy" and path.exists()) else None


def _read_sweep(path) -> list:
    import csv

    with open(path) as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    return list(csv.DictReader(lines))


def write_outputs(diagram: Diagram, out_dir, sweep_csv=None, command: str = "") -> list:
    """Write ``branches.csv``, ``bifurcations.json`` and ``diagram.png`` into ``out_dir``; returns the paths."""
    from openmm_sedim.analysis.plots import plot_bifurcation_diagram
    from openmm_sedim.io.fileio import write_text_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = branch_rows(diagram.settings["beads"], diagram)
    lines = ["# " + (command or "openmm_sedim.experiments.bifurcation.write_outputs"),
             "# units: 1,,b^(3/2),b^(3/2),b^(3/2),kappa/(gamma0*b^2),kappa/(gamma0*b^2),1/time,1/time,0/1",
             ",".join(CSV_COLUMNS)]
    for row in rows:
        lines.append(",".join(row[k] if isinstance(row[k], str) else f"{row[k]:.12g}" for k in CSV_COLUMNS))
    write_text_atomic(str(out / "branches.csv"), "\n".join(lines) + "\n")
    paths = [out / "branches.csv"]
    if diagram.orbits:
        from openmm_sedim.experiments.periodic_orbits import ORBIT_COLUMNS

        lines = ["# " + (command or "openmm_sedim.experiments.bifurcation.write_outputs"),
                 "# units: 1,,time,rad,b,b,b,b,deg,deg,b^(3/2),b^(3/2),b^(3/2),b^(3/2),1,0/1,b",
                 ",".join(ORBIT_COLUMNS)]
        for row in diagram.orbit_rows:
            lines.append(",".join(row[k] if isinstance(row[k], str) else f"{row[k]:.12g}" for k in ORBIT_COLUMNS))
        write_text_atomic(str(out / "orbits.csv"), "\n".join(lines) + "\n")
        paths.append(out / "orbits.csv")
    doc = {
        "B1_star": diagram.B1_star if math.isfinite(diagram.B1_star) else None,
        "rotation_onset": diagram.rotation_onset,
        **({"rotation_onset_note": ROTATION_ONSET_NOTE} if diagram.rotation_onset is None else {}),
        "folds": [e for e in diagram.events if e["kind"] == "fold"],
        "hopf": [e for e in diagram.events if e["kind"] == "hopf"],
        "pitchforks": [e for e in diagram.events if e["kind"] == "pitchfork"],
        "branches": [{"name": b.name, "points": len(b.points), "B_range": [min(p.B for p in b.points), max(p.B for p in b.points)],
                      "end": b.end} for b in diagram.branches],
        "orbit_bifurcations": [e for f in diagram.orbits for e in f.events],
        "orbit_branches": [{"name": f.name, "born_at_hopf": f.settings["hopf_B"], "parent": f.parent,
                            "points": len(f.orbits), "B_range": [min(o.B for o in f.orbits), max(o.B for o in f.orbits)],
                            "end": f.end} for f in diagram.orbits],
        "settings": diagram.settings,
        "wall_s": diagram.wall_s,
        "orbits_wall_s": diagram.orbits_wall_s,
        "command": command,
    }
    write_text_atomic(str(out / "bifurcations.json"), json.dumps(doc, indent=2) + "\n")
    sweep = _read_sweep(sweep_csv) if sweep_csv else []
    events = diagram.events + [dict(e, branches=[e["branch"]]) for f in diagram.orbits for e in f.events]
    png = plot_bifurcation_diagram(rows, events, sweep, out / "diagram.png", diagram.orbit_rows)
    return paths + [out / "bifurcations.json", png]
