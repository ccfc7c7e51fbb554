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
already reported frames are intact and readable.
"""

from __future__ import annotations

import h5py
import numpy as np

from . import units as U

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
        for g in self._clocks:
            for name, val in (("step", step), ("time", time)):
                ds = g[name]
                ds.resize((n + 1,))
                ds[n] = val
        for name, val in (
            ("position", positions),
            ("velocity", velocities),
            ("com_position", com_positions),
            ("com_velocity", com_velocities),
        ):
            ds = self._series[name]["value"]
            ds.resize((n + 1,) + ds.shape[1:])
            ds[n] = val
        self.n_frames = n + 1
        self.file.flush()

    def close(self) -> None:
        if self.file is not None:
            self.file.close()
            self.file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_positions(path: str):
    """(time (frames,), positions (frames, n_beads, 3)) from an H5MD file."""
    with h5py.File(path, "r") as f:
        g = f["particles/all/position"]
        return g["time"][:], g["value"][:]
