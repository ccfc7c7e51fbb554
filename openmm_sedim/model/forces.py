"""Forces of the bead-spring filament model.

Two faces of the same physics:

* OpenMM builders (``make_*_force``) return ``Custom*Force`` objects, each in its
  own force group (:data:`FORCE_GROUPS`), used by the engine;
* pure NumPy kernels (``*_forces``) used where double precision matters (the
  frozen-shape experiments) and as the in-library reference.

Energies (reduced units, κ = b = 1 by default):

* bonds   U_b = (k_b/2) Σ (|R_i| − b)²,             R_i = r_{i+1} − r_i
* bending U   = (κ/2b³) Σ |R_{i+1} − R_i|²           (paper eq. 2, three-body; ``bending_form = "harmonic"``)
              = (κ/2b³) Σ (2|r₁₂|² + 2|r₂₃|² − |r₁₃|²)  (built as these pair springs)
       or U   = (κ/b) Σ (1 − cos θ_i)                 (``bending_form = "cosine"``; equal when |R_i| = b)
* field   U_G = f Σ z_i,  f = Bκ/(N L²)              (force −f ẑ on every bead)
* Yukawa  U_Y = ε [y(r) − y(r_c) − (r − r_c) y'(r_c)],  y(r) = e^{−r/λ}/r,
  for beads of *different* filaments and r < r_c (force-shifted: energy and force
  are continuous at the cutoff).
"""

from __future__ import annotations
import openmm

#: Force group of each term; the engine reads them together, tests one by one.
FORCE_GROUPS = {"bond": 0, "bending": 1, "field": 2, "yukawa": 3}


# --------------------------------------------------------------------------- OpenMM
def make_bond_force(n_filaments: int, beads: int, k_bond: float, b: float = 1.0) -> openmm.CustomBondForce:
    """Harmonic bonds between consecutive beads of every filament."""
    f = openmm.CustomBondForce("0.5*k_bond*(r-b0)^2")
    f.addGlobalParameter("k_bond", k_bond)
    f.addGlobalParameter("b0", b)
    for m in range(n_filaments):
        o = m * beads
        for i in range(beads - 1):
            f.addBond(o + i, o + i + 1, [])
    f.setForceGroup(FORCE_GROUPS["bond"])
    return f


#: Energy of one triplet per ``model.bending_form``, and the value of its ``k_bend``.
BENDING_EXPRESSIONS = {
    # (κ/2b³)|r₁ − 2r₂ + r₃|² = (κ/2b³)(2|r₁₂|² + 2|r₂₃|² − |r₁₃|²): built by make_bending_force
    # as the pair springs of :func:`harmonic_bending_pairs`, which sum to this expression
    "harmonic": "0.5*k_bend*(2*distance(p1,p2)^2 + 2*distance(p2,p3)^2 - distance(p1,p3)^2)",
    # (κ/b)(1 − cos θ), cos θ = R₁·R₂/(|R₁||R₂|) and 2 R₁·R₂ = |r₁₃|² − |r₁₂|² − |r₂₃|²:
    # distances only, smooth at θ = 0 (the straight chain), unlike angle().
    "cosine": "k_bend*(1 - (distance(p1,p3)^2 - distance(p1,p2)^2 - distance(p2,p3)^2)"
              "/(2*distance(p1,p2)*distance(p2,p3)))",
}


def harmonic_bending_pairs(beads: int) -> list[tuple[int, int, float]]:
    """The harmonic bending of one chain as zero-rest-length pair springs (i, j, w), energy
    (k_bend/2) w |r_i − r_j|²: the triplet sum of ``BENDING_EXPRESSIONS["harmonic"]`` collected
    by pair, w = 4 for a bond inside the chain (r₁₂ of one triplet, r₂₃ of the next), 2 for the
    two end bonds, −1 for every (i, i + 2).  No pairs below 3 beads."""
    if beads < 3:
        return []
    bonds = [(i, i + 1, 2.0 * ((i <= beads - 3) + (i >= 1))) for i in range(beads - 1)]
    return bonds + [(i, i + 2, -1.0) for i in range(beads - 2)]


def make_bending_force(n_filaments: int, beads: int, kappa: float, b: float = 1.0,
                       form: str = "harmonic") -> openmm.Force:
    """Bending of every triplet, written with distances only.

    ``form = "harmonic"``: (κ/2b³)|r₁ − 2r₂ + r₃|² (paper eq. 2), ``k_bend`` = κ/b³, as a
    ``CustomBondForce`` of the pair springs of :func:`harmonic_bending_pairs` (the same energy as
    the three-body expression, a quadratic form in the positions; at 100 × 31 beads 4.75× faster than
    a ``CustomCompoundBondForce`` over the triplets on the CPU platform (2 threads), 13× on Reference,
    ``OMP_NUM_THREADS=1 python scripts/bench_forces.py``);
    ``form = "cosine"``: (κ/b)(1 − cos θ), ``k_bend`` = κ/b, a ``CustomCompoundBondForce``.
    """
    if form not in BENDING_EXPRESSIONS:
        raise ValueError(f"bending form must be one of {', '.join(BENDING_EXPRESSIONS)}, got {form!r}")
    f: openmm.Force
    if form == "harmonic":
        f = openmm.CustomBondForce("0.5*k_bend*w*r^2")
        f.addGlobalParameter("k_bend", kappa / b**3)
        f.addPerBondParameter("w")
        pairs = harmonic_bending_pairs(beads)
        for m in range(n_filaments):
            o = m * beads
            for i, j, w in pairs:
                f.addBond(o + i, o + j, [w])
    else:
        f = triplet_bending_force(n_filaments, beads, BENDING_EXPRESSIONS[form], kappa / b)
    f.setForceGroup(FORCE_GROUPS["bending"])
    return f


def triplet_bending_force(n_filaments: int, beads: int, expression: str, k_bend: float) -> openmm.CustomCompoundBondForce:
    """A ``CustomCompoundBondForce`` of ``expression`` (of p1, p2, p3 and the global ``k_bend``) over
    every triplet of consecutive beads, in the bending force group."""
    f = openmm.CustomCompoundBondForce(3, expression)
    f.addGlobalParameter("k_bend", k_bend)
    for m in range(n_filaments):
        o = m * beads
        for i in range(beads - 2):
            f.addBond([o + i, o + i + 1, o + i + 2], [])
    f.setForceGroup(FORCE_GROUPS["bending"])
    return f


def make_field_force(n_particles: int, B: float, field_scale: float) -> openmm.CustomExternalForce:
    """Uniform force −B·field_scale ẑ on every bead; ``B`` is a live global parameter.

    ``field_scale`` = κ/(N L²) converts the field strength B to the per-bead force.
    """
    f = openmm.CustomExternalForce("B*field_scale*z")
    f.addGlobalParameter("B", B)
    f.addGlobalParameter("field_scale", field_scale)
    for i in range(n_particles):
        f.addParticle(i, [])
    f.setForceGroup(FORCE_GROUPS["field"])
    return f


def make_yukawa_force(
    n_filaments: int, beads: int, strength: float, screening: float, cutoff: float
) -> openmm.CustomNonbondedForce:
    """Force-shifted Yukawa repulsion between beads of different filaments only."""
    y = "exp(-r/lam)/r"
    yc = "exp(-rc/lam)/rc"
    dyc = "(-exp(-rc/lam)*(1/(lam*rc) + 1/rc^2))"
    expr = f"eps*({y} - {yc} - (r-rc)*{dyc})"
    f = openmm.CustomNonbondedForce(expr)
    f.addGlobalParameter("eps", strength)
    f.addGlobalParameter("lam", screening)
    f.addGlobalParameter("rc", cutoff)
    f.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    f.setCutoffDistance(cutoff)
    f.setUseLongRangeCorrection(False)
    for _ in range(n_filaments * beads):
        f.addParticle([])
    for m in range(n_filaments):
        o = m * beads
        for i in range(beads):
            for j in range(i + 1, beads):
                f.addExclusion(o + i, o + j)
    f.setForceGroup(FORCE_GROUPS["yukawa"])
    return f
