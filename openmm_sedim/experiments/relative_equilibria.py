"""Relative equilibria of one sedimenting filament: shapes steady in a moving, rotating frame.

A filament in unbounded fluid under a uniform field along −z is symmetric under
translations and under rotations about z.  Every steady regime of the runs is
therefore a *relative equilibrium* (RE): a shape r* whose bead velocities are a
rigid motion,

    v_i(r*) = V + ω ẑ × (r*_i − r_c),        r_c = (1/N) Σ r_i,

with v = H(r)·F(r) the overdamped velocity of :class:`openmm_sedim.engine.dynamics.Dynamics`.
The planar V/U has ω = 0 and V along −z; the out-of-plane "deck chair" adds a
horizontal drift; a rotating shape has ω ≠ 0 and its centroid follows a helix of
radius |V_⊥|/|ω| and pitch 2π|V_z|/|ω|.

**Unknowns and equations.**  u = (r (3N), V (3), ω) — 3N + 4 unknowns — and the
3N equations above plus four phase conditions that pick one member of the group
orbit: the centroid at the origin (3) and ⟨ẑ × r_ref, r⟩ = 0 (1), i.e. no rotation
about z relative to a reference shape r_ref (centred; the previous point of a
continuation).  Newton's method with the Jacobian of the residual:
∂v/∂r by central differences of the full H(r)·F(r)
(:func:`openmm_sedim.experiments.stability.velocity_jacobian`, including ∂H/∂r)
and ∂v/∂B = H(r)·f̂ exactly (the field force is linear in B; f̂ the per-bead
force per unit B).

**Stability.**  Linearised dynamics in the co-moving, co-rotating frame:
A = ∂v/∂r − ω (I_N ⊗ [ẑ×]).  The four group directions (three translations and
the rotation ẑ × r*) span an A-invariant subspace (A maps the horizontal
translations into each other, at rates ±ω, and the rotation into a translation),
so the spectrum of the relative equilibrium is that of A on the quotient:
the 3N − 4 eigenvalues of Qᵀ A Q with Q an orthonormal basis of the orthogonal
complement of those directions.  For the planar branch the out-of-plane part of
it is :func:`openmm_sedim.experiments.stability.out_of_plane_spectrum`.

Units: b = κ = γ₀ = 1 (``docs/conventions.md``); velocities κ/(γ₀b²), rates 1/time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from openmm_sedim.config.params import Mobility
from openmm_sedim.engine.dynamics import Dynamics, make_context
from openmm_sedim.experiments import stability
from openmm_sedim.experiments.continuation import newton
from openmm_sedim.model import kernels
from openmm_sedim.model.build import build_model
from openmm_sedim.model.modes import mode_amplitudes

__all__ = ["RelativeEquilibrium", "RelativeEquilibriumProblem", "observables", "OBSERVABLES", "PLANAR_B0"]

#: Default Newton tolerance: max-norm of the residual (velocities [κ/(γ₀b²)], phase conditions [b, b²]).
TOLERANCE = 1e-10

#: B of the first planar state of :meth:`RelativeEquilibriumProblem.planar` (Newton from the straight chain).
PLANAR_B0 = 1.0

#: Chord iterations per step of :meth:`RelativeEquilibriumProblem.planar`, then at most
#: NEWTON_ITERATIONS full Newton iterations before the step is refused.
CHORD_ITERATIONS = 12
NEWTON_ITERATIONS = 6

_ZX = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])  # [ẑ×]


def _cross_z(d: np.ndarray) -> np.ndarray:
    """ẑ × d for rows d of shape (N, 3)."""
    return np.stack([-d[:, 1], d[:, 0], np.zeros(len(d))], axis=1)


@dataclass(frozen=True)
class RelativeEquilibrium:
    """A converged relative equilibrium.

    Attributes
    ----------
    B : float  field strength
    positions : ndarray (N, 3)  bead positions, centroid at the origin [b]
    V : ndarray (3,)  centroid velocity [κ/(γ₀b²)]
    omega : float  rotation rate about z [1/time]
    residual : float  max-norm of the residual at the solution
    iterations : int  Newton iterations
    """

    B: float
    positions: np.ndarray
    V: np.ndarray
    omega: float
    residual: float
    iterations: int


#: Names of :func:`observables`, in order.
OBSERVABLES = ("chi2z", "chi2perp", "chi4z", "drift", "vz", "omega")


def observables(positions: np.ndarray, V: np.ndarray, omega: float) -> dict:
    """χ₂,z, |χ₂,⊥|, χ₄,z [b^(3/2)], drift = |V_⊥|, V_z [κ/(γ₀b²)] and ω [1/time] of one state."""
    chi = mode_amplitudes(np.asarray(positions, dtype=np.float64), len(positions))[0]
    return {"chi2z": float(chi[2, 2]), "chi2perp": float(np.hypot(chi[2, 0], chi[2, 1])), "chi4z": float(chi[4, 2]),
            "drift": float(np.hypot(V[0], V[1])), "vz": float(V[2]), "omega": float(omega)}


class RelativeEquilibriumProblem:
    """Residual, Jacobians and spectrum of the relative equilibria of one filament.

    The pure-function interface used by :mod:`openmm_sedim.experiments.continuation`:
    ``residual(u, B, ref)``, ``jacobian(u, B, ref)``, ``d_parameter(u, B, ref)`` and
    ``eigenvalues(u, B)`` with u = (r.ravel(), V, ω) and ``ref`` the u of the
    reference shape of the rotation phase condition.

    Parameters
    ----------
    beads : int  N
    mobility : {"rpy", "oseen", "free"}
    bond_stiffness : float  k_b [κ/b³]
    radius : float or None  hydrodynamic bead radius a [b] (``hydrodynamics.radius``; None: b/2)
    eps : float  finite-difference step of ∂v/∂r [b]
    overrides : dict or None  further config keys (validated), e.g. ``{"model": {"bending_form":
        "cosine"}}`` (:func:`openmm_sedim.experiments.stability.single_filament_config`)
    """

    def __init__(self, beads: int = 31, mobility: Mobility = "rpy", bond_stiffness: float = 100.0,
                 radius: float | None = None, eps: float = 1e-6, overrides: dict | None = None):
        config = stability.single_filament_config(0.0, beads, mobility, bond_stiffness, radius=radius,
                                                  overrides=overrides)
        model = build_model(config)
        self.model = model
        self.beads = int(beads)
        self.size = 3 * self.beads + 4
        self.eps = float(eps)
        self.dynamics = Dynamics(model, make_context(model.system, "Reference"), mobility, method="dense")
        self._field_unit = kernels.field_forces(self.beads, 1.0, model.field_scale)
        self._dv_cache: tuple[Any, Any] = (None, None)
        self._planar_S = self.planar_basis()

    # ------------------------------------------------------------------ packing
    def pack(self, positions: np.ndarray, V, omega: float) -> np.ndarray:
        """u from positions (N, 3), V (3,) and ω (positions used as given)."""
        return np.concatenate([np.asarray(positions, dtype=np.float64).reshape(-1), np.asarray(V, dtype=np.float64),
                               [float(omega)]])

    def unpack(self, u: np.ndarray):
        """(positions (N, 3), V (3,), ω) views of u."""
        n = 3 * self.beads
        return u[:n].reshape(self.beads, 3), u[n:n + 3], float(u[n + 3])

    def straight(self, B: float) -> np.ndarray:
        """u of the straight filament along x, centred, with its rigid velocity at B (a Newton start)."""
        r = self.model.positions - self.model.positions.mean(axis=0)
        return self.pack(r, self.velocity(r, B).mean(axis=0), 0.0)

    # ------------------------------------------------------------------ dynamics
    def velocity(self, positions: np.ndarray, B: float) -> np.ndarray:
        """Bead velocities H(r)·F(r) at field B, (N, 3)."""
        if self.dynamics.B != float(B):
            self.dynamics.set_field(float(B))
        return self.dynamics.velocity(positions)

    def velocity_jacobian(self, positions: np.ndarray, B: float) -> np.ndarray:
        """∂v/∂r (3N, 3N) at field B (the last one is cached)."""
        key = (float(B), np.asarray(positions, dtype=np.float64).tobytes())
        if self._dv_cache[0] != key:
            if self.dynamics.B != float(B):
                self.dynamics.set_field(float(B))
            self._dv_cache = (key, stability.velocity_jacobian(self.dynamics, positions, None, self.eps))
        return self._dv_cache[1]

    # ------------------------------------------------------------------ the equations
    def residual(self, u: np.ndarray, B: float, ref: np.ndarray) -> np.ndarray:
        """v_i − V − ω ẑ×(r_i − r_c) (3N), centroid (3), ⟨ẑ×r_ref, r⟩ (1)."""
        r, V, w = self.unpack(u)
        rc = r.mean(axis=0)
        R = self.velocity(r, B) - V - w * _cross_z(r - rc)
        return np.concatenate([R.reshape(-1), rc, [float(np.sum(self._ref_rotation(ref) * r))]])

    def _ref_rotation(self, ref: np.ndarray) -> np.ndarray:
        rr = self.unpack(ref)[0]
        return _cross_z(rr - rr.mean(axis=0))

    def jacobian(self, u: np.ndarray, B: float, ref: np.ndarray) -> np.ndarray:
        """∂(residual)/∂u, (3N + 4, 3N + 4)."""
        N = self.beads
        n = 3 * N
        r, V, w = self.unpack(u)
        J = np.zeros((self.size, self.size))
        center = np.eye(N) - 1.0 / N
        J[:n, :n] = self.velocity_jacobian(r, B) - w * np.kron(center, _ZX)
        J[:n, n:n + 3] = -np.tile(np.eye(3), (N, 1))
        J[:n, n + 3] = -_cross_z(r - r.mean(axis=0)).reshape(-1)
        J[n:n + 3, :n] = np.tile(np.eye(3), (1, N)) / N
        J[n + 3, :n] = self._ref_rotation(ref).reshape(-1)
        return J

    def d_parameter(self, u: np.ndarray, B: float, ref: np.ndarray | None = None) -> np.ndarray:
        """∂(residual)/∂B = (H(r)·f̂, 0): exact, the field force is B·f̂."""
        r = self.unpack(u)[0]
        out = np.zeros(self.size)
        out[:3 * self.beads] = self.dynamics.apply_mobility(r, self._field_unit).reshape(-1)
        return out

    # ------------------------------------------------------------------ solve and stability
    def mirror(self, u: np.ndarray) -> np.ndarray:
        """The end-swap mirror image: beads in reverse order, x → −x (V_x → −V_x, ω → −ω)."""
        r, V, w = self.unpack(u)
        s = np.array([-1.0, 1.0, 1.0])
        return self.pack(r[::-1] * s, V * s, -w)

    def planar_basis(self) -> np.ndarray:
        """Orthonormal basis S, (3N + 4, N + 1), of the planar mirror-symmetric states.

        Planar (y = 0, V_y = 0, ω = 0) and invariant under :meth:`mirror`: for each bead pair
        (i, N − 1 − i) the antisymmetric x and the symmetric z combination, z of the middle
        bead (N odd), and V_z.  The residual of such a state lies in the same subspace (the
        centroid takes the place of V), so Sᵀ G(S ξ) = 0 is the planar problem in N + 1
        unknowns; the in-plane tilt (odd under the mirror, rate ∝ B²) is not among them.
        """
        N = self.beads
        S = np.zeros((self.size, N + 1))
        k = 0
        h = math.sqrt(0.5)
        for i in range(N // 2):
            j = N - 1 - i
            S[3 * i, k], S[3 * j, k] = h, -h
            S[3 * i + 2, k + 1] = S[3 * j + 2, k + 1] = h
            k += 2
        if N % 2:
            S[3 * (N // 2) + 2, k] = 1.0
            k += 1
        S[3 * N + 2, k] = 1.0
        return S

    def solve(self, u0: np.ndarray, B: float, ref: np.ndarray | None = None, tol: float = TOLERANCE,
              maxiter: int = 30, symmetric: bool = False) -> RelativeEquilibrium:
        """Newton from u0 at fixed B (``ref`` defaults to u0).  Raises RuntimeError if not converged.

        ``symmetric``: keep every iterate invariant under :meth:`mirror` (u ← (u + mirror u)/2).
        For the planar V/U use :meth:`planar`.
        """
        ref = np.array(u0, dtype=np.float64) if ref is None else ref
        project = (lambda u: 0.5 * (u + self.mirror(u))) if symmetric else None
        res = newton(lambda u: self.residual(u, B, ref), lambda u: self.jacobian(u, B, ref), u0, tol, maxiter,
                     project=project)
        if not res.converged:
            raise RuntimeError(f"relative equilibrium at B = {B:g}: Newton did not converge "
                               f"(residual {res.residual:.3g} after {res.iterations} iterations)")
        r, V, w = self.unpack(res.x)
        return RelativeEquilibrium(float(B), r.copy(), V.copy(), w, res.residual, res.iterations)

    def planar(self, B: float, start: RelativeEquilibrium | None = None, tol: float = TOLERANCE,
               log=None) -> RelativeEquilibrium:
        """The planar, mirror-symmetric relative equilibrium (the V/U) at B: the one planar steady-shape solver.

        Newton on the N + 1 coordinates ξ of :meth:`planar_basis` (u = S ξ), with the
        Jacobian Sᵀ ∂G/∂u S by central differences of the residual along the basis vectors
        (2N + 2 velocity evaluations).  Marches in B from ``start`` (a planar state at another
        B, projected onto the subspace; default: the straight chain at B = :data:`PLANAR_B0`)
        in geometric steps: predictor ξ + ΔB·dξ/dB with dξ/dB = −(SᵀJS)⁻¹ Sᵀ ∂G/∂B (∂G/∂B
        exact), then chord iterations with that Jacobian (one velocity evaluation each),
        full Newton when they stall; the step grows ×√(step) after an easy step and shrinks
        to its square root after a failed one.  Every state is converged to ``tol`` (max-norm
        of the residual).  Raises RuntimeError when the step falls below 10⁻⁶ relative.
        """
        from scipy.linalg import lu_factor, lu_solve

        log = log or (lambda s: None)
        B = float(B)
        S = self._planar_S
        if start is None:
            Bc = min(PLANAR_B0, B)
            u = self.straight(Bc)
        else:
            Bc = float(start.B)
            u = self.pack(start.positions - start.positions.mean(axis=0), start.V, 0.0)
        xi = S.T @ u
        ref = S @ xi
        eps = self.eps

        def G(x, b):
            return S.T @ self.residual(S @ x, b, ref)

        def J(x, b):
            cols = [(G(x + eps * e, b) - G(x - eps * e, b)) / (2 * eps) for e in np.eye(len(x))]
            return np.stack(cols, axis=1)

        def converge(x, b, lu):
            res = newton(lambda y: G(y, b), lambda y: J(y, b), x, tol, maxiter=NEWTON_ITERATIONS, lu0=lu,
                         chord_iterations=CHORD_ITERATIONS)
            return res

        res = converge(xi, Bc, None)  # the start itself
        if not res.converged:
            raise RuntimeError(f"planar relative equilibrium at B = {Bc:g}: Newton did not converge "
                               f"(residual {res.residual:.3g})")
        xi, its = res.x, res.iterations
        factor = 2.0 if B > Bc else 0.5
        while Bc != B:
            lu = lu_factor(J(xi, Bc))
            Bn = min(Bc * factor, B) if B > Bc else max(Bc * factor, B)
            dxi = lu_solve(lu, -(S.T @ self.d_parameter(S @ xi, Bc)))
            res = converge(xi + (Bn - Bc) * dxi, Bn, lu)
            its += res.iterations
            if res.converged:
                log(f"planar: B = {Bn:.6g} in {res.iterations} iterations")
                xi, Bc = res.x, Bn
                if res.iterations <= CHORD_ITERATIONS // 2 and abs(math.log(factor)) < math.log(10.0):
                    factor = factor ** 1.5
            else:
                log(f"planar: B = {Bn:.6g} failed (residual {res.residual:.3g}); smaller step")
                factor = math.sqrt(factor)
                if abs(factor - 1.0) < 1e-6:
                    raise RuntimeError(f"planar relative equilibrium: the B step fell below 1e-6 B at B = {Bc:g} "
                                       f"(target {B:g}; residual {res.residual:.3g}): the planar symmetric branch "
                                       "does not continue there (a fold, e.g. short chains or soft bonds)")
        u = S @ xi
        r, V, w = self.unpack(u)
        return RelativeEquilibrium(B, r.copy(), V.copy(), w, float(np.max(np.abs(self.residual(u, B, u)))), its)

    def eigenvalues(self, u: np.ndarray, B: float) -> np.ndarray:
        """The 3N − 4 eigenvalues of the relative equilibrium (symmetry modes removed), by decreasing real part."""
        return self.spectrum(u, B, vectors=False)[0]

    def spectrum(self, u: np.ndarray, B: float, vectors: bool = True):
        """(eigenvalues, eigenvectors): the 3N − 4 eigenvalues by decreasing real part and, with
        ``vectors``, their eigenvectors ψ of A as perturbations of the bead positions, (3N, 3N − 4)
        complex (None without).  With y an eigenvector of QᵀAQ, ψ = Qy + Gc where G (orthonormal)
        spans the group directions and c = (λ − GᵀAG)⁻¹ GᵀAQy: the motion along the group that a
        perturbation Qy drags with it (A maps span G into itself)."""
        N = self.beads
        r, _, w = self.unpack(u)
        A = self.velocity_jacobian(r, B) - w * np.kron(np.eye(N), _ZX)
        G = np.zeros((3 * N, 4))
        for c in range(3):
            G[c::3, c] = 1.0
        G[:, 3] = _cross_z(r - r.mean(axis=0)).reshape(-1)
        QQ = np.linalg.qr(G, mode="complete")[0]
        Gq, Q = QQ[:, :4], QQ[:, 4:]
        if not vectors:
            lam = np.linalg.eigvals(Q.T @ A @ Q)
            return lam[np.argsort(-lam.real, kind="stable")], None
        lam, Y = np.linalg.eig(Q.T @ A @ Q)
        order = np.argsort(-lam.real, kind="stable")
        lam, Y = lam[order], Y[:, order]
        AG, AQ = Gq.T @ A @ Gq, Gq.T @ A @ Q
        C = np.column_stack([np.linalg.solve(lam[j] * np.eye(4) - AG, AQ @ Y[:, j]) for j in range(len(lam))])
        return lam, Q @ Y + Gq @ C
