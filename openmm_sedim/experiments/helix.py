"""The helix angle α(B) of rotating single filaments, under both readings of its definition.

The paper gives α ≈ 4π/9 = 80° "defined by the ratio between the pitch and the radius"
and calls it constant for all B > B₂*.  Two readings of that sentence:

* ``alpha_2piR``: tan α = pitch/(2πR), the angle between the centre-of-mass path and the
  horizontal plane (the project's :attr:`~openmm_sedim.analysis.filament.HelixFit.alpha`);
* ``alpha_R``: tan α = pitch/R, the literal "ratio between the pitch and the radius".

:func:`helix_point` runs the noisy single-filament run
(:func:`openmm_sedim.experiments.single_filament.noisy_point`) for several seeds at one
B, combines the accepted helix fits (:func:`~openmm_sedim.experiments.single_filament.seed_helix`:
the errors include the seed-to-seed spread) and gives R, pitch and both angles;
:func:`alpha_constancy` tests whether α is constant over the rotating B.

Angles in degrees, lengths in b.
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.experiments.single_filament import noisy_point, seed_for, seed_helix

__all__ = ["HELIX_COLUMNS", "helix_angles", "helix_point", "alpha_constancy"]

#: Keys of :func:`helix_point`.
HELIX_COLUMNS = ("B", "seeds", "rotating", "fits", "radius", "radius_err", "pitch", "pitch_err",
                 "alpha_2piR", "alpha_2piR_err", "alpha_R", "alpha_R_err", "turns")


def helix_angles(radius: float, radius_err: float, pitch: float, pitch_err: float) -> dict:
    """Both helix angles [degrees] with errors propagated linearly from independent R and pitch errors.

    tan α = pitch/(2πR) (``alpha_2piR``) and tan α = pitch/R (``alpha_R``); for x = pitch/(cR),
    σ_α = σ_x/(1 + x²) with σ_x = x √((σ_P/P)² + (σ_R/R)²).
    """
    out = {}
    rel = math.hypot(pitch_err / pitch, radius_err / radius) if pitch and radius else math.nan
    for key, c in (("alpha_2piR", 2.0 * math.pi), ("alpha_R", 1.0)):
        x = pitch / (c * radius)
        out[key] = math.degrees(math.atan(x))
        out[key + "_err"] = math.degrees(x * rel / (1.0 + x * x))
    return out


def helix_point(B: float, seeds: int = 3, D: float = 1e-6, base_seed: int = 1, **noisy_kwargs) -> dict:
    """R, pitch and both helix angles at field B from ``seeds`` noisy runs (keys :data:`HELIX_COLUMNS`).

    Seed k uses :func:`seed_for` (B, base_seed + k).  ``rotating``: how many runs rotate;
    ``fits``: how many helix fits were accepted; NaN values when none was.
    """
    runs = [noisy_point(B, D=D, seed=seed_for(B, base_seed + k), **noisy_kwargs) for k in range(int(seeds))]
    fit, n = seed_helix(runs)
    row = {"B": float(B), "seeds": int(seeds), "rotating": int(sum(r.rotating for r in runs)), "fits": int(n)}
    if fit is None:
        row.update({k: math.nan for k in HELIX_COLUMNS if k not in row})
        return row
    row.update(radius=fit.radius, radius_err=fit.radius_err, pitch=fit.pitch, pitch_err=fit.pitch_err, turns=fit.turns)
    row.update(helix_angles(fit.radius, fit.radius_err, fit.pitch, fit.pitch_err))
    return row


def alpha_constancy(rows, key: str = "alpha_2piR") -> dict:
    """Is α constant over B?  Weighted mean of α over the rows with a fit, its χ²/dof against
    that constant, and the weighted least-squares slope dα/dB with its error.

    Returns ``{"mean", "mean_err", "chi2_dof", "slope", "slope_err", "n"}`` (NaN where undefined).
    """
    sel = [r for r in rows if np.isfinite(r.get(key, math.nan)) and r.get(key + "_err", 0) > 0]
    nan = math.nan
    if not sel:
        return {"mean": nan, "mean_err": nan, "chi2_dof": nan, "slope": nan, "slope_err": nan, "n": 0}
    a = np.array([r[key] for r in sel])
    e = np.array([r[key + "_err"] for r in sel])
    B = np.array([r["B"] for r in sel])
    w = 1.0 / (e * e)
    mean = float(np.sum(w * a) / np.sum(w))
    out = {"mean": mean, "mean_err": float(1.0 / math.sqrt(np.sum(w))), "n": len(sel)}
    out["chi2_dof"] = float(np.sum(w * (a - mean) ** 2) / (len(sel) - 1)) if len(sel) > 1 else nan
    if len(sel) > 2:
        A = np.stack([np.ones_like(B), B - B.mean()], axis=1)
        cov = np.linalg.inv(A.T @ (w[:, None] * A))
        coef = cov @ (A.T @ (w * a))
        out["slope"], out["slope_err"] = float(coef[1]), float(math.sqrt(cov[1, 1]))
    else:
        out["slope"] = out["slope_err"] = nan
    return out
