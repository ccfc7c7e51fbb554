"""Relative equilibria, their spectrum and continuation (experiments.relative_equilibria, .continuation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from openmm_sedim.config.params import config_from_dict
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.experiments import single_filament as sw
from openmm_sedim.experiments import stability
from openmm_sedim.experiments.continuation import Continuation, newton
from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem
from openmm_sedim.model.build import build_model


def _planar(problem, B_values):
    """Planar RE at the last of B_values (the one planar solver: symmetric-subspace Newton marching in B)."""
    return problem.planar(B_values[-1])


def _planar_continued(problem, B):
    """Planar RE at B by pseudo-arclength continuation from B = 10 (the branch clipped at B)."""
    from openmm_sedim.experiments import bifurcation as bif

    p = bif.planar_branch(problem, Continuation(problem), 10.0, B).points[-1]
    assert p.B == B
    r, V, w = problem.unpack(p.u)
    return r, V, w


def _run(beads, B, T, positions=None, dt_max=1.0):
    """Deterministic time-stepping run (Rosenbrock-W, dt ≤ dt_max); returns the simulation."""
    cfg = config_from_dict({"model": {"beads": beads, "field": B}, "integrator": {"dt_max": dt_max},
                            "run": {"time": T, "report_interval": T}})
    sim = SedimentationSimulation(build_model(cfg))
    if positions is not None:
        state = sim.capture_state()
        state["positions"] = np.array(positions, dtype=np.float64)
        sim.restore_state(state)
    sim.run(T)
    return sim


# ----------------------------------------------------------------------------- fast
def test_newton_solves_a_small_system_quadratically():
    res = newton(lambda x: np.array([x[0] ** 2 - 2.0, x[1] - x[0]]),
                 lambda x: np.array([[2 * x[0], 0.0], [-1.0, 1.0]]), [1.0, 0.0], tol=1e-14)
    assert res.converged and res.iterations <= 6
    assert res.x == pytest.approx([math.sqrt(2.0)] * 2, abs=1e-14)


def test_monotone_newton_stops_at_the_first_step_that_raises_the_residual():
    """Newton on arctan from x₀ = 2 overshoots (|x| grows: 2 → −3.54 → 13.95 …): a continuation corrector
    (``monotone``) lets the first step raise the residual (by 1.17×, below MONOTONE_FIRST_GROWTH) and gives
    up at the second, at −3.54 (one residual evaluation per step, no wandering); a first step that raises
    it more than MONOTONE_FIRST_GROWTH-fold ends it at x₀; from x₀ = 0.5, inside the basin, it converges."""
    calls = []

    def fun(x):
        calls.append(float(x[0]))
        return np.arctan(x)

    def jac(x):
        return np.array([[1.0 / (1.0 + x[0] ** 2)]])

    res = newton(fun, jac, [2.0], tol=1e-12, maxiter=20, halvings=0, monotone=True)
    x1 = 2.0 - 5.0 * math.atan(2.0)
    assert not res.converged and res.x == pytest.approx([x1]) and res.iterations == 2
    assert len(calls) == 3 and calls[1] == pytest.approx(x1) and abs(calls[2]) > 13.0
    calls.clear()
    res = newton(lambda x: fun(x) * (1.0 + 20.0 * (x[0] != 2.0)), jac, [2.0], tol=1e-12, maxiter=20, halvings=0,
                 monotone=True)  # the same step, now raising the residual 21 × 1.17-fold
    assert not res.converged and res.x == pytest.approx([2.0]) and res.iterations == 1 and len(calls) == 2
    res = newton(fun, jac, [0.5], tol=1e-12, maxiter=20, halvings=0, monotone=True)
    assert res.converged and abs(res.x[0]) <= 1e-12


def test_newton_with_a_floor_accepts_a_residual_at_the_noise_of_the_function():
    """f(x) = x + noise of size 1e-9 (a deterministic saw, like an integration's error): Newton cannot get
    below ~1e-9, so with tol = 1e-10 it stops unconverged, with or without the monotone rule; with
    floor = 1e-8 that stop counts as converged."""
    def fun(x):
        return x + 1e-9 * np.sin(1e12 * x)

    def jac(x):
        return np.eye(1)

    res = newton(fun, jac, [0.3], tol=1e-10, maxiter=10, halvings=0, monotone=True)
    assert not res.converged and res.residual <= 2e-9
    res = newton(fun, jac, [0.3], tol=1e-10, maxiter=10, halvings=0, monotone=True, floor=1e-8)
    assert res.converged and res.residual <= 2e-9 and abs(res.x[0]) <= 2e-9
    # without the monotone rule the iteration runs to maxiter, and the floor applies there too (the correctors that
    # locate a change of stability of an orbit family; the floor was ignored without monotone before): a residual
    # with a part no step removes (5e-9), as an integration's error
    def stuck(x):
        return np.array([x[0], 5e-9])

    res = newton(stuck, lambda x: np.eye(2), [0.3, 0.0], tol=1e-10, maxiter=10, halvings=0)
    assert not res.converged and res.iterations == 10 and res.residual == 5e-9
    res = newton(stuck, lambda x: np.eye(2), [0.3, 0.0], tol=1e-10, maxiter=10, halvings=0, floor=1e-8)
    assert res.converged and res.residual == 5e-9 and res.x[0] == 0.0


def test_jacobian_and_parameter_derivative_match_differences_of_the_residual():
    P = RelativeEquilibriumProblem(beads=7)
    rng = np.random.default_rng(3)
    u = P.straight(200.0) + 0.05 * rng.standard_normal(P.size)
    u[-1] = 2e-3  # a rotating frame, so the ω terms are exercised
    ref = u + 0.01 * rng.standard_normal(P.size)
    J = P.jacobian(u, 200.0, ref)
    h = 1e-5
    Jn = np.stack([(P.residual(u + h * e, 200.0, ref) - P.residual(u - h * e, 200.0, ref)) / (2 * h)
                   for e in np.eye(P.size)], axis=1)
    assert np.abs(J - Jn).max() < 1e-7 * np.abs(J).max()
    dB = (P.residual(u, 200.1, ref) - P.residual(u, 199.9, ref)) / 0.2
    np.testing.assert_allclose(P.d_parameter(u, 200.0, ref), dB, rtol=0, atol=1e-12)


def test_general_newton_from_straight_finds_the_planar_equilibrium():
    """solve() without any symmetry, by natural steps from a nearly straight chain at B = 10, lands on
    the state of planar() (the symmetric-subspace solver) at N = 7, B = 100."""
    P = RelativeEquilibriumProblem(beads=7)
    re = P.solve(P.straight(10.0), 10.0)
    for B in (50.0, 100.0):
        re = P.solve(P.pack(re.positions, re.V, re.omega), B)
    ref = P.planar(100.0)
    np.testing.assert_allclose(re.positions, ref.positions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(re.V, ref.V, rtol=0, atol=1e-11)


def test_planar_equilibrium_equals_the_relaxed_time_stepping_shape():
    """N = 7, B = 100: Newton's shape vs a deterministic run relaxed to t = 300 (slowest rate 0.051)."""
    P = RelativeEquilibriumProblem(beads=7)
    re = _planar(P, [50.0, 100.0])
    assert re.residual <= 1e-10 and re.omega == 0.0
    sim = _run(7, 100.0, 300.0)
    v = sim.velocities()
    np.testing.assert_allclose(sim.positions - sim.positions.mean(axis=0), re.positions, rtol=0, atol=1e-8)
    np.testing.assert_allclose(v.mean(axis=0), re.V, rtol=0, atol=1e-10)


def test_spectrum_contains_the_out_of_plane_block_and_no_symmetry_modes():
    """The quotient spectrum holds every eigenvalue of the existing out-of-plane projection."""
    P = RelativeEquilibriumProblem(beads=9)
    re = _planar(P, [100.0, 300.0])
    u = P.pack(re.positions, re.V, re.omega)
    lam = P.eigenvalues(u, 300.0)
    assert len(lam) == 3 * 9 - 4
    assert np.abs(lam).min() > 1e-6  # translations and the rotation about z are removed
    ref, resid = stability.out_of_plane_eigenvalues(P.dynamics, re.positions)
    for mu in ref:
        assert np.abs(lam - mu).min() < 1e-8 * max(1.0, abs(mu))


def test_spectrum_vectors_are_eigenvectors_of_the_full_linearisation():
    """ψ of ``spectrum`` satisfies Aψ = λψ for A = ∂v/∂r − ω(I⊗[ẑ×]) in the full 3N space (the group
    part included), here on the planar branch."""
    P = RelativeEquilibriumProblem(beads=9)
    re = _planar(P, [100.0, 300.0])
    u = P.pack(re.positions, re.V, re.omega)
    lam, psi = P.spectrum(u, 300.0)
    assert np.allclose(lam, P.eigenvalues(u, 300.0), rtol=1e-10, atol=1e-12)
    from openmm_sedim.experiments.relative_equilibria import _ZX

    A = P.velocity_jacobian(re.positions, 300.0) - re.omega * np.kron(np.eye(9), _ZX)
    for j in range(len(lam)):
        v = psi[:, j]
        assert np.linalg.norm(A @ v - lam[j] * v) < 1e-7 * max(1.0, abs(lam[j])) * np.linalg.norm(v)  # Qy alone: ~1e-4
    trans = np.tile(np.eye(3), (9, 1)) / 3.0  # orthonormal translations: part of the eigenvectors (not only Qy)
    assert max(np.linalg.norm(trans.T @ psi[:, j]) for j in range(len(lam))) > 1e-3


def test_continuation_finds_the_fold_of_a_normal_form():
    """G = u² + B/1000 = 0: the fold at B = 0 is located to 1e-9."""

    class Fold:
        size = 1

        def residual(self, u, B, ref):
            return np.array([u[0] ** 2 + B / 1000.0])

        def jacobian(self, u, B, ref):
            return np.array([[2 * u[0]]])

        def d_parameter(self, u, B, ref):
            return np.array([1e-3])

        def eigenvalues(self, u, B):
            return np.array([-2 * u[0] + 0j])  # dx/dt = −G: stable on the upper half

    C = Continuation(Fold(), ds=0.1, ds_max=0.2, dB_max=1e9)
    t0 = C.tangent(np.array([1.0]), -1000.0, None, np.array([0.0, 1.0]))
    start = C.point(np.array([1.0]), -1000.0, None, np.array([0.0, 1.0]))
    br = C.run(start, "toy", -2000.0, 2000.0, max_steps=200)
    assert t0[-1] > 0
    folds = [b for b in br.bifurcations if b.kind == "fold"]
    assert len(folds) == 1 and abs(folds[0].B) < 1e-7
    assert br.points[-1].B == pytest.approx(-2000.0) and br.points[-1].u[0] < 0


# ----------------------------------------------------------------------------- validate (N = 31)
@pytest.mark.validate
def test_planar_branch_equals_relaxed_shape_at_1000():
    P = RelativeEquilibriumProblem()
    r, V, w = _planar_continued(P, 1000.0)
    sim = _run(31, 1000.0, 6000.0)
    np.testing.assert_allclose(sim.positions - sim.positions.mean(axis=0), r, rtol=0, atol=1e-8)


def test_cli_bifurcation_writes_the_three_outputs(tmp_path):
    """N = 7 up to B = 300 (planar only, stable: its first branch point is at 378): files, columns, keys."""
    import csv
    import json

    from openmm_sedim.app.cli import main
    from openmm_sedim.experiments.bifurcation import CSV_COLUMNS

    out = tmp_path / "bif"
    assert main(["bifurcation", "--out", str(out), "--beads", "7", "--B-max", "300"]) == 0
    rows = list(csv.DictReader(ln for ln in open(out / "branches.csv") if not ln.startswith("#")))
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert {r["branch"] for r in rows} == {"planar"} and all(r["stable"] == "1" for r in rows)
    assert float(rows[-1]["B"]) == 300.0 and float(rows[0]["B"]) == 10.0
    doc = json.load(open(out / "bifurcations.json"))
    assert {"B1_star", "rotation_onset", "folds", "hopf"} <= set(doc)
    assert doc["B1_star"] is None and doc["folds"] == [] and doc["hopf"] == []
    assert doc["rotation_onset"] is None and "--rotation-onset" in doc["rotation_onset_note"]  # not asked for
    assert (out / "diagram.png").stat().st_size > 10000


@pytest.mark.parametrize("args, key", [(["--beads", "3"], "--beads"), (["--B-max", "5"], "--B-max"),
                                       (["--radius", "-1"], "hydrodynamics.radius"),
                                       (["--rotation-onset", "5"], "--rotation-onset")])
def test_cli_bifurcation_refuses_bad_input_and_writes_nothing(tmp_path, capsys, args, key):
    from openmm_sedim.app.cli import main

    out = tmp_path / "bif"
    assert main(["bifurcation", "--out", str(out)] + args) == 2
    assert key in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.validate
def test_leading_eigenvalue_equals_the_growth_rate_of_a_kick_at_3000():
    """The planar RE at B = 3000 is unstable; its leading eigenvalue (real, 1.44e-3) is the growth
    rate of an out-of-plane kick in a time-stepping run (sw.out_of_plane_growth) within 2 %, and the
    σ of the relaxed state within 1e-3 relative."""
    P = RelativeEquilibriumProblem()
    r, V, w = _planar_continued(P, 3000.0)
    lam = P.eigenvalues(P.pack(r, V, w), 3000.0)
    assert abs(lam[0].imag) == 0.0 and lam[1].real < 0
    g = sw.out_of_plane_growth(3000.0, amplitude=1e-4, t_fit=(400.0, 2000.0))
    assert g.rate == pytest.approx(lam[0].real, rel=0.02)
    assert g.sigma == pytest.approx(lam[0].real, rel=1e-3)


@pytest.fixture(scope="module")
def drifting_at_3000():
    """The drifting RE at B = 3000: planar branch → B₁* → branch switch → continued to 3000."""
    from openmm_sedim.experiments import bifurcation as bif

    P = RelativeEquilibriumProblem()
    C = Continuation(P)
    planar = bif.planar_branch(P, C, 10.0, 1e4, stop=lambda b: any(x.kind == "branch_point" for x in b.bifurcations))
    bp = [b for b in planar.bifurcations if b.kind == "branch_point"][0]
    child = C.run(C.switch(bp), "drifting", 10.0, 3000.0)
    return P, bp, child.points[-1]


@pytest.mark.validate
def test_b1_star_is_the_root_of_the_relaxed_out_of_plane_sigma(drifting_at_3000):
    """B₁* = 2185.87 (interpolated 2172 before): σ of the relaxed planar shape changes sign within ±0.05 %."""
    _, bp, _ = drifting_at_3000
    assert bp.B == pytest.approx(2185.87, abs=0.01)
    lo = stability.out_of_plane_spectrum(bp.B * (1 - 5e-4))
    hi = stability.out_of_plane_spectrum(bp.B * (1 + 5e-4))
    assert lo.sigma < 0 < hi.sigma


@pytest.mark.validate
def test_a_run_started_on_the_stable_drifting_equilibrium_stays_on_it(drifting_at_3000):
    P, _, p = drifting_at_3000
    assert p.B == 3000.0 and p.stable
    r, V, w = P.unpack(p.u)
    assert w == pytest.approx(0.0, abs=1e-12) and math.hypot(V[0], V[1]) > 0.05
    sim = _run(31, 3000.0, 1.0, positions=r)
    drifts, angles = [], []
    for t in (500.0, 1000.0, 1500.0, 2000.0):
        sim.run_until(t)
        v = sim.velocities().mean(axis=0)
        drifts.append(math.hypot(v[0], v[1]))
        angles.append(math.atan2(v[1], v[0]))
    np.testing.assert_allclose(drifts, math.hypot(V[0], V[1]), rtol=1e-6)
    assert np.ptp(angles) < 1e-6  # ω = 0: the drift keeps its direction
