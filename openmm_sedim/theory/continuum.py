"""Continuum (mode-space) theory of two sedimenting filaments: section II C and appendix B of the paper.

Reading of the paper's units (stated once, used throughout)
-----------------------------------------------------------
* The continuum filament is a line r(s), s ∈ [−L/2, L/2], with the expansion
  r(s) = Σₙ χₙ φₙ(s) in the *continuum* free–free eigenfunctions
  (:func:`openmm_sedim.model.modes.eigenfunction`: φ₀ = 1/√L, φ₁ = √(12/L³) s, and the
  exact roots ζₙL of cos x cosh x = 1 for n ≥ 2).  χ₀ = √L r_cm.
* The paper's γ = 3πη is a friction per unit length.  In the project's bead units
  (γ₀ = 3πηb = 1, b = 1, κ = 1, ``docs/conventions.md``) η = 1/(3π) and γ = γ₀/b = 1,
  and a bead force F corresponds to the force density f = F/b.
* The eigenvalue equation κ ∂⁴φₙ/∂s⁴ = (γ/τₙ) φₙ gives γ/τₙ = κ ζₙ⁴ with the exact ζₙ
  (not the paper's asymptote (2n − 1)π/2L); γ/τ₀ = γ/τ₁ = 0 (translation and rotation
  carry no bending force).  The bending force density of a shape is then
  −κ ∂⁴r/∂s⁴ = −Σₙ (γ/τₙ) χₙ φₙ(s).  γ itself never enters Δv.
* The hydrodynamic kernel (paper eq. 5) between different filaments is
  H(R) = (1/8πη)[I/|R| + RRᵀ/|R|³] Θ(|R| − b) (``kernel="oseen"``); appendix B drops the
  dyadic term, H(R) = I/(8πη|R|) (``kernel="scalar"``, the paper's literal choice).
  For the same filament the local term δ(s − s') I/γ is added (``same_filament=True``).

Relative velocity (appendix B)
------------------------------
Two filaments of identical shape, filament 2 displaced by D = d D̂ from filament 1:

    Δv_cm = (1/√L) Σ_{n≥2} (H²¹₀ₙ − H¹²₀ₙ) · (γ/τₙ) χₙ
    H²¹₀ₙ − H¹²₀ₙ = ∫∫ ds ds' φₙ(s) φ₀(s') [H(D − Ξ(s,s')) − H(D + Ξ(s,s'))],
    Ξ(s,s') = Σ_{m≥1} χₘ (φₘ(s) − φₘ(s')).

:func:`delta_v_full` evaluates this by Gauss–Legendre quadrature.  For d ≫ L the
Taylor expansion H(D − Ξ) − H(D + Ξ) ≈ −2 (Ξ·∇)H(D) and the orthonormality of the
φₙ give, in closed form (:func:`delta_v_far_field`), for χₙ ∥ D̂ (filaments stacked
along the field, shapes bent in the vertical plane):

    Δv = α/(4πη d²) · Σ_{n≥2} κ ζₙ⁴ χₙ,z²,   α = 1 (scalar kernel), α = 2 (Oseen).

(With η = 1/(3π): 1/(4πη) = 3/4, the paper's prefactor.)  The dyadic term doubles the
scalar result along the line of centres.

Sign convention (as in :func:`openmm_sedim.engine.rigid.pair_delta_v`): filament 1 is the
lower one, Δv = v_z(lower) − v_z(upper) (the paper's Δv_cm = v¹ − v² along z).  Both
settle towards −z, so **Δv > 0 is attraction** (the upper filament is faster).

All functions are pure NumPy; inputs are never modified.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from openmm_sedim.model.modes import eigenfunction, free_free_root
from openmm_sedim.units import BOND_LENGTH, KAPPA, VISCOSITY

__all__ = [
    "KERNELS",
    "bending_rates",
    "shape_amplitudes",
    "mode_mobility",
    "delta_v_far_field",
    "delta_v_full",
    "NORMALISATIONS",
    "appendix_delta_v",
    "fit_power_law",
    "common_prefactor",
    "FIXED_SHAPE_COLUMNS",
    "fixed_shape_table",
    "fixed_shape_summary",
]

#: Kernels accepted by :func:`mode_mobility` and the Δv functions.
KERNELS = ("oseen", "scalar")

#: α of the far-field formula per kernel (see module docstring).
_FAR_FIELD_ALPHA = {"scalar": 1.0, "oseen": 2.0}


def _positive(value, key: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{key}: must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{key}: must be finite and > 0, got {value!r}")
    return v


def _kernel(kernel: str) -> str:
    if kernel not in KERNELS:
        raise ValueError(f"kernel: unknown continuum kernel {kernel!r}; allowed: {', '.join(KERNELS)}")
    return kernel


def bending_rates(n_modes: int, L: float, kappa: float = KAPPA) -> np.ndarray:
    """γ/τₙ = κ ζₙ⁴ for n = 0 … n_modes − 1, shape (n_modes,) [κ/b⁴].

    Zero for n = 0, 1; exact free–free roots ζₙ L for n ≥ 2.
    """
    L = _positive(L, "L")
    kappa = _positive(kappa, "kappa")
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ValueError(f"n_modes: must be an integer >= 1, got {n_modes!r}")
    rates = np.zeros(int(n_modes))
    for n in range(2, int(n_modes)):
        rates[n] = kappa * (free_free_root(n) / L) ** 4
    return rates


def shape_amplitudes(L: float, chi2z: float = 0.0, chi4z: float = 0.0, center=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Continuum mode amplitudes of the imposed shape r(s) = s e_x + χ₂,z φ₂ e_z + χ₄,z φ₄ e_z + center.

    Returns
    -------
    ndarray, shape (5, 3), float64 [b^(3/2)]
        χ₀ = √L · center, χ₁ = (√(L³/12), 0, 0) (so that χ₁ φ₁(s) = s e_x),
        χ₂ = (0, 0, χ₂,z), χ₃ = 0, χ₄ = (0, 0, χ₄,z).
    """
    L = _positive(L, "L")
    c = np.asarray(center, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center: must be three finite numbers, got {center!r}")
    chi = np.zeros((5, 3))
    chi[0] = math.sqrt(L) * c
    chi[1, 0] = math.sqrt(L**3 / 12.0)
    chi[2, 2] = float(chi2z)
    chi[4, 2] = float(chi4z)
    return chi


def _quadrature(L: float, n_quad: int):
    if isinstance(n_quad, bool) or not isinstance(n_quad, (int, np.integer)) or n_quad < 4:
        raise ValueError(f"n_quad: must be an integer >= 4, got {n_quad!r}")
    x, w = np.polynomial.legendre.leggauss(int(n_quad))
    return 0.5 * L * x, 0.5 * L * w


def _curve(chi: np.ndarray, s: np.ndarray, L: float) -> np.ndarray:
    """r(s) = Σₘ χₘ φₘ(s) at the nodes s, shape (len(s), 3)."""
    phi = np.stack([eigenfunction(m, s, L) for m in range(len(chi))])
    return phi.T @ chi


def _chi(chi, key: str) -> np.ndarray:
    a = np.asarray(chi, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1 or not np.all(np.isfinite(a)):
        raise ValueError(f"{key}: expected finite mode amplitudes of shape (n_modes, 3), got shape {a.shape}")
    return a


def mode_mobility(
    chi_nu,
    chi_mu,
    L: float,
    *,
    n_modes: int = 5,
    kernel: str = "oseen",
    n_quad: int = 64,
    eta: float = VISCOSITY,
    cutoff: float = BOND_LENGTH,
    same_filament: bool = False,
    gamma: float | None = None,
) -> np.ndarray:
    """Mode-space mobility H^{νμ}_{nl} = ∫∫ ds ds' φₙ(s) H(r^ν(s) − r^μ(s')) φₗ(s') (paper eq. 8).

    Parameters
    ----------
    chi_nu, chi_mu : array_like, shape (M, 3) [b^(3/2)]
        Mode amplitudes χ₀ … χ_{M−1} of filaments ν and μ; r(s) = Σₘ χₘ φₘ(s)
        (χ₀ = √L r_cm carries the position, see :func:`shape_amplitudes`).
    L : float
        Contour length [b].
    n_modes : int
        Modes n, l = 0 … n_modes − 1 of the result.
    kernel : {"oseen", "scalar"}
        Full Oseen (1/8πη)(I/R + RRᵀ/R³) or the paper's appendix-B scalar I/(8πηR).
    n_quad : int
        Gauss–Legendre nodes per arc-length integral.  Between separated filaments the
        integrand is smooth and converges spectrally; for ``same_filament`` the cut-off
        Θ(|R| − cutoff) makes the integrand jump and the error is only O(1/n_quad).
    eta : float
        Viscosity [γ₀/b] (default 1/(3π)).
    cutoff : float
        Hydrodynamic cut-off b of Θ(|R| − b) [b].
    same_filament : bool
        Add the local friction δ(s − s') I/γ, i.e. δₙₗ I/γ.
    gamma : float, optional
        Friction per length [γ₀/b]; default 3πη.

    Returns
    -------
    ndarray, shape (n_modes, n_modes, 3, 3), float64 [b/γ₀]: H_{nl} acts on the mode force
    f_l = ∫ f(s) φₗ(s) ds [κ b^(−5/2)] and gives ∂ₜχₙ [b^(3/2) per time unit].
    """
    L = _positive(L, "L")
    eta = _positive(eta, "eta")
    cutoff = float(cutoff)
    kernel = _kernel(kernel)
    a = _chi(chi_nu, "chi_nu")
    c = _chi(chi_mu, "chi_mu")
    if isinstance(n_modes, bool) or not isinstance(n_modes, (int, np.integer)) or n_modes < 1:
        raise ValueError(f"n_modes: must be an integer >= 1, got {n_modes!r}")
    s, w = _quadrature(L, n_quad)
    R = _curve(a, s, L)[:, None, :] - _curve(c, s, L)[None, :, :]  # (q, p, 3)
    r = np.sqrt(np.einsum("qpk,qpk->qp", R, R))
    keep = r > cutoff
    inv_r = np.where(keep, 1.0 / np.where(keep, r, 1.0), 0.0)
    pref = 1.0 / (8.0 * math.pi * eta)
    K = np.zeros(r.shape + (3, 3))
    idx = np.arange(3)
    K[..., idx, idx] = (pref * inv_r)[..., None]
    if kernel == "oseen":
        K += (pref * inv_r**3)[..., None, None] * R[..., :, None] * R[..., None, :]
    phi = np.stack([eigenfunction(n, s, L) for n in range(int(n_modes))]) * w  # (n, q) with weights
    Hnl = np.einsum("nq,qpij,lp->nlij", phi, K, phi)
    if same_filament:
        g = 3.0 * math.pi * eta if gamma is None else _positive(gamma, "gamma")
        diag = np.arange(int(n_modes))
        Hnl[diag, diag] += np.eye(3) / g
    return Hnl


def delta_v_far_field(chi2z, d, L: float, chi4z=0.0, *, kernel: str = "oseen", kappa: float = KAPPA, eta: float = VISCOSITY):
    """Far-field (d ≫ L) relative velocity of two identical shapes stacked along z.

    Δv = α/(4πη d²) · κ (ζ₂⁴ χ₂,z² + ζ₄⁴ χ₄,z²), α = 2 (``"oseen"``) or 1 (``"scalar"``,
    the paper's appendix B), with the exact ζₙ = (root of cos x cosh x = 1)/L.

    Parameters
    ----------
    chi2z, d, chi4z : float or array_like (broadcast together)
        Mode amplitudes [b^(3/2)] and centroid separation [b].
    L : float
        Contour length [b].
    kernel, kappa, eta
        See the module docstring; κ [κ], η [γ₀/b].

    Returns
    -------
    float or ndarray [κ/(γ₀ b²)], Δv = v_z(lower) − v_z(upper) (> 0: attraction).
    """
    kernel = _kernel(kernel)
    L = _positive(L, "L")
    kappa = _positive(kappa, "kappa")
    eta = _positive(eta, "eta")
    d = np.asarray(d, dtype=np.float64)
    if np.any(~np.isfinite(d)) or np.any(d <= 0.0):
        raise ValueError("d: separations must be finite and > 0")
    rates = bending_rates(5, L, kappa)
    chi2z = np.asarray(chi2z, dtype=np.float64)
    chi4z = np.asarray(chi4z, dtype=np.float64)
    out = _FAR_FIELD_ALPHA[kernel] / (4.0 * math.pi * eta * d * d) * (rates[2] * chi2z**2 + rates[4] * chi4z**2)
    return out[()] if isinstance(out, np.ndarray) and out.ndim == 0 else out


def delta_v_full(
    chi2z: float,
    d: float,
    L: float,
    chi4z: float = 0.0,
    *,
    kernel: str = "oseen",
    kappa: float = KAPPA,
    eta: float = VISCOSITY,
    n_quad: int = 64,
    cutoff: float = BOND_LENGTH,
) -> float:
    """Appendix-B relative velocity without the Taylor expansion, by quadrature.

    Δv = (1/√L) Σ_{n≥2} [(H²¹₀ₙ − H¹²₀ₙ) · (γ/τₙ) χₙ]_z with the mode mobilities of
    :func:`mode_mobility` for the shape of :func:`shape_amplitudes` (lower filament 1
    centred at the origin, upper filament 2 at d ẑ).  Tends to
    :func:`delta_v_far_field` as d/L → ∞, with relative corrections O((L/d)²).

    Parameters
    ----------
    chi2z, d, chi4z : float
        Mode amplitudes [b^(3/2)], centroid separation [b] (scalars; loop for curves).
    L : float
        Contour length [b].
    kernel : {"oseen", "scalar"}
    kappa, eta, n_quad, cutoff
        As in :func:`mode_mobility` / :func:`bending_rates`.

    Returns
    -------
    float [κ/(γ₀ b²)], Δv = v_z(lower) − v_z(upper) (> 0: attraction).
    """
    d = _positive(d, "d")
    L = _positive(L, "L")
    lower = shape_amplitudes(L, chi2z, chi4z)
    upper = shape_amplitudes(L, chi2z, chi4z, center=(0.0, 0.0, d))
    opts: dict[str, Any] = dict(n_modes=5, kernel=kernel, n_quad=n_quad, eta=eta, cutoff=cutoff)
    H21 = mode_mobility(upper, lower, L, **opts)[0]  # (n, 3, 3): row mode 0, column mode n
    H12 = mode_mobility(lower, upper, L, **opts)[0]
    rates = bending_rates(5, L, kappa)
    dv = np.einsum("nij,n,nj->i", H21 - H12, rates, lower) / math.sqrt(L)
    return float(dv[2])


#: Eigenfunction normalisations accepted by :func:`appendix_delta_v`.
NORMALISATIONS = ("s", "x")


def appendix_delta_v(chi2z, d, L: float, chi4z=0.0, *, normalisation: str = "s", n_modes: int = 5,
                     n_quad: int = 48, kappa: float = KAPPA, eta: float = VISCOSITY) -> float:
    """The last equation of the paper's appendix B evaluated exactly as printed.

        Δv = (3/4) (L²/d²) Σ_{n≥1} (1/τₙ) (χₙ/√L) ∫∫_{−1/2}^{1/2} dx dx' φₙ(x) [Ξ(x, x')·Δr_cm/d] φ₀(x'),
        Ξ(x, x') = Σ_{m≥1} χₘ (φₘ(x) − φₘ(x')),   x = s/L,   γ = 3πη,   γ/τₙ = κζₙ⁴,

    for two identical shapes r(s) = s eₓ + χ₂,z φ₂ e_z + χ₄,z φ₄ e_z stacked along z
    (Δr_cm = d ẑ, so Ξ·Δr_cm/d = Ξ_z).  The
    double integral is done by Gauss–Legendre quadrature, not by orthogonality.  n = 1
    adds nothing: the rotation mode carries no bending force (1/τ₁ = 0 here; the paper's
    τ₁ = γL³/24k_BT is a thermal rotational time) and has no z component.

    ``normalisation`` says what φ and χ mean after the substitution x = s/L (the
    appendix does not say; the amplitudes χ are taken in the same normalisation as the φ):

    * ``"s"``: φₙ(x) is the s-normalised function at s = Lx (∫ φₙ² ds = 1, the printed
      1/√L prefactors) and χₙ = ∫ r φₙ ds.  This equals :func:`delta_v_far_field` with the
      scalar kernel: the printed L² is exactly the Jacobian of the substitution.
    * ``"x"``: φₙ(x) normalised on x (∫ φₙ² dx = 1, i.e. √L × the s function at s = Lx)
      and χₙ = ∫ r φₙ dx = χₙ^(s)/√L.  For the same physical shape the printed formula then
      gives √L × the ``"s"`` value (it is not invariant: its prefactors belong to "s").

    Parameters
    ----------
    chi2z, chi4z : float  amplitudes of the shape in the named normalisation [b^(3/2) for "s", b for "x"]
    d : float  centroid separation [b];  L : float  contour length [b]
    normalisation : {"s", "x"}
    n_modes, n_quad : int  modes n = 0 … n_modes − 1; quadrature nodes per integral
    kappa, eta : float  [κ], [γ₀/b]

    Returns
    -------
    float [κ/(γ₀ b²)], Δv = v_z(lower) − v_z(upper) (> 0: attraction).
    """
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation: unknown normalisation {normalisation!r}; allowed: {', '.join(NORMALISATIONS)}")
    d = _positive(d, "d")
    L = _positive(L, "L")
    kappa = _positive(kappa, "kappa")
    eta = _positive(eta, "eta")
    x, w = _quadrature(1.0, n_quad)  # Gauss–Legendre nodes and weights on x ∈ [−1/2, 1/2]
    scale = math.sqrt(L) if normalisation == "x" else 1.0  # φ(x) = scale · φ^(s)(Lx)
    phi = np.stack([scale * eigenfunction(n, L * x, L) for n in range(int(n_modes))])  # (n, q)
    chi_z = np.zeros(int(n_modes))
    chi_z[2] = float(chi2z)
    if n_modes > 4:
        chi_z[4] = float(chi4z)
    gamma = 3.0 * math.pi * eta
    inv_tau = bending_rates(int(n_modes), L, kappa) / gamma
    xi_z = np.einsum("m,mq->q", chi_z[1:], phi[1:])[:, None] - np.einsum("m,mp->p", chi_z[1:], phi[1:])[None, :]  # Ξ_z(x, x')
    integral = np.einsum("nq,q,qp,p,p->n", phi, w, xi_z, w, phi[0])  # ∫∫ φₙ(x) (Ξ·Δr_cm/d) φ₀(x'), Δr_cm = d ẑ
    return float(0.75 * L * L / (d * d) * np.sum(inv_tau * chi_z / math.sqrt(L) * integral))


def fit_power_law(x, y, x_min: float | None = None):
    """Least-squares fit of log|y| = p log x + log A over the points with x ≥ x_min.

    Parameters
    ----------
    x, y : array_like, shape (m,)
        x > 0; y ≠ 0 (its sign is ignored).
    x_min : float, optional
        Smallest x used (default: all points).  At least two points must remain.

    Returns
    -------
    (p, A) : tuple of float — exponent and prefactor of |y| ≈ A x^p.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.abs(np.asarray(y, dtype=np.float64))
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x: x and y must be 1-d of equal length, got {x.shape} and {y.shape}")
    sel = np.ones(x.shape, dtype=bool) if x_min is None else x >= x_min
    sel &= (x > 0) & (y > 0)
    if sel.sum() < 2:
        raise ValueError(f"x_min: fewer than two usable points with x >= {x_min}")
    p, lnA = np.polyfit(np.log(x[sel]), np.log(y[sel]), 1)
    return float(p), float(math.exp(lnA))


def common_prefactor(simulated, theory) -> float:
    """δ = exp⟨ln(simulated/theory)⟩, the common factor between two sets of Δv (geometric mean ratio).

    Parameters
    ----------
    simulated, theory : array_like, same shape, same sign, non-zero.

    Returns
    -------
    float
    """
    s = np.asarray(simulated, dtype=np.float64)
    t = np.asarray(theory, dtype=np.float64)
    if s.shape != t.shape or s.size == 0:
        raise ValueError(f"theory: needs the shape of simulated {s.shape}, got {t.shape}")
    ratio = s / t
    if np.any(~np.isfinite(ratio)) or np.any(ratio <= 0.0):
        raise ValueError("simulated: simulated and theory must be non-zero with the same sign")
    return float(np.exp(np.mean(np.log(ratio))))


# --------------------------------------------------------------------------- the Fig. 4 experiment
#: Columns of :func:`fixed_shape_table`, in order, with their units.
FIXED_SHAPE_COLUMNS = (
    ("chi2z", "b^(3/2)"),
    ("d_over_L", "1"),
    ("d", "b"),
    ("dv_frozen", "kappa/(gamma0*b^2)"),
    ("dv_rigid", "kappa/(gamma0*b^2)"),
    ("dv_far_oseen", "kappa/(gamma0*b^2)"),
    ("dv_far_scalar", "kappa/(gamma0*b^2)"),
    ("dv_full_oseen", "kappa/(gamma0*b^2)"),
)


def _fixed_shape_row(task) -> tuple:
    """One row of :func:`fixed_shape_table` (a module function, so that it pickles)."""
    from openmm_sedim.engine.rigid import pair_delta_v  # rigid does not import this module; keep the dependency one-way

    beads, chi, x, mobility, B, kappa, n_quad = task
    L = float(beads - 1)
    d = x * L
    return (
        chi, x, d,
        pair_delta_v(beads, d, chi, mode="frozen", mobility=mobility, B=B, kappa=kappa),
        pair_delta_v(beads, d, chi, mode="rigid", mobility=mobility, B=B, kappa=kappa),
        delta_v_far_field(chi, d, L, kernel="oseen", kappa=kappa),
        delta_v_far_field(chi, d, L, kernel="scalar", kappa=kappa),
        delta_v_full(chi, d, L, kernel="oseen", kappa=kappa, n_quad=n_quad),
    )


def fixed_shape_table(
    beads: int,
    chi2z,
    d_over_L,
    *,
    mobility: str = "rpy",
    B: float = 195.0,
    kappa: float = KAPPA,
    n_quad: int = 64,
    mapper=None,
) -> dict[str, np.ndarray]:
    """Δv of two identical stacked shapes: bead simulation (frozen and rigid) beside the theory.

    For every pair (χ₂,z, d/L) of the grid: the frozen and the constrained-rigid bead
    results (:func:`openmm_sedim.engine.rigid.pair_delta_v`, mobility ``mobility``, field ``B``),
    the far-field formula with both kernels and the unexpanded appendix-B formula with
    the Oseen kernel.  L = (beads − 1) b.

    Parameters
    ----------
    beads : int
        Beads per filament.
    chi2z : sequence of float
        Imposed amplitudes [b^(3/2)], each ≠ 0.
    d_over_L : sequence of float
        Centroid separations in units of L, each > 0.
    mobility, B, kappa, n_quad
        As in :func:`openmm_sedim.engine.rigid.pair_delta_v` and :func:`delta_v_full`.
    mapper : callable, optional
        ``mapper(func, items) -> list`` in order, e.g. over a Dask cluster
        (``openmm_sedim.app.sweep.client_mapper``); default a loop in this process.

    Returns
    -------
    dict of 1-d float64 arrays, keys :data:`FIXED_SHAPE_COLUMNS`, one row per
    (χ₂,z, d/L), χ₂,z-major.  Δv = v_z(lower) − v_z(upper) (> 0: attraction).
    """
    chis = np.atleast_1d(np.asarray(chi2z, dtype=np.float64))
    xs = np.atleast_1d(np.asarray(d_over_L, dtype=np.float64))
    if chis.ndim != 1 or chis.size == 0 or np.any(~np.isfinite(chis)) or np.any(chis == 0.0):
        raise ValueError("chi2z: needs one or more finite, non-zero amplitudes")
    if xs.ndim != 1 or xs.size == 0 or np.any(~np.isfinite(xs)) or np.any(xs <= 0.0):
        raise ValueError("d_over_L: needs one or more finite separations > 0")
    tasks = [(int(beads), chi, x, mobility, B, kappa, n_quad) for chi in chis for x in xs]
    rows = mapper(_fixed_shape_row, tasks) if mapper else [_fixed_shape_row(t) for t in tasks]
    data = np.array(rows, dtype=np.float64)
    return {name: data[:, k].copy() for k, (name, _) in enumerate(FIXED_SHAPE_COLUMNS)}


def fixed_shape_summary(table: dict[str, np.ndarray], d_min_over_L: float = 5.0) -> dict[str, float]:
    """Fitted exponents and common prefactors of a :func:`fixed_shape_table`, over d/L ≥ d_min_over_L.

    Returns
    -------
    dict of float
        ``exponent_frozen``, ``exponent_rigid``, ``exponent_full``: power-law exponents of
        |Δv| against d/L, fitted over all χ₂,z together after dividing each curve by χ₂,z²
        (so only the d dependence is fitted);
        ``delta_scalar``, ``delta_oseen``: δ = frozen / far-field theory (geometric mean,
        :func:`common_prefactor`) for the paper's scalar kernel and the full Oseen kernel;
        ``delta_full``: frozen / unexpanded Oseen theory;
        ``chi2_exponent``: the exponent of Δv_frozen against χ₂,z at the largest d (2 if ∝ χ²),
        or NaN with a single χ₂,z.
    """
    x = np.asarray(table["d_over_L"])
    chi = np.asarray(table["chi2z"])
    sel = x >= d_min_over_L
    if sel.sum() < 2:
        raise ValueError(f"d_min_over_L: fewer than two separations with d/L >= {d_min_over_L}")
    out = {}
    for key, col in (("exponent_frozen", "dv_frozen"), ("exponent_rigid", "dv_rigid"), ("exponent_full", "dv_full_oseen")):
        y = np.asarray(table[col])[sel] / chi[sel] ** 2
        out[key] = fit_power_law(x[sel], y)[0]
    frozen = np.asarray(table["dv_frozen"])[sel]
    out["delta_scalar"] = common_prefactor(frozen, np.asarray(table["dv_far_scalar"])[sel])
    out["delta_oseen"] = common_prefactor(frozen, np.asarray(table["dv_far_oseen"])[sel])
    out["delta_full"] = common_prefactor(frozen, np.asarray(table["dv_full_oseen"])[sel])
    far = x == x.max()
    if len(np.unique(chi[far])) >= 2:
        out["chi2_exponent"] = fit_power_law(np.abs(chi[far]), np.asarray(table["dv_frozen"])[far])[0]
    else:
        out["chi2_exponent"] = float("nan")
    return out
