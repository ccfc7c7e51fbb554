"""Stochastic increments added after each accepted deterministic step.

* weak isotropic noise (the paper's symmetry breaker, not thermal):
  Δr = √(2 D Δt) ξ;
* thermal noise obeying fluctuation–dissipation: Δr = √(2 k_BT Δt) H^{1/2} ξ, with
  H^{1/2} the Cholesky factor of the mobility at the start of the step (RPY in
  free space is divergence free, so there is no drift term).  An indefinite H
  (the paper's Oseen tensor for a straight chain) is refused.  Above
  :data:`LANCZOS_MIN_BEADS` beads the dense Cholesky (O(N³) time, O(N²) memory)
  is replaced by the Krylov square root H^{1/2}ξ of
  :func:`~openmm_sedim.hydro.lanczos.lanczos_sqrt_apply` on matrix-free products
  (same covariance 2k_BT Δt H; tested against Cholesky in distribution).

ξ are standard normal numbers from a seeded ``numpy.random.Generator`` (PCG64):
the same seed gives the same trajectory.  Frozen and rigid filaments get no noise.
"""

from __future__ import annotations

import math

import numpy as np

from openmm_sedim.errors import BlowUpError, MobilityError

#: Bead count from which thermal noise uses the Lanczos square root (``"auto"``).
LANCZOS_MIN_BEADS = 600
#: Relative tolerance of the Lanczos iteration.
LANCZOS_TOL = 1e-6


class Noise:
    """Seeded noise source.

    Parameters
    ----------
    amplitude : float
        D of the weak isotropic noise [b²/(γ₀b³/κ)].
    kT : float
        Thermal energy k_BT [κ/b].
    seed : int
    flexible_mask : ndarray of bool (n_beads,), optional
        Beads that receive noise (default all).
    """

    def __init__(self, amplitude: float = 0.0, kT: float = 0.0, seed: int = 1, flexible_mask=None,
                 sqrt_method: str = "auto"):
        if sqrt_method not in ("auto", "cholesky", "lanczos"):
            raise ValueError(f"sqrt_method must be 'auto', 'cholesky' or 'lanczos', got {sqrt_method!r}")
        self.sqrt_method = sqrt_method
        self.amplitude = float(amplitude)
        self.kT = float(kT)
        self.seed = int(seed)
        self.rng = np.random.Generator(np.random.PCG64(self.seed))
        self.mask = None if flexible_mask is None else np.asarray(flexible_mask, dtype=bool)

    @property
    def active(self) -> bool:
        return self.amplitude > 0.0 or self.kT > 0.0

    def increment(self, dyn, pos: np.ndarray, dt: float, t: float) -> np.ndarray:
        """Random displacement (n, 3) for a step of length dt taken from ``pos``."""
        n = len(pos)
        dx = np.zeros((n, 3))
        if self.kT > 0.0:
            xi = self.rng.standard_normal(3 * n)
            if dyn.mobility == "free":
                dx += math.sqrt(2.0 * self.kT * dt) * xi.reshape(n, 3)
            else:
                dx += math.sqrt(2.0 * self.kT * dt) * self._sqrt_h(dyn, pos, xi, t).reshape(n, 3)
        if self.amplitude > 0.0:
            dx += math.sqrt(2.0 * self.amplitude * dt) * self.rng.standard_normal((n, 3))
        if self.mask is not None:
            dx[~self.mask] = 0.0
        return dx

    def _sqrt_h(self, dyn, pos: np.ndarray, xi: np.ndarray, t: float) -> np.ndarray:
        """H^{1/2}ξ: Cholesky factor (small systems) or Lanczos (large, matrix-free)."""
        use_lanczos = self.sqrt_method == "lanczos" or (self.sqrt_method == "auto" and len(pos) >= LANCZOS_MIN_BEADS)
        indefinite = (f"the {dyn.mobility} mobility is not positive definite here, so thermal noise "
                      "H^(1/2)ξ does not exist; use mobility = \"rpy\"")
        if use_lanczos:
            from openmm_sedim.hydro.lanczos import lanczos_sqrt_apply

            try:
                y, _, _ = lanczos_sqrt_apply(lambda F: dyn.apply_mobility(pos, F), xi.reshape(-1, 3), tol=LANCZOS_TOL)
            except MobilityError:
                raise BlowUpError("mobility_indefinite", indefinite, t) from None
            return y.reshape(-1)
        H = dyn.mobility_matrix(pos)
        try:
            Lc = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            raise BlowUpError("mobility_indefinite", indefinite, t) from None
        return Lc @ xi

    def get_state(self) -> dict:
        return dict(self.rng.bit_generator.state)

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state
