"""Time integrators for dr/dt = v(r) = H(r)·F(r).

Both integrators are objects separate from the driver.  ``advance(dyn, pos, t,
dt_limit)`` takes one accepted step of at most ``dt_limit`` and returns the new
positions and the step actually taken; the driver adds noise and reports.

* :class:`ExplicitEuler` — r ← r + dt·v(r), fixed dt; the reference.  Stable only
  for dt < 2/λ_max(H·K): 0.0048 free-draining and 0.019 with RPY at the default
  bond stiffness k_b = 100 (the brief's dt = 0.004 is safe for both).
* :class:`ThetaMaruyama` — for thermal noise: the linearly implicit θ = ½
  (Crank–Nicolson) Euler–Maruyama step with the noise *inside* the linear solve,
  fixed dt::

      (I − (h/2) W) Δ = h v(r) + √(2k_BT h) H^{1/2} ξ (+ √(2Dh) ξ'),   r ← r + Δ

  For the linearised bonded dynamics (W = J) its stationary covariance is exactly
  k_BT K⁻¹ at any h, so bond and bending fluctuations obey equipartition even when
  h is far above the bond relaxation time.  (Adding the noise after a stiff
  implicit step, as the adaptive integrator would, inflates ⟨δl²⟩ roughly
  by (1 + λh)²/(2λh) and is refused for k_BT > 0.)
* :class:`RosenbrockW` — the two-stage, second-order Rosenbrock-W method ROS2
  (Verwer, Spee, Blom & Hundsdorfer, SIAM J. Sci. Comput. 20, 1456 (1999)),
  γ = 1 + 1/√2::

      (I − γ h W) k₁ = v(r)
      (I − γ h W) k₂ = v(r + h k₁) − 2 k₁
      r₁ = r + (3/2) h k₁ + (1/2) h k₂

  with W = −H_kk K_k block-diagonal over filaments (H_kk the filament's self
  mobility, K_k the Hessian of its bond + bending energy).  A W-method keeps its
  order for any W, so neglecting ∂H/∂r and the inter-filament blocks costs
  stability margin, never accuracy.  The embedded first-order solution r + h k₁
  (linearly implicit Euler) gives the error estimate e = (h/2)(k₁ + k₂); a step is
  accepted when RMS(e) ≤ tolerance (an absolute length in b) + the RMS random
  displacement of the same step (√(2(D + k_BT/γ₀)h) when there is noise: a
  deterministic error below the step's own random kick is not resolved), and the
  next step is h·min(5, max(0.2, 0.9·(tol/RMS(e))^{1/2})).
"""

from __future__ import annotations

import math

import numpy as np
import openmm.unit as u
import scipy.linalg as sla

from openmm_sedim.errors import BlowUpError

GAMMA_ROS2 = 1.0 + 1.0 / math.sqrt(2.0)


class _Base:
    adaptive = False

    def __init__(self, dt: float):
        self.dt = float(dt)  # fixed (euler) or trial (rosenbrock) step
        self.n_accepted = 0
        self.n_rejected = 0
        self.last_dt = float(dt)

    def getStepSize(self):
        """Current step as an OpenMM Quantity (time unit labelled ps), for stock reporters."""
        return self.last_dt * u.picoseconds

    def get_state(self) -> dict:
        """Integrator state for checkpoints."""
        return {"dt": self.dt, "last_dt": self.last_dt, "n_accepted": self.n_accepted, "n_rejected": self.n_rejected}

    def _accept_fixed(self, new: np.ndarray, h: float, t: float, what: str):
        """Bookkeeping of a fixed-step method's step; non-finite positions stop the run."""
        if not np.all(np.isfinite(new)):
            raise BlowUpError("nan", f"positions became non-finite in {what} step of dt = {h:g}; reduce integrator.dt", t)
        self.n_accepted += 1
        self.last_dt = h
        return new, h

    def set_state(self, state: dict) -> None:
        self.dt = float(state["dt"])
        self.last_dt = float(state["last_dt"])
        self.n_accepted = int(state["n_accepted"])
        self.n_rejected = int(state["n_rejected"])


class ExplicitEuler(_Base):
    """Fixed-step explicit Euler, r ← r + dt·H·F."""

    name = "euler"

    def advance(self, dyn, pos: np.ndarray, t: float, dt_limit: float = math.inf):
        h = min(self.dt, dt_limit)
        return self._accept_fixed(pos + h * dyn.velocity(pos), h, t, "an explicit Euler")


class RosenbrockW(_Base):
    """Adaptive second-order Rosenbrock-W (ROS2) with an embedded error estimate.

    Parameters
    ----------
    dt : float
        Initial trial step [γ₀b³/κ].
    tolerance : float
        Accepted RMS local error per bead coordinate [b].
    dt_min, dt_max : float
        Bounds of the step [γ₀b³/κ]; needing a step below ``dt_min`` stops the run.
    """

    name = "rosenbrock"
    adaptive = True

    def __init__(self, dt: float = 0.01, tolerance: float = 1e-4, dt_min: float = 1e-7, dt_max: float = 100.0):
        super().__init__(min(dt, dt_max))
        self.tolerance = float(tolerance)
        self.dt_min = float(dt_min)
        self.dt_max = float(dt_max)
        self.last_error = 0.0

    # ---------------------------------------------------------------- linear algebra
    def _factor(self, dyn, pos: np.ndarray, h: float, gamma: float = GAMMA_ROS2):
        """LU factors of M_k = I + γh H_kk K_k for every flexible filament k."""
        g = gamma * h
        if not dyn.flexible:
            return []
        H, K = dyn.flexible_blocks(pos)
        M = np.matmul(H, K)
        M *= g
        M += np.eye(M.shape[-1])
        return [sla.lu_factor(Mk, check_finite=False) for Mk in M]

    @staticmethod
    def _solve(dyn, lus, rhs: np.ndarray) -> np.ndarray:
        out = rhs.copy()
        sl = dyn.model.filament_slices()
        for k, lu in zip(dyn.flexible, lus):
            s = sl[k]
            out[s] = sla.lu_solve(lu, rhs[s].reshape(-1), check_finite=False).reshape(-1, 3)
        return out

    # ---------------------------------------------------------------- one step
    def advance(self, dyn, pos: np.ndarray, t: float, dt_limit: float = math.inf):
        v0 = dyn.velocity(pos)
        while True:
            h = min(self.dt, self.dt_max, dt_limit)
            lus = self._factor(dyn, pos, h)
            k1 = self._solve(dyn, lus, v0)
            y2 = pos + h * k1
            if np.all(np.isfinite(y2)):
                k2 = self._solve(dyn, lus, dyn.velocity(y2) - 2.0 * k1)
                err = 0.5 * h * (k1 + k2)
                en = math.sqrt(float(np.mean(err * err))) / (self.tolerance + dyn.noise_rms(h))
            else:
                en = math.inf
            if en <= 1.0:
                new = pos + h * (1.5 * k1 + 0.5 * k2)
                fac = 5.0 if en == 0.0 else min(5.0, max(0.2, 0.9 * en ** -0.5))
                if h >= self.dt or fac < 1.0:  # a step clipped to a report time does not shrink dt
                    self.dt = min(self.dt_max, h * fac)
                self.n_accepted += 1
                self.last_dt = h
                self.last_error = en
                return new, h
            self.n_rejected += 1
            fac = 0.25 if not math.isfinite(en) else max(0.2, 0.9 * en ** -0.5)
            self.dt = h * fac
            if self.dt < self.dt_min:
                raise BlowUpError(
                    "dt_min",
                    f"the adaptive step fell to {self.dt:.3g} < integrator.dt_min = {self.dt_min:g} "
                    f"(error estimate {en:.3g}× the tolerance); the dynamics is unstable or too stiff",
                    t,
                )


class ThetaMaruyama(RosenbrockW):
    """Fixed-step linearly implicit Crank–Nicolson–Maruyama (θ = ½), noise inside the solve.

    ``stochastic = True`` tells the driver to pass its :class:`~openmm_sedim.engine.noise.Noise`
    to :meth:`advance` instead of adding the increment itself.
    """

    name = "theta"
    adaptive = False
    stochastic = True
    THETA = 0.5

    def __init__(self, dt: float):
        super().__init__(dt, tolerance=1.0, dt_min=0.0, dt_max=dt)

    def advance(self, dyn, pos: np.ndarray, t: float, dt_limit: float = math.inf, noise=None):
        h = min(self.dt, dt_limit)
        v0 = dyn.velocity(pos)
        rhs = h * v0
        if noise is not None and noise.active:
            rhs = rhs + noise.increment(dyn, pos, h, t)
        lus = self._factor(dyn, pos, h, self.THETA)
        return self._accept_fixed(pos + self._solve(dyn, lus, rhs), h, t, "a theta")


def make_integrator(params):
    """Integrator from :class:`~openmm_sedim.config.params.IntegratorParams`."""
    if params.method == "euler":
        return ExplicitEuler(params.dt)
    if params.method == "theta":
        return ThetaMaruyama(params.dt)
    return RosenbrockW(params.dt, params.tolerance, params.dt_min, params.dt_max)
