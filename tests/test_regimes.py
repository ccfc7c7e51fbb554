"""Three-filament regimes (``experiments.regimes``): the layouts, the integrator keys reaching the run,
and two cases where the regime or the amplitude depends on the integrator
(``scripts/regime_integrator_check.py`` has the full tables)."""

from __future__ import annotations

import numpy as np
import pytest

from openmm_sedim.errors import ConfigError
from openmm_sedim.experiments import regimes
from openmm_sedim.experiments.bundles import analyze_bundle
from openmm_sedim.experiments.trajectory import simulate


def test_unknown_layout_names_the_allowed_ones():
    with pytest.raises(ValueError, match="stack crossed"):
        regimes.layout_filaments("spiral", 8.0)


def test_layout_spacing_scales_the_centres():
    f = regimes.layout_filaments("stack offset", 10.0)
    assert [t["center"] for t in f] == [[0.0, 0.0, 0.0], [2.5, 0.0, -10.0], [5.0, 0.0, -20.0]]


def test_integrator_keys_reach_the_configuration():
    """A key that has no effect with the chosen method is refused: the keys are not dropped on the way."""
    with pytest.raises(ConfigError) as e:
        regimes.three_filament_point(t_end=10.0, interval=5.0, integrator={"method": "euler", "tolerance": 1e-3})
    assert e.value.key == "integrator.tolerance"


def test_ros2_seeds_the_triangle_instability_at_round_off():
    """triangle, B = 300, s = 8 b, ε = 1, t = 10⁵: one bundle whose χ₂,z (half peak-to-peak over the
    second half) is 3.1·10⁻⁴ with ROS34PW2 at 10⁻⁷ and 3.3·10⁻⁴ with ROS2 at 10⁻⁶.  ROS2 at 10⁻⁴ gives
    3.1·10⁻⁴; the default (``auto``: BDF) at 10⁻⁴ gives 3.36 (1.62 capped at order 2;
    ``python scripts/regime_integrator_check.py --layout triangle --field 300 --eps 1``; with the
    previous release's forces, equal up to round-off, 2.35 and 1.51; 0.33 before Newton's tolerance was
    loosened to 0.3 × tolerance with a carried rate, 6.3·10⁻⁴ then at order 2).  All are the same physical instability seeded at different levels
    (test_triangle_bundle_is_unstable_at_one_rate_with_every_integrator): "stationary" holds to
    t = 10⁵ only for a seed as small as round-off, and the BDF's seed depends on every detail of its
    steps.  The regime is a stationary bundle either way.  ~5 s."""
    row = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=1e5,
                                       integrator={"method": "rosenbrock"})
    assert row["regime"] == "stationary bundle"
    assert row["amplitude"] < 1e-3, row
    default = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=1e5)
    assert default["regime"] == "stationary bundle"
    assert default["amplitude"] > 1e-2, default


def _triangle_asymmetry(integrator: dict, t_end: float = 1e5):
    """Frames every 200 of the triangle bundle (B = 300, s = 8 b, ε = 1): the times and |χ₂,z,1 − χ₂,z,2|
    of the two lower filaments, mirror images of each other in the layout."""
    cfg = regimes.three_filament_config("triangle", B=300.0, spacing=8.0, eps=1.0, integrator=integrator)
    b = analyze_bundle(simulate(cfg, t_end, 200.0))
    return b.time, np.abs(b.chi2z[:, 1] - b.chi2z[:, 2])


def _growth_rate(t, d, t0, window=6000.0):
    """Slope of log(max |d| per window) over t ≥ t0 [1/(γ₀b³/κ)] (the envelope of a growing oscillation)."""
    edges = np.arange(t0, t[-1] + 1.0, window)
    tc, env = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (t >= lo) & (t < hi)
        tc.append(t[sel][np.argmax(d[sel])])
        env.append(d[sel].max())
    return float(np.polyfit(tc, np.log(env), 1)[0]), env[0]


def test_triangle_bundle_is_unstable_at_one_rate_with_every_integrator():
    """The triangle bundle is not stationary: the mirror symmetry of its two lower filaments breaks in an
    oscillation (period ≈ 6000) whose envelope grows at the same rate with ROS2 and BDF at 10⁻⁴, ~2.2·10⁻⁴
    per unit time (measured 2.24e-4 and 1.91e-4; with the previous release's forces 2.17e-4 and 2.19e-4,
    ROS34PW2 at 10⁻⁷: 2.21e-4, ROS2 at 10⁻⁶: 2.28e-4, BDF capped at order 2: 2.04e-4).  The integrators
    differ in the seed: the envelope over t = 4·10⁴ … 4.6·10⁴ is 1.2e-9 with ROS2 (round-off, grown) and
    3.8e-4 with BDF (its step increases after rejected steps rescale the history's high differences, and
    the asymmetric round-off in them with it).  So the amplitudes at t = 10⁵ of the test above (3.36
    against 3.1·10⁻⁴) say how early the same physical instability was seeded, not that BDF orders 3–5 hit
    a stability barrier (the stability-limit detection, ``integrator.stability_detection``, finds none
    there and leaves 3.36).  ~7 s."""
    rates, seeds = {}, {}
    for name, integ in (("ros2", {"method": "rosenbrock"}), ("bdf", {})):  # {}: the default, auto = bdf
        t, d = _triangle_asymmetry(integ)
        rates[name], seeds[name] = _growth_rate(t, d, 4e4)
    assert all(1.8e-4 < r < 2.6e-4 for r in rates.values()), rates
    assert seeds["bdf"] > 100 * seeds["ros2"], seeds


@pytest.mark.validate
def test_triangle_bundle_breaks_up_later():
    """The instability of the test above does not saturate in a periodic bundle: run on, the triangle
    bundle (B = 300, s = 8 b, ε = 1) falls apart with either integrator.  How it falls apart depends on
    the seed, down to round-off: ROS2 at 10⁻⁴ leaves one filament behind by t = 2·10⁵ (largest COM
    distance 96 b; with the previous release's forces, equal to these up to round-off, it separated into
    three), BDF at 10⁻⁴ leaves one behind by t = 3·10⁵ (487 b; 1660 b before).  So the test asks for more
    than one bundle at the end, not for a particular regime.  ~35 s."""
    ros2 = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=2e5,
                                        integrator={"method": "rosenbrock"})
    assert ros2["regime"] in ("separation", "one left behind") and ros2["n_bundles_end"] >= 2, ros2
    assert ros2["d_max_end"] > 30.0, ros2  # farther apart than a filament length L
    bdf = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=3e5)
    assert bdf["regime"] in ("separation", "one left behind") and bdf["n_bundles_end"] >= 2, bdf
    assert bdf["d_max_end"] > 100.0, bdf


@pytest.mark.validate
def test_rotated_stack_at_b195_bundle_persists_under_the_default():
    """stack rotated 30, B = 195, s = 8 b, ε = 0.2 (the one "separation" of the ROS2 report of 0.2.0) has two
    end states that converged integrations reach: with this release's forces ROS2 at 10⁻⁴ and BDF at
    10⁻⁴, 10⁻⁶, 10⁻⁸ end t = 10⁵ in one stationary bundle (largest COM distance 7.6–8.4 b), ROS2 at 10⁻⁶
    and ROS34PW2 at 10⁻⁷ with one filament left behind (372, 465 b); with the previous release's forces
    (the same up to round-off) ROS2 at 10⁻⁴ separated and the tight runs ended in the bundle
    (``python scripts/regime_integrator_check.py``).  Which one a run reaches is decided below any
    tolerance, so no tolerance is asserted here; what is: the default's bundle (the report's
    classification) is still one stationary bundle at t = 3·10⁵ (measured d_max 7.8 b, χ₂,z amplitude
    4.1), i.e. an end state, not a transient.  ~1 min."""
    row = regimes.three_filament_point("stack rotated 30", B=195.0, spacing=8.0, eps=0.2, t_end=3e5)
    assert row["regime"] == "stationary bundle" and row["n_bundles_end"] == 1, row
    assert row["d_max_end"] < 20.0, row
