"""OpenMM forces and energies, group by group, against the independent NumPy reference."""

from __future__ import annotations

import numpy as np
import pytest

import reference as ref
from openmm_sedim.engine.dynamics import make_context
from openmm_sedim.model.forces import FORCE_GROUPS

# 1e-6 relative on both platforms, as the issue asks.  Measured: Reference
# ≤ 1e-15 for every group; CPU ≤ 1e-15 for the bonded and field groups and
# ≈ 3e-7 for the Yukawa group (OpenMM's CPU CustomNonbondedForce kernel works
# in single precision), so 1e-6 leaves a factor ~3 on CPU.
TOL = {"Reference": 1e-6, "CPU": 1e-6}
PLATFORMS = ["Reference", "CPU"]

# (n_filaments, beads, k_bond, kappa, B, eps, lambda, r_c)
CASES = [
    (1, 5, 100.0, 1.0, 1000.0, 1.0, 1.0, 8.0),
    (3, 7, 100.0, 1.0, 195.0, 1.0, 1.0, 8.0),
    (4, 11, 30.0, 2.5, 3000.0, 2.0, 0.7, 3.0),
    (2, 31, 1.0, 0.5, 0.0, 0.3, 2.0, 2.5),
]


def _rel(a, b):
    """Max-norm relative difference, relative to the reference's largest entry."""
    scale = max(np.max(np.abs(b)), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def _group_state(ctx, group):
    st = ctx.getState(getForces=True, getEnergy=True, groups={group})
    F = np.array(st.getForces(asNumpy=True)._value, dtype=np.float64)
    U = st.getPotentialEnergy()._value
    return U, F


def _reference(term, pos, nf, N, kb, kappa, B, eps, lam, rc):
    if term == "bond":
        return ref.bond_energy_forces(pos, N, kb)
    if term == "bending":
        return ref.bending_energy_forces(pos, N, kappa)
    if term == "field":
        return ref.field_energy_forces(pos, N, B, kappa)
    return ref.yukawa_energy_forces(pos, N, eps, lam, rc)


@pytest.fixture(params=CASES, ids=lambda c: f"nf{c[0]}-N{c[1]}")
def case(request, model_factory, rng):
    nf, N, kb, kappa, B, eps, lam, rc = request.param
    yukawa = dict(yukawa_strength=eps, yukawa_screening=lam, yukawa_cutoff=rc) if nf > 1 else {}  # refused for one
    model = model_factory(
        model=dict(beads=N, filaments=nf, bond_stiffness=kb, bending=kappa, field=B, **yukawa),
        initial=dict(separation=1.5) if nf > 1 else {},  # refused for one filament
    )
    pos = ref.filament_positions(nf, N, rng, jitter=0.15, spacing=1.3)
    return model, pos, request.param


def test_reference_forces_are_minus_gradient(rng):
    """The reference is self-consistent: F = −∇U by central differences."""
    nf, N = 3, 6
    pos = ref.filament_positions(nf, N, rng, jitter=0.2, spacing=1.2)
    terms = [
        lambda p: ref.bond_energy_forces(p, N, 50.0),
        lambda p: ref.bending_energy_forces(p, N, 1.7),
        lambda p: ref.field_energy_forces(p, N, 500.0, 1.7),
        lambda p: ref.yukawa_energy_forces(p, N, 1.3, 0.8, 4.0),
    ]
    for t in terms:
        F = t(pos)[1]
        Fn = ref.numerical_forces(lambda p: t(p)[0], pos)
        assert _rel(F, Fn) < 1e-7


def test_yukawa_reference_force_shifted():
    """The reference's shifted Yukawa: U and F → 0 continuously at r_c, exactly 0
    beyond, and nothing within one filament."""
    N, rc = 3, 2.5
    for r in (rc * (1 - 1e-9), rc * 1.01):
        pos = np.zeros((2 * N, 3))
        pos[:N, 0] = np.arange(N)
        pos[N:, 0] = np.arange(N) + 100.0
        pos[N, :] = pos[0] + [0.0, r, 0.0]
        U, F = ref.yukawa_energy_forces(pos, N, 1.0, 1.0, rc)
        assert abs(U) < 1e-15 and np.max(np.abs(F)) < 1e-9
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    U, F = ref.yukawa_energy_forces(pos, 3, 1.0, 1.0, 8.0)
    assert U == 0.0 and np.all(F == 0.0)


def test_force_groups_partition_the_system(case):
    """Every force of the System sits in its own group of FORCE_GROUPS, and the groups' forces add
    up to the total force: no term lies outside the table, none is counted twice."""
    model, pos, params = case
    assert len(set(FORCE_GROUPS.values())) == len(FORCE_GROUPS)
    groups = [f.getForceGroup() for f in model.system.getForces()]
    assert len(groups) == len(set(groups)) and set(groups) <= set(FORCE_GROUPS.values())
    assert len(groups) == len(FORCE_GROUPS) - (params[0] == 1)  # no Yukawa force for one filament
    ctx = make_context(model.system, "Reference", 1)
    ctx.setPositions(pos)
    total = np.array(ctx.getState(getForces=True).getForces(asNumpy=True)._value)
    summed = sum(_group_state(ctx, g)[1] for g in FORCE_GROUPS.values())
    assert _rel(summed, total) < 1e-14


@pytest.mark.parametrize("platform", PLATFORMS)
@pytest.mark.parametrize("term", list(FORCE_GROUPS))
def test_group_forces_and_energy_match_reference(case, platform, term):
    model, pos, params = case
    nf = params[0]
    ctx = make_context(model.system, platform, 1)
    ctx.setPositions(pos)
    U, F = _group_state(ctx, FORCE_GROUPS[term])
    if term == "yukawa" and nf == 1:  # no Yukawa force at all for one filament
        assert U == 0.0 and np.all(F == 0.0)
        return
    Ur, Fr = _reference(term, pos, *params)
    if term == "yukawa":
        # the configuration must exercise inside- and outside-cutoff cross pairs
        assert np.max(np.abs(Fr)) > 0
    assert _rel(F, Fr) < TOL[platform], term
    if term == "field":
        # energy f Σ z depends on the origin; compare against the scale of the terms
        assert abs(U - Ur) <= TOL[platform] * np.sum(np.abs(Fr[:, 2] * pos[:, 2])) + 1e-12
    else:
        assert abs(U - Ur) <= TOL[platform] * max(abs(Ur), 1e-12), (term, U, Ur)


@pytest.mark.parametrize("platform", PLATFORMS)
def test_total_force_matches_reference(case, platform):
    model, pos, params = case
    ctx = make_context(model.system, platform, 1)
    ctx.setPositions(pos)
    F = np.array(ctx.getState(getForces=True).getForces(asNumpy=True)._value)
    Fr = ref.total_forces(pos, params[1], model.config.model)
    assert _rel(F, Fr) < TOL[platform]


def test_field_per_bead_force_value(model_factory):
    """f = Bκ/(N L²), L = (N − 1) b, along −z, for B = 1000, κ = 2, N = 31."""
    model = model_factory(model=dict(beads=31, field=1000.0, bending=2.0))
    ctx = make_context(model.system, "Reference", 1)
    ctx.setPositions(model.positions)
    F = _group_state(ctx, FORCE_GROUPS["field"])[1]
    f = 1000.0 * 2.0 / (31 * 30.0**2)
    np.testing.assert_allclose(F[:, 2], -f, rtol=1e-12)
    np.testing.assert_allclose(F[:, :2], 0.0, atol=0)


def test_set_field_changes_B_in_live_context(simulation_factory):
    sim = simulation_factory(model=dict(beads=11, field=195.0))
    f = lambda B: B / (11 * 10.0**2)  # noqa: E731
    g = FORCE_GROUPS["field"]
    F0 = _group_state(sim.context, g)[1]
    np.testing.assert_allclose(F0[:, 2], -f(195.0), rtol=1e-12)
    sim.set_field(1800.0)
    assert sim.context.getParameter("B") == 1800.0
    F1 = _group_state(sim.context, g)[1]
    np.testing.assert_allclose(F1[:, 2], -f(1800.0), rtol=1e-12)
    # the dynamics sees it too (total external force on the filament)
    Ftot = sim.dynamics.forces(sim.positions)
    np.testing.assert_allclose(Ftot[:, 2].sum(), -11 * f(1800.0), rtol=1e-10)


def test_yukawa_acts_only_between_filaments(model_factory):
    """Two beads of one filament closer than r_c feel no Yukawa; across filaments they do."""
    model = model_factory(model=dict(beads=5, filaments=2, yukawa_cutoff=8.0))
    ctx = make_context(model.system, "Reference", 1)
    pos = ref.filament_positions(2, 5, np.random.default_rng(3), jitter=0.0, spacing=200.0)
    ctx.setPositions(pos)
    U, F = _group_state(ctx, FORCE_GROUPS["yukawa"])
    assert U == 0.0 and np.all(F == 0.0)
    pos[5:, 2] = 2.0  # second filament 2 b above the first
    pos[5:, 0] = pos[:5, 0]
    ctx.setPositions(pos)
    U, F = _group_state(ctx, FORCE_GROUPS["yukawa"])
    assert U > 0 and np.all(F[:5, 2] < 0) and np.all(F[5:, 2] > 0)  # repulsive
    np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-10)  # Newton's third law


# ----------------------------------------------------------------------------- bending forms
def _unit_bond_chain(rng, N, theta_scale):
    """A chain with every bond of length exactly b = 1 and random bond angles ~ theta_scale."""
    x = np.zeros((N, 3))
    t = np.array([1.0, 0.0, 0.0])
    for i in range(1, N):
        t = t + theta_scale * rng.standard_normal(3)
        t /= np.linalg.norm(t)
        x[i] = x[i - 1] + t
    return x


def test_cosine_reference_forces_are_minus_gradient(rng):
    """The reference cosine form is self-consistent: F = −∇U by central differences."""
    N = 6
    pos = ref.filament_positions(3, N, rng, jitter=0.3, spacing=1.2)
    F = ref.cosine_bending_energy_forces(pos, N, 1.7)[1]
    Fn = ref.numerical_forces(lambda p: ref.cosine_bending_energy_forces(p, N, 1.7)[0], pos)
    assert _rel(F, Fn) < 1e-7


@pytest.mark.parametrize("platform", PLATFORMS)
@pytest.mark.parametrize("nf,N,kappa", [(1, 5, 1.0), (3, 7, 2.5), (2, 31, 0.5)])
def test_cosine_bending_group_matches_reference(model_factory, rng, platform, nf, N, kappa):
    """model.bending_form = "cosine": the OpenMM bending group, its energy and the total
    force equal the independent loop reference (κ/b) Σ (1 − cos θ)."""
    model = model_factory(model=dict(beads=N, filaments=nf, bending=kappa, bending_form="cosine"),
                          initial=dict(separation=1.5) if nf > 1 else {})
    pos = ref.filament_positions(nf, N, rng, jitter=0.3, spacing=1.3)
    ctx = make_context(model.system, platform, 1)
    ctx.setPositions(pos)
    U, F = _group_state(ctx, FORCE_GROUPS["bending"])
    Ur, Fr = ref.cosine_bending_energy_forces(pos, N, kappa)
    assert _rel(F, Fr) < TOL[platform]
    assert abs(U - Ur) <= TOL[platform] * abs(Ur)
    assert _rel(F, ref.bending_energy_forces(pos, N, kappa)[1]) > 1e-2  # not the harmonic form
    Ft = np.array(ctx.getState(getForces=True).getForces(asNumpy=True)._value)
    assert _rel(Ft, ref.total_forces(pos, N, model.config.model)) < TOL[platform]


def test_cosine_bending_straight_chain_is_force_free(model_factory):
    """At θ = 0 (the default straight start) the distance-only expression has a finite
    (zero) force, where an angle()-based one would divide by sin(π)."""
    model = model_factory(model=dict(beads=9, bending_form="cosine"))
    ctx = make_context(model.system, "Reference", 1)
    ctx.setPositions(model.positions)
    U, F = _group_state(ctx, FORCE_GROUPS["bending"])
    assert np.all(np.isfinite(F)) and np.max(np.abs(F)) < 1e-12 and abs(U) < 1e-12


@pytest.mark.parametrize("form", ["harmonic", "cosine"])
def test_numpy_bending_kernels_match_reference(form, rng):
    from openmm_sedim.model import kernels

    N = 8
    pos = ref.filament_positions(3, N, rng, jitter=0.3, spacing=1.3)
    pos.setflags(write=False)
    fn = ref.bending_energy_forces if form == "harmonic" else ref.cosine_bending_energy_forces
    Ur, Fr = fn(pos, N, 1.3)
    assert _rel(kernels.bending_forces(pos, N, 1.3, form=form), Fr) < 1e-13
    assert kernels.bending_energy(pos, N, 1.3, form=form) == pytest.approx(Ur, rel=1e-13)
    with pytest.raises(ValueError, match="bending form"):
        kernels.bending_forces(pos, N, form="worm")


@pytest.mark.parametrize("theta", [0.05, 0.4, 1.2])
def test_bending_forms_equal_energy_at_unit_bonds_and_differ_along_bonds(theta, rng):
    """With every bond of length b the two energies are equal at any angle
    (|R_{i+1} − R_i|² = 2b²(1 − cos θ)); their forces then differ only along the bond
    length gradients: the difference is in the span of ∂l_i/∂r, so it vanishes after
    projecting onto the fixed-bond-length tangent space."""
    N = 9
    x = _unit_bond_chain(rng, N, theta)
    Uh, Fh = ref.bending_energy_forces(x, N, 1.0)
    Uc, Fc = ref.cosine_bending_energy_forces(x, N, 1.0)
    assert Uh == pytest.approx(Uc, rel=1e-12)
    G = np.zeros((N - 1, 3 * N))  # rows: gradients of the bond lengths
    for i in range(N - 1):
        u = (x[i + 1] - x[i]) / np.linalg.norm(x[i + 1] - x[i])
        G[i, 3 * i:3 * i + 3] = -u
        G[i, 3 * i + 3:3 * i + 6] = u
    Q, _ = np.linalg.qr(G.T)
    d = (Fh - Fc).ravel()
    resid = d - Q @ (Q.T @ d)
    assert np.linalg.norm(resid) < 1e-12 * np.linalg.norm(Fc.ravel())
    if theta >= 0.4:  # the bond-direction part is real at large angles
        assert np.linalg.norm(d) > 1e-2 * np.linalg.norm(Fc.ravel())


def test_bending_forms_agree_in_the_small_angle_limit(rng):
    """The harmonic − cosine force difference is O(θ²) against forces O(θ):
    the relative difference falls ∝ θ (measured: 4.4e-3, 4.4e-4, 4.4e-5 at θ ~ 1e-2, 1e-3, 1e-4)."""
    N = 11
    rel = []
    thetas = [1e-2, 1e-3, 1e-4]
    for th in thetas:
        x = _unit_bond_chain(np.random.default_rng(7), N, th)
        Fh = ref.bending_energy_forces(x, N, 1.0)[1]
        Fc = ref.cosine_bending_energy_forces(x, N, 1.0)[1]
        rel.append(np.linalg.norm(Fh - Fc) / np.linalg.norm(Fc))
    slope = np.polyfit(np.log(thetas), np.log(rel), 1)[0]
    assert abs(slope - 1.0) < 0.01
    assert rel[-1] < 1e-4
