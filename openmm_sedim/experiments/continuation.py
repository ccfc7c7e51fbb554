"""Pseudo-arclength continuation with stability, bifurcation detection and branch switching.

A compact implementation for small dense problems G(u, B) = 0 (n equations,
n unknowns, one parameter B).  Existing Python libraries were looked at first:
``pacopy`` (0.2.29) is now a proprietary compiled wheel that needs a licence
manager, and has no bifurcation detection; ``bice`` (MIT) is built around PDE
``Equation`` objects and counts eigenvalues of the full Jacobian, which for a
relative equilibrium contains the symmetry modes (0 and ±iω of the frame
rotation) that must be removed before stability is judged — it would report
spurious Hopf points — and it brings ``findiff`` and ``numdifftools``.  So the
method is written out here (≈ 300 lines), following Keller's pseudo-arclength
scheme and the test functions of Kuznetsov, *Elements of Applied Bifurcation
Theory*, ch. 10.

The problem is any object with

* ``residual(u, B, ref)`` → (n,), ``jacobian(u, B, ref)`` → (n, n),
  ``d_parameter(u, B, ref)`` → (n,): G, ∂G/∂u, ∂G/∂B; ``ref`` is the previous
  accepted u (it enters phase conditions);
* ``eigenvalues(u, B)`` → the stability spectrum at a solution.

**Scheme.**  x = (u, λ) with λ = B / ``B_scale``; the norm
‖x‖² = ‖u‖²/n + λ².  Tangent t from [G_u G_λ; tₖ₋₁ᵀW] t = (0, 1); predictor
x + Δs t; corrector Newton on [G(x); tᵀW(x − x_pred)] = 0.  The step grows by
1.3 after an easy corrector (≤ 6 iterations; chord iterations with the
[G_u G_λ] of the previous point, so a step costs one finite-difference Jacobian) and halves after a failure or a turn
of the tangent by more than ~18°; |ΔB| per step is capped so the diagram is
resolved.

**Detection.**  Between two accepted points, a change in the number k of
eigenvalues with Re λ > 0 (two real eigenvalues merging into a complex pair do
not change it) is located by Brent's method in the arclength s ∈ (0, Δs) from the
earlier point, on the (k+1)-th largest real part (k the smaller count), each
evaluation a corrector solve; the tolerance in s makes B exact to far better than
10⁻⁶ relative (what limits it is the eigenvalue's accuracy, ~10⁻¹⁰).  At the
located point the crossing eigenvalue decides the kind: complex (|Im λ| >
:data:`IMAG_TOL`) a *Hopf* point (frequency |Im λ|); real a *fold* if t_λ changes
sign, otherwise a *branch point* (with the reflection symmetries of this problem a
symmetry-breaking pitchfork).

**Branch switching.**  At a pitchfork the new branch leaves along (φ, 0), φ the
null vector of G_u (its smallest right singular vector): predictor x* + h(φ, 0),
corrector with that direction, then ordinary continuation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from openmm_sedim.engine.linsolve import LinearSolveError

__all__ = ["NewtonResult", "newton", "Point", "Bifurcation", "Branch", "Continuation"]


@dataclass(frozen=True)
class NewtonResult:
    x: np.ndarray
    residual: float
    iterations: int
    converged: bool


#: With ``monotone``, the largest growth of the residual the first Newton step may cause.
MONOTONE_FIRST_GROWTH = 10.0


def newton(fun, jac, x0, tol: float, maxiter: int = 20, halvings: int = 6, J0=None,
           chord_iterations: int = 12, project=None, lu0=None, monotone: bool = False,
           floor: float | None = None) -> NewtonResult:
    """Newton's method; converged when ‖fun‖∞ ≤ tol.

    With ``J0`` (a Jacobian near x0, e.g. at the previous point of a branch) the
    first ``chord_iterations`` iterations reuse its LU factors (chord method: no new
    Jacobian, linear convergence at a rate ~ the change of the Jacobian); if they do
    not converge, full Newton goes on from the best iterate.  A full Newton step that
    raises the max-norm of the residual more than 100-fold is halved up to
    ``halvings`` times (the first step from a rough guess often raises it a little
    before the quadratic phase; damping those steps slows Newton down to a crawl).  ``project(x)``, if given, maps every new
    iterate onto a subspace (e.g. a symmetry class) that holds the solution.  ``jac(x)`` returns the
    Jacobian matrix, or a function ``solve(b)`` → dx with J dx ≈ b (matrix-free Newton–Krylov, e.g.
    the shooting of :mod:`openmm_sedim.experiments.periodic_orbits`); a solve that fails
    (:class:`numpy.linalg.LinAlgError` or :class:`~openmm_sedim.engine.linsolve.LinearSolveError`)
    ends the iteration unconverged.  ``lu0``: the LU
    factors (:func:`scipy.linalg.lu_factor`) of such a J0, already computed.  ``maxiter = 0``:
    chord iterations only.  ``monotone``: every full-Newton step (after halvings) must lower the residual,
    else the iteration ends unconverged at once — for the corrector of a continuation, whose predictor
    may lie outside Newton's basin: a step that raises the residual there leads Newton far away (at
    shooting, to states whose integration alone takes minutes), and the caller shortens the step instead.
    ``floor``: an iteration that stops — at ``maxiter``, or with ``monotone`` when no step lowers the
    residual — at a residual ≤ ``floor`` counts as converged: the residual has reached the noise of
    ``fun`` (an integration's error, which grows with the period of an orbit).
    """
    from scipy.linalg import lu_factor, lu_solve

    P = project or (lambda y: y)
    x = P(np.array(x0, dtype=np.float64))
    R = fun(x)
    res = float(np.max(np.abs(R)))
    its = 0
    if (J0 is not None or lu0 is not None) and math.isfinite(res):
        lu = lu0 if lu0 is not None else lu_factor(J0)
        for _ in range(chord_iterations):
            if res <= tol:
                return NewtonResult(x, res, its, True)
            xt = P(x + lu_solve(lu, -R))
            Rt = fun(xt)
            rt = float(np.max(np.abs(Rt)))
            its += 1
            if not rt < res:  # chord step no longer helps
                break
            x, R, res = xt, Rt, rt
    for it in range(maxiter + 1):
        if res <= tol:
            return NewtonResult(x, res, its, True)
        if it == maxiter or not math.isfinite(res):
            break
        try:
            J = jac(x)
            dx = J(-R) if callable(J) else np.linalg.solve(J, -R)
        except (np.linalg.LinAlgError, LinearSolveError):
            break
        its += 1
        full = P(x + dx)
        Rf = fun(full)
        best = (full, Rf, float(np.max(np.abs(Rf))))
        # the full step unless it raises the residual 100-fold; monotone: the first step may raise it
        # up to MONOTONE_FIRST_GROWTH-fold (from a predictor near a degenerate point, e.g. an orbit
        # family's start at a Hopf point, the first step raises it a little), later ones not at all
        growth = (MONOTONE_FIRST_GROWTH if it == 0 else 1.0) if monotone else 100.0
        step = 1.0
        for _ in range(halvings + 1):
            xt = full if step == 1.0 else P(x + step * dx)
            Rt = Rf if step == 1.0 else fun(xt)
            rt = float(np.max(np.abs(Rt)))
            if rt < growth * res:
                best = (xt, Rt, rt)
                break
            step *= 0.5
        else:
            if monotone:
                return NewtonResult(x, res, its, floor is not None and res <= floor)
        x, R, res = best
    return NewtonResult(x, res, its, floor is not None and res <= floor)


@dataclass(frozen=True)
class Point:
    """One point of a branch.  ``tangent`` in the scaled variables (u, B/B_scale)."""

    u: np.ndarray
    B: float
    tangent: np.ndarray
    eigenvalues: np.ndarray
    residual: float
    augmented: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def max_re(self) -> float:
        return float(self.eigenvalues[0].real) if len(self.eigenvalues) else math.nan

    @property
    def stable(self) -> bool:
        return self.max_re < 0.0


@dataclass(frozen=True)
class Bifurcation:
    """A located bifurcation point on a branch.

    kind : "fold", "branch_point" or "hopf"
    B : float  located to the tolerance of :class:`Continuation`
    point : Point  the state there
    frequency : float  |Im λ| of the crossing pair (Hopf), else 0 [1/time]
    null_vector : ndarray or None  φ with G_u φ ≈ 0 (fold, branch point)
    branch : str  name of the branch it was found on
    index : int  position in the branch (between points index − 1 and index)
    """

    kind: str
    B: float
    point: Point
    frequency: float
    null_vector: np.ndarray | None
    branch: str
    index: int


@dataclass
class Branch:
    name: str
    points: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)
    parent: str | None = None
    end: str = ""


#: |Im λ| below which the crossing eigenvalue counts as real [1/time] (a steady
#: bifurcation, not a Hopf point).
IMAG_TOL = 1e-7


def _unstable(lam: np.ndarray) -> int:
    return int(np.sum(lam.real > 0.0))


def _kth_real_part(lam: np.ndarray, k: int) -> float:
    """The (k+1)-th largest real part (the eigenvalue that crosses when the count goes k ↔ k+1)."""
    re = np.sort(lam.real)[::-1]
    return float(re[k]) if k < len(re) else -math.inf


class Continuation:
    """Pseudo-arclength continuation of ``problem`` in B (see the module docstring).

    Parameters
    ----------
    problem : the problem object
    B_scale : float  λ = B / B_scale in the arclength norm
    ds, ds_min, ds_max : float  initial, smallest and largest arclength step
    dB_max : float  largest |ΔB| per step
    tol : float  Newton tolerance (max-norm of the residual)
    s_tol : float  Brent tolerance in arclength for locating bifurcations
    """

    def __init__(self, problem, B_scale: float = 1000.0, ds: float = 0.05, ds_min: float = 1e-5,
                 ds_max: float = 1.0, dB_max: float = 250.0, tol: float = 1e-10, s_tol: float = 1e-12):
        self.problem = problem
        self.B_scale = float(B_scale)
        self.ds0, self.ds_min, self.ds_max = float(ds), float(ds_min), float(ds_max)
        self.dB_max = float(dB_max)
        self.tol = float(tol)
        self.s_tol = float(s_tol)
        self.n = int(problem.size)
        self.w = np.concatenate([np.full(self.n, 1.0 / self.n), [1.0]])

    # ------------------------------------------------------------------ pieces
    def _x(self, u, B):
        return np.concatenate([u, [B / self.B_scale]])

    def _augmented(self, x, ref):
        u, B = x[:-1], x[-1] * self.B_scale
        J = self.problem.jacobian(u, B, ref)
        GB = self.problem.d_parameter(u, B, ref) * self.B_scale
        return np.concatenate([J, GB[:, None]], axis=1)

    def tangent(self, u, B, ref, previous) -> np.ndarray:
        """Unit tangent (weighted norm) at a solution, oriented along ``previous``."""
        return self._unit_tangent(self._augmented(self._x(u, B), ref), previous)

    def _unit_tangent(self, M, previous) -> np.ndarray:
        A = np.concatenate([M, (previous * self.w)[None]], axis=0)
        rhs = np.zeros(self.n + 1)
        rhs[-1] = 1.0
        t = np.linalg.solve(A, rhs)
        return t / math.sqrt(float(np.sum(self.w * t * t)))

    def correct(self, x_pred, direction, ref, maxiter: int = 8, augmented=None) -> NewtonResult:
        """Newton on [G(x); directionᵀW(x − x_pred)] = 0 (chord iterations first with ``augmented``, [G_u G_λ] nearby)."""
        wd = self.w * direction

        def fun(x):
            return np.concatenate([self.problem.residual(x[:-1], x[-1] * self.B_scale, ref), [wd @ (x - x_pred)]])

        def jac(x):
            return np.concatenate([self._augmented(x, ref), wd[None]], axis=0)

        J0 = None if augmented is None else np.concatenate([augmented, wd[None]], axis=0)
        return newton(fun, jac, x_pred, self.tol, maxiter, J0=J0)

    def point(self, u, B, ref, previous_tangent) -> Point:
        """A solution with its tangent, spectrum, residual and [G_u G_λ] (for the next chord corrector)."""
        M = self._augmented(self._x(u, B), ref)
        t = self._unit_tangent(M, previous_tangent)
        lam = self.problem.eigenvalues(u, B)
        res = float(np.max(np.abs(self.problem.residual(u, B, ref))))
        return Point(np.array(u), float(B), t, lam, res, M)

    # ------------------------------------------------------------------ one branch
    def run(self, start: Point, name: str, B_min: float, B_max: float, max_steps: int = 400,
            indicator=None, stop=None, log=None) -> Branch:
        """Continue from ``start`` along ``start.tangent`` until B leaves [B_min, B_max] or ``max_steps``.

        Bifurcations between successive points are located and stored in the branch.
        The last point is clipped to B_max / B_min exactly.  ``indicator(u)`` is a
        signed measure of a broken symmetry: when it changes sign between two points the
        branch has passed through a symmetric state (where it meets another branch, at
        a pitchfork of that one); the branch ends there with ``end = "symmetric"``.
        (The crossing is not located on this branch — the corrector is singular at
        the crossing of two branches — but on the symmetric branch, where it is an
        ordinary branch point.)
        ``stop(branch)`` → True ends the branch after the current point.
        """
        log = log or (lambda s: None)
        br = Branch(name, [start])
        ds = self.ds0
        p = start
        for _ in range(max_steps):
            x0 = self._x(p.u, p.B)
            dB = abs(p.tangent[-1]) * self.B_scale
            h = min(ds, self.dB_max / dB) if dB > 0 else ds
            res = self.correct(x0 + h * p.tangent, p.tangent, p.u, augmented=p.augmented)
            q = None
            if res.converged and res.iterations <= 12:
                q = self.point(res.x[:-1], res.x[-1] * self.B_scale, p.u, p.tangent)
                if float(np.sum(self.w * q.tangent * p.tangent)) < 0.95:  # turned too much: smaller step
                    q = None
            if q is None:
                ds = 0.5 * h
                if ds < self.ds_min:
                    br.end = f"step below ds_min at B = {p.B:g}"
                    log(f"{name}: {br.end}")
                    break
                continue
            outside = q.B > B_max or q.B < B_min
            if outside:  # land exactly on the end of the interval
                Bend = B_max if q.B > B_max else B_min
                q = self._at_B(p, Bend, q)
            if indicator is not None and np.sign(indicator(p.u)) * np.sign(indicator(q.u)) < 0:
                self._detect(br, p, q, len(br.points), log)
                br.points.append(q)
                br.end = "symmetric"
                log(f"{name}: back to a symmetric state between B = {p.B:.10g} and {q.B:.10g}")
                break
            self._detect(br, p, q, len(br.points), log)
            br.points.append(q)
            p = q
            if outside:
                br.end = f"B = {q.B:g}"
                break
            if stop is not None and stop(br):
                br.end = "stopped"
                break
            ds = min(1.3 * h, self.ds_max) if res.iterations <= 6 else h
        else:
            br.end = f"max_steps at B = {p.B:g}"
        return br

    def _at_B(self, p: Point, B_end: float, q: Point) -> Point:
        """The point between p and q with B = B_end (natural-parameter corrector from the secant)."""
        f = (B_end - p.B) / (q.B - p.B)
        u0 = p.u + f * (q.u - p.u)
        direction = np.zeros(self.n + 1)
        direction[-1] = 1.0
        res = self.correct(self._x(u0, B_end), direction, p.u)
        return self.point(res.x[:-1], B_end, p.u, p.tangent)

    # ------------------------------------------------------------------ detection and location
    def _along(self, p: Point, s: float) -> Point:
        res = self.correct(self._x(p.u, p.B) + s * p.tangent, p.tangent, p.u, maxiter=20, augmented=p.augmented)
        if not res.converged:
            raise RuntimeError(f"corrector failed at s = {s:g} from B = {p.B:g}")
        return self.point(res.x[:-1], res.x[-1] * self.B_scale, p.u, p.tangent)

    def _detect(self, br: Branch, p: Point, q: Point, index: int, log) -> None:
        n_p, n_q = _unstable(p.eigenvalues), _unstable(q.eigenvalues)
        if n_p == n_q:  # (two real eigenvalues that merge into a pair do not change the count)
            return
        k = min(n_p, n_q)
        s_end = float(np.sum(self.w * p.tangent * (self._x(q.u, q.B) - self._x(p.u, p.B))))
        psi = lambda s: _kth_real_part((p if s == 0.0 else self._along(p, s)).eigenvalues, k)  # noqa: E731
        try:
            s_star = brentq(psi, 0.0, s_end, xtol=self.s_tol, rtol=4 * np.finfo(float).eps, maxiter=100)
        except ValueError:  # no sign change of the tracked eigenvalue: keep the middle of the bracket
            s_star = 0.5 * s_end
        b = self._along(p, s_star)
        lam = b.eigenvalues
        crit = lam[int(np.argmin(np.abs(lam.real)))]
        if abs(crit.imag) > IMAG_TOL:
            bif = Bifurcation("hopf", b.B, b, float(abs(crit.imag)), None, br.name, index)
        else:
            fold = np.sign(p.tangent[-1]) != np.sign(q.tangent[-1])
            J = self.problem.jacobian(b.u, b.B, p.u)
            phi = np.linalg.svd(J)[2][-1]
            bif = Bifurcation("fold" if fold else "branch_point", b.B, b, 0.0, phi, br.name, index)
        br.bifurcations.append(bif)
        log(f"{br.name}: {bif.kind} at B = {bif.B:.10g}" + (f", frequency {bif.frequency:.6g}" if bif.kind == "hopf" else ""))

    def switch(self, bif: Bifurcation, h: float = 0.05) -> Point:
        """First point of the branch that leaves a branch point along (φ, 0)."""
        b = bif.point
        phi = bif.null_vector
        d = np.concatenate([phi, [0.0]])
        d /= math.sqrt(float(np.sum(self.w * d * d)))
        res = self.correct(self._x(b.u, b.B) + h * d, d, b.u)
        if not res.converged:
            raise RuntimeError(f"branch switching at B = {b.B:g} failed (residual {res.residual:.3g})")
        return self.point(res.x[:-1], res.x[-1] * self.B_scale, b.u, d)
