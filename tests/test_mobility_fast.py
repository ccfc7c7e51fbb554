"""Fast mobility paths against their dense twins (``openmm_sedim.hydro.tensors``).

* numba pair loop vs dense: 1e-12 relative (L2 over all bead velocities).
* FMM vs dense: relative L2 error below the requested ``eps`` (1e-6 and 1e-3).
* Lanczos H^{1/2} z vs the eigen-decomposition square root: within 10·tol; and in
  distribution, y = H^{1/2} z has covariance H (whitened-covariance statistic,
  tolerance 5 standard errors), like the Cholesky route L z.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.linalg import eigh

from openmm_sedim.hydro import tensors as dense
from openmm_sedim.hydro import dispatch
from openmm_sedim.hydro import fmm
from openmm_sedim.hydro import lanczos
from openmm_sedim.hydro import numba_kernels as nk
from helpers import kernel_error
from openmm_sedim.errors import MobilityError

RTOL = 1e-12


def rel_err(x, ref):
    return float(np.linalg.norm(np.asarray(x) - ref) / np.linalg.norm(ref))


def filaments(rng, n_fil=3, n_beads=31, box=8.0):
    """n_fil straight chains (bond b = 1) with random directions and centres in a box."""
    chains = []
    for _ in range(n_fil):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        start = rng.uniform(-box / 2, box / 2, 3)
        chains.append(start + np.arange(n_beads)[:, None] * d)
    return np.concatenate(chains)


def bundle(rng, n_fil, n_beads=31, spacing=5.0, jitter=0.05):
    """Parallel chains along x on a square y–z lattice of the given spacing [b]."""
    k = int(np.ceil(np.sqrt(n_fil)))
    chains = [
        np.c_[np.arange(n_beads, dtype=float), np.full(n_beads, (m // k) * spacing), np.full(n_beads, (m % k) * spacing)]
        for m in range(n_fil)
    ]
    return np.concatenate(chains) + rng.normal(scale=jitter, size=(n_fil * n_beads, 3))


def cloud(rng, n, box):
    """Uniform random beads; at the densities used many pairs overlap (r < 2a = b)."""
    return rng.uniform(0.0, box, size=(n, 3))


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    """Compile / load the numba kernels once, outside the timed assertions."""
    nk.warmup()


@pytest.fixture
def rng():
    return np.random.default_rng(20150105)


CONFIGS = {
    "overlapping_cloud": lambda rng: cloud(rng, 120, 3.0),  # ~4 beads per b³: many r < 2a
    "filaments_3x31": lambda rng: filaments(rng),
    "bundle_4x31": lambda rng: bundle(rng, 4),
    "two_touching": lambda rng: np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),  # r = 2a exactly
    "two_overlapping": lambda rng: np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1]]),
    "one_bead": lambda rng: np.array([[0.1, 0.2, 0.3]]),
}


# --------------------------------------------------------------------------- numba
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_rpy_numba_matches_dense(name, rng):
    pos = CONFIGS[name](rng)
    f = rng.normal(size=pos.shape)
    ref = dense.apply_mobility(pos, f, "rpy")
    assert rel_err(nk.rpy_apply(pos, f), ref) < RTOL


def test_rpy_overlap_cloud_really_overlaps(rng):
    pos = CONFIGS["overlapping_cloud"](rng)
    r = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(len(pos), 1)]
    assert np.count_nonzero(r < 1.0) > 100  # the test above exercises the r < 2a branch


@pytest.mark.parametrize("a,eta", [(0.5, dense.VISCOSITY), (0.8, 0.3), (0.25, 2.0)])
def test_rpy_numba_other_radius_and_viscosity(a, eta, rng):
    pos = cloud(rng, 80, 4.0)
    f = rng.normal(size=pos.shape)
    ref = (dense.rpy_tensor(pos, a=a, eta=eta) @ f.ravel()).reshape(f.shape)
    assert rel_err(nk.rpy_apply(pos, f, a=a, eta=eta), ref) < RTOL


def test_rpy_numba_coincident_beads_is_the_r_to_0_limit(rng):
    # the dense path gives NaN at r = 0 exactly (0/0 in r̂); the numba path uses the
    # limit (1/6πηa) I, which the dense path approaches at tiny r.
    pos = filaments(rng, 1, 10)
    pos_c = np.vstack([pos, pos[3]])
    pos_t = np.vstack([pos, pos[3] + [1e-12, 0.0, 0.0]])
    f = rng.normal(size=pos_c.shape)
    ref = dense.apply_mobility(pos_t, f, "rpy")
    assert rel_err(nk.rpy_apply(pos_c, f), ref) < 1e-10


@pytest.mark.parametrize("name", ["filaments_3x31", "bundle_4x31", "two_touching", "one_bead"])
def test_oseen_numba_matches_dense(name, rng):
    pos = CONFIGS[name](rng)
    f = rng.normal(size=pos.shape)
    ref = dense.apply_mobility(pos, f, "oseen")
    assert rel_err(nk.oseen_apply(pos, f), ref) < RTOL


def test_oseen_numba_other_parameters(rng):
    pos = filaments(rng, 2, 20)
    f = rng.normal(size=pos.shape)
    ref = (dense.oseen_tensor(pos, gamma0=2.5, b=0.7) @ f.ravel()).reshape(f.shape)
    assert rel_err(nk.oseen_apply(pos, f, gamma0=2.5, b=0.7), ref) < RTOL


def test_oseen_coincident_beads_raise(rng):
    pos = filaments(rng, 1, 10)
    pos[7] = pos[2]
    f = rng.normal(size=pos.shape)
    with pytest.raises(ValueError, match="coincides"):
        nk.oseen_apply(pos, f)


@pytest.mark.parametrize("threads", [0, 2, 3])
def test_parallel_kernels_match_serial(rng, threads):
    """The threaded kernels (one buffer per thread, zigzag rows) equal the serial ones
    and the dense reference for any thread count (3 > cores: the partition, not the
    machine, is tested)."""
    pos = cloud(rng, 90, 4.0)
    f = rng.normal(size=pos.shape)
    par = nk.rpy_apply(pos, f, parallel=True, threads=threads)
    assert rel_err(par, nk.rpy_apply(pos, f)) < RTOL
    assert rel_err(par, dense.apply_mobility(pos, f, "rpy")) < RTOL
    pos = filaments(rng)
    f = rng.normal(size=pos.shape)
    assert rel_err(nk.oseen_apply(pos, f, parallel=True, threads=threads), nk.oseen_apply(pos, f)) < RTOL


def test_parallel_oseen_reports_coincident_beads(rng):
    pos = cloud(rng, 40, 3.0)
    pos[9] = pos[4]
    with pytest.raises(ValueError, match="bead 4 coincides"):
        nk.oseen_apply(pos, rng.normal(size=pos.shape), parallel=True, threads=3)


def test_numba_is_linear_and_symmetric(rng):
    # v = H F with H symmetric: u·(H w) = w·(H u)
    pos = cloud(rng, 60, 3.0)
    u, w = rng.normal(size=(2,) + pos.shape)
    assert np.isclose(np.sum(u * nk.rpy_apply(pos, w)), np.sum(w * nk.rpy_apply(pos, u)), rtol=1e-13)


def test_inputs_not_modified_and_readonly_accepted(rng):
    pos = filaments(rng)
    f = rng.normal(size=pos.shape)
    pos0, f0 = pos.copy(), f.copy()
    pos.setflags(write=False)
    f.setflags(write=False)
    for method in ("dense", "numba", "auto"):
        for kind in ("rpy", "oseen", "free"):
            dispatch.mobility_apply(pos, f, kind=kind, method=method)
    nk.rpy_apply(pos, f)
    nk.oseen_apply(pos, f)
    np.testing.assert_array_equal(pos, pos0)
    np.testing.assert_array_equal(f, f0)


def test_non_contiguous_and_integer_input(rng):
    pos = np.asfortranarray(filaments(rng, 2, 10))
    f = np.ones(pos.shape, dtype=np.int64)
    ref = dense.apply_mobility(np.ascontiguousarray(pos), f.astype(float), "rpy")
    assert rel_err(nk.rpy_apply(pos, f), ref) < RTOL
    assert rel_err(nk.rpy_apply(pos[::1, :], f), ref) < RTOL


@pytest.mark.parametrize(
    "call,key",
    [
        (lambda p, f: nk.rpy_apply(p[:, :2], f[:, :2]), "pos"),
        (lambda p, f: nk.rpy_apply(p, f[:-1]), "forces"),
        (lambda p, f: nk.rpy_apply(p, f * np.nan), "forces"),
        (lambda p, f: nk.rpy_apply(p, f, a=-1.0), "a"),
        (lambda p, f: nk.rpy_apply(p, f, eta=0.0), "eta"),
        (lambda p, f: nk.oseen_apply(p, f, gamma0="x"), "gamma0"),
        (lambda p, f: dispatch.mobility_apply(p, f, kind="stokes"), "hydrodynamics.mobility"),
        (lambda p, f: dispatch.mobility_apply(p, f, method="gpu"), "method"),
    ],
)
def test_errors_name_the_argument(call, key, rng):
    pos = filaments(rng, 1, 5)
    f = rng.normal(size=pos.shape)
    with kernel_error(key):
        call(pos, f)


# --------------------------------------------------------------------------- dispatcher
@pytest.mark.parametrize("kind", ["rpy", "oseen", "free"])
@pytest.mark.parametrize("n_fil", [1, 4])  # 31 and 124 beads (both >= AUTO_NUMBA_MIN_BEADS)
def test_dispatcher_methods_agree(kind, n_fil, rng):
    pos = bundle(rng, n_fil)
    f = rng.normal(size=pos.shape)
    ref = dense.apply_mobility(pos, f, kind)
    for method in ("auto", "dense", "numba"):
        assert rel_err(dispatch.mobility_apply(pos, f, kind=kind, method=method), ref) < RTOL, method


def test_auto_threshold_choice(monkeypatch, rng):
    calls = []
    monkeypatch.setattr(nk, "rpy_apply", lambda p, f, **kw: calls.append("numba") or dense.apply_mobility(p, f))
    small = rng.normal(size=(dispatch.AUTO_NUMBA_MIN_BEADS - 1, 3)) * 5
    large = rng.normal(size=(dispatch.AUTO_NUMBA_MIN_BEADS, 3)) * 5
    dispatch.mobility_apply(small, small)
    assert calls == []
    dispatch.mobility_apply(large, large)
    assert calls == ["numba"]


def test_fallback_without_numba_warns_and_uses_dense(monkeypatch, rng):
    monkeypatch.setattr(nk, "HAVE_NUMBA", False)
    monkeypatch.setattr(nk, "_warned_no_numba", False)
    pos = filaments(rng, 3, 31)
    f = rng.normal(size=pos.shape)
    with pytest.warns(RuntimeWarning, match="numba"):
        v = nk.rpy_apply(pos, f)
    assert rel_err(v, dense.apply_mobility(pos, f)) < RTOL
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # auto must go dense silently
        assert rel_err(dispatch.mobility_apply(pos, f, method="auto"), dense.apply_mobility(pos, f)) < RTOL


# --------------------------------------------------------------------------- FMM
@pytest.fixture(scope="module")
def big_bundle():
    """50 filaments × 31 beads = 1550 beads, lattice spacing 5b, plus its dense velocities."""
    rng = np.random.default_rng(7)
    pos = bundle(rng, 50)
    f = rng.normal(size=pos.shape)
    return pos, f, dense.apply_mobility(pos, f, "rpy"), dense.apply_mobility(pos, f, "oseen")


@pytest.mark.parametrize("eps", [1e-3, 1e-6])
def test_fmm_rpy_accuracy_large(eps, big_bundle):
    pytest.importorskip("fmm3dpy")
    pos, f, ref, _ = big_bundle
    assert rel_err(fmm.rpy_apply_fmm(pos, f, eps=eps), ref) < eps


def test_fmm_oseen_accuracy_large(big_bundle):
    pytest.importorskip("fmm3dpy")
    pos, f, _, ref = big_bundle
    assert rel_err(fmm.oseen_apply_fmm(pos, f, eps=1e-6), ref) < 1e-6


@pytest.mark.parametrize("name", ["overlapping_cloud", "filaments_3x31", "two_overlapping", "one_bead"])
def test_fmm_rpy_small_and_overlapping(name, rng):
    pytest.importorskip("fmm3dpy")
    pos = CONFIGS[name](rng)
    f = rng.normal(size=pos.shape)
    ref = dense.apply_mobility(pos, f, "rpy")
    assert rel_err(fmm.rpy_apply_fmm(pos, f, eps=1e-9), ref) < 1e-9
    assert rel_err(dispatch.mobility_apply(pos, f, method="fmm", eps=1e-9), ref) < 1e-9


def test_fmm_overlap_cloud_large(rng):
    # dense cloud (1 bead per b³, ~4 overlapping neighbours per bead) at a size where the
    # FMM tree is used, so the near correction is tested against real far-field output
    pytest.importorskip("fmm3dpy")
    pos = cloud(rng, 1000, 10.0)
    f = rng.normal(size=pos.shape)
    ref = dense.apply_mobility(pos, f, "rpy")
    assert rel_err(fmm.rpy_apply_fmm(pos, f, eps=1e-6), ref) < 1e-6


def test_fmm_coincident_beads(rng):
    pytest.importorskip("fmm3dpy")
    pos = filaments(rng, 1, 10)
    f = rng.normal(size=(11, 3))
    pos_c = np.vstack([pos, pos[3]])
    assert rel_err(fmm.rpy_apply_fmm(pos_c, f, eps=1e-9), nk.rpy_apply(pos_c, f)) < 1e-9
    with pytest.raises(ValueError, match="coincide"):
        fmm.oseen_apply_fmm(pos_c, f)


def test_fmm_bad_eps(rng):
    pytest.importorskip("fmm3dpy")
    pos = filaments(rng, 1, 5)
    with kernel_error("eps"):
        fmm.rpy_apply_fmm(pos, pos, eps=2.0)


def test_fmm_missing_gives_install_hint(monkeypatch, rng):
    import builtins

    real_import = builtins.__import__

    def no_fmm(name, *args, **kwargs):
        if name == "fmm3dpy":
            raise ImportError("No module named 'fmm3dpy'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_fmm)
    pos = filaments(rng, 1, 5)
    with pytest.raises(ImportError, match=r"pip install fmm3dpy"):
        fmm.rpy_apply_fmm(pos, pos)


# --------------------------------------------------------------------------- Lanczos
@pytest.fixture(scope="module")
def rpy_3x31():
    """RPY mobility of 3 filaments × 31 beads (random directions), its eigen-decomposition."""
    rng = np.random.default_rng(11)
    pos = filaments(rng)
    H = dense.rpy_tensor(pos)
    w, U = eigh(H)
    assert w[0] > 0
    return pos, H, w, U


@pytest.mark.parametrize("tol", [1e-4, 1e-6, 1e-9])
def test_lanczos_matches_eigen_sqrt(tol, rpy_3x31, rng):
    pos, H, w, U = rpy_3x31
    sqrtH = (U * np.sqrt(w)) @ U.T
    z = rng.normal(size=pos.shape)
    y, n_iter, err = lanczos.lanczos_sqrt_apply(lambda v: (H @ v.ravel()).reshape(v.shape), z, tol=tol)
    exact = (sqrtH @ z.ravel()).reshape(z.shape)
    assert y.shape == z.shape
    assert err < tol
    assert n_iter < 60
    assert rel_err(y, exact) < 10 * tol


def test_lanczos_with_matrix_free_product(rpy_3x31, rng):
    pos, H, w, U = rpy_3x31
    z = rng.normal(size=pos.shape)
    z0 = z.copy()
    y, _, _ = lanczos.lanczos_sqrt_apply(lambda F: nk.rpy_apply(pos, F), z, tol=1e-8)
    exact = (((U * np.sqrt(w)) @ U.T) @ z.ravel()).reshape(z.shape)
    assert rel_err(y, exact) < 1e-7
    np.testing.assert_array_equal(z, z0)
    # ‖H^{1/2} z‖² = zᵀ H z, per sample
    assert np.isclose(np.sum(y * y), z.ravel() @ H @ z.ravel(), rtol=1e-7)


def test_lanczos_same_covariance_as_cholesky(rpy_3x31):
    """E[y yᵀ] = H, tested on whitened samples w = Λ^{-1/2} Uᵀ y.

    With W = (1/M) Σ w wᵀ and Gaussian y of covariance H exactly, the statistic
    S = M ‖W − I‖²_F / (d(d+1)) has mean 1 and standard deviation ≈ 2/√(d(d+1))
    (≈ 20 % more at d/M = 0.28, measured: 0.0084 at d = 279, M = 1000).  Tolerance:
    5 × 0.0086.  A 5 % scale error in y shifts S by ≈ +0.26, and y = H z by ≈ +3.
    """
    pos, H, w, U = rpy_3x31
    d = len(H)
    M = 1000
    rng = np.random.default_rng(99)
    Z = rng.normal(size=(M, d))

    def stat(Y):
        Wt = (Y @ U) / np.sqrt(w)
        C = Wt.T @ Wt / len(Y)
        return len(Y) * np.sum((C - np.eye(d)) ** 2) / (d * (d + 1))

    sigma = 2.4 / np.sqrt(d * (d + 1))
    Y_lz = np.array([lanczos.lanczos_sqrt_apply(lambda v: H @ v, z, tol=1e-6)[0] for z in Z])
    Y_ch = Z @ np.linalg.cholesky(H).T
    s_lz, s_ch = stat(Y_lz), stat(Y_ch)
    assert abs(s_lz - 1.0) < 5 * sigma, s_lz
    assert abs(s_ch - 1.0) < 5 * sigma, s_ch
    # the statistic has power: a wrong amplitude is far outside the band
    assert stat(1.05 * Y_ch) - 1.0 > 10 * sigma
    # different vectors for the same z, same norms (‖L z‖ ≠ ‖H^{1/2} z‖ in general, but
    # ‖H^{1/2} z‖² = zᵀ H z exactly)
    assert rel_err(Y_lz, Y_ch) > 0.1
    np.testing.assert_allclose(np.sum(Y_lz**2, axis=1), np.einsum("ma,ab,mb->m", Z, H, Z), rtol=1e-5)


def test_lanczos_exact_in_small_krylov_space():
    H = np.diag([4.0, 9.0, 9.0, 4.0])
    z = np.array([1.0, 2.0, -1.0, 0.5])
    y, n_iter, err = lanczos.lanczos_sqrt_apply(lambda v: H @ v, z, tol=1e-12)
    np.testing.assert_allclose(y, np.sqrt(np.diag(H)) * z, rtol=1e-12)
    assert n_iter == 2 and err == 0.0


def test_lanczos_zero_vector_and_errors():
    y, n_iter, err = lanczos.lanczos_sqrt_apply(lambda v: v, np.zeros((3, 3)))
    assert np.all(y == 0) and n_iter == 0
    with kernel_error("tol"):
        lanczos.lanczos_sqrt_apply(lambda v: v, np.ones(3), tol=0.0)
    with kernel_error("max_iter"):
        lanczos.lanczos_sqrt_apply(lambda v: v, np.ones(3), max_iter=0)
    with kernel_error("matvec"):
        lanczos.lanczos_sqrt_apply(lambda v: v[:-1], np.ones(3))


def test_lanczos_indefinite_raises():
    H = np.diag([1.0, -0.5, 2.0])
    with pytest.raises(MobilityError, match="positive definite"):
        lanczos.lanczos_sqrt_apply(lambda v: H @ v, np.ones(3), tol=1e-10)


def test_lanczos_not_converged_warns(rpy_3x31, rng):
    pos, H, w, U = rpy_3x31
    with pytest.warns(RuntimeWarning, match="not converged"):
        _, n_iter, err = lanczos.lanczos_sqrt_apply(lambda v: H @ v, rng.normal(size=len(H)), tol=1e-12, max_iter=3)
    assert n_iter == 3 and err > 1e-12


# ----------------------------------------------------------------------------- dense blocks
def test_rpy_blocks_equal_dense_batch():
    """The numba dense-block builder equals the (batched) NumPy rpy_tensor, overlaps included."""
    from openmm_sedim.hydro.tensors import rpy_tensor
    from openmm_sedim.hydro.numba_kernels import rpy_blocks

    rng = np.random.default_rng(11)
    X = rng.uniform(0, 3.0, size=(4, 17, 3))  # many pairs with r < 2a
    X.setflags(write=False)
    got = rpy_blocks(X)
    want = rpy_tensor(X)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-15)
    for k in range(4):  # batched NumPy path equals the single-set path
        np.testing.assert_allclose(want[k], rpy_tensor(X[k]), rtol=0, atol=1e-15)


def test_dispatch_threads_select_the_parallel_kernel(rng, monkeypatch):
    """``mobility_apply(threads=2)`` (what ``run.threads = 2`` passes) takes the threaded kernel
    from PARALLEL_MIN_BEADS beads on and agrees with one thread; below, the serial kernel (same bits)."""
    small = filaments(rng, n_fil=4)
    large = filaments(rng, n_fil=-(-dispatch.PARALLEL_MIN_BEADS // 31))
    for kind in ("rpy", "oseen"):
        f = rng.normal(size=small.shape)
        one = dispatch.mobility_apply(small, f, kind, "numba", threads=1)
        assert np.array_equal(dispatch.mobility_apply(small, f, kind, "numba", threads=2), one)
        f = rng.normal(size=large.shape)
        one = dispatch.mobility_apply(large, f, kind, "numba", threads=1)
        assert rel_err(dispatch.mobility_apply(large, f, kind, "numba", threads=2), one) < RTOL
    seen = []
    real = nk.rpy_apply
    monkeypatch.setattr(nk, "rpy_apply", lambda p, f, **kw: seen.append(kw["parallel"]) or real(p, f, **kw))
    dispatch.mobility_apply(small, small, "rpy", "numba", threads=2)
    dispatch.mobility_apply(large, large, "rpy", "numba", threads=2)
    assert seen == [False, True]


@pytest.mark.parametrize("kind,method,n,threads", [("rpy", "auto", 31, 1), ("rpy", "numba", 12, 1), ("oseen", "auto", 31, 1),
                                                   ("rpy", "auto", 1200, 2), ("oseen", "numba", 1200, 2),
                                                   ("rpy", "auto", 5, 1), ("rpy", "dense", 31, 1), ("free", "auto", 31, 1)])
def test_mobility_product_has_the_bits_of_mobility_apply(kind, method, n, threads):
    """dispatch.mobility_product (the choices made once, no per-call checks on the numba paths) gives
    mobility_apply's bits on every path, serial and threaded, at radius b/2 and 0.3 b."""
    rng = np.random.default_rng(n)
    pos = np.cumsum(rng.standard_normal((n, 3)), axis=0)
    f = rng.standard_normal((n, 3))
    for radius in (0.5, 0.3):
        if kind == "free" and radius != 0.5:
            continue
        product = dispatch.mobility_product(n, kind, method, radius=radius, threads=threads)
        ref = dispatch.mobility_apply(pos, f, kind=kind, method=method, radius=radius, threads=threads)
        got = product(pos, f)
        assert got.shape == (n, 3) and np.array_equal(got, ref)
        assert not np.shares_memory(got, f)


def test_mobility_product_refuses_unknown_choices():
    with pytest.raises(ValueError, match="unknown mobility 'stokes'"):
        dispatch.mobility_product(31, "stokes")
    with pytest.raises(ValueError, match="unknown mobility method 'gpu'"):
        dispatch.mobility_product(31, "rpy", "gpu")
    with pytest.raises(ValueError, match="radius: must be a positive"):
        dispatch.mobility_product(31, "rpy", radius=-1.0)


def test_threads_zero_means_every_usable_core():
    """One reading of run.threads = 0 for the numba products, the block solver and the sweep's workers."""
    from openmm_sedim.app.sweep import cpu_count
    from openmm_sedim.engine.linsolve import _threads_of

    n = nk.usable_cpus()
    assert nk.resolve_threads(0) == n == cpu_count() and nk.resolve_threads(3) == 3
    assert nk._threads(0) == min(n, nk._numba.config.NUMBA_NUM_THREADS) and nk._threads(1) == 1
    assert _threads_of(type("D", (), {"threads": 0})()) == n and _threads_of(object()) == 1


@pytest.mark.parametrize("preset", [None, "ACTIVE"])
def test_threaded_product_lets_idle_workers_sleep(preset):
    """A threaded product sets OMP_WAIT_POLICY=PASSIVE before numba starts its OpenMP workers, unless
    the environment already has one (fresh interpreters: the variable is read once, at start-up)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if preset:
        env["OMP_WAIT_POLICY"] = preset
    code = ("import os, numpy as np; from openmm_sedim.hydro import numba_kernels as nk; "
            "p = np.random.default_rng(0).random((1200, 3)) * 40; "
            "assert os.environ.get('OMP_WAIT_POLICY') == %r; "
            "nk.rpy_apply(p, np.ones_like(p), parallel=True, threads=2); print(os.environ['OMP_WAIT_POLICY'])" % preset)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == (preset or nk.OMP_WAIT_POLICY)
