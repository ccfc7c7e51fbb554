#!/usr/bin/env python
"""Throughput and overhead of the sweep engine (openmm_sedim.app.sweep) on this machine.

The same single-filament sweep (``--points`` values of B, one noisy run each, N = 31, RPY)
three ways, in one run, every thread pinned to one (BLAS, numba, OpenMM):

1. a plain loop in this process: ``run_point`` (the engine's task: run job, analysis,
   record) called point after point, no Dask;
2. the engine on a LocalCluster of 1 worker process;
3. the engine on a LocalCluster of one worker per core (``--workers`` to override).

Reports the throughput ratio (2)/(3) (target ≥ 1.8 on 2 cores), the per-point overhead
of the engine (1 worker) against the plain loop in wall time (target ≤ 5 % for points of
≥ 10 s) and in CPU seconds of every process involved (client, scheduler, workers: a measure
that other load on a shared machine does not inflate), the cluster start-up times, and
checks that the three give the same table.  The cluster
start-up and the first task of each worker (imports, initialisation) are timed apart
from the sweep: short warm-up points run on the workers (and one in the loop's process)
before the clock starts.  Prints the load average
before and after: on a shared machine the ratio is depressed by other work.

    python scripts/bench_sweep.py                      # 16 points of ~10 s (t = 10⁵), ~7 min on 2 idle cores
    python scripts/bench_sweep.py --points 4 --time 2000   # smoke test
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENMM_CPU_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pandas  # noqa: E402,F401  (imported here, once: the engine's table, not a per-point cost)
import pyarrow.parquet  # noqa: E402,F401

from openmm_sedim.app.sweep import cpu_count, map_points, run_point, run_sweep, sweep_client  # noqa: E402
from openmm_sedim.app.sweep_spec import sweep_from_dict  # noqa: E402
from openmm_sedim.io.fileio import provenance, write_text_atomic  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--points", type=int, default=16, help="values of B (default 16)")
    p.add_argument("--time", type=float, default=100000.0,
                   help="simulated time per point (default 100000: ~10 s a point, as the overhead target is stated for; "
                        "12000, the earlier default, takes ~1.3 s on the current code)")
    p.add_argument("--workers", type=int, default=None, help="workers of the parallel run (default: one per core)")
    p.add_argument("--out", default="runs/bench_sweep", help="output folder for bench_sweep.json (default runs/bench_sweep)")
    return p


def _spec(points: int, t: float):
    B = [float(round(b)) for b in np.geomspace(400.0, 4000.0, points)]
    return sweep_from_dict({
        "keep": "summary",
        "base": {"model": {"beads": 31}, "noise": {"amplitude": 1e-6}, "run": {"time": t, "report_interval": t / 100}},
        "sweep": {"grid": {"model.field": B}},
    })


def _tasks(spec, out):
    return [{"id": p.id, "dir": os.path.join(out, "points", p.id), "config": p.config, "values": p.values,
             "record": spec.record, "plots": spec.plots, "keep": spec.keep, "fresh": False} for p in spec.points]


def _warm(task):
    """A short point, as the loop's warm-up: imports, numba and OpenMM initialisation of the worker."""
    run_point(task)
    return os.getpid()


def _loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def _cpu_seconds():
    """CPU time (user + system) of the calling process so far [s]."""
    t = os.times()
    return t.user + t.system


def _engine(spec, root, workers, log):
    t0 = time.perf_counter()
    with sweep_client(workers=workers, log=log, dashboard_address=":0") as c:
        t_start = time.perf_counter() - t0
        warm = _tasks(_spec(2 * workers, 100.0), os.path.join(root, f"warm{workers}"))
        pids = set(map_points(_warm, warm, client=c))
        cpu0 = _cpu_seconds() + sum(c.run(_cpu_seconds).values())
        t0 = time.perf_counter()
        df = run_sweep(spec, os.path.join(root, f"engine{workers}"), client=c, progress=False, log=log)
        wall = time.perf_counter() - t0
        cpu = _cpu_seconds() + sum(c.run(_cpu_seconds).values()) - cpu0  # client + scheduler + workers
    return df, wall, t_start, len(pids), cpu


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    a = _parser().parse_args(argv)
    n_par = a.workers or cpu_count()
    spec = _spec(a.points, a.time)
    root = tempfile.mkdtemp(prefix="bench_sweep.")
    log = lambda s: print(s, flush=True)  # noqa: E731
    load0 = _loadavg()
    try:
        # 1. plain loop, after one warm-up point (imports, caches)
        warm = _tasks(_spec(1, 100.0), os.path.join(root, "warm"))
        run_point(warm[0])
        t0, cpu0 = time.perf_counter(), _cpu_seconds()
        loop = [run_point(t) for t in _tasks(spec, os.path.join(root, "loop"))]
        t_loop, cpu_loop = time.perf_counter() - t0, _cpu_seconds() - cpu0
        per_point = np.array([r["wall_s"] for r in loop])
        log(f"plain loop: {len(loop)} points in {t_loop:.1f} s (per point {per_point.mean():.2f} s, "
            f"min {per_point.min():.2f}, max {per_point.max():.2f})")
        # 2. one worker, 3. one worker per core
        df1, t1, s1, _, cpu1 = _engine(spec, root, 1, log)
        dfn, tn, sn, nw, cpun = _engine(spec, root, n_par, log)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    load1 = _loadavg()
    cols = [c for c in df1.columns if c.startswith(("chi2z_", "chi4z_", "chi2perp_abs_", "omega_")) or c == "steps"]
    same = all(np.array_equal(df1[c].to_numpy(float), dfn[c].to_numpy(float), equal_nan=True)
               and np.array_equal(df1[c].to_numpy(float), np.array([r[c] for r in loop], float), equal_nan=True)
               for c in cols)
    ratio = t1 / tn
    overhead = (t1 - t_loop) / t_loop
    res = {
        "points": a.points, "sim_time_per_point": a.time, "cores": cpu_count(), "parallel_workers": n_par,
        "mean_point_s": float(per_point.mean()), "loop_s": t_loop, "engine_1_worker_s": t1,
        f"engine_{n_par}_workers_s": tn, "throughput_ratio": ratio, "overhead_per_point": overhead,
        "overhead_per_point_s": (t1 - t_loop) / a.points, "cpu_loop_s": cpu_loop, "cpu_engine_1_worker_s": cpu1,
        f"cpu_engine_{n_par}_workers_s": cpun, "cpu_overhead_1_worker": (cpu1 - cpu_loop) / cpu_loop,
        f"cpu_overhead_{n_par}_workers": (cpun - cpu_loop) / cpu_loop, "cluster_start_1_s": s1, f"cluster_start_{n_par}_s": sn,
        "workers_seen": nw, "same_results": bool(same), "loadavg_before": load0, "loadavg_after": load1,
        "command": provenance(__file__, argv),
    }
    os.makedirs(a.out, exist_ok=True)
    write_text_atomic(os.path.join(a.out, "bench_sweep.json"), json.dumps(res, indent=1) + "\n")
    print()
    print(f"{a.points} points of t = {a.time:g} (mean {per_point.mean():.2f} s each in the loop), {cpu_count()} cores")
    print(f"plain loop            {t_loop:8.1f} s")
    print(f"engine, 1 worker      {t1:8.1f} s   overhead vs loop {100 * overhead:+.1f} % "
          f"({(t1 - t_loop) / a.points:+.2f} s per point; target <= 5 % for points >= 10 s); cluster start {s1:.1f} s")
    print(f"engine, {n_par} workers     {tn:8.1f} s   throughput ratio {ratio:.2f}x (target >= 1.8x on 2 cores); "
          f"cluster start {sn:.1f} s")
    print(f"CPU seconds (user + system of every process of the run; insensitive to other load): loop {cpu_loop:.1f}, "
          f"engine 1 worker {cpu1:.1f} ({100 * (cpu1 - cpu_loop) / cpu_loop:+.1f} %), "
          f"{n_par} workers {cpun:.1f} ({100 * (cpun - cpu_loop) / cpu_loop:+.1f} %)")
    print(f"same table from all three: {same}")
    print(f"load average (1, 5, 15 min) before: {load0}; after: {load1}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
