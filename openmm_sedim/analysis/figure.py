"""Figures of a run: the final shape and χ₂,z(t); the helpers every figure shares.

Written atomically (temp + rename).  Up to :data:`MAX_LEGEND` filaments each get a
colour and a legend entry; more are coloured along a colour scale without a legend.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_sedim.io.fileio import atomic_path  # noqa: E402
from openmm_sedim.model.modes import mode_amplitudes  # noqa: E402


#: Largest number of filaments that get one legend entry each.
MAX_LEGEND = 6


def filament_colours(n: int) -> list:
    """One colour per filament: the tab10 cycle up to :data:`MAX_LEGEND`, else viridis by index."""
    if n <= MAX_LEGEND:
        return [plt.get_cmap("tab10")(k) for k in range(n)]
    cmap = plt.get_cmap("viridis")
    return [cmap(k / (n - 1)) for k in range(n)]


def min_span_limits(values, min_span: float, pad: float = 0.05) -> tuple[float, float]:
    """Axis limits around the finite ``values`` with a span of at least ``min_span``.

    Autoscaling blows up round-off (a straight fall drifting by 10⁻¹² b in x would get
    an x axis of 10⁻¹² b); this widens such a range about its centre.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return -0.5 * min_span, 0.5 * min_span
    lo, hi = float(v.min()), float(v.max())
    span = max(hi - lo, float(min_span))
    mid = 0.5 * (lo + hi)
    return mid - (0.5 + pad) * span, mid + (0.5 + pad) * span


def save_figure(fig, path: str, dpi: int = 120) -> None:
    """Save ``fig`` to ``path`` atomically and close it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)


def plot_run_summary(time: np.ndarray, positions: np.ndarray, beads: int, path: str, title: str = "") -> None:
    """Two panels: the final shape of every filament (3-D, centroid-relative) and χ₂,z(t).

    Parameters
    ----------
    time : ndarray (frames,)
    positions : ndarray (frames, n_beads, 3) [b]
    beads : int
        Beads per filament.
    """
    positions = np.asarray(positions)
    nf = positions.shape[1] // beads
    chi = mode_amplitudes(positions, beads)  # (frames, nf, 7, 3)
    colours = filament_colours(nf)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    final = positions[-1].reshape(nf, beads, 3)
    c = final.reshape(-1, 3).mean(axis=0)
    for k in range(nf):
        x = final[k] - c
        ax.plot(x[:, 0], x[:, 1], x[:, 2], "o-", ms=3 if nf <= MAX_LEGEND else 1.5, color=colours[k],
                label=f"filament {k}")
    ax.set_xlabel("x [b]")
    ax.set_ylabel("y [b]")
    ax.set_zlabel("z [b]")
    span = np.ptp(final.reshape(-1, 3) - c, axis=0).max() / 2 or 1.0
    for setlim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setlim(-span, span)
    ax.set_box_aspect((1, 1, 1))
    ax.set_title(f"shape at t = {time[-1]:.4g}, relative to the COM (field along −z)", fontsize=9)
    if 1 < nf <= MAX_LEGEND:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, 1.0))
    ax2 = fig.add_subplot(1, 2, 2)
    chi2z = chi[:, :, 2, 2]
    perp = np.hypot(chi[:, :, 2, 0], chi[:, :, 2, 1])
    if nf <= MAX_LEGEND:
        for k in range(nf):
            tag = f" filament {k}" if nf > 1 else ""
            ax2.plot(time, chi2z[:, k], "-", color=colours[k], label="χ₂,z" + tag)
            ax2.plot(time, perp[:, k], "--", color=colours[k], label="|χ₂,⊥|" + tag)
    else:
        for y, col, label in ((chi2z, "k", "χ₂,z"), (perp, "tab:blue", "|χ₂,⊥|")):
            ax2.fill_between(time, y.min(axis=1), y.max(axis=1), color=col, alpha=0.2, lw=0)
            ax2.plot(time, np.median(y, axis=1), "-", color=col, label=f"{label}: median, band = range over {nf} filaments")
    ax2.set_xlabel("t [γ₀b³/κ]")
    ax2.set_ylabel(r"mode amplitude [$b^{3/2}$]")
    ax2.axhline(0, color="0.7", lw=0.5)
    ax2.legend(fontsize=7, loc="best")
    ax2.set_title("mode amplitudes")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
