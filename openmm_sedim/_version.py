"""The package version, from one source: ``[project] version`` in ``pyproject.toml``.

A source checkout (also an editable install, whose metadata goes stale when the
version changes until it is reinstalled) reads its own ``pyproject.toml``; an
installed wheel reads the package metadata.
"""

from __future__ import annotations

import sys
from pathlib import Path

DIST_NAME = "openmm_sedim"


def _from_source_tree() -> str | None:
    pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
    if not pyproject.is_file():
        return None
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    try:
        project = tomllib.loads(pyproject.read_text(encoding="utf-8")).get("project", {})
    except (OSError, ValueError):
        return None
    return project.get("version") if project.get("name") == DIST_NAME else None


def _from_metadata() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DIST_NAME)
    except PackageNotFoundError:
        return None


def package_version() -> str:
    """``"0.2.0"``-style version string (``"0+unknown"`` when neither source says)."""
    return _from_source_tree() or _from_metadata() or "0+unknown"


__version__ = package_version()
