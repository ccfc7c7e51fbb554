"""Input checks shared by the observables: float64 arrays, filament split, time axis; errors name the argument.
"""

from __future__ import annotations

import numpy as np



# ----------------------------------------------------------------------------- helpers
def _as_array(x, name: str, ndim: tuple[int, ...] | None = None, last: int | None = None) -> np.ndarray:
    """float64 view/copy of ``x``, validated; errors name the argument."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a numeric array ({exc})") from None
    if ndim is not None and a.ndim not in ndim:
        raise ValueError(f"{name}: expected {' or '.join(map(str, ndim))} dimensions, got shape {a.shape}")
    if last is not None and (a.ndim == 0 or a.shape[-1] != last):
        raise ValueError(f"{name}: last axis must have length {last}, got shape {a.shape}")
    return a


def _split_filaments(positions, beads_per_filament: int, name: str = "positions") -> np.ndarray:
    """(..., n_beads, 3) -> (..., F, N, 3) view."""
    pos = _as_array(positions, name, last=3)
    if pos.ndim < 2:
        raise ValueError(f"{name}: expected shape (..., n_beads, 3), got {pos.shape}")
    N = beads_per_filament
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 2:
        raise ValueError(f"beads_per_filament: must be an integer >= 2, got {N!r}")
    n = pos.shape[-2]
    if n == 0 or n % N:
        raise ValueError(f"beads_per_filament: {n} beads are not a whole number of filaments of {N} beads")
    return pos.reshape(pos.shape[:-2] + (n // N, int(N), 3))


def _time(time, frames: int, name: str = "time") -> np.ndarray:
    t = _as_array(time, name, ndim=(1,))
    if len(t) != frames:
        raise ValueError(f"{name}: has {len(t)} entries but the data has {frames} frames")
    if frames > 1 and not np.all(np.diff(t) > 0):
        raise ValueError(f"{name}: must be strictly increasing")
    return t
