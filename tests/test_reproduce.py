"""``openmm-sedim reproduce`` on a reduced grid: the report's structure and report.json's keys.

The grid is the quick one cut down to N = 11 beads and runs of a few hundred time units
(about a minute): the numbers are not the paper's, the code paths are those of --quick.
"""

from __future__ import annotations

import dataclasses
import json
import os

import pytest

from openmm_sedim.app import cli
from openmm_sedim.app import reproduce as rp

CI_GRID = dataclasses.replace(
    rp.QUICK, name="ci", beads=11, threshold_rtol=2e-2, B1_guess=1700.0, B2_guess=3000.0,
    readings=("baseline", "L = N b", "cosine bending"), b2_readings=(), amp_B=(195.0,),
    helix_B=(8000.0,), helix_seeds=1, noisy_t_min=300.0, noisy_t_max=600.0, fixed_chi2z=(1.0,),
    fixed_d_over_L=(5.0, 10.0), delta_beads=(11, 21), delta_d_over_L=(6.0, 10.0), pair_B=(195.0,),
    pair_d_over_L=(4.0,), pair_t_relax=300.0, pair_t_window=100.0, rot_eps=(0.2,), rot_d0=(20.0,),
    rot_t_end=300.0, rot_interval=50.0, tri_layouts=("stack",), tri_t_end=300.0, tri_interval=50.0,
)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    rep = rp.reproduce(out, grid=CI_GRID)
    return out, rep


def test_report_json_has_the_keys(report):
    out, rep = report
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk == json.loads(json.dumps(on_disk))
    for key in rp.REPORT_KEYS:
        assert key in on_disk, key
    assert on_disk["B1_star_bracket"][0] <= on_disk["B1_star"] <= on_disk["B1_star_bracket"][1]
    assert on_disk["conventions"]["grid"] == "ci" and on_disk["conventions"]["quick"] is True
    assert len(on_disk["git_commit"]) in (0, 40)
    r = {x["name"]: x for x in on_disk["readings"]}
    assert r["L = N b"]["B1_star"] == pytest.approx(r["baseline"]["B1_star"] * (11 / 10) ** 2, rel=1e-12)
    assert {"start", "min", "end"} <= set(on_disk["rotated_pair_theta_deg"][0])
    assert on_disk["three_filament_regimes"][0]["regime"] in ("periodic bundle", "stationary bundle", "late bundle",
                                                            "one left behind", "separation")


def test_report_markdown_sections_tables_and_figures(report):
    out, rep = report
    md = (out / "REPORT.md").read_text()
    assert "QUICK REPORT" in md
    for heading in ("## Conventions", "## 1. One filament", "### Hypothesis 1", "## 2. Two fixed shapes",
                    "### Hypothesis 2", "## 3. Two flexible filaments", "## 4. Three filaments"):
        assert heading in md, heading
    assert md.count("| claim | paper | ours") == 4
    for rel in rep["figures"].values():
        assert f"]({rel})" in md and os.path.getsize(out / rel) > 1000
    assert md == rp.render_markdown(json.loads((out / "report.json").read_text()))


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert cli.main(["reproduce", "--out", str(f), "--quick"]) == cli.EXIT_USAGE
    assert "--out" in capsys.readouterr().err
    assert cli.main(["reproduce"]) == cli.EXIT_USAGE
    with pytest.raises(Exception, match="readings"):
        rp.reproduce(tmp_path / "r", grid=dataclasses.replace(CI_GRID, readings=("nope",)))
    assert not (tmp_path / "r").exists()
