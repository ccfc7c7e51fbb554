"""Loading a run directory: ``trajectory.h5md`` (H5MD) or ``trajectory.dcd`` + ``topology.pdb``, and its config.

The H5MD file is read by the one reader, :func:`openmm_sedim.io.h5md.read_trajectory`
(committed frames only).  DCD frame times come from the DCD's own title line, else from ``[run]
report_interval`` of the directory's ``config.toml``, else from an OpenMM DCD
header (:func:`openmm_sedim.io.dcd.frame_times`); when none says, ``RunData.time_source`` is
None, ``time`` is the frame index and the analysis computes no velocities or rates.
"""

from __future__ import annotations
import contextlib
import os
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from openmm_sedim.errors import ConfigError
from openmm_sedim.io.dcd import frame_times, read_header
from openmm_sedim.io.h5md import TRAJECTORY_NAME, find_trajectory

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class RunData:
    """A loaded trajectory.

    Attributes
    ----------
    time : ndarray (T,) float64 [γ₀b³/κ]; the frame index when ``time_source`` is None
    positions : ndarray (T, n_beads, 3) float64 [b], filament by filament
    velocities : ndarray (T, n_beads, 3) float64 [κ/(γ₀b²)] or None
    beads_per_filament : int
    n_filaments : int
    source : Path (the file read)
    step : ndarray (T,) int64, integration step of each frame (frame index if unknown)
    time_source : str or None, where the frame times come from; None = unknown
    notes : tuple of str, remarks on the loading (uncommitted frames skipped, ...)
    """

    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    beads_per_filament: int
    n_filaments: int
    source: Path
    step: np.ndarray | None = None
    time_source: str | None = "the H5MD time datasets"
    notes: tuple = ()

    @property
    def times_known(self) -> bool:
        """Whether ``time`` holds real times (else the frame index)."""
        return self.time_source is not None


# ----------------------------------------------------------------------------- loading
def _run_dir(run_dir) -> Path:
    p = Path(run_dir)
    if not p.is_dir():
        raise ConfigError(key="RUN_DIR", message=f"{p} is not a directory")
    return p


def _load_h5(path: Path) -> RunData:
    from openmm_sedim.io.h5md import read_trajectory

    try:
        tr = read_trajectory(str(path))  # also a file left flagged "open for SWMR writing" by a killed run
    except OSError as exc:
        raise ConfigError(key="RUN_DIR", message=f"cannot open {path}: {exc}") from None
    except KeyError:
        raise ConfigError(key="RUN_DIR", message=f"{path} has no /particles/all/position") from None
    except ValueError as exc:
        raise ConfigError(key="RUN_DIR", message=f"{path}: {exc}") from None
    pos = tr.positions
    attrs = tr.parameters
    if "beads_per_filament" in attrs:
        N = int(np.asarray(attrs["beads_per_filament"]).ravel()[0])
    elif tr.filament is not None:
        N = int(np.bincount(tr.filament)[0])
    else:
        raise ConfigError(key="RUN_DIR", message=f"{path}: neither /parameters beads_per_filament nor /particles/all/filament")
    if N < 2 or pos.shape[1] % N:
        raise ConfigError(key="RUN_DIR", message=f"{path}: {pos.shape[1]} beads are not whole filaments of {N}")
    notes: tuple[str, ...] = ()
    if tr.uncommitted:
        notes = (f"{path.name}: {tr.uncommitted} frame(s) written only in part (run killed during a write) are skipped",)
    return RunData(time=tr.time, positions=pos, velocities=tr.velocities, beads_per_filament=N,
                   n_filaments=pos.shape[1] // N, source=path, step=tr.step, notes=notes)


def _read_config(run_dir: Path) -> dict:
    cfg = run_dir / "config.toml"
    if not cfg.is_file():
        return {}
    try:
        with open(cfg, "rb") as fh:
            return tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(key="RUN_DIR", message=f"cannot read {cfg}: {exc}") from None


@contextlib.contextmanager
def _quiet_stdout_fd():
    """Silence file descriptor 1 for a moment: mdtraj's C DCD plugin prints "dcdplugin) ..."
    lines there (through C's buffered stdout), which would end up in ``analyze``'s summary."""
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        sys.stdout.flush()
        saved = os.dup(1)
    except (AttributeError, OSError, ValueError):  # no C library or no fd 1: leave it
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        libc.fflush(None)  # what the C code buffered goes to /dev/null, not to the restored fd
        os.dup2(saved, 1)
        os.close(saved)


def _load_dcd(dcd: Path, pdb: Path, run_dir: Path) -> RunData:
    import mdtraj

    try:
        with _quiet_stdout_fd():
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
    try:
        time, source = frame_times(read_header(str(dcd)), T, None if interval is None else float(interval))
    except (OSError, ValueError, TypeError, struct.error) as exc:
        raise ConfigError(key="RUN_DIR", message=f"cannot read the frame times of {dcd}: {exc}") from None
    notes: tuple[str, ...] = ()
    if time is None:
        time = step.astype(np.float64)
        notes = (f"{dcd.name} does not record its frame times (no openmm_sedim or OpenMM header, no config.toml "
                 "run.report_interval): time is the frame index; velocities, rates and the helix are not computed",)
    return RunData(time=np.asarray(time, dtype=np.float64), positions=pos, velocities=None, beads_per_filament=N,
                   n_filaments=n // N, source=dcd, step=step, time_source=source, notes=notes)


def load_run(run_dir: str | os.PathLike[str]) -> RunData:
    """Load ``RUN_DIR/trajectory.h5md`` (or the legacy ``trajectory.h5``), or ``trajectory.dcd`` + ``topology.pdb``.

    DCD frame times: see the module docstring.  Raises :class:`ConfigError` with
    key ``"RUN_DIR"`` when nothing readable is there.
    """
    d = _run_dir(run_dir)
    h5 = find_trajectory(str(d))
    if h5 is not None:
        return _load_h5(Path(h5))
    dcd, pdb = d / "trajectory.dcd", d / "topology.pdb"
    if dcd.is_file() and pdb.is_file():
        return _load_dcd(dcd, pdb, d)
    raise ConfigError(
        key="RUN_DIR",
        message=f"no trajectory in {d}: expected {TRAJECTORY_NAME}, or trajectory.dcd together with topology.pdb",
    )
