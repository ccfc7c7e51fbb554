"""The architecture, checked on every run of the suite: the layers contract and the type hints.

* ``lint-imports`` (import-linter, contract in ``pyproject.toml``): a module imports only
  from the layers below its own;
* ``mypy openmm_sedim`` (settings in ``pyproject.toml``): no errors;
* pure kernels do not even import the CLI's ``ConfigError`` (they raise ``ValueError``).

Both tools are in the ``test`` extra; a test is skipped only when its tool is not installed.
"""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: modules of pure functions of arrays and numbers (see openmm_sedim/errors.py)
KERNELS = (
    "openmm_sedim.hydro.tensors", "openmm_sedim.hydro.numba_kernels", "openmm_sedim.hydro.fmm",
    "openmm_sedim.hydro.dispatch", "openmm_sedim.hydro.lanczos",
    "openmm_sedim.model.modes", "openmm_sedim.model.shapes", "openmm_sedim.model.initial", "openmm_sedim.model.kernels",
    "openmm_sedim.analysis.arrays", "openmm_sedim.analysis.timeseries", "openmm_sedim.analysis.filament",
    "openmm_sedim.analysis.pairs", "openmm_sedim.analysis.bundles",
    "openmm_sedim.theory.continuum", "openmm_sedim.engine.rigid",
)


def _run(argv: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)


def test_layers_contract_is_kept():
    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (pip install '.[test]')")
    out = _run([exe])
    assert out.returncode == 0 and "0 broken" in out.stdout, out.stdout + out.stderr


def test_mypy_finds_no_errors():
    pytest.importorskip("mypy", reason="mypy is not installed (pip install '.[test]')")
    out = _run([sys.executable, "-m", "mypy", "openmm_sedim"])
    assert out.returncode == 0, out.stdout + out.stderr


def test_no_undefined_names():
    """pyflakes finds no undefined name in the package or the scripts.

    mypy does not look inside unannotated functions, and two parallel changes once left a
    ``raise ConfigError(...)`` without its import (a NameError instead of exit 2).
    """
    pytest.importorskip("pyflakes", reason="pyflakes is not installed (pip install '.[test]')")
    out = _run([sys.executable, "-m", "pyflakes", "openmm_sedim", "scripts"])
    bad = [line for line in out.stdout.splitlines() if "undefined name" in line or "undefined local" in line]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("name", KERNELS)
def test_kernels_do_not_use_the_cli_error(name):
    assert not hasattr(importlib.import_module(name), "ConfigError"), f"{name} imports ConfigError"
