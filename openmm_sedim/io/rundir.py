"""Loading a run directory: ``trajectory.h5`` (H5MD) or ``trajectory.dcd`` + ``topology.pdb``, and its config.
"""

from __future__ import annotations
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from openmm_sedim.errors import ConfigError

try:  # Python ≥ 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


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
    from openmm_sedim.io.h5md import open_h5md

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
