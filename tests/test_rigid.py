"""Frozen and constrained-rigid kinematics, against direct independent solves and exact symmetries."""

import numpy as np
import pytest

from openmm_sedim.theory.continuum import fit_power_law
from helpers import kernel_error, readonly
from openmm_sedim.model.kernels import bending_forces, field_forces
from openmm_sedim.hydro.tensors import mobility_matrix
from openmm_sedim.engine.rigid import constrained_rigid_velocities, frozen_velocities, pair_delta_v, rigid_body_fit
from openmm_sedim.model.shapes import imposed_shape, stacked_pair

N = 31
L = 30.0


def _rigid_operator_by_hand(pos):
    """K (3m, 6) built column by column: unit translations, then unit rotations about the centroid."""
    rho = pos - pos.mean(axis=0)
    cols = []
    for e in np.eye(3):
        cols.append(np.tile(e, len(pos)))
    for e in np.eye(3):
        cols.append(np.cross(e, rho).reshape(-1))
    return np.column_stack(cols)


# --------------------------------------------------------------------------- fit
def test_fit_recovers_an_exact_rigid_motion():
    rng = np.random.default_rng(1)
    pos = rng.normal(size=(12, 3))
    U, Om = rng.normal(size=3), rng.normal(size=3)
    vel = U + np.cross(Om, pos - pos.mean(axis=0))
    U_fit, Om_fit, v_fit = rigid_body_fit(readonly(pos), readonly(vel))
    np.testing.assert_allclose(U_fit, U, atol=1e-13)
    np.testing.assert_allclose(Om_fit, Om, atol=1e-12)
    np.testing.assert_allclose(v_fit, vel, atol=1e-12)


def test_fit_residual_is_orthogonal_to_rigid_motions():
    rng = np.random.default_rng(2)
    pos, vel = rng.normal(size=(9, 3)), rng.normal(size=(9, 3))
    w = rng.uniform(0.5, 2.0, size=9)
    _, _, v_fit = rigid_body_fit(pos, vel, weights=w)
    # weighted normal equations: Kᵀ W (v − v_fit) = 0, K about the weighted centroid
    c = w @ pos / w.sum()
    rho = pos - c
    res = w[:, None] * (vel - v_fit)
    np.testing.assert_allclose(res.sum(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(rho, res).sum(axis=0), 0.0, atol=1e-12)


def test_fit_straight_rod_has_no_spin_about_its_axis():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    pos = np.outer(np.arange(N) - 15.0, axis)
    Om = np.array([0.3, -0.2, 0.7])
    Om_perp = Om - (Om @ axis) * axis
    vel = np.cross(Om, pos)  # spin about the axis moves no bead
    _, Om_fit, v_fit = rigid_body_fit(pos, vel)
    np.testing.assert_allclose(Om_fit, Om_perp, atol=1e-13)
    np.testing.assert_allclose(v_fit, vel, atol=1e-12)


# --------------------------------------------------------------------------- frozen
def test_frozen_identical_shapes_under_field_alone_have_equal_velocity():
    pos = stacked_pair(N, 2 * L, chi2z=2.0, chi4z=0.7, rotation_deg=30.0)
    F = field_forces(2 * N, 195.0, 1.0 / (N * L * L))
    vel = frozen_velocities(pos, F, mobility_matrix(pos, "rpy"), [np.arange(N), np.arange(N, 2 * N)])
    v_settle = abs(vel[:, 2].mean())
    assert v_settle > 1e-3
    assert abs(vel[:N, 2].mean() - vel[N:, 2].mean()) < 1e-14 * v_settle


def test_frozen_stacked_straight_rods_have_no_relative_velocity():
    for mobility in ("rpy", "oseen"):
        assert abs(pair_delta_v(N, 2 * L, 0.0, mobility=mobility)) < 1e-16


def test_frozen_delta_v_is_quadratic_in_chi2z():
    # B = 0: only the bending force of the shape acts, so round-off stays far below Δv.
    dv1 = pair_delta_v(N, 3 * L, 1e-3, B=0.0)
    dv2 = pair_delta_v(N, 3 * L, 2e-3, B=0.0)
    assert dv1 > 0.0  # attraction: the upper filament is faster
    assert dv2 / dv1 == pytest.approx(4.0, rel=1e-4)
    # and still quadratic (to 1e-3) at the paper's largest amplitudes
    assert pair_delta_v(N, 3 * L, 2.0) / pair_delta_v(N, 3 * L, 1.0) == pytest.approx(4.0, rel=1e-3)


def test_frozen_far_field_exponent_is_minus_two():
    d_over_L = np.array([5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0])
    dv = [pair_delta_v(N, x * L, 1.0) for x in d_over_L]
    p, _ = fit_power_law(d_over_L, dv)
    assert p == pytest.approx(-2.0, abs=0.02)  # measured −1.990: O((L/d)²) corrections


# --------------------------------------------------------------------------- rigid
@pytest.mark.parametrize("mobility", ["rpy", "oseen"])  # Oseen: H of a 31-bead rod is indefinite
def test_rigid_rod_matches_direct_resistance_solve(mobility):
    # oblique rod, uniform force: N = Kᵀ H⁻¹ K, [U, Ω] = N⁺ [F_tot, T_tot]
    axis = np.array([1.0, 0.3, 0.6]) / np.linalg.norm([1.0, 0.3, 0.6])
    pos = np.outer(np.arange(N) - 15.0, axis) + [2.0, -1.0, 5.0]
    F = field_forces(N, 195.0, 1.0 / (N * L * L))
    H = mobility_matrix(pos, mobility)
    K = _rigid_operator_by_hand(pos)
    R = K.T @ np.linalg.inv(H) @ K
    W = np.linalg.lstsq(R, K.T @ F.reshape(-1), rcond=1e-12)[0]
    vel = constrained_rigid_velocities(readonly(pos), readonly(F), readonly(H), [np.arange(N)])
    np.testing.assert_allclose(vel.reshape(-1), K @ W, rtol=1e-10, atol=1e-14)
    assert np.linalg.norm(W[3:]) < 1e-12 * np.linalg.norm(W[:3])  # a rod under a uniform force does not turn
    # the rod is not free-draining: it settles faster than N beads without interactions
    assert vel[0, 2] < 1.5 * F[0, 2] < 0.0


def test_rigid_rod_free_draining_limit():
    pos = imposed_shape(N, rotation_deg=20.0)
    F = field_forces(N, 195.0, 1.0 / (N * L * L))
    vel = constrained_rigid_velocities(pos, F, np.eye(3 * N), [np.arange(N)])
    np.testing.assert_allclose(vel, F, rtol=1e-12)  # γ₀ = 1, every bead feels the same force


def test_centrosymmetric_body_does_not_rotate():
    rng = np.random.default_rng(3)
    half = rng.normal(scale=3.0, size=(10, 3))
    pos = np.concatenate([half, -half]) + [1.0, 2.0, 3.0]
    F = np.tile([0.2, -0.1, -1.0], (20, 1))
    vel = constrained_rigid_velocities(pos, F, mobility_matrix(pos, "rpy"), [np.arange(20)])
    _, Om, _ = rigid_body_fit(pos, vel)
    assert np.linalg.norm(Om) < 1e-12 * np.linalg.norm(vel[0])
    np.testing.assert_allclose(vel, np.tile(vel.mean(axis=0), (20, 1)), atol=1e-13)


def test_rigid_with_free_beads_matches_saddle_point_solve():
    # one bent body (rigid) + a few free beads, all coupled: solve the full saddle system by lstsq
    body = imposed_shape(11, chi2z=1.5, rotation_deg=15.0)
    free = np.array([[0.5, 0.0, 4.0], [3.0, 1.0, -3.5], [-4.0, 0.5, 2.5]])
    pos = np.concatenate([body, free])
    rng = np.random.default_rng(4)
    F = rng.normal(size=pos.shape)
    H = mobility_matrix(pos, "rpy")
    m, n = len(body), len(pos)
    K = _rigid_operator_by_hand(body)
    Hrr, Hrf = H[: 3 * m, : 3 * m], H[: 3 * m, 3 * m:]
    A = np.block([[Hrr, -K], [K.T, np.zeros((6, 6))]])
    rhs = np.concatenate([-(Hrr @ F[:m].reshape(-1) + Hrf @ F[m:].reshape(-1)), np.zeros(6)])
    sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
    lam = np.concatenate([sol[: 3 * m], np.zeros(3 * (n - m))])
    expected = (H @ (F.reshape(-1) + lam)).reshape(n, 3)
    vel = constrained_rigid_velocities(pos, F, H, [np.arange(m)])
    np.testing.assert_allclose(vel, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(vel[:m], (K @ sol[3 * m:]).reshape(m, 3), rtol=1e-9, atol=1e-12)


def test_rigid_bodies_ignore_internal_force_dipoles():
    # the bending force has no net force or torque: rigid bodies do not move under it
    pos = stacked_pair(N, 2 * L, chi2z=2.0)
    F = bending_forces(pos, N)
    vel = constrained_rigid_velocities(pos, F, mobility_matrix(pos, "rpy"), [np.arange(N), np.arange(N, 2 * N)])
    assert np.abs(vel).max() < 1e-12 * np.abs(F).max()


def test_rigid_delta_v_decays_faster_than_d_minus_two():
    d_over_L = np.array([5.0, 10.0, 20.0])
    dv = [pair_delta_v(N, x * L, 1.0, mode="rigid") for x in d_over_L]
    assert all(v > 0 for v in dv)
    p, _ = fit_power_law(d_over_L, dv)
    assert p < -4.0  # measured ≈ −5
    assert pair_delta_v(N, 3 * L, 0.0, mode="rigid") == pytest.approx(0.0, abs=1e-15)  # rods: centrosymmetric (v_settle ~ 0.03)


# --------------------------------------------------------------------------- input
def test_inputs_are_validated():
    pos = imposed_shape(5)
    F = np.zeros((5, 3))
    H = np.eye(15)
    with pytest.raises(ValueError, match="bodies"):
        frozen_velocities(pos, F, H, [np.arange(3), np.arange(2, 5)])
    with pytest.raises(ValueError, match="H"):
        frozen_velocities(pos, F, np.eye(12), [np.arange(5)])
    with pytest.raises(ValueError, match="forces"):
        constrained_rigid_velocities(pos, F[:4], H, [np.arange(5)])
    with kernel_error("mode"):
        pair_delta_v(N, 60.0, 1.0, mode="wobbly")
