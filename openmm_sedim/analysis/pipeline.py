"""``openmm-sedim analyze RUN_DIR``: load a run, compute observables, write tables and plots.

Reads ``RUN_DIR/trajectory.h5md`` (H5MD, see ARCHITECTURE.md) if present, else
``RUN_DIR/trajectory.dcd`` + ``RUN_DIR/topology.pdb`` (one chain per filament).
Writes, each atomically (temporary name in RUN_DIR, then :func:`os.replace`), the
files of :data:`~openmm_sedim.analysis.writers.ANALYSIS_FILES`:

* ``modes.csv`` — columns ``time, filament, mode, x, y, z``: χₙ (n = 0…6) per frame
  and filament [b^(3/2)];
* ``observables.csv`` — one row per frame, one column per scalar observable
  (``<name>_<filament>``, and the bundle census for ≥ 3 filaments; see :data:`COLUMN_DOC`);
* ``pairs.csv`` (≥ 2 filaments) — long format ``time, i, j, d, dv, asym, theta``, one row
  per frame and pair, for the neighbour pairs (or all pairs with ``all_pairs``);
* ``stationary.csv`` — one row per filament: stationary start, means and 66 % half
  widths, ω, helix;
* ``/observables/<name>/{step,time,value}`` in the H5MD file, replacing those of an
  earlier analysis (the engine's ``com_position``/``com_velocity`` are kept); each
  group is first written under a temporary name and then moved into place;
* PNG plots (:mod:`openmm_sedim.analysis.plots`).

Method choices: stationarity of each filament by
:func:`openmm_sedim.analysis.filament.shape_stationary_start` (the test the B sweep uses
too) over windows of max(5, T/10) frames: every running mean of χ_{2,z}, |χ_{2,⊥}| and
χ_{4,z} within 1 % of the final one plus 1 % of the largest of the three amplitudes
(:data:`openmm_sedim.analysis.timeseries.STATIONARY_RTOL`), and the two halves of the
stationary part agreeing within 2 standard errors (else it starts one window later);
stationary means with 66 % block-averaging intervals (10 blocks, Student t); ω from the
unwrapped phase of χ_{2,⊥} over the stationary part; the helix fit accepted by
:func:`openmm_sedim.analysis.filament.accepted_helix`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from openmm_sedim.analysis import plots as aplots
from openmm_sedim.analysis import bundles as bundleobs
from openmm_sedim.analysis import filament as filobs
from openmm_sedim.analysis import pairs as pairobs
from openmm_sedim.analysis import timeseries as ts
from openmm_sedim.model.modes import mode_amplitudes
from openmm_sedim.analysis.writers import (ANALYSIS_FILES, COLUMN_DOC, N_MODES, _write_columns_csv, _write_h5_observables,
                                           _write_modes_csv, _write_pairs_csv)
from openmm_sedim.io.rundir import RunData, _run_dir, load_run

#: Pair observables are computed for each filament's NEIGHBOURS nearest (first or last
#: frame) unless ``all_pairs``; with up to NEIGHBOURS + 1 filaments that is every pair.
NEIGHBOURS = 2


@dataclass(frozen=True)
class AnalysisResult:
    """Everything :func:`analyze_run` computed.

    Attributes
    ----------
    run : RunData
    chi : ndarray (T, F, 7, 3) mode amplitudes [b^(3/2)]
    com, vcom : ndarray (T, F, 3) [b], [κ/(γ₀b²)]
    columns : dict name -> ndarray (T,), the observables.csv columns (in order): time, the
        per-filament observables ``<name>_<k>``, and for ≥ 3 filaments the bundle census
    stationary_start : list (F) of int or None, first stationary frame per filament
    stationary : list (F) of dict name -> (mean, half_width), 66 % intervals, for
        chi2z, chi2perp_abs, chi4z, drift_speed, vcom_z; computed over the stationary
        part, or over the second half of the run when none was found
    omega, omega_err : ndarray (F,) rotation frequency from χ_{2,⊥} [1/time]
    omega1, omega1_err : ndarray (F,) the same from χ₁
    helix : list (F) of filament.HelixFit or None (:func:`filament.accepted_helix` over the stationary part)
    period : ndarray (F,) or None, period of χ_{2,z} (≥ 2 filaments, uniform frames)
    phase_shift : ndarray (F,) or None [rad], relative to filament 0
    pairs : ndarray (P, 2) int, the analysed pairs (i < j): neighbours
        (:func:`openmm_sedim.analysis.pairs.neighbour_pairs`), or all with ``all_pairs``
    pair_values : dict name -> ndarray (T, P), ``d``, ``dv``, ``asym``, ``theta`` (pairs.csv)
    all_pairs : bool, whether every pair was analysed
    files : tuple of Path, files written
    notes : tuple of str
        Remarks for the user (undefined ω, failed fits, H5MD groups added or not).
    """

    run: RunData
    chi: np.ndarray
    com: np.ndarray
    vcom: np.ndarray | None
    columns: dict
    stationary_start: list
    stationary: list
    omega: np.ndarray
    omega_err: np.ndarray
    omega1: np.ndarray
    omega1_err: np.ndarray
    helix: list[filobs.HelixFit | None]
    period: np.ndarray | None = None
    phase_shift: np.ndarray | None = None
    pairs: np.ndarray | None = None
    pair_values: dict = field(default_factory=dict)
    all_pairs: bool = False
    files: tuple = ()
    notes: tuple = field(default_factory=tuple)


# ----------------------------------------------------------------------------- analysis
def _os_reason(exc: OSError) -> str:
    """One line for an HDF5/OS error, e.g. a file a killed or running writer holds open."""
    text = str(exc)
    if "already open for write" in text or "file locking" in text or "SWMR" in text:
        return "it is still flagged open by its writer: a running or killed run; `openmm-sedim run --resume` clears that"
    return text.splitlines()[0] if text else type(exc).__name__


def _stationary_table(t, starts, stat, omega, omega_err, omega1, omega1_err, helix) -> dict:
    """stationary.csv: one row per filament, the stationary values the summary prints."""
    F = len(starts)
    table = {"filament": np.arange(F, dtype=np.float64),
             "stationary_from": np.array([t[s] if s is not None else np.nan for s in starts])}
    for name in stat[0] if F else ():
        table[name] = np.array([st[name][0] for st in stat])
        table[name + "_hw66"] = np.array([st[name][1] for st in stat])
    table.update(omega=omega, omega_err=omega_err, omega_chi1=omega1, omega_chi1_err=omega1_err)
    for attr in ("radius", "radius_err", "pitch", "pitch_err"):
        table["helix_" + attr] = np.array([getattr(h, attr) if h is not None else np.nan for h in helix])
    return table


def _stationary_summary(series: dict, start: int | None, T: int) -> dict:
    s0 = start if start is not None else T // 2
    out = {}
    for name, x in series.items():
        m, hw, _ = ts.stationary_mean(x, start=s0, n_blocks=10, confidence=0.66)
        out[name] = (float(m), float(hw))
    return out


def analyze_run(run_dir: str | os.PathLike[str], plots: bool = True, all_pairs: bool = False) -> AnalysisResult:
    """Analyse a run directory and write the tables of :data:`ANALYSIS_FILES`, H5MD observables, plots.

    Parameters
    ----------
    run_dir : path-like
    plots : bool
        Write the PNG figures (amplitudes.png, snapshots.png, com_paths.png and, for
        two or more filaments, dv_vs_d.png).
    all_pairs : bool
        Pair observables for every pair instead of the neighbour pairs
        (:data:`NEIGHBOURS` nearest of each filament at the start or the end).

    Returns
    -------
    AnalysisResult
    """
    d = _run_dir(run_dir)
    run = load_run(d)
    N, F = run.beads_per_filament, run.n_filaments
    t, pos = run.time, run.positions
    T = len(t)
    notes: list[str] = []
    L = (N - 1) * 1.0

    notes.extend(run.notes)
    chi = mode_amplitudes(pos, N, N_MODES)
    com = filobs.com_positions(pos, N)
    if run.velocities is not None:
        vcom = filobs.com_velocities_from_beads(run.velocities, N)
    elif T >= 2 and run.times_known:
        vcom = filobs.com_velocities_fd(t, com)
    else:
        vcom = np.full_like(com, np.nan)
        if T < 2:
            notes.append("one frame only: no velocities")
    speed, direction = filobs.horizontal_drift(vcom)
    e_par = filobs.settling_plane_axis(chi[0])
    h_in, _, out = filobs.plane_components(chi, e_par)
    chi2perp_abs = np.hypot(chi[:, :, 2, 0], chi[:, :, 2, 1])
    zext = pairobs.z_extent(pos, N)

    cols: dict[str, np.ndarray] = {"time": t}
    per_fil = {
        "com_x": com[..., 0], "com_y": com[..., 1], "com_z": com[..., 2],
        "vcom_x": vcom[..., 0], "vcom_y": vcom[..., 1], "vcom_z": vcom[..., 2],
        "drift_speed": speed, "drift_dir": direction,
        "chi1z": chi[:, :, 1, 2], "chi2z": chi[:, :, 2, 2], "chi2perp_abs": chi2perp_abs,
        "chi2_in": h_in[:, :, 2], "chi2_out": out[:, :, 2], "chi4z": chi[:, :, 4, 2], "zext": zext,
    }
    for k in range(F):
        for name, arr in per_fil.items():
            cols[f"{name}_{k}"] = arr[:, k]

    pairs = (pairobs.pair_indices(F) if all_pairs else pairobs.neighbour_pairs(com, k=NEIGHBOURS)) if F >= 2 \
        else np.zeros((0, 2), dtype=np.int64)
    pair_vals: dict[str, np.ndarray] = {}
    if F >= 2:
        dist = pairobs.pairwise_distances(com)
        pair_vals["d"] = dist[:, pairs[:, 0], pairs[:, 1]]
        pair_vals["dv"] = np.stack([pairobs.delta_v(com, vcom, i, j) for i, j in pairs], axis=1)
        pair_vals["asym"] = np.stack([pairobs.bending_asymmetry(pos, N, i, j) for i, j in pairs], axis=1)
        pair_vals["theta"] = pairobs.plane_angles(pos, N, pairs)
    bundle_cols = None
    if F >= 3:
        labels, _ = bundleobs.bundles(com, threshold=L)
        bundle_cols = dict(zip(("n_bundles", "n_single", "largest_bundle"), bundleobs.bundle_census(labels)))
        for name, arr in bundle_cols.items():
            cols[name] = arr.astype(np.float64)

    # Stationarity and stationary values per filament.
    starts: list[int | None] = []
    stat = []
    for k in range(F):
        s = filobs.shape_stationary_start(chi[:, k])
        starts.append(s)
        stat.append(_stationary_summary(
            {"chi2z": chi[:, k, 2, 2], "chi2perp_abs": chi2perp_abs[:, k], "chi4z": chi[:, k, 4, 2],
             "drift_speed": speed[:, k], "vcom_z": vcom[:, k, 2]}, s, T))

    omega = np.full(F, np.nan)
    omega_err = np.full(F, np.nan)
    omega1 = np.full(F, np.nan)
    omega1_err = np.full(F, np.nan)
    helix: list[filobs.HelixFit | None] = [None] * F
    for k in range(F):
        start = starts[k]
        s0 = T // 2 if start is None else start
        if T - s0 >= 3 and run.times_known:
            w, se = filobs.rotation_frequency(t, chi[:, k:k + 1], n=2, start=s0)
            omega[k], omega_err[k] = w[0], se[0]
            # A phase of a χ_{2,⊥} at round-off level is meaningless (planar shape).
            if np.median(chi2perp_abs[s0:, k]) <= 1e-8 * max(float(np.max(np.abs(chi[:, k, 1:]))), 1e-300):
                omega[k] = omega_err[k] = np.nan
                notes.append(f"filament {k}: chi2perp is at round-off level, omega undefined (planar shape)")
            w, se = filobs.rotation_frequency(t, chi[:, k:k + 1], n=1, start=s0)
            omega1[k], omega1_err[k] = w[0], se[0]
            helix[k], why = filobs.accepted_helix(t[s0:], com[s0:, k], omega[k])
            if why:
                notes.append(f"helix fit of filament {k} {why}")

    period = phase = None
    if F >= 2 and T >= 16 and run.times_known:
        dt = np.diff(t)
        if np.max(np.abs(dt - dt.mean())) <= 1e-6 * dt.mean():
            half = T // 2
            per = ts.period_autocorr(t[half:], chi[half:, :, 2, 2])
            if np.all(np.isfinite(per)):
                period = per
                try:
                    phase = ts.phase_shifts(t[half:], chi[half:, :, 2, 2], float(np.mean(per)))
                except ValueError as exc:
                    notes.append(f"phase shifts: {exc}")

    out_file = {role: d / name for role, name in ANALYSIS_FILES.items()}
    files: list[Path] = []
    files.append(_write_modes_csv(out_file["modes"], t, chi))
    files.append(_write_columns_csv(out_file["observables"], cols))
    if F >= 2:
        files.append(_write_pairs_csv(out_file["pairs"], t, pairs, pair_vals))
    files.append(_write_columns_csv(out_file["stationary"], _stationary_table(t, starts, stat, omega, omega_err,
                                                                              omega1, omega1_err, helix)))

    if plots:
        files.append(aplots.plot_amplitudes(t, chi, out_file["amplitudes"]))
        files.append(aplots.plot_snapshots(t, pos, N, out_file["snapshots"]))
        files.append(aplots.plot_com_projections(com, out_file["com_paths"]))
        if F >= 2:
            files.append(aplots.plot_dv_vs_d(t, pair_vals["d"], pair_vals["dv"], pairs, out_file["dv_vs_d"]))

    if run.source.suffix in (".h5md", ".h5"):
        groups = {
            "com_position": (com, "b", {}),
            "com_velocity": (vcom, "kappa/(gamma0*b^2)", {}),
            "mode_amplitudes": (chi, "b^(3/2)", {"modes": np.arange(N_MODES), "definition": "chi_n = sum_i w_i r_i phi_n(s_i), docs/conventions.md"}),
        }
        for name, arr in per_fil.items():
            if name.startswith("com_") or name.startswith("vcom_"):
                continue
            groups[name] = (arr, COLUMN_DOC[name][1], {"description": COLUMN_DOC[name][0], "axis1": "filament"})
        for name, arr in pair_vals.items():
            groups[name] = (arr, COLUMN_DOC[name][1], {"description": COLUMN_DOC[name][0], "pairs": pairs})
        for name, arr in (bundle_cols or {}).items():
            groups[name] = (arr, "1", {"description": COLUMN_DOC[name][0]})
        step = run.step if run.step is not None else np.arange(T)
        try:
            added = _write_h5_observables(run.source, step, t, groups)
            if added:
                notes.append(f"wrote /observables/{{{','.join(added)}}} to {run.source.name}")
        except OSError as exc:
            notes.append(f"observables not added to {run.source.name} ({_os_reason(exc)}); "
                         "the tables above hold them")

    return AnalysisResult(
        run=run, chi=chi, com=com, vcom=vcom, columns=cols, stationary_start=starts, stationary=stat,
        omega=omega, omega_err=omega_err, omega1=omega1, omega1_err=omega1_err, helix=helix,
        period=period, phase_shift=phase, pairs=pairs, pair_values=pair_vals, all_pairs=bool(all_pairs),
        files=tuple(files), notes=tuple(notes),
    )
