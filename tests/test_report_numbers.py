"""The key numbers of docs/REPORT.md, from cheap versions of the code paths of ``openmm-sedim reproduce``.

Each test calls the report's own point function (``app.reproduce._*_point``) or the library
function it wraps, on one point of the full grid (or a shorter run of it), and asserts the
number the report prints to a stated tolerance.  The numbers were measured with the code of
this commit (/work/notes/report.md names the command of each).  All ``validate``.
"""

from __future__ import annotations

import pytest

from openmm_sedim.app import reproduce as rp
from openmm_sedim.experiments import readings as rd

pytestmark = pytest.mark.validate


def test_bifurcation_thresholds_of_the_report():
    """The report's B₁*, the Hopf point of the drifting branch, the saddle-node of the planar W and
    the absence of a rotating relative equilibrium (N = 31, B ≤ 10⁴; ~50 s CPU): issue 13's values
    2185.868624, 3917.335072, 4118.713762 to 10⁻⁶ relative."""
    s = rp._bifurcation_summary(rp._bifurcation_point({"beads": 31, "B_max": 1e4}))
    assert s["B1_star"] == pytest.approx(2185.868624, rel=1e-6)
    assert s["hopf_drifting"]["B"] == pytest.approx(3917.335072, rel=1e-6)
    assert s["hopf_drifting"]["frequency"] == pytest.approx(1.7324e-3, rel=1e-3)
    assert s["planar_saddle_node"]["B"] == pytest.approx(4118.713762, rel=1e-6)
    assert s["rotation_onset"] is None


def test_b2_star_is_a_root_of_the_w_indicator():
    """B₂* of the baseline = 3239.1 (root of the transient W indicator, rtol 10⁻³): the indicator
    changes sign between B₂*(1 − 10⁻³) and B₂*(1 + 10⁻³)."""
    lo, hi = 3239.1 * (1 - 1e-3), 3239.1 * (1 + 1e-3)
    assert rd.w_indicator(lo) < 0.0 <= rd.w_indicator(hi)


def test_rotated_pair_minimum_after_contact():
    """The paper's set-up of the rotated pair (B = 195, θ₀ = 18°, d₀ = 30 b, ε = 0.2, no noise), run
    to t = 2·10⁴ as in --quick: contact at t = 9000, the minimum θ = 11.59° later (t = 10400), then θ
    grows back to 17.7° — the report's contact/minimum comparison."""
    r = rp._rotated_point({"B": 195.0, "theta0": 18.0, "d0": 30.0, "eps": 0.2, "noise": 0.0, "t_end": 2e4,
                           "interval": 200.0, "beads": 31})
    assert r["t_contact"] == pytest.approx(9000.0, abs=200.0)
    assert r["t_theta_min"] == pytest.approx(10400.0, abs=200.0)
    assert r["theta_min"] == pytest.approx(11.59, abs=0.02)
    assert r["regrows"] and r["theta_end"] == pytest.approx(17.73, abs=0.05)


def test_upper_filament_bends_more_and_why():
    """A co-planar pair at B = 195, d₀ = 4 L: Δ > 0 (the upper filament is more bent), and the
    difference of the cross drives comes from the other filament's field-force Stokeslets, not its
    internal forces (the report's mechanism table)."""
    r = rp._pair_point({"B": 195.0, "d0_over_L": 4.0, "beads": 31, "t_relax": 6000.0, "t_window": 1000.0})
    assert r["quasi_static"] and r["asym"] > 0
    field = r["upper_cross_field"] - r["lower_cross_field"]
    internal = r["upper_cross_internal"] - r["lower_cross_internal"]
    assert field > 0 and abs(internal) < 0.1 * field


def test_three_filament_crossed_stack_is_a_stationary_bundle():
    """The preset's crossed stack (B = 60, s = 8 b, ε = 1, no noise) to t = 10⁵: a stationary bundle
    (the report's regime map has no periodic bundle)."""
    r = rp._three_point({"layout": "stack crossed", "B": 60.0, "spacing": 8.0, "eps": 1.0, "noise": 0.0,
                         "t_end": 1e5, "interval": 500.0, "beads": 31})
    assert r["regime"] == "stationary bundle" and r["n_bundles_end"] == 1
