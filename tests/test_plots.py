"""The figures are legible: checked on the matplotlib objects before they are saved."""

from __future__ import annotations

import numpy as np
import pytest

from openmm_sedim.analysis import figure, plots
from openmm_sedim.model import modes

N = 11


@pytest.fixture
def captured(monkeypatch):
    """The figures the plot functions save, kept open instead of written."""
    figs = []

    def keep(fig, path, dpi=120):
        figs.append(fig)

    monkeypatch.setattr(plots, "_save", keep)
    monkeypatch.setattr(figure, "save_figure", keep)
    yield figs
    import matplotlib.pyplot as plt

    for f in figs:
        plt.close(f)


def _falling(F=1, T=50, jitter=1e-12, out_of_plane=0.0, spacing=40.0):
    """F bent filaments sinking straight down (x, y drift at round-off), optional out-of-plane bend."""
    t = np.arange(T) * 10.0
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    rng = np.random.default_rng(1)
    pos = np.zeros((T, F * N, 3))
    for k in range(F):
        pos[:, k * N:(k + 1) * N, 0] = s + spacing * k + jitter * rng.standard_normal((T, 1))
        pos[:, k * N:(k + 1) * N, 1] = out_of_plane * P[3] + jitter * rng.standard_normal((T, 1))
        pos[:, k * N:(k + 1) * N, 2] = 2.0 * P[2] - 0.1 * (1 + 0.01 * k) * t[:, None]
    return t, pos


def test_com_paths_have_a_minimum_span(captured, tmp_path):
    """A straight fall with 1e-12 b of round-off in x and y: every axis spans at least 1 b
    (main autoscaled it to ~1e-12 b, a straight fall looked like wandering)."""
    t, pos = _falling()
    com = pos.reshape(len(t), 1, N, 3).mean(axis=2)
    plots.plot_com_projections(com, tmp_path / "c.png")
    top, side = captured[0].axes[:2]
    for lim in (top.get_xlim(), top.get_ylim(), side.get_xlim()):
        assert lim[1] - lim[0] >= 1.0
    assert side.get_ylim()[1] - side.get_ylim()[0] == pytest.approx(np.ptp(com[..., 2]), rel=0.2)


def test_snapshots_in_their_own_com_frame(captured, tmp_path):
    """The out-of-plane bend (±0.8 b in y) is drawn on a scale of the shape (≈ L), not of
    the 500 b travel, each snapshot in its own panel with its own time in the title."""
    t, pos = _falling(out_of_plane=0.8)
    plots.plot_snapshots(t, pos, N, tmp_path / "s.png", n_snapshots=6)
    axes = captured[0].axes
    assert len(axes) == 6
    titles = [a.get_title() for a in axes]
    assert len(set(titles)) == 6 and all(ti.startswith("t = ") for ti in titles)
    L = N - 1
    for a in axes:
        for lim in (a.get_xlim(), a.get_ylim(), a.get_zlim()):
            assert lim[1] - lim[0] <= 1.2 * L  # the shape's own scale, the same in every panel
        line = a.get_lines()[0]
        x, y, z = line.get_data_3d()
        assert abs(np.mean(z)) < 1.0  # centred on its centre of mass


def test_dv_vs_d_without_t0_with_pair_legend(captured, tmp_path):
    """Two filaments, identical at t = 0 (Δv = 1e-17 round-off there): the t = 0 point is
    not drawn, the y range stays within the data, the pair is in the legend, and the d⁻²
    guide goes through a data point."""
    t = np.arange(30) * 10.0
    d = 60.0 - 0.1 * t[:, None]
    dv = 3.0 / d ** 2
    dv[0] = 1e-17
    plots.plot_dv_vs_d(t, d, dv, np.array([[0, 1]]), tmp_path / "dv.png")
    ax = captured[0].axes[0]
    pts = ax.get_lines()[0]
    assert len(pts.get_xdata()) == len(t) - 1 and 60.0 not in pts.get_xdata()
    lo, hi = ax.get_ylim()
    assert lo > 0.5 * dv[1:].min() and hi < 2.0 * dv[1:].max()
    labels = [tx.get_text() for tx in ax.get_legend().get_texts()]
    assert "filaments 0–1" in labels and any("d^{-2}" in lab for lab in labels)
    guide = ax.get_lines()[-1]
    gx, gy = guide.get_xdata(), guide.get_ydata()
    np.testing.assert_allclose(np.exp(np.interp(np.log(d[15, 0]), np.log(gx), np.log(gy))), dv[15, 0], rtol=1e-6)


def test_amplitudes_key_for_line_styles_and_many_filaments(captured, tmp_path):
    """Two filaments: the legend names the line style of each ('filament 0', 'filament 1');
    50 filaments: no 200-line legend, a median line and a band per quantity."""
    t, pos = _falling(F=2)
    chi = modes.mode_amplitudes(pos, N)
    plots.plot_amplitudes(t, chi, tmp_path / "a.png")
    labels = [tx.get_text() for tx in captured[0].axes[0].get_legend().get_texts()]
    assert "filament 0" in labels and "filament 1" in labels
    t, pos = _falling(F=50, T=10)
    chi = modes.mode_amplitudes(pos, N)
    plots.plot_amplitudes(t, chi, tmp_path / "a50.png")
    ax = captured[1].axes[0]
    assert len(ax.get_legend().get_texts()) <= 6
    assert len(ax.get_lines()) <= 8


def test_run_figure_of_50_filaments_has_no_100_entry_legend(captured, tmp_path):
    t, pos = _falling(F=50, T=10)
    figure.plot_run_summary(t, pos, N, str(tmp_path / "shape.png"))
    entries = [len(a.get_legend().get_texts()) for a in captured[0].axes if a.get_legend() is not None]
    assert entries and max(entries) <= figure.MAX_LEGEND
