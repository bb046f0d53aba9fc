"""Lie-bracket controllers, the paper's Table II, the crash claim, determinism."""

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from ionocraft.control import PRIMITIVE_SETS, LieBracketController, StabilisedLieBracketController
from ionocraft.control.stabilised import torque_to_forces
from ionocraft.dynamics import state_derivative
from ionocraft.experiments import lie_table as lt
from ionocraft.params import PAPER, PHYSICAL
from ionocraft.robots import RobotBatch, initial_states


# ------------------------------------------------------------------ controller mechanics
def test_primitive_sets():
    pub, txt = PRIMITIVE_SETS["published"], PRIMITIVE_SETS["text"]
    assert set(pub) == set(txt) == {"+pitch", "+roll", "-pitch", "-roll", "equil"}
    hi, lo = 0.5e-3, 0.25e-3
    assert pub["+pitch"] == (hi, lo, lo, hi) and pub["+roll"] == (hi, hi, lo, lo)
    assert pub["-pitch"] == (lo, hi, hi, lo) and pub["-roll"] == (lo, lo, hi, hi)
    assert txt["+pitch"] == pytest.approx((0.15e-3, 0.05e-3, 0.05e-3, 0.15e-3))
    assert txt["equil"] == pytest.approx((0.1e-3,) * 4)


@pytest.mark.parametrize("name", ["published", "text"])
def test_primitives_make_the_documented_torques(name):
    prims = PRIMITIVE_SETS[name]
    p = PHYSICAL
    u = np.array([prims[k] for k in ("+pitch", "+roll", "-pitch", "-roll", "equil")])
    dw = state_derivative(np.zeros((5, 12)), u, p)[:, 9:12]
    delta = prims["+pitch"][0] - prims["+pitch"][1]
    ax = 2 * p.arm_m * delta / p.inertia[0, 0]
    ay = 2 * p.arm_m * delta / p.inertia[1, 1]
    np.testing.assert_allclose(dw, [[-ax, 0, 0], [0, -ay, 0], [ax, 0, 0], [0, ay, 0],
                                    [0, 0, 0]], atol=1e-9 * ax)
    np.testing.assert_allclose(u.sum(axis=1), u[0].sum(), rtol=1e-12)  # same collective


def test_sequence_phase_and_hold():
    c = LieBracketController(eps_s=0.02)  # default phase 1: u+roll first
    assert c.hold_steps == 2 and c.period_steps == 8
    assert c.sequence(9) == ["+roll", "+roll", "-pitch", "-pitch", "-roll", "-roll",
                             "+pitch", "+pitch", "+roll"]
    c0 = LieBracketController(eps_s=0.01, phase=0)
    assert c0.sequence(5) == ["+pitch", "+roll", "-pitch", "-roll", "+pitch"]
    c3 = LieBracketController(eps_s=0.01, order=("+pitch", "equil", "-pitch"), phase=2)
    assert c3.sequence(4) == ["-pitch", "+pitch", "equil", "-pitch"]


def test_act_batches_advances_and_resets():
    c = LieBracketController(eps_s=0.03, primitive_set="text")
    names = c.sequence(10)
    got = [c.act(np.zeros((3, 12))) for _ in range(10)]
    for k, u in enumerate(got):
        assert u.shape == (3, 4)
        np.testing.assert_array_equal(u, np.tile(PRIMITIVE_SETS["text"][names[k]], (3, 1)))
    c.reset()
    np.testing.assert_array_equal(c.act(np.zeros(12)), got[0][:1])


def test_invalid_arguments():
    with pytest.raises(ValueError, match="multiple"):
        LieBracketController(eps_s=0.015)
    with pytest.raises(ValueError, match="not in the primitive set"):
        LieBracketController(order=("+pitch", "+yaw"))
    with pytest.raises(ValueError, match="unknown primitive set"):
        LieBracketController(primitive_set="fast")
    with pytest.raises(ValueError, match="non-negative"):
        LieBracketController(primitive_set={"+pitch": (1, 2, 3)}, order=("+pitch",))
    custom = LieBracketController(primitive_set={"a": (1e-4,) * 4}, order=("a",))
    np.testing.assert_array_equal(custom.act(np.zeros((1, 12))), [[1e-4] * 4])


def test_torque_to_forces_inverts_the_mixing():
    tx, ty = np.array([1e-8, -3e-8]), np.array([2e-8, 5e-9])
    df = torque_to_forces(tx, ty, PAPER.torque_arm_m)
    dw = state_derivative(np.zeros((2, 12)), np.full((2, 4), 0.3e-3) + df, PAPER)
    np.testing.assert_allclose(dw[:, 9] * PAPER.inertia[0, 0], tx, rtol=1e-9)
    np.testing.assert_allclose(dw[:, 10] * PAPER.inertia[1, 1], ty, rtol=1e-9)
    np.testing.assert_allclose(df.sum(axis=1), 0, atol=1e-18)  # no collective change


# ------------------------------------------------------------------ Table II
def test_table_ii_within_5_percent_of_the_paper():
    rows = lt.compare_with_paper(lt.lie_table(PAPER))
    assert [r["eps_s"] for r in rows] == list(lt.TABLE_EPS)
    for r in rows:
        assert r["crashed"]
        assert abs(r["yaw_rate_rel_dev"]) <= 0.05, r
        assert abs(r["stop_time_rel_dev"]) <= 0.05, r
        assert r["within_tolerance"]
    # the established numbers (paper preset, no noise, at rest, phase 1)
    np.testing.assert_allclose([r["yaw_rate_deg_s"] for r in rows],
                               [1.99, 3.96, 5.87, 7.93, 11.93, 13.16], atol=0.006)
    np.testing.assert_allclose([r["stop_time_s"] for r in rows],
                               [7.52, 3.78, 2.51, 1.88, 1.30, 0.94], atol=1e-9)


def test_table_ii_depends_on_starting_phase_at_large_eps():
    by_phase = lt.lie_table_phases(PAPER, (0.01, 0.08))
    p0, p1 = by_phase[0], by_phase[1]
    assert p0[0]["yaw_rate_deg_s"] == pytest.approx(p1[0]["yaw_rate_deg_s"], rel=0.02)
    assert p0[1]["yaw_rate_deg_s"] == pytest.approx(18.17, abs=0.01)
    assert p1[1]["yaw_rate_deg_s"] == pytest.approx(13.16, abs=0.01)
    # phases 2, 3 are the mirror images of 0, 1 (same rate and stop)
    for a, b in ((0, 2), (1, 3)):
        for ra, rb in zip(by_phase[a], by_phase[b], strict=True):
            assert ra["yaw_rate_deg_s"] == pytest.approx(rb["yaw_rate_deg_s"], rel=1e-9)
            assert ra["stop_time_s"] == rb["stop_time_s"]


def test_physical_preset_stops_within_a_tenth_of_a_second():
    rows = lt.lie_table(PHYSICAL)
    assert all(r["crashed"] and r["stop_time_s"] <= 0.1 for r in rows)


def test_lie_table_cli_json():
    from ionocraft.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["lie-table", "--preset", "paper", "--json", "--trials", "0"]) == 0
    rows = json.loads(buf.getvalue())
    assert [r["eps_s"] for r in rows] == list(lt.TABLE_EPS)
    for r, ref in zip(rows, lt.PAPER_TABLE_II, strict=True):
        assert {"eps_s", "yaw_rate_deg_s", "stop_time_s"} <= set(r)
        assert r["yaw_rate_deg_s"] == pytest.approx(ref["yaw_rate_deg_s"], rel=0.05)
        assert r["stop_time_s"] == pytest.approx(ref["stop_time_s"], rel=0.05)


# ------------------------------------------------------------------ crash claim, determinism
def test_crash_rate_is_deterministic_and_seeded():
    kw = {"eps_list": (0.01, 0.08), "n_robots": 20}
    a = lt.crash_rate(PAPER, seed=3, **kw)
    b = lt.crash_rate(PAPER, seed=3, **kw)
    assert a == b
    c = lt.crash_rate(PAPER, seed=4, **kw)
    assert [r["mean_stop_time_s"] for r in a] != [r["mean_stop_time_s"] for r in c]
    assert all(r["noise_std"] == PAPER.noise_std and r["seed"] == 3 for r in a)


def test_crash_rate_row_does_not_depend_on_the_other_eps():
    kw = {"n_robots": 10, "seed": 5}
    alone = lt.crash_rate(PAPER, (0.04,), **kw)[0]
    together = lt.crash_rate(PAPER, (0.01, 0.04, 0.08), **kw)[1]
    assert alone == together


def test_crash_claim_large_eps_n100():
    quiet = lt.crash_rate(PAPER, (0.08,), n_robots=100, seed=0, noise_std=0.0)
    assert all(r["n_crashed"] == 100 for r in quiet)
    noisy = lt.crash_rate(PAPER, (0.08,), n_robots=100, seed=0)
    assert all(r["claim_holds"] for r in noisy)


@pytest.mark.slow
def test_crash_claim_all_eps_n100():
    """Paper: > 90 % of N = 100 trials stop before 1000 steps. Measured (seed 0): holds for
    every eps without noise; with the preset noise sigma = 0.01, eps = 0.01 s gives 85 %."""
    quiet = lt.crash_rate(PAPER, n_robots=100, seed=0, noise_std=0.0)
    assert all(r["claim_holds"] for r in quiet)
    assert [r["n_crashed"] for r in quiet] == [97, 100, 100, 100, 100, 100]
    noisy = lt.crash_rate(PAPER, n_robots=100, seed=0)
    assert all(r["claim_holds"] for r in noisy[1:])
    assert [r["n_crashed"] for r in noisy] == [85, 96, 96, 100, 100, 100]


# ------------------------------------------------------------------ stabilised variant
def test_stabilised_bracket_sustains_yaw_without_crashing():
    eps = (0.08, 0.16)
    rows = lt.stabilised_performance(PAPER, eps, n_robots=1, variation=False)
    for r in rows:
        assert r["crash_fraction"] == 0.0
        assert r["max_attitude_deg"]["max"] < 25
    assert rows[0]["yaw_rate_deg_s"]["mean"] == pytest.approx(1.06, abs=0.02)
    assert rows[1]["yaw_rate_deg_s"]["mean"] == pytest.approx(8.11, abs=0.05)
    assert rows[0]["null_baseline"]["yaw_rate_deg_s"]["max"] < 1e-9
    # open loop, the same eps crashes within 2 s
    assert all(r["stop_time_s"] < 2 for r in lt.lie_table(PAPER, eps))


def test_stabilised_with_variation_is_deterministic_and_bounded():
    kw = {"eps_list": (0.16,), "n_robots": 20, "seed": 1, "variation": True}
    a = lt.stabilised_performance(PAPER, **kw)
    assert a == lt.stabilised_performance(PAPER, **kw)
    assert a[0]["crash_fraction"] == 0.0 and a[0]["yaw_rate_deg_s"]["min"] > 3


def test_stabilised_controller_interface():
    c = StabilisedLieBracketController(eps_s=0.04)
    x = initial_states(PAPER, 4, np.random.default_rng(0), random_attitude=True)
    u = c.act(x)
    assert u.shape == (4, 4) and (u >= 0).all() and (u <= PAPER.max_force_N).all()
    assert c.step_count == 1 and c.sequence(2) == ["+roll", "+roll"]
    c.reset()
    np.testing.assert_array_equal(c.act(x), u)
    # at rest the feedback adds nothing: the first action is the bracket's
    c.reset()
    np.testing.assert_allclose(c.act(np.zeros((1, 12))), [PRIMITIVE_SETS["published"]["+roll"]])


def test_fly_groups_equal_separate_runs():
    """Batching eps values together gives the same flights as one at a time."""
    both = lt.lie_table(PAPER, (0.02, 0.06))
    single = [lt.lie_table(PAPER, (e,))[0] for e in (0.02, 0.06)]
    assert both == single
    robots = RobotBatch.nominal(PAPER, 2)
    flight = lt.fly_groups(PAPER, robots, np.zeros((2, 12)),
                    [(LieBracketController(0.02), 1), (LieBracketController(0.06), 1)])
    np.testing.assert_allclose(flight.flight_time_s, [r["stop_time_s"] for r in single])
