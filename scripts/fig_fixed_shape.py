#!/usr/bin/env python
"""Fig. 4 of the paper: relative velocity of two identical fixed shapes against their separation.

Wires library calls only (``openmm_sedim.theory.continuum.fixed_shape_table`` /
``fixed_shape_summary``, its rows mapped over a Dask cluster by ``openmm_sedim.app.sweep``: one
worker per core, ``--workers``, or ``--scheduler ADDRESS``); writes ``fixed_shape.csv`` and
``fixed_shape.png`` to ``--out``
and prints the fitted exponents (d/L ≥ --fit-from) and the common prefactor δ.

    python scripts/fig_fixed_shape.py --out runs/fig_fixed_shape
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from openmm_sedim.app.sweep import add_cluster_arguments, client_mapper, sweep_client
from openmm_sedim.theory.continuum import FIXED_SHAPE_COLUMNS, fixed_shape_summary, fixed_shape_table
from openmm_sedim.errors import ConfigError
from openmm_sedim.io.fileio import atomic_path, provenance
from openmm_sedim.hydro.tensors import MOBILITIES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--chi2z", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0],
                   help="imposed amplitudes chi_2,z [b^(3/2)] (default: 0.25 0.5 1 2)")
    p.add_argument("--d-over-L", type=float, nargs=2, default=[0.5, 40.0], metavar=("MIN", "MAX"),
                   help="range of centroid separations d/L (default: 0.5 40)")
    p.add_argument("--points", type=int, default=16, help="log-spaced separations (default 16)")
    p.add_argument("--beads", type=int, default=31, help="beads per filament N (default 31, L = 30 b)")
    p.add_argument("--mobility", choices=[m for m in MOBILITIES if m != "free"], default="rpy",
                   help="bead mobility (default rpy)")
    p.add_argument("--B", type=float, default=195.0, help="field strength B (default 195; only the rigid mode depends on it)")
    p.add_argument("--fit-from", type=float, default=5.0, help="fit exponents and delta over d/L >= this (default 5)")
    p.add_argument("--out", default="runs/fig_fixed_shape", help="output folder (default runs/fig_fixed_shape)")
    add_cluster_arguments(p, threads=False)
    return p


def _write_atomic(path: str, write) -> None:
    """``write(tmp_path)`` fills a temporary file that then replaces ``path`` (fileio.atomic_path)."""
    with atomic_path(path) as tmp:
        write(tmp)


def _plot(table, summary, args, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, chi in enumerate(np.unique(table["chi2z"])):
        m = table["chi2z"] == chi
        c = colors[k % len(colors)]
        x = table["d_over_L"][m]
        ax.loglog(x, table["dv_frozen"][m], "o", color=c, label=fr"frozen, $\chi_{{2,z}}={chi:g}$")
        ax.loglog(x, table["dv_full_oseen"][m], "-", color=c, lw=1)
        ax.loglog(x, table["dv_far_scalar"][m] * summary["delta_scalar"], "k--", lw=0.8)
        bx.loglog(x, table["dv_rigid"][m], "s", color=c, label=fr"rigid, $\chi_{{2,z}}={chi:g}$")
        bx.loglog(x, table["dv_frozen"][m], ":", color=c, lw=1)
    ax.set_title(f"frozen: fit $d^{{{summary['exponent_frozen']:.3f}}}$ (d/L ≥ {args.fit_from:g}); "
                 f"δ = {summary['delta_scalar']:.2f} (scalar), {summary['delta_oseen']:.2f} (Oseen)", fontsize=9)
    ax.plot([], [], "k-", lw=1, label="appendix B, full (Oseen)")
    ax.plot([], [], "k--", lw=0.8, label="appendix B, far field (scalar) × δ")
    bx.set_title(f"constrained rigid (B = {args.B:g}): fit $d^{{{summary['exponent_rigid']:.2f}}}$; dotted: frozen", fontsize=9)
    for a in (ax, bx):
        a.set_xlabel("d / L")
        a.legend(fontsize=7)
    ax.set_ylabel(r"$\Delta v = v_z^{lower} - v_z^{upper}$  [$\kappa/\gamma_0 b^2$]")
    fig.tight_layout()
    _write_atomic(path, lambda p: fig.savefig(p, dpi=130, format="png"))
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    lo, hi = args.d_over_L
    try:
        if not 0.0 < lo < hi:
            raise ConfigError("--d-over-L", f"needs 0 < MIN < MAX, got {lo} {hi}")
        if args.points < 2:
            raise ConfigError("--points", f"needs at least 2, got {args.points}")
        if args.beads < 3:
            raise ConfigError("--beads", f"an imposed shape needs at least 3 beads, got {args.beads}")
        if not all(np.isfinite(c) and c != 0.0 for c in args.chi2z):
            raise ConfigError("--chi2z", f"needs finite, non-zero amplitudes, got {args.chi2z}")
        if not np.isfinite(args.B):
            raise ConfigError("--B", f"must be finite, got {args.B}")
        x = np.geomspace(lo, hi, args.points)
        if np.count_nonzero(x >= args.fit_from) < 2:
            raise ConfigError("--fit-from", f"leaves fewer than two separations to fit in [{lo}, {hi}]; choose a value < MAX")
        with sweep_client(workers=args.workers, scheduler=args.scheduler) as client:
            table = fixed_shape_table(args.beads, args.chi2z, x, mobility=args.mobility, B=args.B,
                                      mapper=client_mapper(client))
        summary = fixed_shape_summary(table, args.fit_from)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    header = "\n".join([
        "Relative velocity of two identical fixed shapes stacked along z (paper Fig. 4); "
        "dv = v_z(lower) - v_z(upper), > 0 = attraction",
        f"regenerate: {provenance(__file__, argv)}",
        f"beads={args.beads} mobility={args.mobility} B={args.B:g} units: " +
        ", ".join(f"{n} [{u}]" for n, u in FIXED_SHAPE_COLUMNS),
        ",".join(n for n, _ in FIXED_SHAPE_COLUMNS),
    ])
    data = np.column_stack([table[n] for n, _ in FIXED_SHAPE_COLUMNS])
    csv = os.path.join(args.out, "fixed_shape.csv")
    _write_atomic(csv, lambda p: np.savetxt(p, data, delimiter=",", header=header, fmt="%.10e"))
    png = os.path.join(args.out, "fixed_shape.png")
    _plot(table, summary, args, png)

    print(f"wrote {csv} and {png}")
    print(f"fitted exponent for d/L >= {args.fit_from:g}: frozen {summary['exponent_frozen']:.4f}, "
          f"continuum (full Oseen) {summary['exponent_full']:.4f}, constrained rigid {summary['exponent_rigid']:.3f}")
    print(f"delta = frozen / far-field theory: {summary['delta_scalar']:.4f} (paper's scalar kernel; paper reports ~11), "
          f"{summary['delta_oseen']:.4f} (full Oseen); frozen / full theory {summary['delta_full']:.4f}")
    print(f"chi2z exponent at d/L = {hi:g}: {summary['chi2_exponent']:.4f}")
    for chi in args.chi2z:
        m = table["chi2z"] == chi
        picks = [np.argmin(np.abs(table["d_over_L"][m] - t)) for t in (1.0, 3.0, 10.0)]
        vals = ", ".join(f"d/L={table['d_over_L'][m][i]:.3g}: frozen {table['dv_frozen'][m][i]:.4e}, "
                         f"rigid {table['dv_rigid'][m][i]:.4e}" for i in picks)
        print(f"chi2z={chi:g}: {vals}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
