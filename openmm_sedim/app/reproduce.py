"""``openmm-sedim reproduce``: every experiment of the paper, one generated report.

:func:`reproduce` runs the experiments of :mod:`openmm_sedim.experiments` on a grid
(:data:`FULL`, :data:`QUICK`, or any :class:`Grid`), maps their points over a
``mapper`` (serial, or a Dask cluster through the sweep engine) and writes

* ``DIR/report.json`` — every number, machine-readable (:data:`REPORT_KEYS` at least);
* ``DIR/REPORT.md`` — per section of the paper a table *claim | paper | ours | agrees? |
  command*, the figures (``DIR/report/*.png``) and a paragraph per disagreement
  saying what was tested and what explains it.

Nothing here computes physics: the numbers come from the experiment functions named
in each row's command.  The agreement criteria are stated in :data:`CRITERIA`.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import textwrap
import time as _time
from dataclasses import dataclass, field

import numpy as np

from openmm_sedim.errors import BlowUpError, ConfigError

__all__ = ["Grid", "FULL", "QUICK", "PAPER", "CRITERIA", "REPORT_KEYS", "reproduce", "render_markdown", "rerender",
           "readme_summary"]

#: The paper's numbers compared with (Saggiorato et al., Soft Matter 2015).
PAPER = {
    "B1_star": 1200.0, "B2_star": 1800.0, "helix_alpha_deg": 80.0, "dv_exponent": -2.0, "delta": 11.0,
    "theta_end_deg": 0.0,
}

#: When a number "agrees" with the paper's (stated in the report).
CRITERIA = {
    "threshold_rtol": 0.15,   # B₁*, B₂* within 15 % of the paper's ≈ value
    "ratio_rtol": 0.10,       # B₂*/B₁* within 10 % of 1.5
    "alpha_abs_deg": 3.0,     # helix angle within 3°
    "exponent_abs": 0.15,     # Δv ∝ d^p with |p + 2| ≤ 0.15
    "delta_rtol": 0.20,       # δ within 20 % of 11
    "theta_end_deg": 1.0,     # "θ → 0": θ at the end below 1°
}

#: The sections of the report, in order (keys of ``section_wall_s``).
SECTIONS = ("single_filament", "fixed_shapes", "two_filaments", "three_filaments")

#: The folder of the figures inside ``--out``.
FIGURES = "report"

#: Keys report.json always has.
REPORT_KEYS = ("B1_star", "B1_star_bracket", "B2_star", "helix_alpha_deg", "dv_exponent", "delta", "upper_bends_more",
               "rotated_pair_theta_deg", "three_filament_regimes", "conventions", "version", "git_commit",
               "bifurcation", "provenance")


@dataclass(frozen=True)
class Grid:
    """What :func:`reproduce` computes (sizes and times; lengths b, times γ₀b³/κ)."""

    name: str
    beads: int = 31
    # thresholds
    threshold_rtol: float = 1e-6  # B₁* (roots of σ(B); relative)
    b2_rtol: float = 1e-3         # B₂* (roots of the W indicator: one transient per evaluation; relative)
    B1_guess: float = 2200.0
    B2_guess: float = 3240.0
    readings: tuple = ()          # names from readings.hypothesis_readings() for B₁*
    b2_readings: tuple = ()       # names for B₂* as well
    bifurcation_B_max: float = 1e4  # the relative-equilibrium diagram (issue 13) of the baseline up to this B
    rotation_hint: float | None = None  # also the onset of rotation, a pitchfork of orbits below this B (None: not computed)
    # noisy single-filament runs (Fig. 2) and helices
    noise: float = 1e-6
    amp_B: tuple = (195.0, 1000.0, 2500.0, 4000.0, 8000.0)
    noisy_t_min: float = 6000.0
    noisy_t_max: float = 40000.0
    helix_B: tuple = (8000.0, 9000.0, 10000.0, 12000.0)
    helix_seeds: int = 3
    # fixed shapes (Fig. 4) and δ
    fixed_chi2z: tuple = (0.5, 1.0, 2.0)
    fixed_d_over_L: tuple = (0.5, 1.0, 2.0, 5.0, 8.0, 12.0)
    delta_beads: tuple = (21, 31, 41, 61)
    delta_chi2z: tuple = (0.5, 1.0)
    delta_d_over_L: tuple = (5.0, 6.0, 8.0, 10.0)
    # two filaments (Figs. 5–6)
    pair_B: tuple = (60.0, 195.0, 500.0)
    pair_d_over_L: tuple = (1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
    pair_t_relax: float = 10000.0
    pair_t_window: float = 2000.0
    rot_theta0: tuple = (10.0, 18.0, 30.0)
    rot_d0: tuple = (20.0, 30.0, 45.0)
    rot_B: tuple = (195.0, 500.0)
    rot_eps: tuple = (0.2, 1.0)
    rot_noise: tuple = (0.0, 1e-6)
    rot_noise_where: dict = field(default_factory=dict)  # the runs with D > 0 only where task[key] in values
    rot_t_end: float = 30000.0
    rot_interval: float = 100.0
    # three filaments (Fig. 7)
    tri_layouts: tuple = ("stack", "stack crossed", "stack rotated 30", "stack offset", "triangle", "inverted triangle")
    tri_B: tuple = (30.0, 60.0, 108.0, 195.0, 300.0)
    tri_spacing: tuple = (8.0, 15.0)
    tri_eps: tuple = (0.2, 1.0)
    tri_noise: tuple = (0.0, 1e-6)
    tri_noise_where: dict = field(default_factory=dict)  # the runs with D > 0 only where task[key] in values
    tri_noise_t_end: float | None = None  # their length (None: tri_t_end)
    tri_t_end: float = 100000.0
    tri_interval: float = 500.0
    quick: bool = False
    extra: dict = field(default_factory=dict)


def _all_readings():
    from openmm_sedim.experiments.readings import hypothesis_readings

    return tuple(r.name for r in hypothesis_readings())


#: The full report, sized to under an hour on 2 cores from the timed cost of its points: B₁* of every reading,
#: B₂* of twelve (not N = 41, 61: a transient per evaluation); Fig. 2 at eleven B; helices at every rotating B
#: with three seeds; the rotated pairs and the three-filament search with weak noise on a sub-grid (a noisy
#: run costs 5–8× a deterministic one).
FULL = Grid(name="full", readings=_all_readings(),
            b2_readings=("baseline", "a = 0.3 b", "a = 0.4 b", "a = 0.75 b", "a = b", "Oseen, a = 0.4 b",
                         "Oseen, a = 0.45 b", "Oseen, a = b/2 (eq. 6)", "k_b = 1", "k_b = 10", "cosine bending", "N = 21"),
            amp_B=(50.0, 195.0, 500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0, 4000.0, 6000.0, 8000.0),
            helix_B=(7000.0, 8000.0, 9000.0, 10000.0, 12000.0), helix_seeds=3, rotation_hint=8000.0,
            rot_theta0=(10.0, 18.0, 30.0), rot_d0=(20.0, 30.0, 45.0), rot_B=(195.0, 500.0), rot_eps=(0.2, 1.0),
            rot_noise=(0.0, 1e-6), rot_noise_where={"B": (195.0,), "eps": (0.2,)}, rot_t_end=30000.0, rot_interval=100.0,
            tri_B=(30.0, 60.0, 108.0, 195.0, 300.0), tri_spacing=(8.0, 15.0), tri_eps=(0.2, 1.0), tri_noise=(0.0, 1e-6),
            tri_noise_where={"B": (60.0,), "eps": (1.0,)}, tri_noise_t_end=20000.0, tri_t_end=100000.0, tri_interval=200.0,
            extra={"omitted": {"B₂* of N = 41 and N = 61": "one W-indicator transient of N = 41 took 83 s on this machine "
                                                            "and a root needs 5–7 of them; their B₁* is in"}})

#: ``--quick``: coarse grids, the same code paths (≤ 10 minutes on 2 cores).
QUICK = Grid(
    name="quick", quick=True, threshold_rtol=1e-4, b2_rtol=5e-3,
    readings=("baseline", "L = N b", "a = 0.3 b", "a = 0.75 b", "Oseen, a = 0.45 b", "Oseen, a = b/2 (eq. 6)",
              "k_b = 10", "cosine bending"),
    b2_readings=("baseline",),
    amp_B=(195.0, 1000.0, 2500.0, 8000.0), noisy_t_min=4000.0, noisy_t_max=12000.0,
    helix_B=(8000.0,), helix_seeds=2,
    fixed_chi2z=(1.0,), fixed_d_over_L=(1.0, 5.0, 10.0), delta_beads=(21, 31, 41), delta_chi2z=(1.0,),
    delta_d_over_L=(6.0, 10.0),
    pair_B=(195.0,), pair_d_over_L=(2.0, 4.0, 8.0), pair_t_relax=6000.0, pair_t_window=1000.0,
    rot_theta0=(18.0,), rot_d0=(30.0,), rot_B=(195.0,), rot_eps=(0.2, 1.0), rot_noise=(0.0,), rot_t_end=20000.0,
    rot_interval=200.0,
    tri_layouts=("stack crossed", "triangle"), tri_B=(60.0,), tri_spacing=(8.0,), tri_eps=(1.0,), tri_noise=(0.0,),
    tri_t_end=20000.0, tri_interval=400.0,
)


def check_grid(grid: Grid) -> None:
    """Refuse a grid that names an unknown reading or layout (before anything is written)."""
    from openmm_sedim.experiments.readings import hypothesis_readings
    from openmm_sedim.experiments.regimes import LAYOUTS

    names = {r.name for r in hypothesis_readings()}
    bad = [n for n in tuple(grid.readings) + tuple(grid.b2_readings) if n not in names]
    if bad:
        raise ConfigError("readings", f"unknown readings {bad}; allowed: {', '.join(sorted(names))}")
    if grid.rotation_hint is not None and not 10.0 < grid.rotation_hint <= grid.bifurcation_B_max:
        raise ConfigError("rotation_hint", f"must be None or in (10, bifurcation_B_max = {grid.bifurcation_B_max:g}], "
                                           f"got {grid.rotation_hint:g}")
    bad = [n for n in grid.tri_layouts if n not in LAYOUTS]
    if bad:
        raise ConfigError("tri_layouts", f"unknown layouts {bad}; allowed: {', '.join(LAYOUTS)}")
    for name, where, keys in (("rot_noise_where", grid.rot_noise_where, ("B", "theta0", "d0", "eps")),
                              ("tri_noise_where", grid.tri_noise_where, ("layout", "B", "spacing", "eps"))):
        bad = [k for k in where if k not in keys]
        if bad:
            raise ConfigError(name, f"unknown keys {bad}; allowed: {', '.join(keys)}")


def check_out(out) -> None:
    """Refuse an ``--out`` that exists and is not a directory."""
    out = os.fspath(out)
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError("--out", f"{out} exists and is not a directory")


def serial_mapper(func, items) -> list:
    """``[func(x) for x in items]``: the mapper without a cluster."""
    return [func(x) for x in items]


# ============================================================================ point functions
# Top-level functions of one argument so that a Dask mapper can ship them.

def _threshold_point(task: dict) -> dict:
    """B₁* (and B₂*) of one reading; ``task``: reading, seed shape, guesses, rtol, b2."""
    from openmm_sedim.experiments import readings as rd

    r = task["reading"]
    out = {"name": r.name, "settings": r.settings(), "B_factor": r.B_factor()}
    branch = rd.PlanarBranch(r, seed=task.get("seed"))
    try:
        root = rd.b1_star(r, guess=task["B1_guess"], rtol=task["rtol"], branch=branch)
        out.update(B1_star=root.value, B1_star_bracket=list(root.bracket), B1_evaluations=[list(e) for e in root.evaluations])
    except Exception as exc:  # noqa: BLE001 — any failure of one reading is its row's B1_error, the report goes on
        out.update(B1_star=math.nan, B1_star_bracket=[math.nan, math.nan], B1_error=_cause(exc))
    if task.get("b2"):
        try:
            # the guess: this reading's B₁* times the baseline's B₂*/B₁* guesses (a closer bracket, fewer transients)
            b1 = out["B1_star"]
            g2 = b1 * task["B2_guess"] / task["B1_guess"] if _finite(b1) else task["B2_guess"]
            root = rd.b2_star(r, guess=g2, rtol=task["b2_rtol"])
            out.update(B2_star=root.value, B2_star_bracket=list(root.bracket))
        except Exception as exc:  # noqa: BLE001 — recorded as B2_error
            out.update(B2_star=math.nan, B2_star_bracket=[math.nan, math.nan], B2_error=_cause(exc))
    return out


def _bifurcation_point(task: dict) -> dict:
    """The relative-equilibrium diagram of the baseline (:func:`experiments.bifurcation.compute_diagram`):
    B₁*, the Hopf points, folds, pitchforks and the branch rows of ``diagram.png``; with ``task["rotation_hint"]``
    also the onset of rotation as a pitchfork of relative periodic orbits (if that route fails, the diagram
    without it and the reason as ``rotation_onset_error``)."""
    from openmm_sedim.experiments import bifurcation as bf

    hint, onset_error = task.get("rotation_hint"), None
    try:
        try:
            d = bf.compute_diagram(beads=task["beads"], B_max=task["B_max"], rotation_hint=hint)
        except Exception as exc:  # noqa: BLE001 — the report says the orbit route failed and why
            if hint is None:
                raise
            onset_error = _cause(exc)
            d = bf.compute_diagram(beads=task["beads"], B_max=task["B_max"])
    except Exception as exc:  # noqa: BLE001 — the report says the diagram failed and why
        return {"B1_star": math.nan, "events": [], "rotation_onset": None, "settings": {"B_max": task["B_max"]},
                "wall_s": math.nan, "rows": [], "branches": [], "error": _cause(exc)}
    return {"B1_star": d.B1_star, "events": d.events, "rotation_onset": d.rotation_onset, "settings": d.settings,
            "rotation_onset_error": onset_error,
            "wall_s": d.wall_s, "rows": bf.branch_rows(task["beads"], d),
            "branches": [{"name": b.name, "B_range": [min(p.B for p in b.points), max(p.B for p in b.points)],
                          "end": b.end} for b in d.branches]}


def _single_task(task: dict) -> dict:
    """One task of the single-filament section (``task["kind"]``: threshold, bifurcation, noisy)."""
    return {"threshold": _threshold_point, "bifurcation": _bifurcation_point, "noisy": _noisy_point}[task["kind"]](task)


def _baseline_shape(task: dict) -> dict:
    """The stationary planar shape of the baseline at B (seed of the other N = 31 readings)."""
    from openmm_sedim.experiments import readings as rd

    s = rd.PlanarBranch(rd.Reading(beads=task["beads"])).spectrum(task["B"])
    return {"B": task["B"], "positions": s.positions, "sigma": s.sigma}


def _cause(exc: BaseException) -> str:
    """The message of a failed point: "blew up: ..." for a BlowUpError (a physical outcome), else the type and text."""
    return f"blew up: {exc}" if isinstance(exc, BlowUpError) else f"failed: {type(exc).__name__}: {exc}"


def _blown_up(task: dict, exc: BaseException) -> dict:
    """The row of a point whose run blew up or failed: its task, the cause, no numbers (one failed point
    does not stop the report; its row says why)."""
    return {**{k: v for k, v in task.items() if isinstance(v, (int, float, str))}, "error": _cause(exc)}


def _noisy_point(task: dict) -> dict:
    """One noisy single-filament run, summarised (the NoisyPoint without its frames)."""
    try:
        return _noisy_run(task)
    except Exception as exc:  # noqa: BLE001 — BlowUpError or a failure: recorded in the row
        return {**_blown_up(task, exc), "helix": None, "helix_note": str(exc), "rotating": False,
                "out_of_plane": False}


def _noisy_run(task: dict) -> dict:
    from openmm_sedim.experiments.single_filament import noisy_point, seed_for

    p = noisy_point(task["B"], D=task["D"], seed=seed_for(task["B"], 1 + task["k"]), t_min=task["t_min"],
                    t_max=task["t_max"], beads=task["beads"])
    return {"B": p.B, "k": task["k"], "seed": p.seed, "t_end": p.t_end, "stationary": p.stationary,
            "chi2z": p.chi2z[0], "chi2z_hw": p.chi2z[1], "chi2perp": p.chi2perp[0], "chi2perp_hw": p.chi2perp[1],
            "chi4z": p.chi4z[0], "chi4z_hw": p.chi4z[1], "out_of_plane": p.out_of_plane, "rotating": p.rotating,
            "omega": p.omega, "helix": p.helix, "helix_note": p.helix_note}


def _pair_point(task: dict) -> dict:
    from openmm_sedim.experiments.asymmetry import pair_asymmetry_point

    try:
        return _pair_run(task, pair_asymmetry_point)
    except Exception as exc:  # noqa: BLE001 — BlowUpError or a failure: recorded in the row
        return {**_blown_up(task, exc), "quasi_static": False}


def _pair_run(task, pair_asymmetry_point):
    return pair_asymmetry_point(task["B"], task["d0_over_L"], beads=task["beads"], t_relax=task["t_relax"],
                                t_window=task["t_window"])


def _rotated_point(task: dict) -> dict:
    from openmm_sedim.experiments.rotation import rotated_pair_point

    try:
        return _rotated_run(task, rotated_pair_point)
    except Exception as exc:  # noqa: BLE001 — BlowUpError or a failure: recorded in the row
        return _blown_up(task, exc)


def _rotated_run(task, rotated_pair_point):
    return rotated_pair_point(task["B"], task["theta0"], task["d0"], task["eps"], task["noise"], t_end=task["t_end"],
                              interval=task["interval"], beads=task["beads"], series=True)


def _three_point(task: dict) -> dict:
    from openmm_sedim.experiments.regimes import three_filament_point

    try:
        return _three_run(task, three_filament_point)
    except Exception as exc:  # noqa: BLE001 — BlowUpError or a failure: recorded in the row
        return {**_blown_up(task, exc), "regime": "blew up" if isinstance(exc, BlowUpError) else "failed", "n_bundles_end": -1, "period": math.nan,
                "phase_shift_1": math.nan, "phase_shift_2": math.nan}


def _three_run(task, three_filament_point):
    return three_filament_point(task["layout"], task["B"], task["spacing"], task["eps"], task["noise"],
                                t_end=task["t_end"], interval=task["interval"], beads=task["beads"])


# ============================================================================ sections
def _single_filament(grid: Grid, mapper, log) -> dict:
    from openmm_sedim.experiments import readings as rd
    from openmm_sedim.experiments.helix import alpha_constancy, helix_angles
    from openmm_sedim.analysis.filament import combine_helix_fits

    N = grid.beads
    all_r = {r.name: r for r in rd.hypothesis_readings()}
    names = list(dict.fromkeys(("baseline",) + tuple(grid.readings)))
    if N != 31:  # a reduced grid: the readings at this N
        all_r = {n: dataclasses.replace(r, beads=N) if r.beads == 31 else r for n, r in all_r.items()}
    log("single filament: baseline planar shape")
    seed = mapper(_baseline_shape, [{"B": grid.B1_guess, "beads": N}])[0]
    tasks = []
    for n in names:
        r = all_r[n]
        if r.length != "N-1":
            continue  # the same physics as another reading: a conversion of B (below)
        tasks.append({"reading": r, "seed": seed["positions"] if r.beads == N else None, "B1_guess": grid.B1_guess,
                      "B2_guess": grid.B2_guess, "rtol": grid.threshold_rtol, "b2_rtol": grid.b2_rtol,
                      "b2": n in grid.b2_readings})
    ntasks = [{"kind": "noisy", "B": B, "k": 0, "D": grid.noise, "t_min": grid.noisy_t_min,
               "t_max": grid.noisy_t_max, "beads": N} for B in sorted(set(grid.amp_B) | set(grid.helix_B))]
    ntasks += [{"kind": "noisy", "B": B, "k": k, "D": grid.noise, "t_min": grid.noisy_t_min, "t_max": grid.noisy_t_max,
                "beads": N} for B in grid.helix_B for k in range(1, grid.helix_seeds)]
    for t in tasks:
        t["kind"] = "threshold"
    btask = {"kind": "bifurcation", "beads": N, "B_max": grid.bifurcation_B_max, "rotation_hint": grid.rotation_hint}
    log(f"single filament: thresholds of {len(tasks)} readings, the bifurcation diagram, {len(ntasks)} noisy runs")
    # one map, the long tasks first (the diagram, the B₂* roots, the noisy runs at large B): no idle worker
    # between the parts of the section
    ttasks = sorted(tasks, key=lambda t: (-t["reading"].beads, not t["b2"]))
    ntasks = sorted(ntasks, key=lambda t: -t["B"])
    done = mapper(_single_task, [btask] + ttasks + ntasks)
    bif = done[0]
    res = {t["reading"].name: p for t, p in zip(ttasks, done[1:1 + len(ttasks)])}
    noisy = list(done[1 + len(ttasks):])
    for n in names:  # L = N b: the physical reading of the same filament, B rescaled
        r = all_r[n]
        if r.length != "N-1":
            same = [v for v in res.values() if v["settings"]["beads"] == r.beads and v["name"] == "baseline"]
            base = same[0] if same else None
            f = r.B_factor()
            res[n] = {"name": n, "settings": r.settings(), "B_factor": f, "derived_from": "baseline",
                      "B1_star": base["B1_star"] * f if base else math.nan,
                      "B1_star_bracket": [x * f for x in base["B1_star_bracket"]] if base else [math.nan] * 2,
                      "B2_star": base.get("B2_star", math.nan) * f if base else math.nan}
    readings = [res[n] for n in names]
    base = res["baseline"]

    noisy.sort(key=lambda p: (p["B"], p["k"]))
    amps = [p for p in noisy if p["k"] == 0 and p["B"] in grid.amp_B and "error" not in p]
    helix = []
    for B in grid.helix_B:
        runs = [p for p in noisy if p["B"] == B]
        fits = [p["helix"] for p in runs if p["helix"] is not None]
        row = {"B": B, "seeds": len(runs), "rotating": sum(p["rotating"] for p in runs), "fits": len(fits)}
        if fits:
            h = combine_helix_fits(fits)
            row.update(radius=h.radius, radius_err=h.radius_err, pitch=h.pitch, pitch_err=h.pitch_err, turns=h.turns)
            row.update(helix_angles(h.radius, h.radius_err, h.pitch, h.pitch_err))
        else:
            row.update({k: math.nan for k in ("radius", "radius_err", "pitch", "pitch_err", "turns", "alpha_2piR",
                                              "alpha_2piR_err", "alpha_R", "alpha_R_err")})
            row["notes"] = "; ".join(sorted({p["helix_note"] for p in runs if p["helix_note"]})) or "no rotating run"
        helix.append(row)
    for p in noisy:
        p.pop("helix")
    return {"readings": readings, "B1_star": base["B1_star"], "B1_star_bracket": base["B1_star_bracket"],
            "B1_evaluations": base.get("B1_evaluations", []), "B2_star": base.get("B2_star", math.nan),
            "B2_star_bracket": base.get("B2_star_bracket", [math.nan, math.nan]),
            "amplitudes": amps, "noisy_runs": noisy, "helix": helix, "bifurcation": bif,
            "alpha_constancy": {k: alpha_constancy(helix, k) for k in ("alpha_2piR", "alpha_R")}}


def _fixed_shapes(grid: Grid, log) -> dict:
    from openmm_sedim.experiments.delta import delta_exponents, delta_table
    from openmm_sedim.theory.continuum import fixed_shape_summary, fixed_shape_table

    log("fixed shapes: Δv(d) and δ")
    table = fixed_shape_table(grid.beads, grid.fixed_chi2z, grid.fixed_d_over_L)
    far = [x for x in grid.fixed_d_over_L if x >= 5.0]
    summary = fixed_shape_summary(table, d_min_over_L=5.0) if len(far) >= 2 else {}
    rows = delta_table(grid.delta_beads, grid.delta_chi2z, grid.delta_d_over_L)
    return {"table": {k: [float(x) for x in v] for k, v in table.items()}, "summary": summary,
            "delta_rows": rows, "delta_exponents": delta_exponents(rows) if len(grid.delta_beads) >= 2 else {}}


def _two_filaments(grid: Grid, mapper, log) -> dict:
    from openmm_sedim.theory.continuum import fit_power_law

    log("two filaments: co-planar pairs")
    tasks = [{"B": B, "d0_over_L": x, "beads": grid.beads, "t_relax": grid.pair_t_relax, "t_window": grid.pair_t_window}
             for B in grid.pair_B for x in grid.pair_d_over_L]
    pairs = mapper(_pair_point, tasks)
    expo = {}
    for B in grid.pair_B:
        sel = [r for r in pairs if r["B"] == B and r["quasi_static"] and r["d_over_L"] >= 3.0 and r["dv"] > 0]
        expo[f"{B:g}"] = fit_power_law(np.array([r["d_over_L"] for r in sel]), np.array([r["dv"] for r in sel]))[0] \
            if len(sel) >= 2 else math.nan
    qs = [r for r in pairs if r["quasi_static"]]
    log("two filaments: rotated pairs")
    rtasks = [{"B": B, "theta0": th, "d0": d, "eps": e, "noise": D, "t_end": grid.rot_t_end, "interval": grid.rot_interval,
               "beads": grid.beads}
              for B in grid.rot_B for th in grid.rot_theta0 for d in grid.rot_d0 for e in grid.rot_eps for D in grid.rot_noise]
    rtasks = [t for t in rtasks if _wanted(t, grid.rot_noise_where)]
    rot = _mapped(mapper, _rotated_point, rtasks, key=lambda t: (-(t["noise"] > 0), -t["B"]))
    return {"pairs": pairs, "dv_exponent": expo, "upper_bends_more": bool(qs) and all(r["asym"] > 0 for r in qs),
            "rotated": rot}


def _three_filaments(grid: Grid, mapper, log) -> dict:
    tasks = [{"layout": lay, "B": B, "spacing": s, "eps": e, "noise": D,
              "t_end": grid.tri_t_end if D == 0 or grid.tri_noise_t_end is None else grid.tri_noise_t_end,
              "interval": grid.tri_interval, "beads": grid.beads}
             for lay in grid.tri_layouts for B in grid.tri_B for s in grid.tri_spacing for e in grid.tri_eps
             for D in grid.tri_noise]
    tasks = [t for t in tasks if _wanted(t, grid.tri_noise_where)]
    log(f"three filaments: {len(tasks)} layouts")
    return {"regimes": _mapped(mapper, _three_point, tasks, key=lambda t: (-(t["noise"] > 0) * t["t_end"], -t["B"]))}


def _wanted(task: dict, where: dict) -> bool:
    """A task without noise, or a noisy one inside the sub-grid ``where`` ({key: allowed values})."""
    return task["noise"] == 0 or all(task[k] in v for k, v in where.items())


def _mapped(mapper, func, tasks, key):
    """``mapper(func, tasks)`` with the tasks submitted in the order of ``key`` (the long ones first,
    so that no worker idles at the end), the results returned in the order of ``tasks``."""
    order = sorted(range(len(tasks)), key=lambda i: key(tasks[i]))
    done = mapper(func, [tasks[i] for i in order])
    out = [None] * len(tasks)
    for i, r in zip(order, done):
        out[i] = r
    return out


# ============================================================================ the report
def _finite(x):
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return _jsonable(dataclasses.asdict(x))
    return x


def _conventions(grid: Grid) -> dict:
    from openmm_sedim.experiments.stability import single_filament_config

    cfg = single_filament_config(grid.B1_guess, grid.beads)
    return {
        "units": "b = kappa = gamma0 = 1; time gamma0*b^3/kappa; eta = gamma0/(3 pi b)",
        "B": "B = N f L^2/kappa with L = (N-1) b (thresholds of the reading 'L = N b' are rescaled by (N/(N-1))^2)",
        "chi": "chi_n = int r phi_n ds, s-normalised free-free eigenfunctions, trapezoid rule on the beads",
        "dv_sign": "dv = v_z(lower) - v_z(upper) > 0 is attraction",
        "asymmetry": "Delta = (A_upper - A_lower)/(L/2) > 0: the upper filament is more bent",
        "baseline_config": cfg.to_dict(),
        "grid": grid.name, "quick": grid.quick, "criteria": CRITERIA, "paper": PAPER,
    }


def _machine() -> dict:
    """Where the report ran: host name, CPU model and count, OS, Python."""
    import platform

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"node": platform.node(), "cpu": cpu, "cpus": os.cpu_count(), "system": platform.platform(),
            "python": platform.python_version()}


def _bifurcation_summary(bif: dict) -> dict:
    """The exact thresholds of the diagram: B₁*, the Hopf point of the drifting branch, the
    saddle-node where the second planar branch (the W) is born, the rotation onset (None: no
    rotating relative equilibrium up to B_max)."""
    ev = bif["events"]
    hopf = [e for e in ev if e["kind"] == "hopf"]
    folds = [e for e in ev if e["kind"] == "fold"]
    drift_hopf = next((e for e in hopf if e["branches"][0].startswith("drifting")), None)
    w_fold = next((e for e in folds if e["branches"][0].startswith("planar-")), None)
    return {"B1_star": bif["B1_star"], "hopf_drifting": drift_hopf, "planar_saddle_node": w_fold,
            "rotation_onset": bif["rotation_onset"], "hopf": hopf, "folds": folds,
            "pitchforks": [e for e in ev if e["kind"] == "pitchfork"], "branches": bif["branches"],
            "B_max": bif["settings"]["B_max"], "settings": bif["settings"], "wall_s": bif["wall_s"],
            "error": bif.get("error"), "rotation_onset_error": bif.get("rotation_onset_error")}


def reproduce(out, quick: bool = False, grid: Grid | None = None, mapper=None, log=None, command: str = "",
              workers: int | None = None) -> dict:
    """Run every experiment on ``grid`` (default :data:`QUICK` if ``quick`` else :data:`FULL`)
    and write ``out/report.json``, ``out/REPORT.md`` and ``out/report/*.png``.

    ``mapper(func, items) -> list`` runs the points (default :func:`serial_mapper`; the CLI
    passes a Dask mapper).  ``command`` and ``workers`` are recorded in the provenance.
    Returns the report dict (the content of report.json).
    """
    from openmm_sedim._version import package_version
    from openmm_sedim.io.fileio import git_revision, write_text_atomic

    grid = grid or (QUICK if quick else FULL)
    check_grid(grid)
    mapper = mapper or serial_mapper
    log = log or (lambda s: None)
    out = os.fspath(out)
    check_out(out)
    try:
        os.makedirs(os.path.join(out, FIGURES), exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create {out}: {exc.strerror}") from None
    t0 = _time.perf_counter()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    times = {}

    def timed(name, f):
        t = _time.perf_counter()
        r = f()
        times[name] = _time.perf_counter() - t
        return r

    single = timed("single_filament", lambda: _single_filament(grid, mapper, log))
    fixed = timed("fixed_shapes", lambda: _fixed_shapes(grid, log))
    two = timed("two_filaments", lambda: _two_filaments(grid, mapper, log))
    three = timed("three_filaments", lambda: _three_filaments(grid, mapper, log))
    rot = two["rotated"]
    bif = _bifurcation_summary(single["bifurcation"])
    rep = {
        "B1_star": single["B1_star"], "B1_star_bracket": single["B1_star_bracket"], "B1_star_rtol": grid.threshold_rtol,
        "B2_star_rtol": grid.b2_rtol, "bifurcation": bif,
        "B2_star": single["B2_star"], "B2_star_bracket": single["B2_star_bracket"],
        "helix_alpha_deg": {f"{h['B']:g}": {k: h.get(k) for k in ("alpha_2piR", "alpha_2piR_err", "alpha_R", "alpha_R_err",
                                                                   "radius", "radius_err", "pitch", "pitch_err", "fits", "seeds",
                                                                   "rotating", "turns", "notes")}
                            for h in single["helix"]},
        "dv_exponent": two["dv_exponent"],
        "dv_exponent_fixed_shape": fixed["summary"].get("exponent_frozen", math.nan),
        "delta": {"scalar_kernel": fixed["summary"].get("delta_scalar", math.nan),
                  "full_far_field": fixed["summary"].get("delta_oseen", math.nan),
                  "by_normalisation": fixed["delta_rows"], "exponents": fixed["delta_exponents"]},
        "upper_bends_more": two["upper_bends_more"],
        "rotated_pair_theta_deg": [{"B": r["B"], "theta0": r["theta0"], "d0": r["d0"], "eps": r["eps"], "noise": r["noise"],
                                    "start": r["theta"][0] if r.get("theta") else r["theta0"], "min": r.get("theta_min"),
                                    "end": r.get("theta_end"), "t_min": r.get("t_theta_min"), "coplanar": r.get("coplanar"),
                                    "regrows": r.get("regrows"), "t_contact": r.get("t_contact"),
                                    "theta_contact": r.get("theta_contact"), "error": r.get("error")} for r in rot],
        "three_filament_regimes": three["regimes"],
        "readings": single["readings"], "alpha_constancy": single["alpha_constancy"],
        "amplitudes": single["amplitudes"], "noisy_runs": single["noisy_runs"], "pairs": two["pairs"],
        "rotated_pairs": [{k: v for k, v in r.items() if k not in ("time", "theta")} for r in rot],
        "fixed_shape": fixed["summary"],
        "conventions": _conventions(grid), "version": package_version(), "git_commit": git_revision(short=False),
        "generated": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "wall_s": _time.perf_counter() - t0, "section_wall_s": times,
        "provenance": {"command": command or "openmm_sedim.app.reproduce.reproduce", "workers": workers,
                       "machine": _machine(), "started": started, "grid": dataclasses.asdict(grid)},
    }
    rep = _jsonable(rep)
    figs = _figures(out, single, fixed, two, three)
    rep["figures"] = figs
    write_text_atomic(os.path.join(out, "report.json"), json.dumps(rep, indent=1, sort_keys=True) + "\n")
    write_text_atomic(os.path.join(out, "REPORT.md"), render_markdown(rep))
    log(f"reproduce: report written to {os.path.join(out, 'REPORT.md')} in {rep['wall_s']:.0f} s")
    return rep


def _figures(out, single, fixed, two, three) -> dict:
    from openmm_sedim.analysis import reproduce_plots as rp
    from openmm_sedim.analysis.plots import plot_bifurcation_diagram

    d = os.path.join(out, FIGURES)
    f = {}
    f["amplitudes"] = rp.plot_amplitudes_vs_B(single["amplitudes"], os.path.join(d, "fig2_amplitudes.png"),
                                              single["B1_star"], single["B2_star"])
    curves = [(r["name"], r.get("B1_evaluations", []), r["B1_star"]) for r in single["readings"] if r.get("B1_evaluations")]
    bif = single["bifurcation"]
    noisy = [{"B": r["B"], "chi2z": r["chi2z"], "chi2perp": r["chi2perp"], "drift": math.nan,
              "omega": r["omega"] if _finite(r.get("omega")) else math.nan}
             for r in single["noisy_runs"] if "error" not in r and r["k"] == 0]
    if bif["rows"]:
        f["diagram"] = str(plot_bifurcation_diagram(bif["rows"], bif["events"], noisy, os.path.join(d, "diagram.png")))
    f["sigma"] = rp.plot_sigma(curves, os.path.join(d, "sigma_readings.png"))
    f["helix"] = rp.plot_helix(single["helix"], os.path.join(d, "helix_alpha.png"))
    f["delta"] = rp.plot_delta(fixed["delta_rows"], os.path.join(d, "fig4_delta.png"))
    f["pairs"] = rp.plot_pairs([r for r in two["pairs"] if "error" not in r], os.path.join(d, "fig6_pairs.png"))
    f["rotated"] = rp.plot_rotated([r for r in two["rotated"] if "error" not in r], os.path.join(d, "fig6_rotated_theta.png"))
    f["regimes"] = rp.plot_regimes(three["regimes"], os.path.join(d, "fig7_regimes.png"))
    return {k: os.path.relpath(v, out) for k, v in f.items()}


# ============================================================================ Markdown
def _fmt(x, digits=4):
    if not _finite(x):
        return "—"
    return f"{x:.{digits}g}"


def _yes(ok) -> str:
    return "yes" if ok else "**no**"


def _by_B(d: dict) -> list:
    """Items of a dict keyed by B in increasing B (report.json's keys are strings, sorted as text)."""
    return sorted(d.items(), key=lambda kv: float(kv[0]))


def _short(text: str, n: int) -> str:
    """``text`` cut to at most ``n`` characters at a word boundary, with an ellipsis when cut."""
    return textwrap.shorten(str(text), n, placeholder=" …")


def rerender(out) -> dict:
    """Write ``out/REPORT.md`` again from ``out/report.json`` with this version's renderer.

    The numbers and figures are those of the run that wrote report.json; only the text
    changes.  The renderer's version, git commit and date are recorded in
    ``report.json`` under ``provenance.rendered`` (and named in the report's header).
    Raises :class:`ConfigError` (``--out``) when there is no readable report.json.
    """
    from openmm_sedim._version import package_version
    from openmm_sedim.io.fileio import git_revision, write_text_atomic

    path = os.path.join(os.fspath(out), "report.json")
    try:
        with open(path) as fh:
            rep = json.load(fh)
    except (OSError, ValueError) as exc:
        raise ConfigError("--out", f"no readable report.json in {out} ({type(exc).__name__}: {exc}); "
                          "run `openmm-sedim reproduce --out DIR` first") from None
    missing = [k for k in REPORT_KEYS + ("provenance",) if k not in rep]
    if missing:
        raise ConfigError("--out", f"{path} is not a report.json of openmm-sedim reproduce (no {', '.join(missing)})")
    rep["provenance"]["rendered"] = {"version": package_version(), "git_commit": git_revision(short=False),
                                     "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    write_text_atomic(path, json.dumps(rep, indent=1, sort_keys=True) + "\n")
    write_text_atomic(os.path.join(os.fspath(out), "REPORT.md"), render_markdown(rep))
    return rep


def render_markdown(rep: dict) -> str:
    """REPORT.md from the content of report.json (pure: the same dict, the same text)."""
    c = rep["conventions"]
    crit = c["criteria"]
    paper = c["paper"]
    quick = c["quick"]
    L: list[str] = []
    w = L.append
    w("# Reproduction of Saggiorato, Elgeti, Winkler & Gompper, Soft Matter 2015")
    w("")
    if quick:
        w("> **QUICK REPORT** (`--quick`): coarse grids and short runs, the same code paths as the full report. "
          "Numbers are indicative; the full report is `openmm-sedim reproduce --out DIR`.")
        w("")
    pv = rep["provenance"]
    m = pv["machine"]
    w(f"Generated by `{pv['command']}` — openmm_sedim {rep['version']}, git {rep['git_commit'] or 'unknown'}, started "
      f"{pv['started']}, finished {rep['generated']}, wall time {rep['wall_s']:.0f} s on {pv['workers'] or 1} worker(s), "
      f"machine {m['node']} ({m['cpus']} × {m['cpu']}, {m['system']}, Python {m['python']}); every number below is in "
      "`report.json` next to this file.  Nothing here is edited by hand.")
    if pv.get("rendered"):
        rd = pv["rendered"]
        w("")
        w(f"The text was rendered again from that `report.json` by `openmm-sedim reproduce --out DIR --render-only` "
          f"(openmm_sedim {rd['version']}, git {rd['git_commit'] or 'unknown'}, {rd['date']}): the numbers and figures "
          "are those of the run above.")
    w("")
    w("Wall time per section: " + ", ".join(f"{k.replace('_', ' ')} {rep['section_wall_s'][k]:.0f} s" for k in SECTIONS if k in rep["section_wall_s"])
      + ".")
    w("")
    w(_grid_paragraph(pv["grid"], len(rep["rotated_pair_theta_deg"]), len(rep["three_filament_regimes"])))
    w("")
    w("## Conventions")
    w("")
    for k in ("units", "B", "chi", "dv_sign", "asymmetry"):
        w(f"* **{k}**: {c[k]}")
    w("* **agrees?**: B₁*, B₂* within {:.0%} of the paper's value; B₂*/B₁* within {:.0%} of 1.5; helix angle within {:g}°; "
      "Δv exponent within ±{:g} of −2; δ within {:.0%} of 11; θ → 0 means θ_end < {:g}°.".format(
          crit["threshold_rtol"], crit["ratio_rtol"], crit["alpha_abs_deg"], crit["exponent_abs"], crit["delta_rtol"],
          crit["theta_end_deg"]))
    w("")
    cmd = "`openmm-sedim reproduce --out DIR" + (" --quick`" if quick else "`")

    # ---------------------------------------------------------------- section 1
    B1, B2 = rep["B1_star"], rep["B2_star"]
    br1 = rep["B1_star_bracket"]
    tol = rep["B1_star_rtol"]
    ratio = B2 / B1 if _finite(B1) and _finite(B2) else math.nan
    alpha = rep["helix_alpha_deg"]
    a_vals = [(B, v) for B, v in _by_B(alpha) if _finite(v.get("alpha_2piR"))]
    w("## 1. One filament: shapes, thresholds, helices (Sec. 3.1, Figs. 1–3)")
    w("")
    w("| claim | paper | ours (uncertainty) | agrees? | command |")
    w("|---|---|---|---|---|")
    amps = rep["amplitudes"]
    low = [a for a in amps if a["B"] < paper["B1_star"]]
    if low:
        planar = all(not a["out_of_plane"] for a in low)
        Bs = ", ".join(f"{a['B']:g}" for a in low)
        perp = ", ".join(_fmt(a["chi2perp"], 2) for a in low)
        state = "planar" if planar else "out of plane at some B"
        w(f"| planar V/U below B₁* (noisy runs at B = {Bs}) | planar | {state} (\\|χ₂,⊥\\| = {perp}) | "
          f"{_yes(planar)} | {cmd} (`experiments.single_filament.noisy_point`) |")
    bif = rep["bifurcation"]
    hopf, wfold, onset = bif["hopf_drifting"], bif["planar_saddle_node"], bif["rotation_onset"]
    bcmd = f"`openmm-sedim bifurcation --out DIR --beads {c['baseline_config']['model']['beads']} --B-max {bif['B_max']:g}`"
    b1c = bif["B1_star"]
    agree = f", {abs(b1c / B1 - 1):.1g} relative apart" if _finite(b1c) and _finite(B1) else ""
    w(f"| B₁*: the planar shape turns unstable out of plane | ≈ {paper['B1_star']:g} | **{_fmt(B1, 8)}** (root of σ(B) to "
      f"±{tol:g} relative, bracket {_fmt(br1[0], 9)}–{_fmt(br1[1], 9)}; the continuation's pitchfork of the planar branch: "
      f"{_fmt(b1c, 9)}{agree}) | {_yes(_finite(B1) and abs(B1 / paper['B1_star'] - 1) <= crit['threshold_rtol'])} | "
      "`python -c \"from openmm_sedim.experiments.readings import b1_star; print(b1_star().value)\"`; "
      f"{bcmd} (`B1_star`) |")
    w("| the drifting deck chair loses stability | — | "
      + (f"Hopf point at **B = {_fmt(hopf['B'], 8)}** (frequency {_fmt(hopf['frequency'], 4)}, period "
         f"{_fmt(hopf['period'], 4)}): stable only for {_fmt(B1, 6)} < B < {_fmt(hopf['B'], 6)}" if hopf else
         f"no Hopf point on the drifting branch up to {bif['B_max']:g}")
      + f" | — | {bcmd} (`hopf`) |")
    w("| a planar W exists | — | "
      + (f"born in a saddle-node at **B = {_fmt(wfold['B'], 8)}** (branch {wfold['branches'][0]})" if wfold else
         f"no second planar branch up to {bif['B_max']:g}")
      + f" | — | {bcmd} (`folds`) |")
    ocmd = bcmd[:-1] + " --rotation-onset`" if _orbit_onset(onset) else bcmd
    w("| onset of rotation | (B₂*) | " + _onset_cell(bif) + f" | — | {ocmd} (`rotation_onset`) |")
    b2txt = (f"{_fmt(B2, 5)} (root of the W indicator to ±{rep['B2_star_rtol']:g} relative, bracket {_fmt(rep['B2_star_bracket'][0], 6)}–"
             f"{_fmt(rep['B2_star_bracket'][1], 6)})" if _finite(B2) else "not computed in this grid")
    w(f"| B₂*: W shapes on the way to the U (transient W indicator) | ≈ {paper['B2_star']:g} | {b2txt} | "
      f"{_yes(_finite(B2) and abs(B2 / paper['B2_star'] - 1) <= crit['threshold_rtol'])} | "
      "`python -c \"from openmm_sedim.experiments.readings import b2_star; print(b2_star().value)\"` |")
    ratios = [f"{_fmt(x / B1, 3)} ({name})" for name, x in (("W indicator", B2), ("Hopf", hopf["B"] if hopf else None),
                                                             ("planar saddle-node", wfold["B"] if wfold else None),
                                                             ("rotation onset", onset["B"] if onset else None))
              if _finite(x) and _finite(B1)]
    w(f"| B₂*/B₁* | 1.5 | {'; '.join(ratios) or '—'} | {_yes(_finite(ratio) and abs(ratio / 1.5 - 1) <= crit['ratio_rtol'])} "
      "| (the rows above) |")
    for B, v in a_vals:
        ok = abs(v["alpha_2piR"] - paper["helix_alpha_deg"]) <= crit["alpha_abs_deg"]
        ok2 = abs(v["alpha_R"] - paper["helix_alpha_deg"]) <= crit["alpha_abs_deg"]
        w(f"| helix angle α at B = {B} (tan α = pitch/(2πR); pitch/R) | 4π/9 = 80° | {_fmt(v['alpha_2piR'], 4)} ± "
          f"{_fmt(v['alpha_2piR_err'], 2)}°; {_fmt(v['alpha_R'], 4)} ± {_fmt(v['alpha_R_err'], 2)}° (R = {_fmt(v['radius'], 4)} ± "
          f"{_fmt(v['radius_err'], 2)} b, pitch = {_fmt(v['pitch'], 4)} ± {_fmt(v['pitch_err'], 2)} b, {v['fits']} of "
          f"{v['seeds']} seeds) | {_yes(ok)}; {_yes(ok2)} | {cmd} (`experiments.helix`) |")
    if not a_vals:
        w(f"| helix angle α | 4π/9 = 80° | no accepted helix fit at B = {', '.join(alpha) or '—'} | **no** | {cmd} |")
    for key, label in (("alpha_2piR", "tan α = pitch/(2πR)"), ("alpha_R", "tan α = pitch/R")):
        ac = rep["alpha_constancy"][key]
        if ac.get("n", 0) >= 3:
            const = abs(ac["slope"]) <= 2 * ac["slope_err"] and ac["chi2_dof"] <= 3.0
            w(f"| α constant for all B > B₂* ({label}) | constant | mean {_fmt(ac['mean'], 4)} ± {_fmt(ac['mean_err'], 2)}°; "
              f"dα/dB = {_fmt(ac['slope'], 3)} ± {_fmt(ac['slope_err'], 2)} °/unit B over {ac['n']} B, χ²/dof against the "
              f"mean = {_fmt(ac['chi2_dof'], 3)} (constant: |slope| ≤ 2σ and χ²/dof ≤ 3) | {_yes(const)} | {cmd} |")
        elif ac.get("n", 0) == 2:
            const = ac["chi2_dof"] <= 3.0
            w(f"| α constant for all B > B₂* ({label}) | constant | only 2 B with an accepted helix fit (no slope): "
              f"mean {_fmt(ac['mean'], 4)} ± {_fmt(ac['mean_err'], 2)}°, χ²/dof of the two against their mean = "
              f"{_fmt(ac['chi2_dof'], 3)} (constant: χ²/dof ≤ 3) | {_yes(const)} | {cmd} |")
        elif key == "alpha_2piR":
            w(f"| α constant for all B > B₂* | constant | only {ac.get('n', 0)} B with an accepted helix fit: not tested | "
              f"— | {cmd} |")
    nofit = [f"{B} ({v.get('notes') or 'no accepted fit'})" for B, v in _by_B(alpha) if not _finite(v.get("alpha_2piR"))]
    if nofit and a_vals:
        w(f"| helix at the other B | — | no accepted helix fit at B = {'; '.join(nofit)} | — | {cmd} |")
    w("")
    f = rep["figures"]
    w(f"![Fig. 2: stationary amplitudes against B]({f['amplitudes']})"
      + (f"  ![bifurcation diagram]({f['diagram']})" if "diagram" in f else
         f"  (no bifurcation diagram: {rep['bifurcation'].get('error')})"))
    w("")
    w("Left: the paper's Fig. 2 regenerated (stationary amplitudes of the noisy runs, 66 % intervals).  Right: the "
      "relative-equilibrium branches of the same filament (stable solid, unstable dashed; o pitchfork, s fold, "
      "* Hopf) with the same noisy runs as triangles.")
    w("")
    w(_b2_paragraph(rep))
    w("")
    w(_noisy_table(rep))
    w("")
    w(f"![σ(B) of the readings]({f['sigma']})  ![helix angle]({f['helix']})")
    w("")
    w("### Hypothesis 1: the 1.8× scale of the thresholds")
    w("")
    w("Each reading changes one thing in the baseline (N = 31, RPY with a = b/2, k_b = 100 κ/b³, eq. 2 bending, "
      "L = (N − 1) b in B).  B₁* is the root of σ(B) (the out-of-plane Jacobian block at the stationary planar shape, "
      "found by Newton), B₂* that of the W indicator.  Thresholds in the reading's own B.")
    w("")
    w("| reading | B₁* | B₁*/1200 | B₂* | B₂*/1800 | B₂*/B₁* |")
    w("|---|---|---|---|---|---|")
    for r in rep["readings"]:
        b1, b2 = r.get("B1_star"), r.get("B2_star")
        note = f" ({_short(r['B1_error'], 80)})" if r.get("B1_error") else ""
        note2 = f" ({_short(r['B2_error'], 80)})" if r.get("B2_error") else ""
        w(f"| {r['name']} | {_fmt(b1, 5)}{note} | {_fmt(b1 / 1200.0, 3) if _finite(b1) else '—'} | {_fmt(b2, 5)}{note2} | "
          f"{_fmt(b2 / 1800.0, 3) if _finite(b2) else '—'} | {_fmt(b2 / b1, 3) if _finite(b1) and _finite(b2) else '—'} |")
    w("")
    w(_threshold_paragraph(rep))
    w("")

    # ---------------------------------------------------------------- section 2
    de = rep["delta"]
    w("## 2. Two fixed shapes: Δv(d) and the factor δ (Fig. 4)")
    w("")
    w("| claim | paper | ours (uncertainty) | agrees? | command |")
    w("|---|---|---|---|---|")
    p = rep["dv_exponent_fixed_shape"]
    w(f"| Δv ∝ d⁻² for d > L (fixed shapes) | −2 | {_fmt(p, 4)} (fit over d/L ≥ 5) | "
      f"{_yes(_finite(p) and abs(p + 2) <= crit['exponent_abs'])} | `python scripts/fig_fixed_shape.py` / "
      "`theory.continuum.fixed_shape_summary` |")
    ds = de.get("scalar_kernel")
    w(f"| simulation ÷ appendix-B formula | δ ≈ 11 | {_fmt(ds, 4)} (scalar kernel as printed); {_fmt(de.get('full_far_field'), 4)} "
      f"(full far field with the dyadic term) | {_yes(_finite(ds) and abs(ds / 11 - 1) <= crit['delta_rtol'])} | "
      "`experiments.delta.delta_table` |")
    w("")
    w(f"![δ by normalisation and L]({f['delta']})")
    w("")
    w("### Hypothesis 2: δ ≈ 11 from the normalisation after x = s/L")
    w("")
    w("| L | formula on s, amplitude on s | formula on x, amplitude on x | formula on s, amplitude on x | "
      "formula on x, amplitude on s |")
    w("|---|---|---|---|---|")
    rows = de["by_normalisation"]
    for Lv in sorted({r["L"] for r in rows}):
        g = {(r["formula"], r["amplitude"]): r["delta"] for r in rows if r["L"] == Lv}
        w(f"| {Lv:g} | {_fmt(g.get(('s', 's')), 4)} | {_fmt(g.get(('x', 'x')), 4)} | {_fmt(g.get(('s', 'x')), 4)} | "
          f"{_fmt(g.get(('x', 's')), 4)} |")
    ex = de.get("exponents", {})
    if ex:
        w(f"| δ ∝ L^p: p | {_fmt(ex.get('s/s'), 3)} | {_fmt(ex.get('x/x'), 3)} | {_fmt(ex.get('s/x'), 3)} | "
          f"{_fmt(ex.get('x/s'), 3)} |")
    w("")
    w(_delta_paragraph(rep))
    w("")

    # ---------------------------------------------------------------- section 3
    w("## 3. Two flexible filaments (Figs. 5–6)")
    w("")
    w("| claim | paper | ours (uncertainty) | agrees? | command |")
    w("|---|---|---|---|---|")
    for B, p in _by_B(rep["dv_exponent"]):
        w(f"| Δv ∝ d⁻² at B = {B} (co-planar pairs, d/L ≥ 3) | −2 | {_fmt(p, 4)} | "
          f"{_yes(_finite(p) and abs(p + 2) <= crit['exponent_abs'])} | {cmd} (`experiments.asymmetry.pair_asymmetry_point`) |")
    pairs = [r for r in rep["pairs"] if r["quasi_static"]]
    blown = [r for r in rep["pairs"] if r.get("error")]
    for r in blown:
        w(f"| co-planar pair at B = {r['B']:g}, d₀/L = {r['d0_over_L']:g} | — | {_short(r['error'], 120)} | **no** | {cmd} |")
    if pairs:
        asym = [r["asym"] for r in pairs]
        w(f"| the upper filament bends more (Δ > 0) | upper | Δ from {_fmt(min(asym), 3)} to {_fmt(max(asym), 3)} over "
          f"{len(pairs)} quasi-static pairs | {_yes(rep['upper_bends_more'])} | {cmd} |")
    rt = rep["rotated_pair_theta_deg"]
    ok_rt = [r for r in rt if not r.get("error")]
    back = [r for r in ok_rt if r["end"] is not None and r["end"] < crit["theta_end_deg"]]
    w(f"| a rotated pair spins back to co-planar (θ → 0) | θ → 0 | {len(back)} of {len(rt)} runs end below "
      f"{crit['theta_end_deg']:g}°; {sum(bool(r['regrows']) for r in ok_rt)} fall and grow back"
      + (f"; {len(rt) - len(ok_rt)} blew up" if len(ok_rt) < len(rt) else "")
      + f" (table below) | {_yes(bool(rt) and len(back) == len(rt))} | {cmd} (`experiments.rotation.rotated_pair_point`) |")
    w("")
    w(f"![Δv and Δ against d]({f['pairs']})  ![θ(t) of rotated pairs]({f['rotated']})")
    w("")
    w(_asymmetry_paragraph(rep))
    w("")
    w(_asymmetry_table(rep))
    w("")
    w(_rotation_paragraph(rep))
    w("")
    w(_rotation_table(rep))
    w("")

    # ---------------------------------------------------------------- section 4
    w("## 4. Three filaments (Fig. 7)")
    w("")
    reg = rep["three_filament_regimes"]
    periodic = [r for r in reg if r["regime"] == "periodic bundle"]
    w("| claim | paper | ours | agrees? | command |")
    w("|---|---|---|---|---|")
    w(f"| three filaments at B ≈ 60 form a periodic bundle | periodic | {len(periodic)} periodic of {len(reg)} runs "
      f"({', '.join(sorted({r['regime'] for r in reg}))}) | {_yes(bool(periodic))} | {cmd} (`experiments.regimes`) |")
    w("")
    w("| layout | B | spacing | ε | D | t_end | regime | bundles at end | χ₂,z half peak-to-peak (2nd half) | period | "
      "phase shifts [rad] |")
    w("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in reg:
        w(f"| {r['layout']} | {r['B']:g} | {r['spacing']:g} | {r['eps']:g} | {r['noise']:g} | {r['t_end']:g} | {r['regime']} | "
          f"{r['n_bundles_end']} | {_fmt(r.get('amplitude'), 3)} | {_fmt(r['period'], 4)} | {_fmt(r['phase_shift_1'], 3)}, {_fmt(r['phase_shift_2'], 3)} |")
    w("")
    w(f"![regime map]({f['regimes']})")
    w("")
    if not periodic:
        w("**Disagreement.** No layout of this search settles into a periodic bundle: "
          + ", ".join(f"{sum(r['regime'] == g for r in reg)} × {g}" for g in sorted({r['regime'] for r in reg}))
          + ".  The search covers the layouts, fields, spacings, ε and noise in the table; "
            "the report does not claim that no periodic bundle exists elsewhere.")
        w("")
    return "\n".join(L) + "\n"


def _where(where: dict) -> str:
    names = {"B": "B", "eps": "ε", "spacing": "spacing", "layout": "layout", "theta0": "θ₀", "d0": "d₀"}
    parts = [f"{names.get(k, k)} = {', '.join(f'{x:g}' if isinstance(x, float) else str(x) for x in v)}"
             for k, v in where.items()]
    return f", the noisy ones only at {' and '.join(parts)}" if parts else ""


def _grid_paragraph(g: dict, n_rot: int, n_tri: int) -> str:
    """What was computed (the :class:`Grid` of this report), in words."""
    j = lambda xs: ", ".join(f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in xs)  # noqa: E731
    return (f"**Grid `{g['name']}`** (N = {g['beads']} beads): B₁* of {len(g['readings'])} readings, B₂* of "
            f"{len(g['b2_readings'])} ({'; '.join(g['b2_readings']) or 'none'}), to ±{g['threshold_rtol']:g} and "
            f"±{g['b2_rtol']:g} "
            f"relative; the bifurcation diagram up to B = {g['bifurcation_B_max']:g}"
            + (f" with the onset of rotation as a pitchfork of orbits below B = {g['rotation_hint']:g}"
               if g.get("rotation_hint") else "")
            + f"; noisy runs (D = {g['noise']:g}, "
            f"t = {g['noisy_t_min']:g}–{g['noisy_t_max']:g}) at B = {j(g['amp_B'])}, helices at B = {j(g['helix_B'])} "
            f"with {g['helix_seeds']} seeds; fixed shapes at χ₂,z = {j(g['fixed_chi2z'])}, d/L = {j(g['fixed_d_over_L'])}, "
            f"δ at N = {j(g['delta_beads'])}; co-planar pairs at B = {j(g['pair_B'])}, d/L = {j(g['pair_d_over_L'])}; "
            f"{n_rot} rotated pairs (θ₀ = {j(g['rot_theta0'])}°, d₀ = {j(g['rot_d0'])}, B = {j(g['rot_B'])}, "
            f"ε = {j(g['rot_eps'])}, D = {j(g['rot_noise'])}"
            + _where(g["rot_noise_where"])
            + f", to t = {g['rot_t_end']:g}); {n_tri} three-filament runs "
            f"({j(g['tri_layouts'])}; B = {j(g['tri_B'])}; spacing {j(g['tri_spacing'])}; ε = {j(g['tri_eps'])}; "
            f"D = {j(g['tri_noise'])}"
            + _where(g["tri_noise_where"])
            + (f" and to t = {g['tri_noise_t_end']:g}" if g.get("tri_noise_t_end") is not None else "")
            + f"; to t = {g['tri_t_end']:g})."
            + "".join(f"  Not in this grid: {k} ({v})." for k, v in g.get("extra", {}).get("omitted", {}).items()))


def _threshold_paragraph(rep) -> str:
    B1 = rep["B1_star"]
    rtol = rep["conventions"]["criteria"]["threshold_rtol"]
    rs = [r for r in rep["readings"] if _finite(r.get("B1_star"))]
    if not rs or not _finite(B1):
        return "**Disagreement.** B₁* could not be located (see the table)."
    if abs(B1 / 1200.0 - 1) <= rtol:
        return f"B₁* = {B1:.0f} agrees with the paper's ≈ 1200."
    best = min(rs, key=lambda r: abs(r["B1_star"] / 1200.0 - 1))
    near = [r for r in rs if abs(r["B1_star"] / 1200.0 - 1) <= rtol]
    effects = sorted((r for r in rs if r["name"] != "baseline"), key=lambda r: r["B1_star"])
    txt = (f"**Disagreement: B₁* = {B1:.0f} is {B1 / 1200:.2f}× the paper's ≈ 1200.**  Tested: {len(rs)} readings "
           f"(table); B₁* relative to the baseline: "
           + ", ".join(f"{r['name']} {100 * (r['B1_star'] / B1 - 1):+.1f} %" for r in effects)
           + f".  The closest to the paper is *{best['name']}* (B₁* = {best['B1_star']:.0f}, {best['B1_star'] / 1200:.2f}×).  ")
    if near:
        txt += "Within the criterion: " + ", ".join(f"*{r['name']}*" for r in near) + "."
    else:
        txt += ("No single reading brings B₁* within the criterion; each one is ruled out as the sole explanation of "
                "the factor, and no reading is offered as a preset (none reproduces B₁*, let alone both thresholds).")
    failed = [r for r in rep["readings"] if r.get("B1_error")]
    if failed:
        txt += "  Not located: " + "; ".join(f"*{r['name']}* ({_short(r['B1_error'], 160)})" for r in failed) + "."
    return txt


def _b2_paragraph(rep) -> str:
    """B₂*: the paper's (W shapes, then rotation) against the W-indicator root and the diagram's candidates."""
    B1, B2 = rep["B1_star"], rep["B2_star"]
    bif = rep["bifurcation"]
    hopf, wfold = bif["hopf_drifting"], bif["planar_saddle_node"]
    if not _finite(B1):
        return ""
    cands = [("the root of the transient W indicator", B2)]
    if hopf:
        cands.append(("the Hopf point where the drifting deck chair loses stability", hopf["B"]))
    if wfold:
        cands.append(("the saddle-node where the planar W state is born", wfold["B"]))
    onset = bif["rotation_onset"]
    if onset:
        cands.append(("the onset of rotation" + (" (a pitchfork of relative periodic orbits)" if _orbit_onset(onset) else ""),
                      onset["B"]))
    cands = [(n, x) for n, x in cands if _finite(x)]
    txt = ("**B₂*.**  The paper's B₂* ≈ 1800 (1.5 B₁*) is where W shapes appear on the way to the U and, above it, the "
           "filament rotates on a helix.  ")
    if cands:
        txt += (f"Its candidates here, with their ratio to B₁* = {B1:.6g}: "
                + "; ".join(f"{n}, B = {_fmt(x, 6)} ({_fmt(x / B1, 3)} B₁*, {_fmt(x / 1800.0, 3)}× the paper's B₂*)"
                            for n, x in cands) + ".  ")
    if onset is None:
        txt += (f"No branch connected to the planar one rotates up to B = {bif['B_max']:g}: the onset of rotation is not "
                "a bifurcation of relative equilibria, so it has no exact value to quote; the rotating states of the noisy "
                "runs are not relative equilibria of these branches (relative periodic orbits, e.g. born at the Hopf point, "
                "are the candidates).  ")
    runs = [r for r in rep.get("noisy_runs", []) if "error" not in r]
    rot = sorted({r["B"] for r in runs if r["rotating"]})
    still = sorted({r["B"] for r in runs if not r["rotating"]})
    if rot:
        below = [b for b in still if b < rot[0]]
        txt += (f"In the noisy runs the first rotating B is {rot[0]:g}" + (f" (not rotating at {below[-1]:g})" if below else "")
                + ".  ")
    txt += ("Only the W-indicator root has the paper's ratio 1.5 to B₁*, and every candidate is ≥ 1.8× the paper's "
            "B₂*: the factor is the same as for B₁*, so whatever sets the scale of B₁* (hypothesis 1) sets B₂* too."
            if _finite(B2) and all(x / 1800.0 >= 1.75 for _, x in cands) else
            "See the table for which candidate is closest to the paper.")
    return txt


def _orbit_onset(onset) -> bool:
    """Whether ``rotation_onset`` is the pitchfork of relative periodic orbits (``--rotation-onset``)."""
    return bool(onset) and str(onset.get("kind", "")).startswith("orbit pitchfork")


def _onset_cell(bif: dict) -> str:
    """The report's cell for the onset of rotation (``bifurcation.rotation_onset``)."""
    onset = bif["rotation_onset"]
    if _orbit_onset(onset):
        ro = onset.get("rotating_orbit") or {}
        return (f"symmetry-breaking pitchfork of relative periodic orbits at **B = {_fmt(onset['B'], 9)} ± "
                f"{_fmt(onset['tolerance'], 2)}** ({_fmt(onset['rtol'], 2)} relative): the non-rotating orbit (period "
                f"{_fmt(onset['period'], 6)}) loses stability and the rotating orbits are born"
                + (f"; the rotating orbit at B = {ro['B']:g} turns by {_fmt(ro['rotation'], 4)} rad per period "
                   f"{_fmt(ro['period'], 6)}" if ro else ""))
    if onset:
        return f"pitchfork of relative equilibria at B = {_fmt(onset['B'], 8)}"
    why = bif.get("rotation_onset_error")
    return (f"**none** as a relative equilibrium: no rotating relative equilibrium on any branch connected to the planar one "
            f"up to B = {bif['B_max']:g}" + (f"; the orbit route failed: {_short(why, 160)}" if why else
                                              "; the orbit pitchfork was not computed in this grid (`rotation_hint`)"))


def _noisy_table(rep) -> str:
    """Every noisy single-filament run: its state and stationary amplitudes (Fig. 2's points, the helix seeds)."""
    rows = rep.get("noisy_runs", [])
    if not rows:
        return ""
    L = ["| B | seed | t_end | stationary | out of plane | rotating | χ₂,z | \\|χ₂,⊥\\| | χ₄,z | ω [1/time] |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("error"):
            L.append(f"| {r['B']:g} | {r['k']} | — | — | — | — | {_short(r['error'], 80)} | | | |")
            continue
        L.append(f"| {r['B']:g} | {r['k']} | {_fmt(r['t_end'], 5)} | {'yes' if r['stationary'] else 'no'} | "
                 f"{'yes' if r['out_of_plane'] else 'no'} | {'yes' if r['rotating'] else 'no'} | "
                 f"{_fmt(r['chi2z'], 4)} ± {_fmt(r['chi2z_hw'], 2)} | {_fmt(r['chi2perp'], 4)} ± {_fmt(r['chi2perp_hw'], 2)} | "
                 f"{_fmt(r['chi4z'], 3)} ± {_fmt(r['chi4z_hw'], 2)} | {_fmt(r.get('omega'), 3)} |")
    return "\n".join(L)


def _delta_paragraph(rep) -> str:
    rows = rep["delta"]["by_normalisation"]
    rtol = rep["conventions"]["criteria"]["delta_rtol"]
    ref_L = 30.0 if any(r["L"] == 30.0 for r in rows) else (rows[0]["L"] if rows else math.nan)
    at = {(r["formula"], r["amplitude"]): r["delta"] for r in rows if r["L"] == ref_L}
    ss = rep["delta"].get("scalar_kernel")
    full = rep["delta"].get("full_far_field")
    txt = (f"**δ = {_fmt(ss, 3)} here against the printed (scalar) formula, {_fmt(full, 3)} against the full far field; "
           "the paper has ≈ 11.**  Evaluated by quadrature with s-normalised eigenfunctions the printed formula is the "
           "scalar far field, which drops the dyadic term (a factor 2 along the line of centres).  The normalisation after "
           "x = s/L changes the printed formula by powers of L: ")
    if at:
        txt += ", ".join(f"{v:.3g} ({f}/{a})" for (f, a), v in sorted(at.items())) + f" at L = {ref_L:g} (formula/amplitude).  "
    hit = [k for k, v in at.items() if _finite(v) and abs(v / 11.0 - 1) <= rtol]
    ex = rep["delta"].get("exponents", {})
    half = [k for k, p in ex.items() if _finite(p) and abs(p - 0.5) <= 0.1]
    if hit:
        txt += "Within the criterion of 11: " + ", ".join(f"{f}/{a}" for f, a in hit) + "."
    else:
        txt += "None of them gives 11 within the criterion"
        txt += (", and none scales like 2√L (exponent +1/2): the hypothesis δ = 2√L is ruled out for these readings; "
                "the normalisation of the formula does not explain the factor." if not half else
                f"; {', '.join(half)} scale(s) like √L.")
    return txt


def _asymmetry_paragraph(rep) -> str:
    pairs = [r for r in rep["pairs"] if r["quasi_static"]]
    if not pairs:
        return ""
    up = sum(r["upper_cross"] for r in pairs) / len(pairs)
    lo = sum(r["lower_cross"] for r in pairs) / len(pairs)
    fld = sum(r["upper_cross_field"] - r["lower_cross_field"] for r in pairs) / len(pairs)
    inn = sum(r["upper_cross_internal"] - r["lower_cross_internal"] for r in pairs) / len(pairs)
    return ("**Which filament bends more.**  " + ("Δ > 0 in every quasi-static pair: the upper filament is more bent, as "
            "the paper says (not the lower one, as Llopis et al. 2007 found)." if rep["upper_bends_more"] else
            "Δ changes sign in the pairs measured.") +
            f"  Mechanism (`experiments.asymmetry.bending_drive` at the last frame): the other filament's flow drives "
            f"dχ₂,z/dt = {up:.3g} on the upper and {lo:.3g} on the lower filament (mean over the pairs); of the difference "
            f"upper − lower, {fld:.3g} comes from the other's field force (its sedimentation Stokeslets) and {inn:.3g} from "
            "its bond and bending forces.")


def _asymmetry_table(rep) -> str:
    """Δ(d, B) and the cross drive of every quasi-static pair (the mechanism, per pair)."""
    pairs = sorted((r for r in rep["pairs"] if r.get("quasi_static")), key=lambda r: (r["B"], r["d_over_L"]))
    if not pairs:
        return ""
    L = ["| B | d/L | Δ | Δv | cross drive dχ₂,z/dt upper | lower | upper − lower from the other's field force | "
         "from its bond + bending forces |", "|---|---|---|---|---|---|---|---|"]
    for r in pairs:
        L.append(f"| {r['B']:g} | {_fmt(r['d_over_L'], 3)} | {_fmt(r['asym'], 3)} | {_fmt(r['dv'], 3)} | "
                 f"{_fmt(r['upper_cross'], 3)} | {_fmt(r['lower_cross'], 3)} | "
                 f"{_fmt(r['upper_cross_field'] - r['lower_cross_field'], 3)} | "
                 f"{_fmt(r['upper_cross_internal'] - r['lower_cross_internal'], 3)} |")
    return "\n".join(L)


def _rotation_table(rep) -> str:
    """One row per rotated pair: θ at the start, minimum (when), contact (when), end; spin rates."""
    rows = [r for r in rep["rotated_pairs"] if not r.get("error")]
    if not rows:
        return ""
    L = ["| θ₀ | d₀ | B | ε | D | θ_min (t) | contact: t, θ | θ_end (t_end) | grows back | ω upper / lower before "
         "contact [rad/time] | after |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        con = f"{_fmt(r['t_contact'], 4)}, {_fmt(r['theta_contact'], 3)}°" if _finite(r.get("t_contact")) else "none"
        L.append(f"| {r['theta0']:g}° | {r['d0']:g} | {r['B']:g} | {r['eps']:g} | {r['noise']:g} | "
                 f"{_fmt(r['theta_min'], 3)}° ({_fmt(r['t_theta_min'], 4)}) | {con} | {_fmt(r['theta_end'], 3)}° "
                 f"({_fmt(r['t_end'], 3)}) | {'yes' if r['regrows'] else 'no'} | {_fmt(r['omega_upper_before'], 2)} / "
                 f"{_fmt(r['omega_lower_before'], 2)} | {_fmt(r['omega_upper_after'], 2)} / {_fmt(r['omega_lower_after'], 2)} |")
    return "\n".join(L)


def _rotation_paragraph(rep) -> str:
    rot = [r for r in rep["rotated_pairs"] if not r.get("error")]
    if not rot:
        return ""
    back = [r for r in rot if r["coplanar"]]
    grow = [r for r in rot if r["regrows"]]
    txt = (f"**Rotated pairs.**  {len(back)} of {len(rot)} runs end co-planar (θ < 1°); {len(grow)} fall and grow back.  ")
    ups = [r for r in rot if _finite(r.get("omega_upper_before")) and _finite(r.get("omega_lower_before"))]
    if ups:
        faster = sum(abs(r["omega_upper_before"]) > abs(r["omega_lower_before"]) for r in ups)
        txt += (f"Before contact the upper filament spins faster in {faster} of {len(ups)} runs (the paper's Fig. 6c–d).  ")
    touch = [r for r in rot if _finite(r.get("t_contact"))]
    if touch:
        rel = [(r["t_theta_min"] - r["t_contact"]) / r["t_contact"] for r in touch if r["t_contact"] > 0]
        near = sum(abs(x) <= 0.2 for x in rel)
        after = sum(x > 0.2 for x in rel)
        txt += (f"{len(touch)} runs come into contact (COM distance below the contact distance); θ is smallest within "
                f"±20 % of the contact time in {near} of them, later in {after}, earlier in {len(rel) - near - after} "
                "(t(θ_min) and t_contact of every run in the table below).  ")
    if len(touch) < len(rot):
        txt += f"{len(rot) - len(touch)} runs never come into contact.  "
    ends = []
    for B in sorted({r["B"] for r in rot}):
        th = [r["theta_end"] for r in rot if r["B"] == B and _finite(r.get("theta_end"))]
        if th:
            crossed = sum(t >= 89.0 for t in th)
            ends.append(f"at B = {B:g}, θ_end = {min(th):.3g}°–{max(th):.3g}° over {len(th)} runs"
                        + (f" ({crossed} end crossed, θ ≥ 89°)" if crossed else ""))
    if ends:
        txt += "End states: " + "; ".join(ends) + ".  "
    det = {(r["B"], r["theta0"], r["d0"], r["eps"]): r for r in rot if r["noise"] == 0}
    pairs = [(det[k], r) for r in rot if r["noise"] > 0 and (k := (r["B"], r["theta0"], r["d0"], r["eps"])) in det]
    if pairs:
        dth = [abs(n["theta_end"] - d["theta_end"]) for d, n in pairs]
        same = sum(bool(n["regrows"]) == bool(d["regrows"]) and bool(n["coplanar"]) == bool(d["coplanar"]) for d, n in pairs)
        txt += (f"Weak noise (D = {pairs[0][1]['noise']:g}) changes θ at the end by {min(dth):.2g}°–{max(dth):.2g}° "
                f"against the same run without noise ({len(pairs)} pairs of runs); the outcome (co-planar or growing back) "
                f"is the same in {same} of them.  ")
    if grow and not back:
        txt += ("**Disagreement:** θ does not go to 0 in these runs; it falls to a minimum and grows again "
                "afterwards (rates after contact in the table and in report.json, `rotated_pairs`).")
    return txt


def readme_summary(rep: dict, path: str = "docs/REPORT.md") -> str:
    """The README's short table of the paper's results, from the content of a report.json.

    Pure, like :func:`render_markdown`: the README pastes this text (tests/test_readme.py
    checks it against the committed ``docs/report.json``), so its numbers are the report's.
    """
    B1, B2 = rep["B1_star"], rep["B2_star"]
    bif = rep["bifurcation"]
    hopf, wfold = bif["hopf_drifting"], bif["planar_saddle_node"]
    pv = rep["provenance"]
    alphas = [(B, v) for B, v in _by_B(rep["helix_alpha_deg"]) if _finite(v.get("alpha_2piR"))]
    rt = [r for r in rep["rotated_pair_theta_deg"] if not r.get("error")]
    reg = rep["three_filament_regimes"]
    kinds = sorted({r["regime"] for r in reg})
    pairs = [r for r in rep["pairs"] if r.get("quasi_static")]
    de = rep["delta"]
    L = [f"Numbers from [`{path}`]({path}) (its `report.json`), generated by `{pv['command']}` at git "
         f"{(rep['git_commit'] or 'unknown')[:10]} on {rep['generated'][:10]} ({rep['wall_s'] / 60:.0f} min on "
         f"{pv['workers'] or 1} workers); the report has every reading, figure, uncertainty and the paragraph that "
         "explains each disagreement.", "",
         "| paper result | paper | here |", "|---|---|---|",
         f"| B₁* (planar → out of plane) | ≈ 1200 | {_fmt(B1, 7)} (root of σ(B); the continuation's pitchfork "
         f"{_fmt(bif['B1_star'], 7)}; every reading of the model ≥ "
         f"{_fmt(min((r['B1_star'] for r in rep['readings'] if _finite(r.get('B1_star'))), default=math.nan), 4)}) |",
         f"| B₂* (W shapes, rotation) | ≈ 1800 | W indicator {_fmt(B2, 5)}; Hopf of the drifting branch "
         f"{_fmt(hopf['B'] if hopf else None, 6)}; planar W born at {_fmt(wfold['B'] if wfold else None, 6)}; "
         + (f"rotation onset {_fmt(bif['rotation_onset']['B'], 9)}"
            + (f" ± {_fmt(bif['rotation_onset']['tolerance'], 2)} (pitchfork of relative periodic orbits; no rotating "
               f"relative equilibrium up to {bif['B_max']:g})" if _orbit_onset(bif["rotation_onset"]) else "")
            if bif["rotation_onset"] else
            f"no rotating relative equilibrium up to {bif['B_max']:g}") + " |",
         f"| B₂*/B₁* | 1.5 | {_fmt(B2 / B1, 3) if _finite(B1) and _finite(B2) else '—'} |",
         "| helix angle α | 4π/9 = 80° | " + ("; ".join(f"B = {B}: {_fmt(v['alpha_2piR'], 3)}° (pitch/2πR), "
                                                   f"{_fmt(v['alpha_R'], 3)}° (pitch/R)" for B, v in alphas) or "no fit")
         + " |",
         f"| Δv ∝ d⁻² | −2 | fixed shapes {_fmt(rep['dv_exponent_fixed_shape'], 3)}; pairs "
         + ", ".join(f"{_fmt(p, 3)} (B = {B})" for B, p in _by_B(rep["dv_exponent"])) + " |",
         f"| δ (simulation ÷ appendix formula) | ≈ 11 | {_fmt(de.get('scalar_kernel'), 3)} (printed kernel), "
         f"{_fmt(de.get('full_far_field'), 3)} (full far field) |",
         f"| the upper filament bends more | upper | {'upper' if rep['upper_bends_more'] else 'not in every pair'} "
         f"({len(pairs)} pairs) |",
         f"| a rotated pair spins back to θ → 0 | θ → 0 | {sum(bool(r['coplanar']) for r in rt)} of {len(rt)} runs; "
         f"{sum(bool(r['regrows']) for r in rt)} fall and grow back |",
         f"| three filaments form a periodic bundle | periodic | "
         f"{sum(r['regime'] == 'periodic bundle' for r in reg)} of {len(reg)} runs ("
         + ", ".join(f"{sum(r['regime'] == k for r in reg)} {k}" for k in kinds) + ") |"]
    return "\n".join(L) + "\n"
