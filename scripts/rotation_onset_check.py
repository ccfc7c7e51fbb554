#!/usr/bin/env python
"""Independent checks of the onset of rotation (the orbit pitchfork of ``openmm-sedim bifurcation --rotation-onset``).

Wires library calls only (``experiments.periodic_orbits``), N = 31, RPY:

1. the rotating orbit of the ``helix`` preset's late state at B = 8000 (``orbit_from_run``, as
   ``scripts/rpo_from_run.py``);
2. the rotating family by fixed-B plain shootings (``RelativePeriodicOrbitProblem.solve``, the secant
   of the last two orbits as the guess) at ``--B`` (default 7990 7980 7970 7966 7964): φ² against B is
   linear near a pitchfork; its zero (linear fit through the two nearest points and a quadratic fit
   through all) is an estimate of the onset that does not use the symmetric shooting;
3. the symmetric (non-rotating) orbit at ``--B-sym`` (default 7950; ``mirror_guess`` of the plain orbit
   there, symmetric shooting): the defect of the plain orbit under each candidate symmetry, the
   half-map multipliers λ, their squares against the plain shooting's multipliers μ at the same B,
   by forward differences at the default step and by central differences at ``--fd-steps``
   (``floquet(central=True)``, as ``locate_orbit_pitchfork``).

Prints one line per orbit and writes ``--out``/rotating_orbits.csv (B, T, φ, φ²) if ``--out`` is given.

    python scripts/rotation_onset_check.py
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from openmm_sedim.config import params  # noqa: E402
from openmm_sedim.engine.simulation import SedimentationSimulation  # noqa: E402
from openmm_sedim.experiments import periodic_orbits as po  # noqa: E402
from openmm_sedim.model.build import build_model  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--B", type=float, nargs="*", default=[7990.0, 7980.0, 7970.0, 7966.0, 7964.0])
    ap.add_argument("--B-sym", type=float, default=7950.0)
    ap.add_argument("--fd-steps", type=float, nargs="*", default=[1e-3])
    ap.add_argument("--out", help="directory for rotating_orbits.csv")
    args = ap.parse_args()
    cpu0 = time.process_time()

    def say(s):
        print(f"[{time.process_time() - cpu0:7.1f} s CPU] {s}", flush=True)

    cfg = params.load_config(params.preset_path("helix"), {})
    sim = SedimentationSimulation(build_model(cfg))
    sim.run_until(cfg.run.time)
    P, _ = po.filament_orbit_problem(31)
    orbits = [po.orbit_from_run(P, sim.positions, cfg.model.field, 8000.0)]

    def u(o):
        return P.pack(o.positions, o.period, o.rotation, o.drift)

    say(f"B = {orbits[0].B:.6f}: T = {orbits[0].period:.8g} phi = {orbits[0].rotation:.10g}")
    for B in args.B:
        g = u(orbits[-1])
        if len(orbits) >= 2:
            a, b = orbits[-2], orbits[-1]
            g = g + (B - b.B) / (b.B - a.B) * (u(b) - u(a))
        orbits.append(P.solve(g, B, ref=u(orbits[-1])))
        o = orbits[-1]
        say(f"B = {B:.6f}: T = {o.period:.8g} phi = {o.rotation:.10g} phi^2 = {o.rotation ** 2:.10g} "
            f"residual {o.residual:.2g}")
    B = np.array([o.B for o in orbits])
    p2 = np.array([o.rotation ** 2 for o in orbits])
    i = np.argsort(B)[:2]
    if len(B) < 3:
        args.out = None
    else:
        lin = B[i[0]] - p2[i[0]] * (B[i[1]] - B[i[0]]) / (p2[i[1]] - p2[i[0]])
        c = np.polyfit(B - B.min(), p2, 2)
        roots = np.roots(c) + B.min()
        quad = float(min((r.real for r in roots if abs(r.imag) < 1e-9), key=lambda r: abs(r - lin)))
        say(f"phi^2 = 0: linear through B = {B[i[0]]:g}, {B[i[1]]:g}: {lin:.8g}; quadratic through all {len(B)}: {quad:.8g}")
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            lines = ["# " + " ".join(["python scripts/rotation_onset_check.py"] + sys.argv[1:]), "B,period,rotation,rotation_sq"]
            lines += [f"{o.B:.10g},{o.period:.12g},{o.rotation:.12g},{o.rotation ** 2:.12g}" for o in sorted(orbits, key=lambda o: o.B)]
            (out / "rotating_orbits.csv").write_text("\n".join(lines) + "\n")

    # the symmetric orbit at B_sym: which symmetry, and λ² against μ
    plain = P.solve(u(orbits[-1]), args.B_sym)  # below the onset the plain shooting lands on the non-rotating orbit
    say(f"plain B = {args.B_sym:g}: T = {plain.period:.10g} phi = {plain.rotation:.3g}")
    for name, sym in po.filament_symmetries(31).items():
        Ps, _ = po.filament_orbit_problem(31, symmetry=sym)
        g, defect = po.mirror_guess(Ps, plain)
        say(f"symmetry {name}: defect {defect:.3g} b")
        if defect > 1e-5:
            continue
        half = Ps.solve(g, args.B_sym)
        say(f"symmetric B = {args.B_sym:g}: T/2 = {half.period:.10g} (2 T/2 - T = {2 * half.period - plain.period:.3g})")
        for h, central in [(Ps.fd_step, False)] + [(h, True) for h in args.fd_steps]:
            lam = Ps.floquet(half, k=4, fd_step=h, central=central).multipliers
            mu = P.floquet(plain, k=4, fd_step=h, central=central).multipliers
            say(f"{'central' if central else 'forward'} fd_step {h:g}: lambda {', '.join(f'{m:.8g}' for m in lam)}; lambda^2 "
                f"{', '.join(f'{m:.8g}' for m in np.sort_complex(lam ** 2)[::-1][:2])}; mu {', '.join(f'{m:.8g}' for m in mu[:2])}")


if __name__ == "__main__":
    main()
