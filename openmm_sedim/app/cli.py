"""Command line: ``openmm-sedim run | analyze | sweep | presets | bifurcation | reproduce``.

Only wiring: every piece of work is a library call.  Exit codes: 0 success,
1 an I/O error of the system (disk full, ...), 2 bad input (the message names
the key or argument and what is allowed), 3 the run blew up (cause, time and
filament named; the last good state is in the run's checkpoint.npz),
128 + signal number when SIGINT (130) or SIGTERM (143) stopped a run (state saved).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import warnings

from openmm_sedim._version import __version__
from openmm_sedim.errors import BlowUpError, ConfigError

EXIT_OK, EXIT_IO, EXIT_USAGE, EXIT_BLOWUP = 0, 1, 2, 3


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: exit 2 with usage, no traceback
        self.print_usage(sys.stderr)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from openmm_sedim.app.sweep import add_cluster_arguments

    p = _Parser(prog="openmm-sedim", description="Sedimenting semiflexible filaments with hydrodynamic interactions (OpenMM).")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    r = sub.add_parser("run", help="run a simulation (built-in default: one filament at B = 1000)")
    r.add_argument("config", nargs="?", help="TOML configuration (default: the built-in default preset)")
    r.add_argument("--preset", help="use a built-in configuration instead of a file (see `openmm-sedim presets`)")
    r.add_argument("--out", help="run directory (default: runs/<config name>)")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override one configuration key (repeatable)")
    r.add_argument("--force", action="store_true", help="overwrite a run already in --out")
    r.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint.npz "
                   "(with DIR/config.toml; --set may change settings, e.g. a smaller dt after a blow-up)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--no-plots", "--no-plot", dest="no_plots", action="store_true", help="skip shape.png (--no-plot is an alias)")
    a = sub.add_parser("analyze", help="mode amplitudes and observables of a run directory")
    a.add_argument("run_dir", help="directory with trajectory.h5md, or trajectory.dcd + topology.pdb")
    a.add_argument("--no-plots", "--no-plot", dest="no_plots", action="store_true", help="skip the PNG figures (--no-plot is an alias)")
    a.add_argument("--all-pairs", action="store_true",
                   help="pair observables (pairs.csv) for every pair, not only each filament's 2 nearest neighbours")
    s = sub.add_parser("sweep", help="run a sweep over configuration keys on a Dask cluster (local by default)")
    s.add_argument("spec", nargs="?", metavar="SWEEP.toml", help="the sweep file (with --resume: default DIR/sweep.toml)")
    s.add_argument("--out", required=True, metavar="DIR", help="sweep directory: results.parquet, sweep.toml, points/")
    add_cluster_arguments(s)
    s.add_argument("--resume", action="store_true", help="continue the sweep in DIR (finished points are kept)")
    s.add_argument("--retry-failed", action="store_true", help="run the points recorded as failed again")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    sub.add_parser("presets", help="list the built-in configurations")
    b = sub.add_parser("bifurcation", help="relative equilibria of one filament continued in B: branches, stability, bifurcations")
    b.add_argument("--out", required=True, help="output directory (branches.csv, bifurcations.json, diagram.png)")
    b.add_argument("--beads", type=int, default=31, help="beads N (default 31)")
    b.add_argument("--mobility", choices=("rpy", "oseen"), default="rpy", help="mobility tensor (default rpy)")
    b.add_argument("--radius", type=float, default=None, help="hydrodynamic bead radius a [b] (hydrodynamics.radius; default b/2)")
    b.add_argument("--B-max", type=float, default=1e4, dest="B_max", help="largest field strength (default 1e4)")
    b.add_argument("--orbits", nargs="?", type=float, const=-1.0, default=None, metavar="B_MAX",
                   help="also continue the relative periodic orbits born at the Hopf points, up to B_MAX (default: "
                        "--B-max) (DIR/orbits.csv; slow: see README, Bifurcation analysis)")
    b.add_argument("--rotation-onset", nargs="?", type=float, const=-1.0, default=None, metavar="B_HINT",
                   dest="rotation_onset",
                   help="also locate the onset of rotation as a symmetry-breaking pitchfork of relative periodic "
                        "orbits below B_HINT (default 8000, where the runs rotate): a time-stepping run at B_HINT, "
                        "its rotating orbit, the symmetric non-rotating family down to where it loses stability "
                        "(±1e-6 relative, stated in the JSON); fills rotation_onset of bifurcations.json "
                        "(without it rotation_onset is null when no relative equilibrium rotates, the reason "
                        "beside it); adds ~6 min of CPU for N = 31")
    rp = sub.add_parser("reproduce", help="run every experiment of the paper and write DIR/REPORT.md and DIR/report.json")
    rp.add_argument("--out", required=True, help="report directory (REPORT.md, report.json, report/ with the figures)")
    rp.add_argument("--quick", action="store_true", help="coarse grids and short runs (minutes), the same code paths")
    add_cluster_arguments(rp)
    rp.add_argument("--no-progress", action="store_true", help="no progress bar")
    rp.add_argument("--render-only", action="store_true",
                    help="write DIR/REPORT.md again from DIR/report.json with this version's text (no computation; "
                         "the numbers and figures stay those of the run)")
    return p


def _load(args):
    from openmm_sedim.config import params

    overrides = _overrides(args)
    if args.config and args.preset:
        raise ConfigError("--preset", "give either a CONFIG file or --preset, not both")
    name = args.preset or "default"
    path = args.config or params.preset_path(name)
    if args.config:
        name = os.path.splitext(os.path.basename(args.config))[0]
    return params.load_config(path, overrides), name


def _overrides(args) -> dict:
    from openmm_sedim.config import params

    overrides: dict = {}
    for text in args.set:
        overrides = params.merge(overrides, params.parse_override(text))
    return overrides


def cmd_run(args) -> int:
    from openmm_sedim.app.runner import final_chi2z, resume_job, run_job

    if args.resume is not None:
        for flag, given in (("CONFIG", args.config), ("--preset", args.preset), ("--force", args.force)):
            if given:
                raise ConfigError(flag, "cannot be combined with --resume (a resumed run uses DIR/config.toml; change settings with --set)")
        if args.out and os.path.abspath(args.out) != os.path.abspath(args.resume):
            raise ConfigError("--out", "cannot differ from --resume DIR (a run continues in its own directory)")
        overrides = _overrides(args)
    else:
        config, name = _load(args)
        out = args.out or os.path.join("runs", name)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = lambda msg, cat, *a, **k: print(f"warning: {msg}", file=sys.stderr)
        if args.resume is not None:
            result = resume_job(args.resume, overrides, progress=not args.no_progress, plot=not args.no_plots)
        else:
            result = run_job(config, out, progress=not args.no_progress, force=args.force, plot=not args.no_plots)
    chi = ", ".join(f"{c:.4g}" for c in final_chi2z(result))
    print(f"{result.out_dir}: t = {result.sim_time:g}, {result.steps} steps, {result.frames} frames, "
          f"final chi2z = [{chi}], {result.wall_time:.2f} s")
    return EXIT_OK


def cmd_analyze(args) -> int:
    from openmm_sedim.analysis.pipeline import analyze_run
    from openmm_sedim.analysis.summary import summary_text

    result = analyze_run(args.run_dir, plots=not args.no_plots, all_pairs=args.all_pairs)
    print(summary_text(result))
    return EXIT_OK


def cmd_sweep(args) -> int:
    from openmm_sedim.app.sweep import run_sweep, spec_of

    if args.spec is None and not args.resume:
        raise ConfigError("SWEEP.toml", "give a sweep file (or --resume to continue the sweep in --out)")
    spec = args.spec if args.spec is not None else spec_of(args.out)
    try:
        df = run_sweep(spec, args.out, workers=args.workers, threads_per_worker=args.threads_per_worker,
                       scheduler=args.scheduler, resume=args.resume, retry_failed=args.retry_failed,
                       progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"openmm-sedim: interrupted; the finished points are in {os.path.join(args.out, 'results.parquet')}, "
              f"continue with: openmm-sedim sweep --resume --out {args.out}", file=sys.stderr)
        return 130
    failed = df[df["status"] == "failed"] if len(df) else df
    for _, row in failed.iterrows():
        print(f"{row['point']}: failed: {row['message']}")
    return EXIT_OK


def cmd_presets(args) -> int:
    from openmm_sedim.config import params

    for n in params.preset_names():
        with open(params.preset_path(n)) as fh:
            first = fh.readline().lstrip("# ").strip()
        print(f"{n:24s} {first}")
    return EXIT_OK


def cmd_bifurcation(args) -> int:
    from openmm_sedim.experiments import bifurcation

    if args.beads < 5:
        raise ConfigError("--beads", f"must be an integer >= 5, got {args.beads}")
    if not 10.0 < args.B_max <= 1e8:
        raise ConfigError("--B-max", f"must be in (10, 1e8], got {args.B_max:g}")
    orbits_B_max = None if args.orbits is None else (args.B_max if args.orbits == -1.0 else args.orbits)
    if orbits_B_max is not None and not 10.0 < orbits_B_max <= args.B_max:
        raise ConfigError("--orbits", f"B_MAX must be in (10, --B-max = {args.B_max:g}], got {orbits_B_max:g}")
    hint = None if args.rotation_onset is None else (bifurcation.ROTATION_HINT if args.rotation_onset == -1.0
                                                     else args.rotation_onset)
    if hint is not None and not 10.0 < hint <= 1e8:
        raise ConfigError("--rotation-onset", f"B_HINT must be in (10, 1e8], got {hint:g}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        raise ConfigError("--out", f"{args.out} exists and is not a directory")
    diagram = bifurcation.compute_diagram(args.beads, args.mobility, args.B_max, radius=args.radius,
                                          log=lambda s: print(s, file=sys.stderr, flush=True), orbits_B_max=orbits_B_max,
                                          rotation_hint=hint)
    sweep = bifurcation.default_sweep_csv(args.beads, args.mobility) if args.radius in (None, 0.5) else None
    command = (f"openmm-sedim bifurcation --out {args.out} --beads {args.beads} --mobility {args.mobility} "
               f"--B-max {args.B_max:g}" + ("" if args.radius is None else f" --radius {args.radius:g}")
               + ("" if orbits_B_max is None else f" --orbits {orbits_B_max:g}")
               + ("" if hint is None else f" --rotation-onset {hint:g}"))
    paths = bifurcation.write_outputs(diagram, args.out, sweep, command)
    orbits = (f", {len(diagram.orbit_rows)} periodic orbits in {len(diagram.orbits)} families "
              f"({diagram.orbits_wall_s:.1f} s of it)") if orbits_B_max is not None else ""
    print(f"B1* = {diagram.B1_star:.10g}; {len(diagram.branches)} branches, {len(diagram.events)} bifurcations{orbits}, "
          f"{diagram.wall_s:.1f} s; wrote {', '.join(str(p) for p in paths)}")
    return EXIT_OK


def cmd_reproduce(args) -> int:
    from openmm_sedim.app.reproduce import check_out, rerender, reproduce
    from openmm_sedim.app.sweep import client_mapper, sweep_client

    if args.render_only:
        given = [name for name, on in (("--quick", args.quick), ("--workers", args.workers is not None),
                                       ("--scheduler", args.scheduler is not None),
                                       ("--threads-per-worker", args.threads_per_worker != 1)) if on]
        if given:
            raise ConfigError(given[0], "has no effect with --render-only (nothing is computed); drop one of the two")
        rep = rerender(args.out)
        print(f"{os.path.join(args.out, 'REPORT.md')}: rendered again from report.json (B1* = {rep['B1_star']})")
        return EXIT_OK

    def log(m):
        print(m, file=sys.stderr, flush=True)

    check_out(args.out)
    with sweep_client(None, args.workers, args.threads_per_worker, args.scheduler, log=log) as client:
        command = (f"openmm-sedim reproduce --out {args.out}" + (" --quick" if args.quick else "")
                   + (f" --workers {args.workers}" if args.workers else "")
                   + (f" --scheduler {args.scheduler}" if args.scheduler else "")
                   + (f" --threads-per-worker {args.threads_per_worker}" if args.threads_per_worker != 1 else ""))
        workers = len(client.scheduler_info().get("workers", {})) or args.workers
        rep = reproduce(args.out, quick=args.quick, mapper=client_mapper(client, progress=not args.no_progress), log=log,
                        command=command, workers=workers)
    print(f"{os.path.join(args.out, 'REPORT.md')}: B1* = {rep['B1_star']}, B2* = {rep['B2_star']}, {rep['wall_s']:.0f} s")
    return EXIT_OK


def main(argv=None) -> int:
    from openmm_sedim.engine.simulation import StopRequested

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, message printed)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    handler = {"run": cmd_run, "analyze": cmd_analyze, "sweep": cmd_sweep, "presets": cmd_presets,
               "bifurcation": cmd_bifurcation, "reproduce": cmd_reproduce}[args.command]
    try:
        return handler(args)
    except ConfigError as exc:
        print(f"openmm-sedim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BlowUpError as exc:
        print(f"openmm-sedim: run stopped: {exc}", file=sys.stderr)
        if getattr(exc, "saved", None):
            print(f"openmm-sedim: {exc.saved}", file=sys.stderr)
        return EXIT_BLOWUP
    except StopRequested as exc:
        print(f"openmm-sedim: {exc}; the state is saved, continue with --resume", file=sys.stderr)
        return 128 + int(getattr(signal.Signals, exc.signame, signal.SIGTERM))
    except KeyboardInterrupt:
        print("openmm-sedim: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"openmm-sedim: I/O error: {exc}", file=sys.stderr)
        return EXIT_IO


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
