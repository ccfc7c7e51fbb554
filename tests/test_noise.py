"""Noise: seeding, fluctuation–dissipation statistics, the free-diffusion limit.

Statistical tests use fixed seeds (so they are deterministic) and state their
tolerance in standard errors (SE) of the estimated quantity.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import reference as ref
from openmm_sedim.errors import BlowUpError
from openmm_sedim.engine.integrators import ExplicitEuler
from openmm_sedim.engine.noise import Noise

N_SE = 4.0  # every statistical tolerance below is 4 standard errors


class StubDynamics:
    """What Noise reads from a Dynamics: ``mobility`` and ``mobility_matrix(pos)``.

    ``blocks=True`` makes the beads hydrodynamically independent: the mobility is
    the block diagonal of single-bead tensors (each I/γ₀), i.e. many free beads.
    """

    def __init__(self, kind, blocks=False):
        self.mobility = kind
        self.blocks = blocks

    def mobility_matrix(self, pos):
        if self.blocks:
            return np.kron(np.eye(len(pos)), ref.mobility(pos[:1], self.mobility))
        return ref.mobility(pos, self.mobility)

    def apply_mobility(self, pos, F):  # the matrix-free product the Lanczos path uses
        return (self.mobility_matrix(pos) @ np.asarray(F).reshape(-1)).reshape(np.shape(F))


def _cov_se(C, M):
    """SE of the entries of a sample covariance of M Gaussian samples."""
    d = np.diag(C)
    return np.sqrt((np.outer(d, d) + C**2) / M)


# ----------------------------------------------------------------------------- seeding
def _trajectory(simulation_factory, seed, integ, noise, steps=40, method="rosenbrock"):
    sim = simulation_factory(integrator_obj=integ, model=dict(beads=7, filaments=2, field=500.0),
                             initial=dict(separation=5.0), noise=dict(seed=seed, **noise),
                             integrator=dict(method=method, dt=0.01))
    out = []
    for _ in range(steps // 10):
        sim.step(10)
        out.append(sim.positions.copy())
    return np.array(out)


_WEAK, _THERMAL, _BOTH = dict(amplitude=1e-3), dict(kT=0.005), dict(amplitude=1e-3, kT=0.005)


# thermal noise is refused with the adaptive integrator (test_rosenbrock_refuses_thermal)
@pytest.mark.parametrize("method,noise", [
    ("euler", _WEAK), ("euler", _THERMAL), ("euler", _BOTH),
    ("rosenbrock", _WEAK),
    ("theta", _WEAK), ("theta", _THERMAL), ("theta", _BOTH),
], ids=["euler-weak", "euler-thermal", "euler-both", "rosenbrock-weak", "theta-weak", "theta-thermal", "theta-both"])
def test_seeded_noise_reproducible(simulation_factory, noise, method):
    mk = (lambda: ExplicitEuler(0.002)) if method == "euler" else (lambda: None)
    a = _trajectory(simulation_factory, 7, mk(), noise, method=method)
    b = _trajectory(simulation_factory, 7, mk(), noise, method=method)
    c = _trajectory(simulation_factory, 8, mk(), noise, method=method)
    np.testing.assert_array_equal(a, b)  # bitwise: same seed, same trajectory
    assert np.max(np.abs(a - c)) > 1e-4  # a different seed differs by the noise scale


def test_noise_state_round_trip():
    n = Noise(amplitude=0.1, seed=3)
    dyn, pos = StubDynamics("free"), np.zeros((5, 3))
    n.increment(dyn, pos, 0.1, 0.0)
    state = n.get_state()
    a = n.increment(dyn, pos, 0.1, 0.0)
    n.set_state(state)
    np.testing.assert_array_equal(n.increment(dyn, pos, 0.1, 0.0), a)


def test_inactive_and_masked():
    pos = np.zeros((6, 3))
    assert not Noise().active
    np.testing.assert_array_equal(Noise().increment(StubDynamics("free"), pos, 1.0, 0.0), 0.0)
    mask = np.array([True, True, True, False, False, False])
    dx = Noise(amplitude=1.0, kT=1.0, seed=2, flexible_mask=mask).increment(StubDynamics("free"), pos, 1.0, 0.0)
    assert np.all(dx[3:] == 0.0) and np.all(dx[:3] != 0.0)


def test_thermal_noise_refuses_indefinite_oseen():
    pos = np.zeros((9, 3))
    pos[:, 0] = np.arange(9)  # straight chain of 9: Oseen indefinite
    with pytest.raises(BlowUpError) as e:
        Noise(kT=1.0).increment(StubDynamics("oseen"), pos, 0.01, 0.0)
    assert e.value.cause == "mobility_indefinite"


# ----------------------------------------------------------------------------- statistics
@pytest.mark.parametrize("kind,D,kT,sqrt_method", [
    ("free", 0.3, 0.0, "auto"), ("free", 0.0, 0.7, "auto"), ("rpy", 0.0, 0.7, "cholesky"),
    ("rpy", 0.2, 0.5, "cholesky"), ("rpy", 0.0, 0.7, "lanczos"), ("rpy", 0.2, 0.5, "lanczos")])
def test_increment_covariance_is_2dt_D_plus_kT_H(kind, D, kT, sqrt_method):
    """One increment of a close RPY pair (r = 1.3 b, overlapping hydrodynamically)
    has covariance 2Δt (D·I + kT·H): fluctuation–dissipation with correlations —
    with the dense Cholesky factor and with the matrix-free Lanczos square root."""
    rng = np.random.default_rng(0)
    e = rng.standard_normal(3)
    pos = np.array([[0.0, 0, 0], 1.3 * e / np.linalg.norm(e)])
    dyn, dt, M = StubDynamics(kind), 0.01, 8000
    noise = Noise(amplitude=D, kT=kT, seed=11, sqrt_method=sqrt_method)
    X = np.array([noise.increment(dyn, pos, dt, 0.0).ravel() for _ in range(M)])
    C = X.T @ X / M  # mean is zero by construction
    expect = 2 * dt * (D * np.eye(6) + kT * ref.mobility(pos, kind))
    z = np.abs(C - expect) / _cov_se(expect, M)
    assert np.max(z) < N_SE, np.max(z)
    assert np.max(np.abs(X.mean(axis=0)) / np.sqrt(np.diag(expect) / M)) < N_SE


@pytest.mark.parametrize("kind", ["free", "rpy"])
def test_free_bead_msd(kind):
    """⟨Δr²⟩ = 6 k_BT t/γ₀ for M = 300 hydrodynamically independent beads after
    K = 40 steps; also at t/2.  SE of the mean of |Δr|² is √(2/(3M)) × 6kTt."""
    M, K, dt, kT = 300, 40, 0.02, 1.3
    noise = Noise(kT=kT, seed=5)
    dyn = StubDynamics(kind, blocks=True)
    x = np.zeros((M, 3))
    msd = {}
    for k in range(1, K + 1):
        x = x + noise.increment(dyn, x, dt, k * dt)
        if k in (K // 2, K):
            msd[k * dt] = float(np.mean(np.sum(x**2, axis=1)))
    for t, val in msd.items():
        expect = 6 * kT * t / ref.GAMMA0
        assert abs(val - expect) < N_SE * math.sqrt(2 / (3 * M)) * expect, (t, val, expect)


def _com_msd(simulation_factory, integ, n_fil, beads, kT, t_end):
    sim = simulation_factory(
        integrator_obj=integ,
        model=dict(beads=beads, filaments=n_fil, field=0.0, yukawa_strength=0.0),
        hydrodynamics=dict(mobility="free"), initial=dict(separation=50.0),
        noise=dict(kT=kT, seed=3), run=dict(time=t_end, report_interval=t_end),
        integrator=dict(method="euler", dt=0.002))
    c0 = sim.com_positions().copy()
    sim.run_until(t_end)
    sim.check_state()
    return float(np.mean(np.sum((sim.com_positions() - c0) ** 2, axis=1)))


def test_filament_com_diffusion_through_driver(simulation_factory):
    """Through the whole driver (explicit Euler, dt = 0.002): free-draining 3-bead
    filaments (bonds, bending on) far apart, thermal noise kT = 0.1: the internal
    forces cancel in the centre of mass, which diffuses with D = kT/(Nγ₀):
    ⟨ΔR²⟩ = 6 kT t/(N γ₀).  300 filaments, t = 0.5; tolerance 4 SE =
    4·√(2/(3·300)) ≈ 19 %.  (Rosenbrock refuses thermal noise: see test_rosenbrock_refuses_thermal.)"""
    M, N, kT, t = 300, 3, 0.1, 0.5
    val = _com_msd(simulation_factory, ExplicitEuler(0.002), M, N, kT, t)
    expect = 6 * kT * t / (N * ref.GAMMA0)
    assert abs(val - expect) < N_SE * math.sqrt(2 / (3 * M)) * expect, (val, expect)


@pytest.mark.validate
def test_filament_com_diffusion_high_statistics(simulation_factory):
    """As above (explicit Euler) with 3000 filaments and t = 2: tolerance 4 SE ≈ 6 %."""
    M, N, kT, t = 3000, 3, 0.1, 2.0
    val = _com_msd(simulation_factory, ExplicitEuler(0.002), M, N, kT, t)
    expect = 6 * kT * t / (N * ref.GAMMA0)
    assert abs(val - expect) < N_SE * math.sqrt(2 / (3 * M)) * expect, (val, expect)


def test_rosenbrock_refuses_thermal():
    """The adaptive step would grow past the bond relaxation time; with noise added after
    the step that inflated ⟨δl²⟩ ≈ 8× (RPY) or blew up (free).  Refused at config time."""
    from openmm_sedim.errors import ConfigError
    from openmm_sedim.config.params import config_from_dict

    with pytest.raises(ConfigError) as e:
        config_from_dict({"noise": {"kT": 0.01}, "integrator": {"method": "rosenbrock"}})
    assert e.value.key == "integrator.method" and "theta" in str(e.value)


@pytest.mark.parametrize("mobility,integ", [("free", "euler"), ("free", "theta"), ("rpy", "theta")])
def test_bond_equipartition(simulation_factory, mobility, integ):
    """Thermal equilibrium of the bonds: var(l − b) = k_BT/k_b (bending 0, B = 0).

    Bond vectors of a free chain are independent at equal times; samples are taken
    every 0.25 ≥ 2.5 slowest bond relaxation times (1/λ_min ≈ 0.1 for N = 10), from
    t = 0.5 to 3, so the 270 bonds × 11 times are close to independent and
    SE = √(2/n) ≈ 2.6 %; tolerance 4 SE.  (Sampling every 0.05 from a 0.6-long run,
    as first written, left correlated samples: two seeds of explicit Euler gave
    1.05 and 1.12.)  Explicit Euler at dt = 2e-4 inflates the variance by
    ≈ 1/(1 − λ̄dt/2) ≈ 2 % (λ̄ = 2k_b).  The θ = ½ integrator runs at dt = 0.02 =
    4/λ̄ (explicit Euler would be unstable there) and must show no bias."""
    kT, kb, N, M, T = 0.01, 100.0, 10, 30, 3.0
    sim = simulation_factory(
        integrator_obj=ExplicitEuler(2e-4) if integ == "euler" else None,
        model=dict(beads=N, filaments=M, field=0.0, bending=0.0, bond_stiffness=kb, yukawa_strength=0.0),
        hydrodynamics=dict(mobility=mobility), initial=dict(separation=50.0),
        noise=dict(kT=kT, seed=2), run=dict(time=T, report_interval=T),
        integrator=dict(method="theta" if integ == "theta" else "euler", dt=0.02 if integ == "theta" else 2e-4))
    samples = []
    for t in np.arange(0.5, T + 1e-9, 0.25):
        sim.run_until(t)
        x = sim.positions.reshape(M, N, 3)
        samples.append(np.linalg.norm(np.diff(x, axis=1), axis=2).ravel() - 1.0)
    s = np.concatenate(samples)
    ratio = float(np.var(s)) / (kT / kb)
    bias = 1.0 / (1.0 - 2 * kb * 2e-4 / 2) if integ == "euler" else 1.0
    assert abs(ratio - bias) < N_SE * math.sqrt(2 / len(s)), ratio
