"""Crash-safe file writing: write to a temporary name in the same directory, then rename."""

from __future__ import annotations

import contextlib
import os
import tempfile


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    On an exception the temporary file is removed and ``path`` is untouched, so a
    reader never sees a half-written file.  The result gets the usual permissions
    (0666 & ~umask), not mkstemp's 0600.
    """
    d = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=".tmp" + os.path.splitext(path)[1], dir=d)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)


def provenance(script: str, argv) -> str:
    """``"python scripts/NAME.py ARGS  (git REV)"``: the command that regenerates a data file.

    ``script`` is the script's ``__file__``; the git revision is that of the checkout the
    script lives in (omitted when git or the repository is not there).
    """
    import subprocess

    folder = os.path.dirname(os.path.abspath(script))
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=folder, check=False).stdout.strip()
    except OSError:
        rev = ""
    cmd = f"python scripts/{os.path.basename(script)} {' '.join(argv)}".strip()
    return cmd + (f"  (git {rev})" if rev else "")
