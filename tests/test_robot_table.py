"""The robot table: overrides of a preset's parameters in an MBRL config, a reproduction
config, the CLI and the envs, checked key by key and carried into config.json and the units'
fingerprints."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

from conftest import tiny_mbrl_config
from ionocraft.env import ENV_ID, IonocraftEnv, IonocraftHeadingEnv, IonocraftVectorEnv
from ionocraft.mbrl import MBRLConfig, build_robots, run_mbrl
from ionocraft.params import TABLE_I, check_robot_overrides, get_preset, robot_params
from ionocraft.runtime.config import ConfigError

pytestmark = pytest.mark.usefixtures("one_torch_thread")

OFF_CENTRE = {"inertia_set": "imu_5mm_x_error"}


def tiny(**kw):
    """Trial 0 only (random actions): 2 robots x 30 steps."""
    return tiny_mbrl_config(**{"n_trials": 0, "max_steps": 30, "random_steps": 30, **kw})


def test_the_table_changes_the_robot_the_simulator_flies():
    nominal, moved = tiny(), tiny(robot=OFF_CENTRE)
    assert moved.params.inertia_kg_m2 == TABLE_I["imu_5mm_x_error"].inertia_kg_m2
    assert moved.params.mass_kg == nominal.params.mass_kg  # inertia_set swaps inertia only
    np.testing.assert_allclose(build_robots(moved).inertia[0],
                               np.array(TABLE_I["imu_5mm_x_error"].inertia_kg_m2))
    a, b = run_mbrl(nominal), run_mbrl(moved)
    assert a.flights[0].states.shape == b.flights[0].states.shape
    assert not np.array_equal(a.flights[0].states, b.flights[0].states)
    heavy = run_mbrl(tiny(robot={"mass_kg": 6e-5}))
    assert build_robots(heavy.config).mass_kg.tolist() == [6e-5, 6e-5]
    assert not np.array_equal(a.flights[0].states, heavy.flights[0].states)


def test_a_beta_spread_reaches_the_robots_drawn_under_variation():
    plain = build_robots(tiny(condition="variation"))
    spread = build_robots(tiny(condition="variation", robot={"beta_spread": 0.2}))
    assert np.all(plain.beta == 0.6)
    assert not np.allclose(spread.beta, 0.6)
    assert np.all(np.abs(spread.beta / 0.6 - 1) <= 0.2)


@pytest.mark.parametrize("robot, named", [
    ({"mass": 6e-5}, "robot.mass"),
    ({"beta": [0.6, 0.6, 0.6]}, "robot.beta: expected 4 values, got 3"),
    ({"mass_kg": math.nan}, "robot.mass_kg: must be a finite number"),
    ({"mass_kg": -1.0}, "robot.mass_kg"),
    ({"max_steps": 1.5}, "robot.max_steps: expected an integer"),
    ({"lever_arm_applied_twice": 1}, "robot.lever_arm_applied_twice: expected true/false"),
    ({"integrator": "rk5"}, "robot.integrator: must be one of"),
    ({"inertia_set": "imu_top"}, "robot.inertia_set: must be one of"),
    ({"inertia_set": "imu_center", "inertia_kg_m2": TABLE_I["no_imu"].inertia_kg_m2},
     "not both"),
    ({"name": "mine"}, "robot.name"),
    ("heavy", "robot: expected a table"),
])
def test_bad_keys_and_values_are_named(robot, named):
    with pytest.raises(ConfigError, match=named.replace("[", r"\[")):
        MBRLConfig(robot=robot)
    with pytest.raises(ConfigError, match=named.replace("[", r"\[")):
        MBRLConfig.from_dict({"robot": robot})


def test_noise_is_set_in_one_place_only():
    assert MBRLConfig(robot={"noise_std": 0.0}).params.noise_std == 0.0
    assert MBRLConfig(noise_std=0.02).params.noise_std == 0.02
    with pytest.raises(ConfigError, match="robot.noise_std"):
        MBRLConfig(noise_std=0.0, robot={"noise_std": 0.0})


def test_the_table_round_trips_through_json():
    c = MBRLConfig(robot={"inertia_set": "imu_5mm_x_error", "beta": [0.6, 0.6, 0.5, 0.6],
                          "mass_kg": 6e-5, "max_steps": 500, "beta_spread": 0.1})
    assert c.robot["beta"] == (0.6, 0.6, 0.5, 0.6)  # lists become the field's tuples
    back = MBRLConfig.from_dict(json.loads(json.dumps(c.to_dict())))
    assert back == c
    assert back.params == c.params


def test_an_empty_table_leaves_the_dicts_and_fingerprints_as_before():
    """A config without a robot table has no ``robot`` key (so the packaged reproduction
    units' fingerprints are those of before); a table changes the fingerprint."""
    from ionocraft.experiments.reproduce import build_units
    from ionocraft.experiments.reproduce_config import load_config
    from ionocraft.runtime.runner import Unit, unit_fingerprint

    assert "robot" not in MBRLConfig().to_dict()
    assert MBRLConfig.from_dict({"robot": {}}) == MBRLConfig()
    units = build_units(load_config(beyond=True))
    mbrl = [u for u in units if u.key.startswith("mbrl/")]
    assert mbrl and all("robot" not in u.kwargs["config"] for u in mbrl)
    u = mbrl[0]
    moved = Unit(u.key, u.fn, {**u.kwargs, "config": MBRLConfig.from_dict(
        {**u.kwargs["config"], "robot": OFF_CENTRE}).to_dict()})
    assert unit_fingerprint(moved) != unit_fingerprint(u)


def test_a_reproduction_config_file_takes_the_table(tmp_path):
    from ionocraft.experiments.reproduce import build_units
    from ionocraft.experiments.reproduce_config import load_config

    path = tmp_path / "robot.toml"
    path.write_text('[mbrl.base.robot]\nbeta_spread = 0.1\n\n'
                    '[[mbrl.runs]]\nname = "imu_off_centre"\n'
                    'overrides = { robot = { inertia_set = "imu_5mm_x_error" } }\n\n'
                    '[[distill.teachers]]\nname = "heavy"\n'
                    'teacher = { robot = { mass_kg = 6e-5 } }\n')
    units = {u.key: u for u in build_units(load_config(path=path, beyond=True))}
    assert units["mbrl/imu_off_centre/nominal/seed0"].kwargs["config"]["robot"] == {
        "beta_spread": 0.1, "inertia_set": "imu_5mm_x_error"}
    assert units["mbrl/learning_curve/nominal/seed0"].kwargs["config"]["robot"] == {
        "beta_spread": 0.1}
    teacher = units["distill/heavy/nominal/seed0"].kwargs["settings"]["teacher"]
    assert teacher["robot"] == {"mass_kg": 6e-5}
    path.write_text('[mbrl.base.robot]\nbeta = [0.6, 0.6]\n')
    with pytest.raises(ConfigError, match=r"robot.beta: expected 4 values"):
        build_units(load_config(path=path))


def test_the_cli_sets_robot_keys(capsys):
    from ionocraft.cli import main

    assert main(["mbrl", "--set", "robot.mass_kg=6e-5", "--set",
                 "robot.inertia_set=imu_5mm_x_error", "--print-config"]) == 0
    out = capsys.readouterr().out
    printed = json.loads(out[out.index("{"):])
    assert printed["robot"] == {"mass_kg": 6e-5, "inertia_set": "imu_5mm_x_error"}
    assert main(["mbrl", "--set", "robot.mass=6e-5", "--print-config"]) == 2
    assert "robot.mass" in capsys.readouterr().err


def test_config_json_carries_the_table_and_a_resume_with_another_is_refused(tmp_path):
    from ionocraft.experiments.mbrl import run_experiment

    cfg = tiny(robot=OFF_CENTRE)
    out = run_experiment(cfg, tmp_path / "run", references=[])
    saved = json.loads((out / "config.json").read_text())
    assert saved["mbrl"]["robot"] == OFF_CENTRE
    assert saved["params"]["inertia_kg_m2"][0][0] == pytest.approx(2.262e-9)
    with pytest.raises(ValueError, match="different configuration"):
        run_experiment(cfg.with_(robot={"mass_kg": 6e-5}), out, references=[], resume=True)


def test_the_envs_take_the_table_and_refuse_unknown_keys():
    env = IonocraftEnv(robot=OFF_CENTRE, noise_std=0.0)
    assert env.params.inertia_kg_m2 == TABLE_I["imu_5mm_x_error"].inertia_kg_m2
    plain = IonocraftEnv(noise_std=0.0)
    u = np.array([0.2e-3, 0.1e-3, 0.15e-3, 0.12e-3])
    (x0, _), (y0, _) = env.reset(seed=0), plain.reset(seed=0)
    for _ in range(10):
        x0 = env.step(u)[0]
        y0 = plain.step(u)[0]
    assert not np.allclose(x0, y0)
    made = gym.make(ENV_ID, robot={"mass_kg": np.float64(6e-5)})
    assert made.unwrapped.params.mass_kg == 6e-5
    vec = IonocraftVectorEnv(2, robot={"beta_spread": 0.1}, variation=True)
    assert vec.params.beta_spread == 0.1
    assert IonocraftHeadingEnv(robot=OFF_CENTRE).flight.params.inertia_kg_m2 == (
        env.params.inertia_kg_m2)
    for bad, named in (({"mass": 6e-5}, "robot.mass"), ({"beta": (1.0, 2.0)}, "robot.beta")):
        with pytest.raises(ValueError, match=named):
            IonocraftEnv(robot=bad)
        with pytest.raises(ValueError, match=named):
            IonocraftVectorEnv(2, robot=bad)


def test_the_checker_is_the_one_behind_every_table():
    assert check_robot_overrides({"mass_kg": 6e-5, "max_steps": np.int64(10)}) == {
        "mass_kg": 6e-5, "max_steps": 10}
    assert robot_params("physical", {}) is get_preset("physical")
    with pytest.raises(ConfigError, match=r"env\.robot\.gap"):
        check_robot_overrides({"gap": 1.0}, "env.robot")
    with pytest.raises(ConfigError, match="robot.planner_force_range_N"):
        robot_params("paper", {"planner_force_range_N": (0.0, 1.0)})
