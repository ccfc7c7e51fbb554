"""The printed summary of ``openmm-sedim analyze``.
"""

from __future__ import annotations

import math

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the pipeline imports matplotlib; the sweep spec reads RECORD_GROUPS without it
    from openmm_sedim.analysis.pipeline import AnalysisResult


def _pm(m: float, hw: float) -> str:
    return f"{m:.4g} ± {hw:.2g}" if np.isfinite(hw) else f"{m:.4g}"


def summary_text(result: AnalysisResult) -> str:
    """Short human-readable summary of :func:`analyze_run`'s result."""
    r = result.run
    t = r.time
    lines = [
        f"{r.source}: {len(t)} frames, t = {t[0]:.4g} … {t[-1]:.4g}, "
        f"{r.n_filaments} filament(s) of {r.beads_per_filament} beads",
        "stationary values: mean ± 66 % interval (block averaging, 10 blocks)",
    ]
    for k in range(r.n_filaments):
        s = result.stationary_start[k]
        head = f"filament {k}: " + (f"stationary from t = {t[s]:.4g}" if s is not None
                                     else "not stationary (values over the second half)")
        st = result.stationary[k]
        lines.append(head)
        lines.append(f"  chi2z = {_pm(*st['chi2z'])}   |chi2perp| = {_pm(*st['chi2perp_abs'])}   chi4z = {_pm(*st['chi4z'])}")
        lines.append(f"  omega (chi2perp phase) = {result.omega[k]:.4g} ± {result.omega_err[k]:.2g}"
                     f"   omega (chi1) = {result.omega1[k]:.4g} ± {result.omega1_err[k]:.2g}")
        lines.append(f"  drift |v_xy| = {_pm(*st['drift_speed'])}   v_z = {_pm(*st['vcom_z'])}")
        h = result.helix[k]
        if h is not None:
            lines.append(f"  helix: R = {h.radius:.4g} ± {h.radius_err:.2g}, pitch = {h.pitch:.4g} ± {h.pitch_err:.2g}, "
                         f"alpha = atan(pitch/2piR) = {math.degrees(h.alpha):.3g}° ± {math.degrees(h.alpha_err):.2g}°, "
                         f"omega = {h.omega:.4g}, {h.turns:.2g} turns")
    if r.n_filaments >= 2:
        cols = result.columns
        for name in [c for c in cols if c.startswith("d_")]:
            tag = name[2:]
            dcol = cols[name]
            lines.append(f"pair {tag}: d = {np.nanmin(dcol):.4g} … {np.nanmax(dcol):.4g} (start {dcol[0]:.4g}, end {dcol[-1]:.4g}); "
                         f"dv = v_lower,z - v_upper,z at end = {cols['dv_' + tag][-1]:.4g}; asym at end = {cols['asym_' + tag][-1]:.3g}; "
                         f"theta at end = {cols['theta_' + tag][-1]:.3g}°")
        if result.period is not None:
            ps = "" if result.phase_shift is None else ", phase shifts " + ", ".join(f"{p:.3g}" for p in result.phase_shift) + " rad"
            lines.append("chi2z periodic: period " + ", ".join(f"{p:.4g}" for p in result.period) + ps)
        if "n_bundles" in cols:
            lines.append(f"bundles (COM distance < L): {int(cols['n_bundles'][0])} at start, {int(cols['n_bundles'][-1])} at end")
    for w in result.notes:
        lines.append(f"note: {w}")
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
    * ``pairs`` (two or more filaments): for every pair, COM distance ``d_start``,
      ``d_end``, ``d_min`` [b], ``dv_end`` (v_z(lower) − v_z(upper)) [κ/(γ₀b²)], ``asym_end``,
      ``theta_start``, ``theta_min``, ``theta_end`` [deg]; the χ₂,z period ``period_<k>`` and
      phase shift ``phase_shift_<k>`` [rad] (NaN when none was found); ``n_bundles_end``
      (three or more filaments).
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
        for name in [c for c in cols if c.startswith("d_")]:
            tag = name[2:]
            d, theta = cols[name], cols["theta_" + tag]
            rec[f"d_start_{tag}"] = float(d[0])
            rec[f"d_end_{tag}"] = float(d[-1])
            rec[f"d_min_{tag}"] = float(np.nanmin(d))
            rec[f"dv_end_{tag}"] = float(cols["dv_" + tag][-1])
            rec[f"asym_end_{tag}"] = float(cols["asym_" + tag][-1])
            rec[f"theta_start_{tag}"] = float(theta[0])
            rec[f"theta_min_{tag}"] = float(np.nanmin(theta))
            rec[f"theta_end_{tag}"] = float(theta[-1])
        for k in range(F):
            rec[f"period_{k}"] = float(result.period[k]) if result.period is not None else nan
            rec[f"phase_shift_{k}"] = float(result.phase_shift[k]) if result.phase_shift is not None else nan
        if "n_bundles" in cols:
            rec["n_bundles_end"] = int(cols["n_bundles"][-1])
    return rec
