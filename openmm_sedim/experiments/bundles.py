"""Three (or more) filaments: bundle formation, period and phase shifts (Fig. 7 of the paper).
"""

from __future__ import annotations
from dataclasses import dataclass

import numpy as np

from openmm_sedim.analysis import bundles as bundleobs
from openmm_sedim.analysis import pairs as pairobs
from openmm_sedim.analysis import timeseries as ts
from openmm_sedim.config.params import Config, load_config, preset_path
from openmm_sedim.experiments.trajectory import Trajectory, simulate


# ----------------------------------------------------------------------------- three filaments
@dataclass(frozen=True)
class Bundle:
    """n filaments: bundle detection, period and phase shifts of χ₂,z (the paper's Fig. 7).

    Attributes
    ----------
    time : ndarray (T,) [γ₀b³/κ]
    positions : ndarray (T, F·N, 3) [b]; beads : int
    com : ndarray (T, F, 3) [b]
    chi2z : ndarray (T, F) [b^(3/2)]
    distances : ndarray (T, P), COM distances of the pairs of :func:`observables.pair_indices` [b]
    n_bundles : ndarray (T,) int, components with COM distance < ``threshold``
    threshold : float [b]
    bundled : bool, n_bundles == 1 in every frame of the analysed second half
    period : ndarray (F,), period of χ₂,z over the second half [γ₀b³/κ] (NaN: not periodic)
    phase_shift : ndarray (F,) or None, phase of χ₂,z relative to filament 0 [rad]
    amplitude : ndarray (F,), half peak-to-peak of χ₂,z over the second half [b^(3/2)]
    """

    time: np.ndarray
    positions: np.ndarray
    beads: int
    com: np.ndarray
    chi2z: np.ndarray
    distances: np.ndarray
    n_bundles: np.ndarray
    threshold: float
    bundled: bool
    period: np.ndarray
    phase_shift: np.ndarray | None
    amplitude: np.ndarray

    @property
    def periodic(self) -> bool:
        """All filaments have a χ₂,z period, and the periods agree to 5 %."""
        p = self.period
        return bool(np.all(np.isfinite(p)) and (np.max(p) - np.min(p)) <= 0.05 * np.mean(p))


def analyze_bundle(traj: Trajectory, threshold: float | None = None, start: float = 0.5) -> Bundle:
    """Reduce an n-filament trajectory (uniform frames) to a :class:`Bundle`.

    ``threshold`` [b]: COM distance below which two filaments are bundled (default L);
    ``start``: fraction of the frames skipped before the period analysis.
    """
    N, F = traj.beads, traj.n_filaments
    L = float(N - 1)
    thr = L if threshold is None else float(threshold)
    com = traj.com
    chi2z = traj.chi[:, :, 2, 2]
    pairs = pairobs.pair_indices(F)
    D = pairobs.pairwise_distances(com)
    dist = D[:, pairs[:, 0], pairs[:, 1]]
    _, nb = bundleobs.bundles(com, thr)
    s = int(len(traj.time) * start)
    t2, c2 = traj.time[s:], chi2z[s:]
    per = np.full(F, np.nan)
    ph = None
    if len(t2) >= 8:
        per = np.atleast_1d(ts.period_autocorr(t2, c2))
        if np.all(np.isfinite(per)):
            try:
                ph = ts.phase_shifts(t2, c2, float(np.mean(per)))
            except ValueError:
                ph = None
    amp = 0.5 * (c2.max(axis=0) - c2.min(axis=0)) if len(t2) else np.full(F, np.nan)
    return Bundle(time=traj.time, positions=traj.positions, beads=N, com=com, chi2z=chi2z, distances=dist,
                  n_bundles=nb, threshold=thr, bundled=bool(np.all(nb[s:] == 1)), period=per,
                  phase_shift=ph, amplitude=amp)


def three_filament_bundle(config: Config | None = None, preset: str = "three_filaments", t_end: float | None = None,
                          interval: float | None = None, threshold: float | None = None) -> Bundle:
    """Run the three-filament bundle (default: the ``three_filaments`` preset) and analyse it.

    Parameters
    ----------
    config : Config, optional; default ``load_config(preset_path(preset))``
    t_end, interval : float [γ₀b³/κ], default the config's run.time and run.report_interval
    threshold : float [b], bundle distance (default L)
    """
    cfg = load_config(preset_path(preset)) if config is None else config
    t_end = cfg.run.time if t_end is None else float(t_end)
    interval = cfg.run.report_interval if interval is None else float(interval)
    return analyze_bundle(simulate(cfg, t_end, interval), threshold)
