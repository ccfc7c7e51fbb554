#!/usr/bin/env python
"""Single-filament results of the paper (Fig. 2 analogue, thresholds B1*, B2*, helix addendum).

Wires library calls only (``openmm_sedim.experiments.single_filament.sweep``, its points mapped
over a Dask cluster by ``openmm_sedim.app.sweep``: one worker per core, ``--workers``, or
``--scheduler ADDRESS``); writes to ``--out``:

* ``single_filament.csv`` — one row per B (columns: ``openmm_sedim.experiments.single_filament.TABLE_COLUMNS``);
* ``thresholds.txt`` — B1* and B2* as roots (``openmm_sedim.experiments.readings.b1_star``: σ(B) to
  ±1e-6 relative; ``b2_star``: the W indicator to ±``--rtol``), bracketed by the grid where it has a
  sign change, with the command that made them (``--thresholds-only``: only this file, ~1 min);
* ``sweep.txt`` — the noisy-run regime brackets, the helix fits per seed and the table;
* ``fig2_stationary.png`` — stationary chi_2z, |chi_2perp|, chi_4z vs B (66 % bands),
  transient max chi_4z (crosses), |omega|/omega_2 on a twin axis, lines at B1*, B2*;
* ``thresholds.png`` — sigma(B), transient max chi_4z(B) and the W indicator with zero crossings;
* ``helix.png`` — helix radius, pitch, |omega| of the COM path vs B (B > B2*; rotating runs only).

    python scripts/fig_single_filament.py                               # full, ~1 min on one core (51 s)
    python scripts/fig_single_filament.py --quick                       # 3 B values, short runs, ~10 s
    python scripts/fig_single_filament.py --thresholds-only             # B1*, B2* roots only, ~1 min
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from openmm_sedim.app.sweep import add_cluster_arguments, client_mapper, sweep_client  # noqa: E402
from openmm_sedim.errors import ConfigError  # noqa: E402
from openmm_sedim.experiments import readings as rd  # noqa: E402
from openmm_sedim.experiments import single_filament as sw  # noqa: E402
from openmm_sedim.io.fileio import provenance, write_text_atomic  # noqa: E402
from openmm_sedim.analysis.figure import save_figure  # noqa: E402

DEFAULT_B = [50, 100, 195, 400, 700, 1000, 1500, 2000, 2500, 3000, 4000, 6000, 8000, 10000]
QUICK_B = [1000, 3000, 6000]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--B", type=float, nargs="+", default=None,
                   help=f"field strengths (default: {' '.join(map(str, DEFAULT_B))}; --quick: {' '.join(map(str, QUICK_B))})")
    p.add_argument("--noise", type=float, default=1e-6, help="noise diffusion constant D (default 1e-6)")
    p.add_argument("--seed", type=int, default=1, help="base seed; each B gets sweep.seed_for(B, seed) (default 1)")
    p.add_argument("--t-max", type=float, default=None, help="longest noisy run (default 40000; --quick 3000)")
    p.add_argument("--rtol", type=float, default=None,
                   help="relative tolerance of the B2* root (default 1e-4; --quick 5e-3; B1* is located to 1e-6)")
    p.add_argument("--thresholds-only", action="store_true", dest="thresholds_only",
                   help="only the B1*, B2* roots (bracket search from 2200 and 3240): writes thresholds.txt")
    p.add_argument("--helix-seeds", type=int, default=None,
                   help="seeds per rotating B for the helix fit, combined with their spread (default 3; --quick 1)")
    p.add_argument("--out", default="runs/fig_single_filament", help="output folder (default runs/fig_single_filament)")
    p.add_argument("--quick", action="store_true",
                   help="3 B values, short runs, sigma at the end of a short transient, B2* to 5e-3 (smoke test)")
    add_cluster_arguments(p, threads=False)
    return p


def _write_csv(path: str, rows: list, header_comment: str) -> None:
    names = [k for k, _ in sw.TABLE_COLUMNS]
    units = [u for _, u in sw.TABLE_COLUMNS]

    def fmt(v):
        if isinstance(v, str):
            return v
        return "nan" if not np.isfinite(v) else f"{v:.10g}"

    lines = [f"# {header_comment}", "# units: " + ",".join(units), ",".join(names)]
    lines += [",".join(fmt(r[k]) for k in names) for r in rows]
    write_text_atomic(path, "\n".join(lines) + "\n")


def _vlines(ax, roots):
    for x, lab, ls in ((roots["B1"].value, "$B_1^*$ (σ = 0)", "--"), (roots["B2"].value, "$B_2^*$ (W = 0)", ":")):
        if np.isfinite(x):
            ax.axvline(x, color="k", ls=ls, lw=1, label=lab)


def _fig2(res, roots, w2, path):
    import matplotlib.pyplot as plt

    rows = sw.table_rows(res)
    B = np.array([r["B"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, lab, col in (("chi2z", r"$\chi_{2,z}$", "tab:green"), ("chi2perp", r"$|\chi_{2,\perp}|$", "tab:blue"),
                          ("chi4z", r"$\chi_{4,z}$", "k")):
        m = np.array([r[key] for r in rows])
        hw = np.nan_to_num(np.array([r[key + "_hw"] for r in rows]))
        ax.plot(B, m, "-o", ms=3, color=col, label=lab)
        ax.fill_between(B, m - hw, m + hw, color=col, alpha=0.25)
    ax.plot(B, [r["chi4z_max"] for r in rows], "kx", ms=7, label=r"max $\chi_{4,z}$ (transient)")
    _vlines(ax, roots)
    ax.set_xscale("log")
    ax.set_xlabel("B")
    ax.set_ylabel(r"stationary amplitude [$b^{3/2}$]")
    ax2 = ax.twinx()
    om = np.abs(np.array([r["omega_over_omega2"] for r in rows]))
    ax2.plot(B, om, "-s", ms=3, color="tab:orange", label=r"$|\omega|/\omega_2$")
    ax2.set_ylabel(r"$|\omega|/\omega_2$" + f"  ($\\omega_2$ = {w2:.3g})", color="tab:orange")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    ax.set_title(f"single filament, N = 31, RPY, noise D = {res.noisy[0].D:g}" if res.noisy else "single filament")
    fig.tight_layout()
    save_figure(fig, path)


def _fig_thresholds(res, roots, path):
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    B = np.array([p.B for p in res.stability])
    if len(B):
        a1.plot(B, [p.sigma for p in res.stability], "-o", label=r"$\sigma$ = max Re λ (out of plane)")
        a1.plot(B, [p.sigma_imag for p in res.stability], "--", lw=1, label=r"Im λ of that eigenvalue")
    a1.axhline(0, color="gray", lw=0.8)
    b1, b2 = roots["B1"], roots["B2"]
    a1.plot(*np.array([e for e in b1.evaluations]).T, "+", color="tab:blue", label="root search")
    a1.axvline(b1.value, color="k", ls="--", label=f"$B_1^*$ = {b1.value:.2f}")
    a1.set_xscale("log")
    a1.set_xlabel("B")
    a1.set_ylabel(r"$\sigma$ [$\kappa/\gamma_0 b^3$]")
    a1.legend(fontsize=8)
    pts = sorted([(q.B, q.chi4z_max, q.w_max) for q in res.transient])
    if pts:
        x, c4, w = np.array(pts).T
        a2.plot(x, c4, "-x", color="k", label=r"max $\chi_{4,z}$ (planar transient)")
        a2.plot(x, w, "-o", color="tab:red", ms=3, label=r"W indicator max $-z''(0)L$")
    xr, wr = np.array(b2.evaluations).T
    a2.plot(xr, wr, "o", mfc="none", color="tab:red", label="root search")
    a2.axhline(0, color="gray", lw=0.8)
    a2.axvline(b2.value, color="k", ls=":", label=f"$B_2^*$ = {b2.value:.1f}")
    a2.set_xscale("log")
    a2.set_yscale("symlog", linthresh=1e-2)
    a2.set_xlabel("B")
    a2.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _fig_helix(res, roots, w2, path):
    import matplotlib.pyplot as plt

    runs = dict(res.helix_runs)
    hs = [(r.B, sw.seed_helix(runs.get(r.B, (r,)))[0]) for r in res.noisy]
    hs = [(b, h) for b, h in hs if h is not None]
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.6))
    if hs:
        B = np.array([b for b, _ in hs])
        for ax, (v, e, lab) in zip(axs, (("radius", "radius_err", "radius R [b]"), ("pitch", "pitch_err", "pitch [b]"),
                                         ("omega", "omega_err", r"$|\omega|/\omega_2$"))):
            val = np.array([abs(getattr(h, v)) for _, h in hs])
            err = np.array([getattr(h, e) for _, h in hs])
            if v == "omega":
                val, err = val / w2, err / w2
            ax.errorbar(B, val, yerr=err, fmt="o-", capsize=3)
            ax.set_xlabel("B")
            ax.set_ylabel(lab)
            ax.set_xscale("log")
    else:
        axs[1].text(0.5, 0.5, "no rotating run: no helix", ha="center", va="center", transform=axs[1].transAxes)
    for ax in axs:
        ax.axvline(roots["B2"].value, color="k", ls=":", lw=1)
    fig.suptitle("helical COM paths of rotating filaments (fit of the stationary part)")
    fig.tight_layout()
    save_figure(fig, path)


def _thresholds_text(roots, prov) -> str:
    b1, b2 = roots["B1"], roots["B2"]
    return "\n".join([
        f"# {prov}",
        "# model: N = 31, RPY a = b/2, k_b = 100, harmonic bending (eq. 2), B = N f L^2/kappa with L = (N-1) b",
        f"B1* (root of sigma(B), out-of-plane linear stability of the planar shape; readings.b1_star) = {b1.value:.7f}"
        f"   +- {b1.rtol:g} relative, bracket {b1.bracket[0]:.7f} .. {b1.bracket[1]:.7f}, {len(b1.evaluations)} evaluations",
        f"B2* (root of the W indicator max -z''(0) L of the planar transient to T = {roots['T']:g}, {roots['frames']} frames;"
        f" readings.b2_star) = {b2.value:.2f}   +- {b2.rtol:g} relative, bracket {b2.bracket[0]:.2f} .. {b2.bracket[1]:.2f},"
        f" {len(b2.evaluations)} evaluations",
        f"B2*/B1* = {b2.value / b1.value:.4f}",
        "paper (Saggiorato et al. 2015): B1* ~ 1200, B2* ~ 1800, helix angle alpha ~ 4 pi/9 = 80 deg",
    ]) + "\n"


def _sweep_text(res, th, prov) -> str:
    f = lambda x: "nan" if not np.isfinite(x) else f"{x:.0f}"  # noqa: E731
    D = res.noisy[0].D if res.noisy else math.nan
    floor = res.noisy[0].noise_floor if res.noisy else math.nan
    return "\n".join([
        f"# {prov}",
        "max chi4z of the planar transient is > 0 at every B: no threshold (B2* is the root of the W indicator, thresholds.txt)",
        f"noisy runs (D = {D:g}; out of plane: |chi2perp| - hw > 10 sqrt(D/omega2) = {10 * floor:.3g}):",
        f"  first out-of-plane B bracket {f(th.out_of_plane_bracket[0])} .. {f(th.out_of_plane_bracket[1])},"
        f" out-of-plane range {f(th.out_of_plane_range[0])} .. {f(th.out_of_plane_range[1])}",
        f"  first rotating B bracket {f(th.rotation_bracket[0])} .. {f(th.rotation_bracket[1])},"
        f" rotating range {f(th.rotation_range[0])} .. {f(th.rotation_range[1])}",
    ]) + "\n"


def _grid_bracket(points):
    """(lo, hi) of the first sign change from < 0 to ≥ 0 of (B, value) pairs, or None."""
    pts = sorted(points)
    for (b0, v0), (b1, v1) in zip(pts, pts[1:]):
        if v0 < 0 <= v1:
            return (b0, b1)
    return None


def _roots(res, rtol: float, T: float, frames: int, log) -> dict:
    """B1* and B2* of the script's model as roots, bracketed by the sweep's grid where it has a sign change."""
    stab = [(p.B, p.sigma) for p in res.stability if p.method == "relaxed"] if res is not None else []
    trans = [(q.B, q.w_max) for q in res.transient] if res is not None else []
    b1 = rd.b1_star(rd.BASELINE, guess=2200.0, rtol=1e-6, bracket=_grid_bracket(stab), log=log)
    b2 = rd.b2_star(rd.BASELINE, guess=3240.0, rtol=rtol, T=T, frames=frames, bracket=_grid_bracket(trans), log=log)
    return {"B1": b1, "B2": b2, "T": T, "frames": frames}


def _seed_text(res) -> str:
    out = []
    for B, runs in res.helix_runs:
        h, n = sw.seed_helix(runs)
        per = "; ".join(f"seed {q.seed}: " + (f"R = {q.helix.radius:.4g} ± {q.helix.radius_err:.2g} b, "
                                              f"pitch = {q.helix.pitch:.4g} ± {q.helix.pitch_err:.2g} b"
                                              if q.helix is not None else (q.helix_note or "not rotating"))
                        for q in runs)
        comb = (f"R = {h.radius:.4g} ± {h.radius_err:.2g} b, pitch = {h.pitch:.4g} ± {h.pitch_err:.2g} b, "
                f"alpha = {math.degrees(h.alpha):.1f} ± {math.degrees(h.alpha_err):.1f} deg" if h is not None
                else "no accepted fit")
        out.append(f"helix at B = {B:g} over {n} of {len(runs)} seeds: {comb}\n    {per}")
    return "\n".join(out)


def _table_text(rows) -> str:
    head = (f"{'B':>7} {'sigma':>10} {'maxc4z_tr':>9} {'W_ind':>8} {'T':>6} {'st':>2} {'chi2z':>13} {'|chi2perp|':>13} "
            f"{'chi4z':>13} {'maxc4z':>7} {'om/om2':>14} {'drift':>7} {'oop':>3} {'rot':>3}")
    out = [head]
    pm = lambda m, h: f"{m:7.3f}±{h:5.3f}" if np.isfinite(m) else f"{'nan':>13}"  # noqa: E731
    for r in rows:
        out.append(
            f"{r['B']:7g} {r['sigma']:10.3e} {r['trans_chi4z_max']:9.3f} {r['trans_w_max']:8.3f} {r['t_end']:6.0f} "
            f"{int(r['stationary']) if np.isfinite(r['stationary']) else -1:2d} {pm(r['chi2z'], r['chi2z_hw'])} "
            f"{pm(r['chi2perp'], r['chi2perp_hw'])} {pm(r['chi4z'], r['chi4z_hw'])} {r['chi4z_max']:7.3f} "
            f"{r['omega_over_omega2']:7.3f}±{r['omega_over_omega2_err']:6.3f} {r['drift']:7.4f} "
            f"{int(r['out_of_plane']) if np.isfinite(r['out_of_plane']) else -1:3d} "
            f"{int(r['rotating']) if np.isfinite(r['rotating']) else -1:3d}")
        if np.isfinite(r["helix_radius"]):
            out.append(f"{'':7} helix: R = {r['helix_radius']:.3g} ± {r['helix_radius_err']:.2g} b, pitch = "
                       f"{r['helix_pitch']:.4g} ± {r['helix_pitch_err']:.2g} b, alpha = {math.degrees(r['helix_alpha']):.1f}"
                       f" ± {math.degrees(r['helix_alpha_err']):.1f} deg, omega = {r['helix_omega']:.3g} ± "
                       f"{r['helix_omega_err']:.2g}, {r['helix_turns']:.2g} turns, {r['helix_seeds']:.0f} seed(s)")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = _parser()
    a = parser.parse_args(argv)
    if a.helix_seeds is not None and a.helix_seeds < 1:
        parser.error(f"--helix-seeds: must be an integer >= 1, got {a.helix_seeds}")
    rtol = a.rtol if a.rtol is not None else (5e-3 if a.quick else 1e-4)
    if not 0 < rtol < 0.1:
        parser.error(f"--rtol: must be in (0, 0.1), got {rtol}")
    B = a.B if a.B is not None else (QUICK_B if a.quick else DEFAULT_B)
    t_max = a.t_max if a.t_max is not None else (3000.0 if a.quick else 40000.0)
    helix_seeds = a.helix_seeds if a.helix_seeds is not None else (1 if a.quick else 3)
    nk = {"t_min": min(2000.0, t_max), "chunk": 1000.0} if a.quick else {}
    tk = {"T": 600.0, "frames": 120} if a.quick else {"T": 1500.0, "frames": 300}
    prov = provenance(__file__, argv)
    t0 = time.perf_counter()
    log = lambda s: print(s, flush=True)  # noqa: E731
    res = None
    if not a.thresholds_only:
        try:
            with sweep_client(workers=a.workers, scheduler=a.scheduler) as client:
                res = sw.sweep(B, D=a.noise, base_seed=a.seed, t_max=t_max, quick=a.quick,
                               noisy_kwargs=nk, transient_kwargs=tk, helix_seeds=helix_seeds, log=log,
                               mapper=client_mapper(client, progress=True, label="single filament"))
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    roots = _roots(res, rtol, tk["T"], tk["frames"], log)
    os.makedirs(a.out, exist_ok=True)
    text = _thresholds_text(roots, prov)
    write_text_atomic(os.path.join(a.out, "thresholds.txt"), text)
    print()
    print(text)
    if res is not None:
        th = res.thresholds
        rows = sw.table_rows(res)
        w2 = sw.omega2(31)
        _write_csv(os.path.join(a.out, "single_filament.csv"), rows, prov)
        summary = _sweep_text(res, th, prov)
        seeds = _seed_text(res)
        if seeds:
            summary += seeds + "\n"
        write_text_atomic(os.path.join(a.out, "sweep.txt"), summary + "\n" + _table_text(rows) + "\n")
        _fig2(res, roots, w2, os.path.join(a.out, "fig2_stationary.png"))
        _fig_thresholds(res, roots, os.path.join(a.out, "thresholds.png"))
        _fig_helix(res, roots, w2, os.path.join(a.out, "helix.png"))
        print(summary)
        print(_table_text(rows))
        print(f"\nomega_2 = kappa zeta_2^4 / gamma = (4.7300407/30)^4 = {w2:.4g}")
    print(f"wall time {time.perf_counter() - t0:.0f} s;  outputs in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
