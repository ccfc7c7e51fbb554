#!/usr/bin/env python
"""Benchmark: the harmonic bending force as pair springs against the three-body form, as ratios in one run.

The harmonic bending (κ/2b³)|r₁ − 2r₂ + r₃|² is a quadratic form in the positions.  The package
builds it as zero-rest-length pair springs (``openmm_sedim.model.forces.harmonic_bending_pairs``,
a ``CustomBondForce``); the three-body form is the ``CustomCompoundBondForce`` over the triplets
with the same energy (``BENDING_EXPRESSIONS["harmonic"]``), which the package used before.  For
each case and platform the script times ``getState(getForces=True)`` of the bending group alone
(``--repeat`` interleaved rounds of ``--calls`` calls, the minimum per round counts), prints both
times, their ratio and the largest difference of the forces relative to the largest force.
OpenMM's CPU platform runs on ``--threads`` threads (pinned); the Reference platform on one.

    python scripts/bench_forces.py
    python scripts/bench_forces.py --threads 1 --repeat 5
"""

import argparse
import os
import platform
import sys
import time

import numpy as np
import openmm

from openmm_sedim.engine.dynamics import make_context, state_forces
from openmm_sedim.model.forces import BENDING_EXPRESSIONS, FORCE_GROUPS, make_bending_force, triplet_bending_force

CASES = [(1, 31), (100, 31), (1, 3000)]


def context(force, n, plat, threads):
    """A force-only Context of n particles with ``force`` (the package's ``make_context``)."""
    system = openmm.System()
    for _ in range(n):
        system.addParticle(1.0)
    system.addForce(force)
    return make_context(system, plat, threads)


def positions(n_filaments, beads, seed=0):
    """Stacked wavy chains, 60 b apart, jittered: a bent state with forces everywhere."""
    rng = np.random.default_rng(seed)
    s = np.arange(beads, dtype=float)
    out = [np.stack([s, 2.0 * np.sin(2 * np.pi * s / beads), 60.0 * k + 0.5 * np.cos(3 * s / beads)], axis=1)
           for k in range(n_filaments)]
    return np.concatenate(out) + 0.05 * rng.standard_normal((n_filaments * beads, 3))


def forces(ctx):
    return state_forces(ctx.getState(getForces=True, groups={FORCE_GROUPS["bending"]}))


def per_call(ctx, calls):
    t = time.perf_counter()
    for _ in range(calls):
        ctx.getState(getForces=True, groups={FORCE_GROUPS["bending"]})
    return (time.perf_counter() - t) / calls


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--threads", type=int, default=2, help="OpenMM CPU platform threads (default 2)")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--calls", type=int, default=200, help="force calls per round and variant (default 200)")
    ap.add_argument("--platforms", nargs="+", default=["CPU", "Reference"], help="OpenMM platforms")
    args = ap.parse_args(argv)
    if args.threads < 1 or args.repeat < 1 or args.calls < 1:
        ap.error("--threads, --repeat and --calls must be at least 1")
    print(f"# {platform.machine()}, {os.cpu_count()} CPUs; python {platform.python_version()}, "
          f"numpy {np.__version__}, openmm {openmm.__version__}; CPU platform threads {args.threads}")
    print(f"{'case':>14} {'platform':>9} {'triplets ms':>12} {'pairs ms':>9} {'ratio':>6} {'max |ΔF|/max|F|':>17}")
    for m, N in CASES:
        pos = positions(m, N)
        for plat in args.platforms:
            ctxs = {}
            triplets = triplet_bending_force(m, N, BENDING_EXPRESSIONS["harmonic"], 1.0)
            for name, f in (("triplets", triplets), ("pairs", make_bending_force(m, N, 1.0))):
                ctxs[name] = context(f, m * N, plat, args.threads)
                ctxs[name].setPositions(pos)
            F_t, F_p = forces(ctxs["triplets"]), forces(ctxs["pairs"])
            diff = float(np.max(np.abs(F_t - F_p)) / np.max(np.abs(F_t)))
            calls = max(1, args.calls // max(1, m * N // 3100))
            best = {"triplets": np.inf, "pairs": np.inf}
            for _ in range(args.repeat):
                for name in best:
                    best[name] = min(best[name], per_call(ctxs[name], calls))
            print(f"{f'{m} x {N}':>14} {plat:>9} {1e3 * best['triplets']:12.3f} {1e3 * best['pairs']:9.3f} "
                  f"{best['triplets'] / best['pairs']:6.2f} {diff:17.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
