"""Reduced units and the conventions of ``shared/CONVENTIONS.md``.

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

#: Unit strings stored as the ``unit`` attribute of every dataset.
UNIT_LENGTH = "b"
UNIT_TIME = "gamma0*b^3/kappa"
UNIT_VELOCITY = "kappa/(gamma0*b^2)"
UNIT_FORCE = "kappa/b^2"
UNIT_ENERGY = "kappa/b"


def contour_length(beads: int, bond_length: float = BOND_LENGTH) -> float:
    """Contour length L = (N − 1) b of a filament of ``beads`` beads [length]."""
    return (beads - 1) * bond_length


def bead_force(B: float, beads: int, bond_length: float = BOND_LENGTH, kappa: float = KAPPA) -> float:
    """Magnitude of the external force on one bead, f = Bκ/(N L²) [force]."""
    L = contour_length(beads, bond_length)
    return B * kappa / (beads * L * L)
