"""The CHARMM/OpenMM DCD header: layout, frame count and the frame times it records.

A DCD header stores ``ISTART`` (first step), ``NSAVC`` (steps between frames) and
``DELTA`` (the time step, float32 in AKMA units of 0.04888821 ps), then 80-byte
title lines.  :class:`~openmm_sedim.io.reporters.DCDTimeReporter` writes
``ISTART = 0``, ``NSAVC = 1``, ``DELTA`` = the frame interval, and a first title
line :func:`frame_title` that states the interval exactly (``repr`` of the float),
so frame k is at t = k · interval.  Times are labelled ps as in the rest of the
OpenMM-facing output: 1 ps means one time unit γ₀b³/κ.

:func:`frame_times` reads them back, in this order: the openmm_sedim title (exact);
else a frame interval the caller knows (a run directory's config.toml); else the header of an OpenMM writer (title "Created by OpenMM"), t = (ISTART +
k·NSAVC)·DELTA, valid for a fixed time step; else unknown (``None``): other writers
(mdtraj, VMD plugins) store a placeholder DELTA = 1.
"""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass

import numpy as np

#: One AKMA time unit in ps (the factor OpenMM's DCDFile divides by).
AKMA_PS = 0.04888821

_TITLE = "openmm_sedim: frame k at t = k * {interval!r} (time unit gamma0*b^3/kappa, labelled ps)"
_TITLE_RE = re.compile(r"openmm_sedim: frame k at t = k \* (\S+)")


def frame_title(interval: float) -> bytes:
    """The 80-byte first title line that records the frame ``interval`` exactly."""
    text = _TITLE.format(interval=float(interval)).encode("ascii")
    if len(text) > 80:
        text = f"openmm_sedim: frame k at t = k * {float(interval)!r}".encode("ascii")
    return text.ljust(80)[:80]


def dcd_layout(fh):
    """(header bytes, frame count in the header, atoms) of a CHARMM DCD, from an open binary file."""
    fh.seek(0)
    magic = fh.read(8)
    if len(magic) < 8 or magic[4:8] != b"CORD" or struct.unpack("<i", magic[:4])[0] != 84:
        raise ValueError("not a DCD file (bad header)")
    count = struct.unpack("<i", fh.read(4))[0]
    fh.seek(92)
    comments = struct.unpack("<i", fh.read(4))[0]
    fh.seek(104 + comments)
    atoms = struct.unpack("<i", fh.read(4))[0]
    return 112 + comments, count, atoms


def dcd_records(positions) -> bytes:
    """The DCD frame records of ``positions`` (frames, atoms, 3) in b, as OpenMM's ``DCDFile`` writes them
    without a unit cell: per frame the x, y and z blocks, each float32 Å (10 × b) between two int32 record
    markers (4 × atoms).  Bytes of shape (frames, 3, atoms + 2) × 4."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ValueError(f"positions: must have shape (frames, atoms, 3), got {pos.shape}")
    frames, atoms = pos.shape[:2]
    out = np.empty((frames, 3, atoms + 2), dtype="<f4")
    out[:, :, 1:-1] = (10.0 * pos).transpose(0, 2, 1)  # Å, rounded to float32 as astype("<f4") rounds
    marks = out.view("<i4")
    marks[:, :, 0] = marks[:, :, -1] = 4 * atoms
    return out.tobytes()


@dataclass(frozen=True)
class DCDHeader:
    """What a DCD header says about its frames.

    Attributes
    ----------
    n_frames : int, the frame count (NSET)
    first_step, step_interval : int, ISTART and NSAVC
    timestep : float, DELTA converted to ps (the package's time unit)
    titles : tuple of str
    n_atoms : int
    """

    n_frames: int
    first_step: int
    step_interval: int
    timestep: float
    titles: tuple
    n_atoms: int


def read_header(path: str) -> DCDHeader:
    """Parse the header of the DCD at ``path`` (little-endian, as OpenMM writes it).

    Raises ValueError for a file that is not a DCD.
    """
    with open(path, "rb") as fh:
        header, count, atoms = dcd_layout(fh)
        fh.seek(0)
        head = fh.read(header)
    istart, nsavc = struct.unpack_from("<ii", head, 12)
    delta = struct.unpack_from("<f", head, 44)[0]
    n_titles = struct.unpack_from("<i", head, 96)[0]
    titles = tuple(head[100 + 80 * i:180 + 80 * i].decode("ascii", "replace").rstrip("\0 ")
                   for i in range(max(0, min(n_titles, (header - 112) // 80))))
    return DCDHeader(n_frames=count, first_step=istart, step_interval=nsavc, timestep=float(delta) * AKMA_PS,
                     titles=titles, n_atoms=atoms)


def frame_times(header: DCDHeader, n_frames: int, interval: float | None = None):
    """(times (n_frames,) or None, where they come from) of a DCD's frames.

    In this order: the openmm_sedim title line (exact); the frame ``interval`` the
    caller knows otherwise (a run directory's ``run.report_interval``); the header
    of an OpenMM writer; else ``(None, None)``: unknown.
    """
    for title in header.titles:
        m = _TITLE_RE.match(title)
        if m:
            try:
                interval = float(m.group(1))
            except ValueError:
                break
            if math.isfinite(interval) and interval > 0:
                return np.arange(n_frames) * interval, f"the DCD title (frame interval {interval:g})"
    if interval is not None:
        return np.arange(n_frames) * float(interval), f"config.toml (run.report_interval = {float(interval):g})"
    openmm = any(t.startswith("Created by OpenMM") for t in header.titles)
    dt = header.timestep * header.step_interval
    if openmm and math.isfinite(dt) and dt > 0:
        steps = header.first_step + header.step_interval * np.arange(n_frames)
        return steps * header.timestep, f"the DCD header (time step {header.timestep:.6g} × {header.step_interval} steps per frame)"
    return None, None
