"""Figures of ``openmm-sedim reproduce``: one PNG per paper figure it compares with.

Every function takes plain numbers or lists of dicts (the rows of the experiment
functions), writes one PNG atomically (:func:`openmm_sedim.analysis.figure.save_figure`)
and returns its path.  Units as in the rows: lengths b, times γ₀b³/κ, χ b^(3/2).
"""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_sedim.analysis.figure import save_figure  # noqa: E402

__all__ = ["plot_amplitudes_vs_B", "plot_sigma", "plot_delta", "plot_pairs", "plot_rotated", "plot_helix",
           "plot_regimes"]


def _col(rows, key):
    return np.array([float(r.get(key, math.nan)) if r.get(key) is not None else math.nan for r in rows])


def _save(fig, path):
    fig.tight_layout()
    save_figure(fig, str(path))
    return str(path)


def plot_amplitudes_vs_B(rows, path, B1=math.nan, B2=math.nan, paper=(1200.0, 1800.0)):
    """Stationary χ₂,z, |χ₂,⊥|, χ₄,z against B (the paper's Fig. 2) with 66 % intervals, the
    thresholds found here (solid) and the paper's (dotted).  ``rows``: keys B, chi2z, chi2z_hw,
    chi2perp, chi2perp_hw, chi4z, chi4z_hw."""
    fig, ax = plt.subplots(figsize=(6.5, 4))
    B = _col(rows, "B")
    for key, label, c in (("chi2z", r"$\chi_{2,z}$", "k"), ("chi2perp", r"$|\chi_{2,\perp}|$", "tab:blue"),
                          ("chi4z", r"$\chi_{4,z}$", "tab:red")):
        ax.errorbar(B, _col(rows, key), yerr=_col(rows, key + "_hw"), fmt="o-", color=c, ms=4, capsize=2, label=label)
    for x, ls, lab in ((B1, "-", r"$B_1^*$ here"), (B2, "-", r"$B_2^*$ here"), (paper[0], ":", "paper"), (paper[1], ":", None)):
        if np.isfinite(x):
            ax.axvline(x, color="0.4", ls=ls, lw=1, label=lab)
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.set_ylabel(r"stationary amplitude $[b^{3/2}]$")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_sigma(curves, path, paper=1200.0):
    """σ(B) at the evaluations of the B₁* root finds, one curve per reading.

    ``curves``: list of (label, [(B, σ), ...], root or NaN).
    """
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for label, pts, root in curves:
        if not pts:
            continue
        pts = sorted(pts)
        b, s = np.array(pts).T
        line, = ax.plot(b, s, "o-", ms=3, lw=1, label=f"{label}: {root:.0f}" if np.isfinite(root) else label)
        if np.isfinite(root):
            ax.axvline(root, color=line.get_color(), lw=0.6, alpha=0.6)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axvline(paper, color="0.4", ls=":", lw=1, label="paper ≈ 1200")
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.set_ylabel(r"$\sigma$ [1/time]")
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, path)


def plot_delta(rows, path, paper=11.0):
    """δ against L for each (formula, amplitude) normalisation of appendix B, log–log."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for f in ("s", "x"):
        for a in ("s", "x"):
            sel = [r for r in rows if r["formula"] == f and r["amplitude"] == a]
            if sel:
                ax.plot(_col(sel, "L"), _col(sel, "delta"), "o-", label=f"formula on {f}, amplitude on {a}")
    ax.axhline(paper, color="0.4", ls=":", label="paper δ ≈ 11")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("L [b]")
    ax.set_ylabel(r"$\delta = \Delta v_{sim} / \Delta v_{appendix}$")
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_pairs(rows, path):
    """Δv against d/L (log–log, with a d⁻² guide) and Δ against d/L, one colour per B."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.8))
    for B in sorted({r["B"] for r in rows}):
        sel = sorted((r for r in rows if r["B"] == B), key=lambda r: r["d_over_L"])
        x = _col(sel, "d_over_L")
        a1.plot(x, np.abs(_col(sel, "dv")), "o-", label=f"B = {B:g}")
        a2.plot(x, _col(sel, "asym"), "o-", label=f"B = {B:g}")
    xs = np.array([r["d_over_L"] for r in rows if np.isfinite(r["d_over_L"])])
    if len(xs):
        g = np.geomspace(xs.min(), xs.max(), 10)
        dv = np.abs(np.array([r["dv"] for r in rows]))
        a1.plot(g, np.nanmax(dv) * (g / g[0]) ** -2.0, "k:", label=r"$\propto d^{-2}$")
    a1.set_xscale("log")
    a1.set_yscale("log")
    a1.set_xlabel("d / L")
    a1.set_ylabel(r"$\Delta v$ [$\kappa/(\gamma_0 b^2)$]")
    a1.legend(fontsize=7)
    a2.axhline(0.0, color="k", lw=0.8)
    a2.set_xlabel("d / L")
    a2.set_ylabel(r"$\Delta$ (> 0: upper more bent)")
    return _save(fig, path)


def plot_rotated(rows, path):
    """θ(t) of the rotated pairs (rows with ``time`` and ``theta`` lists): one panel per (B, ε),
    colour by θ₀, line style by d₀, thin lines with noise; contact times marked with a dot."""
    rows = [r for r in rows if "time" in r]
    panels = sorted({(r["B"], r["eps"]) for r in rows})
    n = max(len(panels), 1)
    ncol = min(n, 2)
    nrow = (n + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 3.6 * nrow), squeeze=False, sharey=True)
    th0 = sorted({r["theta0"] for r in rows})
    d0 = sorted({r["d0"] for r in rows})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = ("-", "--", ":", "-.")
    for ax, (B, eps) in zip(axes.flat, panels):
        for r in rows:
            if (r["B"], r["eps"]) != (B, eps):
                continue
            c = colors[th0.index(r["theta0"]) % len(colors)]
            ls = styles[d0.index(r["d0"]) % len(styles)]
            noisy = r.get("noise", 0) > 0
            ax.plot(r["time"], r["theta"], ls, color=c, lw=0.7 if noisy else 1.4, alpha=0.6 if noisy else 1.0,
                    label=None if noisy else f"θ₀={r['theta0']:g}°, d₀={r['d0']:g}")
            tc = r.get("t_contact")
            if tc is not None and np.isfinite(tc):
                ax.plot([tc], [np.interp(tc, r["time"], r["theta"])], "o", color=c, ms=3)
        ax.set_title(f"B = {B:g}, ε = {eps:g} (thin: D > 0; dots: contact)", fontsize=8)
        ax.set_xlabel(r"$t\ [\gamma_0 b^3/\kappa]$")
        ax.set_ylabel(r"$\theta$ [deg]")
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    return _save(fig, path)


def plot_helix(rows, path, paper=80.0):
    """Helix angle against B under both definitions, with the paper's 4π/9 = 80°."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    B = _col(rows, "B")
    for key, label in (("alpha_2piR", r"tan α = pitch/(2πR)"), ("alpha_R", r"tan α = pitch/R")):
        ax.errorbar(B, _col(rows, key), yerr=_col(rows, key + "_err"), fmt="o-", capsize=2, label=label)
    ax.axhline(paper, color="0.4", ls=":", label="paper 4π/9")
    ax.set_xlabel("B")
    ax.set_ylabel(r"$\alpha$ [deg]")
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_regimes(rows, path, regimes=("periodic bundle", "stationary bundle", "late bundle", "one left behind",
                                      "separation")):
    """Regime map: one marker per run, layout against B, coloured by regime."""
    fig, ax = plt.subplots(figsize=(7, 4))
    layouts = sorted({r["layout"] for r in rows})
    colours = dict(zip(regimes, ("tab:green", "tab:blue", "tab:cyan", "tab:orange", "tab:red")))
    for reg in regimes:
        sel = [r for r in rows if r["regime"] == reg]
        if sel:
            y = [layouts.index(r["layout"]) + 0.08 * (hash((r["eps"], r["noise"], r["spacing"])) % 5 - 2) for r in sel]
            ax.scatter(_col(sel, "B"), y, color=colours[reg], label=f"{reg} ({len(sel)})", s=25)
    ax.set_yticks(range(len(layouts)))
    ax.set_yticklabels(layouts, fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.legend(fontsize=7)
    return _save(fig, path)
