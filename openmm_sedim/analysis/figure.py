"""Figures of a run: the final shape and χ₂,z(t).  Written atomically (temp + rename)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from openmm_sedim.io.fileio import atomic_path  # noqa: E402
from openmm_sedim.model.modes import mode_amplitudes  # noqa: E402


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
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    final = positions[-1].reshape(nf, beads, 3)
    c = final.reshape(-1, 3).mean(axis=0)
    for k in range(nf):
        x = final[k] - c
        ax.plot(x[:, 0], x[:, 1], x[:, 2], "o-", ms=3, label=f"filament {k}")
    ax.set_xlabel("x [b]")
    ax.set_ylabel("y [b]")
    ax.set_zlabel("z [b]")
    span = np.ptp(final.reshape(-1, 3) - c, axis=0).max() / 2 or 1.0
    for setlim in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setlim(-span, span)
    ax.set_title(f"shape at t = {time[-1]:.4g}  (field along −z)")
    if nf > 1:
        ax.legend(fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    for k in range(nf):
        ax2.plot(time, chi[:, k, 2, 2], label=f"χ₂,z filament {k}")
        ax2.plot(time, np.hypot(chi[:, k, 2, 0], chi[:, k, 2, 1]), "--", label=f"|χ₂,⊥| filament {k}")
    ax2.set_xlabel("t [γ₀b³/κ]")
    ax2.set_ylabel(r"mode amplitude [$b^{3/2}$]")
    ax2.axhline(0, color="0.7", lw=0.5)
    ax2.legend(fontsize=7)
    ax2.set_title("mode amplitudes")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
