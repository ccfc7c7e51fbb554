"""Small utilities shared by the test modules (not physics: see reference.py for that)."""

from __future__ import annotations

import numpy as np


def readonly(a) -> np.ndarray:
    """A float64 copy of ``a`` that cannot be written: proves a function leaves its input alone."""
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a
