"""Continuum (mode-space) theory: analytic limits, symmetries, and agreement with the bead simulation."""

import math

import numpy as np
import pytest

from openmm_sedim.theory.continuum import bending_rates, common_prefactor, delta_v_far_field, delta_v_full, fit_power_law, mode_mobility, shape_amplitudes
from helpers import kernel_error
from openmm_sedim.engine.rigid import pair_delta_v
from openmm_sedim.units import VISCOSITY

N = 31
L = 30.0


def test_bending_rates_use_the_exact_roots():
    rates = bending_rates(5, L)
    assert rates[0] == rates[1] == 0.0
    assert rates[2] == pytest.approx((4.7300408 / L) ** 4, rel=1e-7)
    assert rates[4] == pytest.approx((10.9956078 / L) ** 4, rel=1e-7)


def test_shape_amplitudes_reproduce_the_curve():
    chi = shape_amplitudes(L, 1.0, 0.0, center=(0.0, 0.0, 5.0))
    assert chi[0, 2] == pytest.approx(5.0 * math.sqrt(L))
    assert chi[1, 0] == pytest.approx(math.sqrt(L**3 / 12.0))


def test_mode_mobility_far_apart_rods_is_point_oseen():
    # H_00 between two straight rods a distance d apart → L H(D): (L/8πη d)(I + ẑẑ), corrections O(L²/d²)
    d = 100 * L
    a = shape_amplitudes(L)
    c = shape_amplitudes(L, center=(0.0, 0.0, d))
    H00 = mode_mobility(c, a, L, n_modes=1)[0, 0]
    expected = L / (8 * math.pi * VISCOSITY * d) * np.diag([1.0, 1.0, 2.0])
    np.testing.assert_allclose(H00, expected, rtol=2e-4, atol=1e-12)


def test_mode_mobility_is_reciprocal():
    # H^{νμ}_{nl} = (H^{μν}_{ln})ᵀ for any two shapes
    a = shape_amplitudes(L, 1.3, 0.4)
    c = shape_amplitudes(L, -0.7, 0.2, center=(3.0, 1.0, 40.0))
    H_ac = mode_mobility(a, c, L)
    H_ca = mode_mobility(c, a, L)
    np.testing.assert_allclose(H_ac, np.transpose(H_ca, (1, 0, 3, 2)), rtol=1e-12, atol=1e-16)


def test_full_tends_to_far_field_and_oseen_doubles_scalar():
    for kernel in ("oseen", "scalar"):
        far = delta_v_far_field(1.0, 50 * L, L, kernel=kernel)
        assert delta_v_full(1.0, 50 * L, L, kernel=kernel) == pytest.approx(far, rel=1e-3)
    # α = 2 for Oseen: along the line of centres (R ∥ z) its zz entry (1/8πη)(1/R + z²/R³) is twice
    # the scalar kernel's 1/(8πηR).  The quadrature of the two kernels (delta_v_full, no α in it)
    # shows the factor far away; closer, the dyadic term's lateral part makes it differ from 2.
    ratio = delta_v_full(1.0, 50 * L, L, kernel="oseen") / delta_v_full(1.0, 50 * L, L, kernel="scalar")
    assert ratio == pytest.approx(2.0, rel=1e-3)
    near = delta_v_full(1.0, 1.5 * L, L, kernel="oseen") / delta_v_full(1.0, 1.5 * L, L, kernel="scalar")
    assert near == pytest.approx(1.774, abs=1e-3)  # measured 1.7742 at d = 1.5 L
    # explicit value: α/(4πη d²) κ ζ₂⁴ χ², α = 2 (Oseen), ζ₂ = 4.7300408/L
    assert delta_v_far_field(1.0, 3 * L, L) == pytest.approx(2 / (4 * math.pi * VISCOSITY * 90.0**2) * (4.7300408 / L) ** 4)


def test_full_exponent_and_chi_scaling():
    d_over_L = np.array([5.0, 10.0, 20.0, 40.0])
    dv = [delta_v_full(1.0, x * L, L) for x in d_over_L]
    p, _ = fit_power_law(d_over_L, dv)
    assert p == pytest.approx(-2.0, abs=0.02)  # measured −1.989: O((L/d)²) corrections
    p_local = math.log(dv[-1] / dv[-2]) / math.log(d_over_L[-1] / d_over_L[-2])
    assert p_local == pytest.approx(-2.0, abs=2e-3)  # and they vanish as d/L → ∞
    assert delta_v_full(2e-2, 3 * L, L) / delta_v_full(1e-2, 3 * L, L) == pytest.approx(4.0, rel=1e-3)


def test_bead_simulation_agrees_with_the_continuum():
    # exponent for d/L ≥ 5, χ₂,z² scaling, and the prefactor (δ ≈ 1 against the full Oseen kernel)
    d_over_L = np.array([5.0, 10.0, 20.0, 40.0])
    sim = np.array([pair_delta_v(N, x * L, 1.0) for x in d_over_L])
    theory = np.array([delta_v_full(1.0, x * L, L) for x in d_over_L])
    p_sim, _ = fit_power_law(d_over_L, sim)
    p_th, _ = fit_power_law(d_over_L, theory)
    assert p_sim == pytest.approx(p_th, abs=0.02)
    ratio_sim = pair_delta_v(N, 3 * L, 0.5) / pair_delta_v(N, 3 * L, 0.25)
    ratio_th = delta_v_full(0.5, 3 * L, L) / delta_v_full(0.25, 3 * L, L)
    assert ratio_sim == pytest.approx(ratio_th, rel=1e-3)
    assert common_prefactor(sim, theory) == pytest.approx(1.0, abs=0.03)  # measured 0.991


def test_fit_power_law_and_prefactor():
    x = np.array([1.0, 2.0, 4.0, 8.0])
    p, A = fit_power_law(x, 3.0 * x**-2.5)
    assert p == pytest.approx(-2.5, abs=1e-12) and A == pytest.approx(3.0, rel=1e-12)
    assert fit_power_law(x, -x**2, x_min=2.0)[0] == pytest.approx(2.0)
    assert common_prefactor([2.0, 8.0], [1.0, 1.0]) == pytest.approx(4.0)


def test_errors_name_the_argument():
    with kernel_error("kernel"):
        delta_v_far_field(1.0, 90.0, L, kernel="stokeslet")
    with kernel_error("d"):
        delta_v_full(1.0, -1.0, L)
    with kernel_error("x_min"):
        fit_power_law([1.0, 2.0], [1.0, 2.0], x_min=5.0)


def test_fixed_shape_table_and_summary():
    from openmm_sedim.theory.continuum import FIXED_SHAPE_COLUMNS, fixed_shape_summary, fixed_shape_table

    table = fixed_shape_table(N, [0.5, 1.0], [5.0, 10.0, 20.0])
    assert set(table) == {n for n, _ in FIXED_SHAPE_COLUMNS}
    assert all(v.shape == (6,) and v.dtype == np.float64 for v in table.values())
    s = fixed_shape_summary(table, 5.0)
    assert s["exponent_frozen"] == pytest.approx(-2.0, abs=0.02)
    assert s["exponent_rigid"] < -4.0
    assert s["chi2_exponent"] == pytest.approx(2.0, abs=1e-3)
    assert s["delta_oseen"] == pytest.approx(1.0, abs=0.03)
    assert s["delta_scalar"] == pytest.approx(2.0 * s["delta_oseen"], rel=1e-12)
    with kernel_error("chi2z"):
        fixed_shape_table(N, [0.0], [5.0])


def test_script_writes_csv_and_png(tmp_path):
    import pathlib
    import subprocess
    import sys

    script = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "fig_fixed_shape.py"
    out = tmp_path / "fig"
    res = subprocess.run(
        [sys.executable, str(script), "--chi2z", "0.5", "1", "--d-over-L", "5", "20", "--points", "3", "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 0, res.stderr
    assert "fitted exponent" in res.stdout and "delta" in res.stdout
    data = np.loadtxt(out / "fixed_shape.csv", delimiter=",")
    assert data.shape == (6, 8)
    assert (out / "fixed_shape.png").stat().st_size > 1000
    bad = subprocess.run([sys.executable, str(script), "--d-over-L", "5", "1", "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--d-over-L" in bad.stderr
