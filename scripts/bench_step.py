#!/usr/bin/env python
"""Benchmark: steps per second and time-to-solution, as ratios measured in one run.

* steps/s of explicit Euler (dt = 0.004) and of the default integrator for 1, 2,
  3 and 10 filaments (N = 31, B = 1000, RPY, stacked 40 b apart);
* the lean-step ratio: one Euler step against the bare OpenMM force evaluation
  plus the mobility product at the same state (target ≤ 2);
* many filaments: steps/s for 100 filaments × 31 beads (CPU platform, one
  thread; matrix-free numba mobility product) — target ≥ 50 for Euler;
* thermal noise at scale: one H^{1/2}ξ by dense Cholesky against the matrix-free
  Lanczos square root, same configuration;
* the Yukawa group left out while every pair of filament bounding boxes is farther apart than its
  cutoff (a pair 60 b apart), with and without the rule;
* the CLI path against the bare integration: ``run_job`` (frames, checkpoints) against
  ``run_until`` without reporters, same configuration, the default integrator and ros2;
* time-to-solution: one filament at B = 1000 from straight to T = 10⁴ with
  ``run_job`` (the code path of ``openmm-sedim run``, outputs included; the fastest
  of 5) and the default integrator, against explicit Euler at dt = 0.004 timed over a segment
  and extrapolated to T; χ₂,z(T) is compared with a tight-tolerance reference.

BLAS and OpenMM threads are pinned to 1 before anything is imported.

    python scripts/bench_step.py            # full (about a minute)
    python scripts/bench_step.py --quick    # smoke run
"""

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import timeit  # noqa: E402

import numpy as np  # noqa: E402

from openmm_sedim import SedimentationSimulation, build_model, config_from_dict  # noqa: E402
from openmm_sedim.engine.integrators import ExplicitEuler  # noqa: E402
from openmm_sedim.hydro.tensors import apply_mobility  # noqa: E402
from openmm_sedim.hydro.dispatch import mobility_apply  # noqa: E402
from openmm_sedim.model.modes import mode_amplitudes  # noqa: E402
from openmm_sedim.app.runner import run_job  # noqa: E402
from openmm_sedim.config.params import IntegratorParams, resolve_method  # noqa: E402

#: The method that ``integrator.method``'s default runs without noise (its name in the tables).
DEFAULT = resolve_method(IntegratorParams().method)


def make_config(filaments=1, B=1000.0, T=1e4, grid=False, platform="Reference", **integrator):
    """Stacked 40 b apart along z, or (``grid``) side by side on a square grid 40 b apart."""
    initial = {"separation": 40.0} if filaments > 1 else {}
    if grid and filaments > 1:
        side = int(np.ceil(np.sqrt(filaments)))
        initial = {"separation": 0.0, "offset": [[(k % side) * 40.0, (k // side) * 40.0] for k in range(filaments)]}
    return config_from_dict({
        "model": {"filaments": filaments, "field": B},
        "initial": initial,
        "integrator": integrator,
        "run": {"time": T, "report_interval": T / 100, "platform": platform, "threads": 1},
    })


def steps_per_second(sim, n_steps):
    sim.step(2)  # warm caches
    t = time.perf_counter()
    sim.step(n_steps)
    return n_steps / (time.perf_counter() - t)


def lean_step_ratio(filaments, n=200):
    """(Euler step time) / (force evaluation + mobility product time) at one state."""
    sim = SedimentationSimulation(build_model(make_config(filaments)), integrator=ExplicitEuler(0.004))
    sim.step(50)
    dyn, pos = sim.dynamics, sim.positions
    # the bare work: OpenMM forces + the mobility product by the library path the run
    # uses (dense build + matvec for one filament, matrix-free numba for several),
    # without the driver's cache of H
    product = (lambda p, F: apply_mobility(p, F, dyn.mobility)) if filaments == 1 else \
        (lambda p, F: mobility_apply(p, F, dyn.mobility))
    t = time.perf_counter()
    for _ in range(n):
        p = pos.copy()
        product(p, dyn.forces(p))
    bare = (time.perf_counter() - t) / n
    t = time.perf_counter()
    sim.step(n)
    step = (time.perf_counter() - t) / n
    return step / bare, step, bare


def chi2z_final(sim):
    return float(mode_amplitudes(sim.positions, sim.model.beads)[0, 2, 2])


def cli_vs_bare(T, repeat, **integrator):
    """(run_job wall) / (bare run_until wall) for one filament, B = 1000, straight -> T, default settings
    (``integrator``: [integrator] keys to set), and where the difference goes.

    ``run_job`` is the code path of ``openmm-sedim run``: H5MD + DCD frames at the default report
    interval, periodic checkpoints and the final one; its ``wall_time`` runs from the first frame to the
    files closed (not the model build).  The bare run is ``run_until`` of the same configuration with
    no reporter.  A third run, ``run_job`` with ``run.report_interval = T`` (frames at 0 and T only),
    measures what a run's outputs cost whatever their frames: opening and closing the files, the last
    write and the final checkpoint.  Interleaved, the fastest of ``repeat`` each; returns a dict: ratio,
    cli, bare, fixed (walls [s]), cli_steps, bare_steps, frames, velocity (the fastest of 7 × 300 calls
    of ``Dynamics.velocity`` at the final state: each H5MD frame evaluates one H·F at its time)."""
    cfg = config_from_dict({"model": {"field": 1000.0}, "integrator": integrator, "run": {"time": T}})
    two = config_from_dict({"model": {"field": 1000.0}, "integrator": integrator,
                            "run": {"time": T, "report_interval": T}})
    bare, cli, fixed = [], [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(repeat + 1):  # the first round warms the caches and is not counted
            sim = SedimentationSimulation(build_model(cfg))
            t = time.perf_counter()
            sim.run_until(T)
            wall = time.perf_counter() - t
            res = run_job(cfg, os.path.join(d, f"run{k}"), progress=False, plot=False, log=lambda m: None)
            res2 = run_job(two, os.path.join(d, f"two{k}"), progress=False, plot=False, log=lambda m: None)
            if k:
                bare.append(wall)
                cli.append(res.wall_time)
                fixed.append(res2.wall_time)
    dyn, pos = sim.dynamics, sim.positions
    t_v = min(timeit.repeat(lambda: dyn.velocity(pos), number=300, repeat=7)) / 300
    return dict(ratio=min(cli) / min(bare), cli=min(cli), bare=min(bare), fixed=min(fixed), cli_steps=res.steps,
                bare_steps=sim.currentStep, frames=res.frames, velocity=t_v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--quick", action="store_true", help="short smoke run")
    args = ap.parse_args()
    T = 1e3 if args.quick else 1e4
    seg = 10.0 if args.quick else 40.0

    print("== steps per second (N = 31, B = 1000, RPY, one thread)")
    print(f"{'filaments':>9} {'euler steps/s':>14} {DEFAULT + ' steps/s':>19} {DEFAULT + ' mean dt':>19}")
    for nf in (1, 2, 3, 10):
        e = SedimentationSimulation(build_model(make_config(nf)), integrator=ExplicitEuler(0.004))
        se = steps_per_second(e, 100 if args.quick else 400)
        r = SedimentationSimulation(build_model(make_config(nf)))
        r.run_until(50.0)
        t0, s0 = r.time, r.currentStep
        sr = steps_per_second(r, 20 if args.quick else 100)
        print(f"{nf:9d} {se:14.0f} {sr:19.0f} {(r.time - t0) / (r.currentStep - s0):19.3g}")

    print("\n== lean step: Euler step / (OpenMM forces + mobility product)")
    for nf in (1, 3):
        ratio, step, bare = lean_step_ratio(nf)
        print(f"{nf} filament(s): step {step * 1e6:.0f} us, forces+mobility {bare * 1e6:.0f} us, ratio {ratio:.2f}")

    print("\n== many filaments: 100 x 31 beads on a 10 x 10 grid, CPU platform, one thread")
    from openmm_sedim.hydro.numba_kernels import warmup

    warmup()
    for name, integ in (("euler dt=0.004", ExplicitEuler(0.004)), (DEFAULT, None)):
        sim = SedimentationSimulation(build_model(make_config(100, grid=True, platform="CPU")), integrator=integ)
        sps = steps_per_second(sim, 10 if args.quick else 40)
        print(f"{name:15s} {sps:6.1f} steps/s, dt {sim.integrator.last_dt:.3g}, "
              f"{sps * sim.integrator.last_dt:.3g} time units per second")

    print("\n== thermal noise: one H^(1/2) xi, RPY")
    from openmm_sedim.engine.noise import Noise

    for nf in ((10,) if args.quick else (10, 30)):
        sim = SedimentationSimulation(build_model(make_config(nf, grid=True)))
        wall = {}
        for method in ("cholesky", "lanczos"):
            noise = Noise(kT=1.0, seed=1, sqrt_method=method)
            t = time.perf_counter()
            noise.increment(sim.dynamics, sim.positions, 1.0, 0.0)
            wall[method] = time.perf_counter() - t
        print(f"{nf * 31:5d} beads: cholesky {wall['cholesky'] * 1e3:8.1f} ms, lanczos {wall['lanczos'] * 1e3:8.1f} ms, "
              f"ratio {wall['cholesky'] / wall['lanczos']:.1f}")

    tts_reps = 1 if args.quick else 5
    print(f"\n== time-to-solution: 1 filament, B = 1000, T = {T:g} (run_job from the model build to the files closed; "
          f"the fastest of {tts_reps} interleaved runs each)")
    walls: dict = {"default": [], "ros2": []}
    with tempfile.TemporaryDirectory() as d:
        for k in range(tts_reps):  # interleaved; the fastest of each (a single run_job varies 2x on a shared machine)
            t = time.perf_counter()
            res = run_job(make_config(1, T=T), os.path.join(d, f"run{k}"), progress=False, plot=False, log=lambda m: None)
            walls["default"].append(time.perf_counter() - t)
            t = time.perf_counter()
            ros = run_job(make_config(1, T=T, method="rosenbrock"), os.path.join(d, f"ros2_{k}"), progress=False,
                          plot=False, log=lambda m: None)
            walls["ros2"].append(time.perf_counter() - t)
    wall_default, wall_ros = min(walls["default"]), min(walls["ros2"])
    chi_default = chi2z_final(res.simulation)
    ref = SedimentationSimulation(build_model(make_config(1, T=T, tolerance=1e-7)))
    ref.run_until(T)
    chi_ref = chi2z_final(ref)
    e = SedimentationSimulation(build_model(make_config(1, T=T)), integrator=ExplicitEuler(0.004))
    t = time.perf_counter()
    e.run_until(seg)
    wall_euler = (time.perf_counter() - t) * T / seg
    print(f"default ({DEFAULT}, run_job): {wall_default:.3f} s wall, {res.steps} steps, chi2z(T) = {chi_default:.8g}")
    print(f"rosenbrock (ros2, run_job):    {wall_ros:.3f} s wall, {ros.steps} steps, "
          f"chi2z(T) = {chi2z_final(ros.simulation):.8g}; default / ros2 wall {wall_default / wall_ros:.2f}")
    print(f"reference (tolerance 1e-7):    {ref.currentStep} steps, chi2z(T) = {chi_ref:.8g}, "
          f"relative difference {abs(chi_default - chi_ref) / abs(chi_ref):.2e}")
    print(f"explicit Euler dt = 0.004:     {wall_euler:.1f} s wall (extrapolated from t = {seg:g})")
    print(f"speed-up (time-to-solution):   {wall_euler / wall_default:.0f}x")

    reps = 3 if args.quick else 7
    print(f"\n== CLI path vs bare integration: 1 filament, B = 1000, straight -> T = {T:g}, default settings "
          f"(the fastest of {reps} interleaved runs each)")
    for label, integ in ((f"default ({DEFAULT})", {}), ("rosenbrock (ros2)", {"method": "rosenbrock"})):
        r = cli_vs_bare(T, reps, **integ)
        n, cli, bare, fixed = r["frames"], r["cli"], r["bare"], r["fixed"]
        print(f"{label}: run_job (H5MD + DCD, {n} frames, checkpoints) {cli * 1e3:.1f} ms, {r['cli_steps']} steps; "
              f"bare run_until {bare * 1e3:.1f} ms, {r['bare_steps']} steps; ratio {r['ratio']:.2f} (target <= 1.2)")
        print(f"    where it goes: run_job with 2 frames {fixed * 1e3:.1f} ms (files, last write, final checkpoint: "
              f"{(fixed - bare) * 1e3:.1f} ms, {fixed / bare:.2f}x bare); the other {n - 2} frames "
              f"{(cli - fixed) * 1e3:.1f} ms, {(cli - fixed) / (n - 2) * 1e6:.0f} us each, of which their H·F "
              f"{r['velocity'] * 1e6:.1f} us (a floor of {(fixed + (n - 2) * r['velocity']) / bare:.2f}x with these outputs)")

    t_pair = 2e3 if args.quick else 2e4
    print(f"\n== Yukawa group skipped while the filaments are apart: two filaments 60 b apart, B = 195, t = 0 -> {t_pair:g}")
    pair = {"model": {"filaments": 2, "field": 195.0}, "initial": {"separation": 60.0},
            "run": {"time": 2e4, "report_interval": 2e4}}
    walls, ends = {}, {}
    for rep in range(2):  # interleaved; the faster of the two runs counts
        for rule in (True, False):
            sim = SedimentationSimulation(build_model(config_from_dict(pair)))
            if not rule:
                sim.dynamics.yukawa_cutoff = None
            t = time.perf_counter()
            sim.run_until(t_pair)
            walls[rule] = min(walls.get(rule, np.inf), time.perf_counter() - t)
            ends[rule] = (sim.positions.copy(), sim.dynamics.n_yukawa_skipped, sim.dynamics.n_force_evals)
    print(f"with the rule {walls[True]:.2f} s ({ends[True][1]} of {ends[True][2]} force calls without the group), "
          f"without {walls[False]:.2f} s: {walls[False] / walls[True]:.2f}x; "
          f"same positions bit for bit: {np.array_equal(ends[True][0], ends[False][0])}")

if __name__ == "__main__":
    main()
