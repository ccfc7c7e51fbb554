"""Checkpoints: the complete state of a run, written atomically, for resume and post-mortems.

A checkpoint is one ``.npz`` file (NumPy, no pickle) in the run directory::

    checkpoint.npz
        positions        (n_beads, 3) float64 [b]     exact, not rounded
        meta             JSON text: format, reason ("periodic", "end", "interrupt",
                         "blowup"), time, step, integrator name and state (trial
                         dt, last dt, counters; its arrays, e.g. the BDF
                         history, as entries ``integrator.<key>``), RNG
                         bit-generator state (PCG64),
                         field B, next report time / step of every reporter,
                         frames written to every output, blow-up details
        config_toml      the resolved configuration of the run (TOML text)
        bad_positions    (blow-ups detected on the state only) the first bad state

It is written to a temporary name, fsync'ed and renamed over the old one, so
the previous checkpoint stays valid until the new one is complete.  Floats go
through JSON as ``repr`` (exact round trip), so a resumed run continues bit for
bit.  On a blow-up the checkpoint holds the *last good* state (the step before
the one that failed), flagged ``reason = "blowup"``.

:class:`Checkpointer` writes one every ``interval`` steps from the driver's
post-step hook; it only reads the state, so the trajectory is identical with and
without checkpoints.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib

from typing import Any

import numpy as np

from openmm_sedim.errors import CheckpointError
from openmm_sedim.io.fileio import atomic_path

CHECKPOINT_NAME = "checkpoint.npz"
FORMAT = "openmm_sedim-checkpoint-1"
REASONS = ("periodic", "end", "interrupt", "blowup")
#: prefix of the npz entries holding the integrator state's arrays (the BDF history)
INTEGRATOR_ARRAY = "integrator."
#: entries every checkpoint holds (``load_checkpoint`` refuses one without them)
REQUIRED = ("time", "step", "integrator", "rng", "frames", "reason")


def save_checkpoint(path: str, state: dict, config_toml: str, reason: str = "periodic",
                    blowup: dict | None = None, bad_positions=None) -> None:
    """Write ``state`` (from ``SedimentationSimulation.capture_state()``) to ``path`` atomically."""
    if reason not in REASONS:
        raise ValueError(f"reason must be one of {REASONS}, got {reason!r}")
    meta = {k: v for k, v in state.items() if k != "positions"}
    integ = dict(state.get("integrator", {}))
    integ_arrays = {k: v for k, v in integ.items() if isinstance(v, np.ndarray)}
    meta["integrator"] = {k: v for k, v in integ.items() if k not in integ_arrays}
    meta["integrator_arrays"] = sorted(integ_arrays)
    meta.update(format=FORMAT, reason=reason, blowup=blowup)
    arrays: dict[str, Any] = {
        "positions": np.asarray(state["positions"], dtype=np.float64),
        "meta": np.array(json.dumps(meta)),
        "config_toml": np.array(config_toml),
    }
    for k, v in integ_arrays.items():
        arrays[INTEGRATOR_ARRAY + k] = v
    if bad_positions is not None:
        arrays["bad_positions"] = np.asarray(bad_positions, dtype=np.float64)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())


def load_checkpoint(path: str) -> dict:
    """Read a checkpoint: the state dict of ``capture_state()`` plus ``reason``,
    ``blowup``, ``config_toml`` and (if any) ``bad_positions``.

    Raises :class:`CheckpointError` naming the file when it is missing or unreadable.
    """
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint {path}")
    try:
        with np.load(path, allow_pickle=False) as d:
            meta = json.loads(str(d["meta"]))
            if not isinstance(meta, dict):
                raise ValueError("its meta entry is not a JSON object")
            state = dict(meta)
            state["positions"] = np.array(d["positions"], dtype=np.float64)
            state["config_toml"] = str(d["config_toml"])
            for k in state.pop("integrator_arrays", []):
                state["integrator"][k] = np.array(d[INTEGRATOR_ARRAY + k])
            if "bad_positions" in d:
                state["bad_positions"] = np.array(d["bad_positions"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise CheckpointError(f"cannot read checkpoint {path} (truncated or corrupt?): {type(exc).__name__}: {exc}") from None
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an openmm_sedim checkpoint (format {state.get('format')!r})")
    missing = [k for k in REQUIRED if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path} is incomplete: no {', '.join(missing)}")
    return state


class Checkpointer:
    """Post-step hook of the driver: a checkpoint every ``interval`` steps.

    Parameters
    ----------
    path : str
        Checkpoint file (usually ``<run dir>/checkpoint.npz``).
    interval : int
        Steps between checkpoints; 0 writes none periodically (``save`` still works).
    config_toml : str
        Resolved configuration stored in every checkpoint.
    flush : callable, optional
        Called before each checkpoint is written, so that the outputs hold at least
        the frames the checkpoint counts (the reporters buffer frames).
    """

    def __init__(self, path: str, interval: int, config_toml: str, flush=None):
        self.path = path
        self.interval = int(interval)
        self.config_toml = config_toml
        self.flush = flush  # called before every checkpoint: buffered frames reach the files first
        self.n_written = 0

    def after_step(self, simulation) -> None:
        if self.interval > 0 and simulation.currentStep % self.interval == 0:
            self.save(simulation.capture_state(), "periodic")

    def save(self, state: dict, reason: str, blowup: dict | None = None, bad_positions=None) -> None:
        if self.flush is not None:
            self.flush()
        save_checkpoint(self.path, state, self.config_toml, reason, blowup, bad_positions)
        self.n_written += 1
