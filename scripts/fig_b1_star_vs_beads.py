#!/usr/bin/env python
"""B₁*(N): the out-of-plane instability threshold of one filament against the number of beads.

Wires library calls only: ``openmm_sedim.experiments.readings.b1_star`` (the root of σ(B) along
the planar branch, to ``--rtol`` relative) for ``Reading(beads=N, mobility=...)``.  Held fixed
for every N (the package's defaults; ``docs/conventions.md``): a = b/2, k_b = 100 κ/b³, the
harmonic bending of eq. 2, and B = N f L²/κ with L = (N − 1) b.  In reduced units b = 1, so
L = N − 1 grows with N; the same numbers describe a filament of fixed length L and rigidity κ
discretised into N beads of spacing b = L/(N − 1) with a/b = 1/2 and k_b b³/κ = 100 (all that
enters is B, N, a/b and k_b b³/κ): B₁* against the aspect ratio L/a = 2(N − 1).
Writes ``b1_star_vs_beads.csv`` (N, B1*, bracket, CPU seconds) and ``b1_star_vs_beads.png``
to ``--out``.

    python scripts/fig_b1_star_vs_beads.py --out data/bifurcation
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

from openmm_sedim.experiments.readings import Reading, b1_star  # noqa: E402
from openmm_sedim.io.fileio import provenance, write_text_atomic  # noqa: E402

DEFAULT_BEADS = [11, 21, 31, 41, 51, 61, 81, 101]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--beads", type=int, nargs="+", default=DEFAULT_BEADS,
                   help=f"bead numbers N (default {' '.join(map(str, DEFAULT_BEADS))})")
    p.add_argument("--mobility", choices=("rpy", "oseen"), default="rpy", help="mobility (default rpy)")
    p.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance of each root (default 1e-6)")
    p.add_argument("--out", default="runs/fig_b1_star", help="output folder (default runs/fig_b1_star)")
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    if min(args.beads) < 5:
        print("error: --beads: every N must be >= 5", file=sys.stderr)
        return 2
    if not 0 < args.rtol < 0.1:
        print(f"error: --rtol: must be in (0, 0.1), got {args.rtol}", file=sys.stderr)
        return 2
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        print(f"error: --out: {args.out} exists and is not a directory", file=sys.stderr)
        return 2
    rows = []
    for N in args.beads:
        t0 = time.process_time()
        root = b1_star(Reading(f"N = {N}", beads=N, mobility=args.mobility), rtol=args.rtol)
        rows.append((N, root, time.process_time() - t0))
        print(f"N = {N}: B1* = {root.value:.10g}  (bracket {root.bracket[0]:.10g} .. {root.bracket[1]:.10g}, "
              f"{len(root.evaluations)} sigma evaluations, {rows[-1][2]:.1f} s CPU)", flush=True)
    os.makedirs(args.out, exist_ok=True)
    head = (f"# {provenance(__file__, argv)}\n"
            f"# {args.mobility}, a = b/2, k_b = 100 kappa/b^3, harmonic bending, B = N f L^2/kappa with L = (N-1) b; "
            f"root of sigma(B) to +-{args.rtol:g} relative\n"
            "# units: 1,1,1,1,s\nbeads,B1_star,bracket_lo,bracket_hi,cpu_s\n")
    write_text_atomic(os.path.join(args.out, "b1_star_vs_beads.csv"),
                      head + "".join(f"{N},{r.value:.12g},{r.bracket[0]:.12g},{r.bracket[1]:.12g},{c:.2f}\n"
                                     for N, r, c in rows))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from openmm_sedim.analysis.plots import save_figure

    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot([N - 1 for N, _, _ in rows], [r.value for _, r, _ in rows], "o-")
    for N, r, _ in rows:
        ax.annotate(f"{N}", (N - 1, r.value), textcoords="offset points", xytext=(3, 4), fontsize=7)
    ax.set_xlabel("L / b = N − 1  (beads N annotated; a = b/2)")
    ax.set_ylabel(r"$B_1^*$ (root of $\sigma(B)$)")
    ax.set_xscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(f"{args.mobility}, a = b/2, k_b = 100")
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "b1_star_vs_beads.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
