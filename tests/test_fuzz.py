"""Fuzzing the config loader and the CLI with hypothesis (derandomized: the same examples in CI).

Contract under test:
* ``config_from_dict`` / ``load_config`` return a Config or raise ConfigError whose
  ``key`` names the offending key (dotted, as in the input) — never another exception;
* every valid generated config builds and runs (a few steps; a BlowUpError is a
  legitimate end, ConfigError only for environment-dependent keys);
* ``cli.main(argv)`` returns 0, 2 or 3 and never prints a traceback; exit 2 names
  the argument or key;
* the classics: bad counts, NaN/inf, strings for numbers, unknown sections/keys,
  missing/unreadable/directory config files, --out that is a file or already holds a run.
"""

from __future__ import annotations

import builtins
import dataclasses
import math
import os
import shutil
import tempfile
import warnings

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from openmm_sedim.app import cli
from openmm_sedim.config import params
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.errors import BlowUpError, ConfigError
from openmm_sedim.model.build import build_model

FUZZ = settings(max_examples=1000, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])

# small valid values (so a valid config runs in milliseconds)
f = st.floats
VALID = {
    "model": {"beads": st.integers(3, 12), "filaments": st.integers(1, 3), "field": f(0, 3000), "bond_stiffness": f(10, 1000),
              "bending": f(0.1, 10), "yukawa_strength": f(0, 5), "yukawa_screening": f(0.5, 5), "yukawa_cutoff": f(1, 10)},
    "hydrodynamics": {"mobility": st.sampled_from(["rpy", "oseen", "free"]), "method": st.sampled_from(["auto", "dense"])},
    "noise": {"amplitude": f(0, 1e-3), "kT": st.one_of(st.just(0.0), f(0, 1e-2)), "seed": st.integers(0, 2**63 - 1)},
    "integrator": {"method": st.sampled_from(["rosenbrock", "euler"]), "dt": f(1e-3, 1e-2), "tolerance": f(1e-5, 1e-2),
                   "dt_min": f(1e-9, 1e-6), "dt_max": f(0.1, 100)},
    "run": {"time": f(0.05, 0.1), "report_interval": f(0.01, 0.06), "platform": st.sampled_from(["Reference", "CPU"]),
            "threads": st.integers(0, 2), "checkpoint_interval": st.integers(0, 5), "max_bond_strain": f(0.1, 10),
            "min_distance": f(0, 0.5)},
    "initial": {"layout": st.just("straight"), "separation": f(5, 100),
                "rotation": st.one_of(f(-180, 180), st.lists(f(-180, 180), max_size=1), st.lists(f(-180, 180), max_size=3)),
                "offset": st.one_of(st.just([]), st.lists(st.lists(f(-10, 10), min_size=2, max_size=2), max_size=3))},
}
# values that are wrong somewhere (not necessarily for every key)
BAD = st.one_of(
    st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.integers(-10**6, 0), f(-1e300, -1e-300),
    f(1e9, 1e300), st.text(max_size=6), st.sampled_from(["1", "1.0", "nan", "rpy", "", "true"]), st.booleans(),
    st.lists(st.integers(-3, 3), max_size=3), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.integers(-2**63, 2**63 - 1),
)
NAME = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=8)


@st.composite
def config_dicts(draw):
    """Half of the configs draw only small valid values (they may still fail a cross-key check),
    the other half mix in wrong types, NaN, infinities, bad counts, unknown keys and sections."""
    d = {}
    clean = draw(st.booleans())
    for sec, keys in VALID.items():
        if draw(st.integers(0, 4)) == 0:
            continue
        table = {}
        for k, strat in keys.items():
            r = draw(st.integers(0, 9))
            if r < 3:
                continue
            table[k] = draw(BAD) if (r == 9 and not clean) else draw(strat)
        if not clean and draw(st.integers(0, 20)) == 0:
            table[draw(NAME)] = draw(BAD)  # unknown key
        if not clean and draw(st.integers(0, 30)) == 0:
            table = draw(BAD)  # a section that is not a table
        d[sec] = table
    if not clean and draw(st.integers(0, 20)) == 0:
        d[draw(NAME)] = {}  # unknown section
    if draw(st.integers(0, 12)) == 0:
        n = draw(st.integers(0, 3))
        d["filament"] = [{"shape": draw(st.sampled_from(["flexible", "frozen", "rigid", "soft"])),
                          "chi2z": draw(st.one_of(f(-2, 2), BAD)),
                          "center": [0.0, 0.0, -30.0 * i]} for i in range(n)]
        if draw(st.booleans()):
            d.get("model", {}).pop("filaments", None) if isinstance(d.get("model"), dict) else None
    return d


def _keys_of(d, prefix=""):
    """Every dotted key (and section) a ConfigError may name for input ``d``."""
    out = {"config", "CONFIG"}
    for k, v in d.items():
        name = f"{prefix}{k}"
        out.add(name)
        if isinstance(v, dict):
            out |= _keys_of(v, name + ".")
        elif isinstance(v, list):
            for i, x in enumerate(v):
                out.add(f"{name}[{i}]")
                if isinstance(x, dict):
                    out |= _keys_of(x, f"{name}[{i}].")
                elif isinstance(x, list):
                    out |= {f"{name}[{i}][{j}]" for j in range(len(x))}
    for sec, cls in params.SECTIONS.items():  # cross-key checks may name a key that took its default
        out |= {f"{sec}.{fl.name}" for fl in dataclasses.fields(cls)}
    return out


def _check_error(exc: ConfigError, d: dict):
    assert isinstance(exc.key, str) and exc.key, exc
    assert exc.key in _keys_of(d), f"{exc.key!r} not among the input's keys: {exc}"
    assert str(exc).startswith(f"{exc.key}: ") and len(exc.message) > 5


def _run_a_few_steps(config):
    """A valid config builds and takes a few steps (blow-ups are a legitimate outcome)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim = SedimentationSimulation(build_model(config))
            sim.step(3)
    except BlowUpError as exc:
        assert exc.cause in ("nan", "bond_strain", "overlap", "mobility_indefinite", "dt_min")
    except ConfigError as exc:  # environment-dependent (platform) or an initial state problem
        assert exc.key in ("run.platform", "initial.positions", "initial.offset", "filament"), exc


@FUZZ
@given(config_dicts())
def test_config_from_dict_never_crashes(d):
    try:
        config = params.config_from_dict(d)
    except ConfigError as exc:
        event("invalid")
        _check_error(exc, d)
        return
    event("valid: runs")
    assert config.to_dict()["model"]["beads"] >= 3
    assert params.config_from_dict(config.to_dict()) == config  # resolved config round-trips
    _run_a_few_steps(config)


# ---------------------------------------------------------------------- TOML files and the CLI
_TMP = tempfile.mkdtemp(prefix="sedim-fuzz-")
FILES = {}


def _file(name, content: bytes | None):
    p = os.path.join(_TMP, name)
    if content is not None and not os.path.exists(p):
        with open(p, "wb") as fh:
            fh.write(content)
    return p


def _tiny():
    return {"model": {"beads": 5}, "run": {"time": 0.05, "report_interval": 0.05}}


FILES = {
    "valid": _file("valid.toml", tomli_w.dumps(_tiny()).encode()),
    "missing": os.path.join(_TMP, "missing.toml"),
    "directory": _TMP,
    "not_toml": _file("bad.toml", b"[model\nbeads = = 3\n"),
    "binary": _file("bin.toml", bytes(range(256))),
    "unknown_section": _file("unk.toml", b"[modle]\nbeads = 3\n"),
    "nan": _file("nan.toml", b"[model]\nfield = nan\n"),
    "string_count": _file("str.toml", b"[model]\nbeads = \"31\"\n"),
    "zero_count": _file("zero.toml", b"[model]\nfilaments = 0\n"),
}
OVERRIDE_KEYS = ["model.beads", "model.filaments", "model.field", "run.time", "run.report_interval", "noise.seed",
                 "integrator.dt", "hydrodynamics.mobility", "run.checkpoint_interval", "initial.separation", "modle.beads",
                 "model.bead", "model", "a.b.c", ""]
OVERRIDE_VALUES = st.one_of(
    st.sampled_from(["3", "5", "0", "-1", "nan", "inf", "-inf", "1e400", "\"31\"", "true", "[1, 2]", "{a = 1}", "rpy",
                     "\"rpy\"", "\"oseen\"", "0.05", "0.01", "", "=", "1" + "0" * 30]),
    st.text(alphabet="0123456789.e-+naif\"[]", max_size=6),
)


@st.composite
def argvs(draw):
    argv = [draw(st.sampled_from(["run"] * 8 + ["presets", "analyze", "rn", "--version"]))]
    if argv[0] != "run":
        if argv[0] == "analyze":
            argv.append(draw(st.sampled_from([FILES["missing"], _TMP])))
        return argv, None
    if draw(st.integers(0, 3)):
        argv.append(FILES[draw(st.sampled_from(["valid"] * 8 + sorted(FILES)))])
    if draw(st.integers(0, 6)) == 0:
        argv += ["--preset", draw(st.sampled_from(["default", "nope", ""]))]
    for _ in range(draw(st.sampled_from([0, 0, 0, 1, 1, 2, 3]))):
        if draw(st.integers(0, 5)) == 0:
            argv += ["--set", draw(st.text(max_size=10))]
        else:
            argv += ["--set", f"{draw(st.sampled_from(OVERRIDE_KEYS))}={draw(OVERRIDE_VALUES)}"]
    out_kind = draw(st.sampled_from(["fresh", "fresh", "fresh", "file", "existing_run", "none"]))
    if draw(st.integers(0, 4)) == 0:
        argv.append("--force")
    resume = draw(st.sampled_from([None] * 6 + ["existing_run", "fresh", "file"]))
    if draw(st.integers(0, 10)) == 0:
        argv.append(draw(st.sampled_from(["--bogus", "--out", "--set", "-x"])))
    # keep every run that is valid tiny: these come last, so they win over the generated overrides
    argv += ["--set", "model.beads=5", "--set", "run.time=0.05", "--set", "run.report_interval=0.05",
             "--no-progress", "--no-plot"]
    return argv, (out_kind, resume)


_RUN_DIR = None


def _existing_run():
    global _RUN_DIR
    if _RUN_DIR is None:
        _RUN_DIR = os.path.join(_TMP, "existing_run")
        assert cli.main(["run", FILES["valid"], "--out", _RUN_DIR, "--no-progress", "--no-plot"]) == 0
    return _RUN_DIR


def _materialise(argv, kinds, work):
    if kinds is None:
        return argv
    out_kind, resume = kinds
    paths = {"fresh": os.path.join(work, "out"), "file": FILES["valid"]}
    if out_kind == "existing_run" or resume == "existing_run":
        dst = os.path.join(work, "run")
        shutil.copytree(_existing_run(), dst)
        paths["existing_run"] = dst
    pre = []
    if out_kind != "none":
        pre += ["--out", paths[out_kind]]
    if resume is not None:
        pre += ["--resume", paths[resume]]
    return argv[:1] + pre + argv[1:]


@settings(max_examples=1000, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(argvs())
def test_cli_never_tracebacks(capsys, monkeypatch, args):
    argv, kinds = args
    work = tempfile.mkdtemp(dir=_TMP)
    monkeypatch.chdir(work)  # the default --out runs/<name> lands here
    try:
        argv = _materialise(argv, kinds, work)
        capsys.readouterr()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rc = cli.main(argv)
        out, err = capsys.readouterr()
        assert "Traceback" not in err + out
        assert rc in (0, 2, 3), (argv, rc, err)
        event(f"exit {rc}")
        if rc == 2:
            assert "error:" in err or argv == ["run"] or "usage" in err, (argv, err)
        if rc == 0 and argv[0] == "run":
            assert "frames" in out
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---------------------------------------------------------------------- the classics, one by one
def _cli(capsys, *argv):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = cli.main(list(argv))
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("name,key", [
    ("missing", "CONFIG"), ("directory", "CONFIG"), ("not_toml", "CONFIG"), ("binary", "CONFIG"),
    ("unknown_section", "modle"), ("nan", "model.field"), ("string_count", "model.beads"), ("zero_count", "model.filaments"),
])
def test_bad_config_files(tmp_path, capsys, name, key):
    rc, err = _cli(capsys, "run", FILES[name], "--out", str(tmp_path / "o"), "--no-progress")
    assert rc == 2 and f"error: {key}:" in err and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()  # nothing written before validation


def test_unreadable_config(tmp_path, capsys, monkeypatch):
    p = tmp_path / "secret.toml"
    p.write_text("[model]\n")
    p.chmod(0)
    real_open = builtins.open

    def deny(path, *a, **k):  # root reads mode-0 files, so deny explicitly
        if os.fspath(path) == str(p):
            raise PermissionError(13, "Permission denied", str(p))
        return real_open(path, *a, **k)

    monkeypatch.setattr(builtins, "open", deny)
    rc, err = _cli(capsys, "run", str(p), "--out", str(tmp_path / "o"))
    assert rc == 2 and "CONFIG" in err and "permission denied" in err


@pytest.mark.parametrize("text,key", [
    ("model.beads=-3", "model.beads"), ("model.beads=0", "model.beads"), ("model.filaments=nan", "model.filaments"),
    ("model.field=inf", "model.field"), ("model.field=\"big\"", "model.field"), ("model.field=true", "model.field"),
    ("run.time=[1]", "run.time"), ("modle.beads=3", "modle"), ("model.bead=3", "model.bead"), ("model", "--set"),
    ("a.b.c=1", "--set"), ("hydrodynamics.mobility=stokes", "hydrodynamics.mobility"),
])
def test_bad_overrides(tmp_path, capsys, text, key):
    rc, err = _cli(capsys, "run", FILES["valid"], "--out", str(tmp_path / "o"), "--set", text)
    assert rc == 2 and f"error: {key}:" in err and "allowed" in err or (rc == 2 and key == "--set" and "SECTION.KEY=VALUE" in err), err


def test_out_is_a_file_or_holds_a_run(tmp_path, capsys):
    rc, err = _cli(capsys, "run", FILES["valid"], "--out", FILES["valid"])
    assert rc == 2 and "--out" in err and "not a directory" in err
    out = str(tmp_path / "r")
    assert _cli(capsys, "run", FILES["valid"], "--out", out, "--no-progress", "--no-plot")[0] == 0
    rc, err = _cli(capsys, "run", FILES["valid"], "--out", out, "--no-progress", "--no-plot")
    assert rc == 2 and "already holds a run" in err and "--force" in err and "--resume" in err
    assert _cli(capsys, "run", FILES["valid"], "--out", out, "--force", "--no-progress", "--no-plot")[0] == 0
    assert _cli(capsys, "run", "--resume", out, "--no-progress", "--no-plot")[0] == 0  # already complete: no-op


@pytest.mark.parametrize("argv,key", [
    (["--resume", "{missing}"], "--resume"), (["--resume", "{file}"], "--resume"), (["--resume", "{empty}"], "--resume"),
    (["--resume", "{run}", "--force"], "--force"), (["--resume", "{run}", "{file}"], "CONFIG"),
    (["--resume", "{run}", "--preset", "default"], "--preset"), (["--resume", "{run}", "--out", "{empty}"], "--out"),
    (["--resume", "{nockpt}"], "--resume"),
])
def test_bad_resume(tmp_path, capsys, argv, key):
    run = str(tmp_path / "run")
    assert _cli(capsys, "run", FILES["valid"], "--out", run, "--no-progress", "--no-plot")[0] == 0
    nock = tmp_path / "nockpt"
    shutil.copytree(run, nock)
    os.unlink(nock / "checkpoint.npz")
    (tmp_path / "empty").mkdir()
    sub = {"{missing}": str(tmp_path / "nope"), "{file}": FILES["valid"], "{empty}": str(tmp_path / "empty"),
           "{run}": run, "{nockpt}": str(nock)}
    rc, err = _cli(capsys, "run", *[sub.get(a, a) for a in argv], "--no-progress", "--no-plot")
    assert rc == 2 and f"error: {key}:" in err and "Traceback" not in err, err


def test_argparse_errors_exit_2(capsys):
    for argv in (["run", "--bogus"], ["run", "--out"], ["frobnicate"], ["run", "--set"]):
        rc, err = _cli(capsys, *argv)
        assert rc == 2 and "error:" in err, (argv, err)


def test_huge_integer_is_a_config_error():
    """tomllib parses integers beyond float range; math.isfinite(int) used to overflow."""
    with pytest.raises(ConfigError):
        params.config_from_dict({"model": {"field": 10**400}})


# ---------------------------------------------------------------------- initial layouts, [[filament]], overlaps
def _min_cross_distance(pos, beads):
    """Independent brute-force smallest distance between beads of different filaments (inf for one)."""
    fil = np.arange(len(pos)) // beads
    d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
    d[fil[:, None] == fil[None, :]] = np.inf
    return float(d.min())


@st.composite
def layouts(draw):
    """A config of the initial state and the file it may name; returns (dict, expected outcome).

    The expected outcome is ``None`` (valid) or the set of keys one of which the refusal must name.
    """
    N, n = draw(st.integers(3, 8)), draw(st.integers(1, 3))
    d = {"model": {"beads": N, "filaments": n}, "run": {}}
    if n > 1:  # min_distance acts between filaments: refused for one
        d["run"]["min_distance"] = draw(st.sampled_from([0.0, 0.5, 2.0]))
    ini = {}
    layout = draw(st.sampled_from([None, "straight", "file", "FILE"]))
    if layout is not None:
        ini["layout"] = layout
    file_kind = draw(st.sampled_from([None, "valid", "stretched", "overlapping", "wrong_shape", "missing"]))
    if file_kind is not None:
        pos = np.concatenate([np.c_[np.arange(N) - (N - 1) / 2, np.zeros(N), np.full(N, -7.0 * k)] for k in range(n)])
        if file_kind == "stretched":
            pos[N // 2:] += [draw(st.floats(0.6, 3.0)), 0, 0]
        elif file_kind == "overlapping" and n > 1:
            pos[N:2 * N] = pos[:N] + [0, 0, draw(st.floats(0.0, 1.9))]
        elif file_kind == "wrong_shape":
            pos = pos[1:]
        path = os.path.join(_TMP, f"init-{N}-{n}-{file_kind}-{abs(hash(pos.tobytes()))}.npy")
        if file_kind != "missing":
            np.save(path, pos)
        ini["positions"] = path
    for key, strat in (("separation", f(0.0, 20.0)), ("rotation", st.one_of(f(-90, 90), st.lists(f(-90, 90), min_size=n, max_size=n))),
                       ("offset", st.lists(st.lists(f(-3, 3), min_size=2, max_size=2), min_size=n, max_size=n))):
        if draw(st.integers(0, 3)) == 0:
            ini[key] = draw(strat)
    tables = draw(st.integers(0, 3)) == 0
    if tables:
        gap = draw(st.sampled_from([0.0, 1.0, 3.0, 30.0]))
        d["filament"] = [{"shape": draw(st.sampled_from(["flexible", "frozen", "rigid"])), "center": [gap * k, 0.0, 0.0]}
                         for k in range(n)]
        d["model"].pop("filaments")
    if ini:
        d["initial"] = ini
    is_file = str(layout).lower() == "file"
    if tables and ini:
        return d, {f"initial.{k}" for k in ini}
    if "positions" in ini and not is_file:
        return d, {"initial.positions"}
    if is_file and "positions" not in ini:
        return d, {"initial.positions"}
    if is_file and set(ini) & {"separation", "rotation", "offset"}:
        return d, {f"initial.{k}" for k in ("separation", "rotation", "offset")}
    return d, "check the state"


@settings(max_examples=300, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(layouts())
def test_initial_layouts_refused_or_used(case):
    """Each initial-state key either takes effect or is refused naming it; overlaps and stretched
    bonds are refused before anything runs (checked against a brute-force distance)."""
    d, expected = case
    try:
        config = params.config_from_dict(d)
        model = build_model(config)
    except ConfigError as exc:
        _check_error(exc, d)
        if expected != "check the state":
            assert exc.key in expected, (exc, expected)
        else:
            assert exc.key in ("initial.positions", "initial.separation", "initial.rotation", "initial.offset") \
                or exc.key.startswith("filament["), exc
        event(f"refused: {exc.key}")
        return
    assert expected == "check the state", (d, expected)
    N, pos = model.beads, model.positions
    if config.run.min_distance > 0:
        assert _min_cross_distance(pos, N) >= config.run.min_distance
    if "positions" in d.get("initial", {}):
        assert np.array_equal(pos, np.load(d["initial"]["positions"]))  # the file is used
        strain = np.abs(np.linalg.norm(np.diff(pos.reshape(-1, N, 3), axis=1), axis=2) - 1.0)
        assert strain.max() <= config.run.max_bond_strain
    again = params.config_from_dict(params.tomllib.loads(config.to_toml()))
    assert again == config  # config.toml holds exactly the keys that took effect
    event("valid")


# ---------------------------------------------------------------------- resume with changed keys
RESUME_BASE = {"model": {"beads": 5, "filaments": 2}, "initial": {"separation": 6.0},
               "noise": {"amplitude": 1e-6, "seed": 5},
               "run": {"time": 0.1, "report_interval": 0.05, "checkpoint_interval": 2}}
# key → (values to try, honoured by a resume?)
RESUME_KEYS = {
    "noise.seed": (st.sampled_from([5, 6]), False), "initial.separation": (st.sampled_from([6.0, 8.0]), False),
    "initial.rotation": (st.sampled_from([[], [0.0, 10.0]]), False), "model.beads": (st.sampled_from([5, 6]), False),
    "run.report_interval": (st.sampled_from([0.05, 0.025]), False), "run.time": (st.sampled_from([0.05, 0.1, 0.15]), None),
    "noise.amplitude": (st.sampled_from([1e-6, 2e-6]), True), "model.field": (st.sampled_from([1000.0, 500.0]), True),
    "integrator.tolerance": (st.sampled_from([1e-4, 1e-5]), True), "hydrodynamics.mobility": (st.sampled_from(["rpy", "free"]), True),
}
_RESUME_RUN = None


@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(RESUME_KEYS)).flatmap(lambda k: st.tuples(st.just(k), RESUME_KEYS[k][0])))
def test_resume_with_changed_keys(capsys, change):
    """A resume honours a change (config.toml records it) or refuses it naming the key (config.toml untouched)."""
    global _RESUME_RUN
    key, value = change
    if _RESUME_RUN is None:
        _RESUME_RUN = os.path.join(_TMP, "resume_base")
        path = _file("resume_base.toml", tomli_w.dumps(RESUME_BASE).encode())
        assert cli.main(["run", path, "--out", _RESUME_RUN, "--no-progress", "--no-plots"]) == 0
    work = tempfile.mkdtemp(dir=_TMP)
    run = os.path.join(work, "run")
    shutil.copytree(_RESUME_RUN, run)
    try:
        before = open(os.path.join(run, "config.toml")).read()
        old = params.load_config(os.path.join(run, "config.toml"))
        sec, name = key.split(".")
        unchanged = params._plain(getattr(getattr(old, sec), name)) == value
        rc, err = _cli(capsys, "run", "--resume", run, "--set", f"{key}={tomli_w.dumps({'v': value})[4:].strip()}",
                       "--no-progress", "--no-plots")
        assert "Traceback" not in err
        honoured = RESUME_KEYS[key][1]
        if honoured is None:  # run.time: anything not before the checkpoint
            honoured = value >= old.run.time
        if unchanged or honoured:
            assert rc in (0, 3), err
            now = params.load_config(os.path.join(run, "config.toml"))
            assert params._plain(getattr(getattr(now, sec), name)) == value
            event("honoured")
        else:
            assert rc == 2 and f"error: {key}:" in err and "resume" in err, err
            assert open(os.path.join(run, "config.toml")).read() == before
            event("refused")
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---------------------------------------------------------------------- corrupt checkpoints
@settings(max_examples=40, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.sampled_from(["truncate", "flip", "zero_tail"]), st.floats(0.0, 1.0), st.integers(1, 255))
def test_corrupt_checkpoint_never_tracebacks(capsys, how, where, byte):
    """A damaged checkpoint.npz: the resume works (the damage missed what it reads) or exits 2 naming it."""
    work = tempfile.mkdtemp(dir=_TMP)
    run = os.path.join(work, "run")
    shutil.copytree(_existing_run(), run)
    try:
        path = os.path.join(run, "checkpoint.npz")
        data = bytearray(open(path, "rb").read())
        k = int(where * (len(data) - 1))
        if how == "truncate":
            data = data[:k]
        elif how == "flip":
            data[k] ^= byte
        else:
            data[k:] = bytes(len(data) - k)
        open(path, "wb").write(bytes(data))
        rc, err = _cli(capsys, "run", "--resume", run, "--no-progress", "--no-plots")
        assert "Traceback" not in err
        assert rc in (0, 2), err
        if rc == 2:
            assert "--resume" in err and "checkpoint" in err, err
        event(f"exit {rc}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
