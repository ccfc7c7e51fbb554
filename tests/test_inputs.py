"""Input that used to be accepted and ignored, or crashed: each case is refused with exit
code 2 and a message naming the key(s), before anything is written; and the reliability of
the run directory (corrupt checkpoints, a second writer, crash-safe renames)."""

from __future__ import annotations

import builtins
import dataclasses
import os
import stat
import warnings
import zipfile

import numpy as np
import pytest
import tomli_w

from openmm_sedim.app import cli
from openmm_sedim.app.runner import resume_job, run_job
from openmm_sedim.config import params
from openmm_sedim.config.params import config_from_dict, load_config
from openmm_sedim.engine import dynamics
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.errors import ConfigError
from openmm_sedim.io import fileio
from openmm_sedim.io.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from openmm_sedim.io.runlock import LOCK_NAME, run_directory_lock
from openmm_sedim.model.build import build_model
from openmm_sedim.model.initial import straight_filament

TINY = {"model": {"beads": 7, "filaments": 2}, "initial": {"separation": 6.0},
        "run": {"time": 0.2, "report_interval": 0.1, "checkpoint_interval": 2}}
QUIET = ["--no-progress", "--no-plot"]


def _main(capsys, *argv):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return rc, err


def _toml(tmp_path, d, name="c.toml"):
    p = tmp_path / name
    p.write_text(tomli_w.dumps(d))
    return p


def _refused(capsys, tmp_path, d, *keys, extra=()):
    """Run ``d`` through the CLI: exit 2, every key named, no run directory created."""
    out = tmp_path / "run"
    rc, err = _main(capsys, "run", _toml(tmp_path, d), "--out", out, *QUIET, *extra)
    assert rc == 2, err
    for k in keys:
        assert k in err, (k, err)
    assert not out.exists(), os.listdir(out)
    return err


# ------------------------------------------------------------------ 1. positions without layout = "file"
def test_positions_without_file_layout_is_refused(tmp_path, capsys):
    err = _refused(capsys, tmp_path, {"initial": {"positions": "does_not_exist.npy"}}, "initial.positions", "initial.layout")
    assert "file" in err


@pytest.mark.parametrize("key,value", [("separation", 3.0), ("rotation", 10.0), ("offset", [[0, 0]])])
def test_file_layout_refuses_straight_layout_keys(tmp_path, capsys, key, value):
    np.save(tmp_path / "x.npy", straight_filament(31))
    _refused(capsys, tmp_path, {"initial": {"layout": "file", "positions": "x.npy", key: value}},
             f"initial.{key}", "initial.layout")


def test_file_layout_round_trips_without_ignored_keys(tmp_path):
    np.save(tmp_path / "x.npy", straight_filament(31))
    cfg = load_config(_toml(tmp_path, {"initial": {"layout": "file", "positions": "x.npy"}}))
    assert set(cfg.to_dict()["initial"]) == {"layout", "positions"}
    assert "positions" not in config_from_dict({}).to_dict()["initial"]
    assert config_from_dict(params.tomllib.loads(cfg.to_toml())) == cfg


# ------------------------------------------------------------------ 2. [[filament]] with [initial] keys
@pytest.mark.parametrize("key,value", [("separation", 10.0), ("rotation", 15.0), ("offset", [[0, 0], [1, 1]]),
                                       ("layout", "straight")])
def test_filament_tables_refuse_initial_keys(tmp_path, capsys, key, value):
    d = {"filament": [{"center": [0, 0, 0]}, {"center": [0, 0, -20]}], "initial": {key: value}, "run": TINY["run"]}
    _refused(capsys, tmp_path, d, f"initial.{key}", "[[filament]]")


def test_filament_config_toml_has_no_initial_section():
    cfg = config_from_dict({"filament": [{"center": [0, 0, 0]}]})
    assert "initial" not in cfg.to_dict()
    assert config_from_dict(params.tomllib.loads(cfg.to_toml())) == cfg


# ------------------------------------------------------------------ 3. resume with keys it cannot honour
@pytest.fixture
def finished_run(tmp_path):
    out = str(tmp_path / "run")
    run_job(config_from_dict({**TINY, "noise": {"amplitude": 1e-6, "seed": 3}}), out, progress=False, plot=False,
            log=lambda m: None)
    return out


@pytest.mark.parametrize("setting,key", [
    ("noise.seed=4", "noise.seed"),
    ("initial.separation=9.0", "initial.separation"),
    ("initial.rotation=30.0", "initial.rotation"),
    ("model.beads=9", "model.beads"),
    ("run.report_interval=0.05", "run.report_interval"),
    ("run.time=0.1", "run.time"),
])
def test_resume_refuses_what_it_cannot_honour(finished_run, capsys, setting, key):
    before = open(os.path.join(finished_run, "config.toml")).read()
    rc, err = _main(capsys, "run", "--resume", finished_run, "--set", setting, *QUIET)
    assert rc == 2, err
    assert key in err and "resume" in err
    assert open(os.path.join(finished_run, "config.toml")).read() == before


def test_resume_honours_and_records_a_longer_run(finished_run, capsys):
    rc, err = _main(capsys, "run", "--resume", finished_run, "--set", "run.time=0.3", "--set", "noise.amplitude=2e-6", *QUIET)
    assert rc == 0, err
    cfg = load_config(os.path.join(finished_run, "config.toml"))
    assert cfg.run.time == 0.3 and cfg.noise.amplitude == 2e-6 and cfg.noise.seed == 3


def test_resume_refuses_changed_filament_tables(tmp_path, capsys):
    out = str(tmp_path / "run")
    d = {"model": {"beads": 7}, "filament": [{"center": [0, 0, 0]}, {"center": [0, 0, -10]}], "run": TINY["run"]}
    run_job(config_from_dict(d), out, progress=False, plot=False, log=lambda m: None)
    rc, err = _main(capsys, "run", "--resume", out, "--set", "filament=[{center = [0, 0, 0]}, {center = [0, 0, -12]}]", *QUIET)
    assert rc == 2 and "filament" in err, err


# ------------------------------------------------------------------ 4. κ = 0 with B > 0
def test_zero_bending_with_field_is_refused(tmp_path, capsys):
    err = _refused(capsys, tmp_path, {"model": {"bending": 0.0, "field": 100.0}}, "model.bending", "model.field")
    assert "κ" in err


# ------------------------------------------------------------------ 5. the mobility method
def test_auto_never_builds_a_dense_matrix_for_a_long_filament(monkeypatch):
    """A single filament uses the matrix-free product under ``auto`` (short ones too: the
    direct solve builds its own H_kk for the Jacobian); only bodies need the dense H."""
    n = dynamics.LONG_FILAMENT_BEADS
    assert dynamics.choose_product("auto", 31, 1, False) is False
    assert dynamics.choose_product("auto", n, 1, False) is False
    assert dynamics.choose_product("auto", 31, 1, True) is True
    cfg = config_from_dict({"model": {"beads": n}, "integrator": {"method": "euler", "dt": 1e-3},
                            "run": {"time": 1e-3, "report_interval": 1e-3}})
    sim = SedimentationSimulation(build_model(cfg))

    def no_dense(*a, **k):
        raise AssertionError("dense mobility built")

    monkeypatch.setattr(dynamics.mob, "mobility_matrix", no_dense)
    sim.dynamics.velocity(sim.positions)


def test_explicit_method_overridden_for_bodies_warns():
    cfg = config_from_dict({"model": {"beads": 7}, "hydrodynamics": {"method": "numba"},
                            "filament": [{"shape": "frozen", "center": [0, 0, 0]}]})
    with pytest.warns(RuntimeWarning, match="hydrodynamics.method = 'numba' is overridden"):
        SedimentationSimulation(build_model(cfg))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SedimentationSimulation(build_model(config_from_dict({"model": {"beads": 7},
                                                              "filament": [{"shape": "frozen"}]})))


def test_auto_refuses_a_large_dense_matrix_for_bodies(tmp_path, capsys):
    n = dynamics.LONG_FILAMENT_BEADS
    err = _refused(capsys, tmp_path, {"model": {"beads": n}, "filament": [{"shape": "rigid"}],
                                      "run": {"time": 0.01, "report_interval": 0.01}}, "hydrodynamics.method", "dense")
    assert "MB" in err


# ------------------------------------------------------------------ 6. overlapping initial filaments
def test_overlapping_frozen_filaments_are_refused(tmp_path, capsys):
    d = {"filament": [{"shape": "frozen", "center": [0, 0, 0]}, {"shape": "frozen", "center": [5, 0, 0]}],
         "run": {"time": 1.0, "report_interval": 0.5}}
    err = _refused(capsys, tmp_path, d, "filament[1].center", "filaments 0 and 1", "run.min_distance")
    assert "bead 5 of filament 0 and bead 0 of filament 1" in err


def test_coincident_flexible_filaments_are_refused(tmp_path, capsys):
    err = _refused(capsys, tmp_path, {"model": {"filaments": 3}, "initial": {"separation": 0.0}},
                   "initial.separation", "filaments 0 and 1", "0 b apart")
    assert "NaN" not in err


def test_bond_lengths_of_a_file_are_checked(tmp_path, capsys):
    pos = straight_filament(31)
    pos[20:] += [0.9, 0, 0]  # bond 19–20 of length 1.9 b
    np.save(tmp_path / "x.npy", pos)
    _refused(capsys, tmp_path, {"initial": {"layout": "file", "positions": "x.npy"}},
             "initial.positions", "bond 19–20 of filament 0", "1.9 b", "run.max_bond_strain")
    np.save(tmp_path / "x.npy", straight_filament(31) * 1.0001)  # strain 1e-4: a valid start
    assert build_model(load_config(_toml(tmp_path, {"initial": {"layout": "file", "positions": "x.npy"}})))


# ------------------------------------------------------------------ 7. optional dependencies first
def test_fmm_without_fmm3dpy_is_refused_before_output(tmp_path, capsys, monkeypatch):
    real = builtins.__import__

    def no_fmm(name, *a, **k):
        if name == "fmm3dpy":
            raise ImportError("No module named 'fmm3dpy'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_fmm)
    err = _refused(capsys, tmp_path, {"hydrodynamics": {"method": "fmm"}}, "hydrodynamics.method", "pip install fmm3dpy")


# ------------------------------------------------------------------ 8. corrupt checkpoints
def _corrupt(path, how):
    data = open(path, "rb").read()
    if how == "truncated":
        open(path, "wb").write(data[: len(data) // 2])
    elif how == "empty":
        open(path, "wb").write(b"")
    elif how == "garbage":
        open(path, "wb").write(os.urandom(len(data)))
    elif how == "no_meta":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("positions.npy", b"\x93NUMPY")


@pytest.mark.parametrize("how", ["truncated", "empty", "garbage", "no_meta"])
def test_corrupt_checkpoint_resume_exits_2(finished_run, capsys, how):
    _corrupt(os.path.join(finished_run, CHECKPOINT_NAME), how)
    rc, err = _main(capsys, "run", "--resume", finished_run, *QUIET)
    assert rc == 2, err
    assert "--resume" in err and CHECKPOINT_NAME in err


def test_crash_during_checkpoint_write_keeps_the_previous(finished_run, monkeypatch):
    path = os.path.join(finished_run, CHECKPOINT_NAME)
    good = load_checkpoint(path)

    def crash(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", crash)
    with pytest.raises(OSError):
        save_checkpoint(path, {**good, "time": 99.0}, good["config_toml"], "periodic")
    again = load_checkpoint(path)
    assert again["time"] == good["time"] and np.array_equal(again["positions"], good["positions"])
    assert [p for p in os.listdir(finished_run) if ".tmp" in p] == []


# ------------------------------------------------------------------ 9. one writer per run directory
def test_second_writer_is_refused(finished_run, capsys):
    h5 = os.path.join(finished_run, "trajectory.h5md")
    head = open(h5, "rb").read(64)
    with run_directory_lock(finished_run):
        rc, err = _main(capsys, "run", "--resume", finished_run, "--set", "run.time=0.4", *QUIET)
        assert rc == 2 and "another process" in err and "--resume" in err, err
        rc, err = _main(capsys, "run", "--out", finished_run, "--force", "--set", "run.time=0.1",
                        "--set", "run.report_interval=0.1", *QUIET)
        assert rc == 2 and "another process" in err, err
    assert open(h5, "rb").read(64) == head  # neither the SWMR flags nor anything else touched
    assert os.path.exists(os.path.join(finished_run, CHECKPOINT_NAME))
    rc, err = _main(capsys, "run", "--resume", finished_run, "--set", "run.time=0.3", *QUIET)
    assert rc == 0, err  # released: the next writer goes ahead


def test_lock_is_held_during_a_run(tmp_path):
    out = str(tmp_path / "run")
    seen = []

    def log(msg):
        if not seen:
            with pytest.raises(ConfigError, match="another process"):
                with run_directory_lock(out):
                    pass
            seen.append(msg)

    run_job(config_from_dict(TINY), out, progress=False, plot=False, log=log)
    assert seen and os.path.exists(os.path.join(out, LOCK_NAME))


# ------------------------------------------------------------------ 10. atomic_path
def test_atomic_path_keeps_the_umask_and_fsyncs_the_directory(tmp_path, monkeypatch):
    synced = []
    real_fsync = os.fsync

    def fsync(fd):
        synced.append(stat.S_ISDIR(os.fstat(fd).st_mode))
        real_fsync(fd)

    def umask(mask):
        raise AssertionError("the process umask must not change")

    old = os.umask(0o027)
    try:
        monkeypatch.setattr(os, "umask", umask)
        monkeypatch.setattr(os, "fsync", fsync)
        target = tmp_path / "f.txt"
        fileio.write_text_atomic(str(target), "hello")
    finally:
        monkeypatch.undo()
        os.umask(old)
    assert target.read_text() == "hello"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert True in synced  # the directory, after the rename


# ------------------------------------------------------------------ 11. small ones
@pytest.mark.parametrize("flag", ["--no-plot", "--no-plots"])
def test_no_plots_spelling_everywhere(tmp_path, capsys, flag):
    out = tmp_path / "run"
    rc, err = _main(capsys, "run", _toml(tmp_path, TINY), "--out", out, "--no-progress", flag)
    assert rc == 0, err
    assert not (out / "shape.png").exists()
    rc, err = _main(capsys, "analyze", out, flag)
    assert rc == 0, err
    assert not [p for p in os.listdir(out) if p.endswith(".png")]


@pytest.mark.parametrize("section,key,text,canonical", [
    ("hydrodynamics", "mobility", "RPY", "rpy"), ("run", "platform", "cpu", "CPU"),
    ("run", "platform", "reference", "Reference"), ("integrator", "method", "Euler", "euler"),
    ("initial", "layout", "STRAIGHT", "straight"),
])
def test_choices_are_case_insensitive(section, key, text, canonical):
    cfg = config_from_dict({section: {key: text}})
    assert getattr(getattr(cfg, section), key) == canonical


def test_rotation_count_message_for_one_filament():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"initial": {"rotation": [1.0, 2.0]}})
    assert "needs one number, got 2" in str(e.value) and "1 numbers" not in str(e.value)


def test_uncreatable_out_is_an_io_error(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    rc, err = _main(capsys, "run", _toml(tmp_path, TINY), "--out", tmp_path / "file" / "run", *QUIET)
    assert rc == cli.EXIT_IO == 1, err
    assert "--out" in err and "I/O error" in err


def test_method_doc_states_the_limit():
    """The generated reference quotes the engine's limit (config cannot import the engine)."""
    doc = {f.name: f.metadata["doc"] for f in dataclasses.fields(params.HydroParams)}
    assert f"{dynamics.LONG_FILAMENT_BEADS} beads" in doc["method"]


def test_scalar_rotation_error_names_the_key():
    with pytest.raises(ConfigError) as e:
        config_from_dict({"initial": {"rotation": float("nan")}})
    assert e.value.key == "initial.rotation"


@pytest.mark.parametrize("d,keys", [
    ({"initial": {"separation": 30.0}}, ("initial.separation", "model.filaments")),
    ({"noise": {"seed": 7}}, ("noise.seed", "noise.amplitude", "noise.kT")),
    ({"model": {"filaments": 2, "yukawa_strength": 0.0, "yukawa_cutoff": 4.0}}, ("model.yukawa_cutoff", "model.yukawa_strength")),
])
def test_keys_without_effect_exit_2_writing_nothing(capsys, tmp_path, d, keys):
    _refused(capsys, tmp_path, d, *keys)

