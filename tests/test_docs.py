"""Files a user needs live in the repository: the conventions, the licence; nothing points elsewhere."""

from __future__ import annotations

import os
import re
import subprocess
import tomllib

import h5py

from openmm_sedim.app.runner import run_job
from openmm_sedim.config.params import config_from_dict
from openmm_sedim.io.h5md import CONVENTIONS, TRAJECTORY_NAME
from openmm_sedim.model.modes import FREE_FREE_ROOTS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONV = os.path.join(ROOT, "docs", "conventions.md")
USER_FACING = ["README.md", "docs", "data", "openmm_sedim", "scripts"]


def _conventions() -> str:
    with open(CONV) as fh:
        return fh.read()


def test_nothing_user_facing_points_outside_the_repository():
    hits = subprocess.run(["grep", "-rn", "shared/CONVENTIONS", *USER_FACING], cwd=ROOT, capture_output=True, text=True)
    assert hits.stdout == "", hits.stdout
    hits = subprocess.run(["grep", "-rnI", "CONVENTIONS.md", *USER_FACING], cwd=ROOT, capture_output=True, text=True)
    assert hits.stdout == "", hits.stdout


def test_conventions_cover_every_topic_with_reasons():
    text = _conventions()
    for heading in ("Units", "Filament", "Bonds", "Bending", "Field strength B", "Hydrodynamics", "Noise",
                    "Mode amplitudes"):
        assert re.search(rf"^## {heading}\b", text, re.M), heading
    for fact in ("N = 31", "k_b = 100 κ/b³", "f = Bκ/(N L²)", "1 − (3/2) ln 2", "√(2D dt) ξ", "H^{1/2}",
                 "Σ_i w_i φₙ(s_i)² = 1", "10 Å"):
        assert fact in text, fact


def test_conventions_quote_the_code_s_roots():
    text = _conventions()
    quoted = [float(x) for x in re.search(r"ζₙL = ([\d., ]+) for n = 2", text).group(1).rstrip(", ").split(", ")]
    assert [round(r, 7) for r in FREE_FREE_ROOTS] == quoted


def test_readme_points_to_the_conventions():
    with open(os.path.join(ROOT, "README.md")) as fh:
        readme = fh.read()
    assert "(docs/conventions.md)" in readme


def test_every_trajectory_points_to_the_conventions(tmp_path):
    assert "docs/conventions.md" in CONVENTIONS
    cfg = config_from_dict({"model": {"beads": 5}, "run": {"time": 0.02, "report_interval": 0.01}})
    run_job(cfg, str(tmp_path / "r"), progress=False, plot=False, log=lambda m: None)
    with h5py.File(tmp_path / "r" / TRAJECTORY_NAME, "r") as f:
        assert "docs/conventions.md" in f["parameters"].attrs["conventions"]


def test_license_matches_pyproject():
    with open(os.path.join(ROOT, "LICENSE")) as fh:
        text = fh.read()
    assert text.startswith("MIT License") and "Copyright (c) 2026 openmm_sedim developers" in text
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        assert tomllib.load(fh)["project"]["license"] == {"text": "MIT"}
    with open(os.path.join(ROOT, "MANIFEST.in")) as fh:  # the sdist carries them
        manifest = fh.read()
    assert "LICENSE" in manifest and "docs" in manifest
