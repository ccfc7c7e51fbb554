"""The equation of motion as the integrators see it: Jacobian blocks, product paths,
frozen and rigid filaments wired from [[filament]] tables."""

from __future__ import annotations

import numpy as np
import pytest

import reference as ref
from openmm_sedim.engine.dynamics import bonded_hessian
from openmm_sedim.engine.rigid import pair_delta_v


def _bonded_forces(pos, beads, kb, kappa):
    return ref.bond_energy_forces(pos, beads, kb)[1] + ref.bending_energy_forces(pos, beads, kappa)[1]


def _fd_hessian(pos, beads, kb, kappa, eps=1e-6):
    """−∂F/∂r of the independent reference forces (bonds + bending), central differences."""
    n = pos.size
    K = np.empty((n, n))
    for j in range(n):
        p = pos.reshape(-1).copy()
        p[j] += eps
        fp = _bonded_forces(p.reshape(-1, 3), beads, kb, kappa)
        p[j] -= 2 * eps
        fm = _bonded_forces(p.reshape(-1, 3), beads, kb, kappa)
        K[:, j] = -(fp - fm).reshape(-1) / (2 * eps)
    return K


def test_bonded_hessian_equals_finite_differences(rng):
    """The analytic Jacobian the implicit integrator uses, against the reference forces."""
    N, kb, kappa = 9, 100.0, 1.0
    pos = np.cumsum(rng.normal(0.0, 0.6, size=(N, 3)), axis=0)
    pos.setflags(write=False)
    K = bonded_hessian(pos, N, kb, kappa)
    np.testing.assert_allclose(K, _fd_hessian(pos, N, kb, kappa), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(K, K.T, atol=1e-12)


def test_flexible_blocks_batched_equal_per_filament(simulation_factory, rng):
    sim = simulation_factory(model=dict(beads=11, filaments=3, field=500.0), initial=dict(separation=6.0))
    pos = sim.positions + rng.normal(0.0, 0.05, size=sim.positions.shape)
    H, K = sim.dynamics.flexible_blocks(pos)
    for k in range(3):
        np.testing.assert_allclose(H[k], sim.dynamics.filament_mobility(pos, k), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(K[k], sim.dynamics.stiffness(pos, k), rtol=1e-13, atol=1e-12)


@pytest.mark.filterwarnings("ignore:the paper.s Oseen mobility is not positive definite")
@pytest.mark.parametrize("kind", ["rpy", "oseen"])
@pytest.mark.parametrize("method", ["numba", "fmm"])
def test_velocity_paths_agree_with_dense(model_factory, kind, method, rng):
    """hydrodynamics.method = numba / fmm give the dense H·F through the whole Dynamics."""
    if method == "fmm":
        pytest.importorskip("fmm3dpy")
    from openmm_sedim.engine.simulation import SedimentationSimulation

    sections = dict(model=dict(beads=11, filaments=4, field=800.0), initial=dict(separation=5.0))
    pos = None
    out = {}
    for m in ("dense", method):
        sim = SedimentationSimulation(model_factory(hydrodynamics=dict(mobility=kind, method=m), **sections))
        if pos is None:
            pos = sim.positions + rng.normal(0.0, 0.1, size=sim.positions.shape)
        out[m] = sim.dynamics.velocity(pos)
    tol = 1e-12 if method == "numba" else 1e-5
    assert np.linalg.norm(out[method] - out["dense"]) <= tol * np.linalg.norm(out["dense"])


def test_frozen_pair_through_the_engine_equals_library(simulation_factory):
    """Two frozen χ₂,z = 1 shapes 3L apart from [[filament]] tables: the engine's COM
    velocities give the library's Δv (rigid.pair_delta_v) to round-off."""
    N, d, B = 31, 90.0, 195.0
    fil = [dict(shape="frozen", chi2z=1.0, center=[0.0, 0.0, d / 2]),
           dict(shape="frozen", chi2z=1.0, center=[0.0, 0.0, -d / 2])]
    sim = simulation_factory(model=dict(beads=N, field=B), filament=fil)
    v = sim.com_velocities()
    dv = v[1, 2] - v[0, 2]  # lower − upper: > 0 is attraction
    want = pair_delta_v(N, d, 1.0, B=B)
    assert want > 0
    assert abs(dv - want) < 1e-6 * abs(want) + 1e-15
    vb = sim.velocities().reshape(2, N, 3)
    for k in range(2):  # rigid motion: pure translation for this symmetric shape
        np.testing.assert_allclose(vb[k], np.broadcast_to(vb[k].mean(axis=0), (N, 3)), atol=1e-13)


def test_frozen_and_rigid_runs_keep_their_shape(simulation_factory):
    fil = [dict(shape="rigid", chi2z=2.0, center=[0.0, 0.0, 0.0]),
           dict(shape="frozen", chi2z=2.0, center=[0.0, 0.0, -45.0]),
           dict(shape="flexible", center=[0.0, 0.0, -90.0])]
    sim = simulation_factory(model=dict(beads=15, field=500.0), filament=fil, run=dict(time=50.0, report_interval=25.0))
    x0 = sim.positions.reshape(3, 15, 3).copy()
    sim.run_until(50.0)
    x1 = sim.positions.reshape(3, 15, 3)
    for k in (0, 1):  # internal distances unchanged (translation, tiny rotation)
        d0 = np.linalg.norm(x0[k][:, None] - x0[k][None], axis=-1)
        d1 = np.linalg.norm(x1[k][:, None] - x1[k][None], axis=-1)
        assert np.abs(d1 - d0).max() < 1e-6
    assert np.ptp(x1[2, :, 2]) > 0.1  # the flexible one bent


def _fd_hessian_cosine(pos, beads, kb, kappa, eps=1e-6):
    """−∂F/∂r of the reference bonds + cosine bending, central differences."""
    def forces(p):
        return ref.bond_energy_forces(p, beads, kb)[1] + ref.cosine_bending_energy_forces(p, beads, kappa)[1]

    n = pos.size
    K = np.empty((n, n))
    for j in range(n):
        p = pos.reshape(-1).copy()
        p[j] += eps
        fp = forces(p.reshape(-1, 3))
        p[j] -= 2 * eps
        fm = forces(p.reshape(-1, 3))
        K[:, j] = -(fp - fm).reshape(-1) / (2 * eps)
    return K


def test_bonded_hessian_cosine_equals_finite_differences(rng):
    """bending_form = "cosine": the position-dependent analytic Hessian, per filament of a batch."""
    N, kb, kappa = 8, 100.0, 1.7
    pos = np.concatenate([np.cumsum(rng.normal(0.0, 0.6, size=(N, 3)), axis=0) for _ in range(2)])
    pos.setflags(write=False)
    K = bonded_hessian(pos, N, kb, kappa, bending_form="cosine")
    assert K.shape == (2, 3 * N, 3 * N)
    for k in range(2):
        Kn = _fd_hessian_cosine(pos[k * N:(k + 1) * N], N, kb, kappa)
        np.testing.assert_allclose(K[k], Kn, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(K[k], K[k].T, atol=1e-12)
    assert np.abs(K[0] - bonded_hessian(pos[:N], N, kb, kappa)).max() > 1e-2  # differs from the harmonic one


def test_dynamics_uses_the_configured_bending_form(simulation_factory, rng):
    """The Jacobian blocks the integrators read follow model.bending_form."""
    sim = simulation_factory(model=dict(beads=9, filaments=2, bending_form="cosine"), initial=dict(separation=6.0))
    pos = sim.positions + rng.normal(0.0, 0.2, size=sim.positions.shape)
    _, K = sim.dynamics.flexible_blocks(pos)
    for k in range(2):
        want = bonded_hessian(pos[9 * k:9 * (k + 1)], 9, 100.0, 1.0, bending_form="cosine")
        np.testing.assert_allclose(K[k], want, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(sim.dynamics.stiffness(pos, k), want, rtol=1e-13, atol=1e-12)


@pytest.mark.filterwarnings("ignore:the paper.s Oseen mobility is not positive definite")
@pytest.mark.parametrize("kind", ["rpy", "oseen"])
@pytest.mark.parametrize("method", ["dense", "numba", "fmm"])
def test_radius_reaches_every_product_path(model_factory, kind, method, rng):
    """hydrodynamics.radius = 0.3: the Dynamics velocity (dense, numba and FMM products) and the
    batched self-mobility blocks the integrators use equal the loop reference with a = 0.3."""
    if method == "fmm":
        pytest.importorskip("fmm3dpy")
    from openmm_sedim.engine.simulation import SedimentationSimulation

    a, N = 0.3, 9
    sim = SedimentationSimulation(model_factory(model=dict(beads=N, filaments=3, field=800.0),
                                                hydrodynamics=dict(mobility=kind, method=method, radius=a),
                                                initial=dict(separation=3.0)))
    pos = sim.positions + rng.normal(0.0, 0.1, size=sim.positions.shape)
    want = ref.velocities(pos, N, sim.config.model, kind, a)
    tol = 1e-5 if method == "fmm" else 1e-12
    assert np.linalg.norm(sim.dynamics.velocity(pos) - want) <= tol * np.linalg.norm(want)
    H, _ = sim.dynamics.flexible_blocks(pos)
    for k in range(3):
        np.testing.assert_allclose(H[k], ref.mobility(pos[k * N:(k + 1) * N], kind, a), rtol=1e-12, atol=1e-14)


def test_cross_filament_gap_bounds_every_cross_pair(rng):
    """The bounding-box gap is a lower bound of every cross-filament bead distance, equals the gap of
    the boxes computed pair by pair here, and equals the bead distance for two parallel straight rods
    whose closest beads face each other; inf for one filament."""
    from openmm_sedim.model.kernels import cross_filament_gap

    N = 11
    gaps = []
    for _ in range(20):
        pos = rng.normal(scale=4.0, size=(3 * N, 3)) + np.repeat(rng.normal(scale=15.0, size=(3, 3)), N, axis=0)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        fi = np.repeat(np.arange(3), N)
        cross = d[fi[:, None] != fi[None]]
        gap = cross_filament_gap(pos, N)
        assert gap <= cross.min() + 1e-12
        boxes = [(pos[k * N:(k + 1) * N].min(axis=0), pos[k * N:(k + 1) * N].max(axis=0)) for k in range(3)]
        ref = min(np.linalg.norm([max(0.0, boxes[k][0][a] - boxes[j][1][a], boxes[j][0][a] - boxes[k][1][a])
                                  for a in range(3)]) for k in range(3) for j in range(3) if j != k)
        assert gap == pytest.approx(ref, rel=1e-14, abs=0.0)
        gaps.append(gap)
    assert sum(g > 0 for g in gaps) >= 5  # the cases test separated boxes, not only overlapping ones
    rods = np.concatenate([np.stack([np.arange(N, dtype=float), np.zeros(N), np.full(N, -7.5 * k)], 1) for k in range(2)])
    assert cross_filament_gap(rods, N) == 7.5
    assert cross_filament_gap(rods[:N], N) == np.inf


@pytest.mark.parametrize("layout,spacing", [("triangle", 8.0), ("stack", 20.0)])
def test_skipping_the_idle_yukawa_group_keeps_the_trajectory_bit_identical(layout, spacing):
    """Dynamics.forces leaves out the Yukawa group while every pair of filament bounding boxes is
    farther apart than the cutoff (8 b): the force is exactly zero there, so a run with the rule and one
    without it take the same steps to the same bits.  The runs pass through both cases (the filaments
    approach: the rule skips some evaluations and not others)."""
    from openmm_sedim import SedimentationSimulation, build_model, config_from_dict
    from openmm_sedim.experiments import regimes

    cfg = config_from_dict({"model": {"beads": 31, "field": 300.0, "yukawa_strength": 1.0},
                            "filament": regimes.layout_filaments(layout, spacing)})
    out = []
    for skip in (True, False):
        sim = SedimentationSimulation(build_model(cfg))
        if not skip:
            sim.dynamics.yukawa_cutoff = None
        sim.run_until(3000.0)
        out.append((sim.positions.copy(), sim.currentStep, sim.dynamics.n_yukawa_skipped, sim.dynamics.n_force_evals))
    (p1, s1, k1, n1), (p0, s0, k0, n0) = out
    assert np.array_equal(p1, p0) and s1 == s0
    assert k0 == 0 and 0 < k1 < n1, (k1, n1)


def test_state_forces_equal_openmm_getforces(simulation_factory, rng):
    """``state_forces`` reads the array behind ``State.getForces(asNumpy=True)``: the same values,
    bit for bit, as a new float64 array of shape (n, 3) that later states do not overwrite."""
    from openmm_sedim.engine.dynamics import state_forces

    sim = simulation_factory(model=dict(filaments=3, field=195.0))
    ctx = sim.dynamics.context
    pos = sim.positions + 0.1 * rng.standard_normal(sim.positions.shape)
    ctx.setPositions(pos)
    state = ctx.getState(getForces=True)
    F = state_forces(state)
    ref = np.array(state.getForces(asNumpy=True)._value, dtype=np.float64)
    assert F.dtype == np.float64 and F.shape == pos.shape and np.array_equal(F, ref) and np.abs(F).max() > 0
    ctx.setPositions(pos + 0.3)
    assert np.array_equal(state_forces(ctx.getState(getForces=True)), np.array(
        ctx.getState(getForces=True).getForces(asNumpy=True)._value)) and np.array_equal(F, ref)
