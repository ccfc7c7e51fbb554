#!/usr/bin/env python
"""Work–precision of the transient: error of χ₂,z(t) against wall time, per integrator.

One filament (N = 31, RPY) from straight plus a seeded weak kick (1e-4 b), at
B = 1000 and B = 3000.  The error of a run is max over the report times t ≤ T
(every ``--interval``) of |χ₂,z(t) − χ₂,z,ref(t)|; the reference is ROS34PW2 at
tolerance 1e-10, checked against ``solve_ivp`` Radau at rtol 1e-10 (printed).
Runs, all on one thread (BLAS, OpenMM, numba pinned before import):

* explicit Euler at fixed dt (``--euler-dt``; its frames are step boundaries);
* each Rosenbrock-W scheme of the package (ros2, ros34pw2) at tolerances
  1e-2 … 1e-8, frames by its dense output;
* the package's variable-order BDF (``integrator.method = "bdf"``) at the
  same tolerances, frames by its dense output;
* ``scipy.integrate.solve_ivp`` with ``Radau`` and ``BDF`` given the same
  Jacobian information as the package's integrators (``jac = −H K``, the analytic
  bonded Hessian times the mobility), ``rtol`` 1e-2 … 1e-8 and ``atol = rtol``
  (positions are O(10) b), frames by ``t_eval``: what a user who writes this with SciPy would pick;
* ODEPACK's LSODA through ``scipy.integrate.ode`` (its stiff part is a
  variable-order BDF) with the same ``jac`` and tolerances, frames by its own
  interpolation (``integrate(t)`` at each report time); with ``--vode`` also
  VODE's BDF the same way.  VODE is off by default because SciPy 1.17.1's C
  translation of VODE is unusable here: it reads a full Jacobian transposed
  (scipy/scipy#24933, the script passes the transpose on 1.17), and even so it
  needed 105 380 RHS evaluations to t = 1000 from straight at rtol 1e-6, where
  LSODA needs 456;
* the peer's set-up, when ``pystokes`` is installed: the same forces (the
  package's OpenMM forces) through PyStokes' RPY product ``Rbm.mobilityTT``
  inside ``solve_ivp`` BDF with its own finite-difference Jacobian (``jac``
  not given: what a PyStokes/PyFilaments user writes).  PyStokes uses the
  far-field RPY form also for pairs closer than 2a, so it is a slightly
  different model: its error is measured against its own reference (Radau,
  rtol 1e-10, same product), and the distance between the two references is
  printed.

``--straight`` starts from the straight filament without the kick (issue 14's
"straight → t = 10⁴" case: ``--straight --t-max 10000 --interval 100 --fields 1000``).

Each method and setting runs ``--repeat`` times (default 3, Euler once) and the fastest wall counts:
a 30 ms run varies by ±30 % on a shared machine.  Prints a table (wall, steps or RHS evaluations,
error) and, per B, the wall time
of each method interpolated in log–log at an error of 1e-4 with the ratios of the
package's default integrator to the faster of Radau/BDF, to LSODA (and VODE) and to Euler; writes
``work_precision.csv`` and ``work_precision.png`` under ``--out``.  The load
average is printed with every line (the machine is shared).

    python scripts/bench_work_precision.py                     # T = 2000 (long: Euler dominates)
    python scripts/bench_work_precision.py --t-max 500 --quick # minutes
    python scripts/bench_work_precision.py --straight --t-max 10000 --interval 100 --fields 1000 --quick
"""

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import csv  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from openmm_sedim import SedimentationSimulation, build_model, config_from_dict  # noqa: E402
from openmm_sedim.config.params import IntegratorParams  # noqa: E402
from openmm_sedim.engine.bdf import BDF  # noqa: E402
from openmm_sedim.engine.integrators import ExplicitEuler, RosenbrockW, make_integrator  # noqa: E402
from openmm_sedim.model.modes import mode_amplitudes  # noqa: E402

N = 31
#: The initial kick (b); 0 with --straight.
KICK = [1e-4]


class Frames:
    """Time-triggered reporter that keeps the positions of every frame (χ₂,z is computed after the
    timing, as for the SciPy runs)."""

    def __init__(self, interval):
        self.time_interval = interval
        self.frames = []

    def report(self, simulation, state):
        self.frames.append(np.array(simulation.positions, copy=True))

    def chi(self):
        return chi2z(self.frames)


def chi2z(frames):
    """χ₂,z of every frame (positions of shape (N, 3) or flat)."""
    return np.array([mode_amplitudes(np.reshape(y, (-1, 3)), N)[0, 2, 2] for y in frames])


def package_rhs(dyn):
    """f(t, y) = the package's velocity and jac(t, y) = −H K (what its integrators use), for SciPy."""

    def f(t, y):
        return dyn.velocity(y.reshape(-1, 3)).ravel()

    def jac(t, y):
        p = y.reshape(-1, 3)
        return -dyn.filament_mobility(p, 0) @ dyn.stiffness(p, 0)

    return f, jac


def simulation(B, integrator):
    cfg = config_from_dict({"model": {"beads": N, "field": B}, "run": {"time": 1e4, "report_interval": 1e4}})
    sim = SedimentationSimulation(build_model(cfg), integrator=integrator)
    sim.positions = sim.positions + KICK[0] * np.random.default_rng(1).standard_normal(sim.positions.shape)
    return sim


def run_package(B, integrator, T, interval):
    sim = simulation(B, integrator)
    rec = Frames(interval)
    sim.reporters.append(rec)
    sim.report_now()
    t = time.perf_counter()
    sim.run_until(T)
    wall = time.perf_counter() - t
    return wall, sim.currentStep, rec.chi()


def peer_velocity(dyn):
    """v(y) = PyStokes RPY product of the package's forces (a = b/2, mu0 = 1), or None without pystokes."""
    try:
        import pystokes
    except ImportError:
        return None
    a = 0.5
    rbm = pystokes.unbounded.Rbm(radius=a, particles=N, viscosity=1.0 / (6.0 * np.pi * a))

    def f(t, y):
        p = y.reshape(-1, 3)
        v = np.zeros(3 * N)
        rbm.mobilityTT(v, p.T.ravel().copy(), dyn.forces(p).T.ravel().copy())
        return v.reshape(3, N).T.ravel()

    return f


def run_scipy(B, method, rtol, T, interval, peer=False):
    sim = simulation(B, None)
    dyn, y0 = sim.dynamics, sim.positions.ravel().copy()
    f, jac = (peer_velocity(dyn), None) if peer else package_rhs(dyn)
    times = np.arange(0.0, T + 1e-9, interval)
    t = time.perf_counter()
    sol = solve_ivp(f, (0.0, T), y0, method=method, rtol=rtol, atol=rtol, jac=jac, t_eval=times)
    wall = time.perf_counter() - t
    if not sol.success:
        return wall, int(sol.nfev), None
    return wall, int(sol.t.size and sol.nfev), chi2z(sol.y.T)


def run_odepack(B, integrator, rtol, T, interval):
    """ODEPACK's LSODA or VODE's BDF through ``scipy.integrate.ode`` with jac = −H K.

    Returns (wall, RHS evaluations, χ₂,z frames).  SciPy 1.17 reads VODE's
    Jacobian transposed (scipy/scipy#24933): there the transpose is passed so that
    VODE receives −H K.
    """
    import scipy
    from scipy.integrate import ode

    sim = simulation(B, None)
    dyn, y0 = sim.dynamics, sim.positions.ravel().copy()
    nfev = [0]
    transpose = integrator == "vode" and scipy.__version__.startswith("1.17.")
    velocity, jacobian = package_rhs(dyn)

    def f(t, y):
        nfev[0] += 1
        return velocity(t, y)

    def jac(t, y):
        J = jacobian(t, y)
        return J.T.copy() if transpose else J

    options = {"method": "bdf", "with_jacobian": True, "order": 5} if integrator == "vode" else {}
    times = np.arange(0.0, T + 1e-9, interval)
    frames = [y0]
    t = time.perf_counter()
    solver = ode(f, jac).set_integrator(integrator, rtol=rtol, atol=rtol, nsteps=10**7, **options)
    solver.set_initial_value(y0, 0.0)
    for t_r in times[1:]:
        frames.append(solver.integrate(t_r).copy())
        if not solver.successful():
            return time.perf_counter() - t, nfev[0], None
    wall = time.perf_counter() - t
    return wall, nfev[0], chi2z(frames)


def default_label():
    """The row label of the package's default integrator (``IntegratorParams()``)."""
    integ = make_integrator(IntegratorParams())
    return integ.tableau.name if isinstance(integ, RosenbrockW) else integ.name


def at_error(points, target):
    """Wall time at ``target`` error by log–log interpolation between the bracketing runs, or None."""
    pts = sorted((e, w) for w, e in points if e is not None and e > 0)
    for (e0, w0), (e1, w1) in zip(pts, pts[1:]):
        if e0 <= target <= e1:
            s = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(w0) + s * (math.log(w1) - math.log(w0)))
    return None


def wall_floor(points, target):
    """A lower bound of the wall time at ``target`` error when no run reached it: the wall of the most
    accurate run (a tighter setting costs more), or None when some run did reach it or none succeeded."""
    pts = [(e, w) for w, e in points if e is not None and e > 0]
    if not pts or min(pts)[0] <= target:
        return None
    return min(pts)[1]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--t-max", type=float, default=2000.0)
    ap.add_argument("--interval", type=float, default=10.0)
    ap.add_argument("--fields", type=float, nargs="+", default=[1000.0, 3000.0])
    ap.add_argument("--euler-dt", type=float, nargs="+", default=[0.016, 0.008])
    ap.add_argument("--quick", action="store_true", help="tolerances 1e-2, 1e-4, 1e-6 only; one Euler dt")
    ap.add_argument("--tols", type=float, nargs="+", default=None,
                    help="the tolerances (rtol = atol for SciPy) of every method instead of --quick's or the full set")
    ap.add_argument("--straight", action="store_true", help="start straight, without the 1e-4 b kick")
    ap.add_argument("--vode", action="store_true", help="also VODE's BDF (slow in SciPy 1.17.1: see the docstring)")
    ap.add_argument("--no-euler", action="store_true", help="skip explicit Euler (minutes per run at T = 10^4)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_work_precision"))
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each method and setting, the fastest counts (default 3; results are deterministic)")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    T, iv = args.t_max, args.interval
    if args.straight:
        KICK[0] = 0.0
    tols = args.tols or ([1e-2, 1e-4, 1e-6] if args.quick else [1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8])
    if any(not (0.0 < t < 1.0) for t in tols):
        ap.error("--tols must lie in (0, 1)")
    euler = [] if args.no_euler else args.euler_dt[:1] if args.quick else args.euler_dt
    default = default_label()
    import numba
    import openmm
    import scipy
    print(f"# {platform.node()} {platform.machine()}, {os.cpu_count()} CPUs; python {platform.python_version()}, "
          f"numpy {np.__version__}, scipy {scipy.__version__}, numba {numba.__version__}, openmm {openmm.__version__}; "
          f"one thread; package default integrator: {default}; start: {'straight' if args.straight else 'kicked'}; "
          f"wall: the fastest of {args.repeat} runs (Euler: one)")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for B in args.fields:
        _, _, ref = run_package(B, RosenbrockW(0.01, 1e-10, scheme="ros34pw2"), T, iv)
        _, _, chk = run_scipy(B, "Radau", 1e-10, T, iv)
        print(f"\nB = {B:g}, t <= {T:g}, frames every {iv:g}: reference ros34pw2 tol 1e-10 vs Radau rtol 1e-10: "
              f"max |d chi2z| = {np.max(np.abs(ref - chk)):.1e} (max |chi2z| = {np.max(np.abs(ref)):.3g})")
        print(f"{'method':>12s} {'setting':>9s} {'wall s':>8s} {'steps/nfev':>10s} {'max err':>9s} {'at t':>8s} {'load':>5s}")
        runs = [("euler", dt, lambda dt=dt: run_package(B, ExplicitEuler(dt), T, iv)) for dt in euler]
        for scheme in ("ros2", "ros34pw2"):
            runs += [(scheme, tol, lambda s=scheme, tol=tol: run_package(B, RosenbrockW(0.01, tol, scheme=s), T, iv))
                     for tol in tols]
        runs += [("bdf", tol, lambda tol=tol: run_package(B, BDF(0.01, tol), T, iv)) for tol in tols]
        for method in ("Radau", "BDF"):
            runs += [(method, tol, lambda m=method, tol=tol: run_scipy(B, m, tol, T, iv)) for tol in tols]
        runs += [("LSODA", tol, lambda tol=tol: run_odepack(B, "lsoda", tol, T, iv)) for tol in tols]
        if args.vode:
            runs += [("VODE", tol, lambda tol=tol: run_odepack(B, "vode", tol, T, iv)) for tol in tols]
        refs = {}
        if peer_velocity(simulation(B, None).dynamics) is not None:
            _, _, refs["pystokes BDF"] = run_scipy(B, "Radau", 1e-10, T, iv, peer=True)
            print(f"peer reference (PyStokes product, Radau rtol 1e-10) vs ours: max |d chi2z| = "
                  f"{np.max(np.abs(refs['pystokes BDF'] - ref)):.1e}")
            runs += [("pystokes BDF", tol, lambda tol=tol: run_scipy(B, "BDF", tol, T, iv, peer=True)) for tol in tols]
        for name, setting, fn in runs:
            load = os.getloadavg()[0]
            wall, steps, chi = fn()
            for _ in range(args.repeat - 1):  # Euler runs for minutes: once is enough there
                if name == "euler":
                    break
                wall = min(wall, fn()[0])
            r_ = refs.get(name, ref)
            err = None if chi is None or len(chi) != len(r_) else float(np.max(np.abs(chi - r_)))
            t_err = None if err is None else float(np.argmax(np.abs(chi - r_)) * iv)  # where the error peaks
            load = (load + os.getloadavg()[0]) / 2
            rows.append({"B": B, "method": name, "setting": setting, "wall_s": wall, "steps": steps, "max_err": err,
                         "t_of_max_err": t_err, "load": load})
            print(f"{name:>12s} {setting:9.0e} {wall:8.2f} {steps:10d} {err if err is not None else float('nan'):9.1e} "
                  f"{t_err if t_err is not None else float('nan'):8.0f} {load:5.1f}", flush=True)
        at = {m: at_error([(r["wall_s"], r["max_err"]) for r in rows if r["B"] == B and r["method"] == m], 1e-4)
              for m in ("ros2", "ros34pw2", "bdf", "Radau", "BDF", "LSODA", "VODE", "pystokes BDF")}
        eul = [r for r in rows if r["B"] == B and r["method"] == "euler" and r["max_err"] is not None]
        print("wall at an error of 1e-4: " + ", ".join(f"{m} {w:.3f} s" if w else f"{m} not bracketed"
                                                      for m, w in at.items()))
        for cand in dict.fromkeys([default, "bdf"]):  # the default, and the package's BDF if it is not the default
            d, who = at[cand], f"{cand} (default)" if cand == default else cand
            floors = {m: wall_floor([(r["wall_s"], r["max_err"]) for r in rows if r["B"] == B and r["method"] == m], 1e-4)
                      for m in ("Radau", "BDF")}
            sp = [w for w in (at["Radau"], at["BDF"]) if w]
            lo = [floors[m] for m in ("Radau", "BDF") if not at[m] and floors[m]]
            if d and sp and not lo:
                print(f"{who} vs the faster of Radau/BDF: {min(sp) / d:.1f}x")
            elif d and (sp or lo):  # one of them only has a lower bound: the ratio is one too
                names = ", ".join(f"{m} > {floors[m]:.3f} s" for m in ("Radau", "BDF") if not at[m] and floors[m])
                print(f"{who} vs the faster of Radau/BDF: >= {min(sp + lo) / d:.1f}x "
                      f"(not reached at the tightest setting: {names}; add tighter --tols for the ratio)")
            for m in ("LSODA", "VODE"):
                if d and at[m]:
                    print(f"{who} vs {m} (ODEPACK, jac = -H K): {at[m] / d:.1f}x")
            if d and at["pystokes BDF"]:
                print(f"{who} vs the peer (PyStokes product in BDF, finite-difference Jacobian): "
                      f"{at['pystokes BDF'] / d:.1f}x")
            if d and eul:
                best = min(eul, key=lambda r: r["wall_s"])
                print(f"{who} vs Euler dt = {best['setting']:g} (error {best['max_err']:.1e}): "
                      f"{best['wall_s'] / d:.0f}x")
    with open(args.out / "work_precision.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(args.fields), figsize=(5.5 * len(args.fields), 4.2), squeeze=False)
    for ax, B in zip(axes[0], args.fields):
        for m, style in (("euler", "ks"), ("ros2", "o-"), ("ros34pw2", "^-"), ("bdf", "v-"), ("Radau", "s--"),
                         ("BDF", "d--"), ("LSODA", "p--"), ("VODE", "h:"), ("pystokes BDF", "x:")):
            pts = [(r["wall_s"], r["max_err"]) for r in rows if r["B"] == B and r["method"] == m and r["max_err"]]
            if pts:
                ax.loglog(*zip(*pts), style, label=m)
        ax.axhline(1e-4, color="0.7", lw=0.8)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel(r"max$_{t\leq %g}$ |$\chi_{2,z}-\chi_{2,z}^{ref}$|" % T)
        ax.set_title(f"B = {B:g}, N = {N}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "work_precision.png", dpi=120)
    print(f"\nwrote {args.out / 'work_precision.csv'} and {args.out / 'work_precision.png'}")


if __name__ == "__main__":
    main()
