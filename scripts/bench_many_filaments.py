#!/usr/bin/env python
"""Benchmark: many filaments against a baseline commit, as ratios measured in one run.

100 filaments × 31 beads stacked 60 b apart along z, B = 195, RPY, CPU platform,
t = 0 → 300 with no reporters, at the default tolerance 1e-4, for the
Rosenbrock-W schemes and the variable-order BDF (``integrator.method = "bdf"``).  Every variant runs
in its own subprocess (threads pinned through the environment: BLAS 1, OpenMM and
numba as stated), the baseline from ``git archive`` of the given commit on
PYTHONPATH, this tree for the others.  Reported: wall time, time units per second
and the ratio to the baseline, steps, velocity evaluations, and the RMS bead-position error at t = 300
against a tight reference (ROS34PW2 at tolerance 1e-8, checked against 1e-7).
Each timed variant runs ``--repeat`` times interleaved; the minimum wall counts.
The load average (``os.getloadavg``) is printed beside each number: the machine is shared.

    python scripts/bench_many_filaments.py --baseline e8e2747
    python scripts/bench_many_filaments.py --baseline e8e2747 --quick   # t = 0 → 60
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
import io

import numpy as np

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

WORKER = r"""
import json, sys, time
import numpy as np
from openmm_sedim import SedimentationSimulation, build_model, config_from_dict
cfg = config_from_dict(json.loads(sys.argv[1]))
sim = SedimentationSimulation(build_model(cfg))
sim.dynamics.velocity(sim.positions)  # loads the numba cache outside the timing
t = time.perf_counter()
sim.run_until(cfg.run.time)
wall = time.perf_counter() - t
np.save(sys.argv[2], sim.positions)
evals = getattr(sim.dynamics, "n_force_evals", 0) - 1  # velocity evaluations after the warm-up (-1: not counted)
import openmm_sedim
print(json.dumps({"tree": openmm_sedim.__file__, "wall": wall, "steps": sim.currentStep, "rejected": sim.integrator.n_rejected, "evals": evals}))
"""


def config(T, threads, **integrator):
    return {
        "model": {"filaments": 100, "field": 195.0},
        "initial": {"separation": 60.0},
        "integrator": integrator,
        "run": {"time": T, "report_interval": T, "platform": "CPU", "threads": threads},
    }


def run(tree, cfg, out, numba_threads):
    env = dict(os.environ, PYTHONPATH=tree, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               OPENMM_CPU_THREADS=str(cfg["run"]["threads"]), NUMBA_NUM_THREADS=str(numba_threads))
    load = os.getloadavg()[0]
    # cwd: the temporary folder, not the caller's (``python -c`` puts the cwd first on sys.path, so run
    # from the repository root every variant, the baseline too, would import this tree)
    res = subprocess.run([sys.executable, "-c", WORKER, json.dumps(cfg), out], env=env, capture_output=True,
                         text=True, check=True, cwd=os.path.dirname(out))
    r = json.loads(res.stdout.strip().splitlines()[-1])
    r["load"] = (load + os.getloadavg()[0]) / 2
    return r


def extract(commit, dest):
    data = subprocess.run(["git", "-C", HERE, "archive", commit], capture_output=True, check=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def rms(a, b):
    return float(np.sqrt(np.mean((np.load(a) - np.load(b)) ** 2)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--baseline", default="e8e2747", help="commit of the baseline (default: %(default)s)")
    ap.add_argument("--quick", action="store_true", help="t = 0 → 60 instead of 300")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    T = 60.0 if args.quick else 300.0
    import numba
    import openmm
    print(f"# {platform.node()} {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; python "
          f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, openmm {openmm.__version__}")
    with tempfile.TemporaryDirectory() as tmp:
        base = extract(args.baseline, os.path.join(tmp, "base"))
        ref = os.path.join(tmp, "ref.npy")
        chk = os.path.join(tmp, "chk.npy")
        run(HERE, config(T, 1, method="rosenbrock", scheme="ros34pw2", tolerance=1e-8), ref, 1)
        run(HERE, config(T, 1, method="rosenbrock", scheme="ros34pw2", tolerance=1e-7), chk, 1)
        print(f"reference (ros34pw2, tol 1e-8) vs tol 1e-7: RMS difference {rms(ref, chk):.2e} b")
        variants = [
            ("baseline " + args.baseline, base, config(T, 1), 1),
            ("ros2", HERE, config(T, 1, method="rosenbrock"), 1),
            ("ros34pw2", HERE, config(T, 1, method="rosenbrock", scheme="ros34pw2"), 1),
            ("ros2, 2 threads", HERE, config(T, 2, method="rosenbrock"), 2),
            ("ros34pw2, 2 threads", HERE, config(T, 2, method="rosenbrock", scheme="ros34pw2"), 2),
            ("bdf (default: auto)", HERE, config(T, 1), 1),
            ("bdf, 2 threads", HERE, config(T, 2), 2),
        ]
        best = {}
        for rep in range(args.repeat):
            for name, tree, cfg, nt in variants:
                out = os.path.join(tmp, f"v{len(best)}.npy")
                r = run(tree, cfg, out, nt)
                r["err"] = rms(out, ref)
                if name not in best or r["wall"] < best[name]["wall"]:
                    best[name] = r
        w0 = best[variants[0][0]]["wall"]
        print(f"\n100 x 31 beads, stacked 60 b, B = 195, t = 0 -> {T:g}, tolerance 1e-4 (min of {args.repeat} interleaved runs)")
        print(f"{'variant':36s} {'wall s':>7s} {'t.u./s':>7s} {'ratio':>6s} {'steps':>6s} {'rej':>4s} {'evals':>6s} {'RMS err [b]':>11s} {'load':>5s}")
        for name, *_ in variants:
            r = best[name]
            print(f"{name:36s} {r['wall']:7.2f} {T / r['wall']:7.1f} {w0 / r['wall']:6.2f} {r['steps']:6d} "
                  f"{r['rejected']:4d} {r['evals'] if r['evals'] >= 0 else '-':>6} {r['err']:11.2e} {r['load']:5.1f}")
        print(f"the baseline imported {best[variants[0][0]]['tree']}, the others {best[variants[-1][0]]['tree']}")
        if best[variants[0][0]]["tree"] == best[variants[-1][0]]["tree"]:
            raise SystemExit("the baseline ran this tree's package: the comparison is void")


if __name__ == "__main__":
    main()
