"""The sweep engine: many runs on a Dask cluster, one results table, resumable.

:func:`run_sweep` runs every point of a :class:`~openmm_sedim.app.sweep_spec.SweepSpec`
as one Dask task (:func:`run_point`: the run job of ``openmm-sedim run`` and the
analysis of ``openmm-sedim analyze``) and writes into ``DIR``::

    sweep.toml            the sweep, self-contained (base inline); a rerun checks it
    provenance.json       package version, git commit, client host and each session
    results.parquet       one row per finished point (done or failed), rewritten
                          atomically as points finish
    points/<id>/          the run directory of each point (keep = "all"), or only
                          config.toml and record.json (keep = "summary")
    points/<id>/record.json   the point's row, written by the worker when it ends

Reliability: a point holds a file lock on ``points/<id>.lock`` while it runs, so two
tasks never write one run directory; a rerun into ``DIR`` skips points with a row or
a ``record.json`` and resumes an interrupted point from its own ``checkpoint.npz``
(bit-identical to an uninterrupted run); a worker killed mid-point loses the task to
the scheduler, which runs it again on another worker (up to Dask's
``distributed.scheduler.allowed-failures`` worker deaths per task, default 3);
a task that raises is retried ``retries`` times; a point that blows up is a row with
``status = "failed"`` and its cause, not retried unless ``retry_failed``.

:func:`map_points` is the same mechanism for plain functions (the figure scripts map
their experiment functions over a client with it).

``DIR`` must be reachable under the same path by every worker (a shared file system
on a cluster).
"""

from __future__ import annotations

import contextlib
import importlib.util
import datetime as _dt
import json
import logging
import os
import shutil
import socket
import sys
import time as _time
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from openmm_sedim.app.sweep_spec import SweepSpec, check_threads, load_sweep, sweep_from_dict
from openmm_sedim.errors import BlowUpError, ConfigError
from openmm_sedim._version import package_version
from openmm_sedim.io.fileio import atomic_path, git_revision, write_text_atomic

if TYPE_CHECKING:
    import pandas as pd

RESULTS = "results.parquet"
SPEC = "sweep.toml"
PROVENANCE = "provenance.json"
RECORD = "record.json"
#: Leading columns of the results table (then the swept keys, the summary, the provenance).
LEAD = ("point", "status")
RUN_INFO = ("cause", "message", "steps", "rejected", "sim_time", "frames")
PROVENANCE_COLUMNS = ("host", "pid", "worker", "started", "wall_s", "resumed", "notes")
#: Files a finished point keeps with keep = "summary".
SUMMARY_FILES = ("config.toml", RECORD)
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENMM_CPU_THREADS")
#: Dask settings of a local cluster: its points run for seconds to hours, so the statistical
#: profiler (a stack sample every 10 ms) and the 20 ms event-loop tick, 0.5 s system monitor and
#: 0.1 s memory monitor only cost CPU (measured: 0.73 → 0.19 CPU-s beside a 10 CPU-s task).
QUIET_DASK = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- the cluster
def worker_env(threads: int = 1) -> dict:
    """Environment of a worker process: BLAS, OpenMP, numba and OpenMM CPU threads pinned to ``threads``."""
    return {v: str(int(threads)) for v in THREAD_VARS}


def cpu_count() -> int:
    """Cores this process may use (:func:`openmm_sedim.hydro.numba_kernels.usable_cpus`)."""
    from openmm_sedim.hydro.numba_kernels import usable_cpus

    return usable_cpus()


@contextlib.contextmanager
def sweep_client(client=None, workers: int | None = None, threads_per_worker: int = 1, scheduler: str | None = None,
                 log=_stderr, dashboard_address: str = ":8787"):
    """A ``distributed.Client`` for a sweep (a context manager).

    ``client`` given: used as is (not closed).  ``scheduler`` (``tcp://host:8786``): a
    client of that running cluster.  Otherwise a ``LocalCluster`` of ``workers`` worker
    processes (default: one per ``threads_per_worker`` cores), each running one point
    at a time with ``threads_per_worker`` threads (:func:`worker_env`), closed on exit.
    The dashboard address is logged.
    """
    check_cluster_args(client, workers, threads_per_worker, scheduler)
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster
    import dask

    if scheduler is not None:
        try:
            c = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError("--scheduler", f"cannot connect to {scheduler}: {exc}") from None
        n = len(c.scheduler_info().get("workers", {}))
        log(f"sweep: scheduler {scheduler}, {n} worker(s) now; dashboard {c.dashboard_link}")
        try:
            yield c
        finally:
            c.close()
        return
    n = workers if workers is not None else max(1, cpu_count() // threads_per_worker)
    env = dict(worker_env(threads_per_worker))
    env.update({"DASK_" + k.upper().replace(".", "__").replace("-", "_"): str(v) for k, v in QUIET_DASK.items()})
    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0, **QUIET_DASK}):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, env=env,
                               dashboard_address=dashboard_address, silence_logs=logging.ERROR, death_timeout=60)
        c = Client(cluster)
    try:
        dash = c.dashboard_link if "dashboard" in cluster.scheduler.services else "off"
        if importlib.util.find_spec("bokeh") is None:  # the dashboard's pages need it
            dash += " (its pages need bokeh: pip install bokeh)"
        log(f"sweep: LocalCluster of {n} worker process(es), one point at a time, {threads_per_worker} thread(s) each; "
            f"dashboard {dash}")
        yield c
    finally:
        c.close()
        cluster.close()


def check_cluster_args(client, workers, threads_per_worker, scheduler) -> None:
    """Refuse cluster arguments that are out of range or that would be ignored."""
    def positive(name, v):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(name, f"must be an integer >= 1, got {v!r}")

    positive("--threads-per-worker", threads_per_worker)
    if workers is not None:
        positive("--workers", workers)
    for name, given in (("--workers", workers), ("--scheduler", scheduler)):
        if given is not None and client is not None:
            raise ConfigError(name, "cannot be combined with a client (it has its own workers)")
    if scheduler is not None and workers is not None:
        raise ConfigError("--workers", "cannot be combined with --scheduler (a running cluster has its own workers)")
    if (scheduler is not None or client is not None) and threads_per_worker != 1:
        raise ConfigError("--threads-per-worker", "cannot be combined with --scheduler or a client (the cluster's workers "
                          "have their own environment; pin their threads where the cluster is started)")


class _Progress:
    """Points done / running / failed / total with an ETA (tqdm, on stderr)."""

    def __init__(self, total: int, initial: int, enabled: bool, label: str):
        from tqdm import tqdm

        self.failed = 0
        self.bar = tqdm(total=total, initial=initial, disable=not enabled, desc=label, unit="point",
                        file=sys.stderr, dynamic_ncols=True, smoothing=0.0)

    def update(self, done: int = 0, failed: int = 0, running: int = 0) -> None:
        self.failed += failed
        state = (self.bar.n + done + failed, running, self.failed)
        if state != getattr(self, "_state", None):
            self._state = state
            self.bar.set_postfix_str(f"running {running}, failed {self.failed}", refresh=False)
            self.bar.update(done + failed)
            self.bar.refresh()

    def close(self) -> None:
        self.bar.close()


def _collect(client, futures: dict, on_done, progress: _Progress, poll: float = 0.5) -> None:
    """Wait for ``futures`` (future -> tag), calling ``on_done(tag, future)`` as each ends.

    ``on_done`` returns True when the future counts as failed.
    """
    from distributed import wait

    pending = set(futures)
    keys = {f.key for f in futures}
    while pending:
        try:
            done, pending = wait(pending, timeout=poll, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        n_ok = n_bad = 0
        for f in done:
            if on_done(futures[f], f):
                n_bad += 1
            else:
                n_ok += 1
        try:
            running = sum(1 for ks in client.processing().values() for k in ks if k in keys)
        except Exception:  # pragma: no cover - scheduler going away
            running = 0
        progress.update(n_ok, n_bad, min(running, len(pending)))


def map_points(func, items, client=None, workers: int | None = None, scheduler: str | None = None,
               threads_per_worker: int = 1, progress: bool = False, label: str = "points", retries: int = 1,
               log=_stderr) -> list:
    """``[func(x) for x in items]`` on a Dask cluster, in order (see :func:`sweep_client`).

    The first exception a task raises (after ``retries``) is raised here, the other
    tasks cancelled.  ``func`` and the items travel by (cloud)pickle.
    """
    items = list(items)
    if not items:
        return []
    results: list = [None] * len(items)
    with sweep_client(client, workers, threads_per_worker, scheduler, log=log) as c:
        futs = {c.submit(func, x, retries=retries, pure=False): i for i, x in enumerate(items)}
        bar = _Progress(len(items), 0, progress, label)

        def done(i, f):
            results[i] = f.result()  # raises the task's exception
            return False

        try:
            _collect(c, futs, done, bar)
        finally:
            bar.close()
            c.cancel(list(futs))
    return results


def client_mapper(client, progress: bool = False, label: str = "points"):
    """``mapper(func, items) -> list`` over ``client`` (for library functions that take a ``mapper``)."""
    return lambda func, items: map_points(func, items, client=client, progress=progress, label=label)


def add_cluster_arguments(parser, threads: bool = True) -> None:
    """``--workers N``, ``--scheduler ADDRESS`` (and ``--threads-per-worker T``) of :func:`sweep_client`."""
    parser.add_argument("--workers", type=int, help="worker processes of the local Dask cluster "
                        "(default: one per core" + (" / --threads-per-worker)" if threads else ")"))
    if threads:
        parser.add_argument("--threads-per-worker", type=int, default=1, metavar="T",
                            help="threads of each worker's point: BLAS, numba, OpenMM CPU (default 1)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="submit to a running Dask scheduler (tcp://host:8786) instead of a local cluster")


# ----------------------------------------------------------------------------- one point
def _read_record(run_dir: str):
    path = os.path.join(run_dir, RECORD)
    try:
        with open(path) as fh:
            return json.load(fh)
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _can_resume(run_dir: str, config) -> bool:
    from openmm_sedim.io.checkpoint import CHECKPOINT_NAME, CheckpointError, load_checkpoint

    try:
        with open(os.path.join(run_dir, "config.toml")) as fh:
            same = fh.read() == config.to_toml()
        ck = load_checkpoint(os.path.join(run_dir, CHECKPOINT_NAME))
    except (OSError, CheckpointError):
        return False
    return same and ck.get("reason") != "blowup"


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return ""


def run_point(task: dict) -> dict:
    """Run one sweep point (a Dask task): run job, analysis, ``record.json``; returns the record.

    ``task``: ``id``, ``dir`` (the point's run directory), ``config`` (a Config),
    ``values`` (the swept values), ``record`` (summary groups), ``plots``, ``keep``,
    ``fresh`` (discard an earlier failed attempt).  Under the point's file lock: an existing
    ``record.json`` is returned as is (unless it says failed and ``fresh``); a checkpoint of an interrupted
    attempt with the same configuration is resumed; otherwise the run starts anew.
    """
    from filelock import FileLock

    d = task["dir"]
    os.makedirs(os.path.dirname(d), exist_ok=True)
    with FileLock(d + ".lock"):
        rec = _read_record(d)
        if rec is not None and task.get("fresh") and rec.get("status") == "failed":
            shutil.rmtree(d)
            rec = None
        if rec is not None:
            return rec
        return _execute_point(task)


def _execute_point(task: dict) -> dict:
    from openmm_sedim.app.runner import final_chi2z, resume_job, run_job

    d, config = task["dir"], task["config"]
    t0 = _time.perf_counter()
    started = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    rec: dict = {"point": task["id"], **task["values"], "status": "done"}
    rec.update({k: None for k in ("cause", "message")})
    logs: list[str] = []
    resumed = _can_resume(d, config)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if resumed:
                result = resume_job(d, progress=False, plot=task["plots"], log=logs.append)
            else:
                result = run_job(config, d, progress=False, force=True, plot=task["plots"], log=logs.append)
        except BlowUpError as exc:
            rec.update(status="failed", cause=exc.cause, message=str(exc), sim_time=exc.time)
            rec["saved"] = getattr(exc, "saved", None)
        except ConfigError as exc:  # found only when the model is built (e.g. initial.positions)
            rec.update(status="failed", cause="config", message=str(exc))
        else:
            rec.update(steps=result.steps, rejected=result.rejected, sim_time=result.sim_time, frames=result.frames)
            for k, c in enumerate(final_chi2z(result)):
                rec[f"chi2z_end_{k}"] = float(c)
            if task["record"]:
                from openmm_sedim.analysis.pipeline import analyze_run
                from openmm_sedim.analysis.summary import summary_record

                an = analyze_run(d, plots=task["plots"])
                rec.update(summary_record(an, task["record"]))
                logs.extend(an.notes)
    notes = [str(w.message) for w in caught] + [m for m in logs if m.startswith(("note", "warning"))]
    rec.update(host=socket.gethostname(), pid=os.getpid(), worker=_worker_address(), started=started,
               wall_s=_time.perf_counter() - t0, resumed=resumed, notes="; ".join(notes) or None)
    write_text_atomic(os.path.join(d, RECORD), json.dumps(rec, indent=1, default=_json_default))
    if task["keep"] == "summary" and rec["status"] == "done":
        for name in os.listdir(d):
            if name not in SUMMARY_FILES:
                p = os.path.join(d, name)
                shutil.rmtree(p) if os.path.isdir(p) else os.unlink(p)
    return rec


def _json_default(x):
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON serialisable: {x!r}")


# ----------------------------------------------------------------------------- the table
def results_frame(records, keys=()):
    """The results table (pandas DataFrame) of ``records`` (dicts), columns in the documented order."""
    import pandas as pd

    df = pd.DataFrame.from_records(list(records))
    if df.empty:
        return pd.DataFrame(columns=list(LEAD) + list(keys) + list(RUN_INFO))
    first = [c for c in (*LEAD[:1], *keys, *LEAD[1:], *RUN_INFO) if c in df.columns]
    tail = [c for c in PROVENANCE_COLUMNS if c in df.columns]
    middle = [c for c in df.columns if c not in first and c not in tail and c != "saved"]
    df = df[first + middle + tail]
    return df.sort_values("point", kind="stable").reset_index(drop=True)


def read_results(out: str):
    """``DIR/results.parquet`` as a DataFrame (empty when there is none yet)."""
    import pandas as pd

    path = os.path.join(out, RESULTS)
    if not os.path.exists(path):
        return results_frame([])
    return pd.read_parquet(path)


def _write_results(out: str, df, meta: dict) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    md = dict(table.schema.metadata or {})
    md[b"openmm_sedim"] = json.dumps(meta).encode()
    with atomic_path(os.path.join(out, RESULTS)) as tmp:
        pq.write_table(table.replace_schema_metadata(md), tmp)


# ----------------------------------------------------------------------------- the sweep
def _as_spec(spec) -> SweepSpec:
    if isinstance(spec, SweepSpec):
        return spec
    if isinstance(spec, dict):
        return sweep_from_dict(spec)
    if isinstance(spec, (str, os.PathLike)):
        return load_sweep(spec)
    raise ConfigError("spec", f"must be a SweepSpec, a sweep table (dict) or a path to SWEEP.toml, got {type(spec).__name__}")


def _prepare_out(spec: SweepSpec, out: str, resume: bool) -> None:
    """Refuse an ``out`` that holds another sweep (or, with ``resume``, none)."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError("--out", f"{out} exists and is not a directory")
    stored = os.path.join(out, SPEC)
    if os.path.isfile(stored):
        old = load_sweep(stored)
        if old.fingerprint() != spec.fingerprint():
            diff = next((f"point {a.id} was {a.describe()}" for a, b in zip(old.points, spec.points)
                         if a.config != b.config or a.id != b.id), f"it has {len(old.points)} points, this one {len(spec.points)}")
            raise ConfigError("--out", f"{out} holds a different sweep ({diff}); continue that one with --resume "
                              "and its own sweep.toml, or choose another --out")
        if (old.keep, old.record, old.plots) != (spec.keep, spec.record, spec.plots):
            raise ConfigError("--out", f"{out} holds this sweep with other keep/[analysis] settings; choose another --out")
    elif resume:
        raise ConfigError("--resume", f"{out} holds no sweep ({SPEC} is missing)")
    elif os.path.isdir(out) and os.listdir(out):
        raise ConfigError("--out", f"{out} is not empty and holds no sweep; choose a new or empty directory")


def _provenance(out: str, session: dict) -> dict:
    path = os.path.join(out, PROVENANCE)
    try:
        with open(path) as fh:
            prov = json.load(fh)
    except (FileNotFoundError, json.JSONDecodeError):
        prov = {"package": "openmm_sedim", "version": package_version(), "git_commit": git_revision(short=False),
                "sessions": []}
    prov["sessions"].append(session)
    write_text_atomic(path, json.dumps(prov, indent=1))
    return prov


def run_sweep(spec: SweepSpec | dict | str | os.PathLike[str], out: str | os.PathLike[str], client: Any = None,
              workers: int | None = None, threads_per_worker: int = 1,
              scheduler: str | None = None, resume: bool = False, retry_failed: bool = False,
              progress: bool = True, retries: int = 1, log: Callable[[str], None] = _stderr) -> pd.DataFrame:
    """Run every point of a sweep into ``out``; returns the results table (pandas DataFrame).

    Parameters
    ----------
    spec : SweepSpec, a sweep table (dict, relative paths from the current directory)
        or the path of a SWEEP.toml
    out : path of the sweep directory (see the module docstring); a rerun into the same
        directory with the same sweep continues it
    client : distributed.Client, optional; else see :func:`sweep_client` (``workers``,
        ``threads_per_worker``, ``scheduler``)
    resume : require ``out`` to hold this sweep already
    retry_failed : run the points recorded as failed again, from the start
    progress : progress bar on stderr (done / running / failed / total, ETA)
    retries : reruns of a task that raised (a worker killed mid-point is rerun by the
        scheduler regardless)

    Returns
    -------
    pandas.DataFrame, one row per finished point (``status`` "done" or "failed"), sorted
    by ``point``; the columns: ``point``, one per swept key (the dotted key), ``status``,
    ``cause``, ``message``, ``steps``, ``rejected``, ``sim_time``, ``frames``,
    ``chi2z_end_<k>``, the summary (:func:`openmm_sedim.analysis.summary.summary_record`)
    and ``host``, ``pid``, ``worker``, ``started``, ``wall_s``, ``resumed``, ``notes``.
    """
    spec = _as_spec(spec)
    out = os.path.abspath(os.fspath(out))
    check_cluster_args(client, workers, threads_per_worker, scheduler)
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError("retries", f"must be an integer >= 0, got {retries!r}")
    if client is None and scheduler is None:  # a cluster of our own: we pin its threads
        check_threads(spec, threads_per_worker)
    _prepare_out(spec, out, resume)
    keys = spec.keys
    records = {r["point"]: r for r in read_results(out).to_dict("records")}
    for p in spec.points:  # finished on a worker after the client that submitted it died
        if p.id not in records:
            rec = _read_record(os.path.join(out, "points", p.id))
            if rec is not None:
                records[p.id] = rec
    retry = {k for k, r in records.items() if r.get("status") == "failed"} if retry_failed else set()
    records = {k: r for k, r in records.items() if k not in retry}
    todo = [p for p in spec.points if p.id not in records]
    t_start = _time.perf_counter()
    with contextlib.ExitStack() as stack:
        c = stack.enter_context(sweep_client(client, workers, threads_per_worker, scheduler, log=log)) if todo else None
        try:
            os.makedirs(out, exist_ok=True)
        except OSError as exc:
            raise ConfigError("--out", f"cannot create {out}: {exc.strerror}") from None
        write_text_atomic(os.path.join(out, SPEC), spec.to_toml())
        os.makedirs(os.path.join(out, "points"), exist_ok=True)
        session = {"started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                   "host": socket.gethostname(), "command": " ".join(sys.argv), "points": len(spec.points),
                   "to_run": len(todo), "scheduler": scheduler or ("given client" if client is not None else "LocalCluster")}
        prov = _provenance(out, session)
        meta = {"version": prov["version"], "git_commit": prov["git_commit"], "sweep": SPEC}

        def write():
            _write_results(out, results_frame(records.values(), keys), meta)

        write()
        log(f"sweep: {len(spec.points)} points, {len(spec.points) - len(todo)} already finished, {len(todo)} to run -> {out}")
        if todo:
            _run_points(c, spec, out, todo, records, write, retries, retry, progress)
    wall = _time.perf_counter() - t_start
    df = results_frame(records.values(), keys)
    n_failed = int((df["status"] == "failed").sum()) if len(df) else 0
    log(f"sweep: {len(df)} of {len(spec.points)} points finished ({n_failed} failed) in {wall:.1f} s -> {os.path.join(out, RESULTS)}")
    return df


def _run_points(c, spec: SweepSpec, out: str, todo: list, records: dict, write, retries: int, fresh: set,
                progress: bool) -> None:
    """Submit ``todo``, put each record into ``records`` as it arrives, ``write()`` the table.

    The points in ``fresh`` (failed before) start again from nothing.
    """
    by_id = {p.id: p for p in spec.points}
    tag = spec.fingerprint()[:8]
    futures = {}
    for p in todo:
        task = {"id": p.id, "dir": os.path.join(out, "points", p.id), "config": p.config, "values": p.values,
                "record": spec.record, "plots": spec.plots, "keep": spec.keep, "fresh": p.id in fresh}
        futures[c.submit(run_point, task, key=(f"sweep-{tag}", p.index), retries=retries)] = p.id
    n_failed = sum(1 for r in records.values() if r.get("status") == "failed")
    bar = _Progress(len(spec.points), len(records) - n_failed, progress, "sweep")
    bar.failed = n_failed
    last = [0.0]

    def done(pid, f):
        if f.status == "finished":
            rec = f.result()
        else:
            exc = f.exception()
            rec = {"point": pid, **by_id[pid].values, "status": "failed", "cause": type(exc).__name__, "message": str(exc)}
        records[pid] = rec
        if _time.monotonic() - last[0] > 1.0:
            write()
            last[0] = _time.monotonic()
        return rec.get("status") == "failed"

    try:
        _collect(c, futures, done, bar)
    finally:
        bar.close()
        write()


def spec_of(out: str) -> SweepSpec:
    """The sweep stored in a sweep directory (``DIR/sweep.toml``)."""
    path = os.path.join(os.fspath(out), SPEC)
    if not os.path.isfile(path):
        raise ConfigError("--resume", f"{out} holds no sweep ({SPEC} is missing)")
    return load_sweep(path)


__all__ = ["run_sweep", "map_points", "client_mapper", "add_cluster_arguments", "sweep_client", "run_point", "read_results", "results_frame",
           "spec_of", "worker_env", "SweepSpec", "load_sweep", "sweep_from_dict"]
