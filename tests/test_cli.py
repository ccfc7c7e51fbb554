"""The ``openmm-sedim`` command line: runs, config files, and the errors users make."""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from openmm_sedim.config import params
from openmm_sedim.app.cli import main
from openmm_sedim.model.modes import mode_amplitudes

FAST = ["--set", "run.time=1", "--set", "run.report_interval=0.5", "--no-progress", "--no-plot"]


@pytest.fixture
def cli(capsys):
    """``cli(*argv)`` → (exit code, stdout, stderr), in process."""

    def call(*argv):
        code = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return code, out, err

    return call


def _frames(run_dir):
    with h5py.File(os.path.join(run_dir, "trajectory.h5md"), "r") as f:
        return f["particles/all/position/time"][:]


def test_default_run_short(cli, tmp_path):
    out = tmp_path / "d"
    code, stdout, err = cli("run", "--out", out, *FAST)
    assert code == 0, err
    assert "final chi2z" in stdout and "t = 1" in stdout
    np.testing.assert_allclose(_frames(out), [0.0, 0.5, 1.0], atol=1e-12)
    cfg = params.load_config(out / "config.toml")
    assert cfg == params.Config().replace("run", time=1.0, report_interval=0.5)


def test_true_builtin_default(cli, tmp_path, monkeypatch):
    """``openmm-sedim run`` with nothing else (≈ 2–4 s): runs/default, 101 frames to
    t = 3000, shape.png, and the filament bends into the stationary planar U: its final χ₂,z is
    that of the relaxed U at B = 1000, 21.405848 (``stability.relax_planar(1000.0)``, velocities
    rigid to 1e-7; the run at t = 3000 measured 21.405847), to 1e-4."""
    monkeypatch.chdir(tmp_path)
    code, stdout, err = cli("run", "--no-progress")
    assert code == 0, err
    run = tmp_path / "runs" / "default"
    for name in ("config.toml", "topology.pdb", "trajectory.dcd", "trajectory.h5md", "shape.png"):
        assert (run / name).is_file(), name
    t = _frames(run)
    assert len(t) == 101 and t[-1] == 3000.0
    chi = float(stdout.split("final chi2z = [")[1].split("]")[0])
    assert chi == pytest.approx(21.41, abs=0.005)  # printed with 4 digits
    with h5py.File(run / "trajectory.h5md", "r") as f:
        last = f["particles/all/position/value"][-1]
    assert float(mode_amplitudes(last, 31)[0, 2, 2]) == pytest.approx(21.405848, abs=1e-4)
    assert params.load_config(run / "config.toml") == params.Config()


def test_config_file_run(cli, tmp_path):
    cfg = tmp_path / "two.toml"
    cfg.write_text(
        "[model]\nbeads = 9\nfilaments = 2\nfield = 2000.0\n"
        "[initial]\nseparation = 4.0\n"
        "[integrator]\nmethod = \"euler\"\ndt = 0.002\n"
        "[run]\ntime = 0.1\nreport_interval = 0.05\n"
    )
    code, stdout, err = cli("run", cfg, "--out", tmp_path / "o", "--no-progress", "--no-plot")
    assert code == 0, err
    loaded = params.load_config(tmp_path / "o" / "config.toml")
    assert loaded.model.filaments == 2 and loaded.integrator.method == "euler"
    assert len(_frames(tmp_path / "o")) == 3
    # --set wins over the file
    code, _, err = cli("run", cfg, "--out", tmp_path / "o2", "--set", "model.field=50", "--no-progress", "--no-plot")
    assert code == 0, err
    assert params.load_config(tmp_path / "o2" / "config.toml").model.field == 50.0


# (TOML text, the key the error must name)
BAD_CONFIGS = [
    ("[model]\nbeads = 2\n", "model.beads"),
    ("[model]\nbead = 31\n", "model.bead"),
    ("[modle]\nbeads = 31\n", "modle"),
    ("[model]\nfield = \"big\"\n", "model.field"),
    ("[model]\nfield = nan\n", "model.field"),
    ("[model]\nfield = -1.0\n", "model.field"),
    ("[integrator]\ndt = 0.0\n", "integrator.dt"),
    ("[integrator]\nmethod = \"rk4\"\n", "integrator.method"),
    ("[hydrodynamics]\nmobility = \"stokes\"\n", "hydrodynamics.mobility"),
    ("[run]\ntime = 1.0\nreport_interval = 2.0\n", "run.report_interval"),
    ("[noise]\nkT = 1.0\n[hydrodynamics]\nmobility = \"oseen\"\n", "noise.kT"),
    ("[model]\nbeads = [\n", "CONFIG"),  # not TOML
]


@pytest.mark.parametrize("text,key", BAD_CONFIGS, ids=[k for _, k in BAD_CONFIGS])
def test_bad_config_exit_2_names_key(cli, tmp_path, text, key):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    code, _, err = cli("run", p, "--out", tmp_path / "o", "--no-progress", "--no-plot")
    assert code == 2
    assert key in err
    assert "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing written before validation


@pytest.mark.parametrize("setting,key", [
    ("modelfield=3", "--set"),
    ("model.field", "--set"),
    ("model=3", "--set"),
    ("a.b.c=1", "--set"),
    ("model.beads=two", "model.beads"),
    ("model.nope=1", "model.nope"),
])
def test_bad_set(cli, tmp_path, setting, key):
    code, _, err = cli("run", "--out", tmp_path / "o", "--set", setting, "--no-progress")
    assert code == 2 and key in err and "Traceback" not in err


def test_unknown_preset_lists_the_known(cli, tmp_path):
    code, _, err = cli("run", "--preset", "nosuch", "--out", tmp_path / "o")
    assert code == 2 and "--preset" in err and "nosuch" in err and "default" in err
    assert "Traceback" not in err


def test_presets_command(cli):
    code, out, _ = cli("presets")
    assert code == 0 and "default" in out


@pytest.mark.parametrize("argv", [[], ["fly"], ["run", "--bogus"]])
def test_usage_errors(cli, argv):
    code, _, err = cli(*argv)
    assert code == 2 and "Traceback" not in err


def test_missing_config_file_and_existing_run(cli, tmp_path):
    code, _, err = cli("run", tmp_path / "none.toml", "--out", tmp_path / "o")
    assert code == 2 and "none.toml" in err
    code, _, err = cli("run", "--out", tmp_path / "o", *FAST)
    assert code == 0, err
    code, _, err = cli("run", "--out", tmp_path / "o", *FAST)  # refuses to overwrite
    assert code == 2 and "--out" in err and "--force" in err
    code, _, err = cli("run", "--out", tmp_path / "o", "--force", *FAST)
    assert code == 0, err


def test_blow_up_exit_3(cli, tmp_path):
    """Explicit Euler at 2.5× its stability limit (RPY, k_b = 100: dt* ≈ 0.019)."""
    code, _, err = cli("run", "--out", tmp_path / "o", "--set", "integrator.method=\"euler\"",
                       "--set", "integrator.dt=0.05",
                       "--set", "run.time=5", "--set", "run.report_interval=0.1", "--no-progress", "--no-plot")
    assert code == 3
    assert "Traceback" not in err and "t = " in err


def test_console_script_bad_config_no_traceback(tmp_path):
    """The real process: exit status 2, one error line naming the key."""
    p = tmp_path / "bad.toml"
    p.write_text("[model]\nbeads = 1\n")
    r = subprocess.run([sys.executable, "-m", "openmm_sedim", "run", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=120)
    assert r.returncode == 2
    assert "model.beads" in r.stderr and "Traceback" not in r.stderr


def test_refused_initial_state_exit_2_nothing_written(cli, tmp_path):
    """An initial state the run would stop at in its first step: exit 2 naming the key that
    places it (overlap: initial.separation; a stretched bond in a .npy: initial.positions)."""
    out = tmp_path / "o"
    code, _, err = cli("run", "--out", out, "--set", "model.filaments=2", "--set", "initial.separation=0.5",
                       "--set", "model.yukawa_strength=0", "--set", "run.min_distance=0.9", "--no-progress", "--no-plot")
    assert code == 2 and "error: initial.separation: filaments 0 and 1 overlap at the start" in err, err
    assert not out.exists()
    pos = np.zeros((11, 3))
    pos[:, 0] = np.arange(11.0)
    pos[6:, 0] += 4.0  # bond 5-6 of length 5 b
    np.save(tmp_path / "p.npy", pos)
    code, _, err = cli("run", "--out", out, "--set", "model.beads=11", "--set", 'initial.layout="file"',
                       "--set", f'initial.positions="{tmp_path / "p.npy"}"', "--no-progress", "--no-plot")
    assert code == 2 and "error: initial.positions: bond 5–6 of filament 0" in err, err
    assert not out.exists()
