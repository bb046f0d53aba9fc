"""The yaw limit: physics of the torch rollout, parametrisation, the optimiser on problems
with known optima, small-angle theory, verified windows, determinism, bad input, CLI."""

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest
import torch

from ionocraft.control import yaw_limit as yl
from ionocraft.control.periodic import PeriodicPattern, PeriodicPatternController
from ionocraft.control.yaw_limit import shooting
from ionocraft.params import PAPER, PHI, PHYSICAL, PSI, THETA, get_preset
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator

F64 = torch.float64


# ---------------------------------------------------------------------------- the physics
@pytest.mark.parametrize("params", [PAPER, PHYSICAL], ids=["paper", "physical"])
def test_torch_rollout_is_the_simulator(params, rng):
    forces = rng.uniform(0, params.max_force_N, size=(3, 6, 4))
    x0 = np.zeros((3, 12))
    x0[:, 4:6] = rng.uniform(-0.3, 0.3, size=(3, 2))
    x0[:, 9:12] = rng.uniform(-2, 2, size=(3, 3))
    ctrl, sub = yl.rollout_torch(params, torch.tensor(x0), torch.tensor(forces))
    sim = BatchSimulator(params, RobotBatch.nominal(params, 3), noise_std=0.0)
    sim.reset(x0)
    for k in range(6):
        sim.step(forces[:, k])
        np.testing.assert_allclose(ctrl[k + 1].numpy().T, sim.state, rtol=1e-12, atol=1e-12)
    assert sub.shape == (6 * params.substeps, 2, 3)
    np.testing.assert_array_equal(sub[params.substeps - 1::params.substeps].numpy(),
                                  ctrl[1:, 4:6].numpy())


def test_fly_substep_replay_matches_simulator():
    sched = np.tile([[5e-4, 1e-4, 2e-4, 4e-4]], (30, 1))
    out = yl.fly_schedule(PHYSICAL, sched)
    assert out["ctrl"].shape == (31, 12) and out["sub"].shape == (300, 2)
    assert out["substep_gap"] == 0.0


# ------------------------------------------------------------------------ parametrisation
@pytest.mark.parametrize("collective", ["free", "hover"])
@pytest.mark.parametrize("params", [PAPER, PHYSICAL], ids=["paper", "physical"])
def test_forces_stay_in_range_make_the_torques_and_hold_hover(params, collective, rng):
    act = yl.actuation_for(params)
    u = torch.tensor(rng.uniform(-1.5, 1.5, size=(5, 7, 2)))
    mask = torch.ones(5, 7, dtype=F64)
    mask[0, 5:] = 0
    yl.project_differentials(u, mask, collective, act)
    un = u.numpy()
    assert np.abs(un).max() <= 1 and np.all(un[0, 5:] == 0)
    if collective == "hover":
        assert np.all(np.abs(un).sum(axis=(1, 2)) <= 2 * act.gamma * mask.sum(1).numpy()
                      * (1 + 1e-12))
    f = yl.forces_from_differentials(u, mask, collective, act).numpy()
    assert f.min() >= act.lo - 1e-18 and f.max() <= act.hi + 1e-18
    a = act.arm
    tau_x = a * (-f[..., 0] + f[..., 1] + f[..., 2] - f[..., 3])
    tau_y = a * (-f[..., 0] - f[..., 1] + f[..., 2] + f[..., 3])
    span = act.span
    np.testing.assert_allclose(tau_x, a * span * (un[..., 0] + un[..., 1]), atol=1e-20)
    np.testing.assert_allclose(tau_y, a * span * (un[..., 0] - un[..., 1]), atol=1e-20)
    total = f.sum(axis=-1)
    if collective == "hover":  # mean total thrust over the masked steps is m g exactly
        m = mask.numpy()
        np.testing.assert_allclose((total * m).sum(1) / m.sum(1), params.weight_N, rtol=1e-12)
    else:  # nearest feasible collective to hover at every step
        assert np.all(total >= params.weight_N * (1 - 1e-12)) or act.gamma >= 1


def test_actuation_numbers():
    a = yl.actuation_for(PAPER)
    assert a.alpha_x == pytest.approx(2 * PAPER.torque_arm_m * 0.75e-3 / 1.967e-9)
    assert a.gamma == pytest.approx(2 * PAPER.hover_force_N / 0.75e-3)
    b = yl.actuation_for(PHYSICAL)
    assert (b.lo, b.hi) == PHYSICAL.planner_force_range_N
    assert yl.actuation_for(PHYSICAL, "actuator").hi == PHYSICAL.max_force_N


# --------------------------------------------------------------- known optima, the solvers
def test_slsqp_with_batched_jacobian_finds_bang_bang_rest_to_rest():
    """Largest pitch after N steps from rest, ending at rest (omega_y = 0, phi = omega_x = 0).

    With phi = omega_z = 0 the robot's pitch is an exact double integrator, theta_N is linear
    in the inputs and the optimum is analytic: full pitch torque for N/2 steps, then full
    reverse torque (u_A = +1, u_B = -1, then the opposite).
    """
    params, n = PAPER, 8
    act = yl.actuation_for(params)

    def fn(zb):
        b = zb.shape[0]
        u = zb.reshape(b, n, 2)
        f = yl.forces_from_differentials(u, torch.ones(b, n, dtype=F64), "free", act)
        ctrl, _ = yl.rollout_torch(params, torch.zeros(b, 12, dtype=F64), f)
        end = ctrl[-1]
        return torch.stack((end[THETA] * 1e2, end[10], end[PHI], end[9]))

    prob = shooting._Problem(fn, 4)
    z0 = np.random.default_rng(1).uniform(-0.2, 0.2, 2 * n)
    z = shooting._slsqp(prob, z0, 2 * n, 2 * n, 1.0, slice(1, 4), slice(4, 4),
                        [(-1.0, 1.0)] * (2 * n), None, 100)
    best = np.array([[1.0, -1.0]] * (n // 2) + [[-1.0, 1.0]] * (n // 2)).reshape(-1)
    np.testing.assert_allclose(z, best, atol=1e-6)
    f_best = yl.forces_from_differentials(torch.tensor(best.reshape(1, n, 2)),
                                          torch.ones(1, n, dtype=F64), "free", act)
    theta_best = yl.fly_schedule(params, f_best[0].numpy())["ctrl"][-1, THETA]
    assert prob.values(z)[0] / 1e2 == pytest.approx(theta_best, rel=1e-9)


def _brute_force_rate(u, h, ax, ay, n=2000):
    """Small-angle orbit of half pattern u (M, 2) integrated on a fine grid (not the QP's
    closed form): periodic theta, phi under the full period [u, -u], then oint phi d theta."""
    acc = np.concatenate([u, -u])
    dt, period = h / n, len(acc) * h

    def periodic(a):
        a = np.repeat(a, n)
        v = np.concatenate([[0.0], np.cumsum(a) * dt])
        x = np.concatenate([[0.0], np.cumsum(v[:-1] * dt + 0.5 * a * dt * dt)])
        v0 = -x[-1] / period  # the constant velocity that closes the loop
        return x + v0 * dt * np.arange(len(x)), v + v0

    th, w_th = periodic(ay * (acc[:, 0] - acc[:, 1]) / 2)
    ph, _ = periodic(ax * (acc[:, 0] + acc[:, 1]) / 2)
    f = ph * w_th
    return float((f[:-1] + f[1:]).sum() * dt / 2 / period)


def test_small_angle_yaw_is_the_loop_area(rng):
    a = yl.actuation_for(PAPER)
    for m in (1, 2, 5):
        u = rng.uniform(-1, 1, size=(m, 2))
        assert yl.small_angle_rate(u, 0.01, a.alpha_x, a.alpha_y) == pytest.approx(
            _brute_force_rate(u, 0.01, a.alpha_x, a.alpha_y), rel=1e-5)


def test_small_angle_qp_matches_exhaustive_search():
    """P = 4 (two free steps): the QP optimum is the best point of a fine grid of the box,
    and it is bang-bang at the Lie-bracket vertices."""
    a = yl.actuation_for(PAPER)
    res = yl.small_angle_optimum(4, 0.01, a.alpha_x, a.alpha_y, math.radians(30), starts=4)
    g = np.linspace(-1, 1, 11)
    grid = np.array(np.meshgrid(g, g, g, g)).reshape(4, -1).T
    best = max(yl.small_angle_rate(u.reshape(2, 2), 0.01, a.alpha_x, a.alpha_y) for u in grid)
    assert res["rate_rad_s"] == pytest.approx(best, rel=1e-9)
    assert res["max_angle_rad"] < math.radians(30)  # the window does not bind here
    np.testing.assert_allclose(np.abs(res["u"]), 1.0)


def test_bracket_cycle_closed_form():
    """Four vertices held eps each: yaw rate (5/48) alpha^2 eps^3 (module docstring)."""
    alpha, eps = 3.0, 0.2
    # vertex cycle as differentials: +theta, +phi, -theta, -phi accelerations (phi leads)
    # theta'' = alpha (u_A - u_B) / 2, phi'' = alpha (u_A + u_B) / 2 at the L1-ball vertices
    half = np.array([[1.0, -1.0], [-1.0, -1.0]])  # +theta then -phi; second half mirrored
    rate = abs(yl.small_angle_rate(half, eps, alpha, alpha))
    assert rate == pytest.approx(5 / 48 * alpha ** 2 * eps ** 3, rel=1e-12)
    c, tau = yl.continuous_constant()
    assert c == pytest.approx(5 / 48 * (8 / 3) ** 1.5, rel=0.01)  # 0.4536
    assert tau == pytest.approx(math.sqrt(128 / 3), rel=0.03)  # 6.53


def test_scaling_law_is_exact_for_the_small_angle_problem():
    """rate ~ L^1.5 alpha^0.5 at fixed normalised period: the QP is scale-invariant."""
    a = 7.0
    base = yl.small_angle_optimum(16, 7.0 / 16, 1.0, 1.0, 1.0, starts=2)["rate_rad_s"]
    for lam, k in ((0.25, 1.0), (4.0, 9.0)):
        # L -> lam L, alpha -> k alpha, period -> sqrt(lam / k) period
        r = yl.small_angle_optimum(16, a / 16 * math.sqrt(lam / k), k, k, lam,
                                   starts=2)["rate_rad_s"]
        assert r == pytest.approx(base * lam ** 1.5 * math.sqrt(k), rel=1e-6)


# ------------------------------------------------------- full optimiser, verified in the sim
@pytest.fixture(scope="module")
def small_paper():
    """Paper preset, 3 deg window (small angles), short horizon, one period."""
    return yl.yaw_limit("paper", 3.0, "free", periods=[20], starts=1, maxiter=15,
                        horizon_s=2.0)


@pytest.fixture(scope="module")
def physical_control():
    """Physical preset, window at control steps only: fast attitude, few steps per loop."""
    return yl.yaw_limit("physical", 10.0, "free", enforce="control", periods=[6], starts=1,
                        maxiter=20, horizon_s=1.0)


def test_small_angle_theory_against_the_optimiser(small_paper):
    r = small_paper
    assert r.claimed_respected and r.startup_residual < 1e-9
    # yaw per period = loop integral (1) exactly, and ~ the signed area at 3 deg
    assert r.loop_weighted_rad == pytest.approx(r.yaw_per_period_rad, rel=1e-3)
    assert r.loop_area_rad == pytest.approx(r.yaw_per_period_rad, rel=5e-3)
    # the full-physics orbit rate against the small-angle ZOH optimum at that period
    assert r.orbit_yaw_rate_deg_s == pytest.approx(r.predicted_zoh_deg_s, rel=0.02)
    assert r.orbit_yaw_rate_deg_s >= 0.99 * r.predicted_zoh_deg_s
    # phi leads theta by a quarter period (positive yaw)
    assert 60 < r.phase_deg < 120


@pytest.mark.parametrize("which", ["small_paper", "physical_control"])
def test_verified_pattern_stays_in_its_window(which, request):
    r = request.getfixturevalue(which)
    big_l = math.radians(r.window_deg)
    params = get_preset(r.preset)
    n = int(round(r.horizon_s / params.control_dt_s))
    sched = r.pattern.schedule(n)
    sim = BatchSimulator(params, noise_std=0.0)
    sim.reset(np.zeros((1, 12)))
    att = [sim.step(f[None])[0, [THETA, PHI]].copy() for f in sched]
    assert np.abs(att).max() <= big_l  # every control step
    sub = yl.fly_schedule(params, sched)["sub"]
    assert r.respected_control
    assert r.respected_substep == bool(np.abs(sub).max() <= big_l)
    if r.enforce == "substep":
        assert np.abs(sub).max() <= big_l
    assert r.yaw_rate_deg_s == pytest.approx(
        math.degrees(abs(sim.state[0, PSI])) / r.horizon_s, rel=1e-12)
    assert np.abs(sched).max() <= params.planner_force_range_N[1] * (1 + 1e-12)


def test_physical_control_window_is_reported_honestly(physical_control):
    r = physical_control
    # at 10 deg the physical preset's loop overshoots between control steps: the row says so
    assert r.respected_control and r.max_attitude_substep_deg > r.max_attitude_control_deg
    assert r.max_attitude_substep_deg <= 80.0 + 1e-9  # the singularity guard holds


def test_determinism():
    kw = dict(periods=[12], starts=2, maxiter=4, horizon_s=0.5)
    a = yl.yaw_limit("paper", 5.0, "hover", **kw)
    b = yl.yaw_limit("paper", 5.0, "hover", **kw)
    np.testing.assert_array_equal(a.pattern.period_N, b.pattern.period_N)
    np.testing.assert_array_equal(a.pattern.startup_N, b.pattern.startup_N)
    assert a.yaw_rate_deg_s == b.yaw_rate_deg_s
    # hover: mean thrust over the flight is m g up to the last partial period
    assert a.mean_thrust_over_weight == pytest.approx(1.0, abs=0.05)


# ------------------------------------------------------------------- robustness, controller
def test_pattern_schedule_and_tracking_controller():
    pat = PeriodicPattern(np.full((2, 4), 1e-4), np.array([[1, 2, 3, 4], [4, 3, 2, 1.0]]) * 1e-4,
                          0.01)
    s = pat.schedule(7)
    assert s.shape == (7, 4) and np.all(s[2] == pat.period_N[0]) and np.all(s[5] == s[3])
    ctl = PeriodicPatternController(s, np.zeros((8, 12)), PAPER)
    x = np.zeros((3, 12))
    x[1, THETA] = 0.1  # pitched: the loop pushes it back (negative tau_y)
    u = ctl.act(x)
    assert u.shape == (3, 4) and np.allclose(u[0], s[0])
    tau_y = -u[1, 0] - u[1, 1] + u[1, 2] + u[1, 3] - (-s[0, 0] - s[0, 1] + s[0, 2] + s[0, 3])
    assert tau_y < 0


def test_robustness_reports_crashes_yaw_and_null(small_paper):
    out = yl.robustness(PAPER, small_paper.pattern, n_flights=4, seed=3, horizon_steps=100)
    for key in ("tracked", "null"):
        assert 0 <= out[key]["crash_rate"] <= 1
        assert math.isfinite(out[key]["yaw_deg_s_all"])
    assert out["nominal_deg_s"] > 0 and out["n_flights"] == 4


def test_noisy_flights_have_one_stream_each(small_paper):
    """Flight k's noise depends on (seed, k) only: the first two of four flights are the two
    flights of a batch of two, and the tracked flight k meets the same noise as its null."""
    from ionocraft.control.yaw_limit.verify import noisy_flights

    def ctl():
        return PeriodicPatternController(small_paper.pattern.schedule(60), None, PAPER)

    four = noisy_flights(PAPER, ctl(), 4, 5, 60)
    two = noisy_flights(PAPER, ctl(), 2, 5, 60)
    np.testing.assert_array_equal(four.states[:2], two.states)
    assert not np.array_equal(four.states[0], four.states[1])
    other = noisy_flights(PAPER, ctl(), 2, 6, 60)
    assert not np.array_equal(other.states, two.states)


def test_crashed_flights_end_there_and_count(small_paper):
    """Under heavy noise every flight crashes (ATTITUDE, or SINGULAR past the Euler
    singularity): no exception, the flight ends at the crash (no parked robot flies on)."""
    from dataclasses import replace

    from ionocraft.control.yaw_limit.verify import noisy_flights
    from ionocraft.rollout import StopReason

    loud = replace(PAPER, noise_std=0.5)
    ctl = PeriodicPatternController(np.full((1, 4), PAPER.hover_force_N), None, loud)
    flight = noisy_flights(loud, ctl, 6, 0, 50)
    assert flight.crashed.all()
    assert set(flight.stop.tolist()) <= {StopReason.ATTITUDE, StopReason.SINGULAR}
    for r in range(6):
        assert np.isnan(flight.states[r, flight.steps[r] + 1:]).all()
    out = yl.robustness(loud, small_paper.pattern, n_flights=6, seed=0, horizon_steps=50)
    assert out["tracked"]["crash_rate"] == out["null"]["crash_rate"] == 1.0
    assert math.isnan(out["tracked"]["yaw_deg_s_survivors"])
    assert out["null"]["first_crash_s"] > 0


def test_fly_refuses_a_schedule_that_leaves_the_model():
    """Full pitch torque for 3 s carries the paper robot through 90 deg pitch: the noise-free
    verification flight says so instead of returning a broken trajectory."""
    from ionocraft.sim import SimulationError

    hi = PAPER.max_force_N
    with pytest.raises(SimulationError, match="left the model's domain"):
        yl.fly_schedule(PAPER, np.tile([[0.0, 0.0, hi, hi]], (300, 1)))


# -------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("window", [0, -5, 90, 120, float("nan"), "ten", True])
def test_bad_window(window):
    with pytest.raises(ValueError, match="window_deg"):
        yl.yaw_limit("paper", window)


@pytest.mark.parametrize("kw, match", [
    ({"preset": "moon"}, "unknown preset"),
    ({"collective": "climb"}, "collective"),
    ({"enforce": "sometimes"}, "enforce"),
    ({"periods": [5]}, "even"),
    ({"force_range": "huge"}, "force_range"),
    ({"force_range": (0.0, 1.0)}, "force range"),
    ({"horizon_s": 0.005}, "horizon_s"),
    ({"starts": 0}, "starts"),
    ({"authority": 0.0}, "authority"),
    ({"authority": 1.2}, "authority"),
    ({"authority": 0.1}, "hover force"),   # 0.1 x 0.75 mN is below hover (0.12 mN)
])
def test_bad_arguments(kw, match):
    args = {"preset": "paper", "window_deg": 10.0, **kw}
    with pytest.raises(ValueError, match=match):
        yl.yaw_limit(**args)


def test_cli_bad_window_and_json():
    from ionocraft.cli import main

    assert main(["yaw-limit", "--window", "95"]) == 2
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["yaw-limit", "--preset", "physical", "--window", "10", "--collective",
                   "free", "--periods", "4", "--starts", "1", "--maxiter", "8", "--json"])
    assert rc == 0
    out = json.loads(buf.getvalue())
    (row,) = out["rows"]
    assert row["window_deg"] == 10 and row["collective"] == "free"
    assert len(row["pattern"]["period_N"]) == row["period_steps"] == 4


def test_authority_keeps_the_pattern_inside_its_share_of_the_range():
    """The pattern is optimised over (lo, lo + K (hi - lo)); the noisy flights' feedback
    keeps the whole range and runs at the requested natural frequency."""
    kw = {"periods": [20], "starts": 1, "maxiter": 15, "horizon_s": 2.0}
    full = yl.yaw_limit("paper", 3.0, "free", **kw)
    part = yl.yaw_limit("paper", 3.0, "free", authority=0.5, noise_flights=3,
                        feedback_rad_s=12.0, **kw)
    lo, hi = PAPER.planner_force_range_N
    assert part.force_range_N == pytest.approx((lo, lo + 0.5 * (hi - lo)))
    f = np.concatenate([part.pattern.startup_N, part.pattern.period_N])
    assert f.min() >= lo - 1e-12 and f.max() <= lo + 0.5 * (hi - lo) + 1e-12
    assert part.claimed_respected
    # half the angular acceleration: the limit scales as alpha^0.5 by law (4)
    assert part.yaw_rate_deg_s < full.yaw_rate_deg_s
    assert part.predicted_deg_s == pytest.approx(full.predicted_deg_s * math.sqrt(0.5),
                                                 rel=1e-9)
    assert part.robustness["natural_frequency_rad_s"] == 12.0


# ------------------------------------------------------------------------ paper-scale runs
@pytest.mark.slow
def test_paper_20deg_limit_beats_the_stabilised_bracket():
    r = yl.yaw_limit("paper", 20.0, "free")
    assert r.claimed_respected and r.respected_control
    assert r.yaw_rate_deg_s > 35.0  # the stabilised bracket: 15 deg/s within 24 deg
    assert r.yaw_rate_deg_s == pytest.approx(r.predicted_deg_s, rel=0.1)


# --------------------------------------------------------------- reproduce unit and report
def test_reproduce_units_and_config_errors(tmp_path):
    from ionocraft.experiments.reproduce import build_units
    from ionocraft.experiments.reproduce_config import load_config
    from ionocraft.runtime.config import ConfigError

    keys = [u.key for u in build_units(load_config()) if u.key.startswith("yaw_limit/")]
    # paper: window at substeps; physical: substeps and control steps; 2 collectives, 4 L
    assert len(keys) == 8 + 16 and "yaw_limit/physical/hover/control/L45" in keys
    assert "yaw_limit/paper/free/control/L10" not in keys
    quick = [u.key for u in build_units(load_config(quick=True))
             if u.key.startswith("yaw_limit/")]
    assert quick == ["yaw_limit/paper/free/substep/L10"]
    for text, match in (("[yaw_limit]\nwindows_deg = [95]\n", "windows_deg"),
                        ("[yaw_limit]\ncollectives = ['climb']\n", "climb"),
                        ("[yaw_limit]\npresets = ['moon']\n", "moon"),
                        ("[yaw_limit]\nstarts = 0\n", "starts")):
        p = tmp_path / "c.toml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=match):
            load_config(path=p)


def test_limit_interpolation_follows_the_law():
    from ionocraft.report.yaw_limit_section import limit_at

    rows = [{"preset": "paper", "collective": "free", "enforce": "substep", "window_deg": w,
             "yaw_rate_deg_s": 2.0 * w ** 1.5} for w in (10.0, 20.0, 45.0)]
    for w in (5.0, 10.0, 14.0, 30.0, 60.0):
        assert limit_at(rows, "paper", "free", w) == pytest.approx(2.0 * w ** 1.5, rel=1e-12)
    assert limit_at(rows, "physical", "free", 10.0) is None
    assert limit_at(rows, "paper", "hover", 10.0) is None


def test_report_section_from_a_unit_row(small_paper, tmp_path):
    from ionocraft.report.document import Document, Figure, Table
    from ionocraft.report.yaw_limit_section import yaw_limit_section

    row = small_paper.row() | {"pattern": small_paper.pattern.to_dict(),
                               "loop": {"theta_deg": [0.0, 3.0, 0.0, -3.0],
                                        "phi_deg": [3.0, 0.0, -3.0, 0.0]}}
    stab = {"preset": "paper", "variation": False, "noise_std": 0.0,
            "rows": [{"eps_s": 0.12, "crash_fraction": 0.0,
                      "yaw_rate_deg_s": {"median": 1.0}, "max_attitude_deg": {"median": 3.0}}]}
    doc = Document("t")
    yaw_limit_section(doc, {"yaw_limit/paper/free/substep/L3": row,
                            "stabilised/paper/nominal": stab}, tmp_path)
    tables = [b for b in doc.blocks if isinstance(b, Table)]
    assert f"**{small_paper.yaw_rate_deg_s:.1f}**" in tables[0].rows[0]
    # by window: the limit itself is 100 %, the bracket (inside 3 deg) 1.0 / limit
    by_w = next(t for t in tables if "fraction of the limit" in t.header)
    assert by_w.rows[0][2].startswith("limit") and by_w.rows[0][5] == "100 %"
    assert by_w.rows[-1][2].startswith("stabilised") and by_w.rows[-1][5] == (
        f"{100 * 1.0 / small_paper.yaw_rate_deg_s:.0f} %")
    # the stabilised bracket at the angle it flew (3 deg, the limit's own window)
    frac = next(t for t in tables if "reward window (deg)" in t.header).rows[0]
    assert frac[0].startswith("stabilised bracket") and frac[10] == (
        f"{100 * 1.0 / small_paper.yaw_rate_deg_s:.0f} %")
    assert all(b.path.exists() for b in doc.blocks if isinstance(b, Figure))
    assert (tmp_path / "tables" / "yaw_limit.csv").read_text().count("\n") == 2


def test_yaw_limit_reports_each_orbit_and_stage_to_progress_and_the_log(caplog):
    """Issue 31: a long search shows what it is doing (periods tried, stages) through the
    project's logging and a progress callback (the CLI's bar)."""
    import logging

    from ionocraft.control.yaw_limit import yaw_limit

    events = []
    with caplog.at_level(logging.INFO, logger="ionocraft.yaw_limit"):
        yaw_limit("paper", 10.0, "free", periods=[20], starts=1, maxiter=3,
                  progress=lambda e, info: events.append((e, info)))
    kinds = [e if e == "period" else info["stage"] for e, info in events]
    assert kinds == ["period", "start-up", "verify"]
    assert events[0][1]["period_steps"] == 20 and events[0][1]["tried"] == 1
    assert any("period 20 (start 1)" in r.getMessage() for r in caplog.records)
