"""Sweep specifications: a base configuration and the keys to vary, validated into points.

A sweep file (``SWEEP.toml``)::

    keep = "summary"                  # optional: "all" (default) or "summary"
    base = "run.toml"                 # a path (relative to this file), "preset:NAME",
                                      # or inline [base.model], [base.run], ... tables
    [sweep.grid]                      # cartesian product, first key slowest
    "model.field" = [195.0, 1000.0, 2750.0]
    "noise.seed" = [1, 2]
    [sweep.zip]                       # lists advanced together (one more grid axis)
    "initial.separation" = [30.0, 60.0]
    "run.time" = [2000.0, 4000.0]
    [analysis]                        # optional: what every point records
    record = ["stationary", "rotation", "helix", "pairs"]
    plots = false

A key is ``SECTION.KEY`` of a run configuration or ``filament[I].KEY`` of the base's
I-th ``[[filament]]`` table.  :func:`load_sweep` / :func:`sweep_from_dict` resolve every
point into a validated :class:`~openmm_sedim.config.params.Config` before anything runs;
bad input raises :class:`~openmm_sedim.errors.ConfigError` naming the key (and the point).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import os
import re
from dataclasses import dataclass
from typing import Any

from openmm_sedim.analysis.summary import RECORD_GROUPS
from openmm_sedim.config import params
from openmm_sedim.errors import ConfigError

KEEP = ("all", "summary")
TOP_KEYS = ("keep", "base", "sweep", "analysis")
ANALYSIS_KEYS = ("record", "plots")
_KEY = re.compile(r"^(?:(?P<section>[a-z_]+)|filament\[(?P<index>\d+)\])\.(?P<name>[A-Za-z_0-9]+)$")


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep.

    Attributes
    ----------
    id : str, the run directory name under ``DIR/points/`` (``p00000``, ...)
    index : int, position in the sweep (grid order)
    values : dict dotted key -> value, the swept values of this point
    config : Config, the resolved, validated configuration
    """

    id: str
    index: int
    values: dict
    config: params.Config

    def describe(self) -> str:
        """``"model.field = 195, noise.seed = 1"`` (for messages)."""
        return _describe(self.values)


def _describe(values: dict) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items()) or "the base configuration"


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base, swept keys, analysis options and every point.

    Attributes
    ----------
    base : dict, the base configuration table (not validated alone: only with each point)
    grid, zip : dict dotted key -> list, as in the file
    record : tuple of str, the column groups each point records (analysis.summary.RECORD_GROUPS)
    plots : bool, PNG figures of the analysis in every point directory
    keep : "all" (the whole run directory of every point) or "summary" (config.toml and
        record.json only, once a point has finished)
    points : tuple of SweepPoint
    """

    base: dict
    grid: dict
    zip: dict
    record: tuple
    plots: bool
    keep: str
    points: tuple

    @property
    def keys(self) -> tuple:
        """The swept dotted keys, in column order."""
        return tuple(self.grid) + tuple(self.zip)

    def to_dict(self) -> dict:
        """A self-contained sweep table (the base inline) that :func:`sweep_from_dict` reads back."""
        d: dict[str, Any] = {"keep": self.keep, "base": copy.deepcopy(self.base), "sweep": {},
             "analysis": {"record": list(self.record), "plots": self.plots}}
        if self.grid:
            d["sweep"]["grid"] = copy.deepcopy(self.grid)
        if self.zip:
            d["sweep"]["zip"] = copy.deepcopy(self.zip)
        return d

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps(self.to_dict())

    def fingerprint(self) -> str:
        """Hash of every point's id and resolved configuration (same sweep, same hash)."""
        h = hashlib.sha256()
        for p in self.points:
            h.update(p.id.encode())
            h.update(p.config.to_toml().encode())
        return h.hexdigest()[:16]


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and validate a sweep file (a relative ``base`` path is relative to the file)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            d = params.tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError("SWEEP", f"file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError("SWEEP", f"is a directory, not a TOML file: {path}") from None
    except (params.tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError("SWEEP", f"{path} is not valid TOML: {exc}") from None
    return sweep_from_dict(d, os.path.dirname(os.path.abspath(path)))


def sweep_from_dict(d: dict, folder: str | os.PathLike | None = None) -> SweepSpec:
    """Validate a sweep table (as parsed from TOML) into a :class:`SweepSpec`.

    ``folder``: where a relative ``base`` path (and a relative ``initial.positions`` of an
    inline base) is resolved (default: the current directory).
    """
    folder = os.fspath(folder) if folder is not None else os.getcwd()
    if not isinstance(d, dict):
        raise ConfigError("SWEEP", "must be a TOML table")
    for k in d:
        if k not in TOP_KEYS:
            raise ConfigError(k, f"unknown key of a sweep file; allowed: {', '.join(TOP_KEYS)}")
    keep = d.get("keep", "all")
    if keep not in KEEP:
        raise ConfigError("keep", f"{keep!r} is not allowed; allowed: {', '.join(map(repr, KEEP))}")
    base = _base_table(d.get("base", {}), folder)
    sweep = d.get("sweep", {})
    if not isinstance(sweep, dict):
        raise ConfigError("sweep", "must be a table ([sweep.grid] and/or [sweep.zip])")
    for k in sweep:
        if k not in ("grid", "zip"):
            raise ConfigError(f"sweep.{k}", "unknown table; allowed: sweep.grid, sweep.zip")
    grid = _axis_table(sweep.get("grid", {}), "sweep.grid", base)
    zipped = _axis_table(sweep.get("zip", {}), "sweep.zip", base)
    for k in zipped:
        if k in grid:
            raise ConfigError(f'sweep.zip."{k}"', f'is also in sweep.grid."{k}"; a key is swept once')
    lengths = {k: len(v) for k, v in zipped.items()}
    if len(set(lengths.values())) > 1:
        k1 = next(iter(lengths))
        k2 = next(k for k in lengths if lengths[k] != lengths[k1])
        raise ConfigError(f'sweep.zip."{k2}"', f'has {lengths[k2]} values but sweep.zip."{k1}" has {lengths[k1]}; '
                          "zipped lists advance together")
    record, plots = _analysis_table(d.get("analysis", {}))
    if plots and keep == "summary":
        raise ConfigError("analysis.plots", 'has no effect with keep = "summary" (the figures would be deleted); '
                          'use keep = "all" or drop analysis.plots')
    points = _points(base, grid, zipped)
    return SweepSpec(base=base, grid=grid, zip=zipped, record=record, plots=plots, keep=keep, points=points)


# ----------------------------------------------------------------------------- parts
def _base_table(base, folder: str) -> dict:
    if isinstance(base, str):
        if base.startswith("preset:"):
            name = base[len("preset:"):]
            try:
                path = params.preset_path(name)
            except ConfigError as exc:
                raise ConfigError("base", exc.message) from None
        else:
            path = base if os.path.isabs(base) else os.path.join(folder, base)
        try:
            return params.read_config_dict(path)
        except ConfigError as exc:
            raise ConfigError("base", exc.message) from None
    if not isinstance(base, dict):
        raise ConfigError("base", f'must be a path, "preset:NAME" or [base.*] tables, got {base!r}')
    return params.resolve_paths(copy.deepcopy(base), folder)


def _parse_key(key: str, where: str, base: dict) -> tuple:
    m = _KEY.match(key)
    name = f'{where}."{key}"'
    if not m:
        raise ConfigError(name, 'must be a dotted key "SECTION.KEY" (e.g. "model.field") or "filament[I].KEY"')
    if m["section"] is not None:
        sec = m["section"]
        if sec not in params.SECTIONS:
            raise ConfigError(name, f"unknown section {sec!r}; allowed: {', '.join(params.SECTIONS)}, filament[I]")
        cls = params.SECTIONS[sec]
        path: tuple = (sec, m["name"])
    else:
        i = int(m["index"])
        n = len(base.get("filament", [])) if isinstance(base.get("filament"), list) else 0
        if i >= n:
            raise ConfigError(name, f"the base configuration has {n} [[filament]] table(s); index {i} does not exist")
        cls = params.FilamentSpec
        path = ("filament", i, m["name"])
    allowed = [f.name for f in dataclasses.fields(cls)]
    if m["name"] not in allowed:
        raise ConfigError(name, f"unknown key; allowed keys in [{path[0]}]: {', '.join(allowed)}")
    return path


def _axis_table(table, where: str, base: dict) -> dict:
    if not isinstance(table, dict):
        raise ConfigError(where, f'must be a table of "SECTION.KEY" = [values], got {table!r}')
    out = {}
    for key, values in table.items():
        _parse_key(key, where, base)
        if not isinstance(values, list):
            raise ConfigError(f'{where}."{key}"', f"must be a list of values (one per point), got {values!r}")
        if not values:
            raise ConfigError(f'{where}."{key}"', "is an empty list; give at least one value")
        out[key] = values
    return out


def _analysis_table(table) -> tuple:
    if not isinstance(table, dict):
        raise ConfigError("analysis", f"must be a table, got {table!r}")
    for k in table:
        if k not in ANALYSIS_KEYS:
            raise ConfigError(f"analysis.{k}", f"unknown key; allowed: {', '.join(ANALYSIS_KEYS)}")
    record = table.get("record", list(RECORD_GROUPS))
    if not isinstance(record, list) or not all(isinstance(g, str) for g in record):
        raise ConfigError("analysis.record", f"must be a list of group names, got {record!r}; allowed: {', '.join(RECORD_GROUPS)}")
    for g in record:
        if g not in RECORD_GROUPS:
            raise ConfigError("analysis.record", f"unknown group {g!r}; allowed: {', '.join(RECORD_GROUPS)}")
    if len(set(record)) != len(record):
        raise ConfigError("analysis.record", f"lists a group twice: {record!r}")
    plots = table.get("plots", False)
    if not isinstance(plots, bool):
        raise ConfigError("analysis.plots", f"must be true or false, got {plots!r}")
    return tuple(record), plots


def _set(d: dict, path: tuple, value) -> None:
    if path[0] == "filament":
        d["filament"][path[1]][path[2]] = value
    else:
        sec = d.setdefault(path[0], {})
        if not isinstance(sec, dict):
            raise ConfigError(path[0], f"must be a table (a [{path[0]}] section), got {sec!r}")
        sec[path[1]] = value


def _points(base: dict, grid: dict, zipped: dict) -> tuple:
    keys = list(grid) + list(zipped)
    paths = {k: _parse_key(k, "sweep", base) for k in keys}
    n_zip = len(next(iter(zipped.values()))) if zipped else 1
    combos = list(itertools.product(*grid.values(), range(n_zip)))
    width = max(5, len(str(len(combos) - 1)))
    points: list[SweepPoint] = []
    seen: dict[str, str] = {}
    for index, combo in enumerate(combos):
        values = dict(zip(grid, combo[:-1]))
        values.update({k: v[combo[-1]] for k, v in zipped.items()})
        d = copy.deepcopy(base)
        for k, v in values.items():
            _set(d, paths[k], v)
        pid = f"p{index:0{width}d}"
        try:
            cfg = params.config_from_dict(d)
        except ConfigError as exc:
            raise ConfigError(exc.key, f"in point {pid} ({_describe(values)}): {exc.message}") from None
        point = SweepPoint(pid, index, values, cfg)
        text = cfg.to_toml()
        if text in seen:
            raise ConfigError("sweep", f"points {seen[text]} and {pid} ({point.describe()}) are the same configuration; "
                              "a sweep runs each configuration once")
        seen[text] = pid
        points.append(point)
    return tuple(points)


def check_threads(spec: SweepSpec, threads_per_worker: int) -> None:
    """Refuse points whose OpenMM CPU threads exceed the threads a worker has."""
    for p in spec.points:
        r = p.config.run
        if r.platform == "CPU" and r.threads > threads_per_worker:
            raise ConfigError("run.threads", f"in point {p.id} ({p.describe()}): {r.threads} exceeds "
                              f"--threads-per-worker {threads_per_worker}; raise --threads-per-worker or lower run.threads")
