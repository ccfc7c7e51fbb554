"""Shared factory fixtures (HOOMD style): configs, models, simulations.

Kept minimal; every factory takes plain keyword tables so a test states the
parameters it depends on and nothing else.
"""

from __future__ import annotations

import numpy as np
import pytest

from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.model.build import build_model
from openmm_sedim.config.params import config_from_dict, merge


@pytest.fixture
def rng():
    """A seeded generator, fresh per test."""
    return np.random.default_rng(20150101)


@pytest.fixture
def config_factory():
    """``config_factory(model={...}, integrator={...}, ...)`` → validated Config.

    Defaults are the package defaults except a short ``run.time`` (1) and
    ``run.report_interval`` (0.5), so that nothing runs long by accident.
    """

    def make(**sections):
        base = {"run": {"time": 1.0, "report_interval": 0.5}}
        return config_from_dict(merge(base, sections))

    return make


@pytest.fixture
def model_factory(config_factory):
    """``model_factory(**sections)`` → built Model."""

    def make(**sections):
        return build_model(config_factory(**sections))

    return make


@pytest.fixture
def simulation_factory(model_factory):
    """``simulation_factory(positions=None, integrator_obj=None, platform=None, **sections)``
    → SedimentationSimulation, optionally with an integrator object (else the one
    the ``integrator`` section describes) and starting positions."""

    def make(positions=None, integrator_obj=None, platform=None, **sections):
        sim = SedimentationSimulation(model_factory(**sections), integrator=integrator_obj, platform=platform)
        if positions is not None:
            sim.positions = np.array(positions, dtype=np.float64)
            sim.context.setPositions(sim.positions)
        return sim

    return make
