"""Small utilities shared by the test modules (not physics: see reference.py for that)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from openmm_sedim.errors import SedimError


def readonly(a) -> np.ndarray:
    """A float64 copy of ``a`` that cannot be written: proves a function leaves its input alone."""
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@contextlib.contextmanager
def kernel_error(key: str | None = None):
    """Expect the error of a pure kernel: a plain ``ValueError`` (never a project error such as
    the CLI's ``ConfigError``) whose message starts with the argument's name, ``"key: ..."``."""
    with pytest.raises(ValueError) as info:
        yield info
    assert not isinstance(info.value, SedimError), f"a kernel raised {type(info.value).__name__}: {info.value}"
    if key is not None:
        assert str(info.value).startswith(f"{key}: "), f"the message does not name {key!r}: {info.value}"
