"""Figures of ``openmm-sedim analyze``: amplitudes, snapshots, COM paths, Δv(d).

Every function takes plain arrays (lengths in b, time in γ₀b³/κ), writes one PNG
atomically (temporary file in the target directory, then :func:`os.replace`) and
returns the path.  Uses the non-interactive Agg backend.  Figures stay legible for
many filaments: up to :data:`~openmm_sedim.analysis.figure.MAX_LEGEND` filaments get
a line and a legend entry each, more are drawn as a band over the filaments or by
a colour scale.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import ticker  # noqa: E402
from matplotlib.artist import Artist  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from openmm_sedim.analysis.figure import MAX_LEGEND, filament_colours, min_span_limits, save_figure as _save  # noqa: E402

__all__ = ["save_figure", "plot_amplitudes", "plot_snapshots", "plot_com_projections", "plot_dv_vs_d",
           "plot_bifurcation_diagram"]

#: Line styles of the filaments in plot_amplitudes (up to MAX_LEGEND filaments).
STYLES = ("-", "--", ":", "-.")


def save_figure(fig, path) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (see :func:`openmm_sedim.analysis.figure.save_figure`); closes it."""
    _save(fig, str(path))
    return Path(path)


def plot_amplitudes(time, chi, path) -> Path:
    """χ_{2,z}, |χ_{2,⊥}|, χ_{4,z} and χ_{1,z} against time.

    Colour = quantity.  Up to four filaments: line style = filament, with a key for
    both.  More filaments: the median over the filaments as a line and the range
    over them as a band.  ``time``: (T,); ``chi``: (T, F, M ≥ 5, 3) [b^(3/2)].
    """
    t = np.asarray(time, dtype=float)
    c = np.asarray(chi, dtype=float)
    if c.ndim != 4 or c.shape[0] != len(t) or c.shape[2] < 5:
        raise ValueError(f"chi: expected (T, F, M>=5, 3) with T = {len(t)}, got {c.shape}")
    F = c.shape[1]
    fig, ax = plt.subplots(figsize=(7.5, 4.4))
    series = [
        (r"$\chi_{2,z}$", c[:, :, 2, 2], "k"),
        (r"$|\chi_{2,\perp}|$", np.hypot(c[:, :, 2, 0], c[:, :, 2, 1]), "tab:blue"),
        (r"$\chi_{4,z}$", c[:, :, 4, 2], "tab:red"),
        (r"$\chi_{1,z}$", c[:, :, 1, 2], "tab:orange"),
    ]
    handles: list[Artist] = [Line2D([], [], color=col, lw=1.6, label=label) for label, _, col in series]
    if F <= len(STYLES):
        for f in range(F):
            for _, y, col in series:
                ax.plot(t, y[:, f], STYLES[f], color=col, lw=1.2)
        if F > 1:
            handles += [Line2D([], [], color="0.3", ls=STYLES[f], lw=1.2, label=f"filament {f}") for f in range(F)]
        title = f"mode amplitudes ({F} filament{'s' if F > 1 else ''}" + ("; line style = filament)" if F > 1 else ")")
    else:
        for _, y, col in series:
            ax.fill_between(t, y.min(axis=1), y.max(axis=1), color=col, alpha=0.18, lw=0)
            ax.plot(t, np.median(y, axis=1), "-", color=col, lw=1.2)
        handles.append(plt.Rectangle((0, 0), 1, 1, color="0.5", alpha=0.3, label="range over filaments"))
        title = f"mode amplitudes of {F} filaments: median (line) and range (band)"
    ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel(r"$t\ [\gamma_0 b^3/\kappa]$")
    ax.set_ylabel(r"mode amplitude $[b^{3/2}]$")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_snapshots(time, positions, beads_per_filament: int, path, n_snapshots: int = 6) -> Path:
    """A few frames, each in its own panel and centre-of-mass frame, on one common scale.

    Each panel is a 3-D view centred on the centroid of all filaments at that time,
    with equal axes of the same length in every panel (the largest extent over the
    snapshots), so a small out-of-plane bend is as visible as the in-plane shape and
    shapes compare between panels.  The panel title gives the time and the
    centroid's height.  ``positions``: (T, n_beads, 3) [b].
    """
    t = np.asarray(time, dtype=float)
    p = np.asarray(positions, dtype=float)
    N = int(beads_per_filament)
    T = p.shape[0]
    F = p.shape[1] // N
    idx = np.unique(np.linspace(0, T - 1, min(n_snapshots, T)).round().astype(int))
    centred = [p[i] - p[i].mean(axis=0) for i in idx]
    half = max(0.5 * max(float(np.ptp(r, axis=0).max()) for r in centred), 0.5)
    cols = min(3, len(idx))
    rows = -(-len(idx) // cols)
    fig = plt.figure(figsize=(3.3 * cols, 3.3 * rows + 0.4))
    colours = filament_colours(F)
    for k, (i, r) in enumerate(zip(idx, centred)):
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        rf = r.reshape(F, N, 3)
        for f in range(F):
            ax.plot(rf[f, :, 0], rf[f, :, 1], rf[f, :, 2], "-", color=colours[f], lw=1.8)
        for setlim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
            setlim(-half, half)
        ax.set_box_aspect((1, 1, 1))
        ax.tick_params(labelsize=6, pad=0)
        ax.set_xlabel("x [b]", fontsize=7, labelpad=-4)
        ax.set_ylabel("y [b]", fontsize=7, labelpad=-4)
        ax.set_zlabel("z [b]", fontsize=7, labelpad=-4)
        ax.set_title(f"t = {t[i]:.4g}   (COM z = {p[i, :, 2].mean():.4g})", fontsize=8)
    fig.suptitle("snapshots, each relative to its centre of mass (field along −z)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_com_projections(com, path, min_span: float = 1.0) -> Path:
    """COM trajectories projected on xy (top view) and xz (side view); ``com``: (T, F, 3) [b].

    Every axis spans at least ``min_span`` [b] (default one bond length), so that
    round-off drifts of 10⁻¹² b in a straight fall are not blown up into wandering.
    Up to :data:`MAX_LEGEND` filaments get a legend; more are coloured by index.
    """
    c = np.asarray(com, dtype=float)
    F = c.shape[1]
    colours = filament_colours(F)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 4.2))
    for f in range(F):
        a1.plot(c[:, f, 0], c[:, f, 1], "-", lw=1, color=colours[f], label=f"filament {f}")
        a1.plot(c[0, f, 0], c[0, f, 1], "o", ms=3, color="k")
        a2.plot(c[:, f, 0], c[:, f, 2], "-", lw=1, color=colours[f])
        a2.plot(c[0, f, 0], c[0, f, 2], "o", ms=3, color="k")
    top = max(min_span, float(np.nanmax(np.ptp(c[..., 0], axis=None))), float(np.nanmax(np.ptp(c[..., 1], axis=None))))
    a1.set_xlim(*min_span_limits(c[..., 0], top))  # the same span on x and y: a square top view
    a1.set_ylim(*min_span_limits(c[..., 1], top))
    a2.set_xlim(*min_span_limits(c[..., 0], min_span))
    a2.set_ylim(*min_span_limits(c[..., 2], min_span))
    for ax in (a1, a2):
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(ticker.ScalarFormatter(useOffset=False))
    a1.set_aspect("equal", adjustable="box")
    a1.set_xlabel("x [b]")
    a1.set_ylabel("y [b]")
    a1.set_title("top view (o = start)", fontsize=9)
    a2.set_xlabel("x [b]")
    a2.set_ylabel("z [b]")
    a2.set_title("side view (o = start)", fontsize=9)
    if 1 < F <= MAX_LEGEND:
        a1.legend(fontsize=7)
    elif F > MAX_LEGEND:
        sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(0, F - 1))
        fig.colorbar(sm, ax=a2, label="filament")
    fig.tight_layout()
    return save_figure(fig, path)


def _log_ticks(axis, lo: float, hi: float) -> None:
    """Readable ticks on a log axis: plain numbers within one decade, powers of ten beyond."""
    if hi < 10.0 * lo:
        axis.set_major_locator(ticker.MaxNLocator(5))
        axis.set_major_formatter(ticker.FormatStrFormatter("%.3g"))
    else:
        axis.set_major_locator(ticker.LogLocator(base=10.0, numticks=7))
        axis.set_major_formatter(ticker.LogFormatterSciNotation())
    axis.set_minor_formatter(ticker.NullFormatter())


def plot_dv_vs_d(time, d, dv, pairs, path, max_pairs: int = 3) -> Path:
    """|Δv| against d on log-log axes for up to ``max_pairs`` pairs, with a d⁻² guide.

    ``time``: (T,); ``d``, ``dv``: (T, P) [b], [κ/(γ₀b²)] with Δv = v_lower,z − v_upper,z;
    ``pairs``: (P, 2).  The pairs drawn are the ``max_pairs`` closest at the start.
    The frame at t = 0 is left out (the initial state, often identical shapes with
    Δv at round-off), and so are values below 10⁻⁸ of the largest |Δv| (round-off).
    Filled markers: Δv > 0 (the gap closes); open: Δv < 0.  The d⁻² guide passes
    through the median point of the first pair drawn.
    """
    t = np.asarray(time, dtype=float)
    d = np.asarray(d, dtype=float).reshape(len(t), -1)
    dv = np.asarray(dv, dtype=float).reshape(len(t), -1)
    pairs = np.asarray(pairs).reshape(-1, 2)
    later = t > t[0]
    order = np.argsort(d[0], kind="stable")[:max_pairs]
    big = np.nanmax(np.abs(dv[later])) if np.any(later) and np.any(np.isfinite(dv[later])) else 0.0
    fig, ax = plt.subplots(figsize=(5.4, 4.2))
    colours = filament_colours(len(order)) if len(order) > 1 else ["tab:blue"]
    anchor = None
    any_neg = False
    xs_all = []
    for n, p in enumerate(order):
        a = np.abs(dv[:, p])
        ok = later & np.isfinite(d[:, p]) & np.isfinite(a) & (d[:, p] > 0) & (a > 1e-8 * big)
        if not np.any(ok):
            continue
        pos = ok & (dv[:, p] > 0)
        neg = ok & (dv[:, p] < 0)
        i, j = pairs[p]
        ax.loglog(d[pos, p], a[pos], "o", ms=3.5, color=colours[n], label=f"filaments {i}–{j}")
        if np.any(neg):
            ax.loglog(d[neg, p], a[neg], "o", ms=3.5, mfc="none", color=colours[n],
                      label=None if np.any(pos) else f"filaments {i}–{j}")
            any_neg = True
        xs_all.append(d[ok, p])
        if anchor is None:
            k = np.argsort(d[ok, p])[np.count_nonzero(ok) // 2]
            anchor = (d[ok, p][k], a[ok][k])
    if anchor is not None:
        x = np.concatenate(xs_all)
        xs = np.geomspace(x.min(), x.max(), 20)
        ax.loglog(xs, anchor[1] * (xs / anchor[0]) ** -2, "k--", lw=1, label=r"$\propto d^{-2}$")
        handles, _ = ax.get_legend_handles_labels()
        if any_neg:
            handles.append(Line2D([], [], ls="none", marker="o", ms=3.5, mfc="none", color="0.4",
                                  label="open: Δv < 0 (gap opens)"))
        ax.legend(handles=handles, fontsize=8)
        ax.autoscale_view()
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            _log_ticks(axis, *lim)
    else:
        ax.text(0.5, 0.5, "no nonzero Δv after t = 0", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("COM distance d [b]")
    ax.set_ylabel(r"$|\Delta v|,\ \Delta v = v_{\rm lower,z} - v_{\rm upper,z}\ [\kappa/(\gamma_0 b^2)]$")
    ax.set_title("relative sedimentation velocity (filled: gap closes)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_bifurcation_diagram(rows, events, sweep_rows, path, orbit_rows=()) -> Path:
    """χ₂,z, |χ₂,⊥|, drift speed and ω against B for every branch; stable solid, unstable dashed.

    ``rows``: dicts with ``B, branch, chi2z, chi2perp, drift, omega, stable`` in branch
    order; ``events``: dicts with ``B``, ``kind`` and ``branches`` (marked on every panel
    at the nearest point of their first branch); ``sweep_rows``: dicts of the noisy
    sweep (``B, chi2z, chi2perp, drift, omega``; strings), drawn as points;
    ``orbit_rows``: relative periodic orbits (``B, branch, period, rotation, drift_perp,
    chi2z, chi2perp, stable``), drawn as further branches with their period means —
    χ's averaged over the period, drift |Δ_⊥|/T and ω = φ/T.
    """
    keys = [("chi2z", r"$\chi_{2,z}$"), ("chi2perp", r"$|\chi_{2,\perp}|$"), ("drift", "drift speed"), ("omega", r"$\omega$")]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), sharex=True)
    rows = list(rows) + [{"B": o["B"], "branch": o["branch"], "chi2z": o["chi2z"], "chi2perp": o["chi2perp"],
                          "drift": o["drift_perp"] / o["period"], "omega": o["rotation"] / o["period"],
                          "stable": o["stable"]} for o in orbit_rows]
    names = list(dict.fromkeys(r["branch"] for r in rows))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = {"pitchfork": "o", "branch_point": "o", "fold": "s", "hopf": "*", "period_doubling": "D", "torus": "P"}
    for ax, (k, label) in zip(axes.flat, keys):
        for j, name in enumerate(names):
            pts = [r for r in rows if r["branch"] == name]
            B = np.array([r["B"] for r in pts])
            y = np.array([r[k] for r in pts])
            st = np.array([bool(r["stable"]) for r in pts])
            c = colors[j % len(colors)]
            for stable, ls in ((True, "-"), (False, "--")):
                yy = np.where(st | np.roll(st, 1) if stable else ~st | np.roll(~st, 1), y, np.nan)
                ax.plot(B, yy, ls, color=c, lw=1.6 if stable else 1.0, label=name if (stable and k == "chi2z") else None)
        for ev in events:
            pts = [r for r in rows if r["branch"] == ev["branches"][0]]
            if not pts:
                continue
            r = min(pts, key=lambda q: abs(q["B"] - ev["B"]))
            ax.plot(ev["B"], r[k], markers.get(ev["kind"], "x"), color="k", ms=6, mfc="none")
        if sweep_rows:
            Bs = np.array([float(s["B"]) for s in sweep_rows])
            ys = np.array([float(s[k]) for s in sweep_rows])
            ax.plot(Bs, np.abs(ys) if k == "omega" else ys, "^", color="0.3", ms=5, label="noisy sweep" if k == "chi2z" else None)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("B")
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle("relative equilibria" + (" and periodic orbits (period means)" if orbit_rows else "")
                 + ": stable solid, unstable dashed; o pitchfork, s fold, * Hopf"
                 + (", D period doubling, P torus" if orbit_rows else ""))
    fig.tight_layout()
    return save_figure(fig, path)
