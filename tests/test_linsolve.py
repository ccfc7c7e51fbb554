"""The shared linear solver of the implicit integrators: the matrix-free Krylov path
against the dense direct reference, and the pieces it is built from."""

from __future__ import annotations

import math

import numpy as np
import pytest

from openmm_sedim.engine.dynamics import LONG_FILAMENT_BEADS, bonded_hessian, bonded_hessian_sparse
from openmm_sedim.engine.integrators import RosenbrockW, ThetaMaruyama
from openmm_sedim.engine.linsolve import (THREADED_MIN_BLOCKS, DirectSolver, KrylovSolver, LinearSolveError, gmres,
                                          make_linear_solver, run_blocks)
from openmm_sedim.hydro import tensors as mob
from openmm_sedim.model import kernels


def wavy(N, m=1, amp=0.3, seed=0):
    """m chains of N beads, bent out of line and jittered, 30 b apart."""
    rng = np.random.default_rng(seed)
    s = np.arange(N, dtype=float)
    out = []
    for k in range(m):
        x = np.stack([s, amp * N / 10 * np.sin(2 * np.pi * s / N), amp * np.cos(3 * s / N) + 30.0 * k], axis=1)
        out.append(x + 0.02 * rng.standard_normal((N, 3)))
    return np.concatenate(out)


@pytest.mark.parametrize("form", ["harmonic", "cosine"])
def test_sparse_bonded_hessian_equals_dense(form):
    N, m, kb, kappa = 13, 3, 100.0, 2.0
    pos = wavy(N, m)
    Ks = bonded_hessian_sparse(pos, N, kb, kappa, form).toarray()
    Kd = bonded_hessian(pos, N, kb, kappa, bending_form=form)
    for k in range(m):
        blk = slice(3 * N * k, 3 * N * (k + 1))
        np.testing.assert_allclose(Ks[blk, blk], Kd[k], rtol=0, atol=1e-12 * np.abs(Kd).max())
    assert np.count_nonzero(Ks[:3 * N, 3 * N:]) == 0  # no coupling between filaments
    np.testing.assert_allclose(kernels.bending_matrix_sparse(N, kappa).toarray(), kernels.bending_matrix(N, kappa))


@pytest.mark.parametrize("m,N", [(1, 31), (3, 13), (2, 3), (5, 40)])
def test_harmonic_csr_data_has_the_bits_of_the_numpy_path(m, N):
    """bonded_hessian_csr's numba kernel for the harmonic form gives the bits of the numpy
    computation it replaced (bond_hessian_blocks summed on the pattern by np.bincount, + the
    constant bending part), on strained, bent and compressed chains; and it is a Hessian: the dense
    twin within round-off."""
    from openmm_sedim.engine.dynamics import _hessian_layout, bonded_hessian_csr

    rng = np.random.default_rng(m * 100 + N)
    for trial in range(5):
        pos = np.cumsum(rng.standard_normal((m * N, 3)) * rng.uniform(0.3, 1.5), axis=0)
        kb, kappa = float(rng.uniform(1.0, 1e3)), float(rng.uniform(0.1, 10.0))
        data, indices, indptr = bonded_hessian_csr(pos, N, kb, kappa, "harmonic")
        _, _, where, base = _hessian_layout(m, N, "harmonic", kappa)
        blocks = kernels.bond_hessian_blocks(pos, N, kb)
        ref = base + np.bincount(where, weights=np.concatenate([blocks, blocks, -blocks, -blocks]).ravel(),
                                 minlength=len(base))
        assert np.array_equal(data, ref)
    Ks = bonded_hessian_sparse(pos, N, kb, kappa, "harmonic").toarray()
    Kd = bonded_hessian(pos, N, kb, kappa, bending_form="harmonic")
    Kd = Kd[None] if Kd.ndim == 2 else Kd
    for k in range(m):
        blk = slice(3 * N * k, 3 * N * (k + 1))
        np.testing.assert_allclose(Ks[blk, blk], Kd[k], rtol=0, atol=1e-12 * np.abs(Kd).max())


@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
def test_chain_band_blocks_are_the_dense_blocks(kind):
    N, m, reach = 9, 2, 3
    pos = wavy(N, m)
    band = mob.chain_band_blocks(pos, N, kind, reach)
    assert len(band) == reach + 1
    for k in range(m):
        H = mob.mobility_matrix(pos[k * N:(k + 1) * N], kind).reshape(N, 3, N, 3)
        for d, B in enumerate(band):
            for i in range(N - d):
                np.testing.assert_allclose(B[k, i], H[i, :, i + d, :], rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("form,m,N,reach", [("harmonic", 3, 13, 4), ("cosine", 2, 11, 3), ("harmonic", 1, 6, 8)])
def test_banded_product_is_the_dense_local_mobility_times_K(form, m, N, reach):
    """The preconditioner's H_loc K in LAPACK band storage equals the dense product of the
    mobility with the blocks beyond ``reach`` zeroed and the dense Hessian, per filament;
    nothing couples the filaments (reach 8 > N - 1: the whole filament)."""
    from openmm_sedim.engine.linsolve import banded_product

    pos = wavy(N, m)
    K = bonded_hessian_sparse(pos, N, 100.0, 2.0, form)
    ab, kl = banded_product(mob.chain_band_blocks(pos, N, "rpy", reach), K)
    n = 3 * m * N
    full = np.zeros((n, n))
    for j in range(n):
        lo, hi = max(0, j - kl), min(n, j + kl + 1)
        full[lo:hi, j] = ab[2 * kl + np.arange(lo, hi) - j, j]
    Kd = bonded_hessian(pos, N, 100.0, 2.0, bending_form=form).reshape(m, 3 * N, 3 * N)
    ref = np.zeros((n, n))
    for k in range(m):
        H = mob.mobility_matrix(pos[k * N:(k + 1) * N], "rpy").reshape(N, 3, N, 3)
        far = np.abs(np.arange(N)[:, None] - np.arange(N)[None, :]) > reach
        H[far[:, None, :, None] & np.ones((1, 3, 1, 3), dtype=bool)] = 0.0
        blk = slice(3 * N * k, 3 * N * (k + 1))
        ref[blk, blk] = H.reshape(3 * N, 3 * N) @ Kd[k]
    np.testing.assert_allclose(full, ref, rtol=0, atol=1e-13 * np.abs(ref).max())
    assert not np.any(ab[:kl])  # the rows gbtrf fills


def test_gmres_solves_a_nonsymmetric_system_and_reports_failure(rng):
    n = 60
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n)) / math.sqrt(n)
    b = rng.standard_normal(n)
    x, its = gmres(lambda v: A @ v, lambda v: v, b, 1e-12, restart=7)  # forces restarts
    np.testing.assert_allclose(A @ x, b, atol=1e-11)
    assert 7 < its < n
    with pytest.raises(LinearSolveError):
        gmres(lambda v: A @ v, lambda v: v, b, 1e-12, restart=5, max_iter=4)


@pytest.fixture
def long_sim(simulation_factory):
    """One filament of ``N`` beads (RPY, matrix-free product), bent, B = 1000."""

    def make(N, m=1, method="numba", mobility="rpy", bending_form="harmonic"):
        sim = simulation_factory(model=dict(beads=N, filaments=m, field=1000.0, bending_form=bending_form),
                                 initial=dict(separation=30.0) if m > 1 else {},  # refused for one filament
                                 hydrodynamics=dict(method=method, mobility=mobility))
        sim.positions = wavy(N, m)
        return sim

    return make


@pytest.mark.filterwarnings("ignore:the paper's Oseen mobility")
@pytest.mark.parametrize("N,m,mobility,form", [(40, 1, "rpy", "harmonic"), (40, 1, "oseen", "harmonic"),
                                               (25, 3, "rpy", "harmonic"), (30, 1, "free", "harmonic"),
                                               (40, 1, "rpy", "cosine")])
@pytest.mark.parametrize("g", [0.05, 3.0, 80.0])
def test_krylov_solve_equals_direct(long_sim, N, m, mobility, form, g):
    """Same matrix (I + g H_kk K_k), same right-hand side: the Krylov solution is the
    direct one to its residual tolerance (RMS 1e-9 × RMS(rhs), relative error below 1e-7;
    the operator's condition number is at most ~1e3 here)."""
    sim = long_sim(N, m, mobility=mobility, bending_form=form)
    dyn, pos = sim.dynamics, sim.positions
    rhs = dyn.velocity(pos) + np.random.default_rng(3).standard_normal(pos.shape)
    direct, kry = DirectSolver(), KrylovSolver()
    direct.factor(dyn, pos, g)
    kry.factor(dyn, pos, g)
    scale = math.sqrt(float(np.mean(rhs**2)))
    x_d = direct.solve(rhs)
    x_k = kry.solve(rhs, 1e-9 * scale)
    err = math.sqrt(float(np.mean((x_k - x_d) ** 2))) / math.sqrt(float(np.mean(x_d**2)))
    assert err < 1e-7, err
    assert kry.last_iterations <= (1 if mobility == "free" else 40)  # free draining: the preconditioner is exact


def test_auto_picks_krylov_for_long_filaments_without_dense_matrices(long_sim, simulation_factory):
    N = LONG_FILAMENT_BEADS
    sim = simulation_factory(model=dict(beads=N, field=1000.0), run=dict(time=0.2, report_interval=0.2))
    sim.run_until(0.2)
    assert sim.dynamics.matrix_free
    assert sim.integrator.solver.name == "krylov"
    assert sim.dynamics._H_cache[1] is None and sim.dynamics._K_bend is None  # no dense H, no dense K
    short = simulation_factory(model=dict(beads=31))
    assert make_linear_solver(short.dynamics).name == "direct"


def test_rosenbrock_krylov_trajectory_is_as_accurate_as_direct(long_sim):
    """Adaptive Rosenbrock (tol 1e-4) from a bent 60-bead filament to t = 2 by both
    solvers: the same accepted and rejected steps, and the same error against a tight
    reference (ROS34PW2 at 1e-7).  The Krylov solves stop at KRYLOV_SAFETY = 0.1 × tol / h,
    so each step carries a solve error of ≲ 0.1 tol: the two trajectories differ by
    1.6e-5 (ros2, 77 steps) and 2.2e-6 b (ros34pw2, 15 steps), while their errors against
    the reference (7.2e-5, 2.0e-5 b) agree to 0.1 % and 0.6 %.  With KRYLOV_SAFETY = 0.3
    the ros34pw2 error grows by 12 %, with 1.0 by 75 % (ros2: 3 %, 116 %): the bound of
    5 % fails there."""
    sim = long_sim(60)
    sim.integrator = RosenbrockW(0.01, 1e-7, scheme="ros34pw2", linear_solver="direct")
    sim.run_until(2.0)
    ref = sim.positions.copy()
    for scheme in ("ros2", "ros34pw2"):
        out = []
        for ls in ("direct", "krylov"):
            sim = long_sim(60)
            sim.integrator = RosenbrockW(0.01, 1e-4, scheme=scheme, linear_solver=ls)
            sim.run_until(2.0)
            out.append((sim.positions.copy(), sim.integrator.n_accepted, sim.integrator.n_rejected))
        (pd, na_d, nr_d), (pk, na_k, nr_k) = out
        assert (na_d, nr_d) == (na_k, nr_k), scheme
        err_d, err_k = (math.sqrt(float(np.mean((p - ref) ** 2))) for p in (pd, pk))
        assert err_d > 1e-6, scheme  # the reference is tight enough to see the tolerance-1e-4 error
        assert abs(err_k - err_d) < 0.05 * err_d, (scheme, err_d, err_k)
        assert math.sqrt(float(np.mean((pd - pk) ** 2))) < 0.25 * 1e-4, scheme


def test_theta_krylov_step_equals_direct(long_sim):
    """One θ = ½ step with weak noise by both solvers, same seed: equal to 1e-8 relative."""
    out = []
    for ls in ("direct", "krylov"):
        sim = long_sim(50)
        sim.integrator = ThetaMaruyama(0.05, linear_solver=ls)
        sim.noise.amplitude = 1e-3
        p0 = sim.positions.copy()
        new, h = sim.integrator.advance(sim.dynamics, p0, 0.0, noise=sim.noise)
        out.append(new - p0)
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-8 * np.abs(out[0]).max())


def test_unknown_linear_solver_is_refused(long_sim):
    with pytest.raises(ValueError, match="linear_solver"):
        RosenbrockW(linear_solver="lu")
    with pytest.raises(ValueError, match="scheme"):
        RosenbrockW(scheme="ros4")


def test_kept_preconditioner_gives_the_fresh_solution_and_the_rules_fire(long_sim, monkeypatch):
    """The preconditioner kept over a Jacobian update and a change of g changes the solution
    only within the GMRES tolerance (against the dense LU of the new matrix, as above); it is
    rebuilt when the drift passes PRECONDITIONER_MAX_DRIFT, refactored when g leaves
    [g_P/ρ, g_P ρ], rebuilt after a solve over PRECONDITIONER_MAX_ITERATIONS; a translation
    does not count as drift."""
    import openmm_sedim.engine.linsolve as ls

    monkeypatch.setattr(ls, "PRECONDITIONER_MAX_ITERATIONS", 1000)  # the tight solve below is not "slow"
    sim = long_sim(80)
    dyn, p1 = sim.dynamics, sim.positions
    rng = np.random.default_rng(5)
    p2 = p1 + 1e-6 * rng.standard_normal(p1.shape) + np.array([0.0, 0.0, 7.0])  # a small change, moved far
    g = 3.0
    kry = KrylovSolver()
    kry.factor(dyn, p1, g)
    kry.jacobian(dyn, p2)
    kry.refactor(1.5 * g)
    assert (kry.n_band, kry.n_lu) == (1, 1)  # kept: drift below the limit, g within the ratio
    assert kry.drift(1.5 * g) < ls.PRECONDITIONER_MAX_DRIFT
    rhs = dyn.velocity(p2) + rng.standard_normal(p2.shape)
    direct = DirectSolver()
    direct.factor(dyn, p2, 1.5 * g)
    x_d = direct.solve(rhs)
    x_k = kry.solve(rhs, 1e-9 * math.sqrt(float(np.mean(rhs**2))))
    assert math.sqrt(float(np.mean((x_k - x_d) ** 2))) / math.sqrt(float(np.mean(x_d**2))) < 1e-7
    kry.jacobian(dyn, p1 + 5.0)
    assert kry.drift(g) < 1e-10  # round-off of the shift only
    kry.refactor(4.0 * g)  # g/g_P = 4 > ρ = 2: new LU, same band
    assert (kry.n_band, kry.n_lu) == (1, 2)
    kry.jacobian(dyn, p1 + 0.05 * rng.standard_normal(p1.shape))
    assert kry.drift(4.0 * g) > ls.PRECONDITIONER_MAX_DRIFT
    kry.refactor(4.0 * g)
    assert (kry.n_band, kry.n_lu) == (2, 3)
    monkeypatch.setattr(ls, "PRECONDITIONER_MAX_ITERATIONS", 0)
    kry.solve(rhs, 1e-9)
    kry.refactor(4.0 * g)  # same positions and g, but the last solve was slow
    assert (kry.n_band, kry.n_lu) == (3, 4)


@pytest.mark.parametrize("method", ["rosenbrock", "bdf"])
def test_krylov_resume_is_bit_identical(simulation_factory, tmp_path, method):
    """A run cut by a checkpoint (save_checkpoint/load_checkpoint, a new simulation and a new
    integrator) continues bit for bit on the Krylov path: the kept preconditioner (positions
    of H_loc K, g of its LU, the slow flag) is part of the integrator's state."""
    from openmm_sedim.engine.bdf import BDF
    from openmm_sedim.io.checkpoint import load_checkpoint, save_checkpoint

    def make():  # straight + a seeded kick (the benchmark's case): the preconditioner is kept over most steps
        sim = simulation_factory(model=dict(beads=LONG_FILAMENT_BEADS, field=1000.0))
        sim.integrator = BDF(0.01, 1e-4) if method == "bdf" else RosenbrockW(0.01, 1e-4)
        sim.positions = sim.positions + 1e-3 * np.random.default_rng(1).standard_normal(sim.positions.shape)
        return sim

    a = make()
    a.step(45)
    b = make()
    b.step(2)
    for k in range(2, 40):  # cut before a step that uses the kept preconditioner (no new band, no new LU)
        st = b.capture_state()
        counts = (b.integrator.solver.n_band, b.integrator.solver.n_lu)
        ist = st["integrator"]
        # bdf rebuilds its factors at (J_pos, g) on restore: cut where the kept preconditioner is another
        kept = method != "bdf" or ist["precond_g"] != ist["g"] or not np.array_equal(ist["precond_pos"].reshape(-1), ist["J_pos"])
        b.step(1)
        if (b.integrator.solver.n_band, b.integrator.solver.n_lu) == counts and kept:
            break
    assert (b.integrator.solver.n_band, b.integrator.solver.n_lu) == counts and kept
    assert st["integrator"]["precond_pos"] is not None
    p = str(tmp_path / "c.npz")
    save_checkpoint(p, st, "x = 1\n")
    c = make()
    c.restore_state(load_checkpoint(p))
    c.step(45 - k)
    assert np.array_equal(a.positions, c.positions)


def test_run_blocks_covers_every_block_once_on_the_threads():
    """Contiguous ranges of near-equal size, the first in the calling thread; serial below
    THREADED_MIN_BLOCKS blocks or with one thread."""
    import threading

    def ranges(n, threads):
        got = []
        run_blocks(lambda lo, hi: got.append((lo, hi, threading.current_thread() is threading.main_thread())), n, threads)
        return sorted(got)

    assert ranges(10, 3) == [(0, 3, True), (3, 6, False), (6, 10, False)]
    assert ranges(10, 1) == [(0, 10, True)]
    assert ranges(THREADED_MIN_BLOCKS - 1, 4) == [(0, THREADED_MIN_BLOCKS - 1, True)]
    assert [r[:2] for r in ranges(9, 20)] == [(k, k + 1) for k in range(9)]  # at most one range per block


def test_direct_solver_on_threads_gives_the_same_bits(simulation_factory):
    """10 filaments of 31 beads (10 blocks ≥ THREADED_MIN_BLOCKS): with ``threads`` 2 and 3 the
    DirectSolver's products, factors and solves split over threads and equal one thread's bit for bit;
    each block solves I + g H_kk K_k (formed densely here) to a normwise backward error below 1e-15
    (‖M x − b‖ / (‖M‖ ‖x‖ + ‖b‖), measured ≤ 7e-17: round-off, whatever the block's condition, up to 2.4e5 here)."""
    sim = simulation_factory(model=dict(filaments=10, field=195.0))
    dyn = sim.dynamics
    pos = wavy(31, m=10, seed=3)
    rhs = np.random.default_rng(5).standard_normal(pos.shape)
    out = {}
    for threads in (1, 2, 3):
        dyn.threads = threads
        solver = DirectSolver()
        solver.factor(dyn, pos, 0.7)
        out[threads] = solver.solve(rhs)
    assert np.array_equal(out[1], out[2]) and np.array_equal(out[1], out[3])
    H, K = dyn.flexible_blocks(pos)
    for k in range(10):
        M = np.eye(93) + 0.7 * H[k] @ K[k]
        b, x = rhs[31 * k:31 * (k + 1)].ravel(), out[1][31 * k:31 * (k + 1)].ravel()
        backward = np.linalg.norm(M @ x - b) / (np.linalg.norm(M, 2) * np.linalg.norm(x) + np.linalg.norm(b))
        assert backward < 1e-15, (k, backward)
