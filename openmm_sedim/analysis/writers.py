"""Atomic writers of the analysis tables: ``modes.csv``, ``observables.csv``, ``pairs.csv``,
``stationary.csv``, ``/observables`` in H5MD; and the list of every file ``analyze`` writes.
"""

from __future__ import annotations
from pathlib import Path

import numpy as np
from openmm_sedim.io.fileio import atomic_path

#: Modes written to modes.csv (n = 0 … N_MODES − 1).
N_MODES = 7

#: Every file ``openmm-sedim analyze`` writes into a run directory, by role.  The
#: pipeline takes its file names from here, and ``run --force`` removes them all
#: (:func:`openmm_sedim.app.runner.run_job`), so no table or figure of an earlier
#: analysis survives next to a new trajectory.
ANALYSIS_FILES = {
    "modes": "modes.csv",
    "observables": "observables.csv",
    "pairs": "pairs.csv",
    "stationary": "stationary.csv",
    "amplitudes": "amplitudes.png",
    "snapshots": "snapshots.png",
    "com_paths": "com_paths.png",
    "dv_vs_d": "dv_vs_d.png",
}

#: Columns of pairs.csv after ``time, i, j`` (long format: one row per frame and pair).
PAIR_COLUMNS = ("d", "dv", "asym", "theta")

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
    "dv": ("v_lower,z - v_upper,z (upper = larger COM z; > 0: attraction)", "kappa/(gamma0*b^2)"),
    "asym": ("bending asymmetry (A_upper - A_lower)/(L/2)", "1"),
    "theta": ("angle between principal planes", "deg"),
    "n_bundles": ("number of bundles: groups of >= 2 filaments linked by COM distances < L", "1"),
    "n_single": ("number of filaments in no bundle", "1"),
    "largest_bundle": ("filaments in the largest bundle (1 = all apart)", "1"),
}


# ----------------------------------------------------------------------------- writing
def _atomic_text(path: Path, write) -> Path:
    """Write a text file through :func:`openmm_sedim.io.fileio.atomic_path`; ``write(fh)`` fills it."""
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


def _write_pairs_csv(path: Path, time: np.ndarray, pairs: np.ndarray, values: dict) -> Path:
    """pairs.csv: ``time, i, j`` and :data:`PAIR_COLUMNS`, one row per frame and pair (frame-major)."""
    T, P = len(time), len(pairs)
    table = np.column_stack([np.repeat(time, P), np.tile(pairs[:, 0], T), np.tile(pairs[:, 1], T)]
                            + [np.asarray(values[k], dtype=np.float64).reshape(T * P) for k in PAIR_COLUMNS])

    def write(fh):
        np.savetxt(fh, table, delimiter=",", header=",".join(("time", "i", "j") + PAIR_COLUMNS), comments="",
                   fmt=["%.17g", "%d", "%d"] + ["%.17g"] * len(PAIR_COLUMNS))

    return _atomic_text(path, write)


def _write_h5_observables(path: Path, step, time, groups: dict) -> list[str]:
    """Write /observables/<name> groups, replacing those of an earlier analysis; returns the names written.

    The engine's series (:data:`openmm_sedim.io.h5md.ENGINE_SERIES`) are never
    touched.  Each group is written under a temporary name and then moved into place.
    """
    import h5py

    from openmm_sedim.io.h5md import ENGINE_SERIES, set_unit
    from openmm_sedim.units import UNIT_TIME

    written = []
    with h5py.File(path, "r+") as f:
        og = f.require_group("observables")
        for stale in [k for k in og if k.startswith(".tmp_")]:
            del og[stale]
        for name, (value, unit, attrs) in groups.items():
            if f"observables/{name}" in ENGINE_SERIES and name in og:
                continue
            tmp = f".tmp_{name}"
            g = og.create_group(tmp)
            g.create_dataset("step", data=np.asarray(step, dtype=np.int64))
            set_unit(g.create_dataset("time", data=np.asarray(time, dtype=np.float64)), UNIT_TIME)
            v = g.create_dataset("value", data=np.asarray(value))
            set_unit(v, unit)
            for k, a in attrs.items():
                v.attrs[k] = a
            if name in og:
                del og[name]
            og.move(tmp, name)
            written.append(name)
    return written
