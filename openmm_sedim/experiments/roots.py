"""Thresholds as roots: a bracket search, then Brent's method to a stated tolerance.

The one root finder of the package for a threshold in B (B₁*, the root of σ(B); B₂*, the
root of the W indicator; :mod:`openmm_sedim.experiments.readings`).  A threshold is a
root of the quantity that defines it, located to a relative tolerance stated with it —
never a linear interpolation between grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Root", "find_threshold"]


@dataclass(frozen=True)
class Root:
    """A threshold located by :func:`find_threshold`.

    Attributes
    ----------
    value : float  the root [B]
    bracket : (float, float)  final bracket of evaluated points (f < 0 at the lower end, f ≥ 0 at the upper) [B]
    rtol : float  the relative tolerance asked for: |value − B*| ≤ rtol·value
    evaluations : tuple of (B, f(B)), in the order they were computed
    """

    value: float
    bracket: tuple
    rtol: float
    evaluations: tuple = field(repr=False)


def find_threshold(f, guess: float, rtol: float = 1e-3, step: float = 1.3, max_steps: int = 12,
                   lo_limit: float = 1.0, log=None, bracket: tuple | None = None) -> Root:
    """Root of a function that changes sign from < 0 (below) to ≥ 0 (above) near ``guess``.

    Bracket search: f(guess), then geometric steps of ``step`` up (if f < 0) or down
    (if f ≥ 0) until the sign changes (at most ``max_steps``, never below ``lo_limit``);
    ``bracket`` = (lo, hi) with f(lo) < 0 ≤ f(hi) known (e.g. from a grid) skips the
    search (``guess`` is then unused).  Then Brent's method (:func:`scipy.optimize.brentq`)
    on the bracket with ``xtol = rtol·lo/2``, so the root is known to ± rtol relative.
    Raises RuntimeError when no sign change is found (or ``bracket`` has none).
    ``log``: optional callable(str) told every evaluation.
    """
    from scipy.optimize import brentq

    if not (step > 1 and rtol > 0) or (bracket is None and not guess > 0):
        raise ValueError("find_threshold: needs guess > 0, step > 1 and rtol > 0")
    evals = []
    memo: dict[float, float] = {}

    def g(B):
        B = float(B)
        if B in memo:  # brentq evaluates the bracket ends again
            return memo[B]
        v = memo[B] = float(f(B))
        if not math.isfinite(v):
            raise RuntimeError(f"find_threshold: f({B:g}) = {v!r}")
        evals.append((float(B), v))
        if log is not None:
            log(f"f({B:.10g}) = {v:.6g}")
        return v

    lo = hi = None
    if bracket is not None:
        a, b = sorted(float(x) for x in bracket)
        if not (a > 0 and g(a) < 0 <= g(b)):
            raise RuntimeError(f"find_threshold: no sign change from < 0 to ≥ 0 on the bracket {a:g} .. {b:g} "
                               f"(evaluations: {evals})")
        lo, hi = a, b
    else:
        B0, f0 = float(guess), g(guess)
        B, fB = B0, f0
        for _ in range(int(max_steps)):  # bracket search
            Bn = B * step if f0 < 0 else B / step
            if Bn < lo_limit:
                break
            fn = g(Bn)
            if (fn < 0) != (fB < 0):
                lo, hi = (B, Bn) if f0 < 0 else (Bn, B)
                break
            B, fB = Bn, fn
        if lo is None or hi is None:
            raise RuntimeError(f"find_threshold: no sign change from B = {guess:g} in {max_steps} steps of ×{step:g} "
                               f"(evaluations: {evals})")
    root = brentq(g, lo, hi, xtol=0.5 * rtol * lo, rtol=4 * np.finfo(float).eps)
    below = [b for b, v in evals if v < 0 and b <= root]
    above = [b for b, v in evals if v >= 0 and b >= root]
    br = (max(below) if below else lo, min(above) if above else hi)
    return Root(float(root), br, float(rtol), tuple(evals))
