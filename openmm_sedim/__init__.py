"""openmm_sedim: semiflexible filaments sedimenting at zero Reynolds number, on OpenMM.

Reproduces Saggiorato, Elgeti, Winkler & Gompper, Soft Matter 2015.  Units,
the bending number B, the bond stiffness and the mobility tensors are described
in the README; the module map is in ARCHITECTURE.md.

Typical use::

    from openmm_sedim import load_config, build_model, SedimentationSimulation, mode_amplitudes
    sim = SedimentationSimulation(build_model(load_config("run.toml")))
    sim.run_until(1000.0)
    chi = mode_amplitudes(sim.positions, sim.model.beads)   # (filaments, 7, 3)

    from openmm_sedim import analyze_run
    result = analyze_run("runs/default")                     # what `openmm-sedim analyze` prints

The names below are imported on first use, so ``import openmm_sedim`` stays cheap
(OpenMM, numba and matplotlib load only when something needs them).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from openmm_sedim._version import __version__

#: public name -> (module, attribute in that module)
_EXPORTS: dict[str, tuple[str, str]] = {
    # errors
    "SedimError": ("openmm_sedim.errors", "SedimError"),
    "ConfigError": ("openmm_sedim.errors", "ConfigError"),
    "BlowUpError": ("openmm_sedim.errors", "BlowUpError"),
    "CheckpointError": ("openmm_sedim.errors", "CheckpointError"),
    "MobilityError": ("openmm_sedim.errors", "MobilityError"),
    # configuration and model
    "Config": ("openmm_sedim.config.params", "Config"),
    "FilamentSpec": ("openmm_sedim.config.params", "FilamentSpec"),
    "load_config": ("openmm_sedim.config.params", "load_config"),
    "config_from_dict": ("openmm_sedim.config.params", "config_from_dict"),
    "preset_path": ("openmm_sedim.config.params", "preset_path"),
    "Model": ("openmm_sedim.model.build", "Model"),
    "build_model": ("openmm_sedim.model.build", "build_model"),
    "mode_amplitudes": ("openmm_sedim.model.modes", "mode_amplitudes"),
    # engine
    "SedimentationSimulation": ("openmm_sedim.engine.simulation", "SedimentationSimulation"),
    "ExplicitEuler": ("openmm_sedim.engine.integrators", "ExplicitEuler"),
    "RosenbrockW": ("openmm_sedim.engine.integrators", "RosenbrockW"),
    "ThetaMaruyama": ("openmm_sedim.engine.integrators", "ThetaMaruyama"),
    "BDF": ("openmm_sedim.engine.bdf", "BDF"),
    "make_integrator": ("openmm_sedim.engine.integrators", "make_integrator"),
    # run directories and their analysis
    "run_job": ("openmm_sedim.app.runner", "run_job"),
    "resume_job": ("openmm_sedim.app.runner", "resume_job"),
    "load_run": ("openmm_sedim.io.rundir", "load_run"),
    "analyze_run": ("openmm_sedim.analysis.pipeline", "analyze_run"),
    "AnalysisResult": ("openmm_sedim.analysis.pipeline", "AnalysisResult"),
    # experiments
    "simulate": ("openmm_sedim.experiments.trajectory", "simulate"),
    "out_of_plane_spectrum": ("openmm_sedim.experiments.stability", "out_of_plane_spectrum"),
    "w_transient": ("openmm_sedim.experiments.stability", "w_transient"),
    "single_filament_sweep": ("openmm_sedim.experiments.single_filament", "sweep"),
    "pair_point": ("openmm_sedim.experiments.pairs", "pair_point"),
    "pair_sweep": ("openmm_sedim.experiments.pairs", "pair_sweep"),
    "contact_distance": ("openmm_sedim.experiments.pairs", "contact_distance"),
    "rotated_pair": ("openmm_sedim.experiments.pairs", "rotated_pair"),
    "analyze_bundle": ("openmm_sedim.experiments.bundles", "analyze_bundle"),
    "three_filament_bundle": ("openmm_sedim.experiments.bundles", "three_filament_bundle"),
    "b1_star": ("openmm_sedim.experiments.readings", "b1_star"),
    "compute_diagram": ("openmm_sedim.experiments.bifurcation", "compute_diagram"),
    # sweeps (Dask, pandas: imported when first used)
    "run_sweep": ("openmm_sedim.app.sweep", "run_sweep"),
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'openmm_sedim' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later look-ups skip __getattr__
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:  # the same names, eagerly, for type checkers and IDEs
    from openmm_sedim.analysis.pipeline import AnalysisResult, analyze_run
    from openmm_sedim.app.runner import resume_job, run_job
    from openmm_sedim.app.sweep import run_sweep
    from openmm_sedim.config.params import Config, FilamentSpec, config_from_dict, load_config, preset_path
    from openmm_sedim.engine.bdf import BDF
    from openmm_sedim.engine.integrators import ExplicitEuler, RosenbrockW, ThetaMaruyama, make_integrator
    from openmm_sedim.engine.simulation import SedimentationSimulation
    from openmm_sedim.errors import BlowUpError, CheckpointError, ConfigError, MobilityError, SedimError
    from openmm_sedim.experiments.bifurcation import compute_diagram
    from openmm_sedim.experiments.bundles import analyze_bundle, three_filament_bundle
    from openmm_sedim.experiments.pairs import contact_distance, pair_point, pair_sweep, rotated_pair
    from openmm_sedim.experiments.readings import b1_star
    from openmm_sedim.experiments.single_filament import sweep as single_filament_sweep
    from openmm_sedim.experiments.stability import out_of_plane_spectrum, w_transient
    from openmm_sedim.experiments.trajectory import simulate
    from openmm_sedim.io.rundir import load_run
    from openmm_sedim.model.build import Model, build_model
    from openmm_sedim.model.modes import mode_amplitudes
