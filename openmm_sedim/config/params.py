"""Frozen, validated run parameters loaded from TOML.

A configuration is a TOML file with the sections below; every key is optional and
falls back to the documented default.  Unknown sections or keys, wrong types, NaN,
infinities and out-of-range values raise :class:`~openmm_sedim.errors.ConfigError`
naming the dotted key and the allowed range.

Dimensions are in the reduced units of :mod:`openmm_sedim.units`
(b = κ = γ₀ = 1; time γ₀b³/κ).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
from dataclasses import dataclass, field, fields
from collections.abc import Mapping
from typing import Any, Literal, get_args

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import tomli_w

from openmm_sedim.errors import ConfigError

INF = math.inf

#: The values of the keys that take one of a few words (the config accepts any letter case
#: and stores these spellings); ``choices=get_args(...)`` keeps the check and the type one list.
BendingForm = Literal["harmonic", "cosine"]
Mobility = Literal["rpy", "oseen", "free"]
MobilityMethod = Literal["auto", "dense", "numba", "fmm"]
IntegratorMethod = Literal["auto", "bdf", "rosenbrock", "euler", "theta"]
RosenbrockScheme = Literal["ros2", "ros34pw2"]
Platform = Literal["Reference", "CPU", "CUDA", "OpenCL"]
Layout = Literal["straight", "file"]
ShapeKind = Literal["flexible", "frozen", "rigid"]


def _p(default, doc, lo=None, hi=None, choices=None, lo_open=False, kind=None):
    """A parameter: default, doc string [with dimension], allowed range or choices."""
    return field(
        default=default,
        metadata={
            "doc": doc, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open, "kind": kind,
            "integer": isinstance(default, int) and not isinstance(default, bool),
            "boolean": isinstance(default, bool),
        },
    )


@dataclass(frozen=True)
class ModelParams:
    """``[model]``: the filaments and their interactions."""

    beads: int = _p(31, "beads per filament N (L = (N−1) b; the paper's L = 30 b is N = 31)", 3, 10000)
    filaments: int = _p(1, "number of filaments", 1, 10000)
    field: float = _p(1000.0, "field strength B = N f L²/κ [dimensionless]", 0.0, 1e8)
    bond_stiffness: float = _p(100.0, "bond stiffness k_b [κ/b³]", 0.0, 1e8, lo_open=True)
    bending: float = _p(1.0, "bending rigidity κ [κ]; 1 in reduced units", 0.0, 1e8)
    bending_form: BendingForm = _p("harmonic", "bending energy: harmonic = the paper's eq. 2, (κ/2b³) Σ |R_{i+1} − R_i|² (also pushes along the bonds); cosine = (κ/b) Σ (1 − cos θ_i), θ_i the angle between consecutive bonds (the two are equal when every bond has length b)", choices=get_args(BendingForm))
    yukawa_strength: float = _p(0.2, "Yukawa prefactor ε between beads of different filaments [κ]; 0.2 gives the paper's minimal distance ≈ 5 b at B = 195", 0.0, 1e8)
    yukawa_screening: float = _p(1.0, "Yukawa screening length λ [b] (two or more filaments, yukawa_strength > 0)", 0.0, 1e4, lo_open=True)
    yukawa_cutoff: float = _p(8.0, "Yukawa cutoff r_c [b] (force-shifted to zero there; two or more filaments, yukawa_strength > 0)", 0.0, 1e4, lo_open=True)


@dataclass(frozen=True)
class HydroParams:
    """``[hydrodynamics]``: the mobility tensor."""

    mobility: Mobility = _p("rpy", "mobility tensor", choices=get_args(Mobility))
    method: MobilityMethod = _p("auto", "mobility product: dense matrix, matrix-free numba, or FMM (needs fmm3dpy); auto: numba from 8 beads (dense below), never a dense matrix of 200 beads or more (frozen/rigid filaments need one: they override numba/fmm with a warning, and from 200 beads on need method = \"dense\")", choices=get_args(MobilityMethod))
    radius: float = _p(0.5, "hydrodynamic bead radius a [b] of rpy and oseen: self mobility 1/(6πηa) at the fixed viscosity η = γ₀/(3πb), so the bead friction is 6πηa = (2a/b) γ₀ and the far field 1/(8πηr) does not change; oseen becomes eq. 6 with the bead diameter 2a in place of b; a = b/2 gives the self term 1/γ₀. Not used by mobility = \"free\"", 0.0, 10.0, lo_open=True)


@dataclass(frozen=True)
class NoiseParams:
    """``[noise]``: weak symmetry-breaking noise and/or thermal noise."""

    amplitude: float = _p(0.0, "diffusion constant D of the weak isotropic noise, dr += √(2D dt) ξ [b²κ/(γ₀b³)]", 0.0, 1e4)
    kT: float = _p(0.0, "thermal energy k_BT for fluctuation–dissipation noise √(2kT dt) H^{1/2} ξ [κ/b]", 0.0, 1e4)
    seed: int = _p(1, "random seed (same seed, same trajectory); only with noise.amplitude or noise.kT > 0", 0, 2**63 - 1)


@dataclass(frozen=True)
class IntegratorParams:
    """``[integrator]``: time stepping."""

    method: IntegratorMethod = _p("auto", "auto: bdf, or rosenbrock when noise.amplitude > 0 (thermal noise, noise.kT > 0, needs method = theta); rosenbrock: adaptive linearly implicit (Rosenbrock-W, order 2); euler: fixed-step explicit; theta: fixed-step linearly implicit Crank–Nicolson–Maruyama, needed for thermal noise (exact equipartition of the bonded modes at any dt); bdf: adaptive variable-order (1–5) BDF/NDF multistep method (Shampine & Reichelt, as SciPy's BDF) that keeps its Jacobian and LU over many steps; no noise", choices=get_args(IntegratorMethod))
    dt: float = _p(0.01, "time step of euler and theta; initial step of rosenbrock and bdf [γ₀b³/κ]", 0.0, 1e6, lo_open=True)
    tolerance: float = _p(1e-4, "rosenbrock, bdf: local error tolerance per bead coordinate (RMS over all coordinates, absolute) [b]", 0.0, 1.0, lo_open=True)
    dt_min: float = _p(1e-7, "rosenbrock, bdf: smallest step before the run is stopped [γ₀b³/κ]", 0.0, 1e6, lo_open=True)
    dt_max: float = _p(100.0, "rosenbrock, bdf: largest step [γ₀b³/κ]", 0.0, 1e6, lo_open=True)
    max_order: int = _p(5, "bdf: the highest order; orders 3–5 are not A-stable, 2 keeps it A-stable", 1, 5)
    stability_detection: bool = _p(False, "bdf: stability-limit detection (Hindmarsh's STALD, CVODE's CVodeSetStabLimDet): at orders 3–5, when the norms of the last 5 steps show a dominant root of the error propagation of modulus above 0.99, the next step has one order less; for a step held small by the stability of orders 3–5 (README's Time stepping). It leaves the triangle bundle there unchanged (no barrier)")
    scheme: RosenbrockScheme = _p("ros2", "rosenbrock: the Rosenbrock-W pair: ros2 (2 stages, order 2, embedded order 1) or ros34pw2 (4 stages, order 3 for any W, embedded order 2; Rang & Angermann 2005; fewer steps, but a larger transient error at the same tolerance: see the README's performance table)", choices=get_args(RosenbrockScheme))


@dataclass(frozen=True)
class RunParams:
    """``[run]``: duration, output and platform."""

    time: float = _p(3000.0, "simulated time [γ₀b³/κ]", 0.0, 1e9, lo_open=True)
    report_interval: float = _p(30.0, "time between output frames [γ₀b³/κ]", 0.0, 1e9, lo_open=True)
    platform: Platform = _p("Reference", "OpenMM platform for the forces (Reference is double precision)", choices=get_args(Platform))
    threads: int = _p(1, "CPU threads of the OpenMM CPU platform, of the matrix-free mobility product and of the block LUs of many filaments (0 = their defaults: all cores); a threaded product (from 1000 beads) sets OMP_WAIT_POLICY=PASSIVE unless it is set, so that idle numba workers sleep", 0, 1024)
    checkpoint_interval: int = _p(1000, "steps between checkpoints (0 = none)", 0, 10**9)
    max_bond_strain: float = _p(0.5, "stop the run when a bond strain |l−b|/b exceeds this", 0.0, 1e3, lo_open=True)
    min_distance: float = _p(0.5, "stop the run when beads of different filaments come closer than this [b]", 0.0, 1e3)


@dataclass(frozen=True)
class InitialParams:
    """``[initial]``: the starting configuration."""

    layout: Layout = _p("straight", "straight: filaments along x stacked along z; file: positions from a .npy", choices=get_args(Layout))
    separation: float = _p(60.0, "vertical distance d between consecutive filaments [b]; filament k sits at z = −k d (two or more filaments)", 0.0, 1e8)
    rotation: tuple[float, ...] = _p((), "rotation of each filament about z [degrees]: a list (one per filament) or one number θ (filament k turned by kθ); two or more filaments", kind="floatlist")
    offset: tuple[tuple[float, float], ...] = _p((), "horizontal offset [x, y] of each filament [b]: a list of pairs, one per filament", kind="pairlist")
    positions: str = _p("", "layout = \"file\": path to a .npy of shape (filaments·N, 3), filament by filament [b]")


@dataclass(frozen=True)
class FilamentSpec:
    """``[[filament]]``: one table per filament (optional; overrides [initial] placement)."""

    shape: ShapeKind = _p("flexible", "flexible: bead-spring dynamics; frozen: imposed shape moved rigidly by the fit of H·F (field + bending); rigid: constrained rigid multibead body", choices=get_args(ShapeKind))
    chi2z: float = _p(0.0, "imposed amplitude χ₂,z of the initial / fixed shape [b^{3/2}]", -1e4, 1e4)
    chi4z: float = _p(0.0, "imposed amplitude χ₄,z [b^{3/2}]", -1e4, 1e4)
    center: tuple[float, float, float] = _p((0.0, 0.0, 0.0), "bead centroid [x, y, z] [b]", kind="vec3")
    rotation: float = _p(0.0, "rotation about z [degrees]", -1e6, 1e6)


SECTIONS = {
    "model": ModelParams,
    "hydrodynamics": HydroParams,
    "noise": NoiseParams,
    "integrator": IntegratorParams,
    "run": RunParams,
    "initial": InitialParams,
}


@dataclass(frozen=True)
class Config:
    """The resolved configuration of one run."""

    model: ModelParams = field(default_factory=ModelParams)
    hydrodynamics: HydroParams = field(default_factory=HydroParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    integrator: IntegratorParams = field(default_factory=IntegratorParams)
    run: RunParams = field(default_factory=RunParams)
    initial: InitialParams = field(default_factory=InitialParams)
    filament: tuple[FilamentSpec, ...] = ()

    # ------------------------------------------------------------------ helpers
    def to_dict(self) -> dict:
        """Plain nested dict (TOML-serialisable) of every resolved value that takes effect:
        no ``[initial]`` section when ``[[filament]]`` tables place the filaments, no
        ``initial.positions`` for the straight layout, no straight-layout keys for a file."""
        out: dict[str, Any] = {}
        for name in SECTIONS:
            if name == "initial" and self.filament:
                continue  # the [[filament]] tables place the filaments; [initial] has no effect
            sec = getattr(self, name)
            out[name] = {f.name: _plain(getattr(sec, f.name)) for f in fields(sec)}
        if "initial" in out:
            drop = ("separation", "rotation", "offset") if self.initial.layout == "file" else ("positions",)
            for k in drop:
                del out["initial"][k]
        if self.filament:
            out["filament"] = [{f.name: _plain(getattr(s, f.name)) for f in fields(s)} for s in self.filament]
        return out

    def to_toml(self) -> str:
        """The resolved configuration as TOML text (written into every output)."""
        return tomli_w.dumps(self.to_dict())

    def replace(self, section: str, **changes: Any) -> "Config":
        """A copy with keys of one section changed (validated)."""
        d = self.to_dict()
        d.setdefault(section, {}).update(changes)
        return config_from_dict(d)

    @property
    def filament_kinds(self) -> tuple:
        """Shape kind of every filament (``"flexible"`` unless [[filament]] says otherwise)."""
        if self.filament:
            return tuple(s.shape for s in self.filament)
        return ("flexible",) * self.model.filaments


#: ``[integrator]`` keys that only the adaptive methods read (refused with euler and theta).
ADAPTIVE_ONLY = ("tolerance", "dt_min", "dt_max")
#: Methods that read :data:`ADAPTIVE_ONLY`.
ADAPTIVE_METHODS = ("rosenbrock", "bdf")
#: ``[integrator]`` keys that only the Rosenbrock-W method reads (refused with every other method).
ROSENBROCK_ONLY = ("scheme",)
#: ``[integrator]`` keys that only the BDF method reads (refused with every other method).
BDF_ONLY = ("max_order", "stability_detection")
#: Keys that act only between beads of different filaments (refused for a single filament).
BETWEEN_FILAMENTS = (("model", "yukawa_strength"), ("model", "yukawa_screening"), ("model", "yukawa_cutoff"),
                     ("run", "min_distance"))


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _range_text(meta) -> str:
    lo, hi = meta["lo"], meta["hi"]
    if meta.get("boolean"):
        return "true or false"
    if meta["choices"]:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    left = "(" if meta["lo_open"] else "["
    if meta.get("integer"):
        return f"an integer in {left}{lo}, {hi}]"
    return f"a number in {left}{lo:g}, {hi:g}]"


def _check_number(key: str, value: Any, meta: Mapping[str, Any], integer: bool):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        want = "an integer" if integer else "a number"
        raise ConfigError(key, f"must be {want}, got {value!r} ({type(value).__name__}); allowed: {_range_text(meta)}")
    if integer and not isinstance(value, int):
        if float(value).is_integer():
            value = int(value)
        else:
            raise ConfigError(key, f"must be an integer, got {value!r}; allowed: {_range_text(meta)}")
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an integer beyond float range (TOML allows them)
        finite = False
    if not finite:
        raise ConfigError(key, f"must be finite, got {value!r}; allowed: {_range_text(meta)}")
    lo, hi = meta["lo"], meta["hi"]
    bad = (lo is not None and (value < lo or (meta["lo_open"] and value == lo))) or (hi is not None and value > hi)
    if bad:
        raise ConfigError(key, f"{value!r} is out of range; allowed: {_range_text(meta)}")
    return value if integer else float(value)


def _check_vector(key, value, length=None):
    if not isinstance(value, (list, tuple)):
        raise ConfigError(key, f"must be a list of numbers, got {value!r}")
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ConfigError(f"{key}[{i}]", f"must be a finite number, got {x!r}")
        out.append(float(x))
    if length is not None and len(out) != length:
        raise ConfigError(key, f"must have {length} entries, got {len(out)}")
    return tuple(out)


def _check_value(key: str, value: Any, f: dataclasses.Field):
    meta = f.metadata
    kind = meta.get("kind")
    if kind == "vec3":
        return _check_vector(key, value, 3)
    if kind == "floatlist":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):  # named as the key itself, not key[0]
                raise ConfigError(key, f"must be a finite number, got {value!r}")
            return (float(value),)  # scalar θ stored as 1-tuple
        return _check_vector(key, value)
    if kind == "pairlist":
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, f"must be a list of [x, y] pairs, got {value!r}")
        return tuple(_check_vector(f"{key}[{i}]", p, 2) for i, p in enumerate(value))
    if meta.get("boolean"):
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if f.type in ("int", int):
        return _check_number(key, value, meta, integer=True)
    if f.type in ("float", float):
        return _check_number(key, value, meta, integer=False)
    if f.type in ("str", str) or meta["choices"]:  # a Literal of the choices is a str too
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}; allowed: {_range_text(meta) if meta['choices'] else 'a string'}")
        if meta["choices"]:
            canonical = {c.lower(): c for c in meta["choices"]}
            if value.lower() not in canonical:
                raise ConfigError(key, f"{value!r} is not allowed; allowed: {_range_text(meta)} (any letter case)")
            return canonical[value.lower()]
        return value
    raise TypeError(f"unhandled parameter type for {key}")  # programming error


def _build_section(cls, name: str, table: Any):
    if not isinstance(table, dict):
        raise ConfigError(name, f"must be a table (a [{name}] section), got {table!r}")
    known = {f.name: f for f in fields(cls)}
    for k in table:
        if k not in known:
            raise ConfigError(f"{name}.{k}", f"unknown key; allowed keys in [{name.split('[')[0]}]: {', '.join(known)}")
    values = {k: _check_value(f"{name}.{k}", v, known[k]) for k, v in table.items()}
    return cls(**values)


def resolve_method(method: str, noise: NoiseParams | None = None) -> str:
    """The integrator that ``integrator.method = "auto"`` stands for (any other method unchanged).

    ``auto`` is the adaptive BDF (:class:`~openmm_sedim.engine.bdf.BDF`): at the default
    tolerance it reaches the transient accuracy of ROS2 in several times fewer steps
    (the README's work–precision row).  Random kicks invalidate a multistep history, so
    weak noise (``noise.amplitude > 0``) gives ``rosenbrock``.  Thermal noise has no
    adaptive method: ``auto`` with ``noise.kT > 0`` is refused, naming the key.  The
    configuration keeps ``"auto"``; the run's metadata records the method that ran.
    """
    if method != "auto":
        return method
    if noise is not None and noise.kT > 0:
        raise ConfigError("integrator.method", "thermal noise (noise.kT > 0) needs method = \"theta\" (or \"euler\" "
                          "with a small dt): the adaptive methods that method = \"auto\" picks grow the step past the "
                          "bond relaxation time and break equipartition")
    if noise is not None and noise.amplitude > 0:
        return "rosenbrock"
    return "bdf"


def config_from_dict(d: dict) -> Config:
    """Validate a nested dict (as parsed from TOML) into a :class:`Config`."""
    if not isinstance(d, dict):
        raise ConfigError("config", "must be a TOML table")
    for k in d:
        if k not in SECTIONS and k != "filament":
            raise ConfigError(k, f"unknown section; allowed: {', '.join(list(SECTIONS) + ['filament'])}")
    secs = {name: _build_section(cls, name, d.get(name, {})) for name, cls in SECTIONS.items()}
    specs = d.get("filament", [])
    if not isinstance(specs, list):
        raise ConfigError("filament", "must be an array of tables ([[filament]])")
    filament = tuple(_build_section(FilamentSpec, f"filament[{i}]", s) for i, s in enumerate(specs))
    model = secs["model"]
    if filament:
        if "filaments" in d.get("model", {}) and model.filaments != len(filament):
            raise ConfigError("model.filaments", f"is {model.filaments} but {len(filament)} [[filament]] tables are given; drop the key or make them agree")
        model = dataclasses.replace(model, filaments=len(filament))
        secs["model"] = model
        for k in d.get("initial", {}):
            raise ConfigError(f"initial.{k}", "has no effect with [[filament]] tables (each table places its filament "
                              "with filament.center and filament.rotation); drop one of the two")
    ini = secs["initial"]
    n = model.filaments
    if len(ini.rotation) not in (0, 1, n):
        want = "one number" if n == 1 else f"one number or {n} numbers (one per filament)"
        raise ConfigError("initial.rotation", f"needs {want}, got {len(ini.rotation)}")
    if len(ini.offset) not in (0, n):
        raise ConfigError("initial.offset", f"needs {n} [x, y] pairs (one per filament), got {len(ini.offset)}")
    if ini.layout == "file" and not ini.positions:
        raise ConfigError("initial.positions", "layout = \"file\" needs a path to a .npy file")
    if ini.positions and ini.layout != "file":
        raise ConfigError("initial.positions", f"has no effect with initial.layout = {ini.layout!r}; "
                          "set initial.layout = \"file\" to start from the file, or drop initial.positions")
    if ini.layout == "file":
        for k in ("separation", "rotation", "offset"):
            if k in d.get("initial", {}):
                raise ConfigError(f"initial.{k}", "has no effect with initial.layout = \"file\" (the file holds every "
                                  "position); drop one of the two")
    if model.field > 0 and model.bending == 0:
        raise ConfigError("model.bending", f"0 with model.field = {model.field:g} > 0: B = N f L²/κ is defined with κ, "
                          "so the per-bead force B κ/(N L²) would vanish; use a small κ (e.g. 1e-6) for a nearly "
                          "floppy chain, or model.field = 0")
    run, integ = secs["run"], secs["integrator"]
    integ = dataclasses.replace(integ, method=resolve_method(integ.method, secs["noise"]))  # checked: what runs
    with_noise = "with" if secs["noise"].amplitude > 0 else "without"
    shown = (f"\"auto\" ({with_noise} noise.amplitude it runs \"{integ.method}\")" if secs["integrator"].method == "auto"
             else f"\"{integ.method}\"")
    if run.report_interval > run.time:
        raise ConfigError("run.report_interval", f"{run.report_interval:g} exceeds run.time = {run.time:g}")
    if integ.dt_min > integ.dt_max:
        raise ConfigError("integrator.dt_min", f"{integ.dt_min:g} exceeds integrator.dt_max = {integ.dt_max:g}")
    for key in ADAPTIVE_ONLY:
        if integ.method not in ADAPTIVE_METHODS and getattr(integ, key) != getattr(IntegratorParams, key):
            raise ConfigError(f"integrator.{key}", f"= {getattr(integ, key)!r} has no effect with integrator.method = "
                              f"\"{integ.method}\" (a fixed-step method: only integrator.dt sets it; the key sets the "
                              "adaptive methods); drop the key or use method = \"rosenbrock\" or \"bdf\"")
    for key in BDF_ONLY:
        if integ.method != "bdf" and getattr(integ, key) != getattr(IntegratorParams, key):
            raise ConfigError(f"integrator.{key}", f"= {getattr(integ, key)!r} has no effect with integrator.method = "
                              f"{shown} (a key of the BDF method); drop the key or use method = \"bdf\" without noise")
    for key in ROSENBROCK_ONLY:
        if integ.method != "rosenbrock" and getattr(integ, key) != getattr(IntegratorParams, key):
            raise ConfigError(f"integrator.{key}", f"= {getattr(integ, key)!r} has no effect with integrator.method = "
                              f"{shown} (it picks the Rosenbrock-W pair); drop the key or use "
                              "method = \"rosenbrock\"")
    noise = secs["noise"]
    if integ.method == "bdf" and (noise.amplitude > 0 or noise.kT > 0):
        key = "noise.amplitude" if noise.amplitude > 0 else "noise.kT"
        raise ConfigError(key, f"= {getattr(noise, key.split('.')[1]):g} > 0 cannot run with integrator.method = "
                          "\"bdf\": random kicks invalidate the multistep history; use method = \"rosenbrock\" "
                          "(noise.amplitude) or \"theta\" (noise.kT), or no noise")
    if secs["noise"].kT > 0 and integ.method == "rosenbrock":
        raise ConfigError("integrator.method", "thermal noise (noise.kT > 0) needs method = \"theta\" (or \"euler\" with a small dt): "
                          "the adaptive step grows past the bond relaxation time and breaks equipartition")
    if secs["noise"].kT > 0 and secs["hydrodynamics"].mobility == "oseen":
        raise ConfigError("noise.kT", "thermal noise needs a positive-definite mobility; the paper's Oseen tensor is not (use mobility = \"rpy\" or \"free\")")
    hydro = secs["hydrodynamics"]
    if hydro.mobility == "free" and hydro.radius != HydroParams.radius:
        raise ConfigError("hydrodynamics.radius", f"= {hydro.radius:g} has no effect with hydrodynamics.mobility = \"free\" "
                          "(free draining has no bead radius); drop the key or use mobility = \"rpy\" or \"oseen\"")
    if n > 1 and model.yukawa_cutoff <= 0:
        raise ConfigError("model.yukawa_cutoff", "must be > 0")
    if n == 1:
        for sec, key in BETWEEN_FILAMENTS:
            value = getattr(secs[sec], key)
            if value != getattr(SECTIONS[sec], key):
                raise ConfigError(f"{sec}.{key}", f"= {value!r} has no effect with model.filaments = 1 (it acts between "
                                  "beads of different filaments); drop the key or add filaments")
        if ini.layout == "straight" and ini.separation != InitialParams.separation:
            raise ConfigError("initial.separation", f"= {ini.separation:g} has no effect with model.filaments = 1 (it is "
                              "the vertical distance between consecutive filaments); drop the key or add filaments")
        if ini.layout == "straight" and ini.rotation:
            raise ConfigError("initial.rotation", f"= {list(ini.rotation)!r} has no effect with model.filaments = 1 (one "
                              "number θ turns filament k by kθ, so filament 0 is never turned); drop the key, or turn "
                              "one filament with a [[filament]] table's filament.rotation")
    elif model.yukawa_strength == 0:
        for key in ("yukawa_screening", "yukawa_cutoff"):
            value = getattr(model, key)
            if value != getattr(ModelParams, key):
                raise ConfigError(f"model.{key}", f"= {value:g} has no effect with model.yukawa_strength = 0 (no Yukawa "
                                  "force); drop the key or set model.yukawa_strength > 0")
    noise = secs["noise"]
    if noise.amplitude == 0 and noise.kT == 0 and noise.seed != NoiseParams.seed:
        raise ConfigError("noise.seed", f"= {noise.seed} has no effect with noise.amplitude = 0 and noise.kT = 0 (no "
                          "random numbers are drawn); drop the key or set noise.amplitude or noise.kT > 0")

    return Config(filament=filament, **secs)


def read_config_dict(path: str | os.PathLike) -> dict:
    """The parsed TOML table of a configuration file, not yet validated.

    A relative ``initial.positions`` is resolved against the file's directory.  An
    unreadable or malformed file raises :class:`ConfigError` (key ``CONFIG``).
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            d = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("CONFIG", f"file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError("CONFIG", f"is a directory, not a TOML file: {path}") from None
    except PermissionError:
        raise ConfigError("CONFIG", f"cannot read {path}: permission denied") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("CONFIG", f"{path} is not valid TOML: {exc}") from None
    return resolve_paths(d, os.path.dirname(os.path.abspath(path)))


def resolve_paths(d: dict, folder: str | os.PathLike) -> dict:
    """``d`` with a relative ``initial.positions`` joined to ``folder`` (a new dict when changed)."""
    pos = d.get("initial", {}).get("positions") if isinstance(d.get("initial"), dict) else None
    if isinstance(pos, str) and pos and not os.path.isabs(pos):
        d = merge(d, {"initial": {"positions": os.path.join(os.fspath(folder), pos)}})
    return d


def load_config(path: str | os.PathLike, overrides: dict | None = None) -> Config:
    """Read and validate a TOML configuration file.

    ``overrides`` is a nested dict merged over the file (used by ``--set``).
    A relative ``initial.positions`` is resolved against the file's directory.
    """
    return config_from_dict(merge(read_config_dict(path), overrides or {}))


def merge(base: dict, over: dict) -> dict:
    """Nested dict merge (``over`` wins), returning a new dict."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def parse_override(text: str) -> dict:
    """``"model.field=1500"`` → ``{"model": {"field": 1500}}`` (value parsed as TOML)."""
    if "=" not in text:
        raise ConfigError("--set", f"expected SECTION.KEY=VALUE, got {text!r}")
    key, raw = text.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) != 2 or not all(parts):
        raise ConfigError("--set", f"expected SECTION.KEY=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # bare word: a string
    return {parts[0]: {parts[1]: value}}


PRESET_DIR = os.path.join(os.path.dirname(__file__), "presets")


def preset_names() -> list:
    """Names of the built-in configurations (``openmm-sedim run --preset NAME``)."""
    return sorted(f[:-5] for f in os.listdir(PRESET_DIR) if f.endswith(".toml"))


def preset_path(name: str) -> str:
    """Path of a built-in configuration."""
    path = os.path.join(PRESET_DIR, f"{name}.toml")
    if not os.path.isfile(path):
        raise ConfigError("--preset", f"unknown preset {name!r}; allowed: {', '.join(preset_names())}")
    return path


def reference_markdown() -> str:
    """The configuration reference (a Markdown table per section), generated from the metadata."""
    lines = []
    for name, cls in list(SECTIONS.items()) + [("[filament]", FilamentSpec)]:
        lines.append(f"### `[{name}]`\n")
        lines.append("| key | default | allowed | meaning |")
        lines.append("|---|---|---|---|")
        for f in fields(cls):
            m = f.metadata
            d = f.default
            allowed = (_range_text(m) if (m["choices"] or m["lo"] is not None or m.get("boolean"))
                       else ("list" if m.get("kind") else "string"))
            default = str(d).lower() if m.get("boolean") else repr(_plain(d))  # as TOML writes a boolean
            doc = re.sub(r"(?<!\\)\|", r"\\|", m["doc"])  # a bare | would end the table cell
            lines.append(f"| `{f.name}` | `{default}` | {allowed} | {doc} |")
        lines.append("")
    return "\n".join(lines)
