#!/usr/bin/env python
"""Benchmark: one long filament by the matrix-free Krylov path against the dense direct path.

One filament of N beads (RPY, B = 1000, straight + a seeded 1e-3 b kick), adaptive
ROS2 (or ``--method bdf``) at tolerance 1e-4 for ``--steps`` accepted steps from t = 0.  Each (N, solver)
runs in its own subprocess with BLAS, OpenMM and numba pinned to one thread, so its
peak memory (``ru_maxrss``) is its own.  Printed per run: seconds per step, the step
in units of one matrix-free product at the same N (timed in the same process), GMRES
iterations per linear solve, mobility products per step (velocity evaluations +
iterations), the mean step, the preconditioner's band builds and LUs over the run (the
direct path: its LUs), and the peak memory.  A second table gives the GMRES
iterations of one solve at N = 1000 against g = γh and the preconditioner's reach.
The load average is printed beside every number (the machine is shared).

    python scripts/bench_long_filament.py            # N = 250 … 3000 (a few minutes)
    python scripts/bench_long_filament.py --quick    # N = 250, 1000
    python scripts/bench_long_filament.py --quick --steps 24 --method bdf
"""

import argparse
import json
import os
import platform
import subprocess
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

WORKER = r"""
import json, resource, sys, time
import numpy as np
from openmm_sedim import SedimentationSimulation, build_model, config_from_dict
from openmm_sedim.engine.bdf import BDF
from openmm_sedim.engine.integrators import RosenbrockW
from openmm_sedim.engine.linsolve import KrylovSolver
from openmm_sedim.hydro.dispatch import mobility_apply
N, solver, steps, method = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
cfg = config_from_dict({"model": {"beads": N, "field": 1000.0},
                        "hydrodynamics": {"method": "dense" if solver == "direct" else "numba"},
                        "run": {"time": 1e4, "report_interval": 1e4}})
integ = BDF(0.01, 1e-4, linear_solver=solver) if method == "bdf" else RosenbrockW(0.01, 1e-4, linear_solver=solver)
sim = SedimentationSimulation(build_model(cfg), integrator=integ)
sim.positions = sim.positions + 1e-3 * np.random.default_rng(1).standard_normal(sim.positions.shape)
F = sim.dynamics.forces(sim.positions)
mobility_apply(sim.positions, F, "rpy", "numba")
t = time.perf_counter(); reps = 0
while reps < 3 or time.perf_counter() - t < 0.3:
    mobility_apply(sim.positions, F, "rpy", "numba"); reps += 1
product = (time.perf_counter() - t) / reps
if solver == "krylov":  # one-time set-up (imports, the Hessian's CSR pattern) outside the timing, as the JIT above
    KrylovSolver().factor(sim.dynamics, sim.positions, 1.0)
n0 = sim.dynamics.n_force_evals
t = time.perf_counter()
sim.step(steps)
wall = time.perf_counter() - t
s = sim.integrator.solver
print(json.dumps({"wall": wall / steps, "product": product, "its": s.n_iterations / max(1, s.n_solve),
                  "products": (sim.dynamics.n_force_evals - n0 + s.n_iterations) / steps,
                  "h": sim.time / steps, "rejected": sim.integrator.n_rejected,
                  "builds": getattr(s, "n_band", 0), "lus": getattr(s, "n_lu", s.n_factor),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

SWEEP = r"""
import json, math, sys
import numpy as np
from openmm_sedim import SedimentationSimulation, build_model, config_from_dict
from openmm_sedim.engine.linsolve import KrylovSolver, LinearSolveError
N = int(sys.argv[1])
cfg = config_from_dict({"model": {"beads": N, "field": 1000.0}, "hydrodynamics": {"method": "numba"},
                        "run": {"time": 1e4, "report_interval": 1e4}})
sim = SedimentationSimulation(build_model(cfg))
sim.positions = sim.positions + 1e-3 * np.random.default_rng(1).standard_normal(sim.positions.shape)
sim.step(8)  # a bent state, h ~ 1
dyn, pos = sim.dynamics, sim.positions
rhs = dyn.velocity(pos)
out = {}
for reach in (1, 4, 8, 16):
    for g in (0.1, 1.0, 10.0, 100.0):
        k = KrylovSolver(reach=reach)
        k.factor(dyn, pos, g)
        try:
            k.solve(rhs, 1e-8 * math.sqrt(float(np.mean(rhs ** 2))))
            out[f"{reach},{g}"] = k.last_iterations
        except LinearSolveError:
            out[f"{reach},{g}"] = -k.max_iter  # not converged within max_iter
print(json.dumps(out))
"""


def env():
    return dict(os.environ, PYTHONPATH=HERE, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
                OPENMM_CPU_THREADS="1", NUMBA_NUM_THREADS="1")


def worker(code, *args):
    load = os.getloadavg()[0]
    res = subprocess.run([sys.executable, "-c", code, *map(str, args)], env=env(), capture_output=True, text=True,
                         check=True)
    r = json.loads(res.stdout.strip().splitlines()[-1])
    return r, (load + os.getloadavg()[0]) / 2


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--dense-max", type=int, default=1000, help="largest N for the dense direct path")
    ap.add_argument("--sizes", type=int, nargs="+", help="the N to run (default: 250 … 3000, or 250 1000 with --quick)")
    ap.add_argument("--sweep-only", action="store_true", help="only the iteration table")
    ap.add_argument("--no-sweep", action="store_true", help="without the iteration table")
    ap.add_argument("--method", choices=("ros2", "bdf"), default="ros2",
                    help="the integrator at tolerance 1e-4 (default: %(default)s); compare methods by t.u./s, "
                         "not per step (their steps differ)")
    args = ap.parse_args()
    sizes = args.sizes or ((250, 1000) if args.quick else (250, 500, 1000, 2000, 3000))
    import numba
    import numpy
    import openmm
    print(f"# {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs; python {platform.python_version()}, "
          f"numpy {numpy.__version__}, numba {numba.__version__}, openmm {openmm.__version__}; one thread everywhere")
    print(f"\none filament, B = 1000, {args.method} tol 1e-4, {args.steps} steps from straight + 1e-3 kick")
    print(f"{'N':>5s} {'solver':>7s} {'s/step':>8s} {'product ms':>10s} {'step/product':>12s} {'its/solve':>9s} "
          f"{'products/step':>13s} {'mean h':>7s} {'t.u./s':>7s} {'rej':>4s} {'builds/LUs':>10s} {'peak MB':>8s} {'load':>5s}")
    for N in () if args.sweep_only else sizes:
        for solver in ("krylov", "direct"):
            if solver == "direct" and N > args.dense_max:
                continue
            r, load = worker(WORKER, N, solver, args.steps, args.method)
            print(f"{N:5d} {solver:>7s} {r['wall']:8.3f} {r['product'] * 1e3:10.2f} {r['wall'] / r['product']:12.1f} "
                  f"{r['its']:9.1f} {r['products']:13.1f} {r['h']:7.3f} {r['h'] / r['wall']:7.2f} {r['rejected']:4d} "
                  f"{str(r['builds']) + '/' + str(r['lus']):>10s} {r['rss_mb']:8.0f} {load:5.1f}")
    if args.no_sweep:
        return
    N = 1000
    r, load = worker(SWEEP, N)
    print(f"\nGMRES iterations of one solve (I + g H K) x = v to a relative residual 1e-8, N = {N} (load {load:.1f})")
    print("reach \\ g " + " ".join(f"{g:>6g}" for g in (0.1, 1.0, 10.0, 100.0)))
    for reach in (1, 4, 8, 16):
        print(f"{reach:9d} " + " ".join(f"{r[f'{reach},{g}']:6d}" if r[f"{reach},{g}"] > 0 else f"{'>' + str(-r[f'{reach},{g}']):>6s}"
                                      for g in (0.1, 1.0, 10.0, 100.0)))


if __name__ == "__main__":
    main()
