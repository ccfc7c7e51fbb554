"""H5MD 1.1 output (h5py), written crash-safely in SWMR mode, and the one reader.

Layout (see ARCHITECTURE.md)::

    /h5md                         version = [1, 1]; /h5md/creator, /h5md/author name, version
    /particles/all/box            dimension = 3, boundary = ["none", "none", "none"]
    /particles/all/position/{step,time,value}   (frames, n_beads, 3) float64 [b]
    /particles/all/velocity/{step,time,value}   deterministic H·F, float64
    /particles/all/filament       (n_beads,) int32
    /parameters                   config_toml, system_xml, beads_per_filament, ...
    /observables/com_position/{step,time,value} (frames, n_filaments, 3)
    /observables/com_velocity/{step,time,value} (frames, n_filaments, 3)

Units: every dataset with a dimension carries ``reduced_unit`` (``b``,
``gamma0*b^3/kappa``, …) and, where the H5MD unit grammar can write it, ``unit``
with the OpenMM label of that reduced unit (:data:`openmm_sedim.units.H5MD_LABEL`:
b → ``nm``, γ₀b³/κ → ``ps``, κ/(γ₀b²) → ``nm ps-1``).  The numbers are never
converted: MDAnalysis, which converts nm to Å, shows one bond as 10 Å and one time
unit as 1 ps, the same labelling as the DCD.

The file is opened with ``libver="latest"`` and switched to SWMR mode once the
layout exists.  Every frame is written in two flushed stages: first the values of
every series, then the clocks (``step``, ``time``).  A frame is **committed**
when every engine series (:data:`ENGINE_SERIES`) holds it in all of its
datasets: :func:`committed_frames`, used by :func:`read_trajectory` (hence
``analyze``) and by :meth:`H5MDWriter.reopen` (``--resume``).  A kill between
the two stages leaves the values longer than the clocks (by the frames of one
buffered write); those frames are not committed and readers skip them.  MDAnalysis
counts ``len(position/value)``, so its ``len(u.trajectory)`` includes them, but
iterating stops cleanly after the last committed frame (it reads ``step`` first);
``--resume`` cuts them.  (Writing the clocks first would make MDAnalysis's count
right but its iteration fail past the end.)

After ``kill -9`` the superblock still says "open for SWMR writing", and HDF5
refuses a plain ``h5py.File(path, "r")``.  Open it with ``swmr=True``
(:func:`open_h5md` does, and its result can be handed to MDAnalysis or pyh5md),
or clear the flags with :func:`clear_write_flags` (``openmm-sedim run --resume``
does that).
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

import h5py
import numpy as np

from openmm_sedim import units as U
from openmm_sedim._version import package_version

#: File name of the H5MD trajectory in a run directory (the extension MDAnalysis
#: recognises: ``MDAnalysis.Universe("topology.pdb", "trajectory.h5md")``).
TRAJECTORY_NAME = "trajectory.h5md"
#: Names earlier versions used; still read, and continued by ``--resume``.
LEGACY_NAMES = ("trajectory.h5",)

#: The time series the engine writes frame by frame; a frame is committed when
#: all of them hold it (:func:`committed_frames`).
ENGINE_SERIES = ("particles/all/position", "particles/all/velocity",
                 "observables/com_position", "observables/com_velocity")

CONVENTIONS = (
    "reduced units b = kappa = gamma0 = 1 (OpenMM labels: nm, kJ/mol, ps); "
    "B = N f L^2/kappa with L = (N-1) b; mobility rpy or oseen (paper eq. 6) with bead radius a = hydrodynamics.radius "
    "(default b/2, self mobility 1/(6 pi eta a) at fixed eta), or free; bending model.bending_form (harmonic = paper eq. 2, or cosine); "
    "see docs/conventions.md in the openmm_sedim source (repository or sdist)"
)


def set_unit(ds: h5py.Dataset, reduced_unit: str) -> None:
    """Attach ``reduced_unit`` and, where it has one, its H5MD ``unit`` label (see the module docstring)."""
    ds.attrs["reduced_unit"] = reduced_unit
    label = U.H5MD_LABEL.get(reduced_unit)
    if label is not None:
        ds.attrs["unit"] = label


def _create_box(particles: h5py.Group) -> None:
    """The ``box`` group H5MD 1.1 (and MDAnalysis) requires: three open (non-periodic) dimensions."""
    box = particles.create_group("box")
    box.attrs["dimension"] = np.int32(3)
    box.attrs["boundary"] = ["none", "none", "none"]


#: Target size of one HDF5 chunk of a time series [bytes]: frames are grouped along time up to it
#: (HDF5's advice: 10 KiB – 1 MiB).  One chunk per frame, as before, cost a chunk write and an index
#: update per frame and dataset: the final flush of 334 frames of one 31-bead filament took ~8 ms,
#: more than the run's 151 integrator steps (``python scripts/bench_step.py``, CLI vs bare).
CHUNK_BYTES = 64 * 1024
#: At most this many frames per chunk (a reader of one frame reads its whole chunk).
CHUNK_MAX_FRAMES = 256


def chunk_frames(shape_tail: tuple) -> int:
    """Frames per chunk of a float64 time series whose frames have the shape ``shape_tail``: as many as
    fit in :data:`CHUNK_BYTES`, 1 to :data:`CHUNK_MAX_FRAMES` (1 from ~2700 beads on)."""
    frame = 8 * int(np.prod(shape_tail))
    return int(min(CHUNK_MAX_FRAMES, max(1, CHUNK_BYTES // max(frame, 1))))


def _time_series(group: h5py.Group, name: str, shape_tail: tuple, unit: str, link_from: h5py.Group | None = None):
    g = group.create_group(name)
    if link_from is None:
        g.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
        t = g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
        set_unit(t, U.UNIT_TIME)
    else:
        g["step"] = link_from["step"]
        g["time"] = link_from["time"]
    v = g.create_dataset(
        "value", shape=(0,) + shape_tail, maxshape=(None,) + shape_tail, dtype=np.float64,
        chunks=(chunk_frames(shape_tail),) + shape_tail,
    )
    set_unit(v, unit)
    return g


class H5MDWriter:
    """Append-only H5MD trajectory writer.

    Parameters
    ----------
    path : str
    n_beads, n_filaments, beads : int
    filament_index : ndarray (n_beads,)
    parameters : dict
        Attributes of ``/parameters`` (strings and numbers).
    """

    def __init__(self, path: str, n_beads: int, n_filaments: int, filament_index, parameters: dict):
        self.path = path
        f = h5py.File(path, "w", libver="latest")
        self.file = f
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], dtype=np.int32)
        c = h.create_group("creator")
        c.attrs["name"] = "openmm_sedim"
        c.attrs["version"] = package_version()
        a = h.create_group("author")
        a.attrs["name"] = "openmm_sedim user"
        parts = f.create_group("particles/all")
        _create_box(parts)
        pos = _time_series(parts, "position", (n_beads, 3), U.UNIT_LENGTH)
        vel = _time_series(parts, "velocity", (n_beads, 3), U.UNIT_VELOCITY, link_from=pos)
        fi = parts.create_dataset("filament", data=np.asarray(filament_index, dtype=np.int32))
        fi.attrs["description"] = "filament index of each bead (0-based)"
        par = f.create_group("parameters")
        par.attrs["conventions"] = CONVENTIONS
        for k, v in parameters.items():
            par.attrs[k] = v
        obs = f.create_group("observables")
        cp = _time_series(obs, "com_position", (n_filaments, 3), U.UNIT_LENGTH)
        cv = _time_series(obs, "com_velocity", (n_filaments, 3), U.UNIT_VELOCITY, link_from=cp)
        self._series = {"position": pos, "velocity": vel, "com_position": cp, "com_velocity": cv}
        self._clocks = [pos, cp]
        f.swmr_mode = True
        self.n_frames = 0

    def append(self, step: int, time: float, positions, velocities, com_positions, com_velocities) -> None:
        """Write one frame: every value, flush, then the clocks, flush (see the module docstring)."""
        self.append_frames([(step, time, positions, velocities, com_positions, com_velocities)])

    def append_frames(self, frames) -> None:
        """Write frames (step, time, positions, velocities, com_positions, com_velocities) in
        the two flushed stages of one frame: all values, flush, then all clocks, flush."""
        if not frames:
            return
        n, k = self.n_frames, len(frames)
        for col, name in enumerate(("position", "velocity", "com_position", "com_velocity"), start=2):
            ds = self._series[name]["value"]
            ds.resize((n + k,) + ds.shape[1:])
            ds[n:n + k] = np.stack([np.asarray(fr[col], dtype=np.float64) for fr in frames])
        self.file.flush()  # the values are in the file before any clock counts them
        for g in self._clocks:
            for col, name in ((0, "step"), (1, "time")):
                ds = g[name]
                ds.resize((n + k,))
                ds[n:n + k] = [fr[col] for fr in frames]
        self.n_frames = n + k
        self.file.flush()

    @classmethod
    def reopen(cls, path: str, n_frames: int, parameters: dict | None = None) -> "H5MDWriter":
        """Reopen an existing file for appending, keeping only its first ``n_frames`` frames.

        Used on resume: frames written after the checkpoint are dropped, so every
        frame ends up in the file exactly once.  ``parameters`` updates /parameters.
        Observables that ``analyze`` added (every /observables group but the
        engine's) describe the old frames and are removed.
        """
        clear_write_flags(path)
        self = cls.__new__(cls)
        self.path = path
        f = h5py.File(path, "a", libver="latest")
        self.file = f
        try:
            pos = f["particles/all/position"]
            cp = f["observables/com_position"]
            self._series = {
                "position": pos,
                "velocity": f["particles/all/velocity"],
                "com_position": cp,
                "com_velocity": f["observables/com_velocity"],
            }
            self._clocks = [pos, cp]
            have = committed_frames(f)
        except KeyError as exc:
            f.close()
            raise ValueError(f"{path} is not an openmm_sedim H5MD trajectory ({exc})") from None
        if have < n_frames:
            f.close()
            raise ValueError(f"{path} holds {have} complete frames, fewer than the checkpoint's {n_frames}")
        for g in self._clocks:
            for name in ("step", "time"):
                g[name].resize((n_frames,))
        for g in self._series.values():
            ds = g["value"]
            ds.resize((n_frames,) + ds.shape[1:])
        for name in [k for k in f["observables"] if f"observables/{k}" not in ENGINE_SERIES]:
            del f["observables"][name]
        _upgrade_units(f)
        for k, v in (parameters or {}).items():
            f["parameters"].attrs[k] = v
        f.flush()
        f.swmr_mode = True
        self.n_frames = n_frames
        return self

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _upgrade_units(f: h5py.File) -> None:
    """Give a file of an earlier version the box and unit attributes of this one (on resume)."""
    if "box" not in f["particles/all"]:
        _create_box(f["particles/all"])
    for path in ENGINE_SERIES:
        for name in ("time", "value"):
            ds = f[path][name]
            unit = ds.attrs.get("unit")
            if "reduced_unit" not in ds.attrs and isinstance(unit, str) and unit in U.H5MD_LABEL:
                set_unit(ds, unit)


def open_h5md(path: str) -> h5py.File:
    """Open an H5MD file for reading, also one left "open for writing" by a killed run.

    The result can be given to MDAnalysis (``Universe(top, open_h5md(path), format="H5MD")``).
    """
    try:
        return h5py.File(path, "r")
    except OSError:
        return h5py.File(path, "r", swmr=True)


def _series_length(g: h5py.Group) -> int:
    """Frames of one time series: the shortest of its explicit step/time and its value."""
    n = len(g["value"])
    for name in ("step", "time"):
        if name in g and g[name].ndim == 1:  # a scalar step/time is a fixed interval (H5MD "linear")
            n = min(n, len(g[name]))
    return n


def committed_frames(f: h5py.File) -> int:
    """Number of committed frames: the shortest engine series (:data:`ENGINE_SERIES`) present.

    Raises KeyError when the file has no ``/particles/all/position``.
    """
    n = _series_length(f["particles/all/position"])
    for path in ENGINE_SERIES[1:]:
        if path in f and isinstance(f[path], h5py.Group) and "value" in f[path]:
            n = min(n, _series_length(f[path]))
    return n


@dataclass(frozen=True)
class H5MDTrajectory:
    """The committed frames of an H5MD file (see :func:`read_trajectory`).

    Attributes
    ----------
    step : ndarray (T,) int64
    time : ndarray (T,) float64 [γ₀b³/κ]
    positions : ndarray (T, n_beads, 3) float64 [b]
    velocities : ndarray (T, n_beads, 3) float64 [κ/(γ₀b²)] or None (absent or another shape)
    filament : ndarray (n_beads,) int or None, ``/particles/all/filament``
    parameters : dict, the attributes of ``/parameters`` (empty if absent)
    uncommitted : int, frames present in some dataset but not committed (a killed write)
    """

    step: np.ndarray
    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    filament: np.ndarray | None
    parameters: dict
    uncommitted: int = 0


def _clock(g: h5py.Group, name: str, T: int, dtype) -> np.ndarray:
    """Explicit (1-D) or fixed-interval (scalar with ``offset``) step/time of a series, (T,)."""
    if name not in g:
        return np.arange(T).astype(dtype)
    ds = g[name]
    if ds.ndim == 0:
        return (ds.attrs.get("offset", 0) + ds[()] * np.arange(T)).astype(dtype)
    return np.asarray(ds[:T], dtype=dtype)


def read_trajectory(path: str, velocities: bool = True) -> H5MDTrajectory:
    """Read the committed frames (:func:`committed_frames`) of an H5MD trajectory.

    The one reader of trajectory files: ``analyze`` (:mod:`openmm_sedim.io.rundir`),
    the run summary figure and the tests use it.  Also reads a file a killed run
    left open.  Raises OSError (cannot open), KeyError (no /particles/all/position)
    or ValueError (position is not (T, n, 3)).
    """
    with open_h5md(path) as f:
        g = f["particles/all/position"]
        if g["value"].ndim != 3 or g["value"].shape[-1] != 3:
            raise ValueError(f"position value has shape {g['value'].shape}, expected (T, n, 3)")
        T = committed_frames(f)
        longest = max(len(f[p]["value"]) for p in ENGINE_SERIES if p in f and "value" in f[p])
        pos = np.asarray(g["value"][:T], dtype=np.float64)
        vel = None
        if velocities and "particles/all/velocity/value" in f:
            v = f["particles/all/velocity/value"]
            if v.shape[1:] == pos.shape[1:]:
                vel = np.asarray(v[:T], dtype=np.float64)
        fil = np.asarray(f["particles/all/filament"][()]) if "particles/all/filament" in f else None
        attrs = dict(f["parameters"].attrs) if "parameters" in f else {}
        return H5MDTrajectory(step=_clock(g, "step", T, np.int64), time=_clock(g, "time", T, np.float64),
                              positions=pos, velocities=vel, filament=fil, parameters=attrs,
                              uncommitted=longest - T)


def read_positions(path: str):
    """(time (frames,), positions (frames, n_beads, 3)) of the committed frames of an H5MD file."""
    tr = read_trajectory(path, velocities=False)
    return tr.time, tr.positions


def find_trajectory(run_dir: str) -> str | None:
    """Path of the H5MD trajectory in ``run_dir`` (:data:`TRAJECTORY_NAME`, else a legacy name), or None."""
    for name in (TRAJECTORY_NAME,) + LEGACY_NAMES:
        p = os.path.join(run_dir, name)
        if os.path.isfile(p):
            return p
    return None


# ---------------------------------------------------------------------- h5clear -s
def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``: the checksum HDF5 puts on its metadata."""
    M = 0xFFFFFFFF
    n = len(data)
    a = b = c = (0xDEADBEEF + n + initval) & M
    i = 0
    while n > 12:
        a = (a + struct.unpack_from("<I", data, i)[0]) & M
        b = (b + struct.unpack_from("<I", data, i + 4)[0]) & M
        c = (c + struct.unpack_from("<I", data, i + 8)[0]) & M
        a = (a - c) & M; a ^= _rot(c, 4); c = (c + b) & M  # noqa: E702
        b = (b - a) & M; b ^= _rot(a, 6); a = (a + c) & M  # noqa: E702
        c = (c - b) & M; c ^= _rot(b, 8); b = (b + a) & M  # noqa: E702
        a = (a - c) & M; a ^= _rot(c, 16); c = (c + b) & M  # noqa: E702
        b = (b - a) & M; b ^= _rot(a, 19); a = (a + c) & M  # noqa: E702
        c = (c - b) & M; c ^= _rot(b, 4); b = (b + a) & M  # noqa: E702
        i += 12
        n -= 12
    if n == 0:
        return c
    tail = bytes(data[i:i + n]) + bytes(12 - n)
    a = (a + struct.unpack_from("<I", tail, 0)[0]) & M
    b = (b + struct.unpack_from("<I", tail, 4)[0]) & M
    c = (c + struct.unpack_from("<I", tail, 8)[0]) & M
    c ^= b; c = (c - _rot(b, 14)) & M  # noqa: E702
    a ^= c; a = (a - _rot(c, 11)) & M  # noqa: E702
    b ^= a; b = (b - _rot(a, 25)) & M  # noqa: E702
    c ^= b; c = (c - _rot(b, 16)) & M  # noqa: E702
    a ^= c; a = (a - _rot(c, 4)) & M  # noqa: E702
    b ^= a; b = (b - _rot(a, 14)) & M  # noqa: E702
    c ^= b; c = (c - _rot(b, 24)) & M  # noqa: E702
    return c


_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def clear_write_flags(path: str) -> bool:
    """Clear the "open for (SWMR) writing" flags a killed writer leaves (``h5clear -s``).

    Only for a file no process is writing.  Touches the superblock (version ≥ 2,
    at offset 0) and nothing else; returns True when a flag was cleared.
    """
    with open(path, "r+b") as fh:
        head = bytearray(fh.read(64))
        if head[:8] != _SIGNATURE or head[8] < 2 or head[11] == 0:
            return False
        n = 12 + 4 * head[9]  # signature..flags, then 4 addresses of size_of_offsets
        if struct.unpack_from("<I", head, n)[0] != lookup3(bytes(head[:n])):
            raise ValueError(f"{path}: superblock checksum mismatch; not clearing flags")
        head[11] = 0
        struct.pack_into("<I", head, n, lookup3(bytes(head[:n])))
        fh.seek(0)
        fh.write(head[: n + 4])
        fh.flush()
        os.fsync(fh.fileno())
    return True
