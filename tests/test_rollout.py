"""The one rollout engine: it reproduces the flights of the loops it replaced, bit for bit,
stops a robot at the Euler singularity in every experiment, and keeps robots independent."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ionocraft.experiments import lie_table as lt
from ionocraft.mbrl import (
    ConstantController,
    MBRLConfig,
    PlannerConfig,
    RandomController,
    fly_robots,
    run_mbrl,
    run_reference,
)
from ionocraft.models import PAPER_TRAIN, TrainConfig, Transitions
from ionocraft.params import get_preset
from ionocraft.robots import RobotBatch
from ionocraft.rollout import GroupPolicy, Policy, Rollout, StopReason, rollout
from ionocraft.sim import BatchSimulator

DATA = Path(__file__).parent / "data"


def test_mbrl_flights_equal_those_of_the_per_robot_loop_bit_for_bit():
    """reference_flights.npz was written by the loop that stepped one single-robot simulator
    per robot (commit 7663b8a); the batched loop must give the same flights exactly."""
    ref = np.load(DATA / "reference_flights.npz")
    cfg = MBRLConfig(n_robots=3, n_trials=1, max_steps=60, condition="variation",
                     planner=PlannerConfig(n_candidates=40),
                     train=TrainConfig(**{**PAPER_TRAIN.to_dict(), "epochs": 2,
                                          "betas": (0.9, 0.999)}))
    run = run_mbrl(cfg)
    for k, f in enumerate(run.flights):
        np.testing.assert_array_equal(f.states, ref[f"mbrl_trial{k}_states"])
        np.testing.assert_array_equal(f.actions, ref[f"mbrl_trial{k}_actions"])
        np.testing.assert_array_equal(f.steps, ref[f"mbrl_trial{k}_steps"])
    _, fls = run_reference("hover", cfg.with_(max_steps=300), [1])
    np.testing.assert_array_equal(fls[0].states, ref["hover_states"])


def test_lie_table_experiments_equal_the_old_loop():
    """reference_lie_table.json: Table II (both presets), the crash claim with noise and the
    stabilised bracket, computed by the loop that parked stopped robots (commit 9fde0a5)."""
    want = json.loads((DATA / "reference_lie_table.json").read_text())
    got = {
        "table_paper": lt.lie_table_phases(get_preset("paper"), (0.02, 0.08), phases=(0, 1)),
        "table_physical": lt.lie_table_phases(get_preset("physical"), (0.01, 0.04),
                                              phases=(0,)),
        "crash_paper": lt.crash_rate(get_preset("paper"), (0.02, 0.08), n_robots=12,
                                     noise_std=0.01, seed=1),
        "crash_physical": lt.crash_rate(get_preset("physical"), (0.01, 0.04), n_robots=12,
                                        noise_std=0.01, seed=1),
        "stab_paper": lt.stabilised_performance(get_preset("paper"), (0.04, 0.12), n_robots=8,
                                                noise_std=0.01, max_steps=400),
    }
    assert json.loads(json.dumps(got, sort_keys=True, default=float)) == want


def _tumbling_start(n: int) -> np.ndarray:
    x0 = np.zeros((n, 12))
    x0[1, 4] = math.radians(44.0)
    x0[1, 10] = 300.0  # rad/s: pitch passes 90 deg within one 10 ms step
    return x0


def test_singularity_is_a_stop_reason_in_mbrl_flights():
    p = get_preset("physical")
    fl = fly_robots(ConstantController([p.hover_force_N] * 4), p, RobotBatch.nominal(p, 3),
             _tumbling_start(3), None, 50, noise_std=0.0)
    assert fl.stop.tolist() == [StopReason.TIME_LIMIT, StopReason.SINGULAR,
                                StopReason.TIME_LIMIT]
    assert fl.crashed.tolist() == [False, True, False]
    assert fl.steps.tolist() == [50, 1, 50]
    assert fl.max_attitude_rad[1] >= math.pi / 2
    assert np.isfinite(fl.yaw_rate_deg_s).all()
    data = Transitions.from_rollout(fl, 1)
    assert len(data) <= 1 and np.isfinite(data.next_states).all()


def test_singularity_is_a_stop_reason_in_lie_table_flights():
    p = get_preset("physical")
    ctrl = lt.LieBracketController(0.04, control_dt_s=p.control_dt_s)
    fl = lt.fly_groups(p, RobotBatch.nominal(p, 3), _tumbling_start(3), [(ctrl, 3)], max_steps=20)
    assert fl.stop[1] == StopReason.SINGULAR and fl.steps[1] == 1
    assert bool(fl.crashed[1])


def test_a_robot_flies_the_same_alone_or_in_a_batch():
    p = get_preset("paper")
    robots = RobotBatch.sample(p, 4, np.random.default_rng(2))
    x0 = np.zeros((4, 12))

    def gens(ids):
        return [np.random.default_rng(100 + r) for r in ids]

    def acts(ids):
        return RandomController(0.0, 7.5e-4, [np.random.default_rng(200 + r) for r in ids])

    batch = fly_robots(acts(range(4)), p, robots, x0, gens(range(4)), 400)
    for r in range(4):
        alone = fly_robots(acts([r]), p, robots.subset(np.array([r])), x0[r:r + 1], gens([r]), 400)
        np.testing.assert_array_equal(alone.states[0], batch.states[r])
        assert alone.stop[0] == batch.stop[r]


def test_rollout_record_metrics_and_round_trip():
    p = get_preset("paper")
    sim = BatchSimulator(p, RobotBatch.nominal(p, 2), noise_std=0.0)
    hover = ConstantController([p.hover_force_N] * 4)
    assert isinstance(hover, Policy)
    fl = rollout(hover, sim, np.zeros((2, 12)), 30)
    assert (fl.stop == StopReason.TIME_LIMIT).all() and fl.max_steps == 30
    np.testing.assert_allclose(fl.flight_time_s, 0.3)
    m = fl.metrics()
    assert set(m) >= {"yaw_rate_deg_s", "published_metric_deg_s", "flight_time_s", "crashed"}
    again = Rollout.from_arrays(fl.to_arrays())
    np.testing.assert_array_equal(again.states, fl.states)
    assert again.stop.tolist() == fl.stop.tolist() and again.max_steps == 30
    old = {k: v for k, v in fl.to_arrays().items() if k not in ("stop", "max_steps",
                                                                   "control_dt_s")}
    assert Rollout.from_arrays(old).stop.tolist() == [StopReason.TIME_LIMIT] * 2
    with pytest.raises(ValueError, match="max_steps"):
        rollout(hover, sim, np.zeros((2, 12)), 0)


def test_group_policy_calls_each_group_once_per_step_with_its_robots():
    calls = []

    class Recorder:
        def __init__(self, tag):
            self.tag = tag

        def reset(self):
            calls.append((self.tag, "reset"))

        def act(self, states):
            calls.append((self.tag, len(states)))
            return np.zeros((len(states), 4))

    pol = GroupPolicy([(Recorder("a"), 2), (Recorder("b"), 3)])
    pol.reset()
    out = pol.act(np.zeros((3, 12)), np.array([1, 2, 4]))
    assert out.shape == (3, 4)
    assert calls == [("a", "reset"), ("b", "reset"), ("a", 1), ("b", 2)]


def test_block_noise_is_independent_of_other_blocks():
    p = get_preset("paper")
    x0 = np.zeros((5, 12))
    u = np.full((5, 4), p.hover_force_N)

    def sim(blocks, seeds):
        s = BatchSimulator(p, RobotBatch.nominal(p, sum(blocks)), noise_std=0.01,
                           rng=[np.random.default_rng(k) for k in seeds], noise_blocks=blocks)
        s.reset(x0[: sum(blocks)])
        return s

    both = sim([2, 3], [7, 8])
    first = sim([2], [7])
    for _ in range(5):
        a = both.step(u).copy()
        b = first.step(u[:2])
        np.testing.assert_array_equal(a[:2], b)
    with pytest.raises(ValueError, match="noise block"):
        BatchSimulator(p, RobotBatch.nominal(p, 5), noise_std=0.01,
                       rng=[np.random.default_rng(0)], noise_blocks=[2])


def test_rollouts_join_in_order_and_refuse_different_lengths():
    from ionocraft.rollout import Rollout

    def part(r, t, plan_ms, fill, flown=None):
        return Rollout(np.full((r, t + 1, 12), fill), np.full((r, t, 4), fill),
                       np.zeros((r, t), dtype=np.int64), np.full(r, t if flown is None
                                                                 else flown),
                       np.zeros(r, np.int64), 0.01, t, plan_ms)

    both = Rollout.concat([part(2, 5, 1.0, 0.0), part(1, 5, 4.0, 1.0, flown=2)])
    # plan_ms is per robot-step: (10 x 1.0 + 2 x 4.0) / 12
    assert both.n_robots == 3 and both.plan_ms == pytest.approx(1.5)
    assert both.states[2].min() == 1.0 and both.states[:2].max() == 0.0
    with pytest.raises(ValueError, match="differ in max_steps"):
        Rollout.concat([part(1, 5, 1.0, 0.0), part(1, 6, 1.0, 0.0)])
