"""The README's promises: the two set-up commands first, a configuration reference in sync."""

from __future__ import annotations

import os
import re

from openmm_sedim.config.params import preset_names, reference_markdown

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _readme() -> str:
    with open(os.path.join(ROOT, "README.md")) as fh:
        return fh.read()


def test_readme_starts_with_the_two_setup_commands():
    first_block = re.search(r"```\n(.*?)```", _readme(), re.S).group(1).strip().splitlines()
    assert first_block == [
        "pip install . && openmm-sedim run --out runs/default",
        'pip install ".[test]" && python -m pytest -q',
    ]


def test_ci_runs_the_readme_test_command():
    with open(os.path.join(ROOT, ".ci", "run")) as fh:
        ci = fh.read()
    assert "grep -m1 -E '^pip install \"\\.\\[test\\]\"' README.md" in ci and 'eval "$cmd"' in ci


def test_configuration_reference_is_current():
    """README embeds params.reference_markdown() verbatim: regenerate it when a key changes."""
    assert reference_markdown() in _readme()


def test_every_preset_is_documented():
    text = _readme()
    missing = [n for n in preset_names() if f"--preset {n}" not in text and n != "default"]
    assert not missing, f"presets not mentioned in README: {missing}"
