"""The paper's common factor δ ≈ 11 of Fig. 4: which reading of appendix B gives it?

The paper draws its appendix-B prediction for the relative velocity of two identical
fixed shapes "save for a common factor δ ≈ 11".  The bead model here gives
δ = Δv_sim/Δv_theory ≈ 2 against the printed formula evaluated with s-normalised
eigenfunctions (the factor 2 of the dyadic term the appendix drops) and ≈ 1 against
the full far field.  The appendix substitutes x = s/L without saying how the
eigenfunctions and amplitudes are normalised afterwards; the printed formula is not
invariant under that choice, so δ depends on it by a power of L.

:func:`delta_table` measures δ for every combination of

* the normalisation of φ and χ in the formula (``formula``: "s" or "x", see
  :func:`openmm_sedim.theory.continuum.appendix_delta_v`), and
* the normalisation of the amplitude the paper quotes for its shapes (``amplitude``:
  "s" — the number is χ₂,z on s, the project's convention — or "x" — the number is the
  x amplitude, i.e. the physical shape has χ₂,z^(s) = √L × the number),

at several contour lengths L = (N − 1) b, with the simulation Δv of two frozen shapes
(:func:`openmm_sedim.engine.rigid.pair_delta_v`, RPY, B = 195) at d/L ≥ 5.  The exponent
of δ against L separates a normalisation artefact (a power of L) from a physical factor.

Sign and units as in :mod:`openmm_sedim.theory.continuum` (Δv > 0 attraction, κ/(γ₀b²)).
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.engine.rigid import pair_delta_v
from openmm_sedim.theory.continuum import appendix_delta_v, common_prefactor, fit_power_law

__all__ = ["DELTA_COLUMNS", "delta_table", "delta_exponents"]

#: Columns of :func:`delta_table` rows.
DELTA_COLUMNS = ("beads", "L", "formula", "amplitude", "delta", "n_points")


def delta_table(beads=(21, 31, 41, 61), chi2z=(0.5, 1.0), d_over_L=(5.0, 6.0, 8.0, 10.0), mobility: str = "rpy",
                B: float = 195.0) -> list:
    """δ = Δv_sim / Δv_appendix for each L and each (formula, amplitude) normalisation.

    Parameters
    ----------
    beads : sequence of int  N (L = (N − 1) b)
    chi2z : sequence of float  the amplitudes quoted for the shapes, each ≠ 0
    d_over_L : sequence of float  centroid separations / L (far field: ≥ 5)
    mobility, B : the bead simulation (:func:`openmm_sedim.engine.rigid.pair_delta_v`, frozen)

    Returns
    -------
    list of dict with the keys :data:`DELTA_COLUMNS`, one per (N, formula, amplitude); δ
    is the geometric mean ratio over the grid (:func:`common_prefactor`).
    """
    rows = []
    for N in beads:
        L = float(int(N) - 1)
        root_L = math.sqrt(L)
        for amplitude in ("s", "x"):
            sim: dict[str, list] = {"s": [], "x": []}
            theo: dict[str, list] = {"s": [], "x": []}
            for c in chi2z:
                chi_s = float(c) * (root_L if amplitude == "x" else 1.0)  # the physical shape, on s
                for x in d_over_L:
                    d = float(x) * L
                    dv = pair_delta_v(int(N), d, chi_s, mode="frozen", mobility=mobility, B=B)
                    for formula in ("s", "x"):
                        # the number c read in the formula's own normalisation
                        sim[formula].append(dv)
                        theo[formula].append(appendix_delta_v(float(c), d, L, normalisation=formula))
            for formula in ("s", "x"):
                rows.append({"beads": int(N), "L": L, "formula": formula, "amplitude": amplitude,
                             "delta": common_prefactor(sim[formula], theo[formula]), "n_points": len(sim[formula])})
    return rows


def delta_exponents(rows) -> dict:
    """Exponent p of δ ∝ L^p per (formula, amplitude) from :func:`delta_table` rows.

    Returns ``{"s/s": p, "s/x": p, "x/s": p, "x/x": p}`` (formula/amplitude); needs ≥ 2 lengths.
    """
    out = {}
    for f in ("s", "x"):
        for a in ("s", "x"):
            sel = [r for r in rows if r["formula"] == f and r["amplitude"] == a]
            if len(sel) >= 2:
                out[f"{f}/{a}"] = fit_power_law(np.array([r["L"] for r in sel]), np.array([r["delta"] for r in sel]))[0]
    return out
