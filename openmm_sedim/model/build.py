"""The model: an OpenMM System, its Topology and the initial positions, built once.

Nothing mutates the System afterwards; the field strength B is a global
parameter of the context (``SedimentationSimulation.set_field``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import openmm
import openmm.app as app

from openmm_sedim.config.params import Config
from openmm_sedim.errors import ConfigError
from openmm_sedim.model import forces
from openmm_sedim.model.initial import initial_positions
from openmm_sedim.units import contour_length


@dataclass(frozen=True)
class Model:
    """A built model.

    Attributes
    ----------
    system : openmm.System
    topology : openmm.app.Topology
        One chain (and one residue ``FIL``) per filament, bonds between neighbours.
    positions : ndarray (n_beads, 3) float64 [b]
    beads : int
        Beads per filament N.
    n_filaments : int
    filament_index : ndarray (n_beads,) int32
    kinds : tuple of str
        ``"flexible"``, ``"frozen"`` or ``"rigid"`` per filament.
    config : Config
    """

    system: openmm.System
    topology: app.Topology
    positions: np.ndarray
    beads: int
    n_filaments: int
    filament_index: np.ndarray
    kinds: tuple[str, ...]
    config: Config

    @property
    def n_beads(self) -> int:
        return self.beads * self.n_filaments

    @property
    def field_scale(self) -> float:
        """κ/(N L²): per-bead force per unit B."""
        L = contour_length(self.beads)
        return self.config.model.bending / (self.beads * L * L)

    def filament_slices(self) -> list[slice]:
        """``slice`` of bead indices of each filament."""
        N = self.beads
        return [slice(k * N, (k + 1) * N) for k in range(self.n_filaments)]


#: One-character PDB chain ids, used in turn (they repeat only after 62 filaments).
CHAIN_IDS = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789"


def filament_ids(k: int) -> tuple[str, str]:
    """(chain id, residue id) of filament ``k``: chain ids in turn from :data:`CHAIN_IDS`,
    residue number k + 1 (unique up to 9999 filaments; the segment id, see
    :func:`openmm_sedim.io.pdb.write_topology_pdb`, is unique too)."""
    return CHAIN_IDS[k % len(CHAIN_IDS)], str(k % 9999 + 1)


def build_topology(n_filaments: int, beads: int) -> app.Topology:
    """Topology with one chain and one residue ``FIL`` per filament (ids :func:`filament_ids`);
    atoms ``B0``… (carbon, for viewers) bonded in order."""
    top = app.Topology()
    carbon = app.element.carbon
    for k in range(n_filaments):
        chain_id, res_id = filament_ids(k)
        chain = top.addChain(chain_id)
        res = top.addResidue("FIL", chain, res_id)
        atoms = [top.addAtom(f"B{i}" if i < 1000 else "B", carbon, res) for i in range(beads)]
        for a, b in zip(atoms[:-1], atoms[1:]):
            top.addBond(a, b)
    return top


def _placement_keys(config: Config, k: int) -> list[str]:
    """The configuration keys that place filament ``k``."""
    if config.filament:
        return [f"filament[{k}].center", f"filament[{k}].rotation"]
    if config.initial.layout == "file":
        return ["initial.positions"]
    return ["initial.separation", "initial.offset", "initial.rotation"]


def check_initial_state(pos: np.ndarray, config: Config) -> None:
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


def build_model(config: Config) -> Model:
    """Build the System (one force group per term), Topology and initial positions.

    Raises :class:`ConfigError`, so that a run is refused before anything is written,
    when the ``.npy`` named by ``initial.positions`` is missing or unusable, or when
    :func:`check_initial_state` refuses the initial state.
    """
    m = config.model
    N, nf = m.beads, m.filaments
    try:
        pos = initial_positions(config)
    except (ValueError, OSError) as exc:
        if config.filament or config.initial.layout != "file":
            raise
        raise ConfigError("initial.positions", str(exc)) from None
    check_initial_state(pos, config)
    system = openmm.System()
    for _ in range(N * nf):
        system.addParticle(1.0)
    system.addForce(forces.make_bond_force(nf, N, m.bond_stiffness))
    system.addForce(forces.make_bending_force(nf, N, m.bending, form=m.bending_form))
    L = contour_length(N)
    system.addForce(forces.make_field_force(N * nf, m.field, m.bending / (N * L * L)))
    if nf > 1 and m.yukawa_strength > 0:
        system.addForce(forces.make_yukawa_force(nf, N, m.yukawa_strength, m.yukawa_screening, m.yukawa_cutoff))
    return Model(
        system=system,
        topology=build_topology(nf, N),
        positions=pos,
        beads=N,
        n_filaments=nf,
        filament_index=np.repeat(np.arange(nf, dtype=np.int32), N),
        kinds=config.filament_kinds,
        config=config,
    )
