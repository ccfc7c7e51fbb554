"""Does a rotated pair spin back to θ → 0 (the paper's Figs. 5b, 6c–d)?

The paper reports that two filaments stacked along the field, the lower one turned by
θ about z, spin back to co-planar (θ → 0).  The project's run at B = 195, θ₀ = 18°,
d₀ = 30 b has θ fall to ≈ 11° and then grow again.  :func:`rotated_pair_grid` runs
:func:`openmm_sedim.experiments.pairs.rotated_pair` over a grid of θ₀, d₀, B, the Yukawa
strength ε and the weak noise D, and :func:`summarize` reduces each θ(t) to numbers:
its minimum and end, whether it returned to co-planar, whether it grew back, the
rotation rates of the two filaments before and after contact.

Angles in degrees, times in γ₀b³/κ, rates in rad per time unit (> 0 counter-clockwise
seen from +z), lengths in b.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from openmm_sedim.experiments.pairs import rotated_pair

__all__ = ["ROTATION_COLUMNS", "summarize", "rotated_pair_point", "rotated_pair_grid"]

#: Keys of :func:`summarize` (and of the rows of :func:`rotated_pair_grid`).
ROTATION_COLUMNS = (
    "B", "theta0", "d0", "eps", "noise", "t_end", "theta_min", "t_theta_min", "theta_end",
    "t_contact", "theta_contact", "omega_upper_before", "omega_lower_before", "omega_upper_after",
    "omega_lower_after", "coplanar", "regrows",
)


def _rate(time, angle_deg, i0: int, i1: int) -> float:
    span = time[i1] - time[i0]
    return float(np.radians(angle_deg[i1] - angle_deg[i0]) / span) if span > 0 else math.nan


def summarize(rp, eps: float = math.nan, noise: float = math.nan, coplanar_deg: float = 1.0,
              regrow_deg: float = 1.0) -> dict:
    """Reduce a :class:`~openmm_sedim.experiments.pairs.RotatedPair` to the keys :data:`ROTATION_COLUMNS`.

    * ``theta_min`` / ``t_theta_min``: the smallest θ and when; ``theta_end``: θ at the end;
    * ``coplanar``: θ_end < ``coplanar_deg`` (the paper's θ → 0);
    * ``regrows``: θ_end − θ_min > ``regrow_deg`` (θ fell and grew back);
    * ``omega_*_before``: mean rotation rate of each filament from the start to contact
      (COM distance < the run's ``d_contact``; the whole run without contact), from the net
      change of its axis azimuth; ``omega_*_after``: the same from contact to the end (NaN
      without contact).
    """
    t = np.asarray(rp.time)
    th = np.asarray(rp.theta)
    ang = np.asarray(rp.axis_angle)
    k = int(np.argmin(th))
    last = len(t) - 1
    if math.isfinite(rp.t_contact):
        kc = int(np.searchsorted(t, rp.t_contact))
    else:
        kc = last
    before = (_rate(t, ang[:, 0], 0, kc), _rate(t, ang[:, 1], 0, kc))
    after = (_rate(t, ang[:, 0], kc, last), _rate(t, ang[:, 1], kc, last)) if kc < last else (math.nan, math.nan)
    return {
        "B": rp.B, "theta0": rp.theta0, "d0": rp.d0, "eps": float(eps), "noise": float(noise), "t_end": float(t[-1]),
        "theta_min": float(th[k]), "t_theta_min": float(t[k]), "theta_end": float(th[-1]),
        "t_contact": float(rp.t_contact), "theta_contact": float(rp.theta_contact),
        "omega_upper_before": before[0], "omega_lower_before": before[1],
        "omega_upper_after": after[0], "omega_lower_after": after[1],
        "coplanar": bool(th[-1] < coplanar_deg), "regrows": bool(th[-1] - th[k] > regrow_deg),
    }


def rotated_pair_point(B: float, theta0: float, d0: float, eps: float = 0.2, noise: float = 0.0, seed: int = 1,
                       t_end: float = 30000.0, interval: float = 100.0, beads: int = 31, series: bool = False) -> dict:
    """One grid point: run the rotated pair and :func:`summarize` it.

    ``eps`` is ``model.yukawa_strength`` [κ]; ``noise`` the weak noise D (``noise.amplitude``)
    with ``seed``.  ``series``: also return ``"time"`` and ``"theta"`` (lists, for figures).
    """
    over = {"model": {"yukawa_strength": float(eps)},
            "noise": {"amplitude": float(noise), "seed": int(seed)} if noise > 0 else {}}  # no seed without noise
    rp = rotated_pair(B=B, theta_deg=theta0, d=d0, t_end=t_end, interval=interval, beads=beads, overrides=over)
    row = summarize(rp, eps=eps, noise=noise)
    if series:
        row["time"] = [float(t) for t in rp.time]
        row["theta"] = [float(t) for t in rp.theta]
    return row


def rotated_pair_grid(theta0=(10.0, 18.0, 30.0), d0=(20.0, 30.0, 45.0), B=(195.0,), eps=(0.2, 1.0),
                      noise=(0.0, 1e-6), t_end: float = 30000.0, interval: float = 100.0, beads: int = 31,
                      mapper=map, series: bool = False) -> list:
    """:func:`rotated_pair_point` over the cartesian grid B × θ₀ × d₀ × ε × D; ``mapper(f, items)``
    runs them (the builtin ``map`` serially, or a parallel map).  Returns the rows in grid order."""
    import functools

    points = list(itertools.product(B, theta0, d0, eps, noise))
    f = functools.partial(_grid_item, t_end=t_end, interval=interval, beads=beads, series=series)
    return list(mapper(f, points))


def _grid_item(p, **kw):
    b, th, d, e, D = p
    return rotated_pair_point(b, th, d, e, D, **kw)
