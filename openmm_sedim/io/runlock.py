"""One writer per run directory: an exclusive lock held while a run writes into it.

``run`` and ``run --resume`` take the lock (``<run dir>/.openmm_sedim.lock``, an
``flock`` through :mod:`filelock`) before they touch any file of the directory and
hold it until the outputs are closed.  A second writer is refused at once with a
:class:`~openmm_sedim.errors.ConfigError` (exit code 2) instead of corrupting the
first one's files: in particular a resume never clears the SWMR flags of an HDF5
file another process is still writing.  The operating system drops the lock when
its process dies (also on ``kill -9``), so a killed run never leaves a stale lock;
the lock file itself stays (empty) and means nothing by its presence.
Readers (``analyze``) take no lock.
"""

from __future__ import annotations

import contextlib
import os

import filelock

from openmm_sedim.errors import ConfigError

LOCK_NAME = ".openmm_sedim.lock"


@contextlib.contextmanager
def run_directory_lock(run_dir: str, argument: str = "--out"):
    """Hold the writer's lock on ``run_dir`` (which must exist) for the ``with`` block.

    Raises :class:`ConfigError` naming ``argument`` when another process holds it.
    """
    lock = filelock.FileLock(os.path.join(run_dir, LOCK_NAME), timeout=0)
    try:
        lock.acquire()
    except filelock.Timeout:
        raise ConfigError(argument, f"another process is writing the run in {run_dir} (it holds "
                          f"{os.path.join(run_dir, LOCK_NAME)}); wait for it to finish or stop it "
                          f"(SIGTERM saves its state) and then continue with --resume") from None
    try:
        yield
    finally:
        lock.release()
