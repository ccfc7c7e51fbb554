"""openmm_sedim: semiflexible filaments sedimenting at zero Reynolds number, on OpenMM.

Reproduces Saggiorato, Elgeti, Winkler & Gompper, Soft Matter 2015.  Conventions
(units, B, k_b, mobility tensors) follow ``shared/CONVENTIONS.md``; see README.

Typical use::

    from openmm_sedim import load_config, build_model, SedimentationSimulation
    sim = SedimentationSimulation(build_model(load_config("run.toml")))
    sim.run_until(1000.0)
"""

from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.errors import BlowUpError, ConfigError, SedimError
from openmm_sedim.engine.integrators import ExplicitEuler, RosenbrockW, make_integrator
from openmm_sedim.model.build import Model, build_model
from openmm_sedim.config.params import Config, config_from_dict, load_config

__all__ = [
    "BlowUpError",
    "Config",
    "ConfigError",
    "ExplicitEuler",
    "Model",
    "RosenbrockW",
    "SedimError",
    "SedimentationSimulation",
    "build_model",
    "config_from_dict",
    "load_config",
    "make_integrator",
]
