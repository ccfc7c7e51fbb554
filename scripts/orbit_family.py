#!/usr/bin/env python
"""Continue one family of relative periodic orbits of a filament (N = 31, RPY) in B, with progress lines.

Wires library calls only (``experiments.periodic_orbits``):

* ``--start hopf``: the family born at the Hopf point of the drifting branch (``compute_diagram`` up to
  ``--diagram-B-max``, then ``hopf_orbit`` at the amplitudes of ``bifurcation.HOPF_AMPLITUDES``) — what
  ``openmm-sedim bifurcation --orbits`` does, without its step cap;
* ``--start helix``: the orbit the ``helix`` preset's late state lies on (B = 8000, as
  ``scripts/rpo_from_run.py``), and a second one at B − ``--dB`` (Newton from the first), so the
  family is followed towards smaller B;
* ``--resume PKL``: from the last two orbits of an earlier run's ``orbits.pkl``;
* ``--symmetry mirror+reversal`` (with ``--resume``): the orbits are symmetric half orbits
  (``RelativePeriodicOrbitProblem(symmetry=...)``, ``filament_symmetries``): the family is followed with the
  symmetric shooting (half a period per integration, exactly non-rotating; a −1 crossing of the half-map
  multipliers is reported as ``symmetry_breaking``); ``orbits.csv`` has the whole orbits (``full_orbit``);

then ``continue_orbits`` (pseudo-arclength, Floquet multipliers, located changes of stability) inside
[``--B-min``, ``--B-max``].  Writes into ``--out``: ``log.txt`` (one line per orbit or failed corrector,
as they come — a slow step is visible), ``orbits.pkl`` (the two first orbits and every orbit so far, pickled; for ``--resume``),
and at the end ``orbits.csv`` (``ORBIT_COLUMNS``, one ``orbit_row`` per orbit) and ``events.json``.

    python scripts/orbit_family.py --start hopf --B-max 6000 --out runs/orbits_hopf
    python scripts/orbit_family.py --start helix --B-min 3900 --out runs/orbits_helix
    python scripts/orbit_family.py --resume half.pkl --symmetry mirror+reversal --B-min 4000 --out runs/orbits_sym
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from openmm_sedim.experiments import periodic_orbits as po  # noqa: E402


def _first_orbits(args, P, log):
    if args.resume:
        prev = pickle.load(open(args.resume, "rb"))
        return prev[-2], prev[-1]
    if args.start == "hopf":
        from openmm_sedim.experiments.bifurcation import HOPF_AMPLITUDES, compute_diagram

        d = compute_diagram(31, "rpy", B_max=args.diagram_B_max)
        br, b = next((br, b) for br in d.branches for b in br.bifurcations if b.kind == "hopf")
        log(f"Hopf point B = {b.B:.10g} on {br.name}")
        from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem

        re = RelativeEquilibriumProblem(31, "rpy")
        return tuple(po.hopf_orbit(P, re, b.point.u, b.B, a) for a in HOPF_AMPLITUDES)
    from openmm_sedim.config import params
    from openmm_sedim.engine.simulation import SedimentationSimulation
    from openmm_sedim.model.build import build_model

    cfg = params.load_config(params.preset_path("helix"), {})
    sim = SedimentationSimulation(build_model(cfg))
    sim.run_until(cfg.run.time)
    B = cfg.model.field
    first = P.floquet(po.orbit_from_run(P, sim.positions, B, 8000.0), k=4)
    second = P.solve(P.pack(first.positions, first.period, first.rotation, first.drift), B - args.dB)
    return first, second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--start", choices=("hopf", "helix"), default="hopf")
    ap.add_argument("--resume", help="orbits.pkl of an earlier run: continue from its last two orbits")
    ap.add_argument("--out", required=True)
    ap.add_argument("--B-max", type=float, default=6000.0)
    ap.add_argument("--B-min", type=float, default=10.0)
    ap.add_argument("--dB", type=float, default=50.0, help="--start helix: B of the first minus that of the second")
    ap.add_argument("--diagram-B-max", type=float, default=4000.0)
    ap.add_argument("--max-steps", type=int, default=200)
    ap.add_argument("--name", help="the family's name in log.txt and orbits.csv (default: --start)")
    ap.add_argument("--symmetry", choices=tuple(po.filament_symmetries(31)),
                    help="with --resume: the pickled orbits are symmetric half orbits of this symmetry")
    args = ap.parse_args()
    if args.symmetry and not args.resume:
        ap.error("--symmetry needs --resume (symmetric half orbits to start from)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "log.txt", "a", buffering=1)
    t0, cpu0 = time.perf_counter(), time.process_time()

    def log(s):
        logf.write(f"[{time.perf_counter() - t0:8.1f} s, {time.process_time() - cpu0:8.1f} s CPU] {s}\n")

    P, _ = po.filament_orbit_problem(31, symmetry=po.filament_symmetries(31)[args.symmetry] if args.symmetry else None)
    first, second = _first_orbits(args, P, log)
    done: list = []
    floquet = P.floquet

    def recording_floquet(o, k=4, **kw):  # every accepted orbit goes through floquet: save it at once
        o = floquet(o, k, **kw)
        done.append(o)
        pickle.dump(done, open(out / "orbits.pkl", "wb"))
        return o

    first, second = (floquet(o, 4) if o.multipliers is None else o for o in (first, second))
    done += [first, second]
    pickle.dump(done, open(out / "orbits.pkl", "wb"))
    P.floquet = recording_floquet
    for o in (first, second):
        log(f"start: B = {o.B:.6f} T = {o.period:.6g} phi = {o.rotation:.6g} |mu| = {o.max_multiplier:.6g}")
    name = args.name or args.start
    fam = po.continue_orbits(P, first, second, args.B_max, B_min=args.B_min, name=name,
                             max_steps=args.max_steps, log=log)
    log(f"end: {fam.end}")
    P.floquet = floquet
    rows = [po.orbit_row(P, P.full_orbit(o), name) for o in fam.orbits]
    lines = ["# " + " ".join(["python scripts/orbit_family.py"] + sys.argv[1:]), ",".join(po.ORBIT_COLUMNS)]
    lines += [",".join(r[k] if isinstance(r[k], str) else f"{r[k]:.12g}" for k in po.ORBIT_COLUMNS) for r in rows]
    (out / "orbits.csv").write_text("\n".join(lines) + "\n")
    (out / "events.json").write_text(json.dumps({"events": fam.events, "end": fam.end,
                                                 "cpu_s": time.process_time() - cpu0}, indent=2) + "\n")
    log(f"wrote {out / 'orbits.csv'} ({len(rows)} orbits, {P.n_flows} integrations)")


if __name__ == "__main__":
    main()
