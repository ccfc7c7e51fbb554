"""Time-triggered reporters (attribute ``time_interval``) and the progress bar.

They follow OpenMM's ``report(simulation, state)`` protocol, but are called by
:class:`~openmm_sedim.engine.simulation.SedimentationSimulation` at t = 0, Δ, 2Δ, …
(``time_interval`` = Δ) and read the driver's float64 ``positions`` directly.
Stock step-triggered OpenMM reporters attach to the same list.

Each file reporter has a ``name`` (its file name) and counts ``n_frames``; a
checkpoint stores both, and ``resume_frames=n`` reopens the file keeping only its
first n frames, so after a resume every frame is in the file exactly once.
"""

from __future__ import annotations

import os
import struct
import time

import numpy as np
import openmm.app as app
import openmm.unit as u

from openmm_sedim.engine.dynamics import all_finite
from openmm_sedim.io.dcd import dcd_layout, dcd_records, frame_title
from openmm_sedim.io.h5md import H5MDWriter


#: Wall-clock seconds a reporter may hold frames in memory before it writes them; a
#: checkpoint and ``close`` write them at once.  After ``kill -9`` the files hold every
#: frame up to the last write, never a partial one.
FLUSH_SECONDS = 2.0


class _Buffered:
    """Frames kept in memory and written together every :data:`FLUSH_SECONDS` of wall time.

    ``n_frames`` counts the buffered frames too (it is what a checkpoint records), so a
    checkpoint must be preceded by :meth:`flush` (:class:`~openmm_sedim.io.checkpoint.Checkpointer`
    does it through its ``flush`` hook).
    """

    def _init_buffer(self, flush_seconds: float) -> None:
        self.flush_seconds = float(flush_seconds)
        self._buffer: list = []
        self._last_flush = time.monotonic()

    def _add(self, frame) -> None:
        self._buffer.append(frame)
        if time.monotonic() - self._last_flush >= self.flush_seconds:
            self.flush()

    def _write(self, frames: list) -> None:  # the subclass writes its frames
        raise NotImplementedError

    def flush(self) -> None:
        """Write every buffered frame now."""
        if self._buffer:
            frames, self._buffer = self._buffer, []
            self._write(frames)
        self._last_flush = time.monotonic()


class H5MDReporter(_Buffered):
    """Writes positions, H·F velocities and centre-of-mass observables to H5MD (buffered)."""

    def __init__(self, path: str, time_interval: float, simulation, parameters: dict, resume_frames: int | None = None,
                 flush_seconds: float = FLUSH_SECONDS):
        m = simulation.model
        self.name = os.path.basename(path)
        self.time_interval = float(time_interval)
        if resume_frames is None:
            self.writer = H5MDWriter(path, m.n_beads, m.n_filaments, m.filament_index, parameters)
        else:
            self.writer = H5MDWriter.reopen(path, resume_frames, parameters)
        self._init_buffer(flush_seconds)

    @property
    def n_frames(self) -> int:
        return self.writer.n_frames + len(self._buffer)

    def report(self, simulation, state) -> None:
        self._add((
            simulation.currentStep,
            simulation.time,
            np.array(simulation.positions, dtype=np.float64, copy=True),
            np.array(simulation.velocities(), dtype=np.float64, copy=True),
            simulation.com_positions(),
            simulation.com_velocities(),
        ))

    def _write(self, frames) -> None:
        self.writer.append_frames(frames)

    def close(self) -> None:
        if self.writer.file is not None:
            self.flush()
        self.writer.close()


class DCDTimeReporter(_Buffered):
    """DCD frames every ``time_interval`` (header time step = the interval), buffered.

    The header is OpenMM's (``app.DCDFile``: ISTART 0, NSAVC 1, DELTA = the
    interval), with a first title line that states the interval exactly
    (:func:`openmm_sedim.io.dcd.frame_title`), so readers find frame k at
    t = k · interval (:func:`openmm_sedim.io.dcd.frame_times`).  A frame is written with one
    ``write`` call and only then counted in the header, so a kill at any moment
    leaves a header that counts only complete frames.
    """

    def __init__(self, path: str, time_interval: float, topology: app.Topology, resume_frames: int | None = None,
                 flush_seconds: float = FLUSH_SECONDS):
        self._init_buffer(flush_seconds)
        self._written = 0
        self.name = os.path.basename(path)
        self.time_interval = float(time_interval)
        self._natoms = topology.getNumAtoms()
        if topology.getPeriodicBoxVectors() is not None:  # pragma: no cover - models are never periodic
            raise ValueError("DCDTimeReporter writes non-periodic frames only")
        if resume_frames is None:
            self._out = open(path, "w+b")
            app.DCDFile(self._out, topology, self.time_interval * u.picoseconds, 0, 1)
            self._out.seek(100)  # the first 80-byte title line
            self._out.write(frame_title(self.time_interval))
            self._out.flush()
        else:
            self._out = open(path, "r+b")
            header, count, atoms = dcd_layout(self._out)
            if atoms != self._natoms:
                self._out.close()
                raise ValueError(f"{path} holds {atoms} atoms, the model has {self._natoms}")
            have = min(count, (os.fstat(self._out.fileno()).st_size - header) // self._frame_bytes)
            if have < resume_frames:
                self._out.close()
                raise ValueError(f"{path} holds {have} complete frames, fewer than the checkpoint's {resume_frames}")
            self._out.truncate(header + resume_frames * self._frame_bytes)
            self._written = resume_frames
            self._write_count()
        self._header = dcd_layout(self._out)[0]

    @property
    def _frame_bytes(self) -> int:
        return 3 * (4 * self._natoms + 8)

    def _write_count(self) -> None:
        n = self._written
        self._out.seek(8)
        self._out.write(struct.pack("<i", n))
        self._out.seek(20)
        self._out.write(struct.pack("<i", max(n - 1, 0)))  # last step (firstStep 0, interval 1)
        self._out.flush()

    def report(self, simulation, state) -> None:
        pos = np.array(simulation.positions, dtype=np.float64, copy=True)
        if not all_finite(pos):
            raise ValueError("DCDTimeReporter: positions are NaN or infinite")
        self._add(pos)  # converted to the DCD record when written (dcd_records)

    @property
    def n_frames(self) -> int:
        return self._written + len(self._buffer)

    def _write(self, frames) -> None:
        self._out.seek(self._header + self._written * self._frame_bytes)
        self._out.write(dcd_records(np.stack(frames)))  # the frames, and only then the header count
        self._out.flush()
        self._written += len(frames)
        self._write_count()

    def close(self) -> None:
        if not self._out.closed:
            self.flush()
            self._out.close()


class ProgressBar:
    """tqdm bar over simulated time with ETA (to stderr)."""

    def __init__(self, t_start: float, t_end: float, enabled: bool = True):
        from tqdm import tqdm

        self._t = t_start
        self._bar = tqdm(
            total=t_end, initial=t_start, unit="τ", unit_scale=False, disable=not enabled,
            bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]",
            dynamic_ncols=True, mininterval=0.5,
        )

    def __call__(self, time: float, dt: float | None = None) -> None:
        self._bar.update(time - self._t)
        self._t = time
        if dt is not None:
            self._bar.set_postfix_str(f"dt={dt:.3g}", refresh=False)

    def close(self) -> None:
        self._bar.close()
