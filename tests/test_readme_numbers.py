"""The README's cheap numbers, rerun: the default run (U shape), the v_shape preset, the step count
of the time-to-solution row, and the code blocks a user copies (API, MDAnalysis/mdtraj).

Each number is parsed from the README text and compared at the precision the README prints it
(half a unit of its last digit), so a change of the physics or the integrator that moves a number
fails here until the README is updated.
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np
import pytest

from openmm_sedim.app.runner import run_job
from openmm_sedim.config.params import load_config, preset_path
from openmm_sedim.model.modes import mode_amplitudes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme() -> str:
    with open(os.path.join(ROOT, "README.md")) as fh:
        return fh.read()


def _row(start: str) -> str:
    rows = [line for line in _readme().splitlines() if line.startswith(start)]
    assert len(rows) == 1, start
    return rows[0]


def _number(text: str) -> tuple[float, float]:
    """A printed number and half a unit of its last digit."""
    text = text.replace("−", "-")
    decimals = len(text.split(".")[1]) if "." in text else 0
    return float(text), 0.5 * 10.0 ** -decimals


def _final_chi(preset: str, tmp_path, **run):
    cfg = load_config(preset_path(preset), {"run": run} if run else None)
    res = run_job(cfg, str(tmp_path / preset), progress=False, plot=False, log=lambda m: None)
    return res, mode_amplitudes(res.simulation.positions, res.simulation.model.beads)[0]


def test_default_run_u_shape(tmp_path):
    row = _row("| U shape |")
    m = re.search(r"χ₂,z = ([−\d.]+), χ₄,z = ([−\d.]+)", row)
    (c2, tol2), (c4, tol4) = _number(m.group(1)), _number(m.group(2))
    _, chi = _final_chi("default", tmp_path)
    assert abs(chi[2, 2] - c2) <= tol2, chi[2, 2]
    assert abs(chi[4, 2] - c4) <= tol4, chi[4, 2]
    assert abs(complex(chi[2, 0], chi[2, 1])) < 1e-6  # "planar"


def test_v_shape_preset(tmp_path):
    row = _row("| V shape (B < B₁*), planar |")
    c2, tol2 = _number(re.search(r"χ₂,z\(t = 2·10⁴\) = ([\d.]+)", row).group(1))
    c4, tol4 = _number(re.search(r"χ₄,z ≈ ([\d.]+)", row).group(1))
    res, chi = _final_chi("v_shape", tmp_path)
    assert res.sim_time == 2e4
    assert abs(chi[2, 2] - c2) <= tol2, chi[2, 2]
    assert abs(chi[4, 2] - c4) <= tol4, chi[4, 2]
    assert abs(complex(chi[2, 0], chi[2, 1])) < 1e-9  # "|χ₂,⊥| ≈ 10⁻¹²"


def test_time_to_solution_steps(tmp_path):
    row = _row("| time-to-solution, one filament")
    steps = int(re.search(r"(\d+) steps", row).group(1))
    res, chi = _final_chi("default", tmp_path, time=1e4)
    assert res.steps == steps


def _code_block(start: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", _readme(), re.S)
    hits = [b for b in blocks if b.startswith(start)]
    assert len(hits) == 1, start
    return hits[0]


def test_api_block_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(_code_block("import openmm_sedim as sedim\n\ncfg"), "README.md", "exec"), {})
    out = capsys.readouterr().out.split("\n")
    assert out[0].split()[1:] == ["11", "200.0"]  # frames, sim_time of the first run


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_viewer_block_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cfg = load_config(preset_path("default"), {"run": {"time": 60.0, "report_interval": 30.0}})
    run_job(cfg, "runs/default", progress=False, plot=False, log=lambda m: None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exec(compile(_code_block("import MDAnalysis"), "README.md", "exec"), {})
    out = capsys.readouterr().out.strip().split("\n")
    assert out[-1] == "(3, 31, 3)"
    first = np.array(out[0].split("[", 1)[1].rstrip("]").split(), dtype=float)
    assert np.allclose(first, [-15.0, 0.0, 0.0], atol=1e-5)  # bead 0 at t = 0, in b
