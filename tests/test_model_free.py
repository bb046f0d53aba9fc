"""The model-free baseline: the unit (tiny budgets), its determinism, the missing-SB3 message,
the config section and the report section from synthetic units."""

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from ionocraft.experiments.model_free import (
    SB3_MISSING,
    ModelFreeConfig,
    checkpoint_steps,
    require_sb3,
)
from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.model_free_section import (
    SECTION,
    answers,
    first_reaching,
    mbrl_curve,
    model_free_curve,
)
from ionocraft.report.sections import draw_sections
from ionocraft.runtime.config import ConfigError

UNITS = Path(__file__).parents[1] / "docs" / "results" / "paper_pipeline" / "units"


def _tiny(algo, seed=0, condition="variation"):
    from ionocraft.experiments.units import model_free_unit

    hp = ({"n_steps": 16, "batch_size": 32, "n_epochs": 1} if algo == "ppo"
          else {"learning_starts": 20, "batch_size": 16})
    return model_free_unit(algo, condition, seed, budget_s=1.0 if algo == "ppo" else 0.5,
                           checkpoints_s=[0.25, 100.0], n_envs=4 if algo == "ppo" else 1,
                           preset="paper", reward="sliding_alive", episode_s=0.3,
                           eval_robots=3, eval_s=0.2, hyperparameters=hp, workdir=Path("."))


def test_checkpoint_steps():
    assert checkpoint_steps(1000, [100, 300, 1000, 3000], 0.01) == [10_000, 30_000, 100_000]
    assert checkpoint_steps(50, [100], 0.01) == [5000]


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_unit_checkpoints_at_their_data_seconds(algo):
    pytest.importorskip("stable_baselines3")
    r = _tiny(algo)
    n_envs = 4 if algo == "ppo" else 1
    marks = [0.25, 1.0] if algo == "ppo" else [0.25, 0.5]
    got = [c["data_s"] for c in r["checkpoints"]]
    assert len(got) == 2
    for g, m in zip(got, marks, strict=True):  # the first env step at or past the mark
        assert m <= g < m + n_envs * 0.01 + 1e-9
    for c in r["checkpoints"]:
        assert c["env_steps"] == round(c["data_s"] / 0.01)
        assert len(c["yaw_rate_deg_s"]) == len(c["crashed"]) == 3
        assert c["yaw_rate_deg_s_median"] == pytest.approx(np.median(c["yaw_rate_deg_s"]))
        assert 0.0 <= c["crash_fraction"] <= 1.0
    json.dumps(r)  # JSON-able


def test_unit_is_deterministic_for_a_seed():
    pytest.importorskip("stable_baselines3")
    a, b = _tiny("ppo", seed=3), _tiny("ppo", seed=3)
    assert a == b
    assert _tiny("ppo", seed=4)["checkpoints"] != a["checkpoints"]


def test_missing_sb3_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ImportError, match="stable-baselines3") as e:
        require_sb3()
    assert str(e.value) == SB3_MISSING and "pip install" in SB3_MISSING
    from ionocraft.experiments.model_free import model_free_run

    with pytest.raises(ImportError, match="dev extra"):
        model_free_run("ppo", "nominal", 0, budget_s=1.0)


def test_config_section_checks_and_units():
    from ionocraft.runtime.config import from_dict

    cfg = from_dict(ModelFreeConfig, {"seeds": [0, 1], "algos": {"ppo": {"budget_s": 5.0}}})
    assert [u.key for u in cfg.units()] == [f"model_free/ppo/{c}/seed{s}" for c in
                                            ("nominal", "variation") for s in (0, 1)]
    for bad in ({"algos": {"dqn": {}}}, {"conditions": ["windy"]}, {"seeds": [0, 0]},
                {"algos": {"sac": {"budget_s": -1.0}}}, {"reward": "nope"}):
        with pytest.raises(ConfigError, match="model_free"):
            from_dict(ModelFreeConfig, bad)


# --------------------------------------------------------------------------- report
def _mf_unit(algo, cond, seed, yaws, crashes):
    cps = []
    for data_s, yaw, crash in zip((100.0, 1000.0, 10000.0), yaws, crashes, strict=True):
        per = [yaw + d for d in (-0.5, 0.0, 0.5)]
        cr = [i < crash for i in range(3)]
        cps.append({"env_steps": int(data_s * 100), "data_s": data_s,
                    "yaw_rate_deg_s_median": float(np.median(per)),
                    "crash_fraction": float(np.mean(cr)), "yaw_rate_deg_s": per,
                    "crashed": cr, "flight_time_s": [10.0] * 3})
    return {"algo": algo, "condition": cond, "seed": seed, "preset": "paper",
            "reward": "sliding_alive", "n_envs": 16 if algo == "ppo" else 1,
            "episode_s": 10.0, "eval_robots": 3, "eval_s": 10.0, "budget_s": 10000.0,
            "hyperparameters": {}, "checkpoints": cps}


def _mbrl_unit(cond, seed, yaw_last):
    rows = [{"trial": t, "robot": r, "seed": seed, "model_data_s": 8.0 * t + r,
             "yaw_rate_deg_s": (yaw_last if t == 10 else 1.0), "crashed": t == 1 and r == 0,
             "controller": "mbrl_random"} for t in range(11) for r in range(3)]
    return {"trials": rows, "references": []}


@pytest.fixture
def res():
    out = {}
    for seed in (0, 1):
        out[f"model_free/ppo/nominal/seed{seed}"] = _mf_unit("ppo", "nominal", seed,
                                                             (1.0, 3.0, 6.0), (3, 0, 0))
        out[f"model_free/sac/nominal/seed{seed}"] = _mf_unit("sac", "nominal", seed,
                                                             (1.0, 2.0, 3.0), (3, 1, 1))
        out[f"mbrl/learning_curve/nominal/seed{seed}"] = _mbrl_unit("nominal", seed, 5.0)
    return out


def test_curves_and_answer(res):
    mf = model_free_curve([res["model_free/ppo/nominal/seed0"],
                           res["model_free/ppo/nominal/seed1"]])
    assert [r["data_s"] for r in mf] == [100.0, 1000.0, 10000.0]
    assert mf[0]["crash_fraction"] == 1.0 and mf[0]["flights"] == 6
    mc = mbrl_curve([res["mbrl/learning_curve/nominal/seed0"]])
    assert [r["trial"] for r in mc] == list(range(1, 11))
    assert mc[-1]["data_s"] == 81.0 and mc[-1]["yaw_rate_deg_s_median"] == 5.0
    ans = answers({("ppo", "nominal"): mf}, {("learning_curve", "nominal"): mc})
    assert ans[0]["reached_s"] == 10000.0 and ans[0]["mbrl_trial"] == 10
    assert first_reaching(mf, 100.0, 0.0) == float("inf")


def test_section_renders_tables_figure_and_sentence(res, tmp_path):
    doc = Document("t")
    draw_sections(doc, [SECTION], res, tmp_path)
    text = " ".join(b.text for b in doc.blocks if isinstance(b, Paragraph))
    assert "PPO (nominal, 2 seed(s)) reaches MBRL, published pipeline's 5.0 deg/s" in text
    assert "at 10000 s of flight data" in text
    assert "SAC (nominal, 2 seed(s)) does not reach" in text and "not within 10000 s" in text
    assert any(isinstance(b, Table) for b in doc.blocks)
    fig = next(b for b in doc.blocks if isinstance(b, Figure))
    assert Path(fig.path).is_file()
    rows = list(csv.DictReader((tmp_path / "tables" / "model_free_vs_mbrl.csv").open()))
    assert {r["algo"] for r in rows} == {"ppo", "sac"}
    assert (tmp_path / "tables" / "model_free.csv").is_file()


def test_section_without_mbrl_and_not_run(res, tmp_path):
    doc = Document("t")
    only = {k: v for k, v in res.items() if k.startswith("model_free/")}
    draw_sections(doc, [SECTION], only, tmp_path)
    assert any("No MBRL" in b.text for b in doc.blocks if isinstance(b, Paragraph))
    doc = Document("t")
    draw_sections(doc, [SECTION], {}, tmp_path)
    assert any("Not run" in b.text for b in doc.blocks if isinstance(b, Paragraph))


def test_section_reads_the_committed_mbrl_units(res, tmp_path):
    """The committed learning-curve units (real rows) give the mark."""
    files = sorted(UNITS.glob("mbrl__learning_curve__nominal__seed*.json"))
    if not files:
        pytest.skip("no committed learning-curve units")
    units = [json.loads(f.read_text())["result"] for f in files]
    curve = mbrl_curve(units)
    assert curve and all(r["data_s"] < 100 for r in curve)
    assert answers({("ppo", "nominal"): model_free_curve(
        [res["model_free/ppo/nominal/seed0"]])}, {("learning_curve", "nominal"): curve})
