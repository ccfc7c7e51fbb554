"""The reproduction's hypotheses (issue 12): threshold root finding, the readings, δ under
each normalisation of appendix B, the rotated-pair summary.  Fast tests first; the N = 31
numbers behind ``-m validate``."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from openmm_sedim.experiments import delta as dl
from openmm_sedim.experiments import readings as rd
from openmm_sedim.experiments import roots
from openmm_sedim.experiments import rotation as rot
from openmm_sedim.experiments.stability import single_filament_config
from openmm_sedim.theory import continuum as ct


# ----------------------------------------------------------------------------- root finding
@pytest.mark.parametrize("guess", [600.0, 1234.5, 3000.0])
def test_find_threshold_locates_a_root_to_its_tolerance(guess):
    """Bracket search from either side, then Brent: |B − B*| ≤ rtol·B*, bracket around B*."""
    true = 1234.5
    calls = []

    def f(B):
        calls.append(B)
        return math.tanh((B - true) / 300.0) - 0.0

    for rtol in (1e-4, 1e-8):
        calls.clear()
        r = roots.find_threshold(f, guess, rtol=rtol)
        assert abs(r.value - true) <= rtol * true
        assert r.bracket[0] <= true <= r.bracket[1]
        assert len(calls) == len(r.evaluations) <= 25
    assert rd.find_threshold is roots.find_threshold  # one root finder


def test_find_threshold_on_a_given_bracket():
    """A grid bracket skips the search; a bracket without the sign change is refused."""
    r = roots.find_threshold(lambda B: (B - 2185.87) ** 3, None, rtol=1e-9, bracket=(2000.0, 2500.0))
    assert abs(r.value - 2185.87) <= 1e-9 * 2185.87
    assert r.evaluations[0][0] == 2000.0 and r.evaluations[1][0] == 2500.0
    with pytest.raises(RuntimeError, match="no sign change"):
        roots.find_threshold(lambda B: B - 3000.0, None, bracket=(2000.0, 2500.0))


def test_find_threshold_without_sign_change_raises():
    with pytest.raises(RuntimeError, match="no sign change"):
        rd.find_threshold(lambda B: 1.0, 1000.0, max_steps=3)
    with pytest.raises(ValueError):
        rd.find_threshold(lambda B: B, -1.0)


def test_b1_star_equals_the_continued_branch_point_at_N11():
    """Two routes to B₁* at N = 11: the root of the out-of-plane σ(B) (readings.b1_star, Brent in B)
    and the first branch point of the pseudo-arclength continuation of the planar branch (Brent in
    arclength on the full quotient spectrum): equal to 1e-6 relative (measured 1694.2348417 and
    1694.234824, 1e-8)."""
    from openmm_sedim.experiments import bifurcation as bif
    from openmm_sedim.experiments.continuation import Continuation
    from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem

    r = rd.b1_star(rd.Reading(beads=11), rtol=1e-7)
    P = RelativeEquilibriumProblem(11)
    br = bif.planar_branch(P, Continuation(P), 1000.0, 5000.0,
                           stop=lambda b: any(x.kind == "branch_point" for x in b.bifurcations))
    bp = [x.B for x in br.bifurcations if x.kind == "branch_point"][0]
    assert r.value == pytest.approx(bp, rel=1e-6)
    assert r.bracket[0] <= r.value <= r.bracket[1] and r.bracket[1] - r.bracket[0] <= 1e-6 * r.value


def test_readings_overrides_are_valid_config_and_B_factor():
    for r in rd.hypothesis_readings():
        cfg = single_filament_config(1000.0, r.beads, r.mobility, r.bond_stiffness, overrides=r.overrides())
        assert cfg.hydrodynamics.radius == r.radius and cfg.model.bending_form == r.bending_form
        assert cfg.model.beads == r.beads and cfg.hydrodynamics.mobility == r.mobility
    assert rd.Reading(length="N").B_factor() == (31 / 30) ** 2
    assert rd.BASELINE.B_factor() == 1.0
    with pytest.raises(ValueError, match="length"):
        rd.Reading(length="L")
    names = [r.name for r in rd.hypothesis_readings(quick=True)]
    assert names[0] == "baseline" and len(names) == len(set(names))


# ----------------------------------------------------------------------------- δ
@pytest.mark.parametrize("L", [20.0, 30.0, 60.0])
def test_appendix_formula_s_equals_scalar_far_field(L):
    """Evaluated by quadrature with s-normalised functions, the printed formula is the
    closed-form scalar far field (orthogonality), modes 2 and 4 together."""
    for chi2, chi4 in ((1.0, 0.0), (0.7, -0.4)):
        got = ct.appendix_delta_v(chi2, 7 * L, L, chi4, normalisation="s")
        want = ct.delta_v_far_field(chi2, 7 * L, L, chi4, kernel="scalar")
        assert got == pytest.approx(want, rel=1e-10)


@pytest.mark.parametrize("L", [20.0, 30.0, 60.0])
def test_appendix_formula_x_is_root_L_times_s_for_the_same_shape(L):
    """x-normalised φ and χ (χ^(x) = χ^(s)/√L) of the same shape: the printed formula gives √L × the s value."""
    s = ct.appendix_delta_v(1.3, 6 * L, L, normalisation="s")
    x = ct.appendix_delta_v(1.3 / math.sqrt(L), 6 * L, L, normalisation="x")
    assert x / s == pytest.approx(math.sqrt(L), rel=1e-10)
    with pytest.raises(ValueError, match="normalisation"):
        ct.appendix_delta_v(1.0, 100.0, 30.0, normalisation="y")


def test_delta_table_values_and_powers_of_L():
    """δ of the bead simulation against the printed formula: ≈ 2 (the dropped dyadic factor)
    with the s normalisation at every L (measured 1.93, 1.96 at L = 20, 40), and the other
    readings off by exact powers of L: L⁰, L¹ (s formula, x amplitude), L^(−3/2), L^(−1/2)."""
    rows = dl.delta_table(beads=(21, 41), chi2z=(1.0,), d_over_L=(6.0, 10.0))
    ss = [r["delta"] for r in rows if r["formula"] == "s" and r["amplitude"] == "s"]
    assert all(1.9 < v < 2.0 for v in ss)
    p = dl.delta_exponents(rows)
    assert p["s/s"] == pytest.approx(0.0, abs=0.05)
    assert p["s/x"] == pytest.approx(1.0, abs=0.05)
    assert p["x/s"] == pytest.approx(-1.5, abs=0.05)
    assert p["x/x"] == pytest.approx(-0.5, abs=0.05)


# ----------------------------------------------------------------------------- rotated pair
def _fake_pair(theta, t_contact=math.nan):
    t = np.linspace(0.0, 1000.0, len(theta))
    ang = np.stack([0.01 * t, 0.005 * t], axis=1)  # degrees; rates known
    return SimpleNamespace(B=195.0, theta0=float(theta[0]), d0=30.0, time=t, theta=np.asarray(theta, float),
                           axis_angle=ang, t_contact=t_contact, theta_contact=math.nan)


def test_summarize_flags_return_and_regrowth():
    s = rot.summarize(_fake_pair([18.0, 12.0, 11.0, 14.0, 17.0]), eps=0.2, noise=0.0)
    assert set(s) == set(rot.ROTATION_COLUMNS)
    assert s["theta_min"] == 11.0 and s["t_theta_min"] == 500.0 and s["theta_end"] == 17.0
    assert s["regrows"] and not s["coplanar"]
    assert s["omega_upper_before"] == pytest.approx(math.radians(0.01))
    assert s["omega_lower_before"] == pytest.approx(math.radians(0.005))
    assert math.isnan(s["omega_upper_after"])
    s = rot.summarize(_fake_pair([18.0, 5.0, 0.5]))
    assert s["coplanar"] and not s["regrows"]


def test_summarize_splits_rates_at_contact():
    s = rot.summarize(_fake_pair([18.0, 12.0, 11.0, 14.0, 17.0], t_contact=500.0))
    assert s["omega_upper_before"] == pytest.approx(math.radians(0.01))
    assert s["omega_upper_after"] == pytest.approx(math.radians(0.01))


# ----------------------------------------------------------------------------- validate
@pytest.mark.validate
def test_b1_star_baseline_root():
    """B₁* of the project's model (N = 31, RPY a = b/2, k_b = 100, eq. 2) as a root of σ(B) to 1e-6:
    2185.8686256 (``python -c "from openmm_sedim.experiments.readings import b1_star; print(b1_star())"``),
    the planar → drifting pitchfork of ``openmm-sedim bifurcation`` at 2185.868624; σ(2172) < 0, so the
    interpolated 2172 of the old data/single_filament lay below it."""
    r = rd.b1_star(rd.BASELINE, guess=2200.0, rtol=1e-6)
    assert r.value == pytest.approx(2185.868624, rel=2e-6)


@pytest.mark.validate
def test_b1_star_at_N61_equals_the_continued_branch_point():
    """N = 61 (a longer chain, where continuing from B = 10 is slow): the σ root equals the first
    branch point of the planar branch continued from B = 1000 to 1e-6 relative."""
    from openmm_sedim.experiments import bifurcation as bif
    from openmm_sedim.experiments.continuation import Continuation

    branch = rd.PlanarBranch(rd.Reading(beads=61))
    r = rd.b1_star(branch.reading, rtol=1e-7, branch=branch)
    P = branch.problem
    br = bif.planar_branch(P, Continuation(P), 1000.0, 5000.0,
                           stop=lambda b: any(x.kind == "branch_point" for x in b.bifurcations))
    bp = [x.B for x in br.bifurcations if x.kind == "branch_point"][0]
    assert r.value == pytest.approx(bp, rel=1e-6)


@pytest.mark.validate
def test_b1_star_of_the_papers_oseen_tensor():
    """The paper's Oseen tensor (eq. 6, a = b/2): its straight chain is indefinite, but the
    out-of-plane block is not, and Newton finds the planar shape: B₁* = 1525.1
    (measured with rtol 1e-3 by the earlier time-stepping start), 1.27× the paper's 1200 — the
    reading closest to it."""
    oseen = rd.Reading("Oseen, a = b/2 (eq. 6)", mobility="oseen", radius=0.5)
    r = rd.b1_star(oseen, guess=2200.0, rtol=1e-5)
    assert abs(r.value - 1525.1) <= 1e-3 * 1525.1


@pytest.mark.validate
def test_newton_planar_shape_equals_time_stepping():
    """N = 31, B = 2172: σ and the shape of the planar relative equilibrium (PlanarBranch) equal those of
    the time-stepping relaxation to rtol 1e-7 (measured σ −2.0817637e-05 relaxed)."""
    from openmm_sedim.experiments import stability

    a = stability.out_of_plane_spectrum(2172.0)
    b = rd.PlanarBranch().spectrum(2172.0)
    assert b.sigma == pytest.approx(a.sigma, rel=1e-5)
    np.testing.assert_allclose(b.positions - b.positions.mean(0), a.positions - a.positions.mean(0), atol=1e-6)


# ----------------------------------------------------------------------------- helix
def test_helix_angles_both_definitions():
    """The B = 8000 helix of data/single_filament (R = 63.9 b, pitch = 5254 b): 85.6° with
    tan α = pitch/(2πR), 89.3° with tan α = pitch/R; errors propagate from R and pitch."""
    from openmm_sedim.experiments.helix import helix_angles

    a = helix_angles(63.887149, 0.82, 5254.456626, 15.0)
    assert a["alpha_2piR"] == pytest.approx(math.degrees(math.atan(5254.456626 / (2 * math.pi * 63.887149))), rel=1e-12)
    assert a["alpha_2piR"] == pytest.approx(85.6, abs=0.05)
    assert a["alpha_R"] == pytest.approx(89.3, abs=0.05)
    x = 5254.456626 / (2 * math.pi * 63.887149)
    want = math.degrees(x * math.hypot(15.0 / 5254.456626, 0.82 / 63.887149) / (1 + x * x))
    assert a["alpha_2piR_err"] == pytest.approx(want, rel=1e-12)


def test_alpha_constancy_detects_a_slope():
    from openmm_sedim.experiments.helix import alpha_constancy

    flat = [{"B": B, "alpha_2piR": 85.0, "alpha_2piR_err": 0.1} for B in (8000.0, 9000.0, 10000.0)]
    c = alpha_constancy(flat)
    assert c["mean"] == pytest.approx(85.0) and c["chi2_dof"] == pytest.approx(0.0)
    assert c["slope"] == pytest.approx(0.0, abs=1e-12) and c["n"] == 3
    tilted = [dict(r, alpha_2piR=85.0 + 1e-3 * (r["B"] - 9000.0)) for r in flat]
    c = alpha_constancy(tilted)
    assert c["slope"] == pytest.approx(1e-3, rel=1e-9) and c["chi2_dof"] > 10
    assert alpha_constancy([{"B": 1.0, "alpha_2piR": math.nan, "alpha_2piR_err": math.nan}])["n"] == 0


# ----------------------------------------------------------------------------- bending asymmetry
def _straight_pair(N, d):
    x = np.zeros((2 * N, 3))
    x[:N, 0] = x[N:, 0] = np.arange(N) - 0.5 * (N - 1)
    x[N:, 2] = -d  # filament 0 upper, 1 lower
    return x


def test_bending_drive_straight_pair_is_symmetric():
    """Two straight stacked filaments: the Stokeslet is even, so each bends the other equally
    (and a straight chain has no internal force); far apart the cross drive vanishes and the
    self drive is the isolated filament's dχ₂,z/dt."""
    from openmm_sedim.experiments.asymmetry import DRIVE_KEYS, bending_drive
    from openmm_sedim.hydro.tensors import mobility_matrix
    from openmm_sedim.model import kernels
    from openmm_sedim.model.modes import mode_amplitudes

    N, B = 21, 500.0
    dr = bending_drive(_straight_pair(N, 40.0), N, B)
    assert set(dr) == set(DRIVE_KEYS)
    assert dr["upper_cross_field"] == pytest.approx(dr["lower_cross_field"], rel=1e-10)
    assert dr["upper_cross_field"] > 0  # the other's flow is strongest at the centre: more V
    assert abs(dr["upper_cross_internal"]) < 1e-14 and abs(dr["lower_cross_internal"]) < 1e-14
    far = bending_drive(_straight_pair(N, 1e7), N, B)
    assert abs(far["upper_cross"]) < 1e-9 * abs(far["upper_self"])
    one = _straight_pair(N, 0.0)[:N]
    F = kernels.field_forces(N, B, 1.0 / (N * (N - 1.0) ** 2))
    v = (mobility_matrix(one, "rpy") @ F.reshape(-1)).reshape(N, 3)
    h = 1e-6
    rate = (mode_amplitudes(one + h * v, N)[0, 2, 2] - mode_amplitudes(one - h * v, N)[0, 2, 2]) / (2 * h)
    assert far["upper_self"] == pytest.approx(rate, rel=1e-6)


# ----------------------------------------------------------------------------- planar Newton
def test_planar_relative_equilibrium_is_stationary_planar_and_symmetric():
    """RelativeEquilibriumProblem.planar at N = 11, B = 1700 (marched from the straight chain at B = 1):
    the bead velocities are a rigid translation to 1e-10 (absolute, |V| ≈ 0.6), the shape is in the xz
    plane and mirror symmetric about its vertical midplane."""
    from openmm_sedim.experiments.relative_equilibria import RelativeEquilibriumProblem

    P = RelativeEquilibriumProblem(11)
    re = P.planar(1700.0)
    pos = re.positions
    v = P.velocity(pos, 1700.0)
    assert np.abs(v - v.mean(axis=0)).max() <= 1e-10
    np.testing.assert_allclose(v.mean(axis=0), re.V, atol=1e-10)
    assert re.V[0] == 0.0 and re.V[1] == 0.0 and re.omega == 0.0
    assert np.abs(pos[:, 1]).max() == 0.0
    c = pos.mean(axis=0)
    np.testing.assert_allclose(pos[::-1, 2], pos[:, 2], atol=1e-12)
    np.testing.assert_allclose(pos[::-1, 0] - c[0], -(pos[:, 0] - c[0]), atol=1e-12)
    back = P.planar(300.0, start=re)  # marching down gives the state marched up to
    np.testing.assert_allclose(back.positions, P.planar(300.0).positions, atol=1e-9)


def test_planar_branch_warm_start_equals_a_fresh_solve():
    """σ at a second B from the first B's shape (Newton only) equals σ from a fresh solve."""
    br = rd.PlanarBranch(rd.Reading(beads=11))
    br.sigma(1700.0)
    warm = br.sigma(1750.0)
    fresh = rd.PlanarBranch(rd.Reading(beads=11)).sigma(1750.0)
    assert warm == pytest.approx(fresh, rel=1e-5)
    assert set(br.shapes) == {1700.0, 1750.0}


def test_b1_star_vs_beads_script(tmp_path):
    """scripts/fig_b1_star_vs_beads.py at N = 11, 13: the CSV holds b1_star's roots (N = 11: 1694.2348,
    the continued branch point 1694.234824) and the figure; bad input exits 2 writing nothing."""
    import pathlib
    import subprocess
    import sys

    script = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "fig_b1_star_vs_beads.py"
    out = tmp_path / "fig"
    res = subprocess.run([sys.executable, str(script), "--beads", "11", "13", "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    data = np.loadtxt(out / "b1_star_vs_beads.csv", delimiter=",", skiprows=4)
    assert data.shape == (2, 5) and list(data[:, 0]) == [11, 13]
    assert data[0, 1] == pytest.approx(1694.234824, rel=1e-6)
    assert np.all(data[:, 2] <= data[:, 1]) and np.all(data[:, 1] <= data[:, 3])
    assert (out / "b1_star_vs_beads.png").stat().st_size > 1000
    bad = tmp_path / "bad"
    res = subprocess.run([sys.executable, str(script), "--beads", "3", "--out", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--beads" in res.stderr and not bad.exists()
