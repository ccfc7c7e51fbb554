"""``openmm-sedim analyze RUN_DIR``: load a run, compute observables, write tables and plots.

Reads ``RUN_DIR/trajectory.h5`` (H5MD, see ARCHITECTURE.md) if present, else
``RUN_DIR/trajectory.dcd`` + ``RUN_DIR/topology.pdb`` (one chain per filament).
Writes, each atomically (temporary name in RUN_DIR, then :func:`os.replace`):

* ``modes.csv`` — columns ``time, filament, mode, x, y, z``: χₙ (n = 0…6) per frame
  and filament [b^(3/2)];
* ``observables.csv`` — one row per frame, one column per scalar observable
  (``<name>_<filament>`` or ``<name>_<i><j>`` for pairs; see :data:`COLUMN_DOC`);
* ``/observables/<name>/{step,time,value}`` in the H5MD file for the names not
  already there (the engine's ``com_position``/``com_velocity`` are kept); each
  group is first written under a temporary name and then moved into place;
* PNG plots (:mod:`openmm_sedim.analysis_plots`).

Method choices (also in :func:`summary_text`): stationarity by running means
(:func:`observables.stationary_start`) of χ_{2,z}, |χ_{2,⊥}| and χ_{4,z} over
windows of max(5, T/10) frames, every running mean within 1 % of the final one plus
1 % of the largest of the three amplitudes (:data:`STATIONARY_RTOL`; 5 % + 5 % called the
default run's still-growing U stationary at t = 450 of 3000, mean χ₂,z 21.32 vs 21.41); stationary means with 66 % block-averaging intervals (10 blocks,
Student t); ω from the unwrapped phase of χ_{2,⊥} over the stationary part.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import analysis_plots as aplots
from . import observables as obs
from .errors import ConfigError
from .fileio import atomic_path
from .modes import mode_amplitudes

try:  # Python ≥ 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

__all__ = ["RunData", "AnalysisResult", "load_run", "analyze_run", "summary_text", "N_MODES", "COLUMN_DOC"]

#: Relative tolerance of the stationarity test of :func:`analyze_run` (see module docstring).
STATIONARY_RTOL = 0.01

#: Largest relative difference between the helix fit's |ω| and the χ₂,⊥ rotation rate
#: for the fit to be reported.
HELIX_OMEGA_RTOL = 0.2

#: Modes written to modes.csv (n = 0 … N_MODES − 1).
N_MODES = 7

#: Meaning and unit of the observables.csv column stems.
COLUMN_DOC = {
    "time": ("time", "gamma0*b^3/kappa"),
    "com_x": ("COM position x", "b"), "com_y": ("COM position y", "b"), "com_z": ("COM position z", "b"),
    "vcom_x": ("COM velocity x", "kappa/(gamma0*b^2)"), "vcom_y": ("COM velocity y", "kappa/(gamma0*b^2)"),
    "vcom_z": ("COM velocity z", "kappa/(gamma0*b^2)"),
    "drift_speed": ("horizontal COM speed |v_xy|", "kappa/(gamma0*b^2)"),
    "drift_dir": ("direction atan2(v_y, v_x) of the horizontal COM velocity", "rad"),
    "chi1z": ("chi_{1,z}", "b^(3/2)"), "chi2z": ("chi_{2,z}", "b^(3/2)"),
    "chi2perp_abs": ("|chi_{2,perp}| = |chi_{2,x} + i chi_{2,y}|", "b^(3/2)"),
    "chi2_in": ("chi_2 along the horizontal in-plane axis of the settling plane", "b^(3/2)"),
    "chi2_out": ("chi_2 normal to the settling plane", "b^(3/2)"),
    "chi4z": ("chi_{4,z}", "b^(3/2)"),
    "zext": ("z extent A = max z - min z", "b"),
    "d": ("COM distance", "b"),
    "dv": ("v_upper,z - v_lower,z (upper = larger COM z)", "kappa/(gamma0*b^2)"),
    "asym": ("bending asymmetry (A_upper - A_lower)/(L/2)", "1"),
    "theta": ("angle between principal planes", "deg"),
    "n_bundles": ("number of bundles (COMs closer than L, connected components)", "1"),
}


@dataclass(frozen=True)
class RunData:
    """A loaded trajectory.

    Attributes
    ----------
    time : ndarray (T,) float64 [γ₀b³/κ] (frame index if the DCD run has no config.toml)
    positions : ndarray (T, n_beads, 3) float64 [b], filament by filament
    velocities : ndarray (T, n_beads, 3) float64 [κ/(γ₀b²)] or None
    beads_per_filament : int
    n_filaments : int
    source : Path (the file read)
    step : ndarray (T,) int64, integration step of each frame (frame index if unknown)
    """

    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    beads_per_filament: int
    n_filaments: int
    source: Path
    step: np.ndarray | None = None


@dataclass(frozen=True)
class AnalysisResult:
    """Everything :func:`analyze_run` computed.

    Attributes
    ----------
    run : RunData
    chi : ndarray (T, F, 7, 3) mode amplitudes [b^(3/2)]
    com, vcom : ndarray (T, F, 3) [b], [κ/(γ₀b²)]
    columns : dict name -> ndarray (T,), the observables.csv columns (in order)
    stationary_start : list (F) of int or None, first stationary frame per filament
    stationary : list (F) of dict name -> (mean, half_width), 66 % intervals, for
        chi2z, chi2perp_abs, chi4z, drift_speed, vcom_z; computed over the stationary
        part, or over the second half of the run when none was found
    omega, omega_err : ndarray (F,) rotation frequency from χ_{2,⊥} [1/time]
    omega1, omega1_err : ndarray (F,) the same from χ₁
    helix : list (F) of observables.HelixFit or None (fitted when ≥ 0.5 turns)
    period : ndarray (F,) or None, period of χ_{2,z} (≥ 2 filaments, uniform frames)
    phase_shift : ndarray (F,) or None [rad], relative to filament 0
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
    helix: list
    period: np.ndarray | None = None
    phase_shift: np.ndarray | None = None
    files: tuple = ()
    notes: tuple = field(default_factory=tuple)


# ----------------------------------------------------------------------------- loading
def _run_dir(run_dir) -> Path:
    p = Path(run_dir)
    if not p.is_dir():
        raise ConfigError(key="RUN_DIR", message=f"{p} is not a directory")
    return p


def _h5_series_time(grp, T: int):
    """step and time arrays (T,) of an H5MD time-dependent group (explicit or fixed-interval)."""
    step = np.arange(T, dtype=np.int64)
    time = step.astype(np.float64)
    if "step" in grp:
        s = np.asarray(grp["step"][()])
        if s.ndim == 0:
            step = int(grp["step"].attrs.get("offset", 0)) + s * np.arange(T, dtype=np.int64)
        else:
            step = s.astype(np.int64)
    if "time" in grp:
        tt = np.asarray(grp["time"][()], dtype=np.float64)
        if tt.ndim == 0:
            time = float(grp["time"].attrs.get("offset", 0.0)) + tt * np.arange(T)
        else:
            time = tt
    return step, time


def _load_h5(path: Path) -> RunData:
    from .h5md import open_h5md

    try:
        f = open_h5md(str(path))  # also a file left flagged "open for SWMR writing" by a killed run
    except OSError as exc:
        raise ConfigError(key="RUN_DIR", message=f"cannot open {path}: {exc}") from None
    with f:
        try:
            pg = f["particles/all/position"]
        except KeyError:
            raise ConfigError(key="RUN_DIR", message=f"{path} has no /particles/all/position") from None
        pos = np.array(pg["value"][()], dtype=np.float64)
        if pos.ndim != 3 or pos.shape[-1] != 3:
            raise ConfigError(key="RUN_DIR", message=f"{path}: position value has shape {pos.shape}, expected (T, n, 3)")
        step, time = _h5_series_time(pg, pos.shape[0])
        vel = None
        if "particles/all/velocity/value" in f:
            v = np.array(f["particles/all/velocity/value"][()], dtype=np.float64)
            if v.shape == pos.shape:
                vel = v
        attrs = f["parameters"].attrs if "parameters" in f else {}
        N = None
        if "beads_per_filament" in attrs:
            N = int(np.asarray(attrs["beads_per_filament"]).ravel()[0])
        elif "particles/all/filament" in f:
            fil = np.asarray(f["particles/all/filament"][()])
            counts = np.bincount(fil)
            N = int(counts[0])
        else:
            raise ConfigError(key="RUN_DIR", message=f"{path}: neither /parameters beads_per_filament nor /particles/all/filament")
    if N < 2 or pos.shape[1] % N:
        raise ConfigError(key="RUN_DIR", message=f"{path}: {pos.shape[1]} beads are not whole filaments of {N}")
    return RunData(time=time, positions=pos, velocities=vel, beads_per_filament=N,
                   n_filaments=pos.shape[1] // N, source=path, step=step)


def _read_config(run_dir: Path) -> dict:
    cfg = run_dir / "config.toml"
    if not cfg.is_file():
        return {}
    try:
        with open(cfg, "rb") as fh:
            return tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(key="RUN_DIR", message=f"cannot read {cfg}: {exc}") from None


def _load_dcd(dcd: Path, pdb: Path, run_dir: Path) -> RunData:
    import mdtraj

    try:
        traj = mdtraj.load(str(dcd), top=str(pdb))
    except Exception as exc:  # mdtraj raises assorted types for bad files
        raise ConfigError(key="RUN_DIR", message=f"cannot read {dcd} with {pdb}: {exc}") from None
    # mdtraj converts the DCD's Å to nm; the engine labels b as nm, so xyz is in b.
    pos = np.asarray(traj.xyz, dtype=np.float64)
    cfg = _read_config(run_dir)
    sizes = [c.n_atoms for c in traj.topology.chains]
    n = pos.shape[1]
    if len(sizes) > 1 and len(set(sizes)) == 1:
        N = sizes[0]
    else:
        N = cfg.get("model", {}).get("beads", sizes[0] if len(set(sizes)) == 1 else None)
        if N is None or n % int(N):
            raise ConfigError(key="RUN_DIR", message=f"{pdb}: chains of unequal size {sizes}; cannot tell the filaments apart")
        N = int(N)
    T = pos.shape[0]
    step = np.arange(T, dtype=np.int64)
    interval = cfg.get("run", {}).get("report_interval")
    time = step * float(interval) if interval is not None else step.astype(np.float64)
    return RunData(time=time, positions=pos, velocities=None, beads_per_filament=N,
                   n_filaments=n // N, source=dcd, step=step)


def load_run(run_dir) -> RunData:
    """Load ``RUN_DIR/trajectory.h5``, or ``trajectory.dcd`` + ``topology.pdb``.

    DCD frame times are frame · ``[run] report_interval`` of ``RUN_DIR/config.toml``
    when that exists, else the frame index.  Raises :class:`ConfigError` with
    key ``"RUN_DIR"`` when nothing readable is there.
    """
    d = _run_dir(run_dir)
    h5 = d / "trajectory.h5"
    if h5.is_file():
        return _load_h5(h5)
    dcd, pdb = d / "trajectory.dcd", d / "topology.pdb"
    if dcd.is_file() and pdb.is_file():
        return _load_dcd(dcd, pdb, d)
    raise ConfigError(
        key="RUN_DIR",
        message=f"no trajectory in {d}: expected trajectory.h5, or trajectory.dcd together with topology.pdb",
    )


# ----------------------------------------------------------------------------- writing
def _atomic_text(path: Path, write) -> Path:
    """Write a text file through :func:`openmm_sedim.fileio.atomic_path`; ``write(fh)`` fills it."""
    with atomic_path(str(path)) as tmp:
        with open(tmp, "w", newline="") as fh:
            write(fh)
    return path


def _write_modes_csv(path: Path, time: np.ndarray, chi: np.ndarray) -> Path:
    T, F, M, _ = chi.shape
    tt = np.repeat(time, F * M)
    ff = np.tile(np.repeat(np.arange(F), M), T)
    mm = np.tile(np.arange(M), T * F)
    xyz = chi.reshape(T * F * M, 3)
    table = np.column_stack([tt, ff, mm, xyz])

    def write(fh):
        np.savetxt(fh, table, delimiter=",", header="time,filament,mode,x,y,z", comments="",
                   fmt=["%.17g", "%d", "%d", "%.17g", "%.17g", "%.17g"])

    return _atomic_text(path, write)


def _write_columns_csv(path: Path, columns: dict) -> Path:
    names = list(columns)
    table = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in names])

    def write(fh):
        np.savetxt(fh, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

    return _atomic_text(path, write)


def _write_h5_observables(path: Path, step, time, groups: dict) -> list[str]:
    """Add /observables/<name> groups not already present; returns the names written."""
    import h5py

    written = []
    with h5py.File(path, "r+") as f:
        og = f.require_group("observables")
        for stale in [k for k in og if k.startswith(".tmp_")]:
            del og[stale]
        for name, (value, unit, attrs) in groups.items():
            if name in og:
                continue
            tmp = f".tmp_{name}"
            g = og.create_group(tmp)
            g.create_dataset("step", data=np.asarray(step, dtype=np.int64))
            ds = g.create_dataset("time", data=np.asarray(time, dtype=np.float64))
            ds.attrs["unit"] = "gamma0*b^3/kappa"
            v = g.create_dataset("value", data=np.asarray(value))
            v.attrs["unit"] = unit
            for k, a in attrs.items():
                v.attrs[k] = a
            og.move(tmp, name)
            written.append(name)
    return written


# ----------------------------------------------------------------------------- analysis
def _stationary_summary(series: dict, start: int | None, T: int) -> dict:
    s0 = start if start is not None else T // 2
    out = {}
    for name, x in series.items():
        m, hw, _ = obs.stationary_mean(x, start=s0, n_blocks=10, confidence=0.66)
        out[name] = (float(m), float(hw))
    return out


def analyze_run(run_dir, plots: bool = True) -> AnalysisResult:
    """Analyse a run directory and write modes.csv, observables.csv, H5MD observables, plots.

    Parameters
    ----------
    run_dir : path-like
    plots : bool
        Write the PNG figures (amplitudes.png, snapshots.png, com_paths.png and, for
        two or more filaments, dv_vs_d.png).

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

    chi = mode_amplitudes(pos, N, N_MODES)
    com = obs.com_positions(pos, N)
    if run.velocities is not None:
        vcom = obs.com_velocities_from_beads(run.velocities, N)
    elif T >= 2:
        vcom = obs.com_velocities_fd(t, com)
    else:
        vcom = np.full_like(com, np.nan)
        notes.append("one frame only: no velocities")
    speed, direction = obs.horizontal_drift(vcom)
    e_par = obs.settling_plane_axis(chi[0])
    h_in, _, out = obs.plane_components(chi, e_par)
    chi2perp_abs = np.hypot(chi[:, :, 2, 0], chi[:, :, 2, 1])
    zext = obs.z_extent(pos, N)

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

    pairs = obs.pair_indices(F)
    pair_vals: dict[str, np.ndarray] = {}
    if F >= 2:
        dist = obs.pairwise_distances(com)
        pair_vals["d"] = dist[:, pairs[:, 0], pairs[:, 1]]
        pair_vals["dv"] = np.stack([obs.upper_minus_lower_vz(com, vcom, i, j) for i, j in pairs], axis=1)
        pair_vals["asym"] = np.stack([obs.bending_asymmetry(pos, N, i, j) for i, j in pairs], axis=1)
        pair_vals["theta"] = np.stack([obs.plane_angle(pos, N, i, j) for i, j in pairs], axis=1)
        for p, (i, j) in enumerate(pairs):
            for name, arr in pair_vals.items():
                cols[f"{name}_{i}{j}" if F <= 10 else f"{name}_{i}_{j}"] = arr[:, p]
    n_bundles = None
    if F >= 3:
        _, n_bundles = obs.bundles(com, threshold=L)
        cols["n_bundles"] = n_bundles.astype(np.float64)

    # Stationarity and stationary values per filament.
    window = max(5, T // 10)
    starts, stat = [], []
    for k in range(F):
        amps = np.stack([chi[:, k, 2, 2], chi2perp_abs[:, k], chi[:, k, 4, 2]], axis=1)
        scale = float(np.max(np.abs(amps))) if amps.size else 0.0
        s = obs.stationary_start(amps, window=window, rtol=STATIONARY_RTOL, atol=STATIONARY_RTOL * scale + 1e-12) if T >= 2 * window else None
        starts.append(s)
        stat.append(_stationary_summary(
            {"chi2z": chi[:, k, 2, 2], "chi2perp_abs": chi2perp_abs[:, k], "chi4z": chi[:, k, 4, 2],
             "drift_speed": speed[:, k], "vcom_z": vcom[:, k, 2]}, s, T))

    omega = np.full(F, np.nan)
    omega_err = np.full(F, np.nan)
    omega1 = np.full(F, np.nan)
    omega1_err = np.full(F, np.nan)
    helix: list = [None] * F
    for k in range(F):
        s0 = starts[k] if starts[k] is not None else T // 2
        if T - s0 >= 3:
            w, se = obs.rotation_frequency(t, chi[:, k:k + 1], n=2, start=s0)
            omega[k], omega_err[k] = w[0], se[0]
            # A phase of a χ_{2,⊥} at round-off level is meaningless (planar shape).
            if np.median(chi2perp_abs[s0:, k]) <= 1e-8 * max(float(np.max(np.abs(chi[:, k, 1:]))), 1e-300):
                omega[k] = omega_err[k] = np.nan
                notes.append(f"filament {k}: chi2perp is at round-off level, omega undefined (planar shape)")
            w, se = obs.rotation_frequency(t, chi[:, k:k + 1], n=1, start=s0)
            omega1[k], omega1_err[k] = w[0], se[0]
            if np.isfinite(omega[k]) and abs(omega[k]) * (t[-1] - t[s0]) >= math.pi and T - s0 >= 6:
                try:
                    fit = obs.fit_helix(t[s0:], com[s0:, k])
                except (ConfigError, np.linalg.LinAlgError, ValueError) as exc:
                    notes.append(f"helix fit of filament {k} failed: {exc}")
                else:
                    # the COM circles at the shape's rotation rate: a fit whose ω disagrees
                    # with the χ₂,⊥ phase has found a wrong minimum (seen for irregular paths)
                    if abs(abs(fit.omega) - abs(omega[k])) <= HELIX_OMEGA_RTOL * abs(omega[k]):
                        helix[k] = fit
                    else:
                        notes.append(f"helix fit of filament {k} rejected: its omega {fit.omega:.3g} disagrees with "
                                     f"the chi2perp rotation {omega[k]:.3g} (path not a clean helix)")

    period = phase = None
    if F >= 2 and T >= 16:
        dt = np.diff(t)
        if np.max(np.abs(dt - dt.mean())) <= 1e-6 * dt.mean():
            half = T // 2
            per = obs.period_autocorr(t[half:], chi[half:, :, 2, 2])
            if np.all(np.isfinite(per)):
                period = per
                try:
                    phase = obs.phase_shifts(t[half:], chi[half:, :, 2, 2], float(np.mean(per)))
                except ConfigError as exc:
                    notes.append(f"phase shifts: {exc}")

    files: list[Path] = []
    files.append(_write_modes_csv(d / "modes.csv", t, chi))
    files.append(_write_columns_csv(d / "observables.csv", cols))

    if plots:
        files.append(aplots.plot_amplitudes(t, chi, d / "amplitudes.png"))
        files.append(aplots.plot_snapshots(t, pos, N, d / "snapshots.png"))
        files.append(aplots.plot_com_projections(com, d / "com_paths.png"))
        if F >= 2:
            files.append(aplots.plot_dv_vs_d(pair_vals["d"][:, 0], pair_vals["dv"][:, 0], d / "dv_vs_d.png"))

    if run.source.suffix == ".h5":
        groups = {
            "com_position": (com, "b", {}),
            "com_velocity": (vcom, "kappa/(gamma0*b^2)", {}),
            "mode_amplitudes": (chi, "b^(3/2)", {"modes": np.arange(N_MODES), "definition": "chi_n = sum_i w_i r_i phi_n(s_i), CONVENTIONS.md"}),
        }
        for name, arr in per_fil.items():
            if name.startswith("com_") or name.startswith("vcom_"):
                continue
            groups[name] = (arr, COLUMN_DOC[name][1], {"description": COLUMN_DOC[name][0], "axis1": "filament"})
        for name, arr in pair_vals.items():
            groups[name] = (arr, COLUMN_DOC[name][1], {"description": COLUMN_DOC[name][0], "pairs": pairs})
        if n_bundles is not None:
            groups["n_bundles"] = (n_bundles, "1", {"description": COLUMN_DOC["n_bundles"][0]})
        step = run.step if run.step is not None else np.arange(T)
        try:
            added = _write_h5_observables(run.source, step, t, groups)
            if added:
                notes.append(f"added /observables/{{{','.join(added)}}} to {run.source.name}")
        except OSError as exc:
            msg = f"could not add observables to {run.source}: {exc}"
            warnings.warn(msg, stacklevel=2)
            notes.append(msg)

    return AnalysisResult(
        run=run, chi=chi, com=com, vcom=vcom, columns=cols, stationary_start=starts, stationary=stat,
        omega=omega, omega_err=omega_err, omega1=omega1, omega1_err=omega1_err, helix=helix,
        period=period, phase_shift=phase, files=tuple(files), notes=tuple(notes),
    )


def _pm(m: float, hw: float) -> str:
    return f"{m:.4g} ± {hw:.2g}" if np.isfinite(hw) else f"{m:.4g}"


def summary_text(result: AnalysisResult) -> str:
    """Short human-readable summary of :func:`analyze_run`'s result."""
    r = result.run
    t = r.time
    lines = [
        f"{r.source}: {len(t)} frames, t = {t[0]:.4g} … {t[-1]:.4g}, "
        f"{r.n_filaments} filament(s) of {r.beads_per_filament} beads",
        "stationary values: mean ± 66 % interval (block averaging, 10 blocks)",
    ]
    for k in range(r.n_filaments):
        s = result.stationary_start[k]
        head = f"filament {k}: " + (f"stationary from t = {t[s]:.4g}" if s is not None
                                     else "not stationary (values over the second half)")
        st = result.stationary[k]
        lines.append(head)
        lines.append(f"  chi2z = {_pm(*st['chi2z'])}   |chi2perp| = {_pm(*st['chi2perp_abs'])}   chi4z = {_pm(*st['chi4z'])}")
        lines.append(f"  omega (chi2perp phase) = {result.omega[k]:.4g} ± {result.omega_err[k]:.2g}"
                     f"   omega (chi1) = {result.omega1[k]:.4g} ± {result.omega1_err[k]:.2g}")
        lines.append(f"  drift |v_xy| = {_pm(*st['drift_speed'])}   v_z = {_pm(*st['vcom_z'])}")
        h = result.helix[k]
        if h is not None:
            lines.append(f"  helix: R = {h.radius:.4g} ± {h.radius_err:.2g}, pitch = {h.pitch:.4g} ± {h.pitch_err:.2g}, "
                         f"alpha = atan(pitch/2piR) = {math.degrees(h.alpha):.3g}° ± {math.degrees(h.alpha_err):.2g}°, "
                         f"omega = {h.omega:.4g}, {h.turns:.2g} turns")
    if r.n_filaments >= 2:
        cols = result.columns
        for name in [c for c in cols if c.startswith("d_")]:
            tag = name[2:]
            dcol = cols[name]
            lines.append(f"pair {tag}: d = {np.nanmin(dcol):.4g} … {np.nanmax(dcol):.4g} (start {dcol[0]:.4g}, end {dcol[-1]:.4g}); "
                         f"dv at end = {cols['dv_' + tag][-1]:.4g}; asym at end = {cols['asym_' + tag][-1]:.3g}; "
                         f"theta at end = {cols['theta_' + tag][-1]:.3g}°")
        if result.period is not None:
            ps = "" if result.phase_shift is None else ", phase shifts " + ", ".join(f"{p:.3g}" for p in result.phase_shift) + " rad"
            lines.append("chi2z periodic: period " + ", ".join(f"{p:.4g}" for p in result.period) + ps)
        if "n_bundles" in cols:
            lines.append(f"bundles (COM distance < L): {int(cols['n_bundles'][0])} at start, {int(cols['n_bundles'][-1])} at end")
    for w in result.notes:
        lines.append(f"note: {w}")
    lines.append("wrote: " + ", ".join(p.name for p in result.files))
    return "\n".join(lines)
