"""The public API: the names exported by ``openmm_sedim``, its version, and the CHANGELOG's move tables."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import openmm_sedim
from openmm_sedim.app import cli

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent


def test_every_exported_name_is_the_object_of_its_module():
    assert len(set(openmm_sedim.__all__)) == len(openmm_sedim.__all__)
    for name in openmm_sedim.__all__:
        if name == "__version__":
            continue
        module, attr = openmm_sedim._EXPORTS[name]
        assert getattr(openmm_sedim, name) is getattr(importlib.import_module(module), attr), name
    with pytest.raises(AttributeError, match="no attribute 'frobnicate'"):
        openmm_sedim.frobnicate  # noqa: B018


def test_the_brief_api_is_exported():
    for name in ("SedimentationSimulation", "build_model", "load_config", "config_from_dict", "mode_amplitudes",
                 "analyze_run", "out_of_plane_spectrum", "single_filament_sweep", "pair_sweep", "three_filament_bundle",
                 "SedimError", "ConfigError", "BlowUpError", "CheckpointError"):
        assert name in openmm_sedim.__all__, name


def test_import_is_lazy():
    """``import openmm_sedim`` (and so ``openmm-sedim --version``) does not load OpenMM or matplotlib."""
    code = "import sys, openmm_sedim; print(sorted(m for m in ('openmm', 'matplotlib', 'numba') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out


def test_version_matches_pyproject(capsys):
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert openmm_sedim.__version__ == version
    assert re.fullmatch(r"\d+\.\d+\.\d+", version)
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"openmm-sedim {version}"
    assert f"## {version}" in (ROOT / "CHANGELOG.md").read_text()


def _resolve(dotted: str):
    """The module or the module attribute named by ``dotted``; raises if there is none."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


def _moves():
    rows = re.findall(r"^\| `(openmm_sedim[\w.]*)` \| `(openmm_sedim[\w.]*)`", (ROOT / "CHANGELOG.md").read_text(), re.M)
    assert len(rows) > 80, "the CHANGELOG lost its move tables"
    return rows


@pytest.mark.parametrize("old, new", _moves())
def test_changelog_moves_name_existing_targets(old, new):
    """Every new place in the CHANGELOG exists; the old one is gone (or is now a package of that name)."""
    _resolve(new)
    try:
        gone = _resolve(old)
    except (ModuleNotFoundError, AttributeError):
        return
    # openmm_sedim.model / .analysis are packages now; openmm_sedim.io.checkpoint still imports CheckpointError
    assert hasattr(gone, "__path__") or gone is _resolve(new), f"{old} still exists"
