"""Figures of ``openmm-sedim analyze``: amplitudes, 3-D snapshots, COM paths, Δv(d).

Every function takes plain arrays (lengths in b, time in γ₀b³/κ), writes one PNG
atomically (temporary file in the target directory, then :func:`os.replace`) and
returns the path.  Uses the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_sedim.analysis.figure import save_figure as _save  # noqa: E402

__all__ = ["save_figure", "plot_amplitudes", "plot_snapshots", "plot_com_projections", "plot_dv_vs_d"]


def save_figure(fig, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (see :func:`openmm_sedim.analysis.figure.save_figure`); closes it."""
    _save(fig, str(path))
    return Path(path)


def plot_amplitudes(time, chi, path) -> Path:
    """χ_{2,z}, |χ_{2,⊥}|, χ_{4,z} and χ_{1,z} against time, one line style per filament.

    ``time``: (T,); ``chi``: (T, F, M ≥ 5, 3) [b^(3/2)].
    """
    t = np.asarray(time, dtype=float)
    c = np.asarray(chi, dtype=float)
    if c.ndim != 4 or c.shape[0] != len(t) or c.shape[2] < 5:
        raise ValueError(f"chi: expected (T, F, M>=5, 3) with T = {len(t)}, got {c.shape}")
    fig, ax = plt.subplots(figsize=(7, 4.2))
    styles = ["-", "--", ":", "-."]
    series = [
        (r"$\chi_{2,z}$", c[:, :, 2, 2], "k"),
        (r"$|\chi_{2,\perp}|$", np.hypot(c[:, :, 2, 0], c[:, :, 2, 1]), "tab:blue"),
        (r"$\chi_{4,z}$", c[:, :, 4, 2], "tab:red"),
        (r"$\chi_{1,z}$", c[:, :, 1, 2], "tab:orange"),
    ]
    for f in range(c.shape[1]):
        for label, y, col in series:
            ax.plot(t, y[:, f], styles[f % 4], color=col, lw=1.2, label=label if f == 0 else None)
    ax.set_xlabel(r"$t\ [\gamma_0 b^3/\kappa]$")
    ax.set_ylabel(r"mode amplitude $[b^{3/2}]$")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"mode amplitudes ({c.shape[1]} filament{'s' if c.shape[1] > 1 else ''}; line style = filament)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_snapshots(time, positions, beads_per_filament: int, path, n_snapshots: int = 6, compress: float = 0.15) -> Path:
    """3-D snapshots like the paper's Fig. 1: a few frames, vertical travel compressed.

    Each snapshot is drawn at z − (1 − compress)·(z_com(t) − z_com(0)) (the mean over
    filaments), so consecutive frames are stacked closer than they really are.
    ``positions``: (T, n_beads, 3) [b].
    """
    t = np.asarray(time, dtype=float)
    p = np.asarray(positions, dtype=float)
    N = int(beads_per_filament)
    T = p.shape[0]
    F = p.shape[1] // N
    idx = np.unique(np.linspace(0, T - 1, min(n_snapshots, T)).round().astype(int))
    zc = p[:, :, 2].mean(axis=1)
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("viridis")
    for k, i in enumerate(idx):
        shift = (1.0 - compress) * (zc[i] - zc[0])
        r = p[i].reshape(F, N, 3)
        col = cmap(k / max(len(idx) - 1, 1))
        for f in range(F):
            ax.plot(r[f, :, 0], r[f, :, 1], r[f, :, 2] - shift, "-", color=col, lw=2)
        ax.text(r[0, 0, 0], r[0, 0, 1], r[0, 0, 2] - shift, f"t={t[i]:.3g}", fontsize=7)
    ax.set_xlabel("x [b]")
    ax.set_ylabel("y [b]")
    ax.set_zlabel(f"z [b] (travel ×{compress:g})")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_com_projections(com, path) -> Path:
    """COM trajectories projected on xy and xz; ``com``: (T, F, 3) [b]."""
    c = np.asarray(com, dtype=float)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    for f in range(c.shape[1]):
        a1.plot(c[:, f, 0], c[:, f, 1], "-", lw=1, label=f"filament {f}")
        a1.plot(c[0, f, 0], c[0, f, 1], "o", ms=4, color="k")
        a2.plot(c[:, f, 0], c[:, f, 2], "-", lw=1)
    a1.set_xlabel("x [b]")
    a1.set_ylabel("y [b]")
    a1.set_aspect("equal", adjustable="datalim")
    a1.set_title("top view (o = start)", fontsize=9)
    a2.set_xlabel("x [b]")
    a2.set_ylabel("z [b]")
    a2.set_title("side view", fontsize=9)
    if c.shape[1] > 1:
        a1.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_dv_vs_d(d, dv, path) -> Path:
    """|Δv| against d on log-log axes, with a d⁻² guide through the median point (Δv as :func:`openmm_sedim.analysis.pairs.delta_v`).

    ``d``: (T,) [b]; ``dv``: (T,) [κ/(γ₀b²)].  Non-positive values are dropped.
    """
    d = np.asarray(d, dtype=float)
    a = np.abs(np.asarray(dv, dtype=float))
    ok = (d > 0) & (a > 0) & np.isfinite(d) & np.isfinite(a)
    fig, ax = plt.subplots(figsize=(5, 4))
    if np.any(ok):
        ax.loglog(d[ok], a[ok], ".", ms=3, label=r"$|\Delta v|$")
        dm, am = np.median(d[ok]), np.median(a[ok])
        xs = np.geomspace(d[ok].min(), d[ok].max(), 20)
        ax.loglog(xs, am * (xs / dm) ** -2, "k--", lw=1, label=r"$\propto d^{-2}$")
        ax.legend(fontsize=8)
    ax.set_xlabel("d [b]")
    ax.set_ylabel(r"$|\Delta v|\ [\kappa/(\gamma_0 b^2)]$")
    fig.tight_layout()
    return save_figure(fig, path)
