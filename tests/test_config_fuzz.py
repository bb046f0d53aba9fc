"""Config fuzz: every MBRL key x wrong type / NaN / negative / huge is a ConfigError naming
the key (never a traceback of another type, never silently accepted), and the probes of
issue 15 item 6 one by one -- through MBRLConfig.from_dict, the reproduce TOML and the CLI."""

import dataclasses
import json
import math
import re

import pytest

from ionocraft.mbrl import MBRLConfig, PlannerConfig
from ionocraft.models import ModelConfig, TrainConfig
from ionocraft.runtime.config import ConfigError

TOP = [f.name for f in dataclasses.fields(MBRLConfig)]
NESTED = ([f"planner.{f.name}" for f in dataclasses.fields(PlannerConfig)]
          + [f"model.{f.name}" for f in dataclasses.fields(ModelConfig)]
          + [f"train.{f.name}" for f in dataclasses.fields(TrainConfig)])
KEYS = TOP + NESTED
BAD = {"wrong_type": "x", "wrong_type_table": {"a": 1}, "nan": math.nan, "negative": -1,
       "huge": 2**64, "huge_float": 1e300, "bool": True}
ACCEPTED = {
    ("model.init_min_logvar", "negative"),  # -1 < the published max (+1): a valid bound
    ("oracle", "bool"), ("model.sample", "bool"), ("train.bootstrap", "bool"),
    ("train.drop_final_transition", "bool"),  # true is a valid value of a boolean
}
"""(key, kind) pairs that are valid values, not probes that must fail."""
STRING_KEYS = {"preset", "condition", "reward", "profile", "device", "planner.name",
               "planner.primitives", "model.activation", "model.propagation", "model.angles",
               "model.init", "model.state_scaling", "model.action_scaling",
               "model.target_scaling", "train.loss"}


def _nest(key, value):
    head, _, leaf = key.partition(".")
    return {head: {leaf: value}} if leaf else {key: value}


def _cases():
    for key in KEYS:
        for kind, value in BAD.items():
            if kind == "wrong_type" and key in STRING_KEYS:
                value = 3  # a number where a name belongs
            if kind == "wrong_type" and key in ("model.inputs", "model.targets"):
                value = "no_such_set"
            yield key, kind, value


@pytest.mark.parametrize("key, kind, value", list(_cases()),
                         ids=[f"{k}-{kind}" for k, kind, _ in _cases()])
def test_every_key_rejects_bad_values_naming_the_key(key, kind, value):
    data = _nest(key, value)
    try:
        MBRLConfig.from_dict(data)
    except ConfigError as exc:
        leaf = key.rsplit(".", 1)[-1]
        assert leaf in str(exc), f"{key} = {value!r}: the error does not name {leaf!r}: {exc}"
        return
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{key} = {value!r}: {type(exc).__name__}, not ConfigError: {exc}")
    assert (key, kind) in ACCEPTED, f"{key} = {value!r} was silently accepted"


@pytest.mark.parametrize("planner", ["cem", "mppi", "random", "constrained"])
def test_planner_options_are_checked_up_front(planner):
    defaults = PlannerConfig.option_defaults(planner)
    with pytest.raises(ConfigError, match=r"unknown option\(s\) \['no_such_option'\]"):
        MBRLConfig.from_dict({"planner": {"name": planner,
                                          "options": {"no_such_option": 1}}})
    for name, default in defaults.items():
        for bad in ("x", math.nan, -1, 2**64, [1]):
            if isinstance(default, str) and isinstance(bad, str):
                bad = 7
            if bad == -1 and isinstance(default, bool):
                bad = "yes"
            try:
                MBRLConfig.from_dict({"planner": {"name": planner, "options": {name: bad}}})
            except ConfigError as exc:
                assert name in str(exc), (name, bad, str(exc))
            except Exception as exc:  # noqa: BLE001
                pytest.fail(f"{planner} option {name} = {bad!r}: {type(exc).__name__}: {exc}")
            else:
                pytest.fail(f"{planner} option {name} = {bad!r} was accepted")
    assert MBRLConfig.from_dict({"planner": {"name": planner}}).planner.name == planner


def test_option_names_follow_the_planner_signatures():
    """The options allowed are exactly the planner classes' keyword arguments that the MBRL
    code does not set itself (so the check follows the planners when they change)."""
    import inspect

    for name in ("random", "constrained", "cem", "mppi"):
        params = inspect.signature(PlannerConfig.planner_class(name).__init__).parameters
        kw = {k for k, p in params.items() if p.default is not p.empty}
        assert set(PlannerConfig.option_defaults(name)) == kw - set(PlannerConfig.SET_BY_MBRL)
    assert {"iterations", "n_elites"} <= set(PlannerConfig.option_defaults("cem"))
    assert {"iterations", "temperature"} <= set(PlannerConfig.option_defaults("mppi"))


@pytest.mark.parametrize("data, message", [
    ({"n_robots": True}, "n_robots: expected an integer, got True"),
    ({"noise_std": [math.nan]}, "noise_std: expected a number"),
    ({"noise_std": math.nan}, "noise_std: must be a finite number"),
    ({"n_robots": 2.5}, "n_robots: expected an integer, got 2.5"),
    ({"planner": 5}, "planner: expected a table"),
    ({"planner": {"name": "cem", "options": {"n_elite": 3}}}, r"unknown option\(s\) \['n_elite'\]"),
    ({"planner": {"name": "random", "options": {"iterations": 3}}}, "takes no options"),
    ({"planner": {"name": "cem", "n_candidates": 5}}, "n_elites"),
    ({"device": "gpu"}, "device: must be 'cpu', 'cuda' or 'cuda:N'"),
    ({"seed": -1}, r"seed: must lie in \[0, "),
    ({"n_robots": 10**12}, r"n_robots: must lie in \[1, 100_000\]"),
    ({"max_steps": 10**12}, "max_steps: must lie in"),
    ({"planner": {"n_candidates": 10**12}}, "planner.n_candidates: must lie in"),
    ({"model": {"hidden": 10**9}}, "model.hidden: must lie in"),
    ({"model": {"inputs": "everything"}}, "model.inputs"),
    ({"train": {"weight_decay": math.nan}}, "train.weight_decay: must be a finite number"),
    ({"train": {"lr": math.inf}}, "train.lr"),
    ({"planner": {"force_range_N": [1e-3, 0.0]}}, "force_range_N: low must be below high"),
    ({"planner": {"name": "constrained", "n_candidates": 0, "horizon": 12}}, "n_candidates"),
    ({"robots": 3}, r"unknown MBRL config key\(s\) \['robots'\]"),
    ({"model": {"hiden": 3}}, r"unknown key\(s\) \['hiden'\] in \[model\]"),
    ({"profile": "fancy"}, "profile: unknown model profile 'fancy'"),
])
def test_issue_probes(data, message):
    with pytest.raises(ConfigError, match=message):
        MBRLConfig.from_dict(data)


def test_direct_construction_is_checked_too():
    for kwargs, message in (({"n_robots": True}, "n_robots: expected an integer"),
                            ({"noise_std": math.nan}, "noise_std"),
                            ({"planner": {"name": "cem"}}, "planner: expected a PlannerConfig"),
                            ({"seed": -1}, "seed")):
        with pytest.raises(ConfigError, match=message):
            MBRLConfig(**kwargs)
    with pytest.raises(ConfigError, match="planner.horizon"):
        PlannerConfig("random", horizon=True)


def test_semantics_kept():
    """Partial model/train tables merge onto the profile's defaults; refly_jump_deg None
    resolves per preset; config.json round trips."""
    cfg = MBRLConfig.from_dict({"profile": "published", "model": {"hidden": 16},
                                "train": {"epochs": 2}})
    pub = MBRLConfig()
    assert cfg.model == dataclasses.replace(pub.model, hidden=16)
    assert cfg.train == dataclasses.replace(pub.train, epochs=2)
    assert MBRLConfig.from_dict({"profile": "full_state", "model": {"hidden": 8}}).model == (
        ModelConfig(hidden=8))
    assert pub.refly_jump_deg == 5.0 and MBRLConfig(preset="physical").refly_jump_deg == 0.0
    assert MBRLConfig.from_dict({"refly_jump_deg": None}).refly_jump_deg == 5.0
    for c in (pub, cfg, MBRLConfig.from_dict({"planner": {"name": "cem", "options": {
            "iterations": 3}, "force_range_N": [0, 5e-4]}, "noise_std": 0})):
        assert MBRLConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_device_and_memory_are_checked_before_a_run(tmp_path, monkeypatch):
    import torch

    from ionocraft.experiments.mbrl import run_experiment

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfg = MBRLConfig(device="cuda:99", n_robots=1, n_trials=0, max_steps=2)
    with pytest.raises(ConfigError, match=r"device: 'cuda:99' is not available here"):
        run_experiment(cfg, tmp_path / "gpu", references=[])
    assert not (tmp_path / "gpu").exists()  # nothing written
    big = MBRLConfig(n_robots=100_000, n_trials=100, max_steps=100_000)
    assert big.memory_estimate_bytes() > 2**40
    with pytest.raises(ConfigError, match="GiB of memory"):
        run_experiment(big, tmp_path / "big", references=[])
    assert not (tmp_path / "big").exists()
    from ionocraft.runtime.resources import Resources

    big.check_runnable(Resources.resolve(memory_limit_gb=0))  # overridable: 0 = no check
    monkeypatch.setenv("IONOCRAFT_MEMORY_LIMIT_GB", "0.5")
    with pytest.raises(ConfigError, match="more than the 0.5 GiB"):
        MBRLConfig().check_runnable(Resources.resolve())
    monkeypatch.setenv("IONOCRAFT_MEMORY_LIMIT_GB", "lots")
    with pytest.raises(ConfigError, match="IONOCRAFT_MEMORY_LIMIT_GB"):
        Resources.resolve()


@pytest.mark.parametrize("text, message", [
    ("[mbrl.base]\nn_robots = true\n", "n_robots: expected an integer"),
    ("[mbrl.base]\nnoise_std = [nan]\n", "noise_std: expected a number"),
    ("[mbrl.base]\nnoise_std = nan\n", "noise_std: must be a finite number"),
    ("[mbrl]\nreference_trials = -3\n", r"mbrl.reference_trials: must lie in \[1, "),
    ("[mbrl.base]\nn_robots = 2.5\n", "n_robots: expected an integer"),
    ("[mbrl.base]\nplanner = 5\n", "planner: expected a table"),
    ("[mbrl.base.planner]\nname = 'cem'\noptions = { n_elite = 3 }\n", "n_elite"),
    ("[mbrl.base]\nseed = -1\n", "mbrl.base.seed: not allowed"),
    ("[[mbrl.runs]]\nname = 'x'\nseeds = [-1]\n", "seed: must lie in"),
    ("[[mbrl.runs]]\nname = 'x'\noverrides = { condition = 'nominal' }\n",
     r"mbrl.runs\[x\].overrides.condition: not allowed"),
    ("[mbrl.base]\nn_robots = 1000000000000\n", "n_robots: must lie in"),
    ("[mbrl]\nreferences = ['hover', 'hover']\n", "mbrl.references"),
    ("quick = 3\n", "quick: expected a table"),
])
def test_reproduce_toml_probes(tmp_path, text, message):
    from ionocraft.experiments.reproduce_config import load_config

    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(path=p)


def test_bad_config_files_name_the_file(tmp_path):
    from ionocraft.experiments.reproduce_config import load_config

    for name, data in (("latin1.toml", "seed = 'caf\xe9'\n".encode("latin-1")),
                       ("cut.toml", b"[mbrl.base]\nn_robots = ")):
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(ConfigError, match=name):
            load_config(path=p)
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(path=tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(path=tmp_path)


def test_cli_probes_give_clean_errors(tmp_path, capsys):
    from ionocraft.cli import main

    base = ["mbrl", "--robots", "1", "--trials", "0", "--steps", "2", "--references", "",
            "--out", str(tmp_path / "run")]
    for extra, message in ((["--device", "cuda:99"], "device"),
                           (["--device", "tpu"], "device"),
                           (["--planner-option", "n_elites=3"], "n_elites"),
                           (["--planner", "cem", "--planner-option", "n_elites=nan"],
                            "n_elites"),
                           (["--seed", "-1"], "seed"),
                           (["--robots", "1000000000"], "n_robots")):
        assert main([*base, *extra]) == 2, extra
        assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # refused before anything was written


# ---- `ionocraft mbrl`: one configuration path (flags, --set) through MBRLConfig.from_dict --
def _mbrl_args(argv):
    from ionocraft.cli import build_parser

    return build_parser().parse_args(["mbrl", *argv])


def test_mbrl_cli_without_flags_is_the_dataclass_default():
    from ionocraft.commands.mbrl import build_config

    assert build_config(_mbrl_args([])) == MBRLConfig()


def test_mbrl_cli_set_equals_python_and_flags():
    from ionocraft.commands.mbrl import build_config

    by_set = build_config(_mbrl_args(["--set", "planner.name=cem", "--set", "train.lr=0.002",
                                      "--set", "planner.force_range_N=[0, 5e-4]",
                                      "--set", "model.hidden=64", "--set", "seed=3"]))
    assert by_set.planner == PlannerConfig("cem", force_range_N=(0.0, 5e-4))
    assert by_set.planner.n_candidates == 100  # the same default as from Python
    assert by_set.train.lr == 0.002 and by_set.model.hidden == 64 and by_set.seed == 3
    assert by_set.model.activation == "flipped_swish"  # the rest of the profile kept
    by_flags = build_config(_mbrl_args(["--planner", "cem", "--hidden", "64", "--seed", "3",
                                        "--set", "train.lr=0.002",
                                        "--set", "planner.force_range_N=[0, 5e-4]"]))
    assert by_flags == by_set
    # --set is applied after the flags
    assert build_config(_mbrl_args(["--robots", "3", "--set", "n_robots=4"])).n_robots == 4


def test_every_mbrl_flag_sets_the_key_it_names():
    import dataclasses

    from ionocraft.commands.mbrl import _FLAGS, _choices, _default, build_config

    values = {int: 2, float: 0.5, str: None}
    for flag, key, kind, _ in _FLAGS:
        if key == "planner.options.iterations":
            argv, cfg_key = ["--planner", "cem", flag, "2"], key
        else:
            value = values[kind]
            if value is None:  # a name: the registry's other entry, or the default itself
                choices = _choices(key) or [str(_default(key))]
                value = next((c for c in choices if c != _default(key)), choices[0])
            argv, cfg_key = [flag, str(value)], key
        cfg = dataclasses.asdict(build_config(_mbrl_args(argv)))
        node = cfg
        for part in cfg_key.split("."):
            node = node[part]
        expect = values.get(kind) if kind is not str else argv[-1]
        assert node == expect or (cfg_key == "planner.options.iterations" and node == 2), flag


@pytest.mark.parametrize("argv, message", [
    (["--set", "planner.nme=cem"], r"unknown key\(s\) \['nme'\] in \[planner\]"),
    (["--set", "seed=1.5"], "seed: expected an integer, got 1.5"),
    (["--set", "model=3"], "model: expected a table"),
    (["--set", "seed"], "--set must be KEY=VALUE, got 'seed'"),
    (["--set", "train.lr=nan"], "train.lr"),
    (["--planner", "random", "--iterations", "3"], r"unknown option\(s\) \['iterations'\]"),
])
def test_mbrl_cli_bad_set_names_the_key(argv, message, capsys):
    from ionocraft.cli import main

    assert main(["mbrl", *argv, "--print-config"]) == 2
    assert re.search(message, capsys.readouterr().err)


def test_mbrl_print_config_round_trips(capsys):
    import json

    from ionocraft.cli import main

    assert main(["mbrl", "--planner", "mppi", "--set", "model.ensemble=2", "--print-config"]) == 0
    printed = json.loads(capsys.readouterr().out)
    cfg = MBRLConfig.from_dict(printed)
    assert cfg.planner.name == "mppi" and cfg.model.ensemble == 2
    assert json.loads(json.dumps(cfg.to_dict())) == printed


def test_mbrl_cli_set_table_merges_and_flags_win_over_planner_options():
    from ionocraft.commands.mbrl import build_config

    cfg = build_config(_mbrl_args(["--planner", "cem", "--horizon", "10", "--hidden", "32",
                                   "--set", 'planner={"n_candidates": 50}',
                                   "--set", 'model={"layers": 2}']))
    assert (cfg.planner.name, cfg.planner.horizon, cfg.planner.n_candidates) == ("cem", 10, 50)
    assert (cfg.model.hidden, cfg.model.layers) == (32, 2)
    cfg = build_config(_mbrl_args(["--planner", "cem", "--planner-option", "iterations=3",
                                   "--iterations", "5", "--planner-option", "n_elites=4"]))
    assert cfg.planner.options == {"iterations": 5, "n_elites": 4}
