"""The overdamped equation of motion dr/dt = H(r)·F(r), evaluated with OpenMM forces.

:class:`Dynamics` is what the integrators see: ``velocity(pos)`` returns H·F,
``stiffness(pos)`` the Hessians of the bonded energy of every flexible filament
(the Jacobian ∂F/∂r that the linearly implicit integrator uses).  Filaments with
``shape = "frozen"`` feel the field plus the bending force of their imposed
shape (NumPy, double precision; no bond term) and move rigidly with the
least-squares fit of their bead velocities; ``shape = "rigid"`` filaments are
constrained rigid bodies coupled to everything through H.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import TYPE_CHECKING, Callable

import numpy as np
import openmm

from openmm_sedim.hydro.numba_kernels import njit
from openmm_sedim.model import kernels
from openmm_sedim.model.forces import FORCE_GROUPS
from openmm_sedim.hydro import tensors as mob
from openmm_sedim.errors import BlowUpError, ConfigError

if TYPE_CHECKING:
    from openmm_sedim.config.params import Mobility, MobilityMethod
    from openmm_sedim.model.build import Model


#: Beads per filament from which nothing builds a dense 3N×3N matrix for it: the
#: implicit integrators solve by preconditioned GMRES (:mod:`openmm_sedim.engine.linsolve`)
#: instead of dense LU, and ``method = "auto"`` refuses frozen/rigid bodies (which need
#: the dense H).  Measured crossover of a whole Rosenbrock step (one filament,
#: B = 1000, ``scripts/bench_scaling.py``): see the README performance table.
LONG_FILAMENT_BEADS = 200


def state_forces(state: openmm.State) -> np.ndarray:
    """The forces of an OpenMM ``State`` as a new float64 array (n, 3), in the context's units
    (the package's reduced units): the array that ``state.getForces(asNumpy=True)`` fills, without
    its ``dir()`` lookup and its unit ``Quantity`` (~20 µs a call; the same values).  Falls back to
    ``getForces`` where the wrapper lacks ``_getVectorAsNumpy``."""
    if hasattr(state, "_getVectorAsNumpy"):
        F = np.empty((state._getNumParticles(), 3), dtype=np.float64)
        state._getVectorAsNumpy(openmm.State.Forces, F)
        return F
    return np.array(state.getForces(asNumpy=True)._value, dtype=np.float64)  # pragma: no cover - older wrappers


def all_finite(x: np.ndarray) -> bool:
    """True when every entry of the float array ``x`` is finite: a NaN or ±inf entry makes the sum of
    the entries NaN or ±inf, so a finite sum proves it (0.7 µs for 93 entries against 1.0 µs for
    ``np.isfinite(x).all()`` and its wrapper), and only a sum that overflows (entries ~1e306) falls
    back to the entrywise test."""
    flat = x.reshape(-1)
    return math.isfinite(float(np.add.reduce(flat))) or bool(np.isfinite(flat).all())


def make_context(system: openmm.System, platform: str = "Reference", threads: int = 1) -> openmm.Context:
    """An OpenMM Context used only to evaluate forces (its integrator is never stepped).

    ``threads`` sets the CPU platform's ``Threads`` property (0 leaves OpenMM's
    default, which honours ``OPENMM_CPU_THREADS``).
    """
    try:
        plat = openmm.Platform.getPlatformByName(platform)
    except Exception:
        names = [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]
        raise ConfigError("run.platform", f"OpenMM platform {platform!r} is not available here; available: {', '.join(names)}") from None
    props = {}
    if platform == "CPU" and threads > 0:
        props["Threads"] = str(threads)
    if platform in ("CUDA", "OpenCL"):
        props["Precision"] = "double" if platform == "CUDA" else "mixed"
    return openmm.Context(system, openmm.VerletIntegrator(1.0), plat, props)


def bonded_hessian(pos: np.ndarray, beads: int, k_bond: float, kappa: float, K_bend: np.ndarray | None = None,
                   bending_form: str = "harmonic") -> np.ndarray:
    """Hessian ∂²U/∂r² of bonds + bending per filament.

    ``pos`` holds whole filaments, shape (m·N, 3); returns (m, 3N, 3N) — or (3N, 3N)
    when ``pos`` is a single filament of shape (N, 3).  ``bending_form`` is
    ``"harmonic"`` (the constant Hessian kron(K, I₃), (3N, 3N), passed as ``K_bend``
    or computed) or ``"cosine"`` (position dependent, from
    :func:`openmm_sedim.model.kernels.cosine_bending_hessian_blocks`; ``K_bend`` unused).
    """
    N = beads
    pos = np.asarray(pos, dtype=np.float64)
    m = len(pos) // N
    if bending_form == "cosine":
        K = np.zeros((m, 3 * N, 3 * N))
        tb = kernels.cosine_bending_hessian_blocks(pos, N, kappa).reshape(m, N - 2, 3, 3, 3, 3)
        K6 = K.reshape(m, N, 3, N, 3)
        j = np.arange(N - 2)
        for a in range(3):  # the 3 × 3 bead pairs of each triplet
            for c in range(3):
                K6[:, j + a, :, j + c, :] += tb[:, :, a, :, c, :].transpose(1, 0, 2, 3)
    elif bending_form == "harmonic":
        if K_bend is None:
            K_bend = np.kron(kernels.bending_matrix(N, kappa), np.eye(3))
        K = np.repeat(K_bend[None], m, axis=0)
    else:
        raise ValueError(f"bending_form must be 'harmonic' or 'cosine', got {bending_form!r}")
    blocks = kernels.bond_hessian_blocks(pos, N, k_bond).reshape(m, N - 1, 3, 3)
    K5 = K.reshape(m, N, 3, N, 3)
    i = np.arange(N - 1)
    K5[:, i, :, i, :] += blocks.transpose(1, 0, 2, 3)
    K5[:, i + 1, :, i + 1, :] += blocks.transpose(1, 0, 2, 3)
    K5[:, i, :, i + 1, :] -= blocks.transpose(1, 0, 2, 3)
    K5[:, i + 1, :, i, :] -= blocks.transpose(1, 0, 2, 3)
    return K[0] if pos.ndim == 2 and m == 1 and len(pos) == N else K


@functools.lru_cache(maxsize=8)
def _hessian_layout(m: int, beads: int, bending_form: str, kappa: float):
    """The fixed CSR pattern of :func:`bonded_hessian_sparse` for m chains of ``beads``:
    (indptr, indices, where, base) with ``where`` the position in the CSR data of every
    entry of the per-call block list (bond blocks, then the cosine triplet blocks) and
    ``base`` the constant harmonic bending part on that pattern (zeros for "cosine")."""
    N = beads
    n = 3 * m * N
    a = np.arange(3)
    i = (np.arange(m)[:, None] * N + np.arange(N - 1)[None, :]).ravel()
    rows, cols = [i, i + 1, i, i + 1], [i, i + 1, i + 1, i]
    if bending_form == "cosine":
        j = (np.arange(m)[:, None] * N + np.arange(N - 2)[None, :]).ravel()
        for p in range(3):
            for q in range(3):
                rows.append(j + p)
                cols.append(j + q)
    br, bc = np.concatenate(rows), np.concatenate(cols)
    r = (3 * br[:, None, None] + a[None, :, None] + 0 * a[None, None, :]).ravel()
    c = (3 * bc[:, None, None] + a[None, None, :] + 0 * a[None, :, None]).ravel()
    keys = r.astype(np.int64) * n + c
    bend = None
    if bending_form == "harmonic":
        bend = harmonic_bending_sparse(m, N, kappa).tocoo()
        keys = np.concatenate([keys, bend.row.astype(np.int64) * n + bend.col])
    uniq, inv = np.unique(keys, return_inverse=True)
    indptr = np.searchsorted(uniq // n, np.arange(n + 1)).astype(np.int32)
    indices = (uniq % n).astype(np.int32)
    where = inv[:len(r)]
    base = np.zeros(len(uniq))
    if bend is not None:
        np.add.at(base, inv[len(r):], bend.data)
    return indptr, indices, where, base


def harmonic_bending_sparse(m: int, beads: int, kappa: float):
    """The constant harmonic bending Hessian of m filaments, block-diagonal kron(I_m, K, I₃), CSR."""
    import scipy.sparse as sp

    K = sp.kron(sp.kron(sp.identity(m, format="csr"), kernels.bending_matrix_sparse(beads, kappa)),
                sp.identity(3), format="csr")
    K.eliminate_zeros()  # scipy's kron stores a nearly dense factor densely (explicit zeros for few beads)
    return K


def bonded_hessian_sparse(pos: np.ndarray, beads: int, k_bond: float, kappa: float, bending_form: str = "harmonic"):
    """Sparse twin of :func:`bonded_hessian`: the block-diagonal Hessian of all filaments in ``pos``
    (m·N, 3) as one (3mN, 3mN) CSR matrix (block bandwidth 2; memory O(mN)); a
    ``scipy.sparse.csr_matrix`` of the arrays of :func:`bonded_hessian_csr`."""
    import scipy.sparse as sp

    data, indices, indptr = bonded_hessian_csr(pos, beads, k_bond, kappa, bending_form)
    n = len(indptr) - 1
    return sp.csr_matrix((data, indices.copy(), indptr.copy()), shape=(n, n))


@njit(cache=True, nogil=True, fastmath=False)
def _harmonic_csr_data(pos, N, k_bond, where, base, data):  # pragma: no cover - compiled
    """data = base + the bond blocks of :func:`~openmm_sedim.model.kernels.bond_hessian_blocks` summed
    onto the CSR pattern at ``where``: the numba twin of the numpy path of :func:`bonded_hessian_csr`
    for the harmonic form, with its bits (the same operations in the same order: the block entries as
    ``bond_hessian_blocks`` forms them, then ``np.bincount``'s sum in the order of the block list, whose
    parts are +K, +K, −K, −K, then + base); 1 µs against 19 µs for one filament of 31 beads."""
    nb = (pos.shape[0] // N) * (N - 1)
    blocks = np.empty((nb, 3, 3))
    k = 0
    for f in range(pos.shape[0] // N):
        for i in range(N - 1):
            a = f * N + i
            r0 = pos[a + 1, 0] - pos[a, 0]
            r1 = pos[a + 1, 1] - pos[a, 1]
            r2 = pos[a + 1, 2] - pos[a, 2]
            length = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            u = (r0 / length, r1 / length, r2 / length)
            s = 1.0 - 1.0 / length
            for p in range(3):
                for q in range(3):
                    uu = u[p] * u[q]
                    blocks[k, p, q] = k_bond * (uu + s * ((1.0 if p == q else 0.0) - uu))
            k += 1
    acc = np.zeros(base.shape[0])
    e = 0
    for part in range(4):
        sign = 1.0 if part < 2 else -1.0
        for k in range(nb):
            for p in range(3):
                for q in range(3):
                    acc[where[e]] += sign * blocks[k, p, q]
                    e += 1
    for j in range(base.shape[0]):
        data[j] = base[j] + acc[j]
    return 0


@njit(cache=True, nogil=True, fastmath=False)
def max_bond_strain(pos, beads):  # pragma: no cover - compiled
    """The largest bond strain |l − b|/b (b = 1) of the chains of ``beads`` beads in ``pos`` (n, 3),
    NaN when a position is NaN (inf when one is infinite and no NaN arises): the numba twin of
    ``kernels.bond_strains(pos, beads).max()`` for the per-step state check (0.3 µs against 4 µs for
    31 beads; equal to round-off, ``tests/test_reliability.py``)."""
    m = 0.0
    for f in range(pos.shape[0] // beads):
        for i in range(f * beads, (f + 1) * beads - 1):
            dx = pos[i + 1, 0] - pos[i, 0]
            dy = pos[i + 1, 1] - pos[i, 1]
            dz = pos[i + 1, 2] - pos[i, 2]
            s = abs(math.sqrt(dx * dx + dy * dy + dz * dz) - 1.0)
            if s > m or s != s:
                m = s
                if s != s:
                    return s
    return m


def bonded_hessian_csr(pos: np.ndarray, beads: int, k_bond: float, kappa: float, bending_form: str = "harmonic"):
    """The CSR arrays (data, indices, indptr) of :func:`bonded_hessian_sparse`, without the scipy
    object (~0.1 ms less a call).  The pattern and the constant harmonic bending part are computed
    once per (m, N, form, κ) (:func:`_hessian_layout`; ``indices`` and ``indptr`` are those cached
    arrays: read only); a call sums the bond (and cosine) blocks into ``data``."""
    if bending_form not in ("harmonic", "cosine"):
        raise ValueError(f"bending_form must be 'harmonic' or 'cosine', got {bending_form!r}")
    N = beads
    pos = np.asarray(pos, dtype=np.float64)
    m = len(pos) // N
    indptr, indices, where, base = _hessian_layout(m, N, bending_form, float(kappa))
    if bending_form == "harmonic" and pos.shape == (m * N, 3) and m * N > 0:
        data = np.empty(len(base))
        _harmonic_csr_data(np.ascontiguousarray(pos), N, float(k_bond), where, base, data)
        return data, indices, indptr
    blocks = kernels.bond_hessian_blocks(pos, N, k_bond)  # (m(N-1), 3, 3)
    parts = [blocks, blocks, -blocks, -blocks]
    if bending_form == "cosine":
        tb = kernels.cosine_bending_hessian_blocks(pos, N, kappa)  # (m(N-2), 3, 3, 3, 3)
        parts += [tb[:, p, :, q, :] for p in range(3) for q in range(3)]
    data = base + np.bincount(where, weights=np.concatenate(parts).ravel(), minlength=len(base))
    return data, indices, indptr


def choose_product(method: str, n_beads: int, n_filaments: int, bodies: bool) -> bool:
    """Whether the product H·F uses the dense matrix (True) or :func:`~openmm_sedim.hydro.dispatch.mobility_apply`.

    ``"auto"`` never builds a dense matrix of :data:`LONG_FILAMENT_BEADS` beads or more:

    * frozen/rigid bodies (``bodies``) need the matrix of all ``n_beads``: an explicit
      ``"numba"``/``"fmm"`` is overridden with a warning, and ``"auto"`` refuses from
      :data:`LONG_FILAMENT_BEADS` beads on (a :class:`ConfigError`: ask for ``method = "dense"``
      to accept the cost);
    * otherwise the method is passed on (``"auto"`` lets ``mobility_apply`` choose: numba
      from :data:`~openmm_sedim.hydro.dispatch.AUTO_NUMBA_MIN_BEADS` beads).  This holds
      for one short filament too: a velocity at new positions costs 0.014 ms by numba
      against 0.5 ms for rebuilding the dense H at 31 beads, and the direct linear
      solve builds its own H_kk only when it forms a Jacobian.
    """
    if method == "dense":
        return True
    if bodies:
        if method != "auto":
            warnings.warn(
                f"hydrodynamics.method = {method!r} is overridden by \"dense\": frozen and rigid filaments "
                f"need the full mobility matrix", RuntimeWarning, stacklevel=4)
        elif n_beads >= LONG_FILAMENT_BEADS:
            mb = (3 * n_beads) ** 2 * 8 / 1e6
            raise ConfigError(
                "hydrodynamics.method",
                f"\"auto\" builds no dense mobility of {LONG_FILAMENT_BEADS} beads or more, but frozen and rigid "
                f"filaments need it ({n_beads} beads: a {3 * n_beads}×{3 * n_beads} matrix of {mb:.0f} MB, built every "
                f"step); set hydrodynamics.method = \"dense\" to accept that, or use flexible filaments")
        return True
    return False


def check_method_available(method: str, mobility: str) -> None:
    """Refuse an explicit mobility method whose optional dependency is missing (before any output)."""
    if method == "fmm" and mobility != "free":
        from openmm_sedim.hydro.fmm import import_fmm3dpy

        try:
            import_fmm3dpy()
        except ImportError as exc:
            raise ConfigError("hydrodynamics.method", f"\"fmm\" is not available: {exc}; or use method = \"numba\"") from None


class Dynamics:
    """Right-hand side of the equation of motion for one model.

    Parameters
    ----------
    model : Model
    context : openmm.Context
        Force evaluator built on ``model.system``.
    mobility : {"rpy", "oseen", "free"}
    method : {"auto", "dense", "numba", "fmm"}
        How the product H·F is computed (dense matrix or the matrix-free paths of
        :mod:`openmm_sedim.hydro`).
    """

    def __init__(self, model: Model, context: openmm.Context, mobility: Mobility = "rpy", method: MobilityMethod = "auto",
                 threads: int = 1):
        if mobility not in mob.MOBILITIES:
            raise ConfigError("hydrodynamics.mobility", f"unknown mobility {mobility!r}; allowed: {', '.join(mob.MOBILITIES)}")
        check_method_available(method, mobility)
        self.model = model
        self.context = context
        self.threads = int(threads)  # of the matrix-free numba product (0: numba's default)
        self.mobility = mobility
        self.method = method
        cfg = model.config.model
        self.k_bond = cfg.bond_stiffness
        self.kappa = cfg.bending
        self.bending_form = cfg.bending_form
        self.radius = model.config.hydrodynamics.radius
        self.B = cfg.field
        self._K_bend: np.ndarray | None = None  # dense kron(K_bend, I3), built on first use (direct solves only)
        self._H_cache: tuple[np.ndarray | None, np.ndarray | None] = (None, None)  # (copy of the positions, dense H at them)
        sl = model.filament_slices()
        self.flexible = [k for k, kind in enumerate(model.kinds) if kind == "flexible"]
        #: The bead indices of the flexible filaments, in order (read only).
        self.flexible_index = (np.concatenate([np.arange(sl[k].start, sl[k].stop) for k in self.flexible])
                               if self.flexible else np.zeros(0, dtype=np.int64))
        self.flexible_index.setflags(write=False)
        self.frozen = [np.arange(sl[k].start, sl[k].stop) for k, kind in enumerate(model.kinds) if kind == "frozen"]
        self.rigid = [np.arange(sl[k].start, sl[k].stop) for k, kind in enumerate(model.kinds) if kind == "rigid"]
        self.n_force_evals = 0
        #: Skip the Yukawa group when no two filaments' bounding boxes come within its cutoff (it is
        #: then exactly zero: the force is cut off there); None without a Yukawa force, and on the
        #: platforms other than Reference, whose neighbour lists make the group cheap (the box test costs
        #: 20 µs for 2–3 filaments, 0.5 ms for 100; the Reference group 145 µs for 3 × 31 beads).
        yukawa = model.n_filaments > 1 and cfg.yukawa_strength > 0 and context.getPlatform().getName() == "Reference"
        self.yukawa_cutoff = cfg.yukawa_cutoff if yukawa else None
        self.n_yukawa_skipped = 0
        self._groups_without_yukawa = sum(1 << g for name, g in FORCE_GROUPS.items() if name != "yukawa")
        self._dense = self._use_dense()
        self._product_of: tuple[int, Callable] | None = None  # (threads, velocity()'s matrix-free product)
        noise = model.config.noise
        #: Variance per unit time of the random displacement of one coordinate
        #: (2D + 2k_BT/γ₀); the adaptive integrator does not resolve deterministic
        #: errors smaller than the random kick of the same step.
        self.noise_variance_rate = 2.0 * (noise.amplitude + noise.kT)

    @property
    def K_bend(self) -> np.ndarray:
        """The constant dense bending Hessian kron(K, I₃), (3N, 3N), built on first use."""
        if self._K_bend is None:
            self._K_bend = np.kron(kernels.bending_matrix(self.model.beads, self.kappa), np.eye(3))
        return self._K_bend

    def _harmonic_K_bend(self):
        return self.K_bend if self.bending_form == "harmonic" else None

    def noise_rms(self, dt: float) -> float:
        """RMS random displacement of one coordinate in a step dt [b]."""
        return (self.noise_variance_rate * dt) ** 0.5

    # ------------------------------------------------------------------ pieces
    def _use_dense(self) -> bool:
        """Dense H for the product?  See :func:`choose_product`."""
        return choose_product(self.method, self.model.n_beads, self.model.n_filaments, bool(self.frozen or self.rigid))

    @property
    def matrix_free(self) -> bool:
        """True when the product H·F builds no dense mobility matrix."""
        return not self._dense

    def set_field(self, B: float) -> None:
        """Change the field strength B in the live context."""
        self.B = float(B)
        self.context.setParameter("B", self.B)

    def forces(self, pos: np.ndarray) -> np.ndarray:
        """Total conservative force on every bead, (n, 3) float64 [κ/b²]."""
        self.context.setPositions(pos)
        self.n_force_evals += 1
        if self.yukawa_cutoff is not None and kernels.cross_filament_gap(pos, self.model.beads) > self.yukawa_cutoff:
            # every cross pair is at r > r_c, where the cut-off force contributes nothing: the same bits
            self.n_yukawa_skipped += 1
            state = self.context.getState(getForces=True, groups=self._groups_without_yukawa)
        else:
            state = self.context.getState(getForces=True)
        F = state_forces(state)
        if self.frozen:
            N = self.model.beads
            fs = self.model.field_scale
            for idx in self.frozen:
                p = pos[idx]
                F[idx] = kernels.bending_forces(p, N, self.kappa, form=self.bending_form) + kernels.field_forces(N, self.B, fs)
        return F

    def mobility_matrix(self, pos: np.ndarray) -> np.ndarray:
        """Dense mobility (3n, 3n) at ``pos`` (the last one is cached, keyed by the positions' values)."""
        cached_pos, H = self._H_cache
        if H is None or cached_pos is None or not np.array_equal(cached_pos, pos):
            H = mob.mobility_matrix(pos, self.mobility, self.radius)
            self._H_cache = (np.array(pos, dtype=np.float64), H)
        return H

    def apply_mobility(self, pos: np.ndarray, F: np.ndarray) -> np.ndarray:
        """H(pos)·F for forces (n, 3)."""
        if self.mobility == "free":
            return F.copy()
        if self._dense:
            return (self.mobility_matrix(pos) @ F.reshape(-1)).reshape(F.shape)
        from openmm_sedim.hydro.dispatch import mobility_apply

        return mobility_apply(pos, F, kind=self.mobility, method=self.method, radius=self.radius, threads=self.threads)

    def _check_finite(self, values: np.ndarray, what: str) -> None:
        """Raise ``BlowUpError("nan")`` naming the first filament with a non-finite entry.

        The driver does not know the time here: the error carries ``time = nan`` and
        :class:`~openmm_sedim.engine.simulation.SedimentationSimulation` replaces it
        with the time of the last good state.
        """
        if all_finite(values):
            return
        ok = np.isfinite(values)
        bead = int(np.flatnonzero(~ok.all(axis=1))[0])
        k = int(self.model.filament_index[bead])
        raise BlowUpError("nan", f"the {what} of bead {bead} are NaN or infinite", math.nan, k)

    def velocity(self, pos: np.ndarray) -> np.ndarray:
        """Bead velocities dr/dt, (n, 3) float64 [b/(γ₀b³/κ)].

        Non-finite forces or velocities raise :class:`BlowUpError` (cause ``"nan"``)
        naming the filament, on every mobility path (dense, numba, FMM).
        """
        F = self.forces(pos)
        self._check_finite(F, "forces")
        v = self._velocity(pos, F)
        self._check_finite(v, "velocities")
        return v

    def _velocity(self, pos: np.ndarray, F: np.ndarray) -> np.ndarray:
        if not (self.frozen or self.rigid):
            if self._dense or self.mobility == "free":
                return self.apply_mobility(pos, F)
            # apply_mobility's product with its choices made once and without its per-call checks (F is
            # checked by velocity(), and non-finite positions give non-finite forces): the same bits
            if self._product_of is None or self._product_of[0] != self.threads:
                from openmm_sedim.hydro.dispatch import mobility_product

                self._product_of = (self.threads, mobility_product(self.model.n_beads, self.mobility, self.method,
                                                                   radius=self.radius, threads=self.threads))
            return self._product_of[1](np.asarray(pos, dtype=np.float64), F)
        from openmm_sedim.engine import rigid

        H = self.mobility_matrix(pos)
        if self.rigid:
            v = rigid.constrained_rigid_velocities(pos, F, H, self.rigid)
        else:
            v = (H @ F.reshape(-1)).reshape(F.shape)
        if self.frozen:
            for idx in self.frozen:
                v[idx] = rigid.rigid_body_fit(pos[idx], v[idx])[2]
        return v

    def filament_mobility(self, pos: np.ndarray, k: int) -> np.ndarray:
        """Self-mobility block H_kk (3N, 3N) of filament k."""
        if self.model.n_filaments == 1:
            return self.mobility_matrix(pos)
        s = self.model.filament_slices()[k]
        return mob.mobility_matrix(pos[s], self.mobility, self.radius)

    def stiffness(self, pos: np.ndarray, k: int) -> np.ndarray:
        """Hessian of the bonded energy of filament k, (3N, 3N)."""
        s = self.model.filament_slices()[k]
        return bonded_hessian(pos[s], self.model.beads, self.k_bond, self.kappa, self._harmonic_K_bend(), self.bending_form)

    def flexible_mobility(self, pos: np.ndarray) -> np.ndarray:
        """Self-mobility blocks H_kk of all flexible filaments, (n_flexible, 3N, 3N), batched."""
        N = self.model.beads
        x = np.asarray(pos, dtype=np.float64).reshape(self.model.n_filaments, N, 3)[self.flexible]
        if self.model.n_filaments == 1 and (self._dense or self.mobility != "rpy"):
            return self.mobility_matrix(pos)[None]  # the dense product's cached matrix
        if self.mobility == "rpy" and self.method != "dense":
            from openmm_sedim.hydro.numba_kernels import rpy_blocks

            return rpy_blocks(x, a=self.radius)
        return mob.mobility_matrix(x, self.mobility, self.radius)

    def flexible_blocks(self, pos: np.ndarray):
        """Self-mobility blocks H_kk and dense bonded Hessians K_k of all flexible filaments.

        Returns two arrays of shape (n_flexible, 3N, 3N), computed batched (no loop
        over filaments).
        """
        N = self.model.beads
        x = np.asarray(pos, dtype=np.float64).reshape(self.model.n_filaments, N, 3)[self.flexible]
        K = bonded_hessian(x.reshape(-1, 3), N, self.k_bond, self.kappa, self._harmonic_K_bend(), self.bending_form)
        return self.flexible_mobility(pos), K
