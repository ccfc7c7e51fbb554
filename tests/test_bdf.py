"""The variable-order BDF/NDF integrator (``openmm_sedim.engine.bdf``): accuracy against an
analytic limit and a tight independent reference, the Krylov path, bit-identical resume,
dense output, history restarts and the configuration refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from openmm_sedim.app.cli import main
from openmm_sedim.config.params import config_from_dict
from openmm_sedim.engine import bdf as bdf_module
from openmm_sedim.engine.bdf import BDF, STALD_ROWS, stability_root, stald_columns
from openmm_sedim.engine.integrators import RosenbrockW, make_integrator
from openmm_sedim.engine.simulation import SedimentationSimulation
from openmm_sedim.errors import ConfigError
from openmm_sedim.io.checkpoint import load_checkpoint, save_checkpoint
from openmm_sedim.model.build import build_model
from openmm_sedim.model.kernels import bending_matrix
from openmm_sedim.model.modes import mode_amplitudes


def rms(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


class _Chi:
    """Time-triggered reporter: χ₂,z of filament 0 and the positions at every report time."""

    def __init__(self, interval):
        self.time_interval = interval
        self.times, self.chi, self.positions = [], [], []

    def report(self, simulation, state):
        self.times.append(simulation.time)
        self.chi.append(mode_amplitudes(simulation.positions, simulation.model.beads)[0, 2, 2])
        self.positions.append(simulation.positions.copy())


def _kicked(integrator, beads=31, filaments=1, field=1000.0, **model):
    """The work–precision case (scripts/bench_work_precision.py): straight, field B, a seeded
    1e-4 kick; ``filaments`` > 1 are stacked 60 b apart."""
    d = {"model": {"beads": beads, "field": field, "filaments": filaments, **model},
         "run": {"time": 1e4, "report_interval": 1e4}}
    if filaments > 1:
        d["initial"] = {"separation": 60.0}
    sim = SedimentationSimulation(build_model(config_from_dict(d)), integrator=integrator)
    sim.positions = sim.positions + 1e-4 * np.random.default_rng(1).standard_normal(sim.positions.shape)
    return sim


def _run(integrator, T, interval, **kw):
    sim = _kicked(integrator, **kw)
    rec = _Chi(interval)
    sim.reporters.append(rec)
    sim.report_now()
    sim.run_until(T)
    return sim, rec


# ---------------------------------------------------------------------- (a) analytic limit
def test_linear_chain_matches_the_matrix_exponential(simulation_factory):
    """Free draining (H = I/γ₀, γ₀ = 1), no field, harmonic bending and bonds of stiffness
    1e-9 (the smallest allowed order of magnitude: their force, ≤ 1e-9 × the strain, is far
    below the tolerances): dr/dt = −K r with the constant bending matrix K, so
    r(t) = expm(−K t) r₀ per coordinate.  The flow is contractive (K ⪰ 0): the error of each
    step is damped by the later ones rather than amplified, so the global error stays of the
    order of the local tolerance (measured 0.73 × at 1e-8 in 172 steps, 0.24 × at 1e-5 in 64);
    the test asks for < 3 × tolerance at both and for an error that shrinks > 100× from
    tolerance 1e-5 to 1e-8 (measured 330×; order ≥ 2 would give ≥ 1000^(2/3) = 100)."""
    N, T = 31, 5.0
    x0 = np.stack([np.arange(N) - N / 2, np.zeros(N), np.zeros(N)], axis=1)
    x0 = x0 + 0.3 * np.random.default_rng(4).standard_normal(x0.shape)
    exact = sla.expm(-bending_matrix(N) * T) @ x0
    errs = {}
    for tol in (1e-5, 1e-8):
        integ = BDF(0.01, tol)
        sim = simulation_factory(positions=x0, integrator_obj=integ, model=dict(field=0.0, bond_stiffness=1e-9),
                                 hydrodynamics=dict(mobility="free"),
                                 run=dict(time=T, report_interval=T, max_bond_strain=1e3))
        np.testing.assert_allclose(sim.dynamics.velocity(x0), -bending_matrix(N) @ x0, rtol=0, atol=1e-8)
        sim.run_until(T)
        errs[tol] = (rms(sim.positions, exact), integ.n_accepted)
    assert errs[1e-8][0] < 3e-8 and errs[1e-5][0] < 3e-5, errs
    assert errs[1e-5][0] > 100 * errs[1e-8][0], errs
    assert rms(x0, exact) > 0.1  # the flow moved the chain far more than either error


# ---------------------------------------------------------------------- (b) one filament
@pytest.fixture(scope="module")
def one_filament_reference():
    """χ₂,z every 10 to t = 300 (the transient's peak), ROS34PW2 at tolerance 1e-9 (1229 steps);
    it differs from ROS34PW2 at 1e-8 by 1.0e-5, so its own error is ≈ 1e-6."""
    return np.array(_run(RosenbrockW(0.01, 1e-9, scheme="ros34pw2"), 300.0, 10.0)[1].chi)


def test_one_filament_transient_against_reference(one_filament_reference):
    """B = 1000, kicked: the max χ₂,z error over the frames stays below 10 × tolerance (measured
    4.5 × at 1e-5, 7.1 × at 1e-6; with SciPy's Newton tolerance, before the carried rate: 6.6 × and
    5.0 × in 141 and 210 evaluations instead of 111 and 157), and at tolerance 1e-6 BDF is more
    accurate than ROS2 at 1e-5 (7.1e-6 against 2.7e-5) with under a third of its velocity
    evaluations (157 against 1136)."""
    ref = one_filament_reference
    out = {}
    for tol in (1e-5, 1e-6):
        integ = BDF(0.01, tol)
        chi = np.array(_run(integ, 300.0, 10.0)[1].chi)
        out[tol] = (float(np.max(np.abs(chi - ref))), integ.n_rhs)
        assert out[tol][0] < 10 * tol, out
    ros = RosenbrockW(0.01, 1e-5)
    sim, rec = _run(ros, 300.0, 10.0)
    ros_err = float(np.max(np.abs(np.array(rec.chi) - ref)))
    assert out[1e-6][0] < ros_err, (out, ros_err)
    assert out[1e-6][1] < 2 * ros.n_accepted / 3, (out, ros.n_accepted)


def test_newton_rule_saves_evaluations_at_the_same_accuracy(one_filament_reference, monkeypatch):
    """Why Newton stops at min(0.3, 30 √tolerance) with a carried rate: on the kicked transient (t ≤ 300,
    tolerance 1e-5) it takes ≥ 10 % fewer velocity evaluations than SciPy's rule (tolerance
    min(0.03, √tolerance), no carried rate: two evaluations per step at least), with an error below
    10 × tolerance (measured 111 against 141 evaluations, χ₂,z errors 4.5e-5 and 6.6e-5)."""
    out = {}
    for rule in ("package", "scipy"):
        if rule == "scipy":
            monkeypatch.setattr(bdf_module, "NEWTON_TOL_MAX", 0.03)
            monkeypatch.setattr(bdf_module, "NEWTON_TOL_SCALE", 1.0)
            monkeypatch.setattr(bdf_module, "CRATE_DOWN", 1.0)  # the carried rate stays 1: never used
        integ = BDF(0.01, 1e-5)
        chi = np.array(_run(integ, 300.0, 10.0)[1].chi)
        out[rule] = (float(np.max(np.abs(chi - one_filament_reference))), integ.n_rhs, integ.newton_tol)
    assert out["package"][2] == pytest.approx(30.0 * 1e-5 ** 0.5) and out["scipy"][2] == pytest.approx(1e-5 ** 0.5)
    assert out["package"][1] < 0.9 * out["scipy"][1], out
    assert out["package"][0] < 10 * 1e-5 and out["scipy"][0] < 10 * 1e-5, out


def test_no_velocity_is_evaluated_twice_at_the_same_positions(monkeypatch):
    """A step whose kept Jacobian fails retries from the same predictor with a fresh one and reuses
    the velocity there: over the kicked transient (t ≤ 300, tolerance 1e-4, where such failures happen)
    no two velocity evaluations see the same positions, and some steps did retry."""
    integ = BDF(0.01, 1e-4)
    sim = _kicked(integ)
    seen, repeats = set(), []
    velocity = sim.dynamics.velocity

    def recording(pos):
        key = np.asarray(pos, dtype=np.float64).tobytes()
        if key in seen:
            repeats.append(len(seen))
        seen.add(key)
        return velocity(pos)

    monkeypatch.setattr(sim.dynamics, "velocity", recording)
    retried = []
    newton = integ._newton

    def counting(dyn, solver, y_predict, c, psi, f_predict=None):
        retried.append(f_predict is not None)
        return newton(dyn, solver, y_predict, c, psi, f_predict)

    monkeypatch.setattr(integ, "_newton", counting)
    sim.run_until(300.0)
    assert integ.n_rhs == len(seen) > 0 and not repeats, (integ.n_rhs, len(seen), repeats)
    assert sum(retried) >= 3, retried


def test_default_method_is_bdf_and_beats_ros2_at_the_default_tolerance(one_filament_reference):
    """Why ``integrator.method = "auto"`` runs BDF: at the default tolerance (1e-4), t ≤ 300, the
    default integrator's max χ₂,z error is no larger than ROS2's at the same tolerance while it
    takes under a third of ROS2's velocity evaluations (measured: 2.2e-4 in 66 evaluations, 36 steps,
    against 9.0e-4 in 342 evaluations, 171 steps)."""
    from openmm_sedim.config.params import IntegratorParams

    ref = one_filament_reference
    default = make_integrator(IntegratorParams())
    assert isinstance(default, BDF) and default.tolerance == 1e-4
    sim, rec = _run(default, 300.0, 10.0)
    err = float(np.max(np.abs(np.array(rec.chi) - ref)))
    ros = RosenbrockW(0.01, 1e-4)
    sim_r, rec_r = _run(ros, 300.0, 10.0)
    err_r = float(np.max(np.abs(np.array(rec_r.chi) - ref)))
    evals, evals_r = sim.dynamics.n_force_evals, sim_r.dynamics.n_force_evals
    assert err <= err_r, (err, err_r)
    assert evals < evals_r / 3, (evals, evals_r)


# ---------------------------------------------------------------------- (c) several filaments
def test_three_filaments_against_reference():
    """3 × 31 beads, 60 b apart, B = 195, t = 0 → 100 at tolerance 1e-5, against ROS34PW2 at 1e-9:
    RMS position error below the tolerance (measured 5.9e-6), and fewer LUs than steps (15 for 34)."""
    ref = _run(RosenbrockW(0.01, 1e-9, scheme="ros34pw2"), 100.0, 100.0, filaments=3, field=195.0)[0].positions
    integ = BDF(0.01, 1e-5)
    sim = _run(integ, 100.0, 100.0, filaments=3, field=195.0)[0]
    err = rms(sim.positions, ref)
    assert err < 1e-5, err
    assert integ.n_lu < integ.n_accepted  # the LU is kept over steps


# ---------------------------------------------------------------------- (d) Krylov path
def test_krylov_and_direct_agree_on_a_long_filament():
    """300 beads, B = 1000, kicked, t = 0 → 0.5 at tolerance 1e-6 (17 steps): the Krylov solves
    (RMS residual KRYLOV_TOL × tolerance = 5e-9 per solve) give the same trajectory as the dense LU
    to 0.5 % of the tolerance, 5e-9 RMS (measured 2.4e-9)."""
    pos = {}
    for solver in ("direct", "krylov"):
        integ = BDF(0.01, 1e-6, linear_solver=solver)
        sim = _kicked(integ, beads=300)
        sim.run_until(0.5)
        assert integ.solver.name == solver
        pos[solver] = sim.positions
    assert rms(pos["direct"], pos["krylov"]) < 5e-9, rms(pos["direct"], pos["krylov"])


# ---------------------------------------------------------------------- (e) resume
@pytest.mark.parametrize("t_cut", [140.0, 1400.0])
def test_state_round_trip_is_bit_identical(tmp_path, t_cut):
    """Run to t_cut (B = 1000, kicked), checkpoint through save_checkpoint/load_checkpoint (the
    arrays of the BDF history as npz entries), restore into a new simulation with a new
    integrator, continue for 200: the positions equal an uninterrupted run's bit for bit.  At
    t = 140 the steps form fresh Jacobians (the transient); at t = 1400 they keep the one of the
    checkpoint, so the factors rebuilt from its stored positions and c are the ones used.  At both
    Newton's carried contraction rate is below 1 (a resume that lost it would converge otherwise)."""
    T = t_cut + 200.0
    a = _kicked(BDF(0.01, 1e-5))
    a.run_until(T)
    b = _kicked(BDF(0.01, 1e-5))
    b.run_until(t_cut)
    b.step(2)  # a state right after a full step
    st = b.capture_state()
    assert st["integrator"]["order"] > 1 and isinstance(st["integrator"]["D"], np.ndarray)
    assert (st["integrator"]["fresh_left"] > 0) == (t_cut < 1000.0)
    assert st["integrator"]["crate"] < 1.0
    p = str(tmp_path / "c.npz")
    save_checkpoint(p, st, "x = 1\n")
    back = load_checkpoint(p)
    c = _kicked(BDF(0.01, 1e-5))
    c.restore_state(back)
    n_jac = b.integrator.n_jacobian
    c.run_until(T)
    assert c.integrator.n_restarts == 0
    assert np.array_equal(a.positions, c.positions)
    assert c.integrator.n_accepted == a.integrator.n_accepted
    if t_cut > 1000.0:
        b.run_until(T)
        assert b.integrator.n_jacobian == n_jac  # the checkpoint's Jacobian served to the end


def test_pieces_of_run_until_keep_the_history():
    """run_until in 13 pieces (each end inside a step) takes the same internal steps as one call:
    the same difference array bit for bit, and the end positions agree to round-off."""
    one = _kicked(BDF(0.01, 1e-5))
    one.run_until(100.0)
    many = _kicked(BDF(0.01, 1e-5))
    for t in np.linspace(0.0, 100.0, 14)[1:]:
        many.run_until(float(t))
    assert many.integrator.n_restarts == 1 and many.integrator.n_accepted == one.integrator.n_accepted
    assert np.array_equal(many.integrator.get_state()["D"], one.integrator.get_state()["D"])
    assert rms(many.positions, one.positions) < 1e-12


# ---------------------------------------------------------------------- (f) dense output
def test_dense_output_frames_against_reference(one_filament_reference):
    """Frames every 10 come from the BDF polynomial inside steps that the report times do not
    clip (the same steps as a run without reporters): at tolerance 1e-6 they agree with the
    reference within 10 × tolerance, as the step ends do (max over the frames 5.0e-6)."""
    integ = BDF(0.01, 1e-6)
    sim, rec = _run(integ, 300.0, 10.0)
    bare = _kicked(BDF(0.01, 1e-6))
    bare.run_until(300.0)
    assert sim.dense_output and len(rec.chi) == 31
    assert integ.n_accepted == bare.integrator.n_accepted and np.array_equal(sim.positions, bare.positions)
    assert rec.times == pytest.approx(list(np.arange(31) * 10.0), abs=1e-9)
    err = float(np.max(np.abs(np.array(rec.chi) - one_filament_reference)))
    assert err < 1e-5, err
    theta = integ.interpolate(sim.dynamics, 1.0)
    assert np.array_equal(theta, sim.positions)  # the end of the step is the step's, not an interpolation


# ---------------------------------------------------------------------- (g) restarts
def test_restart_on_new_positions_and_new_field():
    """Positions set between run_until calls, or a new B, restart the history (order 1, step dt):
    the continuation equals a fresh BDF started there, bit for bit."""
    sim = _kicked(BDF(0.01, 1e-5))
    sim.run_until(20.0)
    assert sim.integrator.n_restarts == 1
    sim.positions = sim.positions * 1.0 + 1e-3
    start = sim.positions.copy()
    sim.run_until(30.0)
    assert sim.integrator.n_restarts == 2
    fresh = _kicked(BDF(0.01, 1e-5))
    fresh.positions, fresh.time = start, 20.0
    fresh.run_until(30.0)
    assert np.array_equal(sim.positions, fresh.positions)
    sim.set_field(500.0)
    before = sim.positions.copy()
    sim.run_until(40.0)
    assert sim.integrator.n_restarts == 3
    fresh = _kicked(BDF(0.01, 1e-5))
    fresh.set_field(500.0)
    fresh.positions, fresh.time = before, 30.0
    fresh.run_until(40.0)
    assert np.array_equal(sim.positions, fresh.positions)


def test_dt_min_stops_the_run():
    from openmm_sedim.errors import BlowUpError

    sim = _kicked(BDF(10.0, 1e-9, dt_min=1.0))
    with pytest.raises(BlowUpError) as e:
        sim.run_until(50.0)
    assert e.value.cause == "dt_min"


# ---------------------------------------------------------------------- (h) configuration
def test_config_builds_bdf():
    cfg = config_from_dict({"integrator": {"method": "bdf", "tolerance": 1e-5, "dt": 0.02, "dt_min": 1e-6, "dt_max": 50.0,
                                           "max_order": 3, "stability_detection": True}})
    integ = make_integrator(cfg.integrator)
    assert isinstance(integ, BDF) and integ.name == "bdf"
    assert (integ.tolerance, integ.dt, integ.dt_min, integ.dt_max, integ.max_order) == (1e-5, 0.02, 1e-6, 50.0, 3)
    assert integ.stability_detection is True
    default = make_integrator(config_from_dict({"integrator": {"method": "bdf"}}).integrator)
    assert default.max_order == 5 and default.stability_detection is False


@pytest.mark.parametrize("bad", [0, 6, 2.0])
def test_max_order_out_of_range_is_a_value_error(bad):
    with pytest.raises(ValueError, match="max_order"):
        BDF(max_order=bad)


def test_max_order_bounds_the_order_and_keeps_the_accuracy(one_filament_reference):
    """max_order = 2 on the kicked transient (t ≤ 300, tolerance 1e-5): the order never exceeds 2 and
    the max χ₂,z error is 1.8e-4 (bound 4e-4), against 4.5e-5 uncapped and 2.7e-5 for ROS2 at the same
    tolerance (test_one_filament_transient_against_reference): the cap costs accuracy per tolerance.
    Order 5 is reached without the cap (by t = 310)."""
    for cap in (2, 5):
        integ = BDF(0.01, 1e-5, max_order=cap)
        sim = _kicked(integ)
        orders, chi = [], []
        for t in np.arange(10.0, 301.0 if cap == 2 else 401.0, 10.0):
            sim.run_until(float(t))
            orders.append(integ.order)
            chi.append(mode_amplitudes(sim.positions, sim.model.beads)[0, 2, 2])
        assert max(orders) == cap, orders
        if cap == 2:
            err = float(np.max(np.abs(np.array(chi) - one_filament_reference[1:])))
            assert err < 4e-4, err


@pytest.mark.parametrize("settings,keys", [
    (["integrator.scheme=\"ros34pw2\""], ("integrator.scheme", "integrator.method")),
    (["noise.amplitude=1e-4"], ("noise.amplitude", "integrator.method")),
    (["noise.kT=0.01"], ("noise.kT", "integrator.method")),
    (["integrator.method=\"rosenbrock\"", "integrator.max_order=2"], ("integrator.max_order", "integrator.method")),
    (["integrator.method=\"rosenbrock\"", "integrator.stability_detection=true"],
     ("integrator.stability_detection", "integrator.method")),
])
def test_bdf_refusals_exit_2_naming_both_keys(capsys, tmp_path, settings, keys):
    argv = ["run", "--out", str(tmp_path / "o"), "--set", "integrator.method=\"bdf\"", "--no-progress", "--no-plot"]
    for s in settings:
        argv += ["--set", s]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and all(k in err for k in keys) and "Traceback" not in err, err
    assert not (tmp_path / "o").exists()


def test_noise_is_refused_through_the_api(simulation_factory):
    sim = simulation_factory(integrator_obj=BDF(), noise=dict(amplitude=1e-4))
    with pytest.raises(ValueError, match="noise"):
        sim.run_until(0.5)


def test_kill9_then_resume_is_bit_identical(tmp_path):
    """The CLI path: a bdf run killed (SIGKILL) after a periodic checkpoint and resumed with
    ``run --resume`` writes the same frames and the same final checkpoint, bit for bit, as an
    uninterrupted run (the history D, the Jacobian's positions and c travel in checkpoint.npz)."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import h5py
    import tomli_w

    d = {"model": {"field": 1000.0}, "integrator": {"method": "bdf", "tolerance": 1e-5},
         "run": {"time": 8000.0, "report_interval": 2.0, "checkpoint_interval": 20}}
    cfg = tmp_path / "bdf.toml"
    cfg.write_text(tomli_w.dumps(d))
    env = dict(os.environ, OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", PYTHONWARNINGS="ignore")

    def run(*args):
        return [sys.executable, "-m", "openmm_sedim", "run", *args, "--no-progress", "--no-plot"]

    killed, ref = str(tmp_path / "killed"), str(tmp_path / "ref")
    proc = subprocess.Popen(run(str(cfg), "--out", killed), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not os.path.exists(os.path.join(killed, "checkpoint.npz")):
        assert proc.poll() is None and time.monotonic() - t0 < 60, "no checkpoint before the run ended"
        time.sleep(0.01)
    time.sleep(0.05)  # (the whole run takes ~1 s after its first checkpoint)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it was killed"
    ck = load_checkpoint(os.path.join(killed, "checkpoint.npz"))
    assert ck["reason"] == "periodic" and ck["time"] < 8000.0 and "D" in ck["integrator"]
    res = subprocess.run(run("--resume", killed), env=env, capture_output=True, text=True)
    assert res.returncode == 0 and "resuming" in res.stderr, res.stderr
    assert subprocess.run(run(str(cfg), "--out", ref), env=env, capture_output=True).returncode == 0
    frames = []
    for out in (killed, ref):
        with h5py.File(os.path.join(out, "trajectory.h5md"), "r") as f:
            g = f["particles/all/position"]
            frames.append((g["time"][:], g["value"][:]))
    assert len(frames[0][0]) == len(frames[1][0]) == 4001
    assert np.array_equal(frames[0][0], frames[1][0]) and np.array_equal(frames[0][1], frames[1][1])
    ka, kb = (load_checkpoint(os.path.join(o, "checkpoint.npz")) for o in (killed, ref))
    assert np.array_equal(ka["positions"], kb["positions"]) and ka["step"] == kb["step"]


# ---------------------------------------------------------------------- (i) stability-limit detection
def _mode_norms(zeta, order, columns=stald_columns, n=40, dim=30, seed=0):
    """Squared RMS norms of the three detection columns after each of the last five of n steps of
    r_m = Re(u ζᵐ) (one complex mode of a real system; u random), newest first: the differences
    D[j] = ∇ʲ r are formed from the sequence itself, not from the integrator."""
    u = np.array([1.0, 1j]) @ np.random.default_rng(seed).standard_normal((2, dim))
    r = np.real(u[None, :] * zeta ** np.arange(n)[:, None])
    rows = []
    for end in range(n - 1, n - 1 - STALD_ROWS, -1):
        D = np.zeros((order + 2, dim))
        diff = r[:end + 1][::-1]  # r_end, r_end-1, ...
        for j in range(order + 2):
            D[j] = diff[0]
            diff = diff[:-1] - diff[1:]
        rows.append([float(np.mean(c ** 2)) for c in columns(D, order)])
    return np.array(rows)


@pytest.mark.parametrize("order", [3, 4, 5])
@pytest.mark.parametrize("rho,theta", [(0.995, 0.3), (0.9, 0.5), (1.0, 1.2), (1.02, 0.7), (0.5, 0.2), (0.999, 2.5)])
def test_stability_root_recovers_a_known_root(order, rho, theta):
    """One mode ζ = ρ e^{iθ} in the columns: the estimate is |ζ|² to 1e-6 (measured ≤ 4e-11), from the
    quartics (code 2), and it passes the check of the three columns against each other."""
    rr, code = stability_root(_mode_norms(rho * np.exp(1j * theta), order), order)
    assert code == 2 and rr == pytest.approx(rho ** 2, rel=1e-6), (rr, code)


def test_stability_root_refuses_what_is_not_one_mode():
    """No estimate (code < 0, rr NaN) when the columns come from different modes, from the plain D[q−1]
    (no Re w to check the root with), from noise, or from a real root (exact geometric norms)."""
    a = _mode_norms(0.99 * np.exp(0.3j), 3)
    a[:, 2] = _mode_norms(0.9 * np.exp(0.7j), 3)[:, 2]
    plain = _mode_norms(0.99 * np.exp(0.3j), 3, columns=lambda D, q: (D[q - 1], D[q], D[q + 1]))
    noise = np.random.default_rng(2).uniform(0.5, 1.5, (STALD_ROWS, 3))
    for s in (a, plain, noise, _mode_norms(0.95 + 0.0j, 3)):
        rr, code = stability_root(s, 3)
        assert code < 0 and math.isnan(rr), (rr, code)
    assert stability_root(_mode_norms(0.99 * np.exp(0.3j), 3), 3)[1] > 0  # the same mode, consistent columns


@pytest.mark.parametrize("bad", [dict(s=np.ones((4, 3))), dict(order=2), dict(order=6)])
def test_stability_root_bad_input_is_a_value_error(bad):
    args = dict(s=np.ones((STALD_ROWS, 3)), order=3) | bad
    with pytest.raises(ValueError, match="stability_root"):
        stability_root(args["s"], args["order"])


class _Linear:
    """dr/dt = A r for one 'bead' (a test double of Dynamics and of its linear solver, exact Jacobian):
    a damped oscillator λ = −a ± iω driven by a slowly decaying third coordinate."""

    B = 0.0
    noise_variance_rate = 0.0
    name = "direct"

    def __init__(self, a=0.5, omega=3.0):
        self.A = np.array([[-a, -omega, 1.0], [omega, -a, 0.0], [0.0, 0.0, -1e-3]])

    def velocity(self, pos):
        return (self.A @ pos.reshape(-1)).reshape(-1, 3)

    def jacobian(self, dyn, pos):
        pass

    def refactor(self, c):
        self.M = np.eye(3) - c * self.A

    def solve(self, rhs, atol):
        return np.linalg.solve(self.M, rhs.reshape(-1)).reshape(-1, 3)

    def restore(self, dyn, pos, c):
        self.refactor(c)

    def get_state(self):
        return {}


class _LinearBDF(BDF):
    def _linear(self, dyn):
        return dyn


def _linear_run(integ, T, dyn=None, pos=None, t=0.0):
    dyn = dyn or _Linear()
    pos = np.array([[0.0, 0.0, 1.0]]) if pos is None else pos
    while t < T:
        pos, h = integ.advance(dyn, pos, t, T - t)
        t += h
    return pos, dyn


def test_stability_detection_lifts_a_stability_barrier():
    """A smooth solution (the oscillator follows the slow drive once its transient has decayed, after
    t ≈ 20) with a stiff oscillatory mode: without the detection the order stays at 3–5 and the step at
    ~0.4, where hλ sits on the border of their stability regions (4122 steps to t = 2000, tolerance
    1e-6); with it the order drops twice and the step grows by two decades (326 steps).  Both end at
    the exact solution within 10 × tolerance (measured 6.0e-6 and 1.1e-6)."""
    exact = sla.expm(_Linear().A * 2000.0) @ np.array([0.0, 0.0, 1.0])
    runs = {}
    for det in (False, True):
        integ = _LinearBDF(0.01, 1e-6, dt_max=1e3, stability_detection=det)
        pos = _linear_run(integ, 2000.0)[0]
        runs[det] = (integ.n_accepted, integ.n_stald, float(np.max(np.abs(pos.reshape(-1) - exact))))
        assert runs[det][2] < 1e-5, runs
    assert runs[False][1] == 0 and runs[True][1] >= 1, runs
    assert runs[True][0] < runs[False][0] / 5, runs


def test_stability_detection_state_round_trip_is_bit_identical():
    """The detection's history (the norms of the last steps, the steps at the current order) is in
    get_state: a run cut at t = 25 and continued in a new integrator from that state ends bit for bit
    where the uninterrupted run ends, with the same orders lowered after the cut."""
    one = _LinearBDF(0.01, 1e-6, dt_max=1e3, stability_detection=True)
    ref = _linear_run(one, 2000.0)[0]
    a = _LinearBDF(0.01, 1e-6, dt_max=1e3, stability_detection=True)
    pos, dyn = _linear_run(a, 25.0)
    state = a.get_state()
    assert state["n_same_order"] > 0 and np.any(state["stald"] > 0) and a.n_stald < one.n_stald
    b = _LinearBDF(0.01, 1e-6, dt_max=1e3, stability_detection=True)
    b.set_state(state)
    end = _linear_run(b, 2000.0, dyn=dyn, pos=pos, t=25.0)[0]
    assert np.array_equal(end, ref) and b.n_restarts == 0
    assert a.n_stald + b.n_stald == one.n_stald


def test_stability_detection_must_be_a_bool():
    with pytest.raises(ValueError, match="stability_detection"):
        BDF(stability_detection=1)
    with pytest.raises(ConfigError, match="true or false"):
        config_from_dict({"integrator": {"method": "bdf", "stability_detection": "yes"}})
