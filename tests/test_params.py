"""Configuration: defaults, TOML round trip, errors that name the key, ranges."""

from __future__ import annotations

import dataclasses
import math

import pytest

from openmm_sedim.config import params
from openmm_sedim.errors import ConfigError
from openmm_sedim.config.params import Config, config_from_dict, load_config, parse_override

# (section, key, default) — the documented defaults (shared/CONVENTIONS.md, issue text)
DEFAULTS = [
    ("model", "beads", 31), ("model", "filaments", 1), ("model", "field", 1000.0),
    ("model", "bond_stiffness", 100.0), ("model", "bending", 1.0),
    ("model", "yukawa_strength", 0.2), ("model", "yukawa_screening", 1.0), ("model", "yukawa_cutoff", 8.0),
    ("model", "bending_form", "harmonic"),
    ("hydrodynamics", "mobility", "rpy"), ("hydrodynamics", "method", "auto"), ("hydrodynamics", "radius", 0.5),
    ("noise", "amplitude", 0.0), ("noise", "kT", 0.0), ("noise", "seed", 1),
    ("integrator", "method", "auto"), ("integrator", "dt", 0.01), ("integrator", "tolerance", 1e-4),
    ("integrator", "dt_min", 1e-7), ("integrator", "dt_max", 100.0),
    ("run", "time", 3000.0), ("run", "report_interval", 30.0), ("run", "platform", "Reference"),
    ("initial", "layout", "straight"), ("initial", "separation", 60.0),
]


@pytest.mark.parametrize("section,key,value", DEFAULTS, ids=[f"{s}.{k}" for s, k, _ in DEFAULTS])
def test_defaults(section, key, value):
    got = getattr(getattr(Config(), section), key)
    assert got == value and type(got) is type(value)


def test_default_preset_is_the_default_config():
    assert load_config(params.preset_path("default")) == Config()
    assert "default" in params.preset_names()


def test_empty_dict_is_default():
    assert config_from_dict({}) == Config()


NONTRIVIAL = {
    "model": {"beads": 21, "filaments": 3, "field": 1800.5, "bond_stiffness": 250.0, "yukawa_cutoff": 5.0},
    "hydrodynamics": {"mobility": "oseen", "method": "dense"},
    "noise": {"amplitude": 1e-4, "seed": 123456789012},
    "integrator": {"method": "euler", "dt": 0.0025},
    "run": {"time": 10.0, "report_interval": 0.1, "platform": "CPU", "threads": 2},
    "initial": {"separation": 12.5, "rotation": [0.0, 30.0, 90.0], "offset": [[0, 0], [1.5, -2], [3, 0.25]]},
}
WITH_FILAMENTS = {
    "filament": [
        {"shape": "frozen", "chi2z": 3.5, "center": [0, 0, 0]},
        {"shape": "flexible", "chi4z": -1.0, "center": [1, 2, -30], "rotation": 45.0},
    ],
}


@pytest.mark.parametrize("d", [{}, NONTRIVIAL, WITH_FILAMENTS], ids=["default", "nontrivial", "filaments"])
def test_toml_round_trip(d, tmp_path):
    cfg = config_from_dict(d)
    text = cfg.to_toml()
    again = config_from_dict(params.tomllib.loads(text))
    assert again == cfg
    assert again.to_toml() == text
    p = tmp_path / "c.toml"
    p.write_text(text)
    assert load_config(p) == cfg


def test_round_trip_keeps_types_and_values():
    cfg = config_from_dict(NONTRIVIAL)
    assert cfg.model.beads == 21 and isinstance(cfg.model.beads, int)
    assert cfg.noise.seed == 123456789012
    assert cfg.initial.offset == ((0.0, 0.0), (1.5, -2.0), (3.0, 0.25))
    assert cfg.initial.rotation == (0.0, 30.0, 90.0)
    assert config_from_dict(WITH_FILAMENTS).model.filaments == 2
    assert config_from_dict(WITH_FILAMENTS).filament_kinds == ("frozen", "flexible")


def test_frozen_dataclasses():
    cfg = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.model.beads = 5  # type: ignore[misc]


@pytest.mark.parametrize("d,key", [
    ({"model": {"bead": 31}}, "model.bead"),
    ({"run": {"tmie": 1.0}}, "run.tmie"),
    ({"modle": {}}, "modle"),
    ({"filament": [{"shape": "frozen", "chi3z": 1.0}]}, "filament[0].chi3z"),
])
def test_unknown_key_or_section_named(d, key):
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.key == key
    assert key in str(e.value)


# (section, key, bad value): out of range, wrong type, non-finite, not a choice
BAD_VALUES = [
    ("model", "beads", 2), ("model", "beads", 0), ("model", "beads", 3.5), ("model", "beads", "31"),
    ("model", "beads", True), ("model", "filaments", 0), ("model", "field", -1.0),
    ("model", "field", math.nan), ("model", "field", math.inf), ("model", "bond_stiffness", 0.0),
    ("model", "yukawa_screening", 0.0), ("model", "bending", -0.1),
    ("hydrodynamics", "mobility", "stokes"), ("hydrodynamics", "mobility", 1),
    ("hydrodynamics", "radius", 0.0), ("hydrodynamics", "radius", 11.0), ("model", "bending_form", "wlc"),
    ("noise", "kT", -1.0), ("noise", "seed", -1), ("noise", "amplitude", "small"),
    ("integrator", "method", "rk4"), ("integrator", "dt", 0.0), ("integrator", "dt", -0.01),
    ("integrator", "tolerance", 0.0), ("integrator", "tolerance", 2.0),
    ("run", "time", 0.0), ("run", "platform", "Metal"), ("run", "report_interval", -1.0),
    ("initial", "layout", "helix"), ("initial", "separation", -1.0),
]


@pytest.mark.parametrize("section,key,value", BAD_VALUES, ids=[f"{s}.{k}={v!r}" for s, k, v in BAD_VALUES])
def test_bad_value_names_key_and_allowed(section, key, value):
    with pytest.raises(ConfigError) as e:
        config_from_dict({section: {key: value}})
    assert e.value.key == f"{section}.{key}"
    assert "allowed" in str(e.value)


# (section, key, value at the boundary that is allowed)
EDGE_OK = [
    ("model", "beads", 3), ("model", "field", 0.0), ("noise", "seed", 0),
    ("integrator", "tolerance", 1.0), ("model", "beads", 31.0),  # an integral float is an integer
]


@pytest.mark.parametrize("section,key,value", EDGE_OK)
def test_boundaries_allowed(section, key, value):
    d = {section: {key: value}}
    if (section, key) == ("noise", "seed"):
        d["noise"]["amplitude"] = 1e-6  # a seed takes effect only with noise
    cfg = config_from_dict(d)
    assert getattr(getattr(cfg, section), key) == value


def test_zero_bending_allowed_without_field():
    """κ = 0 is allowed only without the field (B is defined with κ; see test_inputs)."""
    assert config_from_dict({"model": {"bending": 0.0, "field": 0.0}}).model.bending == 0.0


@pytest.mark.parametrize("d,key", [
    ({"run": {"time": 1.0, "report_interval": 2.0}}, "run.report_interval"),
    ({"integrator": {"dt_min": 1.0, "dt_max": 0.5}}, "integrator.dt_min"),
    ({"noise": {"kT": 1.0}, "hydrodynamics": {"mobility": "oseen"}, "integrator": {"method": "theta"}}, "noise.kT"),
    ({"noise": {"kT": 1.0}}, "integrator.method"),
    ({"model": {"filaments": 2}, "initial": {"rotation": [1.0, 2.0, 3.0]}}, "initial.rotation"),
    ({"model": {"filaments": 2}, "initial": {"offset": [[0, 0]]}}, "initial.offset"),
    ({"initial": {"offset": [[0, 0, 1]]}}, "initial.offset[0]"),
    ({"initial": {"layout": "file"}}, "initial.positions"),
    ({"model": {"filaments": 3}, "filament": [{}, {}]}, "model.filaments"),
    ({"hydrodynamics": {"mobility": "free", "radius": 0.3}}, "hydrodynamics.radius"),
])
def test_cross_checks_name_key(d, key):
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.key == key


def test_radius_with_free_draining_names_both_keys():
    """A bead radius has no effect on free draining: refused, naming both keys; the default
    value and the radius with rpy / oseen are accepted (and survive a round trip)."""
    with pytest.raises(ConfigError) as e:
        config_from_dict({"hydrodynamics": {"mobility": "free", "radius": 0.3}})
    assert e.value.key == "hydrodynamics.radius" and "hydrodynamics.mobility" in str(e.value)
    assert config_from_dict({"hydrodynamics": {"mobility": "free"}}).hydrodynamics.radius == 0.5
    for kind in ("rpy", "oseen"):
        cfg = config_from_dict({"hydrodynamics": {"mobility": kind, "radius": 0.3}})
        assert config_from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("method", ["euler", "theta"])
@pytest.mark.parametrize("key,value", [("tolerance", 1e-6), ("dt_min", 1e-5), ("dt_max", 5.0), ("scheme", "ros34pw2")])
def test_rosenbrock_keys_with_a_fixed_step_method_name_both_keys(method, key, value):
    """tolerance, dt_min, dt_max and scheme set only the adaptive method: with euler or theta
    they are refused naming both keys; their defaults pass, so a resolved config round-trips."""
    with pytest.raises(ConfigError) as e:
        config_from_dict({"integrator": {"method": method, key: value}})
    assert e.value.key == f"integrator.{key}" and "integrator.method" in str(e.value) and method in str(e.value)
    cfg = config_from_dict({"integrator": {"method": method, "dt": 0.002}})
    assert config_from_dict(cfg.to_dict()) == cfg
    assert config_from_dict({"integrator": {"method": "rosenbrock", key: value}}).integrator.method == "rosenbrock"


@pytest.mark.parametrize("section,key,value", [("model", "yukawa_strength", 1.0), ("model", "yukawa_screening", 2.0),
                                               ("model", "yukawa_cutoff", 4.0), ("run", "min_distance", 1.0)])
def test_between_filament_keys_with_one_filament_name_both_keys(section, key, value):
    """The Yukawa keys and run.min_distance act between beads of different filaments: refused
    for one filament (naming model.filaments), accepted for two, defaults round-trip for one."""
    with pytest.raises(ConfigError) as e:
        config_from_dict({section: {key: value}})
    assert e.value.key == f"{section}.{key}" and "model.filaments = 1" in str(e.value)
    d = {"model": {"filaments": 2}, "run": {}}
    d[section][key] = value
    two = config_from_dict(d)
    assert getattr(getattr(two, section), key) == value
    assert config_from_dict(Config().to_dict()) == Config()


@pytest.mark.parametrize("d,key,other", [
    ({"initial": {"separation": 30.0}}, "initial.separation", "model.filaments = 1"),
    ({"initial": {"rotation": 30.0}}, "initial.rotation", "model.filaments = 1"),
    ({"initial": {"rotation": [30.0]}}, "initial.rotation", "model.filaments = 1"),
    ({"model": {"filaments": 2, "yukawa_strength": 0.0, "yukawa_screening": 2.0}}, "model.yukawa_screening",
     "model.yukawa_strength = 0"),
    ({"model": {"filaments": 2, "yukawa_strength": 0.0, "yukawa_cutoff": 4.0}}, "model.yukawa_cutoff",
     "model.yukawa_strength = 0"),
    ({"noise": {"seed": 7}}, "noise.seed", "noise.amplitude = 0"),
])
def test_keys_without_effect_name_both_keys(d, key, other):
    """A key that cannot act in the combination is refused naming both: initial.separation and
    initial.rotation with one filament (filament 0 sits at z = 0 and is turned by 0·θ), the Yukawa
    range keys without a Yukawa force, a noise seed without noise."""
    with pytest.raises(ConfigError) as e:
        config_from_dict(d)
    assert e.value.key == key and other in str(e.value)


def test_the_same_keys_are_accepted_where_they_act():
    assert config_from_dict({"model": {"filaments": 2}, "initial": {"separation": 30.0, "rotation": 30.0}}).initial.separation == 30.0
    assert config_from_dict({"model": {"filaments": 2, "yukawa_strength": 0.5, "yukawa_screening": 2.0}}).model.yukawa_screening == 2.0
    assert config_from_dict({"noise": {"seed": 7, "amplitude": 1e-6}}).noise.seed == 7
    assert config_from_dict({"noise": {"seed": 7, "kT": 1e-3}, "integrator": {"method": "theta"}}).noise.seed == 7
    assert config_from_dict({"model": {"filaments": 2, "yukawa_strength": 0.0}}).model.yukawa_strength == 0.0
    one = config_from_dict({"initial": {"offset": [[3.0, 4.0]]}})  # an offset moves even one filament
    assert config_from_dict(one.to_dict()) == one


def test_replace_validates():
    cfg = Config().replace("model", field=1500.0)
    assert cfg.model.field == 1500.0 and Config().model.field == 1000.0
    with pytest.raises(ConfigError) as e:
        Config().replace("model", beads=1)
    assert e.value.key == "model.beads"


@pytest.mark.parametrize("text,expect", [
    ("model.field=1500", {"model": {"field": 1500}}),
    ("model.field = 1.5e3", {"model": {"field": 1500.0}}),
    ("hydrodynamics.mobility=oseen", {"hydrodynamics": {"mobility": "oseen"}}),
    ('hydrodynamics.mobility="free"', {"hydrodynamics": {"mobility": "free"}}),
    ("initial.rotation=[0, 90]", {"initial": {"rotation": [0, 90]}}),
])
def test_parse_override(text, expect):
    assert parse_override(text) == expect


@pytest.mark.parametrize("text", ["model.field", "field=3", "a.b.c=1", ".x=1", "model.=1"])
def test_parse_override_bad_syntax(text):
    with pytest.raises(ConfigError) as e:
        parse_override(text)
    assert e.value.key == "--set"


def test_load_config_errors(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_config(tmp_path / "missing.toml")
    assert e.value.key == "CONFIG"
    bad = tmp_path / "bad.toml"
    bad.write_text("[model\nbeads = 3")
    with pytest.raises(ConfigError) as e:
        load_config(bad)
    assert e.value.key == "CONFIG" and "TOML" in str(e.value)
    with pytest.raises(ConfigError):
        load_config(tmp_path)  # a directory


def test_overrides_merge_over_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[model]\nbeads = 11\nfield = 10.0\n")
    cfg = load_config(p, {"model": {"field": 20.0}})
    assert (cfg.model.beads, cfg.model.field) == (11, 20.0)


def test_relative_positions_path_resolved_against_file(tmp_path):
    import numpy as np

    np.save(tmp_path / "p.npy", np.zeros((31, 3)))
    p = tmp_path / "c.toml"
    p.write_text('[initial]\nlayout = "file"\npositions = "p.npy"\n')
    cfg = load_config(p)
    assert cfg.initial.positions == str(tmp_path / "p.npy")


def test_reference_markdown_lists_every_key():
    md = params.reference_markdown()
    for section, key, _ in DEFAULTS:
        assert f"`{key}`" in md
    assert "### `[model]`" in md


def test_reference_markdown_rows_have_four_cells():
    """A | inside a description (|χ₂,⊥|, |l−b|/b) is escaped, so every row renders as key, default,
    allowed, meaning; two descriptions have one (bending_form, max_bond_strain)."""
    import re

    rows = [line for line in params.reference_markdown().splitlines() if line.startswith("| `")]
    assert rows
    for row in rows:
        assert len(re.findall(r"(?<!\\)\|", row)) == 5, row
    assert sum("\\|" in row for row in rows) >= 2
