"""The printed summary of ``openmm-sedim analyze``.
"""

from __future__ import annotations

import math

import numpy as np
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
