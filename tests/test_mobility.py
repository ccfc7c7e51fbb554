"""Mobility tensors: analytic limits and the independent loop reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

import reference as ref
from openmm_sedim.hydro import tensors as mob
from helpers import kernel_error

OSEEN_ASYMPTOTE = 1.0 - 1.5 * math.log(2.0)  # ≈ −0.0397


def straight(N):
    x = np.zeros((N, 3))
    x[:, 0] = np.arange(N) - 0.5 * (N - 1)
    return x


def random_cloud(rng, n, box):
    """n beads uniform in a cube of side ``box`` (overlaps when box is small)."""
    return rng.uniform(0.0, box, size=(n, 3))


def random_unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


# ----------------------------------------------------------------------------- reference
@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
@pytest.mark.parametrize("box", [1.0, 3.0, 20.0])
def test_matches_independent_reference(kind, box, rng):
    pos = random_cloud(rng, 25, box)
    np.testing.assert_allclose(mob.mobility_matrix(pos, kind), ref.mobility(pos, kind), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
def test_apply_mobility_is_H_dot_F(kind, rng):
    pos = random_cloud(rng, 12, 6.0)
    F = rng.standard_normal((12, 3))
    v = mob.apply_mobility(pos, F, kind)
    np.testing.assert_allclose(v, (ref.mobility(pos, kind) @ F.ravel()).reshape(12, 3), rtol=1e-12, atol=1e-14)


def test_unknown_kind_and_coincident_oseen():
    with kernel_error("hydrodynamics.mobility"):
        mob.mobility_matrix(np.zeros((2, 3)), "stokeslet")
    with pytest.raises(ValueError), np.errstate(invalid="ignore"):
        mob.oseen_tensor(np.zeros((2, 3)))


# ----------------------------------------------------------------------------- structure
@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
def test_symmetric(kind, rng):
    for box in (0.8, 4.0, 30.0):
        H = mob.mobility_matrix(random_cloud(rng, 30, box), kind)
        # symmetric to round-off (blocks are b·r̂_k·r̂_l, multiplied in either order)
        np.testing.assert_allclose(H, H.T, rtol=0, atol=1e-15 * np.abs(H).max())


@pytest.mark.parametrize("box", [0.5, 1.0, 2.0, 5.0])
def test_rpy_positive_definite(box, rng):
    """RPY (with the overlap correction) is positive definite for any configuration,
    including heavily overlapping beads (box 0.5 puts 40 beads within one diameter)."""
    for _ in range(5):
        pos = random_cloud(rng, 40, box)
        H = mob.rpy_tensor(pos)
        assert np.linalg.eigvalsh(H)[0] > 0
        assert mob.is_positive_definite(H)
    # a straight chain, where the paper's Oseen tensor fails
    H = mob.rpy_tensor(straight(31))
    assert mob.min_eigenvalue(H) > 0.1


# smallest eigenvalue of the paper's Oseen tensor for a straight chain of N beads
# (b = 1); measured values, which the loop reference reproduces independently
OSEEN_MIN = [
    (2, 0.25), (3, 0.11039450), (4, 0.04930609), (5, 0.02048114), (6, 0.00314436),
    (7, -0.00733139), (8, -0.01456151), (10, -0.02318832), (15, -0.03209535), (31, -0.03786604),
]


@pytest.mark.parametrize("N,lam", OSEEN_MIN)
def test_oseen_straight_chain_min_eigenvalue(N, lam):
    H = mob.oseen_tensor(straight(N))
    got = mob.min_eigenvalue(H)
    assert got == pytest.approx(np.linalg.eigvalsh(ref.mobility(straight(N), "oseen"))[0], abs=1e-12)
    assert got == pytest.approx(lam, abs=1e-8)
    assert (got > 0) == (N <= 6)  # indefinite from N = 7 on
    assert mob.is_positive_definite(H) == (N <= 6)


def test_oseen_min_eigenvalue_asymptote():
    """→ 1 − (3/2) ln 2: the alternating axial mode u_i = (−1)^i x̂ has Rayleigh
    quotient 1 + 2·(3/4)·Σ_k (−1)^k / k in an infinite chain."""
    lam = [mob.min_eigenvalue(mob.oseen_tensor(straight(N))) for N in (31, 100, 300)]
    assert lam[0] > lam[1] > lam[2] > OSEEN_ASYMPTOTE
    assert abs(lam[2] - OSEEN_ASYMPTOTE) < 1e-4
    # the eigenvector is the alternating axial mode
    N = 101
    w, V = np.linalg.eigh(mob.oseen_tensor(straight(N)))
    v = V[:, 0].reshape(N, 3)
    assert np.sum(v[:, 0] ** 2) > 0.999
    mid = v[N // 2 - 5:N // 2 + 5, 0]
    assert np.all(np.sign(mid[1:]) == -np.sign(mid[:-1]))


# ----------------------------------------------------------------------------- limits
@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
def test_single_bead_moves_at_F_over_gamma0(kind, rng):
    F = rng.standard_normal((1, 3))
    pos = rng.standard_normal((1, 3))
    np.testing.assert_allclose(mob.apply_mobility(pos, F, kind), F / ref.GAMMA0, rtol=1e-14)


@pytest.mark.parametrize("kind", ["rpy", "oseen"])
@pytest.mark.parametrize("r", [0.3, 0.999, 1.0, 1.5, 4.0, 50.0])
def test_two_equal_spheres_equal_forces_no_relative_velocity(kind, r, rng):
    for _ in range(10):
        e = random_unit(rng)
        pos = np.array([[0.0, 0, 0], r * e]) + rng.standard_normal(3)
        F = np.tile(rng.standard_normal(3), (2, 1))
        v = mob.apply_mobility(pos, F, kind)
        np.testing.assert_allclose(v[0], v[1], rtol=1e-13, atol=1e-15)
        # and they move faster than alone (hydrodynamic drag reduction) along F
        assert (v[0] @ F[0]) > (F[0] @ F[0]) / ref.GAMMA0


@pytest.mark.parametrize("r", [3.0, 10.0, 100.0, 1000.0])
def test_rpy_equals_oseen_in_far_field(r, rng):
    """RPY − Oseen = (1/8πηr)(2a²/3r²)(I − 3r̂r̂) exactly for r ≥ 2a: relative O((a/r)²)."""
    e = random_unit(rng)
    pos = np.array([[0.0, 0, 0], r * e])
    Hr, Ho = mob.rpy_tensor(pos)[:3, 3:], mob.oseen_tensor(pos)[:3, 3:]
    a, eta = ref.A_RPY, ref.ETA
    diff = (1 / (8 * math.pi * eta * r)) * (2 * a * a / (3 * r * r)) * (np.eye(3) - 3 * np.outer(e, e))
    np.testing.assert_allclose(Hr - Ho, diff, atol=1e-14 * np.abs(Ho).max())
    assert np.abs(Hr - Ho).max() / np.abs(Ho).max() <= (a / r) ** 2  # → 0 as r → ∞


def test_rpy_continuous_at_contact(rng):
    """Both branches agree at r = 2a (values and the blocks on either side)."""
    a = ref.A_RPY
    e = random_unit(rng)
    blocks = []
    for r in (2 * a * (1 - 1e-12), 2 * a, 2 * a * (1 + 1e-12)):
        blocks.append(mob.rpy_tensor(np.array([[0.0, 0, 0], r * e]))[:3, 3:])
    np.testing.assert_allclose(blocks[0], blocks[1], atol=1e-11)
    np.testing.assert_allclose(blocks[2], blocks[1], atol=1e-11)
    # at contact: (7/(96πηa)) I + (1/(32πηa)) r̂r̂
    eta = ref.ETA
    expect = 7 / (96 * math.pi * eta * a) * np.eye(3) + 1 / (32 * math.pi * eta * a) * np.outer(e, e)
    np.testing.assert_allclose(blocks[1], expect, rtol=1e-12)


def test_rpy_self_term_and_coincident_limit():
    """Self mobility 1/(6πηa) = 1/γ₀ with a = b/2; r → 0 gives the self block."""
    H = mob.rpy_tensor(np.array([[0.0, 0, 0], [1e-12, 0, 0]]))
    np.testing.assert_allclose(H[:3, :3], np.eye(3) / ref.GAMMA0, rtol=1e-14)
    np.testing.assert_allclose(H[:3, 3:], np.eye(3) / ref.GAMMA0, atol=1e-10)


# ----------------------------------------------------------------------------- bead radius
@pytest.mark.parametrize("kind", ["rpy", "oseen"])
@pytest.mark.parametrize("a", [0.3, 0.5, 0.75, 1.0])
def test_radius_matches_independent_reference(kind, a, rng):
    """hydrodynamics.radius: the dense tensor for bead radius a, overlaps included, equals the loop reference."""
    pos = random_cloud(rng, 25, 3.0)
    np.testing.assert_allclose(mob.mobility_matrix(pos, kind, a), ref.mobility(pos, kind, a), rtol=1e-12, atol=1e-14)
    F = rng.standard_normal((25, 3))
    np.testing.assert_allclose(mob.apply_mobility(pos, F, kind, a), (ref.mobility(pos, kind, a) @ F.ravel()).reshape(25, 3),
                               rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("kind", ["rpy", "oseen"])
@pytest.mark.parametrize("a", [0.3, 1.0])
def test_radius_stokes_self_mobility_and_fixed_far_field(kind, a, rng):
    """At the fixed viscosity η = γ₀/(3πb): a lone bead moves at F/(6πηa) = (b/2a) F/γ₀ (Stokes),
    and the far field is the Stokeslet 1/(8πηr)(I + r̂r̂) whatever a (RPY: plus (1/8πηr)(2a²/3r²)(I − 3r̂r̂))."""
    F = rng.standard_normal((1, 3))
    np.testing.assert_allclose(mob.apply_mobility(np.zeros((1, 3)), F, kind, a), F / (2 * a), rtol=1e-14)
    r = 40.0
    e = random_unit(rng)
    H = mob.mobility_matrix(np.array([[0.0, 0, 0], r * e]), kind, a)[:3, 3:]
    stokeslet = (np.eye(3) + np.outer(e, e)) / (8 * math.pi * ref.ETA * r)
    extra = (2 * a * a / (3 * r * r)) * (np.eye(3) - 3 * np.outer(e, e)) / (8 * math.pi * ref.ETA * r) if kind == "rpy" else 0.0
    np.testing.assert_allclose(H, stokeslet + extra, rtol=1e-12, atol=1e-16)


def test_oseen_default_radius_is_exactly_eq6():
    """a = b/2 maps to (γ₀, b) exactly, so the default is bit-identical to the paper's eq. 6."""
    assert mob.oseen_parameters(0.5) == (1.0, 1.0)
    pos = straight(9) + 0.01
    assert np.array_equal(mob.mobility_matrix(pos, "oseen", 0.5), mob.oseen_tensor(pos))
    assert np.array_equal(mob.mobility_matrix(pos, "rpy", 0.5), mob.rpy_tensor(pos))
    with pytest.raises(ValueError, match="radius"):
        mob.oseen_parameters(0.0)


def test_smaller_radius_regularises_the_oseen_chain():
    """A smaller bead radius raises the Oseen self term against the fixed far field: the straight
    31-bead chain is indefinite at a = b/2 and positive definite at a = 0.3 b."""
    x = straight(31)
    assert mob.min_eigenvalue(mob.mobility_matrix(x, "oseen", 0.5)) < 0
    assert mob.min_eigenvalue(mob.mobility_matrix(x, "oseen", 0.3)) > 0
