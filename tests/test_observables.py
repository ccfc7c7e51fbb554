"""Tests of openmm_sedim.analysis on synthetic data with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from openmm_sedim.model import modes
from openmm_sedim.analysis import bundles as bundleobs
from openmm_sedim.analysis import filament as filobs
from openmm_sedim.analysis import pairs as pairobs
from openmm_sedim.analysis import timeseries as ts
from helpers import kernel_error, readonly

N = 31


def _rod(n=N):
    s = modes.bead_arclength(n)
    return np.stack([s, np.zeros(n), np.zeros(n)], axis=1)


def test_com_and_fd_velocity():
    t = np.linspace(0.0, 2.0, 41)
    v = np.array([0.1, -0.2, -3.0])
    rod = _rod()
    pos = rod[None] + t[:, None, None] * v + 0.5 * t[:, None, None] ** 2 * np.array([0, 0, -0.5])
    pos2 = np.concatenate([pos, pos + 10.0], axis=1)
    com = filobs.com_positions(readonly(pos2), N)
    assert com.shape == (41, 2, 3)
    np.testing.assert_allclose(com[:, 1] - com[:, 0], 10.0, atol=1e-12)
    vc = filobs.com_velocities_fd(readonly(t), readonly(com))
    exact = v + t[:, None] * np.array([0, 0, -0.5])
    np.testing.assert_allclose(vc[1:-1, 0], exact[1:-1], atol=1e-12)  # central differences exact for quadratics
    np.testing.assert_allclose(vc[[0, -1], 0], exact[[0, -1]], atol=0.05 * 0.5 + 1e-12)
    vb = filobs.com_velocities_from_beads(readonly(np.broadcast_to(exact[:, None, :], (41, 2 * N, 3))), N)
    np.testing.assert_allclose(vb[:, 1], exact, atol=1e-12)


def test_horizontal_drift():
    speed, direction = filobs.horizontal_drift(readonly([[3.0, 4.0, -10.0], [0.0, -1.0, 0.0]]))
    np.testing.assert_allclose(speed, [5.0, 1.0])
    np.testing.assert_allclose(direction, [math.atan2(4, 3), -math.pi / 2])


@pytest.mark.parametrize("omega", [0.7, -1.3])
def test_helix_fit_recovers_radius_pitch_omega(omega):
    R, vz = 2.5, -4.0
    t = np.linspace(0.0, 20.0, 400)
    path = np.stack([1.0 + R * np.cos(omega * t + 0.4), -2.0 + R * np.sin(omega * t + 0.4), 5.0 + vz * t], axis=1)
    fit = filobs.fit_helix(readonly(t), readonly(path))
    pitch = 2 * math.pi * abs(vz) / abs(omega)
    assert fit.radius == pytest.approx(R, rel=1e-8)
    assert fit.pitch == pytest.approx(pitch, rel=1e-8)
    assert fit.omega == pytest.approx(omega, rel=1e-8)
    assert fit.alpha == pytest.approx(math.atan(pitch / (2 * math.pi * R)), rel=1e-8)
    assert fit.alpha_axis == pytest.approx(math.atan(2 * math.pi * R / pitch), rel=1e-8)
    assert fit.centre == pytest.approx((1.0, -2.0), abs=1e-8)
    assert fit.radius_err < 1e-8


def test_helix_fit_noise_errors_are_honest():
    """With noise σ = 0.05 the fitted radius lies within 4 standard errors and the error is O(σ/√T)."""
    rng = np.random.default_rng(5)
    R, w, vz = 3.0, 0.5, -2.0
    t = np.linspace(0.0, 40.0, 800)
    path = np.stack([R * np.cos(w * t), R * np.sin(w * t), vz * t], axis=1) + rng.normal(scale=0.05, size=(800, 3))
    fit = filobs.fit_helix(t, path)
    assert abs(fit.radius - R) < 4 * fit.radius_err
    assert 0.05 / math.sqrt(800) / 3 < fit.radius_err < 0.05 * 3 / math.sqrt(800) * 3
    assert abs(fit.omega - w) < 4 * fit.omega_err
    assert abs(fit.pitch - 2 * math.pi * 2.0 / 0.5) < 4 * fit.pitch_err


def _helix_path(t, R=2.5, omega=0.7, vz=-4.0):
    return np.stack([1.0 + R * np.cos(omega * t + 0.4), -2.0 + R * np.sin(omega * t + 0.4), 5.0 + vz * t], axis=1)


def test_accepted_helix_gates_on_the_rotation_rate():
    """The fit is kept when its |ω| matches the χ₂,⊥ rate within HELIX_OMEGA_RTOL (either sense), dropped
    with a reason otherwise; no fit is tried below half a turn, with < 6 frames or an undefined ω."""
    t = np.linspace(0.0, 20.0, 400)  # 2.2 turns at ω = 0.7
    path = _helix_path(t)
    rtol = filobs.HELIX_OMEGA_RTOL
    for w in (0.7, -0.7, 0.7 / (1 - 0.99 * rtol), 0.7 / (1 + 0.99 * rtol)):  # |ω_fit − ω| ≤ rtol·|ω|
        fit, why = filobs.accepted_helix(readonly(t), readonly(path), w)
        assert fit is not None and why == "" and fit.radius == pytest.approx(2.5, rel=1e-8)
    for w in (0.7 / (1 - 1.01 * rtol), 0.7 / (1 + 1.01 * rtol), 3 * 0.7):
        fit, why = filobs.accepted_helix(t, path, w)
        assert fit is None and why.startswith("rejected: its omega 0.7")
    assert filobs.accepted_helix(t, path, math.nan) == (None, "")
    assert filobs.accepted_helix(t[:5], path[:5], 0.7) == (None, "")
    short = t <= 0.99 * math.pi / 0.7  # just under half a turn
    assert filobs.accepted_helix(t[short], path[short], 0.7) == (None, "")
    fit, why = filobs.accepted_helix(t[t <= 1.01 * math.pi / 0.7], path[t <= 1.01 * math.pi / 0.7], 0.7)
    assert fit is not None


def test_combine_helix_fits_includes_the_seed_spread():
    """Two seeds of B = 8000 (issue 9): R = 55.3 ± 0.6 and 63.9 ± 0.8 b.  The mean is 59.6 b and the
    error √(s²/n + Σσ²/n²) = √(8.6²/2/2 + (0.36 + 0.64)/4) = 4.33 b, so the interval covers both seeds
    (the fit errors alone, 0.5 b, would exclude both); opposite senses of rotation average in |ω|."""
    def fit(R, sR, w):
        return filobs.HelixFit(radius=R, radius_err=sR, pitch=5000.0, pitch_err=10.0, omega=w, omega_err=1e-6,
                               alpha=1.49, alpha_err=0.001, vz=-1.2, vz_err=1e-5, centre=(0.0, 0.0), turns=2.0,
                               rms_residual=1.0)
    a, b = fit(55.3, 0.6, -1.5e-3), fit(63.9, 0.8, 1.3e-3)
    h = filobs.combine_helix_fits([a, b])
    assert h.radius == pytest.approx(59.6, rel=1e-12)
    assert h.radius_err == pytest.approx(math.sqrt(8.6**2 / 4 + 1.0 / 4), rel=1e-12)
    assert h.radius - h.radius_err <= 55.3 and 63.9 <= h.radius + h.radius_err
    assert h.omega == pytest.approx(1.4e-3, rel=1e-12)
    assert h.pitch == pytest.approx(5000.0) and h.pitch_err == pytest.approx(math.sqrt(200.0) / 2)
    assert filobs.combine_helix_fits([a]) is a
    with pytest.raises(ValueError):
        filobs.combine_helix_fits([])


def _series(T, perp, c2z=20.0, c4z=-2.0):
    chi = np.zeros((len(T), 7, 3))
    chi[:, 2, 2] = c2z
    chi[:, 4, 2] = c4z
    chi[:, 2, 1] = perp
    return chi


def test_shape_stationary_start_rejects_slow_out_of_plane_growth():
    """The B sweep's windows (1000 and 4000 time units at frames of 10): a |χ₂,⊥| that grows from the
    noise floor (a metastable planar shape) is never stationary, a flat one is from the start, and a
    saturating one once it has levelled off."""
    t = np.arange(0.0, 10000.0, 10.0)
    floor = 0.04
    windows = [(100, 5), (400, 3)]
    grow = _series(t, 0.04 * np.exp(5e-4 * t))  # e^5 over the run, still ≪ χ₂,z
    flat = _series(t, 0.04 + 0.01 * np.sin(t / 300.0))
    sat = _series(t, 13.0 * np.tanh(t / 1000.0))
    assert filobs.shape_stationary_start(grow, floor, windows) is None
    assert filobs.shape_stationary_start(flat, floor, windows) == 0
    s = filobs.shape_stationary_start(sat, floor, windows)
    assert s is not None and 1000 < t[s] < 6000


def test_settling_plane_and_components():
    """A V-shape in a plane at angle β to x: all χ₂ weight in-plane; a y-bend of it is out-of-plane."""
    beta = 0.6
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    e = np.array([math.cos(beta), math.sin(beta), 0.0])
    en = np.array([-math.sin(beta), math.cos(beta), 0.0])
    frame0 = s[:, None] * e
    frame1 = s[:, None] * e + 0.4 * P[2][:, None] * np.array([0, 0, 1.0]) + 0.1 * P[2][:, None] * en
    chi = modes.mode_amplitudes(readonly(np.stack([frame0, frame1])), N)
    e_par = filobs.settling_plane_axis(readonly(chi[0]))
    np.testing.assert_allclose(e_par[0], e, atol=1e-12)
    h, z, out = filobs.plane_components(readonly(chi), readonly(e_par))
    assert z[1, 0, 2] == pytest.approx(0.4, rel=1e-4)
    assert out[1, 0, 2] == pytest.approx(0.1, rel=1e-4)
    assert abs(h[1, 0, 2]) < 1e-12
    assert abs(out[0, 0, 1]) < 1e-12


@pytest.mark.parametrize("omega", [0.25, -0.8])
def test_rotation_frequency_of_spun_shape(omega):
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    shape = np.stack([s, 0.3 * P[2], 0.8 * P[2] + 0.2 * P[4]], axis=1)
    t = np.linspace(0.0, 30.0, 301)
    c, sn = np.cos(omega * t), np.sin(omega * t)
    Rz = np.zeros((len(t), 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -sn, sn, c, 1.0
    pos = np.einsum("tij,bj->tbi", Rz, shape) + np.array([0, 0, -1.0]) * t[:, None, None]
    chi = modes.mode_amplitudes(readonly(pos), N)
    for n in (1, 2):
        w, se = filobs.rotation_frequency(readonly(t), readonly(chi), n=n)
        assert w.shape == (1,)
        assert w[0] == pytest.approx(omega, rel=1e-10)
        assert se[0] < 1e-10


def test_stationarity_and_block_mean():
    t = np.arange(2000) * 0.1
    rng = np.random.default_rng(3)
    x = 1.0 - np.exp(-t / 5.0) + 0.001 * rng.normal(size=t.size)
    k = ts.stationary_start(readonly(x), window=50, rtol=0.01)
    assert k is not None
    # 1 − e^{−t/5} is within 1 % of 1 (± noise, ± window smoothing) from t ≈ 5 ln 100 ≈ 23 (measured
    # 20.9, where the rest is still 4.1e-4 low, as much as its interval); the drift test waits two windows
    # more (measured 30.9), where the bias, 3.5e-5, is inside the interval (5.9e-5).
    assert 25.0 < t[k] < 35.0
    assert ts.stationary_start(t, window=50) is None  # a ramp is never steady
    m, hw, se = ts.stationary_mean(readonly(x), start=k, n_blocks=10)
    assert abs(m - 1.0) < hw
    assert 0 < se < 1e-4 and hw > se * 0.9
    const = np.full(100, 2.5)
    m, hw, se = ts.stationary_mean(const)
    assert m == 2.5 and hw == 0.0


def test_stationary_start_waits_for_a_slow_relaxation_to_level_off():
    """x = 1 − e^{−t/τ} (τ = 1000, frames of 10, window 1000): the running means are within
    1 % from t ≈ 3460, where the mean of the rest is still 1.9e-3 low, more than its own 66 %
    interval (1.5e-3).  The drift test moves the start on until the two halves agree within its
    floor (STATIONARY_DRIFT_FLOOR of the tolerance, 2e-4): the mean of the rest is then within 1e-4 of 1."""
    t = np.arange(0.0, 20000.0, 10.0)
    x = readonly(1.0 - np.exp(-t / 1000.0))
    kw = dict(window=100, rtol=0.01, atol=0.01, min_windows=5)
    k0 = ts.stationary_start(x, drift_z=None, **kw)
    assert 3000.0 < t[k0] < 4000.0
    assert 1.0 - x[k0:].mean() > ts.stationary_mean(x, start=k0)[1]  # the old answer: bias beyond its interval
    k = ts.stationary_start(x, **kw)
    assert k > k0 and 1.0 - x[k:].mean() < 1e-4
    assert ts.STATIONARY_DRIFT_FLOOR * (0.01 + 0.01) == pytest.approx(2e-4)


def test_stationary_start_keeps_stationary_white_noise():
    """White noise around 5 (σ = 1, 1000 frames, window 100, tolerance 0.5 + 1 %): the drift test
    (z = 2 with the later half's 5-block error, ≈ 12 % false alarms per try) keeps frame 0 in
    ≈ 90 % of 400 series (measured 90.5 %; ±4 binomial σ = ±0.06) and rejects no series outright."""
    rng = np.random.default_rng(11)
    res = [ts.stationary_start(rng.normal(size=1000) + 5.0, window=100, rtol=0.01, atol=0.5) for _ in range(400)]
    assert all(r is not None for r in res)
    assert abs(np.mean([r == 0 for r in res]) - 0.9) < 4 * math.sqrt(0.9 * 0.1 / 400)


def test_stationary_mean_ci_covers_truth():
    """White noise: the 95 % interval covers the true mean in ≈95 % of 200 trials (±4 σ binomial)."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=(1000, 200))
    m, hw, _ = ts.stationary_mean(x, n_blocks=10, confidence=0.95)
    cover = np.mean(np.abs(m) <= hw)
    assert abs(cover - 0.95) < 4 * math.sqrt(0.95 * 0.05 / 200)


def test_two_filaments_distance_dv_asymmetry():
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    t = np.linspace(0.0, 5.0, 11)
    lower = np.stack([s, np.zeros(N), 2.0 * P[2]], axis=1)  # z extent known below
    upper = np.stack([s, np.zeros(N), 1.0 * P[2]], axis=1)
    vl, vu = -1.0, -1.3
    pos = np.concatenate(
        [lower[None] + vl * t[:, None, None] * [0, 0, 1], upper[None] + (20.0 + vu * t[:, None, None]) * np.array([0, 0, 1])],
        axis=1,
    )
    pos = readonly(pos)
    com = filobs.com_positions(pos, N)
    vcom = filobs.com_velocities_fd(t, com)
    d = pairobs.pairwise_distances(com)[:, 0, 1]
    np.testing.assert_allclose(d, 20.0 + (vu - vl) * t + (1.0 - 2.0) * P[2].mean(), atol=1e-12)
    dv = pairobs.delta_v(com, vcom, 0, 1)
    np.testing.assert_allclose(dv, vl - vu, atol=1e-12)  # lower − upper = 0.3 > 0: the gap closes (attraction)
    A = pairobs.z_extent(pos, N)
    Al = 2.0 * (P[2].max() - P[2].min())
    np.testing.assert_allclose(A[:, 0], Al, atol=1e-12)
    delta = pairobs.bending_asymmetry(pos, N, 0, 1)
    np.testing.assert_allclose(delta, (0.5 * Al - Al) / 15.0, atol=1e-12)
    # Swapping the filament order keeps Δv and Δ (upper/lower decided by z, not by index).
    np.testing.assert_allclose(pairobs.bending_asymmetry(pos, N, 1, 0), delta, atol=1e-12)
    np.testing.assert_allclose(pairobs.delta_v(com, vcom, 1, 0), dv, atol=1e-12)


def test_plane_angle_bent_and_straight():
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    th = math.radians(18.0)
    Rz = np.array([[math.cos(th), -math.sin(th), 0], [math.sin(th), math.cos(th), 0], [0, 0, 1.0]])
    bent = np.stack([s, np.zeros(N), 0.5 * P[2]], axis=1)
    pos = np.concatenate([bent, bent @ Rz.T + [0, 0, 10.0]])
    assert pairobs.plane_angle(readonly(pos), N)[()] == pytest.approx(18.0, abs=1e-9)
    # Near-straight filaments: the settling-plane fallback still gives the rotation angle.
    straight = np.stack([s, np.zeros(N), 1e-9 * P[2]], axis=1)
    pos = np.concatenate([straight, straight @ Rz.T + [0, 0, 10.0]])
    assert pairobs.plane_angle(readonly(pos), N)[()] == pytest.approx(18.0, abs=1e-6)
    # With frames.
    stack = np.stack([pos, pos])
    assert pairobs.plane_angle(stack, N).shape == (2,)


def test_bundles():
    com = np.array([[[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0]], [[0, 0, 0], [5, 0, 0], [10, 0, 0], [15, 0, 0]]], float)
    labels, nb = bundleobs.bundles(readonly(com), threshold=1.5)
    np.testing.assert_array_equal(labels, [[0, 0, 0, 3], [0, 1, 2, 3]])
    np.testing.assert_array_equal(nb, [2, 4])
    with kernel_error():
        bundleobs.bundles(com, threshold=0.0)


def test_period_and_phase_shifts():
    t = np.arange(1000) * 0.05
    P = 7.3
    shifts = np.array([0.0, 2 * math.pi / 3, -2 * math.pi / 3])
    x = 0.1 + np.cos(2 * math.pi * t[:, None] / P + shifts)
    per = ts.period_autocorr(readonly(t), readonly(x))
    np.testing.assert_allclose(per, P, rtol=1e-3)
    coarse = ts.period_autocorr(t, x, refine=False)
    np.testing.assert_allclose(coarse, P, rtol=5e-3)
    ph = ts.phase_shifts(readonly(t), readonly(x), per.mean())
    np.testing.assert_allclose(ph, shifts, atol=0.02)
    rng = np.random.default_rng(0)
    assert math.isnan(ts.period_autocorr(t, rng.normal(size=1000)))


def test_inputs_not_modified_and_errors_name_argument():
    pos = readonly(np.random.default_rng(1).normal(size=(3, 2 * N, 3)))
    filobs.com_positions(pos, N)
    pairobs.plane_normals(pos, N)
    pairobs.z_extent(pos, N)
    with kernel_error("beads_per_filament"):
        filobs.com_positions(pos, 7)
    with kernel_error("time"):
        filobs.com_velocities_fd(np.array([0.0, 0.0, 1.0]), np.zeros((3, 1, 3)))
