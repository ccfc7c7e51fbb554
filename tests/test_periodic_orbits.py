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


def toy_velocity(x, mu, quintic=False):
    """Bead velocities (2, 3): ȧ = μa − ωh − a(a² + h²), ḣ = ωa + μh − h(a² + h²) for a = |s_⊥| − ρ₀,
    h = s_z; the azimuth of s turns at Ω₀ + κa²; the centroid moves with (0, 0, −V₀) + β s_⊥.
    ``quintic``: the subcritical normal form ṙ = r(μ + r² − r⁴) instead (r² = a² + h²)."""
    s = x[1] - x[0]
    rho = math.hypot(s[0], s[1])
    er = np.array([s[0], s[1], 0.0]) / rho
    et = np.array([-er[1], er[0], 0.0])
    a, h = rho - RHO0, s[2]
    q = a * a + h * h
    g = (mu + q - q * q) if quintic else (mu - q)
    sd = (g * a - OMEGA * h) * er + rho * (OMEGA0 + KAPPA * a * a) * et
    sd[2] = OMEGA * a + g * h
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


def _quintic_problem():
    """The subcritical normal form ṙ = r(μ + r² − r⁴) as a periodic-orbit problem, and start(μ): its stable
    cycle r² = (1 + √(1 + 4μ))/2 at μ, converged."""
    P = RelativePeriodicOrbitProblem(lambda x, m: toy_velocity(x, m, quintic=True), 2, tolerance=1e-12,
                                     method="DOP853", fd_step=1e-6)

    def start(mu):
        r = math.sqrt((1 + math.sqrt(1 + 4 * mu)) / 2)
        s = np.array([RHO0 + r, 0.0, 0.0])
        x = np.array([-s / 2, s / 2])
        T = 2 * math.pi / OMEGA
        return P.solve(P.pack(x, T, OMEGA0 * T + KAPPA * r * r * T / 2, exact_drift(r * r, x)), mu, tol=1e-10)

    return P, start


def test_continuation_follows_a_fold_of_cycles_and_locates_it():
    """Subcritical normal form ṙ = r(μ + r² − r⁴): stable cycles r² = (1 + √(1 + 4μ))/2 meet the unstable
    ones at the fold μ = −1/4 (multiplier e^{T(μ + 3r² − 5r⁴)} = 1 there).  From two stable orbits the
    continuation passes the fold, locates it within 1e-6 and goes on along the unstable branch, every orbit
    with T = 2π and its multiplier exp(T(−4μ − 2r²)) within 1e-4."""
    from openmm_sedim.experiments.periodic_orbits import continue_orbits

    P, start = _quintic_problem()

    br = continue_orbits(P, start(-0.02), start(-0.04), B_max=-0.01, B_min=-1.0, B_scale=0.01, dB_max=0.03,
                         max_steps=80)
    assert br.end == "B = -0.01"
    (ev,) = br.events
    assert ev["kind"] == "fold" and ev["B"] == pytest.approx(-0.25, abs=1e-6)
    assert min(o.B for o in br.orbits) < -0.245 and br.orbits[-1].B == pytest.approx(-0.01, abs=1e-12)
    for o in br.orbits:
        s = o.positions[1] - o.positions[0]
        r2 = (math.hypot(s[0], s[1]) - RHO0) ** 2 + s[2] ** 2
        assert r2 ** 2 - r2 - o.B == pytest.approx(0.0, abs=1e-8)  # on a cycle: μ + r² − r⁴ = 0
        assert o.period == pytest.approx(2 * math.pi, rel=1e-8)
        assert o.multipliers[0].real == pytest.approx(math.exp(2 * math.pi * (-4 * o.B - 2 * r2)), rel=1e-4, abs=1e-6)
    assert br.orbits[0].stable and not br.orbits[-1].stable


def test_continuation_retries_a_location_whose_corrector_fails():
    """The fold of the quintic normal form, with the first corrector on the secant of the location made to
    fail (as past B = 4856 on the N = 31 Hopf family, where a step of 129 in B crossed |μ| = 1): the
    continuation drops that orbit, halves the step, locates the fold on the shorter secant within 1e-6 as
    without the failure, and says so in its log (it raised and lost the family before)."""
    import dataclasses

    from openmm_sedim.experiments.periodic_orbits import NOISE_FLOOR, continue_orbits

    P, start = _quintic_problem()

    first, second = start(-0.02), start(-0.04)
    solve_extended, failed, calls = P.solve_extended, [], []

    def failing_once(z0, ref, row, rhs, **kw):  # the location's correctors: no monotone rule, a row that is not e_B
        orbit, res = solve_extended(z0, ref, row, rhs, **kw)
        if "monotone" not in kw:
            calls.append(kw)
        if not failed and "monotone" not in kw and np.count_nonzero(row) > 1:
            failed.append(float(z0[-1]))
            res = dataclasses.replace(res, converged=False)
        return orbit, res

    P.solve_extended = failing_once
    lines: list = []
    br = continue_orbits(P, first, second, B_max=-0.01, B_min=-1.0, B_scale=0.01, dB_max=0.03, max_steps=80,
                         log=lines.append)
    assert len(failed) == 1
    assert sum("corrector failed while locating the change of stability" in line for line in lines) == 1
    # every corrector of the location and of the landing on B_max accepts a stall at the period map's noise, as
    # the continuation's do: without it, the N = 31 family's locations past B = 4955 failed at residuals of
    # 2.3e-8 and 2.6e-8 (> TOLERANCE = 1e-8, < NOISE_FLOOR) and halved the step again and again
    assert all(kw.get("floor") == NOISE_FLOOR for kw in calls) and len(calls) > 5
    assert br.end == "B = -0.01"
    (ev,) = br.events
    assert ev["kind"] == "fold" and ev["B"] == pytest.approx(-0.25, abs=1e-6)


def test_arclength_corrector_keeps_the_phase_conditions_of_the_reference_and_converges_quadratically():
    """A pseudo-arclength corrector from orbits at μ = 0.10, 0.12 (secant predictor 0.4 ahead): B is an
    unknown, and the time-phase direction v(x_ref; B) of the reference turns with B (ȧ = a(μ − μ_ref) on
    the reference).  The phase conditions are those of the reference at its own μ (so the converged orbit
    satisfies them exactly there), and Newton converges quadratically: ≤ 3 iterations to 1e-11.  (With the
    direction recomputed at every iterate's B, the condition was missing from the Jacobian: 5
    iterations here, and a stall of the N = 31 family past B = 3979.)"""
    P = _toy_problem()
    n = P.size

    def z(mu):
        x, T, phi = exact_orbit(mu)
        o = P.solve(P.pack(x, T, phi, exact_drift(mu, x)), mu, tol=1e-11)
        return np.concatenate([P.pack(o.positions, o.period, o.rotation, o.drift), [mu]])

    za, zb = z(0.10), z(0.12)
    t = (zb - za) / np.linalg.norm(zb - za)
    zp = zb + 0.4 * t
    o, res = P.solve_extended(zp, zb[:n], t, float(t @ zp), tol=1e-11, ref_B=0.12, monotone=True)
    assert res.converged and res.iterations <= 3 and o.B > 0.25
    u = P.pack(o.positions, o.period, o.rotation, o.drift)
    assert np.max(np.abs(P.residual(u, o.B, zb[:n], ref_B=0.12))) <= 1e-11
    s_ = o.positions[1] - o.positions[0]
    assert math.hypot(math.hypot(s_[0], s_[1]) - RHO0, s_[2]) == pytest.approx(math.sqrt(o.B), rel=1e-9)


def test_orbit_from_a_run_state_off_the_orbit():
    """A state off the toy's orbit (radius 0.5√μ): the run's signal s_z(t) settles to period 2π; the orbit
    found from the run's last state is the known one (T, φ, radius √μ)."""
    from openmm_sedim.experiments.periodic_orbits import orbit_from_run

    mu = 0.2
    P = _toy_problem()
    x, T, phi = exact_orbit(mu)
    s = np.array([RHO0 + 0.5 * math.sqrt(mu), 0.0, 0.0])
    o = orbit_from_run(P, np.array([-s / 2, s / 2]), mu, 20 * T, frames=2000,
                       signal=lambda path: path[:, 1, 2] - path[:, 0, 2])
    assert o.period == pytest.approx(T, rel=1e-9) and o.rotation == pytest.approx(phi, rel=1e-9)
    d = o.positions[1] - o.positions[0]
    assert math.hypot(math.hypot(d[0], d[1]) - RHO0, d[2]) == pytest.approx(math.sqrt(mu), rel=1e-8)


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
    from openmm_sedim.experiments.periodic_orbits import screw_axis

    assert screw_axis(phi, d) == pytest.approx(p, rel=1e-12)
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


# ----------------------------------------------------------------------------- symmetric orbits (toy)
# Four beads, equivariant under translations, rotations about z and S = the reflection y ↦ −y composed
# with the bead reversal 0 ↔ 3, 1 ↔ 2.  Body frame: the azimuth θ of s = r₃ − r₀; shape coordinates
# ρ = |s_⊥|, s_z and p = ξ₁ + ξ₂, q = ξ₂ − ξ₁ (ξ the body-frame positions about the centroid).  S flips
# s_z, p_x, q_y, q_z and reverses the rotation.  Dynamics: a Hopf oscillator in the odd pair (a, b) = (s_z, p_x)
# (radius √μ_H, period 2π), y = q_y with ẏ = (B − 2)y − y³, rotation rate θ̇ = κy, the rest relaxing
# (rate 1) to ρ₀, q_x = q₀, 0.  For B < 2 the orbit has y = 0 and Φ_π(x) = R_φ S x + Δ (the oscillator
# is at −(a, b) after half a period); its half-map multipliers are known: −e^{(B−2)π} (y, odd), e^{−2μ_Hπ}
# (the oscillator's radius), ±e^{−π} (the relaxing ones).  At B = 2 that −1 crossing is a pitchfork to
# orbits with y = ±√(B − 2) that rotate by φ = κ√(B − 2)·2π per period.
MU_H, Q0, BETA2 = 0.25, 1.0, 0.1


def _body(th):
    return rotation_z(th)


def toy4_shape(x):
    c = x.mean(axis=0)
    s = x[3] - x[0]
    th = math.atan2(s[1], s[0])
    xi = (x - c) @ _body(th)
    return th, c, math.hypot(s[0], s[1]), s[2], xi[1] + xi[2], xi[2] - xi[1]


def toy4_config(th, rho, sz, p, q):
    sb = np.array([rho, 0.0, sz])
    xi = np.array([(-p - sb) / 2, (p - q) / 2, (p + q) / 2, (-p + sb) / 2])
    return xi @ _body(th).T


def toy4_velocity(x, B):
    th, c, rho, sz, p, q = toy4_shape(x)
    a, b, y = sz, p[0], q[1]
    r2 = a * a + b * b
    da, db = MU_H * a - OMEGA * b - a * r2, OMEGA * a + MU_H * b - b * r2
    dp = np.array([db, -p[1], -p[2]])
    dq = np.array([-(q[0] - Q0), (B - 2.0) * y - y ** 3, -q[2]])
    ds = np.array([-(rho - RHO0), 0.0, da])
    dxi = np.array([(-dp - ds) / 2, (dp - dq) / 2, (dp + dq) / 2, (-dp + ds) / 2])
    R = _body(th)
    rel = x - c
    zx = np.stack([-rel[:, 1], rel[:, 0], np.zeros(4)], axis=1)
    return R @ np.array([BETA * b, BETA2, -V0]) + KAPPA * y * zx + dxi @ R.T


def _toy4_problems():
    from openmm_sedim.experiments.periodic_orbits import filament_symmetries

    kw = dict(tolerance=1e-12, method="DOP853", fd_step=1e-6)
    return (RelativePeriodicOrbitProblem(toy4_velocity, 4, symmetry=filament_symmetries(4)["mirror+reversal"], **kw),
            RelativePeriodicOrbitProblem(toy4_velocity, 4, **kw))


def _toy4_symmetric_orbit(Ps, B):
    from openmm_sedim.experiments.periodic_orbits import RelativePeriodicOrbit, mirror_guess

    x0 = toy4_config(0.4, RHO0 + 0.05, 0.45, np.array([0.05, 0.02, -0.03]), np.array([Q0 - 0.03, 0.02, 0.01]))
    u, defect = mirror_guess(Ps, RelativePeriodicOrbit(B, x0, 2.04 * math.pi, 0.0, np.array([0.0, 0.0, -2 * math.pi]),
                                                       math.nan, 0))
    assert 1e-3 < defect < 0.2  # the guess is off the orbit: not symmetric yet
    return Ps.solve(u, B, tol=1e-10)


def test_toy4_is_equivariant_under_the_reflection_with_reversal():
    from openmm_sedim.experiments.periodic_orbits import filament_symmetries

    M, perm = filament_symmetries(4)["mirror+reversal"]
    x = np.random.default_rng(1).standard_normal((4, 3))
    assert toy4_velocity(x[perm] @ M.T, 1.7) == pytest.approx(toy4_velocity(x, 1.7)[perm] @ M.T, abs=1e-14)
    R = rotation_z(0.3)
    assert toy4_velocity(x @ R.T, 1.7) == pytest.approx(toy4_velocity(x, 1.7) @ R.T, abs=1e-14)


def test_symmetric_shooting_gives_a_non_rotating_orbit_and_the_half_map_multipliers():
    """B = 1.6: half period π, the whole orbit solves the plain shooting with φ = 0, the half-map multipliers
    are the known ones (the odd one negative), and their squares are the plain shooting's multipliers."""
    Ps, P = _toy4_problems()
    B = 1.6
    h = Ps.floquet(_toy4_symmetric_orbit(Ps, B), k=4)
    assert h.period == pytest.approx(math.pi, rel=1e-9) and h.residual <= 1e-10
    lam = h.multipliers
    assert lam[0].real == pytest.approx(-math.exp((B - 2) * math.pi), rel=1e-6) and abs(lam[0].imag) < 1e-8
    assert lam[1].real == pytest.approx(math.exp(-2 * MU_H * math.pi), rel=1e-5)
    assert np.abs(lam[2:]) == pytest.approx(math.exp(-math.pi), rel=1e-4)
    f = Ps.full_orbit(h)
    assert f.period == pytest.approx(2 * math.pi, rel=1e-9) and f.rotation == 0.0
    u = P.pack(f.positions, f.period, 0.0, f.drift)
    assert np.max(np.abs(P.residual(u, B, u))) <= 1e-9  # the plain period map closes with no rotation
    plain = P.floquet(P.solve(u, B, tol=1e-10), k=2)
    assert abs(plain.rotation) < 1e-9
    assert plain.multipliers.real == pytest.approx(f.multipliers[:2].real, rel=1e-4)


def test_orbit_pitchfork_is_located_where_the_odd_multiplier_crosses_minus_one():
    """locate_orbit_pitchfork from one orbit at B = 1.6 finds B = 2 within its tolerance 1e-6 (relative); just
    above, the plain shooting gives the rotating orbit y = √(B − 2): φ = κ√(B − 2)·2π."""
    from openmm_sedim.experiments.periodic_orbits import critical_reflected_multiplier, guess_from_state, locate_orbit_pitchfork

    Ps, P = _toy4_problems()
    pf = locate_orbit_pitchfork(Ps, [_toy4_symmetric_orbit(Ps, 1.6)], guess=1.6, step=1.2, rtol=1e-6, tol=1e-10,
                                fd_step=Ps.fd_step)  # 1e-6: the toy's integration error is 1e-12
    assert abs(pf.B - 2.0) <= 1e-6 * 2.0
    assert pf.root.bracket[0] <= 2.0 <= pf.root.bracket[1] or abs(pf.B - 2.0) <= 1e-6
    assert critical_reflected_multiplier(pf.orbit) == pytest.approx(-1.0, abs=1e-5)
    B = 2.2
    x0 = toy4_config(0.4, RHO0, 0.45, np.zeros(3), np.array([Q0, 0.4, 0.0]))
    o = P.solve(guess_from_state(P, x0, B, 2.04 * math.pi), B, tol=1e-10)
    assert o.rotation == pytest.approx(KAPPA * math.sqrt(B - 2) * 2 * math.pi, rel=1e-8)


def test_symmetry_argument_is_checked():
    with pytest.raises(ValueError, match="orthogonal"):
        RelativePeriodicOrbitProblem(toy4_velocity, 4, symmetry=(np.diag([1.0, 2.0, 1.0]), None))
    with pytest.raises(ValueError, match="permutation"):
        RelativePeriodicOrbitProblem(toy4_velocity, 4, symmetry=(np.diag([1.0, -1.0, 1.0]), [0, 0, 1, 2]))


# ----------------------------------------------------------------------------- N = 31 (validate)
HOPF_B, HOPF_FREQUENCY = 3917.335072, 1.7324e-3  # the drifting branch's Hopf point (README, Bifurcation analysis)


class _Yaw:
    """Time-triggered reporter: best-fit rotation about z of the shape relative to the first frame."""

    def __init__(self, interval):
        self.time_interval = interval
        self.t, self.yaw, self.first = [], [], None

    def report(self, simulation, state):
        x = simulation.positions - simulation.positions.mean(axis=0)
        if self.first is None:
            self.first = x
        a = self.first
        self.t.append(simulation.time)
        self.yaw.append(math.atan2(float(np.sum(a[:, 0] * x[:, 1] - a[:, 1] * x[:, 0])),
                                   float(np.sum(a[:, 0] * x[:, 0] + a[:, 1] * x[:, 1]))))


def _run(B, T, positions, interval=None, **integrator):
    """Deterministic package run (Rosenbrock-W) from ``positions`` for time T; returns (sim, yaw reporter)."""
    from openmm_sedim.config.params import config_from_dict
    from openmm_sedim.engine.simulation import SedimentationSimulation
    from openmm_sedim.model.build import build_model

    cfg = config_from_dict({"model": {"beads": 31, "field": B}, "integrator": integrator,
                            "run": {"time": T, "report_interval": T}})
    sim = SedimentationSimulation(build_model(cfg))
    state = sim.capture_state()
    state["positions"] = np.array(positions, dtype=np.float64)
    sim.restore_state(state)
    rec = _Yaw(interval or T)
    sim.reporters.append(rec)
    sim.report_now()
    sim.run(T)
    return sim, rec


def _upcrossing_periods(t, y):
    t, y = np.asarray(t), np.asarray(y) - np.mean(y)
    i = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    return np.diff(tc)


@pytest.fixture(scope="module")
def drifting_branch():
    """The relative-equilibrium problem and the drifting branch up to B = 3950 (with its Hopf point)."""
    from openmm_sedim.experiments.bifurcation import compute_diagram

    d = compute_diagram(31, "rpy", B_max=3950.0)
    br = next(b for b in d.branches if b.name == "drifting")
    hopf = next(b for b in br.bifurcations if b.kind == "hopf")
    from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem

    return RelativeEquilibriumProblem(31), br, hopf


@pytest.mark.validate
def test_a_run_near_the_drifting_branch_above_the_hopf_point_settles_on_the_cycle_of_hopf_period(drifting_branch):
    """B = 3925 (0.2 % above the Hopf point): a run (ROS34PW2, tolerance 1e-8) from the drifting RE kicked
    by 4 b along the critical mode settles on a cycle — the yaw oscillation's amplitude and period change by
    < 0.5 % and < 0.1 % over the last period — whose period is 2π/1.7324e-3 = 3627 within 2 % (measured
    3574.6: the period falls by ≈ 6.6 per unit of B above onset) and equals the period of the orbit that
    shooting converges to from the run's last state within 0.05 %.  (At the default tolerance 1e-4 the
    slow oscillation is damped and its period is 5 % off: the integrator's error is not small against
    a growth rate of 1e-4.)"""
    from openmm_sedim.experiments import periodic_orbits as po

    P, br, hopf = drifting_branch
    assert hopf.B == pytest.approx(HOPF_B, abs=1e-4) and hopf.frequency == pytest.approx(HOPF_FREQUENCY, rel=1e-4)
    B, T_h = 3925.0, 2 * math.pi / HOPF_FREQUENCY
    re = P.solve(hopf.point.u, B)
    lam, psi = P.spectrum(P.pack(re.positions, re.V, re.omega), B)
    q = np.real(psi[:, 0] * np.exp(-1j * np.angle(psi[np.argmax(np.abs(psi[:, 0])), 0])))
    q /= np.max(np.abs(q))
    sim, rec = _run(B, 8 * T_h, re.positions + 4.0 * q.reshape(-1, 3), interval=10.0, tolerance=1e-8,
                    method="rosenbrock", scheme="ros34pw2")
    t, yaw = np.array(rec.t), np.unwrap(rec.yaw)
    periods = _upcrossing_periods(t, yaw)
    amp = [np.ptp(yaw[(t > k * T_h) & (t <= (k + 1) * T_h)]) for k in (6, 7)]
    assert amp[1] == pytest.approx(amp[0], rel=5e-3) and amp[1] > 0.05
    assert periods[-1] == pytest.approx(periods[-2], rel=1e-3)
    assert periods[-1] == pytest.approx(T_h, rel=0.02)
    OP, _ = po.filament_orbit_problem(31)
    orbit = OP.solve(po.guess_from_state(OP, sim.positions, B, float(periods[-1])), B)
    assert orbit.period == pytest.approx(periods[-1], rel=5e-4)


@pytest.mark.validate
def test_a_converged_orbit_returns_to_itself_under_time_stepping(drifting_branch):
    """B = 3950: shooting from the state of a run (ROS34PW2, tolerance 1e-8, 3 periods from the kicked RE) converges (residual
    ≤ 1e-8 b) to a stable orbit (|μ|max < 0.05, measured 0.0137) without net rotation; a package
    Rosenbrock run (ROS34PW2, tolerance 1e-9) over one period T maps its shape to R_φ x + Δ: the centred
    shape within 1e-6 b, the centroid within 3e-5 b (the run's own error: the drift per period is
    1976 b), and the run it was started from had settled on it (its own period map residual ≤ 1e-3 b)."""
    from openmm_sedim.experiments import periodic_orbits as po

    P, br, hopf = drifting_branch
    p = br.points[-1]
    assert p.B == 3950.0
    r, V, w = P.unpack(p.u)
    lam, psi = P.spectrum(p.u, 3950.0)
    q = np.real(psi[:, 0])
    q /= np.max(np.abs(q))
    sim, rec = _run(3950.0, 3 * 3500.0, r + q.reshape(-1, 3), interval=10.0, tolerance=1e-8, method="rosenbrock",
                    scheme="ros34pw2")
    t, yaw = np.array(rec.t), np.unwrap(rec.yaw)
    T0 = float(np.mean(_upcrossing_periods(t[t > 3500.0], yaw[t > 3500.0])))
    OP, _ = po.filament_orbit_problem(31)
    x_run = sim.positions - sim.positions.mean(axis=0)
    u0 = po.guess_from_state(OP, x_run, 3950.0, T0)
    orbit = OP.floquet(OP.solve(u0, 3950.0), k=4)
    assert orbit.residual <= 1e-8
    assert orbit.period == pytest.approx(T0, rel=0.01)
    assert abs(orbit.rotation) < 1e-6 and orbit.stable and orbit.max_multiplier < 0.05
    u1 = po.guess_from_state(OP, x_run, 3950.0, orbit.period)  # the run's state: best-fit φ, Δ over one period
    assert np.max(np.abs(OP.residual(u1, 3950.0, u1)[:93])) <= 1e-3
    sim2, _ = _run(3950.0, orbit.period, orbit.positions, tolerance=1e-9, method="rosenbrock", scheme="ros34pw2")
    expected = orbit.positions @ po.rotation_z(orbit.rotation).T + orbit.drift
    got = sim2.positions
    assert np.max(np.abs((got - got.mean(axis=0)) - (expected - expected.mean(axis=0)))) < 1e-6
    assert np.max(np.abs(got.mean(axis=0) - expected.mean(axis=0))) < 3e-5  # |Δ| = 1976 b: 1.5e-8 relative


@pytest.mark.validate
def test_cli_bifurcation_with_orbits_writes_the_orbit_family(tmp_path):
    """``--orbits 3918`` (diagram to 4000): the family born at the Hopf point (3917.335), its first orbits of
    period 2π/1.7324e-3 within 0.5 %, stable (the radial multiplier → 1 at onset), no rotation, the last
    one at B = 3918 exactly; orbits.csv columns and the JSON keys."""
    import csv
    import json

    from openmm_sedim.app.cli import main
    from openmm_sedim.experiments.periodic_orbits import ORBIT_COLUMNS

    out = tmp_path / "bif"
    assert main(["bifurcation", "--out", str(out), "--B-max", "4000", "--orbits", "3918"]) == 0
    rows = list(csv.DictReader(ln for ln in open(out / "orbits.csv") if not ln.startswith("#")))
    assert tuple(rows[0].keys()) == ORBIT_COLUMNS and len(rows) >= 3
    assert float(rows[-1]["B"]) == pytest.approx(3918.0, abs=1e-9)
    for r in rows:
        assert float(r["period"]) == pytest.approx(2 * math.pi / HOPF_FREQUENCY, rel=5e-3)
        assert r["stable"] == "1" and 0.5 < float(r["max_multiplier"]) < 1.0
        assert abs(float(r["rotation"])) < 1e-8 and r["pitch"] == "nan"
    assert float(rows[0]["max_multiplier"]) > 0.99  # next to the Hopf point
    doc = json.load(open(out / "bifurcations.json"))
    (fam,) = doc["orbit_branches"]
    assert fam["born_at_hopf"] == pytest.approx(HOPF_B, abs=1e-4) and fam["parent"] == "drifting"
    assert doc["orbit_bifurcations"] == []


def test_arnoldi_finds_the_leading_multipliers_of_a_fast_decaying_non_normal_map():
    """The Floquet eigen-solver on a known 88 × 88 map S diag(μ) S⁻¹ (non-normal S) with the spectrum of a
    dissipative orbit: 1.2, 0.5 ± 0.3i, 0.05, then 1e-3 … 1e-12, plus difference-quotient-like noise 1e-7."""
    from openmm_sedim.experiments.periodic_orbits import _arnoldi_leading

    rng = np.random.default_rng(5)
    lead = np.array([1.2, 0.5 + 0.3j, 0.5 - 0.3j, 0.05])
    tail = np.logspace(-3, -12, 84)
    D = np.zeros((88, 88))
    D[0, 0], D[3, 3] = 1.2, 0.05
    D[1:3, 1:3] = [[0.5, 0.3], [-0.3, 0.5]]
    D[4:, 4:] = np.diag(tail)
    S = np.eye(88) + 0.3 * rng.standard_normal((88, 88))
    A = S @ D @ np.linalg.inv(S)
    calls = []

    def apply(v):
        calls.append(1)
        return A @ v + 1e-7 * rng.standard_normal(88)

    mu = _arnoldi_leading(apply, rng.standard_normal(88), 4, 24, 1e-6)
    assert np.sort_complex(mu[:4]) == pytest.approx(np.sort_complex(lead), abs=1e-5)
    assert len(calls) <= 12


@pytest.mark.parametrize("args", [["--orbits", "5"], ["--B-max", "4000", "--orbits", "5000"]])
def test_cli_bifurcation_refuses_an_orbit_range_outside_the_diagram(tmp_path, capsys, args):
    from openmm_sedim.app.cli import main

    out = tmp_path / "bif"
    assert main(["bifurcation", "--out", str(out)] + args) == 2
    assert "--orbits" in capsys.readouterr().err
    assert not out.exists()
