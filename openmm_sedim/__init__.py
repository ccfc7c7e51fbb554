"""openmm_sedim: semiflexible filaments sedimenting at zero Reynolds number, on OpenMM.

Reproduces Saggiorato, Elgeti, Winkler & Gompper, Soft Matter 2015.  Conventions
(units, B, k_b, mobility tensors) follow ``shared/CONVENTIONS.md``; see README.

Typical use::

    from openmm_sedim import load_config, build_model, SedimentationSimulation
    sim = SedimentationSimulation(build_model(load_config("run.toml")))
    sim.run_until(1000.0)
"""

from .driver import SedimentationSimulation
from .errors import BlowUpError, ConfigError, SedimError
from .integrators import ExplicitEuler, RosenbrockW, make_integrator
from .model import Model, build_model
from .params import Config, config_from_dict, load_config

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
