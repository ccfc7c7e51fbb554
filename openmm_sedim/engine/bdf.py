"""Variable-order, variable-step BDF/NDF integrator for dr/dt = v(r) = H(r)·F(r).

The algorithm is the quasi-constant-step backward-difference form of Shampine &
Reichelt (the NDF of MATLAB's ode15s: L. F. Shampine, M. W. Reichelt, "The MATLAB
ODE suite", SIAM J. Sci. Comput. 18, 1 (1997)), ported from SciPy's
``scipy/integrate/_ivp/bdf.py`` (BSD-3-Clause; the same coefficients κ, γ, α, the
difference-array update and rescaling ``change_D``, the Newton iteration and the
order/step selection).  The state is the array D of backward differences of the
interpolating polynomial at spacing h (D[0] = r_n, D[j] = ∇ʲ r_n).  A step of
order k predicts r⁽⁰⁾ = Σ_{j≤k} D[j] and solves

    r − r⁽⁰⁾ = c v(r) − ψ,    c = h/α_k,   ψ = Σ_{1≤j≤k} γ_j D[j] / α_k

by modified Newton with the matrix I + c H_kk K_k of the package's approximate
Jacobian W = −H_kk K_k (block-diagonal over filaments: the same matrix and the same
solver, :mod:`openmm_sedim.engine.linsolve`, as :class:`RosenbrockW`).  The LU is
refactored only when c changes; the Jacobian is recomputed when Newton fails to
converge with one formed in an earlier step, and (see below) at the start of the
steps right after such a failure.  A multistep method keeps the Jacobian and the
factors over many steps, which a Rosenbrock method cannot.

Differences from SciPy:

* the error norm is RMS(error)/``tolerance`` over all coordinates, ``tolerance``
  an absolute length in b (positions are not translation invariant, so no rtol);
  the Newton tolerance is 30 × SciPy's with rtol = ``tolerance`` (capped at 0.3), and Newton
  carries its contraction rate over steps as CVODE does, so that one iteration can suffice
  (:data:`NEWTON_TOL_MAX`);
* the first step (and the first step after a restart) is ``dt``;
* a step rejected for its error refactors at the new c (SciPy keeps the stale LU);
* after a kept Jacobian failed, the next 1 step forms a fresh one at its start
  (at the predictor) instead of trying the kept one first; each time the kept one
  fails again right after such a run, the run doubles (up to :data:`FRESH_MAX`), and
  it ends when a kept one converges.  While the shape changes, a one-step-old W
  makes Newton diverge (c k_b × the bonds' rotation couples the stiff bonds into the
  soft modes: measured contraction 0.3–1.5 against 0.003–0.1 with a fresh W, one
  filament, B = 1000), so SciPy's rule spends two velocity evaluations and an LU on
  a failed attempt in most steps of a transient; this rule saves ~30 % of the
  evaluations there (one filament, tolerance 3e-5: 343 → 242); where a kept one would
  converge it costs at most one run of fresh Jacobians;
* the second attempt of a step, with a fresh Jacobian after the kept one failed, starts
  from the velocity at the same predictor that the first attempt evaluated (SciPy
  evaluates it again): one velocity evaluation less per such failure, the same bits;
* the order and step change decided after a step is applied at the start of the
  next one, so that :meth:`BDF.interpolate` and :meth:`BDF.get_state` see the
  polynomial of the step just taken;
* a step is never clipped by ``dt_limit``: when the natural step overshoots it,
  :meth:`BDF.advance` returns the dense output at ``t + dt_limit`` and the rest of
  the step on the next call (the history is untouched: a run cut into
  ``run_until`` pieces takes the same steps, bit for bit, as one run).

The history restarts (order 1, step ``dt``) when :meth:`BDF.advance` gets other
positions than the ones it returned last, another :class:`Dynamics` or another
field B.  Noise is refused: random kicks make the history invalid.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from openmm_sedim.engine.dynamics import all_finite
from openmm_sedim.engine.integrators import _Adaptive
from openmm_sedim.engine.linsolve import LinearSolveError
from openmm_sedim.errors import BlowUpError

if TYPE_CHECKING:
    from openmm_sedim.engine.dynamics import Dynamics

MAX_ORDER = 5
NEWTON_MAXITER = 4
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
#: Longest run of steps that form a fresh Jacobian at their start after kept ones failed.
FRESH_MAX = 8
#: Newton stops when its remaining error, estimated as rate / (1 − rate) × the last correction
#: (SciPy's ``solve_bdf_system``), is below the Newton tolerance in the error norm:
#: min(NEWTON_TOL_MAX, NEWTON_TOL_SCALE × √tolerance), floored at 10 ε / tolerance; SciPy's form
#: min(0.03, √rtol) with 30× its scale (0.3 at the default 1e-4, 0.095 at 1e-5, 0.03 at 1e-6;
#: SciPy: 0.01, 0.003, 0.001).  The contraction rate is carried over iterations and steps (CVODE's
#: ``crate``): each iteration after the first sets it to max(CRATE_DOWN × the carried rate, the
#: measured rate), a fresh Jacobian resets it to 1 (unknown), and with a carried rate below 1 the
#: first iteration of a step can converge.  SciPy's rule, with no carried rate, costs two velocity
#: evaluations per step at least (kicked one-filament transient at 1e-5: 111 against 141 evaluations,
#: errors 4.5e-5 and 6.6e-5, ``tests/test_bdf.py::test_newton_rule_saves_evaluations_at_the_same_accuracy``).
NEWTON_TOL_MAX = 0.3
NEWTON_TOL_SCALE = 30.0
CRATE_DOWN = 0.3
#: The Krylov solves of a Newton iteration stop at an RMS residual of KRYLOV_TOL × ``tolerance``
#: [b]: CVODE's linear-solve tolerance (``eplifac`` 0.05 × ``nlscoef`` 0.1) in the error norm.
KRYLOV_TOL = 0.005
_EPS = float(np.finfo(float).eps)
_KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])  # NDF coefficients (κ₅ = 0: BDF5)
_GAMMA = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
_ALPHA = (1.0 - _KAPPA) * _GAMMA
_ERROR_CONST = _KAPPA * _GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)


def _compute_R(order: int, factor: float) -> np.ndarray:
    """Matrix that changes the difference array to a step ``factor`` times the old one."""
    i = np.arange(1, order + 1)[:, None]
    j = np.arange(1, order + 1)
    M = np.zeros((order + 1, order + 1))
    M[1:, 1:] = (i - 1 - factor * j) / i
    M[0] = 1.0
    return np.cumprod(M, axis=0)


_U = [_compute_R(k, 1.0) for k in range(MAX_ORDER + 1)]


def change_D(D: np.ndarray, order: int, factor: float) -> None:
    """Rescale the differences D[:order+1] in place to a step ``factor`` times the old one."""
    RU = _compute_R(order, factor) @ _U[order]
    D[:order + 1] = RU.T @ D[:order + 1]


#: Stability-limit detection (:func:`stability_root`): the dominant root counts as a barrier above
#: this ratio of squared norms per step (|ζ| > 0.99); Hindmarsh's and CVODE's ``rrcut``.
STALD_CUT = 0.98
#: Rows of norms the root estimate uses (the last accepted steps).
STALD_ROWS = 5
_TINY = 1e-10


def stald_columns(D: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three vectors of the stability-limit estimate from the differences D of the step just taken.

    h^j r⁽ʲ⁾ of the interpolating polynomial at its newest point for j = q−1, q and the correction
    ∇^(q+1) r_n (= D[q+1] after the update): D[q−1] + (q−1)/2 D[q], D[q], D[q+1].  The first is not the
    plain D[q−1]: for one mode r_n ∝ ζⁿ the differences are D[j] = wʲ r_n, w = 1 − 1/ζ, and the norms of
    wʲ alone carry |w| only, while the (q−1)/2 D[q] term brings Re w, from which
    :func:`stability_root` checks its root against 1/|1 − w|² = |ζ|².
    """
    return D[order - 1] + 0.5 * (order - 1) * D[order], D[order], D[order + 1]


def stability_root(s: np.ndarray, order: int) -> tuple[float, int]:
    """Dominant root of the step-to-step error propagation from five steps of norms (STALD).

    The stability-limit detection of Hindmarsh ("Detecting stability barriers in BDF solvers", in
    *Computational Ordinary Differential Equations*, Cash & Gladwell eds., Oxford 1992; CVODE's
    ``CVodeSetStabLimDet``), written from the published algorithm.

    Parameters
    ----------
    s : array (5, 3)
        Squared scaled norms of the three :func:`stald_columns` (degrees q−1, q, q+1) after five
        accepted steps of one order q at a near-constant step, row 0 the latest; any common scale.
    order : int
        q ≥ 3.

    Returns
    -------
    (rr, code)
        ``code`` > 0: a consistent estimate rr of |ζ|², ζ the dominant root (1: the ratios of
        consecutive norms are constant; 2: the common root of the three quartics below; 3: the same
        after Newton corrections).  ``code`` < 0: no estimate (rr NaN): −1 a norm near zero, −2/−3
        constant ratios that differ between the columns, −4/−5 no common root, −6 Newton did not fit
        all three, −7 the rest of the data is not one oscillation, −8/−9 the three columns do not
        belong to one mode of root rr.

    Notes
    -----
    Model: along the steps the error is dominated by a complex pair ζ, ζ̄ (a real system), so a column
    x_n = Re(u ζⁿ) has ‖x_n‖² = rrⁿ (A + B cos(2nθ + φ)), rr = |ζ|².  Such a sequence (as also
    a rrⁿ + b ρⁿ) satisfies, for any five consecutive values s₁ … s₅ (newest first),
    p(r) = (s₁s₃ − s₂²) + (s₂s₃ − s₁s₄) r + (s₂s₅ − s₃s₄) r³ + (s₄² − s₃s₅) r⁴ = 0 at r = rr;
    rr is the root common to the three columns' quartics (the other roots differ).  Given rr,
    tᵢ = rr^(i−1) sᵢ is A + B cos(2θ i + φ) (times a constant): its differences give
    c = 4 sin²θ = −Δ³t/Δt ∈ (0, 4] and remove the oscillating part from s₃, leaving σ² ∝ A, the
    mean squared norm.  For one mode, A_{q+1}/A_q = |w|² and A_{q−1}/A_q = |1 + (q−1)w/2|²/|w|²
    (:func:`stald_columns`), whence 1/(1 − 2/(q−1)·(ratp·ratm − 1 − (q²−1)/4·ratp)) = 1/|1 − w|² = rr:
    the estimate counts only when this agrees with rr to 0.01.  A real dominant root (constant
    ratios, method 1) is within the model as θ = 0 only up to noise: exact geometric data have
    Δt = 0 and give −7.  Tolerances: Hindmarsh's (1e-4 and 5e-4 on the spread of the ratios, 1e-3 on
    the quartics' residual, 0.01 on the check).
    """
    s = np.asarray(s, dtype=np.float64)
    if s.shape != (STALD_ROWS, 3):
        raise ValueError(f"stability_root needs norms of shape ({STALD_ROWS}, 3), got {s.shape}")
    if not (isinstance(order, (int, np.integer)) and 3 <= order <= MAX_ORDER):
        raise ValueError(f"stability_root needs an order in [3, {MAX_ORDER}], got {order!r}")
    nan = math.nan
    if not np.all(np.isfinite(s)):
        return nan, -1
    smax = s.max(axis=0)
    if np.any(s.min(axis=0) < _TINY * smax):
        return nan, -1
    x = s / smax  # each column on its own scale (the roots do not change)
    ratios = x[:-1] / x[1:]
    mean = ratios.mean(axis=0)
    spread = np.abs((ratios ** 2).mean(axis=0) - mean ** 2)
    if spread.min() < 1e-4 ** 2:  # a column with constant ratios: all three must have the same
        if spread.max() > 5e-4 ** 2:
            return nan, -2
        rr = float(mean.mean())
        if np.max(np.abs(mean - rr)) > 5e-4:
            return nan, -3
        code = 1
    else:
        s1, s2, s3, s4, s5 = x
        # rows: the columns; p(r) = Q[:, 0] r⁴ + Q[:, 1] r³ + Q[:, 2] r + Q[:, 3]
        Q = np.stack([s4 * s4 - s3 * s5, s2 * s5 - s3 * s4, s2 * s3 - s1 * s4, s1 * s3 - s2 * s2], axis=1)

        def p(r: float) -> np.ndarray:
            return Q @ np.array([r ** 4, r ** 3, r, 1.0])

        # a common root solves Q[:, :3] (r⁴, r³, r) = −Q[:, 3]: r is the third unknown
        M = Q[:, :3]
        if abs(np.linalg.det(M)) < _TINY * np.prod(np.abs(M).max(axis=1)):
            return nan, -4
        rr = float(np.linalg.solve(M, -Q[:, 3])[2])
        if not (_TINY <= rr <= 100.0):
            return nan, -5
        code = 2
        if np.abs(p(rr)).max() >= 1e-3:
            code = 3
            for _ in range(3):  # Newton on each column's quartic; keep the candidate that fits all best
                slope = Q[:, 0] * 4.0 * rr ** 3 + Q[:, 1] * 3.0 * rr ** 2 + Q[:, 2]
                with np.errstate(divide="ignore", invalid="ignore"):
                    step = np.where(np.abs(slope) > _TINY, -p(rr) / slope, 0.0)
                candidates = rr + step
                fits = [float(np.abs(p(float(c))).max()) for c in candidates]
                best = int(np.argmin(fits))
                rr = float(candidates[best])
                if fits[best] < 1e-3:
                    break
            else:
                return nan, -6
    # the mean squared norm of each column at the third row, and the check of rr
    t = x[:4] * rr ** np.arange(4)[:, None]
    d1 = t[:-1] - t[1:]
    d2 = d1[:-1] - d1[1:]
    d3 = d2[0] - d2[1]
    if np.any(np.abs(d1[1]) < _TINY):
        return nan, -7
    c = -d3 / d1[1]
    if np.any(c < _TINY) or np.any(c > 4.0):
        return nan, -7
    sigma2 = (x[2] + d2[1] / c / rr ** 2) * smax
    if sigma2[1] < _TINY * smax[1]:
        return nan, -8
    ratp, ratm = sigma2[2] / sigma2[1], sigma2[0] / sigma2[1]
    den = 1.0 - 2.0 / (order - 1) * (ratp * ratm - 1.0 - 0.25 * (order * order - 1) * ratp)
    if abs(den) < _TINY:
        return nan, -8
    if abs(1.0 / den - rr) > 0.01:
        return nan, -9
    return rr, code


class BDF(_Adaptive):
    """Adaptive variable-order (1–5) BDF/NDF with modified Newton (see the module docstring).

    Parameters
    ----------
    dt : float
        First step after a (re)start [γ₀b³/κ].
    tolerance : float
        Accepted RMS local error per bead coordinate [b] (as ``RosenbrockW``).
    dt_min, dt_max : float
        Bounds of the step [γ₀b³/κ]; needing a step below ``dt_min`` stops the run.
    linear_solver : {"auto", "direct", "krylov"}
        See :func:`openmm_sedim.engine.linsolve.make_linear_solver`.
    max_order : int
        Highest order, 1 … :data:`MAX_ORDER`.  Orders 3–5 are not A-stable; 2 keeps the
        method A-stable.
    stability_detection : bool
        Stability-limit detection (:func:`stability_root`): after each step of order q ≥ 3 that
        follows q + 4 others of the same order, estimate the dominant root of the error propagation
        from the last :data:`STALD_ROWS` steps; when it is consistent and above :data:`STALD_CUT`,
        the next step has order q − 1 and the step that the error estimate of order q − 1 allows.

    Counters: ``n_accepted``, ``n_rejected`` (steps), ``n_rhs`` (velocity
    evaluations), ``n_jacobian`` (Jacobians), ``n_lu`` (factorizations),
    ``n_restarts`` (history starts), ``n_stald`` (orders lowered by the detection).
    """

    name = "bdf"

    def __init__(self, dt: float = 0.01, tolerance: float = 1e-4, dt_min: float = 1e-7, dt_max: float = 100.0,
                 linear_solver: str = "auto", max_order: int = MAX_ORDER, stability_detection: bool = False):
        if not (isinstance(max_order, int) and 1 <= max_order <= MAX_ORDER):
            raise ValueError(f"max_order must be an integer in [1, {MAX_ORDER}], got {max_order!r}")
        if not isinstance(stability_detection, bool):
            raise ValueError(f"stability_detection must be true or false, got {stability_detection!r}")
        super().__init__(dt, tolerance, dt_min, dt_max, linear_solver)
        self.max_order = max_order
        self.stability_detection = stability_detection
        self.newton_tol = max(10.0 * _EPS / self.tolerance, min(NEWTON_TOL_MAX, NEWTON_TOL_SCALE * self.tolerance ** 0.5))
        self._krylov_atol = KRYLOV_TOL * self.tolerance
        self.n_rhs = self.n_jacobian = self.n_lu = self.n_restarts = self.n_stald = 0
        self._crate = 1.0  # Newton's contraction rate carried over steps (1: unknown)
        self._D: np.ndarray | None = None  # differences, (MAX_ORDER + 3, 3n); None: restart at the next advance
        self.order = 1  # order of the polynomial in D
        self._h_D = 0.0  # the spacing D is expressed in
        self._h_next = 0.0  # step decided after the last accepted step
        self._order_next = 1
        self.n_equal_steps = 0
        self._fresh_left = 0  # steps still to start with a fresh Jacobian
        self._fresh_window = 0  # length of the last such run (0: the kept Jacobian last converged)
        self._stald = np.zeros((STALD_ROWS, 3))  # squared norms of stald_columns, latest step first
        self._n_same_order = 0  # accepted steps since the order last changed
        self._J_pos: np.ndarray | None = None  # positions of the solver's Jacobian
        self._g: float | None = None  # c of the solver's LU (None: not factored)
        self._rebuild = False  # set_state: rebuild the factors at (J_pos, g) at the next advance
        self._dyn: Any = None
        self._B = math.nan
        self._tau = 0.0  # driver time − internal time (≤ 0: the rest of the last step is still to return)
        self._seg = (0.0, 0.0)  # the last returned step as offsets from the internal time, for interpolate()
        self._y_out: np.ndarray | None = None  # positions returned inside the last step (when tau < 0)

    # ------------------------------------------------------------------ helpers
    def _rms(self, x: np.ndarray) -> float:
        return math.sqrt(float(np.dot(x, x))) / math.sqrt(x.size) / self.tolerance  # (np.linalg.norm's bits)

    def _dense(self, tau: float) -> np.ndarray:
        """The polynomial of the last accepted step at internal time + tau (tau ≤ 0), flat."""
        D, k, h = self._D, self.order, self._h_D
        assert D is not None
        p = np.empty(k)
        prod = 1.0
        for j in range(k):  # the cumulative product Π_{i≤j} (τ + h i)/(h (i + 1)), as np.cumprod forms it
            prod *= (tau + h * j) / (h * (j + 1))
            p[j] = prod
        return D[0] + p @ D[1:k + 1]

    def _continues(self, dyn, pos: np.ndarray) -> bool:
        """True when ``pos`` and ``dyn`` are those of the last returned step."""
        D = self._D
        if D is None or (self._dyn is not None and dyn is not self._dyn) or dyn.B != self._B:
            return False
        ref = self._y_out if self._tau < 0.0 else D[0]
        assert ref is not None
        return pos.size == ref.size and bool(np.equal(pos.reshape(-1), ref).all())  # (np.array_equal's test, unwrapped)

    def _start(self, dyn, solver, pos: np.ndarray) -> None:
        """New history at ``pos``: order 1, step ``dt``, Jacobian at ``pos``."""
        y = np.array(pos, dtype=np.float64).reshape(-1)
        f = dyn.velocity(y.reshape(-1, 3))
        self.n_rhs += 1
        h = min(self.dt, self.dt_max)
        D = np.zeros((MAX_ORDER + 3, y.size))
        D[0] = y
        D[1] = h * f.reshape(-1)
        self._D = D
        self.order = self._order_next = 1
        self._h_D = self._h_next = h
        self.n_equal_steps = 0
        self._fresh_left = self._fresh_window = 0
        self._stald[:] = 0.0
        self._n_same_order = 0
        self._tau = 0.0
        self._seg = (0.0, 0.0)
        self._y_out = None
        self._jacobian(dyn, solver, y)
        self._dyn, self._B = dyn, dyn.B
        self.n_restarts += 1

    def _jacobian(self, dyn, solver, y: np.ndarray) -> None:
        solver.jacobian(dyn, y.reshape(-1, 3))
        self._J_pos = y
        self._g = None
        self._crate = 1.0
        self.n_jacobian += 1

    def _newton(self, dyn, solver, y_predict: np.ndarray, c: float, psi: np.ndarray,
                f_predict: np.ndarray | None = None):
        """Modified Newton for r − r⁽⁰⁾ = c v(r) − ψ (SciPy's ``solve_bdf_system`` with a carried
        rate, :data:`NEWTON_TOL_MAX`).  ``f_predict``: v(r⁽⁰⁾) when already known (a second attempt
        at the same predictor), else None.

        Returns (converged, iterations, r, d = r − r⁽⁰⁾, v(r⁽⁰⁾) or None when not evaluated)."""
        tol = self.newton_tol
        y = y_predict.copy()
        d = np.zeros(y.size)
        dy_norm_old = None
        converged = False
        k = 0
        for k in range(NEWTON_MAXITER):
            if not all_finite(y):
                break
            if k == 0 and f_predict is not None:
                f = f_predict
            else:
                f = dyn.velocity(y.reshape(-1, 3))
                self.n_rhs += 1
                if k == 0:
                    f_predict = f
            rhs = c * f.reshape(-1)
            rhs -= psi
            rhs -= d
            try:
                dy = solver.solve(rhs.reshape(-1, 3), self._krylov_atol).reshape(-1)
            except LinearSolveError:
                break
            dy_norm = self._rms(dy)
            if dy_norm_old is None:
                rate = self._crate if self._crate < 1.0 else None
            else:
                rate = dy_norm / dy_norm_old
                self._crate = max(CRATE_DOWN * self._crate, rate)
                if rate >= 1.0 or rate ** (NEWTON_MAXITER - k) / (1.0 - rate) * dy_norm > tol:
                    break
            y += dy
            d += dy
            if dy_norm == 0.0 or (rate is not None and rate / (1.0 - rate) * dy_norm < tol):
                converged = True
                break
            dy_norm_old = dy_norm
        return converged, k + 1, y, d, f_predict

    def _reject(self, D: np.ndarray, h: float, factor: float, t: float, why: str) -> float:
        self.n_rejected += 1
        h *= factor
        change_D(D, self.order, factor)
        self.n_equal_steps = 0
        self._h_D = h
        if h < self.dt_min:
            raise BlowUpError(
                "dt_min",
                f"the BDF step fell to {h:.3g} < integrator.dt_min = {self.dt_min:g} ({why}); "
                "the dynamics is unstable or too stiff",
                t,
            )
        return h

    # ------------------------------------------------------------------ one internal step
    def _step(self, dyn, solver, t: float) -> float:
        """One accepted step of the history; returns its length."""
        D = self._D
        assert D is not None
        h = min(self._h_next, self.dt_max)
        if self._order_next != self.order or h != self._h_D:
            change_D(D, self._order_next, h / self._h_D)
            if self._order_next != self.order:
                self._n_same_order = 0
            self.order = self._order_next
            self._h_D = h
        order = self.order
        current_jac = False
        stale_failed = False
        proactive = self._fresh_left > 0
        while True:
            y_predict = np.add.reduce(D[:order + 1], axis=0)  # (D[:order + 1].sum(axis=0) without its wrapper)
            psi = _GAMMA[1:order + 1] @ D[1:order + 1] / _ALPHA[order]
            c = h / _ALPHA[order]
            if proactive and not current_jac:  # a kept Jacobian failed lately: form one now
                self._jacobian(dyn, solver, y_predict)
                current_jac = True
            f_predict = None  # v at this predictor, kept for a second attempt with a fresh Jacobian
            while True:
                if self._g != c:
                    solver.refactor(c)
                    self._g = c
                    self.n_lu += 1
                converged, n_iter, y_new, d, f_predict = self._newton(dyn, solver, y_predict, c, psi, f_predict)
                if converged or current_jac:
                    break
                stale_failed = True
                self._jacobian(dyn, solver, y_predict)
                current_jac = True
            if not converged:
                h = self._reject(D, h, 0.5, t, "Newton did not converge")
                continue
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            error_norm = self._rms(_ERROR_CONST[order] * d)
            if error_norm > 1.0:
                factor = max(MIN_FACTOR, safety * error_norm ** (-1.0 / (order + 1)))
                h = self._reject(D, h, factor, t, f"error estimate {error_norm:.3g}× the tolerance")
                continue
            break
        # accepted: D^{j+1} r_{n+1} = D^j r_{n+1} − D^j r_n (SciPy's update)
        self.n_accepted += 1
        if proactive:
            self._fresh_left -= 1
        elif stale_failed:  # a kept Jacobian failed: form fresh ones for 1, 2, 4, … steps while that repeats
            self._fresh_window = min(FRESH_MAX, 2 * self._fresh_window) if self._fresh_window else 1
            self._fresh_left = self._fresh_window
        else:
            self._fresh_window = 0
        self.n_equal_steps += 1
        D[order + 2] = d - D[order + 1]
        D[order + 1] = d
        for i in reversed(range(order + 1)):
            D[i] += D[i + 1]
        self._h_next, self._order_next = h, order
        if self.n_equal_steps >= order + 1:  # choose the order and step for the next step
            e_m = self._rms(_ERROR_CONST[order - 1] * D[order]) if order > 1 else math.inf
            e_p = self._rms(_ERROR_CONST[order + 1] * D[order + 2]) if order < self.max_order else math.inf
            with np.errstate(divide="ignore"):
                factors = np.array([e_m, error_norm, e_p]) ** (-1.0 / np.arange(order, order + 3))
            self._order_next = order + int(np.argmax(factors)) - 1
            self._h_next = h * min(MAX_FACTOR, safety * float(np.max(factors)))
            self.n_equal_steps = 0
        self._n_same_order += 1
        if self.stability_detection and order >= 3:
            self._stald[1:] = self._stald[:-1]
            self._stald[0] = [self._rms(x) ** 2 for x in stald_columns(D, order)]
            if self._n_same_order >= order + STALD_ROWS and self._order_next >= order:
                rr, code = stability_root(self._stald, order)
                if code > 0 and rr > STALD_CUT:  # at a stability barrier: one order down
                    self._order_next = order - 1
                    e_m = self._rms(_ERROR_CONST[order - 1] * D[order])
                    self._h_next = h * (min(MAX_FACTOR, safety * e_m ** (-1.0 / order)) if e_m > 0.0 else MAX_FACTOR)
                    self.n_equal_steps = 0
                    self.n_stald += 1
        return h

    # ------------------------------------------------------------------ interface
    def advance(self, dyn: Dynamics, pos: np.ndarray, t: float, dt_limit: float = math.inf) -> tuple[np.ndarray, float]:
        if dyn.noise_variance_rate > 0.0:
            raise ValueError("the BDF integrator cannot run with noise (noise.amplitude or noise.kT > 0): "
                             "random kicks invalidate its multistep history; use method = \"rosenbrock\" or \"theta\"")
        solver = self._linear(dyn)
        if not self._continues(dyn, pos):
            self._start(dyn, solver, pos)
        elif self._rebuild:
            assert self._J_pos is not None
            solver.restore(dyn, self._J_pos.reshape(-1, 3), self._g)
            self._dyn = dyn
        self._rebuild = False
        D = self._D
        assert D is not None
        if self._tau < 0.0:  # the rest of a step that overshot the last dt_limit
            rest = -self._tau
            if dt_limit >= rest:
                return self._out(D[0].reshape(-1, 3).copy(), (self._tau, 0.0), rest)
            return self._out(None, (self._tau, self._tau + dt_limit), dt_limit)
        h = self._step(dyn, solver, t)
        if h <= dt_limit:
            return self._out(D[0].reshape(-1, 3).copy(), (-h, 0.0), h)
        return self._out(None, (-h, dt_limit - h), dt_limit)

    def _out(self, new: np.ndarray | None, seg: tuple[float, float], h: float) -> tuple[np.ndarray, float]:
        """Return a step covering ``seg`` (offsets from the internal time); ``new`` None: dense output."""
        self._seg = seg
        self._tau = seg[1]
        if new is None:
            y = self._dense(seg[1])
            self._y_out = y
            new = y.reshape(-1, 3).copy()
        else:
            self._y_out = None
        self.last_dt = h
        return new, h

    def interpolate(self, dyn: Dynamics, theta: float) -> np.ndarray:
        """Dense output: positions at t₀ + θh, 0 ≤ θ ≤ 1, inside the last returned step,
        from the BDF polynomial of the step (degree = its order, no extra evaluation)."""
        if self._D is None or self._seg == (0.0, 0.0):
            raise RuntimeError("interpolate() needs an accepted step")
        a, b = self._seg
        return self._dense(a + float(theta) * (b - a)).reshape(-1, 3)

    def get_state(self) -> dict:
        """Counters and, once a history exists, everything a resume needs to continue bit
        for bit: the differences D, the order, the steps, the positions and c of the
        solver's Jacobian and LU (rebuilt by :meth:`set_state` at the next step)."""
        state = super().get_state()
        if self._D is not None:
            state.update(D=self._D.copy(), order=self.order, order_next=self._order_next, h_D=self._h_D,
                         h_next=self._h_next, n_equal_steps=self.n_equal_steps, fresh_left=self._fresh_left,
                         fresh_window=self._fresh_window, stald=self._stald.copy(),
                         n_same_order=self._n_same_order, J_pos=self._J_pos, g=self._g, crate=self._crate,
                         B=self._B, tau=self._tau, seg=list(self._seg))
        return state

    def set_state(self, state: dict) -> None:
        super().set_state(state)
        self._dyn = None
        self._rebuild = False
        if "D" not in state:
            self._D = None
            return
        self._D = np.array(state["D"], dtype=np.float64)
        self.order = int(state["order"])
        self._order_next = int(state["order_next"])
        self._h_D = float(state["h_D"])
        self._h_next = float(state["h_next"])
        self.n_equal_steps = int(state["n_equal_steps"])
        self._fresh_left = int(state["fresh_left"])
        self._fresh_window = int(state["fresh_window"])
        # (checkpoints of before the detection lack them: its history starts anew)
        self._stald = np.array(state.get("stald", np.zeros((STALD_ROWS, 3))), dtype=np.float64).reshape(STALD_ROWS, 3)
        self._n_same_order = int(state.get("n_same_order", 0))
        self._J_pos = np.array(state["J_pos"], dtype=np.float64).reshape(-1)
        self._g = None if state["g"] is None else float(state["g"])
        self._crate = float(state.get("crate", 1.0))  # (checkpoints of before the carried rate: unknown)
        self._B = float(state["B"])
        self._tau = float(state["tau"])
        self._seg = (float(state["seg"][0]), float(state["seg"][1]))
        self._y_out = self._dense(self._tau) if self._tau < 0.0 else None
        self._rebuild = True
