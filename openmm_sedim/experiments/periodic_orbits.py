"""Relative periodic orbits of one sedimenting filament: shapes periodic in a moving, rotating frame.

A state of the runs that is time-periodic in the co-moving, co-rotating frame is a
*relative periodic orbit* (RPO): after one period T the shape is the initial one,
rotated about z by φ and translated by Δ,

    Φ_T(x) = R_φ x + Δ,        x centred (Σ x_i = 0),

with Φ_t the flow of dr/dt = v(r) = H(r)·F(r) (the velocity of
:class:`~openmm_sedim.experiments.relative_equilibria.RelativeEquilibriumProblem`) and
R_φ the rotation about z.  Relative equilibria are the special case of any T with
φ = ωT, Δ = VT; RPOs are born at their Hopf points.

**Shooting.**  Unknowns u = (x (3N), T, φ, Δ (3)) — 3N + 5 — and the 3N equations
above plus five phase conditions that pick one orbit point of the family generated
by the symmetries and the time shift: the centroid at the origin (3),
⟨ẑ × x_ref, x⟩ = 0 (no rotation about z relative to a reference x_ref, 1) and
⟨ẋ_ref, x − x_ref⟩ = 0 (no shift along the orbit, 1; ẋ_ref = v(x_ref) with the
translations and the rotation projected out).  The reference is the previous orbit
of a continuation (or the initial guess).  The flow is integrated in a frame
translating with the constant velocity c = Δ_ref/T_ref (exact: the dynamics is
translation invariant), so the positions stay O(L) and a relative tolerance means the
same on the shape at every time.

**Newton–Krylov.**  ∂Φ_T/∂x (the monodromy matrix M, 3N × 3N) costs 3N integrations
over a period by differences — 93 at N = 31, each a few seconds — but it is
numerically of very low rank: the filament is strongly dissipative and every mode
but a handful decays by many orders of magnitude over one period (at the Hopf point
of N = 31 the third Floquet multiplier is 5·10⁻¹²).  So Newton's linear systems
are solved by right-preconditioned GMRES (:func:`openmm_sedim.engine.linsolve.gmres`)
on J·δu with M·δx by a forward difference of the flow (one integration per product)
and the preconditioner the exact Jacobian without M (dense, cheap: −R_φ plus the
bordering columns and phase rows): J·P⁻¹ = I + (low rank), and GMRES converges in
about as many iterations as there are non-negligible multipliers plus the group
directions (≈ 10 at N = 31).  ``continuation.newton`` is the Newton iteration.

**Integration.**  :func:`scipy.integrate.solve_ivp` (``BDF`` by default) with the
analytic Jacobian −H·K (mobility times the bonded Hessian; the ∂H/∂r·F term is left
out, which costs Newton iterations inside the integrator, not accuracy) — of BDF, Radau
and the package's ROS34PW2 at tight tolerances BDF reached a given accuracy of the
period map fastest; ``rtol`` = ``atol`` = ``tolerance``.  The error of the period map, and so the attainable
residual, is set by that tolerance.

**Floquet multipliers.**  The linearised period map L = R_{−φ} M has the
trivial multipliers of the symmetry group and the time shift: 1 on the z
translation, e^{±iφ} on the horizontal ones, 1 on the rotation (up to a translation)
and 1 on the flow direction.  Their span is L-invariant, so the non-trivial
multipliers are the eigenvalues of L on the quotient: Qᵀ L Q with Q an orthonormal
basis of the orthogonal complement of those five directions (Arnoldi for the
leading ones, each product one integration).  The orbit is stable when all of them lie inside the unit circle.

**Symmetric orbits.**  The dynamics is also equivariant under reflections through vertical planes
(and, for a filament, the bead reversal i ↔ N − 1 − i).  An orbit that does not rotate may have a
spatio-temporal symmetry: half a period later the shape is its mirror image, Φ_{T/2}(x) = R_φ S x + Δ
with S x = (M x_{perm[i]})_i, M = diag(1, −1, 1) (and perm the reversal or the identity), R_φ S the
reflection through the vertical plane at the angle φ/2.  With ``symmetry = (M, perm)`` the shooting
solves exactly that — the same unknowns and phase conditions, T the half period and φ the mirror
plane — so the orbit is non-rotating by construction ((R_φ S)² = I) and costs half a period per
integration (:meth:`RelativePeriodicOrbitProblem.full_orbit` gives the whole orbit).  Its Floquet
multipliers λ are those of the half map A = (R_φ S)⁻¹ ∂Φ_{T/2}, the full ones μ = λ².  A perturbation
that is odd under S has λ < 0: a real λ crossing −1 is where the symmetric family loses stability to
a pair of orbits that break S — a symmetry-breaking pitchfork of orbits, the onset of rotation when
S reverses the sense of rotation (a reflection does) — cleanly apart from the trivial multipliers
(quotiented out as above; on A they are ±1).  :func:`mirror_guess` builds the symmetric unknowns
from a whole orbit and says how far it is from symmetric.

**Helix.**  The centroid after k periods is g^k(0) for the screw motion
g(x) = R_φ x + Δ.  A screw motion about z is a rotation about a vertical axis
through p = (I − R_φ)⁻¹ Δ_⊥ (2-D) plus the shift Δ_z: the points lie on a helix of
radius |p| = |Δ_⊥| / (2 |sin(φ/2)|) (|(I − R_φ) w| = 2|sin(φ/2)| |w| in the plane)
and pitch 2π|Δ_z|/|φ| (Δ_z per turn φ).  φ is the unwrapped rotation of the orbit,
not φ mod 2π (the winding is kept by continuity from the Hopf point or the guess).

Units: b = κ = γ₀ = 1; T [γ₀b³/κ], φ [rad], Δ [b].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.integrate import solve_ivp

from openmm_sedim.config.params import Mobility
from openmm_sedim.engine.linsolve import gmres
from openmm_sedim.errors import BlowUpError
from openmm_sedim.experiments.continuation import newton
from openmm_sedim.experiments.helix import helix_angles
from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem, _cross_z

__all__ = ["RelativePeriodicOrbit", "RelativePeriodicOrbitProblem", "helix_geometry", "rotation_z",
           "screw_axis", "filament_orbit_problem", "guess_from_state", "orbit_from_run", "ORBIT_COLUMNS", "orbit_row",
           "OrbitBranch", "hopf_orbit", "continue_orbits", "MIRROR_Y", "filament_symmetries", "mirror_guess",
           "critical_reflected_multiplier", "OrbitPitchfork", "locate_orbit_pitchfork",
           "PITCHFORK_FD_STEP"]

#: Default Newton tolerance: max-norm of the shooting residual [b].  The period map itself
#: is accurate to ~10⁻⁹ b at the default integration tolerance (measured, N = 31).
TOLERANCE = 1e-8

#: |φ| [rad] below which an orbit does not rotate (the shooting resolves φ to ~10⁻¹⁰).
ROTATION_TOL = 1e-8


#: Convergence of the Arnoldi multipliers (absolute, |μ| units; :meth:`RelativePeriodicOrbitProblem.floquet`):
#: also about their noise, that of the difference quotients of the flow.
FLOQUET_RTOL = 1e-6

#: Difference step [b] of the Floquet multipliers that locate an orbit pitchfork (:func:`locate_orbit_pitchfork`,
#: central differences).  N = 31, B = 7962.8, T/2 = 407, integration tolerance 10⁻¹¹: forward differences have
#: an error of first order in the step (−6·10⁻⁵ at 10⁻⁴ b, −7·10⁻⁴ at 10⁻³ b: 0.02 and 0.25 in B) and a noise
#: ~ the integration error / step (~2·10⁻⁵ at 10⁻⁵ b); central ones at 10⁻³ b are within ~10⁻⁶ of the limit
#: (−0.9999666, −0.9999757, −0.9999835 at 10⁻⁴, 10⁻³, 3·10⁻³ b: the noise at 10⁻⁴ b, the h² error at 3·10⁻³ b).
PITCHFORK_FD_STEP = 1e-3


def rotation_z(phi: float) -> np.ndarray:
    """The 3 × 3 rotation about z by φ [rad]."""
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def helix_geometry(rotation: float, drift) -> dict:
    """Pitch, radius and both helix angles of the centroid path of an RPO (module docstring).

    ``rotation`` φ [rad] and ``drift`` Δ (3,) [b] per period: pitch = 2π|Δ_z|/|φ|,
    radius = |Δ_⊥| / (2|sin(φ/2)|), angles [degrees] as in
    :func:`openmm_sedim.experiments.helix.helix_angles` (tan α = pitch/(2πR) and pitch/R).
    NaN where undefined: |φ| or |sin(φ/2)| below :data:`ROTATION_TOL` (a straight path; an orbit
    with a reflection symmetry has φ = 0 exactly, its computed φ is ~10⁻¹¹).
    """
    d = np.asarray(drift, dtype=np.float64)
    dperp = math.hypot(d[0], d[1])
    if abs(rotation) < ROTATION_TOL or abs(math.sin(0.5 * rotation)) < ROTATION_TOL:
        return {"pitch": math.nan, "radius": math.nan, "alpha_2piR": math.nan, "alpha_R": math.nan}
    pitch = 2.0 * math.pi * abs(d[2]) / abs(rotation)
    radius = dperp / (2.0 * abs(math.sin(0.5 * rotation)))
    ang = helix_angles(radius, 0.0, pitch, 0.0) if radius > 0 else {"alpha_2piR": 90.0, "alpha_R": 90.0}
    return {"pitch": pitch, "radius": radius, "alpha_2piR": ang["alpha_2piR"], "alpha_R": ang["alpha_R"]}


def screw_axis(rotation: float, drift) -> np.ndarray:
    """The point p (x, y) of the vertical axis of the screw motion x ↦ R_φ x + Δ: (I − R_φ) p = Δ_⊥."""
    c, s = math.cos(rotation), math.sin(rotation)
    d = np.asarray(drift, dtype=np.float64)
    return np.linalg.solve(np.array([[1.0 - c, s], [-s, 1.0 - c]]), d[:2])


@dataclass(frozen=True)
class RelativePeriodicOrbit:
    """A converged relative periodic orbit.

    Attributes
    ----------
    B : float  field strength (the problem's parameter)
    positions : ndarray (N, 3)  the shape at t = 0, centroid at the origin [b]
    period : float  T [γ₀b³/κ]
    rotation : float  φ, rotation about z per period (unwrapped) [rad]
    drift : ndarray (3,)  Δ, centroid displacement per period [b]
    residual : float  max-norm of the shooting residual [b]
    iterations : int  Newton iterations
    multipliers : ndarray complex or None  the leading non-trivial Floquet multipliers, by decreasing |μ|
    """

    B: float
    positions: np.ndarray
    period: float
    rotation: float
    drift: np.ndarray
    residual: float
    iterations: int
    multipliers: np.ndarray | None = field(default=None, compare=False)

    @property
    def max_multiplier(self) -> float:
        """Largest |μ| of the non-trivial multipliers (NaN before :meth:`RelativePeriodicOrbitProblem.floquet`)."""
        return float(np.abs(self.multipliers[0])) if self.multipliers is not None and len(self.multipliers) else math.nan

    @property
    def stable(self) -> bool:
        return self.max_multiplier < 1.0

    @property
    def helix(self) -> dict:
        return helix_geometry(self.rotation, self.drift)


class RelativePeriodicOrbitProblem:
    """Shooting for relative periodic orbits of dx/dt = v(x; B), x (N, 3), equivariant under
    translations and rotations about z (see the module docstring).

    Parameters
    ----------
    velocity : callable (x (N, 3), B) → v (N, 3)
    beads : int  N
    stiff_jacobian : callable (x (N, 3), B) → (3N, 3N) or None
        An approximation of ∂v/∂x for the implicit integrator (None: its own differences).
    tolerance : float  ``rtol`` = ``atol`` of the integration [b]
    method : str  :func:`scipy.integrate.solve_ivp` method (``"BDF"`` or ``"Radau"``)
    fd_step : float  length of the perturbation in the difference quotients of the flow [b]
    krylov_rtol : float  GMRES stops at ‖J δu − b‖ ≤ krylov_rtol ‖b‖
    symmetry : (M (3, 3), perm (N,) or None) or None
        A spatio-temporal symmetry S x = (M x_{perm[i]})_i (M orthogonal, keeping z: a reflection through
        a vertical plane; perm a bead relabelling, e.g. the reversal i ↔ N − 1 − i) of the orbits sought:
        the equations become Φ_T(x) = R_φ S x + Δ — T is then the *half* period, and R_φ S (a reflection
        through the vertical plane at the angle φ/2 when det M = −1) replaces the rotation, so φ picks the
        mirror plane and the whole orbit (:meth:`full_orbit`) does not rotate (see "Symmetric orbits" in
        the module docstring).  None: the plain RPO Φ_T(x) = R_φ x + Δ.
    """

    def __init__(self, velocity: Callable, beads: int, stiff_jacobian: Callable | None = None,
                 tolerance: float = 1e-11, method: str = "BDF", fd_step: float = 1e-5, krylov_rtol: float = 1e-7,
                 symmetry: tuple | None = None):
        self._velocity = velocity
        self.symmetry = None
        if symmetry is not None:
            M, perm = symmetry
            M = np.asarray(M, dtype=np.float64)
            perm = np.arange(beads) if perm is None else np.asarray(perm, dtype=np.intp)
            if M.shape != (3, 3) or not np.allclose(M @ M.T, np.eye(3), atol=1e-12) or abs(M[2, 2] - 1.0) > 1e-12:
                raise ValueError("symmetry: M must be an orthogonal 3 x 3 matrix that keeps z (M[2, 2] = 1)")
            if sorted(perm.tolist()) != list(range(beads)):
                raise ValueError(f"symmetry: perm must be a permutation of range({beads})")
            self.symmetry = (M, perm)
        self._jac = stiff_jacobian
        self.beads = int(beads)
        self.size = 3 * self.beads + 5
        self.tolerance = float(tolerance)
        self.method = method
        self.fd_step = float(fd_step)
        self.krylov_rtol = float(krylov_rtol)
        self.n_flows = 0  # integrations over a period so far (the cost unit)
        self.last_krylov_iterations: list = []
        self._ref_cache: tuple[Any, Any] = (None, None)

    # ------------------------------------------------------------------ packing
    def pack(self, positions, period: float, rotation: float, drift) -> np.ndarray:
        return np.concatenate([np.asarray(positions, dtype=np.float64).reshape(-1), [float(period), float(rotation)],
                               np.asarray(drift, dtype=np.float64)])

    def unpack(self, u: np.ndarray):
        """(positions (N, 3), T, φ, Δ (3,)) of u (views)."""
        n = 3 * self.beads
        return u[:n].reshape(self.beads, 3), float(u[n]), float(u[n + 1]), u[n + 2:n + 5]

    def image(self, x: np.ndarray, phi: float) -> np.ndarray:
        """R_φ S x (N, 3) of positions x (N, 3) (S the identity without ``symmetry``)."""
        x = np.asarray(x, dtype=np.float64).reshape(self.beads, 3)
        if self.symmetry is not None:
            M, perm = self.symmetry
            x = x[perm] @ M.T
        return x @ rotation_z(phi).T

    def image_inverse(self, y: np.ndarray, phi: float) -> np.ndarray:
        """(R_φ S)⁻¹ y (N, 3)."""
        y = np.asarray(y, dtype=np.float64).reshape(self.beads, 3) @ rotation_z(phi)
        if self.symmetry is None:
            return y
        M, perm = self.symmetry
        out = np.empty_like(y)
        out[perm] = y @ M
        return out

    def _image_matrix(self, phi: float) -> np.ndarray:
        """The 3N × 3N matrix of x ↦ R_φ S x."""
        R = rotation_z(phi)
        if self.symmetry is None:
            return np.kron(np.eye(self.beads), R)
        M, perm = self.symmetry
        A = np.zeros((3 * self.beads, 3 * self.beads))
        for i, j in enumerate(perm):
            A[3 * i:3 * i + 3, 3 * j:3 * j + 3] = R @ M
        return A

    def full_orbit(self, orbit: RelativePeriodicOrbit) -> RelativePeriodicOrbit:
        """The whole orbit of a symmetric half orbit (``symmetry`` given): period 2T, no rotation (φ = 0
        exactly), drift Δ + R_φ M Δ (Φ_{2T}(x) = (R_φ S)² x + R_φ M Δ + Δ, and (R_φ S)² = I for a
        reflection), multipliers λ² (by decreasing |μ|).  Without ``symmetry``: the orbit itself."""
        if self.symmetry is None:
            return orbit
        M = self.symmetry[0]
        if not np.allclose(M @ M, np.eye(3), atol=1e-12):
            raise ValueError("full_orbit: the symmetry is not an involution (M² ≠ I)")
        g = rotation_z(orbit.rotation) @ M
        if not np.allclose(g @ g, np.eye(3), atol=1e-9):  # R_φ M a reflection: (R_φ M)² = I
            raise ValueError("full_orbit: R_φ M is not an involution (M must be a reflection)")
        mu = None
        if orbit.multipliers is not None:
            mu = np.asarray(orbit.multipliers) ** 2
            mu = mu[np.argsort(-np.abs(mu), kind="stable")]
        return RelativePeriodicOrbit(orbit.B, orbit.positions, 2.0 * orbit.period, 0.0, orbit.drift + g @ orbit.drift,
                                     orbit.residual, orbit.iterations, mu)

    def orbit(self, u: np.ndarray, B: float, residual: float = math.nan, iterations: int = 0) -> RelativePeriodicOrbit:
        x, T, phi, d = self.unpack(u)
        return RelativePeriodicOrbit(float(B), x.copy(), T, phi, d.copy(), residual, iterations)

    # ------------------------------------------------------------------ the flow
    def velocity(self, x: np.ndarray, B: float) -> np.ndarray:
        return self._velocity(np.asarray(x, dtype=np.float64).reshape(self.beads, 3), B)

    def flow(self, x: np.ndarray, T: float, B: float, frame=None, samples: int = 0):
        """Φ_T(x) (N, 3), integrated in the frame translating with ``frame`` (3,) (default 0).

        With ``samples`` > 0 also returns the times and positions (samples + 1, N, 3) at
        T·k/samples (lab frame).
        """
        c = np.zeros(3) if frame is None else np.asarray(frame, dtype=np.float64)
        N = self.beads

        def fun(t, y):
            return (self._velocity(y.reshape(N, 3), B) - c).reshape(-1)

        options: dict = {}
        if self._jac is not None:
            options["jac"] = lambda t, y: self._jac(y.reshape(N, 3), B)
        t_eval = np.linspace(0.0, T, samples + 1) if samples else None
        sol = solve_ivp(fun, (0.0, T), np.asarray(x, dtype=np.float64).reshape(-1), method=self.method,
                        rtol=self.tolerance, atol=self.tolerance, t_eval=t_eval, **options)
        self.n_flows += 1
        if not sol.success:
            raise RuntimeError(f"integration over T = {T:g} at B = {B:g} failed: {sol.message}")
        end = sol.y[:, -1].reshape(N, 3) + c * T
        if not samples:
            return end
        path = sol.y.T.reshape(-1, N, 3) + sol.t[:, None, None] * c
        return end, sol.t, path

    # ------------------------------------------------------------------ the equations
    def _reference(self, ref: np.ndarray, B: float):
        """(x_ref centred, ẑ × x_ref / ‖·‖, time-phase direction / ‖·‖, frame velocity) of a reference u
        at field B (the time-phase direction is the velocity v(x_ref; B), so it depends on B: with B an
        unknown the reference B must stay fixed, see :meth:`solve_extended`)."""
        key = (float(B), ref.tobytes())
        if self._ref_cache[0] != key:
            x, T, _, d = self.unpack(ref)
            x = x - x.mean(axis=0)
            rot = _cross_z(x).reshape(-1)
            G = self._group_basis(x)
            w = self.velocity(x, B).reshape(-1)
            w = w - G @ (G.T @ w)
            self._ref_cache = (key, (x, rot / np.linalg.norm(rot), w / np.linalg.norm(w), np.asarray(d) / T))
        return self._ref_cache[1]

    def _group_basis(self, x: np.ndarray) -> np.ndarray:
        """Orthonormal basis (3N, 4) of the translations and the rotation ẑ × x of a centred shape x."""
        G = np.zeros((3 * self.beads, 4))
        for c in range(3):
            G[c::3, c] = 1.0
        G[:, 3] = _cross_z(x - x.mean(axis=0)).reshape(-1)
        return np.linalg.qr(G)[0]

    def _phase(self, x: np.ndarray, xr: np.ndarray, rot: np.ndarray, tdir: np.ndarray) -> np.ndarray:
        return np.concatenate([x.mean(axis=0), [rot @ x.reshape(-1), tdir @ (x - xr).reshape(-1)]])

    def residual(self, u: np.ndarray, B: float, ref: np.ndarray, end: np.ndarray | None = None,
                 ref_B: float | None = None) -> np.ndarray:
        """Φ_T(x) − R_φ S x − Δ (3N), then the five phase conditions ([b]).  ``end``: Φ_T(x) if known;
        ``ref_B``: the field of the reference's phase conditions (default B)."""
        x, T, phi, d = self.unpack(u)
        xr, rot, tdir, c = self._reference(ref, B if ref_B is None else ref_B)
        if end is None:
            end = self.flow(x, T, B, c)
        F = end - self.image(x, phi) - d
        return np.concatenate([F.reshape(-1), self._phase(x, xr, rot, tdir)])

    def linearization(self, u: np.ndarray, B: float, ref: np.ndarray, end: np.ndarray, with_B: bool = False,
                      ref_B: float | None = None):
        """(apply, P) for Newton–Krylov: apply(δu) = J δu (δu of length n, or n + 1 with δB when
        ``with_B``) by a forward difference of the flow, P the dense Jacobian without the
        monodromy term (the preconditioner, (n, n)); ``ref_B`` as in :meth:`residual`."""
        N, n = self.beads, 3 * self.beads
        x, T, phi, d = self.unpack(u)
        xr, rot, tdir, c = self._reference(ref, B if ref_B is None else ref_B)
        vT = self.velocity(end, B).reshape(-1)
        dphi = -_cross_z(self.image(x, phi)).reshape(-1)
        P = np.zeros((self.size, self.size))
        P[:n, :n] = -self._image_matrix(phi)
        P[:n, n] = vT
        P[:n, n + 1] = dphi
        P[:n, n + 2:] = -np.tile(np.eye(3), (N, 1))
        P[n:n + 3, :n] = np.tile(np.eye(3), (1, N)) / N
        P[n + 3, :n] = rot
        P[n + 4, :n] = tdir
        scale = max(1.0, float(np.linalg.norm(x)))

        def apply(du):
            dx = du[:n]
            dB = float(du[-1]) if with_B else 0.0
            size = math.sqrt(float(dx @ dx) + (dB / max(abs(B), 1.0)) ** 2 * scale ** 2)
            out = P @ du[:self.size]
            if size > 0.0:
                h = self.fd_step / size
                moved = self.flow(x + h * dx.reshape(N, 3), T, B + h * dB, c)
                out[:n] += ((moved - end) / h).reshape(-1)
            return out

        return apply, P

    def newton_solver(self, u: np.ndarray, B: float, ref: np.ndarray, end: np.ndarray):
        """The function b ↦ δu with J δu ≈ b (right-preconditioned GMRES)."""
        from scipy.linalg import lu_factor, lu_solve

        apply, P = self.linearization(u, B, ref, end)
        lu = lu_factor(P)

        def solve(b):
            x, its = gmres(apply, lambda v: lu_solve(lu, v), b, self.krylov_rtol * float(np.linalg.norm(b)),
                           restart=60, max_iter=60)
            self.last_krylov_iterations.append(its)
            return x

        return solve

    def solve(self, u0: np.ndarray, B: float, ref: np.ndarray | None = None, tol: float = TOLERANCE,
              maxiter: int = 12) -> RelativePeriodicOrbit:
        """Newton–Krylov from u0 at fixed B (``ref`` defaults to u0).  Raises RuntimeError if not converged."""
        ref = np.array(u0, dtype=np.float64) if ref is None else np.asarray(ref, dtype=np.float64)
        cache: dict = {}

        def fun(u):
            x, T, _, _ = self.unpack(u)
            try:
                end = self.flow(x, T, B, self._reference(ref, B)[3])
            except (BlowUpError, RuntimeError):  # a wild Newton step: the step is halved
                return np.full(self.size, np.nan)
            cache["u"], cache["end"] = u.copy(), end
            return self.residual(u, B, ref, end)

        def jac(u):
            end = cache["end"] if np.array_equal(cache.get("u"), u) else self.flow(*self.unpack(u)[:2], B, self._reference(ref, B)[3])
            return self.newton_solver(u, B, ref, end)

        res = newton(fun, jac, np.asarray(u0, dtype=np.float64), tol, maxiter)
        if not res.converged:
            raise RuntimeError(f"relative periodic orbit at B = {B:g}: Newton did not converge "
                               f"(residual {res.residual:.3g} after {res.iterations} iterations)")
        return self.orbit(res.x, B, res.residual, res.iterations)

    def solve_extended(self, z0: np.ndarray, ref: np.ndarray, row: np.ndarray, rhs: float, tol: float = TOLERANCE,
                       maxiter: int = 12, ref_B: float | None = None, monotone: bool = False,
                       floor: float | None = None):
        """Newton–Krylov on z = (u, B): the shooting equations plus rowᵀz = rhs (an amplitude or
        pseudo-arclength condition).  Returns (orbit, NewtonResult) — the result unconverged on failure.

        The phase conditions are those of ``ref`` at the fixed field ``ref_B`` (default the B of z0):
        the time-phase direction v(x_ref; B) varies with B, and a condition that moved with the
        unknown B would be missing from the Jacobian (Newton then converges only linearly and
        stalls where the phase conditions are sensitive to B).  ``monotone``: see
        :func:`~openmm_sedim.experiments.continuation.newton` (no step halving then), and ``floor`` with it.
        """
        from scipy.linalg import lu_factor, lu_solve

        n = self.size
        cache: dict = {}
        B_ref = float(z0[n]) if ref_B is None else float(ref_B)
        frame = self._reference(ref, B_ref)[3]

        def ends(z):
            if not np.array_equal(cache.get("z"), z):
                x, T, _, _ = self.unpack(z[:n])
                cache["z"], cache["end"] = z.copy(), self.flow(x, T, float(z[n]), frame)
            return cache["end"]

        def fun(z):
            try:
                return np.concatenate([self.residual(z[:n], float(z[n]), ref, ends(z), B_ref), [float(row @ z) - rhs]])
            except (BlowUpError, RuntimeError):  # a wild Newton step: the step is halved
                return np.full(n + 1, np.nan)

        def jac(z):
            u, B = z[:n], float(z[n])
            end = ends(z)
            apply, P = self.linearization(u, B, ref, end, with_B=True, ref_B=B_ref)
            x, T, _, _ = self.unpack(u)
            dB = 1e-6 * max(abs(B), 1.0)
            GB = np.zeros(n)
            GB[:3 * self.beads] = ((self.flow(x, T, B + dB, frame) - end) / dB).reshape(-1)
            Pz = np.zeros((n + 1, n + 1))
            Pz[:n, :n], Pz[:n, n], Pz[n] = P, GB, row
            lu = lu_factor(Pz)

            def solve(b):
                dz, its = gmres(lambda v: np.concatenate([apply(v), [float(row @ v)]]), lambda v: lu_solve(lu, v), b,
                                self.krylov_rtol * float(np.linalg.norm(b)), restart=60, max_iter=60)
                self.last_krylov_iterations.append(its)
                return dz

            return solve

        res = newton(fun, jac, np.asarray(z0, dtype=np.float64), tol, maxiter, halvings=0 if monotone else 6,
                     monotone=monotone, floor=floor)
        return self.orbit(res.x[:n], float(res.x[n]), res.residual, res.iterations), res

    # ------------------------------------------------------------------ stability
    def floquet(self, orbit: RelativePeriodicOrbit, k: int = 6, max_krylov: int = 24,
                rtol: float = FLOQUET_RTOL, fd_step: float | None = None, central: bool = False) -> RelativePeriodicOrbit:
        """The orbit with its ``k`` leading non-trivial Floquet multipliers (by decreasing |μ|); with
        ``symmetry`` those of the half map (R_φ S)⁻¹ ∂Φ_T (λ in the module docstring).

        Arnoldi on the quotient map Qᵀ L Q (one integration per step): Ritz values of the
        Hessenberg matrix after m = k + 2, k + 4, … ≤ ``max_krylov`` steps until the leading
        k change by less than ``rtol`` (absolute, in |μ| units) between two sizes.  The
        spectrum of a dissipative orbit decays so fast (at B = 3950: 0.0137, then ~10⁻⁶,
        the noise of the difference quotients) that this takes ~k + 4 integrations; ARPACK
        (``eigs``) spent ~50 restarting on the cluster of tiny multipliers.  Small quotients
        (≤ 2k + 2 dimensions) are built densely.  ``fd_step``: the length of the difference
        quotients' perturbation [b] (default the problem's); ``central``: central differences (two
        integrations per product, no error of first order in the step).  Forward differences err by
        O(fd_step) and scatter by ~ the integration error / fd_step: near B = 7962.8 of N = 31 by ~6·10⁻⁵
        at the default 10⁻⁵ b … 10⁻⁴ b (:data:`PITCHFORK_FD_STEP`).
        """
        N, n = self.beads, 3 * self.beads
        x, T, B = orbit.positions, orbit.period, orbit.B
        c = orbit.drift / T
        step = self.fd_step if fd_step is None else float(fd_step)
        end = self.flow(x, T, B, c)
        G = np.concatenate([self._group_basis(x), self.velocity(x, B).reshape(-1, 1)], axis=1)
        Q = np.linalg.qr(G, mode="complete")[0][:, 5:]

        def apply(y):
            dx = Q @ y
            h = step / max(float(np.linalg.norm(dx)), 1e-300)
            moved = self.flow(x + h * dx.reshape(N, 3), T, B, c)
            if central:  # (Φ(x + h dx) − Φ(x − h dx))/2h: no error of first order in h
                diff = (moved - self.flow(x - h * dx.reshape(N, 3), T, B, c)) / (2.0 * h)
            else:
                diff = (moved - end) / h
            return Q.T @ self.image_inverse(diff, orbit.rotation).reshape(-1)

        m = n - 5
        if m <= 2 * k + 2:  # small: the dense quotient map
            mu = np.linalg.eigvals(np.column_stack([apply(e) for e in np.eye(m)]))
        else:
            mu = _arnoldi_leading(apply, np.random.default_rng(0).standard_normal(m), k, min(max_krylov, m), rtol)
        mu = mu[np.argsort(-np.abs(mu), kind="stable")]
        return RelativePeriodicOrbit(orbit.B, orbit.positions, orbit.period, orbit.rotation, orbit.drift,
                                     orbit.residual, orbit.iterations, mu[:k])


def _arnoldi_leading(apply, v0: np.ndarray, k: int, m_max: int, rtol: float) -> np.ndarray:
    """Ritz values (by decreasing |μ|) of ``apply`` from an Arnoldi process started at v0, grown two
    steps at a time from k + 2 until the leading k move by < ``rtol`` or ``m_max`` steps (modified
    Gram–Schmidt with one reorthogonalisation)."""
    V = [v0 / np.linalg.norm(v0)]
    H = np.zeros((m_max + 1, m_max))
    prev = None
    for j in range(m_max):
        w = apply(V[j])
        for _ in range(2):
            for i in range(j + 1):
                hij = float(V[i] @ w)
                H[i, j] += hij
                w = w - hij * V[i]
        H[j + 1, j] = float(np.linalg.norm(w))
        m = j + 1
        if H[j + 1, j] <= 1e-14 * max(1.0, float(np.abs(H[:m, :m]).max())):  # invariant subspace: exact
            break
        V.append(w / H[j + 1, j])
        if m >= k + 2 and (m - k) % 2 == 0:
            ritz = np.linalg.eigvals(H[:m, :m])
            ritz = ritz[np.argsort(-np.abs(ritz), kind="stable")][:k]
            if prev is not None and np.max(np.abs(np.abs(ritz) - np.abs(prev))) < rtol:
                return ritz
            prev = ritz
    ritz = np.linalg.eigvals(H[:m, :m])
    return ritz[np.argsort(-np.abs(ritz), kind="stable")]


def filament_orbit_problem(beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                           radius: float | None = None, **kwargs):
    """(RelativePeriodicOrbitProblem, RelativeEquilibriumProblem) of one filament: the velocity
    H(r)·F(r) of the relative-equilibrium problem and the integrator Jacobian −H·K."""
    re = RelativeEquilibriumProblem(beads, mobility, bond_stiffness, radius=radius)
    dyn = re.dynamics

    def jac(x, B):
        return -dyn.filament_mobility(x, 0) @ dyn.stiffness(x, 0)

    return RelativePeriodicOrbitProblem(re.velocity, beads, jac, **kwargs), re


# ---------------------------------------------------------------------- from a run, and per orbit
def _yaw(x: np.ndarray, x0: np.ndarray) -> float:
    """Best-fit rotation angle about z of the centred shape x relative to the centred x0 [rad]."""
    a, b = x0 - x0.mean(axis=0), x - x.mean(axis=0)
    return math.atan2(float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])), float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])))


#: The reflection y ↦ −y through the x–z plane (rotated to any vertical plane by R_φ): the M of ``symmetry``.
MIRROR_Y = np.diag([1.0, -1.0, 1.0])


def filament_symmetries(beads: int) -> dict:
    """The candidate ``symmetry`` arguments of a filament: ``"mirror"`` (the reflection alone) and
    ``"mirror+reversal"`` (composed with the bead reversal i ↔ N − 1 − i)."""
    return {"mirror": (MIRROR_Y, None), "mirror+reversal": (MIRROR_Y, np.arange(beads)[::-1].copy())}


def mirror_guess(problem: RelativePeriodicOrbitProblem, orbit: RelativePeriodicOrbit) -> tuple[np.ndarray, float]:
    """(u, defect): unknowns of the symmetric ``problem`` from a whole orbit (or a state and a period guess
    in ``orbit``) — x centred, the half period T/2, φ the best-fit rotation about z of S x onto
    Φ_{T/2}(x), Δ the centroid of Φ_{T/2}(x) — and the defect max |Φ_{T/2}(x) − R_φ S x − Δ| [b]: ~ the
    shooting residual if the orbit has the symmetry, O(b) if not (one integration over T/2)."""
    if problem.symmetry is None:
        raise ValueError("mirror_guess: the problem has no symmetry")
    x = orbit.positions - orbit.positions.mean(axis=0)
    half = 0.5 * orbit.period
    end = problem.flow(x, half, orbit.B, np.asarray(orbit.drift) / orbit.period)
    sx = problem.image(x, 0.0)
    phi = _yaw(end, sx)
    d = end.mean(axis=0)
    defect = float(np.max(np.abs(end - problem.image(x, phi) - d)))
    return problem.pack(x, half, phi, d), defect


def critical_reflected_multiplier(orbit: RelativePeriodicOrbit) -> float:
    """The real λ < 0 of largest |λ| among the multipliers of a symmetric half orbit (the mode that is odd
    under S; NaN if none is real and negative).  It crosses −1 at a symmetry-breaking pitchfork of orbits."""
    mu = np.asarray(orbit.multipliers)
    real = mu[(np.abs(mu.imag) <= 1e-8 * np.maximum(1.0, np.abs(mu))) & (mu.real < 0)].real
    return float(real[np.argmax(np.abs(real))]) if len(real) else math.nan


@dataclass
class OrbitPitchfork:
    """A symmetry-breaking pitchfork of orbits located on a symmetric family (:func:`locate_orbit_pitchfork`).

    B : float  the root of −λ(B) − 1 (λ = :func:`critical_reflected_multiplier`)
    root : openmm_sedim.experiments.roots.Root  bracket, tolerance and every evaluation (B, −λ − 1)
    orbit : RelativePeriodicOrbit  the symmetric half orbit solved at B, with its multipliers
    orbits : list  every half orbit solved on the way (by B)
    """

    B: float
    root: Any
    orbit: RelativePeriodicOrbit
    orbits: list = field(default_factory=list)


def locate_orbit_pitchfork(problem: RelativePeriodicOrbitProblem, start: list, bracket: tuple | None = None,
                           guess: float | None = None, step: float = 1.002, rtol: float = 1e-6, k: int = 4,
                           tol: float = TOLERANCE, fd_step: float = PITCHFORK_FD_STEP, central: bool = True,
                           log=None) -> OrbitPitchfork:
    """Where the symmetric family through the half orbits ``start`` (of the symmetric ``problem``)
    loses stability to a pair of orbits that break S: the root of f(B) = −λ(B) − 1, λ the critical
    negative multiplier of the half map (:func:`critical_reflected_multiplier`; f < 0 while the family is
    stable against the odd mode, f = −1 when no real λ < 0 is among the ``k`` leading).

    :func:`openmm_sedim.experiments.roots.find_threshold` (a bracket search by factors ``step`` from
    ``guess``, or the given ``bracket``, then Brent to ±``rtol`` relative); each f(B) is a fixed-B
    symmetric shooting (Newton from the known orbits nearest in B, the secant of the two nearest as the
    guess) and :meth:`RelativePeriodicOrbitProblem.floquet` with the difference step ``fd_step`` and
    ``central`` differences (forward ones bias the root: :data:`PITCHFORK_FD_STEP`).  The located B is
    then solved once more.
    """
    from openmm_sedim.experiments.roots import find_threshold

    if problem.symmetry is None:
        raise ValueError("locate_orbit_pitchfork: the problem has no symmetry")
    known = sorted((problem.floquet(o, k, fd_step=fd_step, central=central) for o in start), key=lambda o: o.B)
    if not known:
        raise ValueError("locate_orbit_pitchfork: needs at least one start orbit")

    def pack(o):
        return problem.pack(o.positions, o.period, o.rotation, o.drift)

    def at(B):
        for o in known:
            if o.B == B:
                return o
        near = sorted(known, key=lambda o: abs(o.B - B))[:2]
        u0 = pack(near[0])
        if len(near) == 2 and near[1].B != near[0].B:
            u1 = pack(near[1])
            u0 = u0 + (B - near[0].B) / (near[1].B - near[0].B) * (u1 - u0)
        o = problem.floquet(problem.solve(u0, B, ref=pack(near[0]), tol=tol), k, fd_step=fd_step, central=central)
        known.append(o)
        known.sort(key=lambda q: q.B)
        if log is not None:
            log(f"symmetric orbit B = {B:.10g}: T/2 = {o.period:.8g}, multipliers "
                f"{', '.join(f'{m:.6g}' for m in o.multipliers)} ({problem.n_flows} integrations)")
        return o

    def f(B):
        lam = critical_reflected_multiplier(at(B))
        return -1.0 if not math.isfinite(lam) else -lam - 1.0

    root = find_threshold(f, known[0].B if guess is None else guess, rtol=rtol, step=step, bracket=bracket, log=log)
    return OrbitPitchfork(root.value, root, at(root.value), list(known))


def guess_from_state(problem: RelativePeriodicOrbitProblem, positions: np.ndarray, B: float, period: float,
                     samples: int = 64) -> np.ndarray:
    """A shooting guess u from a state of a run and an estimate of the period: the state centred,
    Δ the centroid displacement over one period of the flow from it, φ the best-fit rotation
    about z of the shape after one period, unwrapped along ``samples`` points of the path."""
    x = np.asarray(positions, dtype=np.float64)
    x = x - x.mean(axis=0)
    end, _, path = problem.flow(x, period, B, samples=samples)
    phi = float(np.unwrap([_yaw(p, x) for p in path])[-1])
    return problem.pack(x, period, phi, end.mean(axis=0))


def _chi2perp(path: np.ndarray) -> np.ndarray:
    from openmm_sedim.model.modes import mode_amplitudes

    chi = np.array([mode_amplitudes(p - p.mean(axis=0), len(p))[0, 2] for p in path])
    return np.hypot(chi[:, 0], chi[:, 1])


def orbit_from_run(problem: RelativePeriodicOrbitProblem, positions: np.ndarray, B: float, record: float,
                   frames: int = 2000, multiples=(1, 2, 3), tol: float = TOLERANCE, signal=None) -> RelativePeriodicOrbit:
    """The relative periodic orbit a state of a run lies on (or near).

    The flow from ``positions`` for ``record`` time units (``frames`` frames) gives a signal
    (``signal(path (frames + 1, N, 3))`` → (frames + 1,); default |χ₂,⊥|); its period P (:func:`openmm_sedim.analysis.timeseries.period_autocorr`) is a multiple
    or a fraction of the orbit's (a shape that swings twice per period, as at B = 8000, has
    P = T/2), so guesses T = m·P for m in ``multiples`` are built from the last state
    (:func:`guess_from_state`) and Newton starts from the one with the smallest residual.
    Raises RuntimeError if |χ₂,⊥| has no period or Newton does not converge.
    """
    from openmm_sedim.analysis.timeseries import period_autocorr

    x = np.asarray(positions, dtype=np.float64)
    end, t, path = problem.flow(x - x.mean(axis=0), record, B, samples=frames)
    P = float(period_autocorr(t, (signal or _chi2perp)(path)))
    if not math.isfinite(P):
        raise RuntimeError(f"B = {B:g}: the run's signal has no period over {record:g} time units")
    guesses = [guess_from_state(problem, end, B, m * P) for m in multiples]
    sizes = [float(np.max(np.abs(problem.residual(g, B, g)))) for g in guesses]
    return problem.solve(guesses[int(np.argmin(sizes))], B, tol=tol)


#: Columns of ``orbits.csv`` (:func:`orbit_row`).
ORBIT_COLUMNS = ("B", "branch", "period", "rotation", "drift_perp", "drift_z", "pitch", "radius", "alpha_2piR",
                 "alpha_R", "chi2z", "chi2perp", "chi2perp_min", "chi2perp_max", "max_multiplier", "stable", "residual")


def orbit_row(problem: RelativePeriodicOrbitProblem, orbit: RelativePeriodicOrbit, branch: str, samples: int = 64) -> dict:
    """The :data:`ORBIT_COLUMNS` of one orbit: T, φ, Δ_⊥ = |Δ_x, Δ_y|, Δ_z, the helix, χ₂,z and |χ₂,⊥|
    averaged over the period and the range of |χ₂,⊥| (``samples`` points of one integration), the
    largest non-trivial |μ|.

    The helix: pitch 2π|Δ_z|/|φ| (:func:`helix_geometry`) and as radius the period mean of the
    centroid's distance from the screw axis (:func:`screw_axis`).  The stroboscopic radius
    |Δ_⊥|/(2|sin(φ/2)|) of :func:`helix_geometry` is that distance at t = 0 only: the centroid
    of a modulated orbit moves towards and away from the axis within a period, so Δ_⊥ depends on
    the orbit point the shooting picked (at B = 8000 two shootings from different points of the same
    orbit gave 222.8 and 261.0 b).
    """
    from openmm_sedim.model.modes import mode_amplitudes

    _, _, path = problem.flow(orbit.positions, orbit.period, orbit.B, orbit.drift / orbit.period, samples=samples)
    chi = np.array([mode_amplitudes(p - p.mean(axis=0), problem.beads)[0, 2] for p in path[:-1]])
    perp = np.hypot(chi[:, 0], chi[:, 1])
    helix = dict(orbit.helix)
    if math.isfinite(helix["radius"]):  # the period mean of the centroid's distance from the screw axis
        axis = screw_axis(orbit.rotation, orbit.drift)
        c = path[:-1].mean(axis=1)
        helix["radius"] = float(np.mean(np.hypot(c[:, 0] - axis[0], c[:, 1] - axis[1])))
        ang = helix_angles(helix["radius"], 0.0, helix["pitch"], 0.0)
        helix["alpha_2piR"], helix["alpha_R"] = ang["alpha_2piR"], ang["alpha_R"]
    return {"B": orbit.B, "branch": branch, "period": orbit.period, "rotation": orbit.rotation,
            "drift_perp": float(math.hypot(orbit.drift[0], orbit.drift[1])), "drift_z": float(orbit.drift[2]),
            **helix, "chi2z": float(chi[:, 2].mean()), "chi2perp": float(perp.mean()),
            "chi2perp_min": float(perp.min()), "chi2perp_max": float(perp.max()),
            "max_multiplier": orbit.max_multiplier, "stable": int(orbit.stable), "residual": orbit.residual}


# ---------------------------------------------------------------------- families of orbits
@dataclass
class OrbitBranch:
    """A continued family of relative periodic orbits.

    orbits : list of RelativePeriodicOrbit (with multipliers), in continuation order
    events : list of dict  {"B", "kind" (fold | branch_point | period_doubling | torus | symmetry_breaking),
        "multiplier", "period"}
    end : str  why the continuation stopped
    """

    name: str
    orbits: list = field(default_factory=list)
    events: list = field(default_factory=list)
    end: str = ""
    parent: str | None = None
    settings: dict = field(default_factory=dict)


def _scales(orbit: RelativePeriodicOrbit, beads: int, B_scale: float) -> np.ndarray:
    """Scale of each component of z = (u, B) in the arclength: 1 b per coordinate, 1 % of the period,
    0.1 rad, 1 % of |Δ| and ``B_scale``."""
    return np.concatenate([np.ones(3 * beads), [0.01 * orbit.period, 0.1], np.full(3, 0.01 * float(np.linalg.norm(orbit.drift))),
                           [B_scale]])


def _z(problem, orbit: RelativePeriodicOrbit) -> np.ndarray:
    return np.concatenate([problem.pack(orbit.positions, orbit.period, orbit.rotation, orbit.drift), [orbit.B]])


def hopf_orbit(problem: RelativePeriodicOrbitProblem, re_problem: RelativeEquilibriumProblem, re_u: np.ndarray,
               B_hopf: float, amplitude: float, tol: float = TOLERANCE) -> RelativePeriodicOrbit:
    """The small orbit born at a Hopf point of a relative-equilibrium branch, at amplitude ``amplitude`` [b].

    Guess: the RE x* plus ``amplitude``·q, q = Re ψ centred (ψ the critical eigenvector of
    :meth:`RelativeEquilibriumProblem.spectrum`, max-norm 1), period 2π/|Im λ|, rotation ωT and
    drift VT of the RE.  The field B is an unknown and the amplitude is imposed, ⟨q̂, x⟩ = ⟨q̂, x_guess⟩
    (q̂ = q/‖q‖), so Newton cannot fall back onto the RE (a solution for every T).
    """
    lam, vec = re_problem.spectrum(re_u, B_hopf)
    j = int(np.argmin(np.where(lam.imag > 0, np.abs(lam.real), np.inf)))
    psi = vec[:, j]
    psi = psi * np.exp(-1j * np.angle(psi[int(np.argmax(np.abs(psi)))]))
    psi = psi / np.max(np.abs(psi))
    q = np.real(psi).reshape(-1, 3)
    q = (q - q.mean(axis=0)).reshape(-1)  # its translation is fixed by the centroid condition
    r, V, w = re_problem.unpack(re_u)
    T = 2.0 * math.pi / abs(float(lam[j].imag))
    x = r - r.mean(axis=0) + amplitude * q.reshape(-1, 3)
    u0 = problem.pack(x, T, w * T, V * T)
    n = problem.size
    row = np.zeros(n + 1)
    row[:3 * problem.beads] = q / np.linalg.norm(q)
    rhs = float(row[:3 * problem.beads] @ x.reshape(-1))
    orbit, res = problem.solve_extended(np.concatenate([u0, [B_hopf]]), u0, row, rhs, tol)
    if not res.converged:
        raise RuntimeError(f"orbit at the Hopf point B = {B_hopf:g} (amplitude {amplitude:g}): Newton did not converge "
                           f"(residual {res.residual:.3g})")
    return orbit


#: Newton iterations of a continuation corrector before the step is halved (a good predictor needs 2–4).
CORRECTOR_ITERATIONS = 8
#: Residual [b] at which a continuation corrector that no longer improves counts as converged: the noise
#: of the period map grows with T (N = 31, T ≈ 4000: correctors stalled at 1.05–1.5e-8 > TOLERANCE).
NOISE_FLOOR = 10 * TOLERANCE


def _crossing_kind(mu: complex, turned: bool, symmetric: bool = False) -> str:
    """fold (μ = +1 and B turns), branch_point (μ = +1, B goes on: a symmetry-breaking pitchfork of
    orbits), period_doubling (μ = −1) or torus (complex pair); on a symmetric family (half-map
    multipliers) −1 is symmetry_breaking (the pitchfork to orbits without the symmetry S)."""
    a = abs(math.atan2(mu.imag, mu.real))
    if a < 1e-2:
        return "fold" if turned else "branch_point"
    if abs(a - math.pi) < 1e-2:
        return "symmetry_breaking" if symmetric else "period_doubling"
    return "torus"


def _unstable_count(orbit) -> int:
    return int(np.sum(np.abs(orbit.multipliers) > 1.0))


class _LocateFailed(RuntimeError):
    """A corrector on the chord between two orbits did not converge (inside :func:`continue_orbits`)."""


def continue_orbits(problem: RelativePeriodicOrbitProblem, first: RelativePeriodicOrbit, second: RelativePeriodicOrbit,
                    B_max: float, B_min: float = 0.0, name: str = "orbits", dB_max: float = 250.0, max_steps: int = 60,
                    B_scale: float = 100.0, b_tol: float = 1e-6, log=None, k: int = 4,
                    corrector_iterations: int = CORRECTOR_ITERATIONS, h_min: float = 1e-4) -> OrbitBranch:
    """Pseudo-arclength continuation of an orbit family from two converged orbits (secant predictor).

    Each step: predictor z + h·t (t the unit secant in the scaled variables of :func:`_scales`),
    corrector :meth:`RelativePeriodicOrbitProblem.solve_extended` with tᵀ(z − z_pred) = 0 (phase
    conditions of the last orbit at its own B), then the Floquet multipliers.  The corrector fails
    after ``corrector_iterations`` Newton iterations or at the first step that does not lower the
    residual (``monotone``), unless it stopped at a residual ≤ :data:`NOISE_FLOOR` (the period map's
    own noise).  A failure means the predictor lies outside Newton's basin; going on would lead the
    iterates far away (past B = 3979 on N = 31: to B < 0 and T = 12000, where one integration takes
    half a minute).  The step then halves, and the family ends with a clear reason below ``h_min``.
    The step grows ×1.5 after ≤ 3 Newton iterations; |ΔB| per step ≤ ``dB_max``; the orbit past
    ``B_max`` is replaced by the one at B = ``B_max`` (fixed-B corrector from the secant between the
    last two).  A change in the number of multipliers
    outside the unit circle is located by Brent's method on |μ_k| − 1 along the secant
    between the two orbits (relative tolerance ``b_tol`` in B; its correctors, and the one that lands on
    ``B_max``, accept a stall at :data:`NOISE_FLOOR` as the continuation's do; the multipliers themselves
    are accurate to ~10⁻⁶, which bounds the location), kind from the crossing multiplier:
    +1 a fold if B turns between the two orbits, else a branch point (a symmetry-breaking
    pitchfork of orbits; the new family is not followed), −1 a period doubling (on a symmetric
    problem, ``symmetry``: a symmetry-breaking pitchfork, the half-map multiplier of an S-odd mode), complex a
    torus (Neimark–Sacker) bifurcation.  When a corrector on that secant fails (a long step past a
    rapid change of the multipliers), the new orbit is dropped and the step from the last one halves, as
    for a failed continuation step: the location is tried again on a shorter secant.
    """
    from scipy.optimize import brentq

    log = log or (lambda s: None)
    n = problem.size
    orbits = [o if o.multipliers is not None else problem.floquet(o, k) for o in (first, second)]
    br = OrbitBranch(name, list(orbits))
    S = _scales(orbits[0], problem.beads, B_scale)
    h = float(np.linalg.norm((_z(problem, orbits[1]) - _z(problem, orbits[0])) / S))
    for _ in range(max_steps):
        a, b = br.orbits[-2], br.orbits[-1]
        za, zb = _z(problem, a), _z(problem, b)
        t = (zb - za) / S
        t /= np.linalg.norm(t)
        if abs(h * t[-1] * S[-1]) > dB_max:
            h = dB_max / abs(t[-1] * S[-1])
        zp = zb + h * t * S
        row = t / S
        u_ref = zb[:n]
        orbit, res = problem.solve_extended(zp, u_ref, row, float(row @ zp), maxiter=corrector_iterations,
                                            ref_B=b.B, monotone=True, floor=NOISE_FLOOR)
        if not res.converged:
            h *= 0.5
            log(f"{name}: corrector failed at h = {2 * h:.3g} from B = {zp[n]:.6g} (residual {res.residual:.3g} "
                f"after {res.iterations} iterations); halving")
            if h < h_min:
                br.end = f"step too small at B = {b.B:g}"
                break
            continue
        orbit = problem.floquet(orbit, k)
        log(f"{name}: B = {orbit.B:.6f} T = {orbit.period:.6g} phi = {orbit.rotation:.6g} |mu| = {orbit.max_multiplier:.6g} "
            f"({res.iterations} its, {problem.n_flows} flows)")
        if _unstable_count(orbit) != _unstable_count(b):
            kk = min(_unstable_count(orbit), _unstable_count(b))
            zo = _z(problem, orbit)
            line = zo - zb
            direction = line / S
            direction /= np.linalg.norm(direction)
            rrow = direction / S

            def solve_at(sv):
                zz = zb + sv * line
                o, rr = problem.solve_extended(zz, u_ref, rrow, float(rrow @ zz), ref_B=b.B, floor=NOISE_FLOOR)
                if not rr.converged:
                    raise _LocateFailed(f"s = {sv:g}, B ≈ {zz[n]:.6g}, residual {rr.residual:.3g}")
                return problem.floquet(o, k)

            def f(sv):
                o = b if sv == 0.0 else (orbit if sv == 1.0 else solve_at(sv))
                return float(np.sort(np.abs(o.multipliers))[::-1][kk]) - 1.0

            s_tol = b_tol * max(abs(orbit.B), 1.0) / max(abs(orbit.B - b.B), 1e-300)
            try:
                s_star = brentq(f, 0.0, 1.0, xtol=s_tol)
                o = solve_at(s_star)
            except _LocateFailed as exc:  # the chord between the two orbits leaves Newton's basin: a shorter step
                h *= 0.5
                log(f"{name}: corrector failed while locating the change of stability between B = {b.B:.6g} and "
                    f"{orbit.B:.6g} ({exc}); halving the step to h = {h:.3g}")
                if h < h_min:
                    br.end = f"step too small locating a change of stability after B = {b.B:g}"
                    break
                continue
            mu = o.multipliers[int(np.argmin(np.abs(np.abs(o.multipliers) - 1.0)))]
            # B turns between the two orbits (a fold) if it turns at b or at the located point: the
            # corrector may land past a fold on the far side of it, with a.B, b.B, orbit.B still monotone
            turned = (orbit.B - b.B) * (b.B - a.B) < 0 or (o.B - b.B) * (orbit.B - o.B) < 0
            ev = {"B": o.B, "kind": _crossing_kind(complex(mu), turned, problem.symmetry is not None), "multiplier": [float(mu.real), float(mu.imag)],
                  "period": o.period, "branch": name}
            br.events.append(ev)
            log(f"{name}: {ev['kind']} at B = {o.B:.10g} (multiplier {complex(mu):.6g})")
        if orbit.B > B_max or orbit.B < B_min:  # land on the end of the interval (fixed B)
            Bend = B_max if orbit.B > B_max else B_min
            eB = np.zeros(n + 1)
            eB[n] = 1.0
            # guess: the secant between the last orbit inside and this one, at B = Bend (this orbit alone
            # can be far from the end: a family that ends past B_max, e.g. at a Hopf point, is not there)
            zo = _z(problem, orbit)
            zf = zb + (Bend - b.B) / (orbit.B - b.B) * (zo - zb) if orbit.B != b.B else zo
            zf[n] = Bend
            end_orbit, rr = problem.solve_extended(zf, u_ref, eB, Bend, ref_B=b.B, floor=NOISE_FLOOR)
            if rr.converged:
                orbit = problem.floquet(end_orbit, k)
        br.orbits.append(orbit)
        if orbit.B >= B_max or orbit.B <= B_min:
            br.end = f"B = {orbit.B:g}"
            break
        h = h * 1.5 if res.iterations <= 3 else h
    else:
        br.end = f"max_steps at B = {br.orbits[-1].B:g}"
    return br
