"""``topology.pdb``: one chain, one residue and one segment per filament, bonds as CONECT records.

OpenMM's writer has one-character chain ids (which repeat after a while) and no
segment ids.  The file written here keeps the topology's chain and residue ids
(:func:`openmm_sedim.model.build.filament_ids`: residue number = filament + 1)
and puts a segment id ``F<k>`` (columns 73–76) on every atom record, so that
MDAnalysis (segments, residues) and mdtraj (chains, residues) tell every filament
apart however many there are.  Coordinates are written in Å, 10 per bond
(the b-labelled-nm convention of the other outputs).
"""

from __future__ import annotations

import io

import openmm.app as app
import openmm.unit as u

from openmm_sedim.io.fileio import atomic_path


def segment_id(k: int) -> str:
    """Segment id of filament ``k`` (≤ 4 characters, unique below 10 000 filaments)."""
    return f"F{k}" if k < 1000 else f"{k % 10000:04d}"


def topology_pdb_text(topology: app.Topology, positions) -> str:
    """PDB text of ``topology`` at ``positions`` [b] with filament segment ids."""
    buf = io.StringIO()
    app.PDBFile.writeFile(topology, positions * u.nanometers, buf, keepIds=True)
    atom_chain = [k for k, chain in enumerate(topology.chains()) for _ in chain.atoms()]
    lines, i = [], 0
    for line in buf.getvalue().splitlines():
        if line.startswith(("ATOM  ", "HETATM")):
            line = line[:72] + f"{segment_id(atom_chain[i]):<4s}" + line[76:]
            i += 1
        lines.append(line)
    return "\n".join(lines) + "\n"


def write_topology_pdb(path: str, topology: app.Topology, positions) -> None:
    """Write :func:`topology_pdb_text` to ``path`` atomically."""
    text = topology_pdb_text(topology, positions)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            fh.write(text)
