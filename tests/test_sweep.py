"""Tests of openmm_sedim.experiments.single_filament: threshold helpers (fast) and the N = 31 physics (validate)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from openmm_sedim.experiments import stability
from openmm_sedim.experiments import single_filament as sw
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.model.build import build_model
from openmm_sedim.model.modes import mode_amplitudes


# ----------------------------------------------------------------------------- fast
def test_omega2_value():
    assert sw.omega2(31) == pytest.approx((4.7300408 / 30.0) ** 4, rel=1e-7)
    assert sw.omega2(31) == pytest.approx(6.18e-4, rel=2e-3)


def test_seed_for_is_deterministic_and_distinct():
    assert sw.seed_for(3000.0, 1) == sw.seed_for(3000.0, 1)
    seeds = {sw.seed_for(b, 1) for b in (50, 100, 195, 3000, 3000.5)} | {sw.seed_for(3000.0, 2)}
    assert len(seeds) == 6
    assert all(0 <= s < 2**63 for s in seeds)


def test_central_curvature_sign_on_synthetic_shapes():
    N = 31
    s = np.arange(N) - 15.0
    L = 30.0
    P = np.zeros((3, N, 3))
    P[:, :, 0] = s
    P[0, :, 2] = 0.01 * s**2  # U/V: centre lowest, z'' = 0.02
    P[1, :, 2] = np.cos(2 * np.pi * s / 20.0)  # centre a local maximum (middle of a W)
    P[2, :, 2] = 0.0  # straight
    w = sw.central_curvature(P, N)
    assert w[0] == pytest.approx(-0.02 * L, rel=1e-10)
    assert w[1] > 0
    assert w[2] == pytest.approx(0.0, abs=1e-12)


def test_noisy_run_brackets():
    """The regime brackets of the noisy runs: the last planar B below the first out-of-plane B, and the ranges."""
    from types import SimpleNamespace

    runs = [SimpleNamespace(B=b, out_of_plane=o, rotating=r)
            for b, o, r in ((1000.0, False, False), (2000.0, False, False), (2500.0, True, False),
                            (4000.0, True, False), (8000.0, True, True))]
    th = sw.thresholds(runs)
    assert th.out_of_plane_bracket == (2000.0, 2500.0) and th.out_of_plane_range == (2500.0, 8000.0)
    assert th.rotation_bracket == (4000.0, 8000.0) and th.rotation_range == (8000.0, 8000.0)
    empty = sw.thresholds([])
    assert math.isnan(empty.out_of_plane_bracket[0]) and math.isnan(empty.rotation_range[1])


def test_out_of_plane_eigenvalues_of_a_free_draining_straight_chain():
    """Free draining (v = F/γ₀), straight chain: the field moves every bead alike, so the straight
    chain is stationary and the y block of the Jacobian is −(κ/b³) DᵀD, D the (N − 2) × N second
    difference (the bending energy is quadratic, the bonds add nothing at rest length to first
    order in y).  Its N − 2 non-zero eigenvalues are the out-of-plane spectrum (independent
    NumPy reference; finite differences of H·F are exact to ~1e-9 here)."""
    N = 9
    sim = SedimentationSimulation(build_model(stability.single_filament_config(500.0, N, "free")))
    lam, resid = stability.out_of_plane_eigenvalues(sim.dynamics, sim.positions)
    D = np.zeros((N - 2, N))
    for i in range(N - 2):
        D[i, i:i + 3] = (1.0, -2.0, 1.0)
    want = np.sort(np.linalg.eigvalsh(-D.T @ D))[:N - 2]  # drop the two zeros (constant, linear)
    assert lam.shape == (N - 2,)
    np.testing.assert_allclose(lam.real, want[::-1], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(lam.imag, 0.0, atol=1e-9)
    assert resid < 1e-9


# ----------------------------------------------------------------------------- validate (N = 31, slow)
@pytest.mark.validate
def test_sigma_changes_sign_between_1500_and_3000():
    """B₁*: σ(1500) < 0 < σ(3000) (measured −8.3e-4 and +1.44e-3), ~40 s."""
    s1, s3 = sw.stability_point(1500.0), sw.stability_point(3000.0)
    assert s1.sigma < -3e-4 and s3.sigma > 1e-3
    assert abs(s3.sigma_imag) < 1e-8  # a real (non-oscillating) unstable mode


@pytest.mark.validate
def test_w_indicator_changes_sign_between_3000_and_4000():
    """B₂*: no W (centre stays the lowest point) at 3000, a W at 4000; max χ₄,z > 0 at both, ~15 s."""
    lo, hi = sw.transient_point(3000.0), sw.transient_point(4000.0)
    assert lo.w_max < 0 < hi.w_max
    assert lo.chi4z_max > 0 and hi.chi4z_max > lo.chi4z_max  # why max χ₄,z has no zero crossing
    ref = stability.w_transient(3000.0, T=1500.0, frames=300)
    assert lo.chi4z_max == pytest.approx(ref.chi4z_max, rel=1e-9)


@pytest.mark.validate
def test_noisy_run_at_3000_becomes_out_of_plane():
    """Above B₁* the noise (D = 1e-6) grows into a stationary out-of-plane shape with sideways drift, ~10 s."""
    r = sw.noisy_point(3000.0, t_max=20000.0)
    assert r.stationary and r.out_of_plane
    assert r.chi2perp[0] > 100 * r.noise_floor
    assert r.drift[0] > 0.01
    assert not r.rotating


@pytest.mark.validate
def test_noisy_run_at_1000_stays_planar():
    r = sw.noisy_point(1000.0, t_max=10000.0)
    assert r.stationary and not r.out_of_plane
    assert r.chi2perp[0] < 3 * r.noise_floor


@pytest.mark.validate
def test_perturbation_growth_matches_sigma():
    """Deterministic growth of an out-of-plane kick of the relaxed planar shape at B = 3000
    matches σ(B) of the same state within 2 % (measured 0.5 %; the next eigenvalue, −0.017,
    has decayed by e^−6.8 at the start of the fit window), ~25 s."""
    g = sw.out_of_plane_growth(3000.0, amplitude=1e-4, t_fit=(400.0, 2000.0))
    assert g.sigma == pytest.approx(1.44e-3, rel=0.02)
    assert g.rate == pytest.approx(g.sigma, rel=0.02)
    assert g.thickness[-1] < 1e-2  # still linear


@pytest.mark.validate
def test_noisy_stationary_chi2z_at_195_agrees_with_the_relaxed_shape():
    """Issue 9: the sweep called the V at B = 195 stationary from t = 3490 while it still relaxed
    (τ ≈ 2000), χ₂,z = 12.84 ± 0.15 against 13.390 for the relaxed shape.  The shared test
    (filament.shape_stationary_start: 1 % running means, then no drift between the halves) runs on
    to t = 16000–18000.  One run's 66 % half-width (0.006–0.008) understates the scatter between noise
    realisations: seeds 1, 2, 3 give 13.429, 13.436, 13.351 (standard deviation 0.047; the χ₂,z
    fluctuations are correlated over ~τ, longer than the samples the interval assumes; with the
    previous release's forces seed 1 gave 13.39 ± 0.006).  So the relaxed value must lie within 3
    standard errors of the mean of the three seeds (≈ 3 σ; the noise D = 1e-6 shifts the mean only at
    O(D)), which a run stopped while still relaxing (12.84) fails by 20 of them.  ~15 s."""
    pos, _ = stability.relax_planar(195.0)
    want = float(mode_amplitudes(pos, 31)[0, 2, 2])
    assert want == pytest.approx(13.390, abs=1e-3)
    means = []
    for base_seed in (1, 2, 3):
        r = sw.noisy_point(195.0, base_seed=base_seed)
        assert r.stationary and not r.out_of_plane, base_seed
        means.append(r.chi2z[0])
    se = float(np.std(means, ddof=1)) / math.sqrt(len(means))
    assert abs(float(np.mean(means)) - want) <= 3 * se, (means, se)
    assert se < 0.05, (means, se)  # the seeds agree: each run is stationary, not one still relaxing
