"""The printed summary of ``openmm-sedim analyze``.
"""

from __future__ import annotations

import math
import re

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the pipeline imports matplotlib; the sweep spec reads RECORD_GROUPS without it
    from openmm_sedim.analysis.pipeline import AnalysisResult


def _pm(m: float, hw: float) -> str:
    return f"{m:.4g} ± {hw:.2g}" if np.isfinite(hw) else f"{m:.4g}"


#: Up to this many filaments the summary has a block per filament, beyond it a table over filaments.
DETAILED_FILAMENTS = 4
#: Up to this many pairs the summary has a line per pair, beyond it one line over pairs.
DETAILED_PAIRS = 3
#: Notes printed before the rest are counted.
MAX_NOTES = 8


def _range(x) -> str:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return "n/a"
    return f"{np.min(x):.4g} … {np.max(x):.4g} (median {np.median(x):.4g})"


def _filament_block(result: AnalysisResult, k: int) -> list[str]:
    t = result.run.time
    s = result.stationary_start[k]
    st = result.stationary[k]
    lines = [f"filament {k}: " + (f"stationary from t = {t[s]:.4g}" if s is not None
                                  else "not stationary (values over the second half)"),
             f"  chi2z = {_pm(*st['chi2z'])}   |chi2perp| = {_pm(*st['chi2perp_abs'])}   chi4z = {_pm(*st['chi4z'])}",
             f"  omega (chi2perp phase) = {result.omega[k]:.4g} ± {result.omega_err[k]:.2g}"
             f"   omega (chi1) = {result.omega1[k]:.4g} ± {result.omega1_err[k]:.2g}",
             f"  drift |v_xy| = {_pm(*st['drift_speed'])}   v_z = {_pm(*st['vcom_z'])}"]
    h = result.helix[k]
    if h is not None:
        lines.append(f"  helix: R = {h.radius:.4g} ± {h.radius_err:.2g}, pitch = {h.pitch:.4g} ± {h.pitch_err:.2g}, "
                     f"alpha = atan(pitch/2piR) = {math.degrees(h.alpha):.3g}° ± {math.degrees(h.alpha_err):.2g}°, "
                     f"omega = {h.omega:.4g}, {h.turns:.2g} turns")
    return lines


def _filament_table(result: AnalysisResult) -> list[str]:
    """One screen for many filaments: the spread of each stationary value over the filaments."""
    t = result.run.time
    F = result.run.n_filaments
    starts = [t[s] for s in result.stationary_start if s is not None]
    lines = [f"filaments: {len(starts)} of {F} stationary" + (f" (from t = {_range(starts)})" if starts else "")
             + "; over the filaments, min … max (median):"]
    for label, name in (("chi2z", "chi2z"), ("|chi2perp|", "chi2perp_abs"), ("chi4z", "chi4z"),
                        ("drift |v_xy|", "drift_speed"), ("v_z", "vcom_z")):
        lines.append(f"  {label:12s} {_range([st[name][0] for st in result.stationary])}")
    lines.append(f"  {'omega':12s} {_range(result.omega)}")
    fits = [h for h in result.helix if h is not None]
    lines.append(f"  helix fits: {len(fits)} of {F}" + (f", R = {_range([h.radius for h in fits])}" if fits else ""))
    lines.append("  per filament: stationary.csv (stationary values), observables.csv (time series)")
    return lines


def _pair_lines(result: AnalysisResult) -> list[str]:
    pv, pairs, F = result.pair_values, result.pairs, result.run.n_filaments
    if pairs is None or not len(pairs):
        return []
    d, dv = pv["d"], pv["dv"]
    if len(pairs) <= DETAILED_PAIRS:
        return [f"pair {i}-{j}: d = {np.nanmin(d[:, p]):.4g} … {np.nanmax(d[:, p]):.4g} (start {d[0, p]:.4g}, "
                f"end {d[-1, p]:.4g}); dv = v_lower,z - v_upper,z at end = {dv[-1, p]:.4g}; "
                f"asym at end = {pv['asym'][-1, p]:.3g}; theta at end = {pv['theta'][-1, p]:.3g}°"
                for p, (i, j) in enumerate(pairs)]
    which = "all pairs" if result.all_pairs else f"neighbour pairs (of {F * (F - 1) // 2}; analyze --all-pairs for all)"
    c = int(np.nanargmin(d[-1]))
    i, j = pairs[c]
    return [f"{len(pairs)} {which}, table pairs.csv: d at start {_range(d[0])}, at end {_range(d[-1])}",
            f"  dv = v_lower,z - v_upper,z at end: {_range(dv[-1])}; closest at end: {i}-{j} at d = {d[-1, c]:.4g}, "
            f"dv = {dv[-1, c]:.4g}"]


_FILAMENT = re.compile(r"\bfilament (\d+)")


def _ranges(ids) -> str:
    """0, 1, 2, 5, 7, 8 -> '0-2, 5, 7-8'."""
    ids = sorted(set(ids))
    out, start = [], ids[0]
    for a, b in zip(ids, ids[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}" if start == a else f"{start}-{a}")
            start = b
    return ", ".join(out)


def group_notes(notes) -> list[str]:
    """Notes that differ only in the filament number, merged into one ("filaments 0-49: ...")."""
    groups: dict[str, list[int]] = {}
    order = []
    for n in notes:
        m = list(_FILAMENT.finditer(n))
        key = _FILAMENT.sub("filament {}", n, count=1) if len(m) == 1 else n
        if key not in groups:
            groups[key] = []
            order.append(key)
        if len(m) == 1:
            groups[key].append(int(m[0].group(1)))
    out = []
    for key in order:
        ids = groups[key]
        if not ids:
            out.append(key)
        elif len(ids) == 1:
            out.append(key.replace("filament {}", f"filament {ids[0]}", 1))
        else:
            out.append(key.replace("filament {}", f"filaments {_ranges(ids)}", 1))
    return out


def summary_text(result: AnalysisResult) -> str:
    """Human-readable summary of :func:`analyze_run`'s result that stays one screen (≲ 30 lines)."""
    r = result.run
    t = r.time
    F = r.n_filaments
    lines = [
        f"{r.source}: {len(t)} frames, t = {t[0]:.4g} … {t[-1]:.4g}, "
        f"{F} filament(s) of {r.beads_per_filament} beads",
        "stationary values: mean ± 66 % interval (block averaging, 10 blocks)",
    ]
    if F <= DETAILED_FILAMENTS:
        for k in range(F):
            lines.extend(_filament_block(result, k))
    else:
        lines.extend(_filament_table(result))
    if F >= 2:
        lines.extend(_pair_lines(result))
        if result.period is not None:
            if F <= DETAILED_FILAMENTS:
                ps = "" if result.phase_shift is None else ", phase shifts " + ", ".join(f"{p:.3g}" for p in result.phase_shift) + " rad"
                lines.append("chi2z periodic: period " + ", ".join(f"{p:.4g}" for p in result.period) + ps)
            else:
                lines.append(f"chi2z periodic: period {_range(result.period)}")
        cols = result.columns
        if "n_bundles" in cols:
            nb, ns, big = (cols[k].astype(int) for k in ("n_bundles", "n_single", "largest_bundle"))
            def count(k):
                return f"{nb[k]}" + (f" (largest {big[k]})" if nb[k] else "")

            lines.append(f"bundles (groups of >= 2 filaments with COM distances < L): {count(0)} at start, {count(-1)} at end; "
                         f"single filaments: {ns[0]} at start, {ns[-1]} at end")
    notes = group_notes(result.notes)
    for w in notes[:MAX_NOTES]:
        lines.append(f"note: {w}")
    if len(notes) > MAX_NOTES:
        lines.append(f"note: … and {len(notes) - MAX_NOTES} more (openmm_sedim.analysis.pipeline.analyze_run(...).notes)")
    lines.append("wrote: " + ", ".join(p.name for p in result.files))
    return "\n".join(lines)


#: Column groups of :func:`summary_record` (the ``[analysis] record`` list of a sweep).
RECORD_GROUPS = ("stationary", "rotation", "helix", "pairs")

_STATIONARY = ("chi2z", "chi2perp_abs", "chi4z", "drift_speed", "vcom_z")
_HELIX = ("radius", "radius_err", "pitch", "pitch_err", "alpha", "alpha_err", "omega", "omega_err", "turns")


def summary_record(result: AnalysisResult, groups=RECORD_GROUPS) -> dict:
    """The summary of :func:`summary_text` as one flat dict of scalars (a row of a sweep table).

    Column names end in the filament index ``_<k>`` or the pair ``_<i><j>`` (``_<i>_<j>``
    beyond 10 filaments), as in ``observables.csv``.  Groups:

    * ``stationary``: ``t_stationary_<k>`` (NaN: not stationary, the values are over the
      second half) and, for chi2z, chi2perp_abs, chi4z [b^(3/2)], drift_speed, vcom_z
      [κ/(γ₀b²)], the stationary mean ``<name>_<k>`` and its 66 % half-width ``<name>_hw_<k>``;
    * ``rotation``: ``omega_<k>``, ``omega_err_<k>`` (χ₂,⊥ phase), ``omega1_<k>``,
      ``omega1_err_<k>`` (χ₁) [1/time];
    * ``helix``: ``helix_<radius|radius_err|pitch|pitch_err>_<k>`` [b],
      ``helix_alpha_<k>``, ``helix_alpha_err_<k>`` [rad] (tan α = pitch/(2πR)),
      ``helix_omega_<k>``, ``helix_omega_err_<k>`` [1/time], ``helix_turns_<k>``; NaN where no helix was fitted;
    * ``pairs`` (two or more filaments): for every analysed pair (``AnalysisResult.pairs``:
      the neighbour pairs, all pairs up to three filaments), COM distance ``d_start``,
      ``d_end``, ``d_min`` [b], ``dv_end`` (v_z(lower) − v_z(upper)) [κ/(γ₀b²)], ``asym_end``,
      ``theta_start``, ``theta_min``, ``theta_end`` [deg]; the χ₂,z period ``period_<k>`` and
      phase shift ``phase_shift_<k>`` [rad] (NaN when none was found); ``n_bundles_end``
      (groups of ≥ 2 filaments) and ``n_single_end`` (three or more filaments).
    """
    unknown = [g for g in groups if g not in RECORD_GROUPS]
    if unknown:
        raise ValueError(f"unknown record groups {unknown}; allowed: {', '.join(RECORD_GROUPS)}")
    nan = math.nan
    F = result.run.n_filaments
    rec: dict = {}
    for k in range(F):
        if "stationary" in groups:
            s = result.stationary_start[k]
            rec[f"t_stationary_{k}"] = float(result.run.time[s]) if s is not None else nan
            for name in _STATIONARY:
                m, hw = result.stationary[k][name]
                rec[f"{name}_{k}"] = m
                rec[f"{name}_hw_{k}"] = hw
        if "rotation" in groups:
            rec[f"omega_{k}"] = float(result.omega[k])
            rec[f"omega_err_{k}"] = float(result.omega_err[k])
            rec[f"omega1_{k}"] = float(result.omega1[k])
            rec[f"omega1_err_{k}"] = float(result.omega1_err[k])
        if "helix" in groups:
            h = result.helix[k]
            for name in _HELIX:
                rec[f"helix_{name}_{k}"] = float(getattr(h, name)) if h is not None else nan
    if "pairs" in groups and F >= 2:
        cols = result.columns
        pv = result.pair_values
        for p, (i, j) in enumerate(result.pairs if result.pairs is not None else ()):
            tag = f"{i}{j}" if F <= 10 else f"{i}_{j}"
            d, theta = pv["d"][:, p], pv["theta"][:, p]
            rec[f"d_start_{tag}"] = float(d[0])
            rec[f"d_end_{tag}"] = float(d[-1])
            rec[f"d_min_{tag}"] = float(np.nanmin(d))
            rec[f"dv_end_{tag}"] = float(pv["dv"][-1, p])
            rec[f"asym_end_{tag}"] = float(pv["asym"][-1, p])
            rec[f"theta_start_{tag}"] = float(theta[0])
            rec[f"theta_min_{tag}"] = float(np.nanmin(theta))
            rec[f"theta_end_{tag}"] = float(theta[-1])
        for k in range(F):
            rec[f"period_{k}"] = float(result.period[k]) if result.period is not None else nan
            rec[f"phase_shift_{k}"] = float(result.phase_shift[k]) if result.phase_shift is not None else nan
        if "n_bundles" in cols:
            rec["n_bundles_end"] = int(cols["n_bundles"][-1])
            rec["n_single_end"] = int(cols["n_single"][-1])
    return rec
