"""Reduced units and the conventions of ``docs/conventions.md``.

Lengths are in bond lengths b, energies in κ/b (so κ = 1), forces in κ/b², time in
γ₀b³/κ with the bead friction γ₀ = 3πηb = 1.  OpenMM sees these numbers labelled
as nm, kJ/mol and ps; nothing in the physics depends on the labels.

Field strength: B = F_total L²/κ with F_total = N f the total force on one
filament and L = (N − 1) b its contour length, so that each bead feels
f = Bκ/(N L²) along −z.
"""

from __future__ import annotations

import math

#: Bond length b [length].
BOND_LENGTH = 1.0
#: Bending rigidity κ [energy·length].
KAPPA = 1.0
#: Bead friction γ₀ = 3πηb [force·time/length].
GAMMA0 = 1.0
#: Fluid viscosity η = γ₀/(3πb) [force·time/length²].
VISCOSITY = GAMMA0 / (3.0 * math.pi * BOND_LENGTH)
#: Hydrodynamic bead radius a = b/2 used by RPY (self mobility 1/(6πηa) = 1/γ₀).
BEAD_RADIUS = 0.5 * BOND_LENGTH

#: Reduced unit strings (the ``reduced_unit`` attribute of every H5MD dataset).
UNIT_LENGTH = "b"
UNIT_TIME = "gamma0*b^3/kappa"
UNIT_VELOCITY = "kappa/(gamma0*b^2)"
UNIT_FORCE = "kappa/b^2"
UNIT_ENERGY = "kappa/b"

#: The OpenMM labels of the reduced units in the H5MD ``unit`` syntax (the one
#: MDAnalysis and pyh5md read): b is labelled nm, γ₀b³/κ ps, κ/b kJ/mol, so one
#: bond shows as 1 nm = 10 Å, as in the DCD.  The numbers are not converted: a
#: value 0.5 with ``unit = "nm"`` means 0.5 b.  Reduced units without such a
#: label (b^(3/2), degrees) carry only ``reduced_unit``.
H5MD_LABEL = {
    UNIT_LENGTH: "nm",
    UNIT_TIME: "ps",
    UNIT_VELOCITY: "nm ps-1",
    UNIT_FORCE: "kJ mol-1 nm-1",
    UNIT_ENERGY: "kJ mol-1",
    "1": "1",
    "rad": "rad",
}


def contour_length(beads: int, bond_length: float = BOND_LENGTH) -> float:
    """Contour length L = (N − 1) b of a filament of ``beads`` beads [length]."""
    return (beads - 1) * bond_length


def bead_force(B: float, beads: int, bond_length: float = BOND_LENGTH, kappa: float = KAPPA) -> float:
    """Magnitude of the external force on one bead, f = Bκ/(N L²) [force]."""
    L = contour_length(beads, bond_length)
    return B * kappa / (beads * L * L)
