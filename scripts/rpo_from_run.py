#!/usr/bin/env python
"""The relative periodic orbit of a run's late state: the `helix` preset (B = 8000) by default.

Wires library calls only: the preset is run to its end with the package's integrator and its noise
(``SedimentationSimulation``), then ``experiments.periodic_orbits.orbit_from_run`` follows the
deterministic flow from that state for ``--record`` time units, takes the period of |χ₂,⊥| as the
guess (or 2× or 3× it, whichever closes best), shoots (Newton–Krylov, residual ≤ 1e-8 b) and
``floquet`` gives the leading multipliers; prints the ``orbit_row`` (period, rotation and drift per
period, helix pitch and radius with both angles, the period means of χ₂,z and |χ₂,⊥|, the range of
|χ₂,⊥|, |μ|max) and the CPU time.

    python scripts/rpo_from_run.py                       # helix preset, B = 8000
    python scripts/rpo_from_run.py --preset helix --record 8000
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import time  # noqa: E402

from openmm_sedim.config import params  # noqa: E402
from openmm_sedim.engine.simulation import SedimentationSimulation  # noqa: E402
from openmm_sedim.experiments import periodic_orbits as po  # noqa: E402
from openmm_sedim.model.build import build_model  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--preset", default="helix", help="a one-filament preset (default helix)")
    ap.add_argument("--record", type=float, default=8000.0, help="deterministic record for the period guess")
    args = ap.parse_args()
    cpu = time.process_time()
    cfg = params.load_config(params.preset_path(args.preset), {})
    sim = SedimentationSimulation(build_model(cfg))
    sim.run_until(cfg.run.time)
    B = cfg.model.field
    print(f"{args.preset}: B = {B:g}, state at t = {sim.time:g} ({time.process_time() - cpu:.0f} s CPU)", flush=True)
    problem, _ = po.filament_orbit_problem(cfg.model.beads, cfg.hydrodynamics.mobility, cfg.model.bond_stiffness,
                                           radius=cfg.hydrodynamics.radius)
    orbit = problem.floquet(po.orbit_from_run(problem, sim.positions, B, args.record), k=4)
    row = po.orbit_row(problem, orbit, args.preset)
    for k in po.ORBIT_COLUMNS:
        print(f"{k:>14s} {row[k]}")
    print(f"{'multipliers':>14s} {', '.join(f'{m:.4g}' for m in orbit.multipliers)}")
    print(f"{'cpu_s':>14s} {time.process_time() - cpu:.0f} ({problem.n_flows} integrations over a period or record)")


if __name__ == "__main__":
    main()
