"""Three-filament regimes (``experiments.regimes``): the layouts, the integrator keys reaching the run,
and two cases where the regime or the amplitude depends on the integrator
(``scripts/regime_integrator_check.py`` has the full tables)."""

from __future__ import annotations

import pytest

from openmm_sedim.errors import ConfigError
from openmm_sedim.experiments import regimes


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


def test_default_integrator_keeps_a_stationary_bundle_stationary():
    """triangle, B = 300, s = 8 b, ε = 1, t = 10⁵: one stationary bundle whose χ₂,z (half peak-to-peak
    over the second half) is 3.3·10⁻⁴ converged (ROS34PW2 at 10⁻⁷; ROS2 at 10⁻⁶: 3.5·10⁻⁴).  The
    default (ROS2, 10⁻⁴) gives 4.5·10⁻⁴; BDF at 10⁻⁴ gives 0.33, a spurious oscillation of its
    orders 3–5 (not A-stable), which is why BDF is not the default.  ~5 s."""
    row = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=1e5)
    assert row["regime"] == "stationary bundle"
    assert row["amplitude"] < 1e-3, row


def test_bdf_capped_at_order_two_keeps_the_bundle_stationary():
    """The same bundle with BDF at 10⁻⁴: 0.33 with orders up to 5, 4.5·10⁻³ capped at 3, 6.3·10⁻⁴ capped
    at 2 (``integrator.max_order``; converged 3.3·10⁻⁴).  ~5 s."""
    row = regimes.three_filament_point("triangle", B=300.0, spacing=8.0, eps=1.0, t_end=1e5,
                                       integrator={"method": "bdf", "max_order": 2})
    assert row["regime"] == "stationary bundle"
    assert row["amplitude"] < 1e-3, row


@pytest.mark.validate
def test_rotated_stack_at_b195_is_a_stationary_bundle_when_converged():
    """stack rotated 30, B = 195, s = 8 b, ε = 0.2, t = 10⁵: the report's one "separation" (ROS2 at 10⁻⁴,
    largest COM distance 32.5 b, just above L = 30 b) is an integration error: ROS34PW2 at 10⁻⁷ (and
    ROS2 at 10⁻⁶, BDF at 10⁻⁴, 10⁻⁶ and 10⁻⁸) ends in one stationary bundle (d_max 7.1 b; the others
    7–14 b).  ~1.5 min."""
    row = regimes.three_filament_point("stack rotated 30", B=195.0, spacing=8.0, eps=0.2, t_end=1e5,
                                       integrator={"method": "rosenbrock", "scheme": "ros34pw2", "tolerance": 1e-7})
    assert row["regime"] == "stationary bundle" and row["n_bundles_end"] == 1, row
    assert row["d_max_end"] < 20.0, row
