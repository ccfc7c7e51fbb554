"""H5MD 1.1 output (h5py), written crash-safely in SWMR mode.

Layout (see ARCHITECTURE.md)::

    /h5md                         version = [1, 1]; /h5md/creator name, version
    /particles/all/position/{step,time,value}   (frames, n_beads, 3) float64 [b]
    /particles/all/velocity/{step,time,value}   deterministic H·F, float64
    /particles/all/filament       (n_beads,) int32
    /parameters                   config_toml, system_xml, beads_per_filament, ...
    /observables/com_position/{step,time,value} (frames, n_filaments, 3)
    /observables/com_velocity/{step,time,value} (frames, n_filaments, 3)

The file is opened with ``libver="latest"`` and switched to SWMR mode once the
layout exists; every frame is flushed, so a killed run leaves a file whose
already reported frames are intact and readable.  A frame is committed when its
``time`` entry exists: the values are written first, the clocks last, so a
frame caught half-written by a kill is never counted (readers use ``len(time)``).

After ``kill -9`` the superblock still says "open for SWMR writing", and HDF5
refuses a plain ``h5py.File(path, "r")``.  Open it with ``swmr=True``
(:func:`open_h5md` does), or clear the flags with :func:`clear_write_flags`
(``openmm-sedim run --resume`` does that).
"""

from __future__ import annotations

import os
import struct

import h5py
import numpy as np

from openmm_sedim import units as U

CONVENTIONS = (
    "reduced units b = kappa = gamma0 = 1 (OpenMM labels: nm, kJ/mol, ps); "
    "B = N f L^2/kappa with L = (N-1) b; mobility rpy (a = b/2), oseen (paper eq. 6) or free; "
    "see shared/CONVENTIONS.md"
)


def _version():
    try:
        from importlib.metadata import version

        return version("openmm_sedim")
    except Exception:  # pragma: no cover - not installed
        return "0+unknown"


def _time_series(group: h5py.Group, name: str, shape_tail: tuple, unit: str, link_from: h5py.Group | None = None):
    g = group.create_group(name)
    if link_from is None:
        g.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
        t = g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
        t.attrs["unit"] = U.UNIT_TIME
    else:
        g["step"] = link_from["step"]
        g["time"] = link_from["time"]
    v = g.create_dataset(
        "value", shape=(0,) + shape_tail, maxshape=(None,) + shape_tail, dtype=np.float64, chunks=(1,) + shape_tail
    )
    v.attrs["unit"] = unit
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
        c.attrs["version"] = _version()
        a = h.create_group("author")
        a.attrs["name"] = "openmm_sedim user"
        parts = f.create_group("particles/all")
        pos = _time_series(parts, "position", (n_beads, 3), U.UNIT_LENGTH)
        vel = _time_series(parts, "velocity", (n_beads, 3), U.UNIT_VELOCITY, link_from=pos)
        fi = parts.create_dataset("filament", data=np.asarray(filament_index, dtype=np.int32))
        fi.attrs["unit"] = "1"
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
        """Write one frame and flush it to disk."""
        n = self.n_frames
        for name, val in (
            ("position", positions),
            ("velocity", velocities),
            ("com_position", com_positions),
            ("com_velocity", com_velocities),
        ):
            ds = self._series[name]["value"]
            ds.resize((n + 1,) + ds.shape[1:])
            ds[n] = val
        for g in self._clocks:  # clocks last: len(time) is the committed frame count
            for name, val in (("step", step), ("time", time)):
                ds = g[name]
                ds.resize((n + 1,))
                ds[n] = val
        self.n_frames = n + 1
        self.file.flush()

    @classmethod
    def reopen(cls, path: str, n_frames: int, parameters: dict | None = None) -> "H5MDWriter":
        """Reopen an existing file for appending, keeping only its first ``n_frames`` frames.

        Used on resume: frames written after the checkpoint are dropped, so every
        frame ends up in the file exactly once.  ``parameters`` updates /parameters.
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
            have = min(len(g["time"]) for g in self._clocks)
            have = min([have] + [len(g["value"]) for g in self._series.values()])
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


def open_h5md(path: str) -> h5py.File:
    """Open an H5MD file for reading, also one left "open for writing" by a killed run."""
    try:
        return h5py.File(path, "r")
    except OSError:
        return h5py.File(path, "r", swmr=True)


def read_positions(path: str):
    """(time (frames,), positions (frames, n_beads, 3)) from an H5MD file (committed frames only)."""
    with open_h5md(path) as f:
        g = f["particles/all/position"]
        n = min(len(g["time"]), len(g["value"]))
        return g["time"][:n], g["value"][:n]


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
