"""Relative periodic orbits by shooting, their Floquet multipliers and helix (experiments.periodic_orbits).

The fast tests use an independent analytic case: two beads whose separation s obeys the
Hopf normal form in (|s_⊥| − ρ₀, s_z), turns about z at a shape-dependent rate and
whose centroid sinks and drifts along s_⊥.  Its periodic orbit is known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from openmm_sedim.experiments.periodic_orbits import (RelativePeriodicOrbitProblem, helix_geometry, rotation_z)

RHO0, OMEGA, OMEGA0, KAPPA, V0, BETA = 2.0, 1.0, 0.3, 0.5, 1.0, 0.2


def toy_velocity(x, mu):
    """Bead velocities (2, 3): ȧ = μa − ωh − a(a² + h²), ḣ = ωa + μh − h(a² + h²) for a = |s_⊥| − ρ₀,
    h = s_z; the azimuth of s turns at Ω₀ + κa²; the centroid moves with (0, 0, −V₀) + β s_⊥."""
    s = x[1] - x[0]
    rho = math.hypot(s[0], s[1])
    er = np.array([s[0], s[1], 0.0]) / rho
    et = np.array([-er[1], er[0], 0.0])
    a, h = rho - RHO0, s[2]
    q = a * a + h * h
    sd = (mu * a - OMEGA * h - a * q) * er + rho * (OMEGA0 + KAPPA * a * a) * et
    sd[2] = OMEGA * a + mu * h - h * q
    cd = np.array([BETA * s[0], BETA * s[1], -V0])
    return np.array([cd - 0.5 * sd, cd + 0.5 * sd])


def exact_orbit(mu):
    """(x at phase 0, T, φ) of the toy's orbit: a = √μ cos ωt, h = √μ sin ωt, θ = Ω₀t + κμ(t/2 + sin 2ωt/(4ω))."""
    r = math.sqrt(mu)
    T = 2 * math.pi / OMEGA
    phi = OMEGA0 * T + KAPPA * mu * T / 2
    s = np.array([RHO0 + r, 0.0, 0.0])
    return np.array([-s / 2, s / 2]), T, phi


def exact_drift(mu, x):
    """Δ over one period of the orbit started at the orbit point x: β∫ s_⊥ dt along the closed form
    from the phase t₀ = atan2(h, a)/ω and the azimuth of s at x (quadrature, independent of the shooting)."""
    s = x[1] - x[0]
    t0 = math.atan2(s[2], math.hypot(s[0], s[1]) - RHO0) / OMEGA
    th0 = math.atan2(s[1], s[0])
    r, T = math.sqrt(mu), 2 * math.pi / OMEGA
    theta = lambda t: OMEGA0 * t + KAPPA * mu * (t / 2 + math.sin(2 * OMEGA * t) / (4 * OMEGA))  # noqa: E731
    az = lambda t: th0 + theta(t) - theta(t0)  # noqa: E731
    rho = lambda t: RHO0 + r * math.cos(OMEGA * t)  # noqa: E731
    dx = BETA * quad(lambda t: rho(t) * math.cos(az(t)), t0, t0 + T, epsabs=1e-13)[0]
    dy = BETA * quad(lambda t: rho(t) * math.sin(az(t)), t0, t0 + T, epsabs=1e-13)[0]
    return np.array([dx, dy, -V0 * T])


def _toy_problem():
    return RelativePeriodicOrbitProblem(toy_velocity, 2, tolerance=1e-12, method="DOP853", fd_step=1e-6)


@pytest.mark.parametrize("mu", [0.1, 0.3])
def test_shooting_finds_the_known_orbit_its_rotation_drift_and_multiplier(mu):
    P = _toy_problem()
    x, T, phi = exact_orbit(mu)
    guess = P.pack(x * 1.03 + 0.02, T * 1.05, phi + 0.05, exact_drift(mu, x) * 0.9)
    o = P.floquet(P.solve(guess, mu, tol=1e-10))
    assert o.residual <= 1e-10 and o.iterations <= 8
    assert o.period == pytest.approx(T, rel=1e-9)
    assert o.rotation == pytest.approx(phi, rel=1e-9)
    assert o.drift == pytest.approx(exact_drift(mu, o.positions), abs=1e-8)
    # the shape: |s_⊥| − ρ₀ and s_z on the circle of radius √μ
    s = o.positions[1] - o.positions[0]
    assert math.hypot(math.hypot(s[0], s[1]) - RHO0, s[2]) == pytest.approx(math.sqrt(mu), rel=1e-8)
    # one non-trivial multiplier: exp(−2μT) (the radial one of the Hopf normal form)
    assert len(o.multipliers) == 1
    assert o.multipliers[0].real == pytest.approx(math.exp(-2 * mu * T), rel=1e-4)
    assert o.stable


def test_unstable_orbit_has_a_multiplier_outside_the_unit_circle():
    """The time-reversed toy: the same orbit, multiplier exp(+2μT)."""
    mu = 0.05
    P = RelativePeriodicOrbitProblem(lambda x, m: -toy_velocity(x, m), 2, tolerance=1e-12, method="DOP853", fd_step=1e-6)
    x, T, phi = exact_orbit(mu)
    o = P.floquet(P.solve(P.pack(x, T * 1.02, -phi, -exact_drift(mu, x)), mu, tol=1e-10))
    assert o.period == pytest.approx(T, rel=1e-9) and o.rotation == pytest.approx(-phi, rel=1e-9)
    assert abs(o.multipliers[0]) == pytest.approx(math.exp(2 * mu * T), rel=1e-4)
    assert not o.stable


def test_trivial_multipliers_are_removed_and_the_flow_direction_has_multiplier_one():
    """The linearised period map R_{−φ}M of the toy: its five trivial directions (3 translations, the
    rotation, the flow) span an invariant subspace with eigenvalues 1, 1, 1, e^{±iφ}."""
    mu = 0.1
    P = _toy_problem()
    x, T, phi = exact_orbit(mu)
    o = P.solve(P.pack(x, T, phi, exact_drift(mu, x)), mu, tol=1e-10)
    end = P.flow(o.positions, T, mu)
    h = 1e-6
    M = np.column_stack([((P.flow(o.positions + h * e.reshape(2, 3), T, mu) - end) / h).reshape(-1) for e in np.eye(6)])
    L = np.kron(np.eye(2), rotation_z(-o.rotation)) @ M
    mu_all = np.sort_complex(np.linalg.eigvals(L))
    expected = np.sort_complex(np.array([1, 1, 1, np.exp(1j * phi), np.exp(-1j * phi), math.exp(-2 * mu * T)]))
    assert mu_all == pytest.approx(expected, abs=2e-4)


def test_helix_of_the_screw_motion_matches_the_stroboscopic_centroids():
    """g^k(0) for g(x) = R_φ x + Δ lies on a helix about the axis through p = (I − R_φ)⁻¹Δ_⊥
    of the radius and pitch of helix_geometry."""
    phi, d = 0.7, np.array([3.0, -1.0, -50.0])
    geo = helix_geometry(phi, d)
    R = rotation_z(phi)
    A = np.eye(2) - R[:2, :2]
    p = np.linalg.solve(A, d[:2])
    c = np.zeros(3)
    pts = []
    for _ in range(12):
        c = R @ c + d
        pts.append(c)
    pts = np.array(pts)
    assert np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1]) == pytest.approx(geo["radius"], rel=1e-12)
    ang = np.unwrap(np.arctan2(pts[:, 1] - p[1], pts[:, 0] - p[0]))
    assert np.diff(ang) == pytest.approx(phi, rel=1e-12)
    assert geo["pitch"] == pytest.approx(2 * math.pi * 50.0 / 0.7, rel=1e-12)  # Δz per turn
    assert math.tan(math.radians(geo["alpha_2piR"])) == pytest.approx(geo["pitch"] / (2 * math.pi * geo["radius"]))
    assert math.tan(math.radians(geo["alpha_R"])) == pytest.approx(geo["pitch"] / geo["radius"])
    assert math.isnan(helix_geometry(0.0, d)["pitch"])
