"""Initial configurations.

* ``straight`` (default): every filament straight along x, its bead centroid at
  (x_k, y_k, −k d) with d = ``initial.separation`` and (x_k, y_k) = ``initial.offset[k]``,
  turned about z by ``initial.rotation`` (a list, or one θ meaning filament k is turned by kθ);
* ``file``: explicit positions from a ``.npy`` of shape (filaments·N, 3), filament by filament;
* ``[[filament]]`` tables: imposed shapes (χ₂,z, χ₄,z) with their own centre and rotation.
"""

from __future__ import annotations

import numpy as np


def straight_filament(beads: int, b: float = 1.0) -> np.ndarray:
    """A straight filament along x centred at the origin, shape (beads, 3) [b]."""
    pos = np.zeros((beads, 3))
    pos[:, 0] = (np.arange(beads) - 0.5 * (beads - 1)) * b
    return pos


def rotate_z(pos: np.ndarray, degrees: float) -> np.ndarray:
    """Rotate positions (n, 3) about the z axis through the origin."""
    t = np.deg2rad(degrees)
    c, s = np.cos(t), np.sin(t)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(pos, dtype=np.float64) @ R.T


def place(shape: np.ndarray, rotation_deg: float, center) -> np.ndarray:
    """Rotate a shape about its bead centroid (about z) and move the centroid to ``center``."""
    shape = np.asarray(shape, dtype=np.float64)
    local = shape - shape.mean(axis=0)
    return rotate_z(local, rotation_deg) + np.asarray(center, dtype=np.float64)


def filament_rotations(rotation: tuple, n_filaments: int) -> np.ndarray:
    """Per-filament rotation angles [degrees] from the ``initial.rotation`` value."""
    if len(rotation) == 0:
        return np.zeros(n_filaments)
    if len(rotation) == 1:
        return rotation[0] * np.arange(n_filaments)
    return np.asarray(rotation, dtype=np.float64)


def load_positions(path: str, n_beads: int) -> np.ndarray:
    """Positions from a ``.npy`` file, validated to shape (n_beads, 3) and finite.

    Raises ``FileNotFoundError`` when ``path`` does not exist and ``ValueError``
    when it is not a ``.npy`` array of finite numbers of that shape.
    """
    try:
        pos = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise FileNotFoundError(f"file not found: {path}") from None
    except (ValueError, OSError) as exc:
        raise ValueError(f"cannot read {path} as a .npy array: {exc}") from None
    if pos.shape != (n_beads, 3):
        raise ValueError(f"array in {path} has shape {pos.shape}; needs ({n_beads}, 3) = (filaments·beads, 3)")
    if not np.issubdtype(pos.dtype, np.number) or not np.all(np.isfinite(pos)):
        raise ValueError(f"array in {path} must hold finite numbers")
    return pos.astype(np.float64)


def initial_positions(config) -> np.ndarray:
    """Initial bead positions (filaments·N, 3) [b] for a :class:`~openmm_sedim.config.params.Config`.

    :func:`openmm_sedim.model.build.build_model` checks the state (overlaps, strained bonds of
    a file) with :func:`openmm_sedim.model.build.check_initial_state`.
    """
    m, ini = config.model, config.initial
    N, n = m.beads, m.filaments
    if config.filament:
        from openmm_sedim.model.shapes import imposed_shape

        pos = np.concatenate(
            [imposed_shape(N, s.chi2z, s.chi4z, s.center, s.rotation) for s in config.filament]
        )
    elif ini.layout == "file":
        pos = load_positions(ini.positions, n * N)
    else:
        rot = filament_rotations(ini.rotation, n)
        off = np.asarray(ini.offset, dtype=np.float64) if ini.offset else np.zeros((n, 2))
        base = straight_filament(N)
        pos = np.concatenate(
            [place(base, rot[k], (off[k, 0], off[k, 1], -k * ini.separation)) for k in range(n)]
        )
    return pos
