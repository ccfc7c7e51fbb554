#!/usr/bin/env python
"""B₁*(N): the planar → drifting pitchfork of one filament against the number of beads.

Wires library calls only (``openmm_sedim.experiments.bifurcation.b1_star``: the planar branch
continued from B = 10 until its first branch point, located to ≪ 1e-6 relative in B); writes
``b1_star.csv`` and ``b1_star.png`` to ``--out``.  L = (N − 1) b grows with N (b fixed), so this
is B₁* against the aspect ratio L/b.

    python scripts/fig_b1_star_vs_beads.py --out runs/fig_b1_star
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from openmm_sedim.experiments.bifurcation import b1_star
from openmm_sedim.io.fileio import atomic_path, provenance


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--beads", type=int, nargs="+", default=[11, 21, 31],
                   help="bead numbers N (default 11 21 31; from N = 41 the start at small B is slow: ~1 min of CPU to reach B = 300)")
    p.add_argument("--mobility", choices=("rpy", "oseen"), default="rpy", help="mobility (default rpy)")
    p.add_argument("--B-max", type=float, default=1e5, dest="B_max", help="give up above this B (default 1e5)")
    p.add_argument("--out", default="runs/fig_b1_star", help="output folder (default runs/fig_b1_star)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if min(args.beads) < 5:
        print("error: --beads: every N must be >= 5", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for N in args.beads:
        t0 = time.process_time()
        B1 = b1_star(N, args.mobility, B_max=args.B_max)
        rows.append((N, B1, time.process_time() - t0))
        print(f"N = {N}: B1* = {B1:.10g}  ({rows[-1][2]:.1f} s CPU)", flush=True)
    head = f"# {provenance(__file__, sys.argv[1:] if argv is None else argv)}\n# units: 1,1,s\nbeads,B1_star,cpu_s\n"
    with atomic_path(os.path.join(args.out, "b1_star.csv")) as tmp:
        with open(tmp, "w") as fh:
            fh.write(head + "".join(f"{N},{B:.12g},{c:.2f}\n" for N, B, c in rows))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from openmm_sedim.analysis.plots import save_figure

    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot([r[0] - 1 for r in rows], [r[1] for r in rows], "o-")
    ax.set_xlabel("L / b = N − 1")
    ax.set_ylabel(r"$B_1^*$ (planar $\to$ drifting pitchfork)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(f"{args.mobility}, relative-equilibrium continuation")
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "b1_star.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
