#!/usr/bin/env python
"""Fig. 7 of the paper: three filaments at B ≈ 60; reports whether they bundle and whether the bundle is periodic.

Wires library calls only (``openmm_sedim.experiments.bundles.three_filament_bundle`` on the
``three_filaments`` preset, or ``--config``): 3-D path of one bead per filament relative to
the bundle's centroid, and χ₂,z(t) of the three filaments (inset); prints the period and
phase shifts of χ₂,z and the pairwise COM distances.  The run is a task on a Dask cluster
(``openmm_sedim.app.sweep``: local, ``--workers``, or ``--scheduler ADDRESS``).  Writes ``three_filaments.csv``
(time, χ₂,z, pair distances, bundle count) and ``three_filaments.png`` to ``--out``.

    python scripts/fig_three_filaments.py --out runs/fig_three_filaments
    python scripts/fig_three_filaments.py --quick        # < 60 s smoke version
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import functools  # noqa: E402
import operator  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from openmm_sedim.app.sweep import add_cluster_arguments, map_points  # noqa: E402
from openmm_sedim.experiments import bundles  # noqa: E402
from openmm_sedim.analysis import pairs as pairobs  # noqa: E402
from openmm_sedim.errors import ConfigError  # noqa: E402
from openmm_sedim.io.fileio import provenance, write_text_atomic  # noqa: E402
from openmm_sedim.config.params import load_config, preset_path  # noqa: E402
from openmm_sedim.analysis.figure import save_figure  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", help="TOML configuration (default: the three_filaments preset)")
    p.add_argument("--time", type=float, help="simulated time (default: the config's run.time)")
    p.add_argument("--interval", type=float, help="frame interval (default: the config's run.report_interval)")
    p.add_argument("--bead", type=int, default=0, help="bead whose path is drawn (default 0, an end bead)")
    p.add_argument("--quick", action="store_true", help="short smoke version (< 60 s; too short for a period)")
    p.add_argument("--out", default="runs/fig_three_filaments", help="output folder (default runs/fig_three_filaments)")
    add_cluster_arguments(p, threads=False)
    return p


def _plot(b, bead: int, title: str, path: str) -> None:
    import matplotlib.pyplot as plt

    N = b.beads
    F = b.com.shape[1]
    pos = b.positions.reshape(len(b.time), F, N, 3)
    centre = b.com.mean(axis=1)  # (T, 3) bundle centroid
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k in range(F):
        r = pos[:, k, bead, :] - centre
        ax.plot(r[:, 0], r[:, 1], r[:, 2], "-", color=colors[k], lw=1.5, label=f"filament {k}, bead {bead}")
        last = pos[-1, k] - centre[-1]
        ax.plot(last[:, 0], last[:, 1], last[:, 2], "o-", ms=2, lw=0.6, color=colors[k], alpha=0.6)
    ax.set_xlabel("x − x_c [b]")
    ax.set_ylabel("y − y_c [b]")
    ax.set_zlabel("z − z_c [b]")
    ax.set_title("bead paths relative to the bundle centroid\n(dots: shapes at the end; field along −z)", fontsize=9)
    ax.legend(fontsize=7)
    bx = fig.add_subplot(1, 2, 2)
    for k in range(F):
        bx.plot(b.time, b.chi2z[:, k], color=colors[k], label=f"filament {k}")
    bx.set_xlabel(r"t [$\gamma_0 b^3/\kappa$]")
    bx.set_ylabel(r"$\chi_{2,z}$ [$b^{3/2}$]")
    bx.legend(fontsize=7)
    bx.set_title(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    try:
        cfg = load_config(args.config if args.config else preset_path("three_filaments"))
        if cfg.model.filaments < 2:
            raise ConfigError("model.filaments", "needs at least 2 filaments")
        if not 0 <= args.bead < cfg.model.beads:
            raise ConfigError("--bead", f"must be in [0, {cfg.model.beads}), got {args.bead}")
        t_end = args.time if args.time is not None else cfg.run.time
        interval = args.interval if args.interval is not None else cfg.run.report_interval
        if args.quick:
            t_end, interval = min(t_end, 60000.0), min(interval, 200.0)
        run = functools.partial(bundles.three_filament_bundle, cfg, t_end=t_end, interval=interval)
        b, = map_points(operator.call, [run], workers=args.workers if args.scheduler else (args.workers or 1),
                        scheduler=args.scheduler)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    pair_list = pairobs.pair_indices(b.com.shape[1])
    F = b.com.shape[1]
    names = ["time"] + [f"chi2z_{k}" for k in range(F)] + [f"d_{i}{j}" for i, j in pair_list] + ["n_bundles"]
    table = np.column_stack([b.time, b.chi2z, b.distances, b.n_bundles])
    per = ", ".join(f"{p:.6g}" for p in b.period)
    ph = "none" if b.phase_shift is None else ", ".join(f"{p:.4f}" for p in b.phase_shift)
    lines = [
        f"# Three filaments (paper Fig. 7): chi2z [b^(3/2)], COM distances d_ij [b], bundles (COM distance < {b.threshold:g} b)",
        f"# regenerate: {provenance(__file__, argv)}",
        f"# period of chi2z over the second half: {per}; phase shifts vs filament 0 [rad]: {ph}",
        ",".join(names),
    ] + [",".join(f"{v:.10g}" for v in row) for row in table]
    write_text_atomic(os.path.join(args.out, "three_filaments.csv"), "\n".join(lines) + "\n")
    title = (f"χ₂,z: period {per}\nphase shifts {ph} rad" if np.all(np.isfinite(b.period))
             else "χ₂,z (no common period found in the second half)")
    _plot(b, args.bead, title, os.path.join(args.out, "three_filaments.png"))
    half = len(b.time) // 2
    print(f"wrote three_filaments.csv, three_filaments.png to {args.out} ({time.perf_counter() - t0:.1f} s; "
          f"B = {cfg.model.field:g}, t = {b.time[-1]:g}, {len(b.time)} frames)")
    print(f"bundled over the second half: {b.bundled}; bundles at end: {int(b.n_bundles[-1])}")
    print(f"period of chi2z (second half): {per}; periodic (agree to 5 %): {b.periodic}")
    print(f"phase shifts vs filament 0: {ph} rad" + ("" if b.phase_shift is None else
          " = " + ", ".join(f"{np.degrees(p):.1f}" for p in b.phase_shift) + " deg"))
    print(f"chi2z amplitude (half peak-to-peak, second half): {', '.join(f'{a:.4g}' for a in b.amplitude)}; "
          f"mean: {', '.join(f'{m:.4g}' for m in b.chi2z[half:].mean(axis=0))}")
    d2 = b.distances[half:]
    print("COM distances over the second half: " + "; ".join(
        f"d_{i}{j} {d2[:, p].min():.3g} … {d2[:, p].max():.3g}" for p, (i, j) in enumerate(pair_list)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
