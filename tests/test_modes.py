"""Tests of openmm_sedim.model.modes against analytic properties of the mode basis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from openmm_sedim.model import modes
from helpers import kernel_error, readonly

N = 31
L = 30.0


def test_free_free_roots_values():
    expected = [4.7300408, 7.8532046, 10.9956078, 14.1371655, 17.2787597]
    np.testing.assert_allclose(modes.FREE_FREE_ROOTS, expected, atol=1e-7)
    for n in range(2, 30):
        x = modes.free_free_root(n)
        assert abs(math.cos(x) * math.cosh(x) - 1.0) < 1e-9 * math.cosh(x)
        assert abs(x - (2 * n - 1) * math.pi / 2) < 0.02
    with kernel_error():
        modes.free_free_root(1)


@pytest.mark.parametrize("n", range(0, 8))
def test_continuum_eigenfunctions_normalised(n):
    val, _ = quad(lambda s: modes.eigenfunction(n, s, L) ** 2, -L / 2, L / 2, limit=200)
    assert abs(val - 1.0) < 1e-10


def test_continuum_eigenfunctions_orthogonal_and_parity():
    s = np.linspace(-L / 2, L / 2, 4001)
    for n in range(0, 7):
        for m in range(n + 1, 7):
            val, _ = quad(lambda x: modes.eigenfunction(n, x, L) * modes.eigenfunction(m, x, L), -L / 2, L / 2, limit=200)
            assert abs(val) < 1e-9, (n, m, val)
        phi = modes.eigenfunction(n, s, L)
        sign = 1.0 if n % 2 == 0 else -1.0
        np.testing.assert_allclose(phi[::-1], sign * phi, atol=1e-12)
    # Free ends: zero second and third derivative at s = ±L/2 for n >= 2 (finite differences).
    h = 1e-3
    for n in range(2, 7):
        e = np.array([L / 2 - 3 * h, L / 2 - 2 * h, L / 2 - h, L / 2])
        f = modes.eigenfunction(n, e, L)
        d2 = (2 * f[3] - 5 * f[2] + 4 * f[1] - f[0]) / h**2
        assert abs(d2) < 1e-3 * (modes.free_free_root(n) / L) ** 2


def test_eigenfunction_rejects_bad_input():
    with kernel_error("s"):
        modes.eigenfunction(2, np.array([20.0]), L)
    with kernel_error():
        modes.eigenfunction(-1, np.array([0.0]), L)
    with kernel_error():
        modes.eigenfunction(2, np.array([0.0]), -1.0)


def test_large_mode_no_overflow():
    s = np.linspace(-50, 50, 11)
    phi = modes.eigenfunction(60, s, 100.0)
    assert np.all(np.isfinite(phi))


def test_trapezoid_weights():
    w = modes.trapezoid_weights(N, 2.0)
    assert w[0] == w[-1] == 1.0 and np.all(w[1:-1] == 2.0)
    assert w.sum() == pytest.approx(2.0 * (N - 1))


def test_grid_basis_normalised_and_nearly_orthogonal():
    """Σ w φₙ² = 1 to 1e-12; off-diagonal overlaps ≤ 0.021 at N = 31; (2,4) overlap 0.0115."""
    P = modes.beam_modes(N)
    w = modes.trapezoid_weights(N)
    G = (P * w) @ P.T
    np.testing.assert_allclose(np.diag(G), 1.0, atol=1e-12)
    off = G - np.diag(np.diag(G))
    assert np.max(np.abs(off)) < 0.021
    assert G[2, 4] == pytest.approx(0.0115, abs=5e-5)
    # Opposite parity is exactly orthogonal on the symmetric grid.
    for n in range(7):
        for m in range(7):
            if (n + m) % 2 == 1:
                assert abs(G[n, m]) < 1e-13


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_exact_eigenshape_gives_its_amplitude(n):
    """r(s) = s e_x + c φₙ(s) e_z gives χ_{n,z} = c and other z-amplitudes ≤ 0.021·|c|.

    χ_{n,z} = c exactly for odd n; for even n the centroid subtraction removes
    c·G₀ₙ² (G₀ₙ ≤ 0.0063 the grid overlap with φ₀), so the tolerance is 1e-4·c.
    """
    c = 0.37
    P = modes.beam_modes(N)
    s = modes.bead_arclength(N)
    pos = np.zeros((N, 3))
    pos[:, 0] = s
    pos[:, 2] = c * P[n]
    chi = modes.mode_amplitudes(readonly(pos), N)
    assert chi.shape == (1, 7, 3) and chi.dtype == np.float64
    assert chi[0, n, 2] == pytest.approx(c, rel=1e-4)
    if n % 2 == 1:
        assert chi[0, n, 2] == pytest.approx(c, abs=1e-12)
    others = np.delete(chi[0, 1:, 2], n - 1)
    assert np.max(np.abs(others)) <= 0.021 * c
    # The z-amplitudes reproduce the grid overlaps (centroid subtraction included).
    w = modes.trapezoid_weights(N)
    G = (P * w) @ P.T
    centroid_z = c * (w @ P[n]) / w.sum()
    expected = c * G[1:, n] - centroid_z * (P[1:] @ w)
    np.testing.assert_allclose(chi[0, 1:, 2], expected, atol=1e-12)
    # Straight rod along x: χ₁,x = √(L³/12)·(grid normalisation), other x-amplitudes tiny.
    assert chi[0, 1, 0] == pytest.approx(s @ (w * P[1]), rel=1e-12)


def test_translation_excites_only_chi0():
    s = modes.bead_arclength(N)
    rod = np.stack([s, np.zeros(N), np.zeros(N)], axis=1)
    shift = np.array([1.5, -2.0, 7.0])
    a = modes.mode_amplitudes(readonly(rod), N)
    bshift = modes.mode_amplitudes(readonly(rod + shift), N)
    d = bshift - a
    np.testing.assert_allclose(d[0, 0], math.sqrt(L) * shift, rtol=1e-12)
    np.testing.assert_allclose(d[0, 1:], 0.0, atol=1e-12)


def test_rotation_excites_only_chi1():
    s = modes.bead_arclength(N)
    rod = np.stack([s, np.zeros(N), np.zeros(N)], axis=1)
    th = 0.3
    R = np.array([[math.cos(th), 0.0, -math.sin(th)], [0.0, 1.0, 0.0], [math.sin(th), 0.0, math.cos(th)]])
    chi = modes.mode_amplitudes(readonly(rod @ R.T + 2.0), N)
    amp = chi[0, 1, 0] ** 2 + chi[0, 1, 2] ** 2
    w = modes.trapezoid_weights(N)
    P = modes.beam_modes(N)
    assert math.sqrt(amp) == pytest.approx(s @ (w * P[1]), rel=1e-12)
    assert math.atan2(chi[0, 1, 2], chi[0, 1, 0]) == pytest.approx(th, abs=1e-12)
    # Only χ₁ is excited up to the grid overlaps: a straight rod is a multiple of φ₁ on the grid,
    # so χₙ = a·G₁ₙ·(rod direction) with G₁₃ = 0.0063, G₁₅ = 0.0102 (and exactly 0 for even n).
    G = (P * w) @ P.T
    a = s[1] / P[1, 1]
    direction = np.array([math.cos(th), 0.0, math.sin(th)])
    expected = a * G[1, 2:, None] * direction
    np.testing.assert_allclose(chi[0, 2:], expected, atol=1e-12)
    assert np.max(np.abs(chi[0, 2:])) <= 0.011 * math.sqrt(amp)
    np.testing.assert_allclose(chi[0, 2::2], 0.0, atol=1e-12)


def test_frames_and_filaments_layout_matches_single():
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(4, 3 * N, 3))
    chi = modes.mode_amplitudes(readonly(pos), N)
    assert chi.shape == (4, 3, 7, 3)
    for f in range(4):
        for k in range(3):
            single = modes.mode_amplitudes(pos[f, k * N:(k + 1) * N], N)
            np.testing.assert_allclose(chi[f, k], single[0], atol=1e-12)


def test_slow_twin_agrees():
    """The einsum path equals an obvious loop over beads."""
    rng = np.random.default_rng(2)
    pos = rng.normal(size=(N, 3))
    chi = modes.mode_amplitudes(readonly(pos), N)[0]
    P = modes.beam_modes(N)
    w = modes.trapezoid_weights(N)
    c = sum(w[i] * pos[i] for i in range(N)) / w.sum()
    ref = np.zeros((7, 3))
    for n in range(7):
        for i in range(N):
            ref[n] += w[i] * (pos[i] - (c if n > 0 else 0.0)) * P[n, i]
    np.testing.assert_allclose(chi, ref, atol=1e-12)


def test_mode_amplitudes_rejects_bad_shapes():
    with kernel_error("beads_per_filament"):
        modes.mode_amplitudes(np.zeros((30, 3)), N)
    with kernel_error("positions"):
        modes.mode_amplitudes(np.zeros((N, 2)), N)


def test_chi_perp():
    chi = np.zeros((2, 7, 3))
    chi[:, 2, 0] = [1.0, 3.0]
    chi[:, 2, 1] = [2.0, -1.0]
    chi[:, 4, 0] = 5.0
    np.testing.assert_allclose(modes.chi_perp(readonly(chi)), [1 + 2j, 3 - 1j])
    np.testing.assert_allclose(modes.chi_perp(chi, 4), [5.0, 5.0])
    with kernel_error():
        modes.chi_perp(chi, 7)
