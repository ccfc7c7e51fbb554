#!/usr/bin/env python
"""Does a three-filament regime depend on the integrator?  One layout of the reproduction's search,
run to ``--t-end`` with several integrators and tolerances, each classified by
``experiments.regimes.three_filament_point`` (the function the report calls).

Two cases, each run with ROS2 (the default of release 0.2.0) and BDF (the default, ``auto``) at 10⁻⁴ and with tighter settings; the tighter
runs say what the converged trajectory gives, where there is one.  Each run is a task on a Dask cluster
(``openmm_sedim.app.sweep.map_points``: local, ``--workers``, or ``--scheduler ADDRESS``), one thread each.

The default case, ``stack rotated 30``, B = 195, spacing 8 b, ε = 0.2, no noise, t = 10⁵, is the one
"separation" of the 132 runs in the report of 0.2.0 (ROS2; the report of the BDF default has none).
Output (2 workers, idle machine, 3 min wall):

    stack rotated 30, B = 195, spacing 8 b, eps = 0.2, no noise, t = 100000
    ros2 1e-4 (0.2.0 default)              stationary bundle  bundles 1  amplitude 4.33  d_max_end 8.4 b  (17 s)
    bdf 1e-4 (default)                     stationary bundle  bundles 1  amplitude 1.48  d_max_end 8.1 b  (18 s)
    bdf 1e-4 stald                         stationary bundle  bundles 1  amplitude 1.48  d_max_end 8.1 b  (18 s)
    bdf 1e-4 max_order 2                   stationary bundle  bundles 1  amplitude 2.78  d_max_end 7.1 b  (17 s)
    ros2 1e-6                              one left behind    bundles 2  amplitude 5.37  d_max_end 371.8 b  (122 s)
    bdf 1e-6                               stationary bundle  bundles 1  amplitude 3.81  d_max_end 7.6 b  (24 s)
    bdf 1e-8                               stationary bundle  bundles 1  amplitude 2.66  d_max_end 7.7 b  (42 s)
    ros34pw2 1e-7                          one left behind    bundles 2  amplitude 3.41  d_max_end 465.2 b  (88 s)

The runs split between two end states, and not by tolerance: ROS2 at 10⁻⁶ and ROS34PW2 at 10⁻⁷ leave
one filament behind, ROS2 at 10⁻⁴ and every BDF run end in one stationary bundle.  With the previous
release's forces (equal to these up to round-off) the split was another one: ROS2 at 10⁻⁴ separated
(32.5 b), BDF capped at order 2 left one behind, the rest ended in the bundle.  The outcome of this
point is decided by perturbations far below any tolerance (README, *Reproducing the paper*).

``--layout triangle --field 300 --eps 1`` is a bundle whose χ₂,z BDF leaves oscillating with a half
peak-to-peak amplitude 10²–10⁴ × the "converged" one at every tolerance.  It is not a stability
barrier of BDF orders 3–5 (the stability-limit detection, "bdf 1e-4 stald", finds none and changes
nothing): the two lower filaments, mirror images in the layout, part in an oscillation that grows at
~2.2·10⁻⁴ per unit time with every integrator (tests/test_regimes.py), and t = 10⁵ shows it only where
the integrator seeded the asymmetry early (BDF: ~10⁵ × ROS2's round-off level; capping the order at 2
does not keep it small).  Output (2 workers, idle machine, 27 s wall):

    triangle, B = 300, spacing 8 b, eps = 1, no noise, t = 100000
    ros2 1e-4 (0.2.0 default)              stationary bundle  bundles 1  amplitude 0.000309  d_max_end 13.7 b  (5 s)
    bdf 1e-4 (default)                     stationary bundle  bundles 1  amplitude 3.36  d_max_end 30.9 b  (4 s)
    bdf 1e-4 stald                         stationary bundle  bundles 1  amplitude 3.36  d_max_end 30.9 b  (3 s)
    bdf 1e-4 max_order 2                   stationary bundle  bundles 1  amplitude 1.62  d_max_end 12.3 b  (3 s)
    ros2 1e-6                              stationary bundle  bundles 1  amplitude 0.000333  d_max_end 13.7 b  (20 s)
    bdf 1e-6                               stationary bundle  bundles 1  amplitude 0.0483  d_max_end 13.6 b  (2 s)
    bdf 1e-8                               stationary bundle  bundles 1  amplitude 0.0533  d_max_end 13.6 b  (5 s)
    ros34pw2 1e-7                          stationary bundle  bundles 1  amplitude 0.000306  d_max_end 13.7 b  (12 s)

    python scripts/regime_integrator_check.py                                   # ~8 min CPU
    python scripts/regime_integrator_check.py --layout triangle --field 300 --eps 1   # ~1.5 min CPU
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OPENMM_CPU_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

from openmm_sedim.app.sweep import add_cluster_arguments, map_points  # noqa: E402
from openmm_sedim.experiments.regimes import three_filament_point  # noqa: E402

#: (label, [integrator] keys) of the runs.
RUNS = (
    ("ros2 1e-4 (0.2.0 default)", {"method": "rosenbrock", "tolerance": 1e-4}),
    ("bdf 1e-4 (default)", {"method": "bdf", "tolerance": 1e-4}),
    ("bdf 1e-4 stald", {"method": "bdf", "tolerance": 1e-4, "stability_detection": True}),
    ("bdf 1e-4 max_order 2", {"method": "bdf", "tolerance": 1e-4, "max_order": 2}),
    ("ros2 1e-6", {"method": "rosenbrock", "tolerance": 1e-6}),
    ("bdf 1e-6", {"method": "bdf", "tolerance": 1e-6}),
    ("bdf 1e-8", {"method": "bdf", "tolerance": 1e-8}),
    ("ros34pw2 1e-7", {"method": "rosenbrock", "scheme": "ros34pw2", "tolerance": 1e-7}),
)


def one(args):
    label, integ, point = args
    t = time.perf_counter()
    row = three_filament_point(**point, integrator=integ)
    return label, row, time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", default="stack rotated 30")
    ap.add_argument("--field", type=float, default=195.0)
    ap.add_argument("--spacing", type=float, default=8.0)
    ap.add_argument("--eps", type=float, default=0.2)
    ap.add_argument("--t-end", type=float, default=1e5)
    add_cluster_arguments(ap, threads=False)
    a = ap.parse_args()
    point = {"layout": a.layout, "B": a.field, "spacing": a.spacing, "eps": a.eps, "t_end": a.t_end}
    print(f"{a.layout}, B = {a.field:g}, spacing {a.spacing:g} b, eps = {a.eps:g}, no noise, t = {a.t_end:g}")
    rows = map_points(one, [(lab, integ, point) for lab, integ in RUNS], workers=a.workers, scheduler=a.scheduler,
                      progress=True, label="runs")
    for label, row, wall in rows:
        print(f"{label:38s} {row['regime']:18s} bundles {row['n_bundles_end']}  amplitude {row['amplitude']:.3g}  "
              f"d_max_end {row['d_max_end']:.1f} b  ({wall:.0f} s)")


if __name__ == "__main__":
    main()
