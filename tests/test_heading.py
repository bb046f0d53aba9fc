"""Commanded heading (issue 29): commands, the heading reward, metrics, the controllers that
fly a command, and the fastest-turn yardstick."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ionocraft.control.heading_tracking import MIRROR, HeadingTracking
from ionocraft.control.periodic import PeriodicPattern
from ionocraft.control.stabilised import SIGN_X, SIGN_Y
from ionocraft.heading import HeadingCommand, HeadingController, fastest_turn, flight_metrics
from ionocraft.mbrl import MBRLConfig, PlannerConfig
from ionocraft.params import PHI, PSI, THETA, get_preset
from ionocraft.rewards import (
    PROGRESS_PENALTY,
    HeadingReward,
    get_reward,
    heading_reward,
    wrap_angle,
)
from ionocraft.rollout import Rollout, StopReason
from ionocraft.runtime.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
LIMIT_UNITS = ROOT / "docs" / "results" / "limit_study" / "units"


def _limit(preset: str, window: int) -> SimpleNamespace:
    """A committed yaw-limit unit as the parts fastest_turn reads (no optimisation here)."""
    r = json.loads((LIMIT_UNITS / f"yaw_limit__{preset}__free__substep__L{window}.json")
                   .read_text())["result"]
    p = r["pattern"]
    pattern = PeriodicPattern(np.array(p["startup_N"]), np.array(p["period_N"]),
                              p["control_dt_s"])
    return SimpleNamespace(pattern=pattern, yaw_rate_deg_s=r["yaw_rate_deg_s"],
                           orbit_yaw_rate_deg_s=r["orbit_yaw_rate_deg_s"])


# ------------------------------------------------------------------------------ commands
@pytest.mark.parametrize("spec", ["hold", "step:90", "step:-45@0.5", "staircase:45/2",
                                  "ramp:19.6", "sine:30/4@1"])
def test_command_spec_round_trips(spec: str) -> None:
    c = HeadingCommand.parse(spec)
    assert c.spec == spec and HeadingCommand.parse(c.spec) == c


def test_command_values() -> None:
    t = np.array([0.0, 0.49, 0.5, 1.0, 2.5, 4.5])
    assert np.allclose(HeadingCommand.parse("step:90@0.5").at_deg(t), [0, 0, 90, 90, 90, 90])
    assert np.allclose(HeadingCommand.parse("staircase:45/2").at_deg(t),
                       [45, 45, 45, 45, 90, 135])
    assert np.allclose(HeadingCommand.parse("ramp:10").at_deg(t), 10 * t)
    assert np.allclose(HeadingCommand.parse("sine:30/4").at_deg(t),
                       30 * np.sin(2 * np.pi * t / 4))
    assert np.allclose(HeadingCommand.parse("step:90").at(1.0), math.pi / 2)


def test_command_rates() -> None:
    t = np.array([0.0, 0.5, 1.0, 2.0])
    assert np.allclose(HeadingCommand.parse("ramp:10@0.5").rate_deg_s(t), [0, 10, 10, 10])
    assert np.allclose(HeadingCommand.parse("sine:30/4").rate_deg_s(t),
                       30 * 2 * np.pi / 4 * np.cos(2 * np.pi * t / 4))
    assert np.allclose(HeadingCommand.parse("staircase:45/1").rate_deg_s(t), 0.0)


@pytest.mark.parametrize("spec, message", [
    ("spin:3", "unknown heading command"), ("step", "write it as 'step:A'"),
    ("staircase:45", "staircase:A/T"), ("step:abc", "numbers expected"),
    ("sine:30/0", "period T > 0"), ("step:90@-1", "start must be >= 0"),
    ("ramp:1e9", "beyond"), ("", "spec string")])
def test_bad_commands_are_named(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        HeadingCommand.parse(spec)


# ------------------------------------------------------------------------------ reward
def test_wrap_angle_takes_the_short_way() -> None:
    e = wrap_angle(np.radians(179.0) - np.radians(-179.0))
    assert math.degrees(float(e)) == pytest.approx(-2.0)
    t = wrap_angle(torch.tensor([3 * math.pi, -3 * math.pi + 0.1, 0.2]))
    assert torch.allclose(t, torch.tensor([-math.pi, -math.pi + 0.1, 0.2]), atol=1e-6)


def test_heading_reward_inside_and_outside_the_window() -> None:
    x = np.zeros((3, 12))
    x[:, PSI] = np.radians([80.0, 100.0, 90.0])
    x[2, THETA] = np.radians(25.0)                       # outside the 20 deg window
    r = heading_reward(x, None, math.radians(20), math.radians(90))
    assert r[0] == pytest.approx(-math.radians(10)) and r[1] == pytest.approx(r[0])
    assert r[2] < -PROGRESS_PENALTY                      # any step outside costs more
    rt = heading_reward(torch.as_tensor(x), None, math.radians(20), math.radians(90))
    assert np.allclose(rt.numpy(), r)


def test_heading_reward_is_a_new_object_with_a_settable_target() -> None:
    a, b = get_reward("heading@20"), get_reward("heading@20")
    assert isinstance(a, HeadingReward) and a is not b
    assert a.eta_rad == pytest.approx(math.radians(20)) and a.target_rad == 0.0
    x = np.zeros((1, 12))
    x[0, PSI] = 1.0
    a.target_rad = 1.0
    assert a(x)[0] == pytest.approx(0.0) and b(x)[0] == pytest.approx(-1.0)


# ------------------------------------------------------------------------------ config
def _cfg(**kw: object) -> MBRLConfig:
    return MBRLConfig(n_robots=2, n_trials=1, max_steps=20, **kw)  # type: ignore[arg-type]


def test_config_checks_the_heading_and_its_reward() -> None:
    with pytest.raises(ConfigError, match="heading: a heading command is flown with the "):
        _cfg(heading="step:90")
    with pytest.raises(ConfigError, match="reward: the heading reward needs a command"):
        _cfg(reward="heading@20")
    with pytest.raises(ConfigError, match="heading: unknown heading command"):
        _cfg(heading="spin:3", reward="heading@20")
    c = _cfg(heading="step:90", reward="heading@20")
    assert MBRLConfig.from_dict(c.to_dict()) == c
    assert "heading" not in _cfg().to_dict()             # a yaw-task run's dict as before


# ------------------------------------------------------------------------------ metrics
def _flight(psi_deg: np.ndarray, theta_deg: float = 0.0, crashed: bool = False) -> Rollout:
    n = len(psi_deg) - 1
    states = np.zeros((1, n + 1, 12))
    states[0, :, PSI] = np.radians(psi_deg)
    states[0, :, THETA] = np.radians(theta_deg)
    stop = StopReason.ATTITUDE if crashed else StopReason.TIME_LIMIT
    return Rollout(states, np.zeros((1, n, 4)), np.full((1, n), -1), np.array([n]),
                   np.array([stop]), 0.01, n)


def test_step_metrics_of_a_known_trajectory() -> None:
    t = np.arange(301) * 0.01
    psi = np.minimum(60.0 * t, 93.0)                     # 60 deg/s, then 3 deg past 90
    m = flight_metrics(_flight(psi), "step:90")
    assert m["time_to_tol_s"][0] == pytest.approx(85 / 60, abs=0.011)
    assert m["overshoot_deg"][0] == pytest.approx(3.0, abs=1e-9)
    assert m["settled_rms_deg"][0] == pytest.approx(3.0, abs=1e-9)
    assert m["held"][0] and not m["crashed"][0]


def test_metrics_wrap_and_never_reached() -> None:
    psi = np.full(201, -179.0)                           # 2 deg from +179 across the wrap
    m = flight_metrics(_flight(psi), "step:179")
    assert m["time_to_tol_s"][0] == 0.0 and m["settled_rms_deg"][0] == pytest.approx(2.0)
    m = flight_metrics(_flight(np.zeros(201)), "step:90")
    assert math.isnan(m["time_to_tol_s"][0]) and not m["held"][0]
    m = flight_metrics(_flight(np.zeros(201), 50.0, crashed=True), "hold")
    assert m["crashed"][0] and not m["held"][0] and m["max_attitude_deg"][0] == 50.0


# ------------------------------------------------------------------------------ controllers
class _Recorder:
    def __init__(self) -> None:
        self.reward = get_reward("heading@20")
        self.targets: list[float] = []

    def reset(self) -> None:
        pass

    def plan(self, states: np.ndarray, index: np.ndarray) -> np.ndarray:
        self.targets.append(self.reward.target_rad)
        return np.zeros((len(states), 4))


def test_heading_controller_aims_one_step_ahead() -> None:
    rec = _Recorder()
    ctl = HeadingController(rec, "ramp:100", 0.01)
    for _ in range(3):
        ctl.act(np.zeros((2, 12)), np.arange(2))
    assert np.allclose(np.degrees(rec.targets), [1.0, 2.0, 3.0])
    assert math.degrees(rec.reward.target_rate_rad_s) == pytest.approx(100.0)
    ctl.reset(None)
    ctl.act(np.zeros((2, 12)), np.arange(2))
    assert math.degrees(rec.targets[-1]) == pytest.approx(1.0)
    rec.reward = get_reward("progress@20")
    with pytest.raises(ValueError, match="heading reward"):
        HeadingController(rec, "step:90", 0.01)


def test_mirror_negates_roll_torque_only() -> None:
    f = np.random.default_rng(0).uniform(0, 1, (50, 4))
    assert np.allclose(f[:, MIRROR] @ SIGN_X, -(f @ SIGN_X))
    assert np.allclose(f[:, MIRROR] @ SIGN_Y, f @ SIGN_Y)
    assert np.allclose(f[:, MIRROR].sum(1), f.sum(1))


@pytest.mark.parametrize("target", [30.0, -30.0])
def test_heading_tracking_turns_both_ways_and_stops(target: float) -> None:
    """On the exact model, noise-free: the loop turns towards either sign of the command
    (the mirrored loop for the other way), reaches it and holds it inside the window."""
    from ionocraft.mbrl.controllers import planner_controller
    from ionocraft.models.oracle import TrueDynamics
    from ionocraft.robots import RobotBatch
    from ionocraft.rollout import rollout
    from ionocraft.sim import BatchSimulator

    params = get_preset("paper")
    batch = RobotBatch.nominal(params, 1)
    cfg = MBRLConfig(n_robots=1, n_trials=1, max_steps=400, heading=f"step:{target:g}",
                     reward="heading@20", planner=PlannerConfig(
                         "heading_tracking", 1, 0, {"window_deg": 20.0}))
    ctl = planner_controller(cfg, TrueDynamics(params, batch), [torch.Generator()])
    planner = ctl.planner  # type: ignore[attr-defined]
    assert isinstance(planner, HeadingTracking)
    planner.pattern = _limit("paper", 20).pattern            # skip the optimisation
    fl = rollout(ctl, BatchSimulator(params, batch, noise_std=0.0), np.zeros((1, 12)), 400)
    m = flight_metrics(fl, f"step:{target:g}")
    assert m["time_to_tol_s"][0] < 2.5 and m["held"][0]
    assert abs(math.degrees(fl.states[0, -1, PSI]) - target) < 2.0
    assert np.degrees(np.abs(fl.states[0, :, [THETA, PHI]])).max() < 22.0


def test_fastest_turn_meets_the_limit_arithmetic() -> None:
    """Noise-free, the flown turn reaches 5 deg of 90 when the limit's start-up plus cruise
    says it should, and the brake stops it inside the window (paper, 20 deg)."""
    out = fastest_turn("paper", 20.0, turns_deg=(90.0,), n_flights=2, limit=_limit("paper", 20))
    row = out["turns"][0]
    assert row["noise_free_s"] == pytest.approx(row["ideal_s"], abs=0.05)
    assert row["noise_free_max_attitude_deg"] < 20.5
    assert row["noise_free_overshoot_deg"] < 1.0
    assert row["noisy_reached"] == 2 and row["noisy_crashes"] == 0


def test_packaged_ramps_are_half_the_noise_free_limit() -> None:
    """The reproduction's ramp commands are 50 % of the window's noise-free yaw limit."""
    cfg = tomllib.loads((ROOT / "src" / "ionocraft" / "configs" / "reproduce.toml")
                        .read_text())
    ramps = {r["name"]: r["overrides"] for r in cfg["mbrl"]["runs"] if "overrides" in r
             and "ramp" in r["overrides"].get("heading", "")}
    assert ramps
    for name, o in ramps.items():
        limit = _limit(o.get("preset", "paper"), 20).yaw_rate_deg_s
        rate = HeadingCommand.parse(o["heading"]).amplitude_deg
        assert rate == pytest.approx(0.5 * limit, rel=0.005), name


# ------------------------------------------------------------------------------ command frame
def test_command_frame_hands_on_the_error_to_the_command() -> None:
    from ionocraft.heading import CommandFrame

    seen: list[np.ndarray] = []

    class Inner:
        name = "inner"

        def reset(self, index: object = None) -> None:
            pass

        def act(self, states: np.ndarray, index: np.ndarray) -> np.ndarray:
            seen.append(states.copy())
            return np.zeros((len(states), 4))

    frame = CommandFrame(Inner(), "ramp:100", 0.01)
    x = np.zeros((2, 12))
    x[:, PSI] = np.radians([0.0, 179.0])
    frame.reset(None)
    frame.act(x, np.arange(2))
    frame.act(x, np.arange(2))
    # psi* one step ahead: 1 deg, then 2 deg; the error wraps (179 - 2 = 177, not -183)
    assert np.allclose(np.degrees(seen[0][:, PSI]), [-1.0, 178.0])
    assert np.allclose(np.degrees(seen[1][:, PSI]), [-2.0, 177.0])
    assert np.degrees(x[0, PSI]) == 0.0                       # the caller's states untouched
    assert np.allclose(seen[0][:, THETA], 0.0)


def test_student_heading_input_and_its_file(tmp_path: Path) -> None:
    """A heading student sees psi* - psi after the body rates; its file says so, and a file
    without the entry (an older student) loads as one without the heading input."""
    import json as _json

    from ionocraft.distill.student import ActionScale, StudentNet, StudentPolicy, observe

    x = np.zeros((1, 12))
    x[0, PSI] = np.radians(-30.0)          # in the command frame: 30 deg short of psi*
    assert observe(x, None, heading=True).shape == (1, 6)
    assert math.degrees(observe(x, None, heading=True)[0, 5]) == pytest.approx(30.0)
    net = StudentNet(6 + 8, (8,), torch.Generator().manual_seed(0))
    pol = StudentPolicy.from_net(net, last_actions=2, scale=ActionScale(0.0, 7.5e-4),
                                 control_dt_s=0.01, heading_input=True)
    assert pol.observation_names[5] == "heading_error" and pol.n_obs == 14
    back = StudentPolicy.load(pol.save(tmp_path / "h.policy.safetensors"))
    assert back.heading_input and back.n_obs == 14
    plain = StudentPolicy.from_net(StudentNet(5 + 8, (8,), torch.Generator().manual_seed(0)),
                                   last_actions=2, scale=ActionScale(0.0, 7.5e-4),
                                   control_dt_s=0.01)
    from safetensors.numpy import save

    meta = plain.describe()
    meta.pop("heading_input")                                   # as an older file
    (tmp_path / "old.policy.safetensors").write_bytes(save(
        {k: np.ascontiguousarray(v) for k, v in plain.tensors().items()},
        metadata={"ionocraft": _json.dumps(meta)}))
    old = StudentPolicy.load(tmp_path / "old.policy.safetensors")
    assert not old.heading_input and old.n_obs == 13


def test_overshoot_of_a_half_turn_taken_the_other_way() -> None:
    """A 180 deg step reached the negative way round (0 -> -178 deg) has not overshot."""
    t = np.arange(301) * 0.01
    m = flight_metrics(_flight(np.maximum(-60.0 * t, -178.0)), "step:180")
    assert m["time_to_tol_s"][0] == pytest.approx(175 / 60, abs=0.011)
    assert m["overshoot_deg"][0] == 0.0
    t = np.arange(401) * 0.01
    m = flight_metrics(_flight(np.maximum(-60.0 * t, -183.0)), "step:180")  # 3 deg past
    assert m["overshoot_deg"][0] == pytest.approx(3.0, abs=1e-6)


def test_a_heading_runs_console_line() -> None:
    """`ionocraft mbrl --heading` prints each trial's and reference's heading measures."""
    import io

    from rich.console import Console

    from ionocraft.commands.mbrl import _progress_printer
    from ionocraft.heading.metrics import records_line

    rows = [{"heading_time_to_tol_s": t, "heading_settled_rms_deg": 2.0, "heading_held": h,
             "crashed": c} for t, h, c in ((1.0, 1.0, False), (3.0, 0.0, False),
                                           (float("nan"), 0.0, True))]
    line = records_line(rows)
    assert line == ("heading: median time to 5 deg 2.00 s (2/3 arrived), median settled RMS "
                    "2.00 deg, held 33 %, crashed 1/3")
    buf = io.StringIO()
    show = _progress_printer(Console(file=buf, width=200))
    show("reference", {"kind": "oracle", "heading": line, "summary": [
        {"controller": "oracle", "trial": 1, "n": 3, "median": 5.0, "max": 6.0,
         "crash_rate": 0.0}]})
    assert "reference oracle" in buf.getvalue() and line in buf.getvalue()
