"""Crash-safe file writing: write to a temporary name in the same directory, then rename."""

from __future__ import annotations

import contextlib
import os
import secrets


def fsync_directory(path: str) -> None:
    """fsync a directory, so that a rename (or a new file) in it survives a power cut."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _create_temporary(d: str, base: str, ext: str) -> str:
    """Create an empty, new file ``.<base>.<random>.tmp<ext>`` in ``d`` with mode 0666 & ~umask.

    (``os.open`` applies the umask itself: no need to read it by changing it.)
    """
    for _ in range(100):
        tmp = os.path.join(d, f".{base}.{secrets.token_hex(4)}.tmp{ext}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(f"cannot create a temporary file next to {os.path.join(d, base)}")  # pragma: no cover


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    On an exception the temporary file is removed and ``path`` is untouched, so a
    reader never sees a half-written file.  The result gets the usual permissions
    (0666 & ~umask, applied by the kernel; the process umask is never changed), and
    the directory is fsync'ed after the rename, so the new name survives a crash.
    """
    d = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    tmp = _create_temporary(d, base, os.path.splitext(path)[1])
    try:
        yield tmp
        os.replace(tmp, path)
        fsync_directory(d)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)


def git_revision(folder: str | None = None, short: bool = True) -> str:
    """The git commit checked out in ``folder`` (default: this package's source), or ``""``.

    ``""`` when git or the repository is not there (an installed wheel).
    """
    import subprocess

    folder = folder or os.path.dirname(os.path.abspath(__file__))
    cmd = ["git", "rev-parse"] + (["--short"] if short else []) + ["HEAD"]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, cwd=folder, check=False).stdout.strip()
    except OSError:
        return ""


def provenance(script: str, argv) -> str:
    """``"python scripts/NAME.py ARGS  (git REV)"``: the command that regenerates a data file.

    ``script`` is the script's ``__file__``; the git revision is that of the checkout the
    script lives in (omitted when git or the repository is not there).
    """
    rev = git_revision(os.path.dirname(os.path.abspath(script)))
    cmd = f"python scripts/{os.path.basename(script)} {' '.join(argv)}".strip()
    return cmd + (f"  (git {rev})" if rev else "")
