"""Initial configurations.

* ``straight`` (default): every filament straight along x, its bead centroid at
  (x_k, y_k, −k d) with d = ``initial.separation`` and (x_k, y_k) = ``initial.offset[k]``,
  turned about z by ``initial.rotation`` (a list, or one θ meaning filament k is turned by kθ);
* ``file``: explicit positions from a ``.npy`` of shape (filaments·N, 3), filament by filament;
* ``[[filament]]`` tables: imposed shapes (χ₂,z, χ₄,z) with their own centre and rotation.
"""

from __future__ import annotations

import numpy as np

from openmm_sedim.errors import ConfigError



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

    The state is checked with :func:`check_initial_state` (a :class:`ConfigError` on overlaps or,
    for a file, bonds far from b), so a run is refused before anything is written.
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
    check_initial_state(pos, config)
    return pos


def _placement_keys(config, k: int) -> list:
    """The configuration keys that place filament ``k``."""
    if config.filament:
        return [f"filament[{k}].center", f"filament[{k}].rotation"]
    if config.initial.layout == "file":
        return ["initial.positions"]
    return ["initial.separation", "initial.offset", "initial.rotation"]


def check_initial_state(pos: np.ndarray, config) -> None:
    """Refuse an initial state the run would stop at (or blow up on) in its first step.

    * beads of different filaments closer than ``run.min_distance`` (the run's own overlap
      limit), naming the two filaments, beads and the key that places them;
    * for ``layout = "file"``: a bond whose strain |l − b|/b exceeds ``run.max_bond_strain``.
    """
    from openmm_sedim.model.kernels import bond_strains, closest_cross_pair

    m, run = config.model, config.run
    N, n = m.beads, m.filaments
    if config.initial.layout == "file" and not config.filament:
        strain = bond_strains(pos, N)
        k, i = np.unravel_index(np.argmax(strain), strain.shape)
        if strain[k, i] > run.max_bond_strain:
            length = np.linalg.norm(pos[k * N + i + 1] - pos[k * N + i])
            raise ConfigError(
                "initial.positions",
                f"bond {i}–{i + 1} of filament {k} (beads {k * N + i} and {k * N + i + 1}) has length "
                f"{length:.4g} b: strain {strain[k, i]:.3g} > run.max_bond_strain = {run.max_bond_strain:g} "
                f"(bonds are of length b = 1; the array is (filaments·N, 3), filament by filament)")
    if n > 1 and run.min_distance > 0:
        hit = closest_cross_pair(pos, np.repeat(np.arange(n), N), run.min_distance)
        if hit is not None:
            a, b, d = hit
            ka, kb = a // N, b // N
            keys = _placement_keys(config, kb)
            raise ConfigError(
                keys[0],
                f"filaments {ka} and {kb} overlap at the start: bead {a - ka * N} of filament {ka} and bead "
                f"{b - kb * N} of filament {kb} (beads {a} and {b}) are {d:.3g} b apart, closer than "
                f"run.min_distance = {run.min_distance:g}; move them apart with {', '.join(keys)}")
