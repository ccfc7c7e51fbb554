#!/usr/bin/env python
"""Fig. 6 of the paper: two flexible filaments — Δ and Δv against d/L, and the rotated pair.

Wires library calls only (``openmm_sedim.experiments``): ``pair_sweep`` (one run per B and
initial d/L, quasi-stationary Δv and Δ), ``contact_distance`` (the bound pair, i.e. the
Yukawa's minimal distance) and ``rotated_pair`` (θ(t), rotation rates, Δv(t)), every run a
task on a Dask cluster (``openmm_sedim.app.sweep``: one worker per core, ``--workers``, or
``--scheduler ADDRESS``).  Writes to
``--out``: ``pair_sweep.csv``, ``rotated_pair.csv``, ``contact.csv``, ``two_filaments.png``.
Sign: dv = v_z(lower) − v_z(upper) > 0 is attraction (the upper filament is faster).

    python scripts/fig_two_filaments.py --out runs/fig_two_filaments
    python scripts/fig_two_filaments.py --quick          # < 60 s smoke version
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

from openmm_sedim.app.sweep import add_cluster_arguments, client_mapper, map_points, sweep_client  # noqa: E402
from openmm_sedim.experiments import pairs  # noqa: E402
from openmm_sedim.config.params import ModelParams  # noqa: E402
from openmm_sedim.errors import ConfigError  # noqa: E402
from openmm_sedim.io.fileio import provenance, write_text_atomic  # noqa: E402
from openmm_sedim.analysis.figure import save_figure  # noqa: E402


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=float, nargs="+", default=[60.0, 195.0, 500.0], help="field strengths (default 60 195 500)")
    p.add_argument("--d-over-L", type=float, nargs="+", default=[1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0],
                   help="initial separations d0/L (default 1.5 2 3 4 6 8 12)")
    p.add_argument("--t-relax", type=float, default=10000.0, help="shape relaxation before measuring (default 10000 ≈ 5τ)")
    p.add_argument("--t-window", type=float, default=2000.0, help="averaging window (default 2000)")
    p.add_argument("--fit-from", type=float, default=3.0, help="fit the exponent over d/L >= this (default 3)")
    p.add_argument("--theta", type=float, default=18.0, help="initial angle of the rotated pair [deg] (default 18)")
    p.add_argument("--rot-B", type=float, default=195.0, help="field of the rotated pair (default 195)")
    p.add_argument("--rot-d", type=float, default=60.0, help="initial separation of the rotated pair [b] (default 60 = 2L)")
    p.add_argument("--rot-time", type=float, default=40000.0, help="duration of the rotated-pair run (default 40000)")
    p.add_argument("--no-contact", action="store_true", help="skip the minimal-distance runs")
    p.add_argument("--quick", action="store_true", help="small smoke version (< 60 s)")
    p.add_argument("--out", default="runs/fig_two_filaments", help="output folder (default runs/fig_two_filaments)")
    add_cluster_arguments(p, threads=False)
    return p


def _csv(rows: list[dict], header: list[str]) -> str:
    if not rows:
        return "\n".join("# " + h for h in header) + "\n"
    keys = list(rows[0])
    lines = ["# " + h for h in header] + [",".join(keys)]
    for r in rows:
        lines.append(",".join(f"{r[k]:.10g}" if isinstance(r[k], (float, np.floating)) else str(r[k]) for k in keys))
    return "\n".join(lines) + "\n"


def _plot(sweep, rot, path: str) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    a, b, c, e = ax[0, 0], ax[0, 1], ax[1, 0], ax[1, 1]
    for i, B in enumerate(sweep.B):
        col = colors[i % len(colors)]
        x = sweep.d[i] / sweep.L
        q = sweep.quasi_static[i]
        lab = f"B = {B:g}" + (f", fit $d^{{{sweep.exponent[i]:.2f}}}$" if np.isfinite(sweep.exponent[i]) else "")
        a.loglog(x[q], sweep.asym[i][q], "o-", color=col, label=f"B = {B:g}")
        a.loglog(x[~q], sweep.asym[i][~q], "o", mfc="none", color=col)
        b.loglog(x[q], sweep.dv[i][q], "o", color=col, label=lab)
        b.loglog(x[~q], sweep.dv[i][~q], "o", mfc="none", color=col)
        if np.isfinite(sweep.exponent[i]):
            xf = np.geomspace(sweep.fit_from, max(x[q].max(), sweep.fit_from * 1.01), 20)
            b.loglog(xf, sweep.prefactor[i] * xf ** sweep.exponent[i], "-", color=col, lw=1)
    good = sweep.quasi_static & (sweep.dv > 0)
    if good.any():
        xq = (sweep.d / sweep.L)[good]
        amp = float(np.exp(np.mean(np.log(sweep.dv[good] * xq**2))))  # geometric mean of dv·(d/L)²
        xg = np.geomspace(1.0, xq.max() * 1.2, 10)
        b.loglog(xg, 2.0 * amp * xg**-2.0, "k--", lw=0.8, label=r"$\propto d^{-2}$ (guide)")
    a.set_ylabel(r"$\Delta = (A_{up} - A_{low})/(L/2)$")
    b.set_ylabel(r"$\Delta v = v_z^{low} - v_z^{up}$ [$\kappa/\gamma_0 b^2$]  (> 0: attraction)")
    for z in (a, b):
        z.set_xlabel("d / L (measured, window mean)")
        z.legend(fontsize=7)
    a.set_title("(a) bending asymmetry; open: not quasi-static", fontsize=9)
    b.set_title(f"(b) relative velocity; lines: fit d/L ≥ {sweep.fit_from:g}", fontsize=9)
    c.plot(rot.time, rot.theta, "k-", label=r"$\theta$ between planes")
    c.set_xlabel(r"t [$\gamma_0 b^3/\kappa$]")
    c.set_ylabel(r"$\theta$ [deg]")
    if np.isfinite(rot.t_contact):
        c.axvline(rot.t_contact, color="0.6", ls=":", label="contact")
    c2 = c.twinx()
    c2.plot(rot.time, rot.omega[:, 0], "-", color=colors[0], lw=0.8, label=r"$\omega_{upper}$")
    c2.plot(rot.time, rot.omega[:, 1], "-", color=colors[1], lw=0.8, label=r"$\omega_{lower}$")
    c2.set_ylabel(r"$\omega_z$ [rad $\kappa/\gamma_0 b^3$]")
    c.legend(loc="upper left", fontsize=7)
    c2.legend(loc="upper right", fontsize=7)
    c.set_title(f"(c) rotated pair, B = {rot.B:g}, θ₀ = {rot.theta0:g}°, d₀ = {rot.d0:g} b", fontsize=9)
    pos = (rot.dv > 0) & (rot.time > 0)
    e.plot(rot.d[pos] / sweep.L, rot.dv[pos], "k-", label="rotated pair (t > 0, dv > 0)")
    for i, B in enumerate(sweep.B):
        if B == rot.B:
            e.plot(sweep.d[i] / sweep.L, sweep.dv[i], "o", color=colors[i % len(colors)], label=f"co-planar, B = {B:g}")
    e.set_xscale("log")
    e.set_yscale("log")
    if pos.any():
        e.set_ylim(max(1e-7, 0.3 * rot.dv[pos].min()), 3 * rot.dv[pos].max())
    e.set_xlabel("d / L")
    e.set_ylabel(r"$\Delta v$ [$\kappa/\gamma_0 b^2$]")
    e.legend(fontsize=7)
    e.set_title("(d) Δv of the rotated pair along its approach", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = _parser().parse_args(argv)
    if args.quick:
        args.B, args.d_over_L = [195.0], [2.0, 4.0, 8.0]
        args.t_relax, args.t_window = min(args.t_relax, 6000.0), min(args.t_window, 1000.0)
        args.rot_time = min(args.rot_time, 20000.0)
    t0 = time.perf_counter()
    try:
        with sweep_client(workers=args.workers, scheduler=args.scheduler) as client:
            sweep = pairs.pair_sweep(
                args.B, args.d_over_L, fit_from=args.fit_from, t_relax=args.t_relax, t_window=args.t_window,
                mapper=client_mapper(client, progress=True, label="pair sweep"),
                progress=lambda p: print(f"  B={p.B:g} d0={p.d0:g}: d={p.d:.4g} dv={p.dv:.4e} asym={p.asym:.4g} "
                                         f"drift={p.drift:.3f} quasi_static={p.quasi_static} ({p.wall:.1f} s)", flush=True))
            runs = [functools.partial(pairs.rotated_pair, args.rot_B, args.theta, args.rot_d, t_end=args.rot_time,
                                      interval=100.0)]
            if not args.no_contact:
                runs += [functools.partial(pairs.contact_distance, B, d0=12.0 if B >= 195 else 9.0,
                                           t_max=60000.0 if args.quick else 300000.0)
                         for B in ([195.0] if args.quick else [60.0, 195.0, 500.0])]
            rot, *contacts = map_points(operator.call, runs, client=client, progress=True, label="rotated pair, contacts")
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    prov = f"regenerate: {provenance(__file__, argv)}"
    write_text_atomic(os.path.join(args.out, "pair_sweep.csv"), _csv(sweep.rows(), [
        "Co-planar pairs (paper Fig. 6a-b): quasi-stationary dv = v_z(lower) - v_z(upper) (> 0 attraction), "
        "asym = (A_up - A_low)/(L/2); d = mean COM distance of the window",
        prov, f"t_relax={args.t_relax:g} t_window={args.t_window:g} fit_from={args.fit_from:g}",
        "units: " + ", ".join(f"{n} [{u}]" for n, u in pairs.PAIR_COLUMNS),
        "fit per B: " + "; ".join(f"B={B:g}: exponent={p:.4f} chi2z_eff={ce:.4g} chi2z_measured_far={cf:.4g}"
                                  for B, p, ce, cf in zip(sweep.B, sweep.exponent, sweep.chi2z_eff, sweep.chi2z_far)),
    ]))
    write_text_atomic(os.path.join(args.out, "rotated_pair.csv"), _csv(rot.rows(), [
        f"Rotated pair (paper Fig. 6c-d): B={rot.B:g} theta0={rot.theta0:g} deg d0={rot.d0:g} b; "
        "theta [deg], axis azimuths [deg], omega [rad/(gamma0 b^3/kappa)], dv [kappa/(gamma0 b^2)], d, gap [b]",
        prov,
    ]))
    _m = ModelParams()  # contact_distance runs with the default Yukawa parameters
    write_text_atomic(os.path.join(args.out, "contact.csv"), _csv(
        [{"B": c.B, "d0": c.d0, "min_bead_distance": c.min_bead_distance, "com_distance": c.com_distance,
          "dv_end": c.dv_end, "asym": c.asym, "time": c.time, "converged": c.converged} for c in contacts],
        [f"Bound co-planar pair (Yukawa eps={_m.yukawa_strength:g}, lambda={_m.yukawa_screening:g} b, "
         f"r_c={_m.yukawa_cutoff:g} b, the defaults): distances [b]", prov]))
    png = os.path.join(args.out, "two_filaments.png")
    _plot(sweep, rot, png)

    print(f"wrote pair_sweep.csv, rotated_pair.csv, contact.csv, two_filaments.png to {args.out} "
          f"({time.perf_counter() - t0:.1f} s)")
    for i, B in enumerate(sweep.B):
        print(f"B = {B:g}: exponent (d/L >= {sweep.fit_from:g}) = {sweep.exponent[i]:.3f}; "
              f"chi2z_eff = {sweep.chi2z_eff[i]:.4g} vs measured chi2z = {sweep.chi2z_far[i]:.4g}")
        for k in range(len(sweep.d0_over_L)):
            print(f"   d/L = {sweep.d[i, k] / sweep.L:7.3f}  dv = {sweep.dv[i, k]:.4e}  asym = {sweep.asym[i, k]:+.4f}"
                  f"  {'' if sweep.quasi_static[i, k] else '(not quasi-static)'}")
    print(f"rotated pair: theta {rot.theta[0]:.2f} -> {np.nanmin(rot.theta):.2f} (min) -> {rot.theta[-1]:.2f} deg at t = {rot.time[-1]:g}; "
          f"contact at t = {rot.t_contact:.4g} (theta {rot.theta_contact:.3g}); "
          f"omega before contact upper {rot.omega_approach[0]:.3e}, lower {rot.omega_approach[1]:.3e}")
    for c in contacts:
        print(f"bound pair B = {c.B:g}: min bead distance {c.min_bead_distance:.3f} b, COM distance {c.com_distance:.3f} b "
              f"(d/L = {c.com_distance / sweep.L:.3f}), asym {c.asym:.3f}, converged {c.converged} at t = {c.time:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
