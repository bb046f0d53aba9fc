"""MBRL trial loop, experiment files, figures from files, CLI; tiny budgets (paper scale: slow)."""

import dataclasses
import json
import os

import numpy as np
import pytest
import torch

from conftest import tiny_mbrl_config
from ionocraft.experiments.mbrl import (
    load_config,
    load_flights,
    primitive_similarity,
    read_csv,
    run_experiment,
    similarity_null,
    write_csv,
)
from ionocraft.mbrl import (
    MBRLConfig,
    PlannerConfig,
    Transitions,
    build_robots,
    initial_state_batch,
    run_mbrl,
    run_reference,
    run_trial,
    summarize,
)
from ionocraft.models import ModelConfig, TrainConfig
from ionocraft.runtime.resources import Resources

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny(**kw):
    """:func:`conftest.tiny_mbrl_config`, a little larger (two layers, 3 x 16 candidates)."""
    base = {"max_steps": 25, "random_steps": 25,
            "planner": PlannerConfig("random", horizon=3, n_candidates=16),
            "model": ModelConfig(hidden=16, layers=2), "train": TrainConfig(epochs=2),
            "seed": 3}
    return tiny_mbrl_config(**{**base, **kw})


def strip(records):
    """Records without timings, as text (so NaN == NaN)."""
    return json.dumps([{k: v for k, v in r.items() if k not in ("plan_ms", "train_s")}
                       for r in records], sort_keys=True)


def test_run_is_deterministic_and_complete():
    cfg = tiny()
    a = run_mbrl(cfg)
    b = run_mbrl(cfg)
    assert strip(a.records) == strip(b.records)
    assert len(a.records) == cfg.n_robots * (cfg.n_trials + 1)
    for fa, fb in zip(a.flights, b.flights, strict=True):
        np.testing.assert_array_equal(fa.states, fb.states)
    rec = {(r["trial"], r["robot"]): r for r in a.records}
    assert rec[(0, 0)]["controller"] == "random_actions"
    assert {r["preset"] for r in a.records} == {cfg.preset}
    assert rec[(1, 0)]["controller"] == "mbrl_random"
    assert rec[(1, 0)]["model_data_s"] == pytest.approx(a.flights[0].steps[0] * 0.01)
    assert np.isfinite(rec[(2, 1)]["train_nll"]) and np.isfinite(rec[(2, 1)]["test_nll"])
    assert np.isnan(rec[(0, 1)]["train_nll"])
    for r in a.records:  # DESIGN.md definitions
        assert r["flight_time_s"] == pytest.approx(r["steps"] * 0.01)
        assert r["yaw_rate_deg_s"] == pytest.approx(abs(r["psi_end_deg"]) / r["flight_time_s"])
        assert r["published_metric_deg_s"] >= 0
        assert r["crashed"] == (r["steps"] < 25 and max(r["max_abs_theta_deg"],
                                                        r["max_abs_phi_deg"]) > 45)
    c = run_mbrl(tiny(seed=4))
    assert strip(c.records) != strip(a.records)


@pytest.mark.kernel_paths
def test_robot_results_do_not_depend_on_the_batch():
    """A unit of work over one robot gives that robot's numbers from the full batch, to the
    bit (a model 20 wide: its blocks straddle SIMD vectors)."""
    cfg = tiny(condition="variation", model=ModelConfig(hidden=20, layers=2,
                                                        activation="flipped_swish"),
               train=TrainConfig(epochs=2, batch_size=17),
               planner=PlannerConfig("random", horizon=3, n_candidates=17))
    full0 = run_trial(cfg, 0, [])
    data = [Transitions.from_rollout(full0.flights, j) for j in range(2)]
    full1 = run_trial(cfg, 1, data)
    one0 = run_trial(cfg, 0, [], robots=[1])
    one1 = run_trial(cfg, 1, [data[1]], robots=[1])
    np.testing.assert_array_equal(one0.flights.states[0], full0.flights.states[1])
    np.testing.assert_array_equal(one1.flights.states[0], full1.flights.states[1])
    assert strip(one1.records) == strip(full1.records[1:])


@pytest.mark.kernel_paths
def test_robot_workers_give_the_one_process_run(tmp_path):
    """Two processes sharing each trial's robots (reproduce / mbrl --robot-workers): the
    same records, flights and model as one process, and run_info.json says how it ran. The
    grey box: its model, used for planning, must travel back from the workers too. The one
    process runs on two threads, each worker on one; the model is 20 wide, trains on batches
    of 17 rows and plans 17 candidates, so its blocks straddle SIMD vectors (17 x 20 and
    17 x 24 floats)."""
    from ionocraft.runtime.threads import torch_threads

    cfg = tiny(condition="variation", n_robots=3, n_trials=2, refly_jump_deg=1.5,
               refly_attempts=2, model=ModelConfig(hidden=20, layers=2, angles="kinematic",
                                                   activation="flipped_swish"),
               train=TrainConfig(epochs=2, batch_size=17),
               planner=PlannerConfig("random", horizon=3, n_candidates=17))
    with torch_threads(2):
        one = run_experiment(cfg, tmp_path / "one", references=[])
    two = run_experiment(cfg, tmp_path / "two", references=[],
                         resources=Resources.resolve(robot_workers=2))
    rows = read_csv(two / "trials.csv")
    assert strip(rows) == strip(read_csv(one / "trials.csv"))
    reflown = {int(r["reflown"]) for r in rows if r["trial"] > 0}
    assert 0 in reflown and len(reflown) > 1  # the re-fly rule fired for some robots only
    for t in range(3):
        a, b = load_flights(one / "flights" / f"trial_{t}.npz"), load_flights(
            two / "flights" / f"trial_{t}.npz")
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.actions, b.actions)
    from ionocraft.models import load_dynamics

    m1, m2 = load_dynamics(one / "models" / "last"), load_dynamics(two / "models" / "last")
    assert m2.n_robots == 3
    for p1, p2 in zip(m1.net.parameters(), m2.net.parameters(), strict=True):
        assert torch.equal(p1, p2)
    for name in ("input_norm", "target_norm"):
        for stat in ("mean", "std"):
            assert torch.equal(getattr(getattr(m2, name), stat), getattr(getattr(m1, name), stat))
    info = json.loads((two / "run_info.json").read_text())
    assert info["robot_workers"] == 2
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()  # the kernel path
    from ionocraft.models.gemm_path import chosen_path

    assert info["gemm_path"] == chosen_path()
    # each worker's peak memory is kept (a process that imported torch: > 100 MiB)
    assert len(info["robot_worker_peak_rss_mib"]) == 2
    assert all(m > 100 for m in info["robot_worker_peak_rss_mib"])
    assert "robot_worker_peak_rss_mib" not in json.loads((one / "run_info.json").read_text())
    with pytest.raises(ValueError, match="robot workers must be a positive integer"):
        run_experiment(cfg, tmp_path / "bad", references=[],
                       resources=Resources(robot_workers=0))
    assert not (tmp_path / "bad").exists()


def test_robot_shards_keep_order_and_cover_every_robot():
    from ionocraft.mbrl.trial import robot_shards

    assert robot_shards(5, 2) == [[0, 1, 2], [3, 4]]
    assert robot_shards(2, 8) == [[0], [1]]
    assert robot_shards(4, 1) == [[0, 1, 2, 3]]
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            robot_shards(4, bad)


def test_conditions_set_robots_and_start_states():
    nom = tiny()
    var = tiny(condition="variation")
    att = tiny(condition="attitude")
    np.testing.assert_array_equal(build_robots(nom).inertia, build_robots(att).inertia)
    scale = build_robots(var).inertia[:, 0, 0] / nom.params.inertia[0, 0]
    assert np.all(np.abs(scale - 1) <= 0.15) and not np.allclose(scale, 1)
    assert not initial_state_batch(nom, 1).any()
    x = initial_state_batch(var, 1)
    assert np.all(np.abs(x[:, 4:6]) <= nom.params.initial_attitude_rad) and x[:, 4:6].any()
    np.testing.assert_array_equal(x, initial_state_batch(att, 1))  # common random numbers
    assert not np.array_equal(x, initial_state_batch(var, 2))


def test_oracle_and_planner_variants_run():
    for planner in (PlannerConfig("cem", 3, 8, {"iterations": 2, "n_elites": 2}),
                    PlannerConfig("mppi", 3, 8),
                    PlannerConfig("constrained", 2, 0)):
        run = run_mbrl(tiny(n_trials=1, planner=planner))
        assert len(run.records) == 4
    run = run_mbrl(tiny(n_trials=1, planner=PlannerConfig("constrained", 2, 8)))
    ch = run.flights[1].choices
    assert ((ch >= 0) | (ch == -1)).all() and (ch[:, 0] >= 0).all()
    oracle = run_mbrl(tiny(n_trials=1, oracle=True))
    assert oracle.records[-1]["controller"] == "oracle_random"
    ens = run_mbrl(tiny(n_trials=1, model=ModelConfig(hidden=8, layers=1, ensemble=2,
                                                      propagation="fixed", angles="kinematic")))
    assert len(ens.records) == 4


def test_references_run():
    cfg = tiny(max_steps=30)
    for kind in ("hover", "level", "random", "lie_bracket", "oracle"):
        recs, flights = run_reference(kind, cfg, [1])
        assert len(recs) == 2 and recs[0]["controller"] == kind
    recs, _ = run_reference("lie_bracket", cfg.with_(max_steps=200), [1], noise=False)
    # published primitives, eps = 0.08 s, no noise, at rest: paper Table II (13.2 deg/s, 0.94 s)
    assert recs[0]["yaw_rate_deg_s"] == pytest.approx(13.2, rel=0.05)
    assert recs[0]["flight_time_s"] == pytest.approx(0.94, abs=0.03)
    with pytest.raises(ValueError):
        run_reference("pid", cfg)


def test_summary_statistics():
    recs = [{"controller": "c", "trial": 1, "yaw_rate_deg_s": float(v),
             "published_metric_deg_s": 1.0, "crashed": v > 8, "flight_time_s": 10.0}
            for v in range(10)]
    (s,) = summarize(recs)
    assert s["median"] == 4.5 and s["max"] == 9 and s["crash_rate"] == 0.1 and s["n"] == 10


def test_experiment_writes_tables_and_figures_replot_from_files(tmp_path):
    from ionocraft.report.mbrl_plots import plot_run

    cfg = tiny(planner=PlannerConfig("constrained", 2, 8), condition="attitude")
    out = run_experiment(cfg, tmp_path / "run", references=["hover", "lie_bracket"],
                         reference_trials=1)
    for name in ("config.json", "trials.csv", "references.csv", "summary.csv",
                 "flights/trial_2.npz", "models/last.safetensors", "models/last.json"):
        assert (out / name).is_file(), name
    assert load_config(out) == cfg
    rows = read_csv(out / "trials.csv")
    assert len(rows) == 6 and isinstance(rows[0]["crashed"], bool)
    refs = {r["controller"] for r in read_csv(out / "references.csv")}
    assert refs == {"hover", "lie_bracket", "lie_bracket_noise_free"}
    fl = load_flights(out / "flights" / "trial_1.npz")
    assert fl.states.shape == (2, 26, 12)
    figs = plot_run([out], tmp_path / "figs")  # from the files only
    names = {f.name for f in figs}
    assert {"learning_curve.png", "crash_rate.png", "primitives_run.png"} <= names
    assert all(f.stat().st_size > 1000 for f in figs)


def test_config_json_roundtrip_and_bad_configuration():
    cfg = tiny(planner=PlannerConfig("cem", 4, 20, {"iterations": 3}, force_range_N=(0, 5e-4)),
               model=ModelConfig(ensemble=3, inputs="attitude", propagation="random"))
    assert MBRLConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    for bad in (lambda: tiny(condition="windy"), lambda: tiny(n_robots=0),
                lambda: tiny(reward="speed"), lambda: tiny(preset="nope"),
                lambda: tiny(device="tpu"), lambda: PlannerConfig("pid"),
                lambda: PlannerConfig("random", horizon=0),
                lambda: MBRLConfig.from_dict({"robots": 3})):
        with pytest.raises(ValueError):
            bad()


def test_planning_dtype_is_named_checked_and_used():
    """bfloat16 planning only when asked for: the trained model plans in it, the records
    come out (training and the simulator stay float32), and a typo is an error naming the
    key."""
    from ionocraft.runtime.config import ConfigError

    assert MBRLConfig().planning_dtype == "float32"
    with pytest.raises(ConfigError, match="planning_dtype: must be one of float32, bfloat16"):
        tiny(planning_dtype="float16")
    cfg = tiny(planning_dtype="bfloat16")
    full0 = run_trial(cfg, 0, [])
    data = [Transitions.from_rollout(full0.flights, j) for j in range(2)]
    res = run_trial(cfg, 1, data)
    assert res.dynamics.dtype == torch.bfloat16
    assert all(np.isfinite(r["yaw_rate_deg_s"]) for r in res.records)
    f32 = run_trial(tiny(), 1, data)
    assert f32.dynamics.dtype == torch.float32
    assert MBRLConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_primitive_similarity():
    from ionocraft.control.lie_bracket import LieBracketController

    lie = LieBracketController(eps_s=0.05).sequence(25)
    assert primitive_similarity(lie, lie)["match"] == 1.0
    # the opposite yaw direction, started elsewhere in the cycle, counts as the same pattern
    flip = {"+pitch": "-roll", "+roll": "-pitch", "-pitch": "+roll", "-roll": "+pitch"}
    assert primitive_similarity([flip[p] for p in lie], lie)["match"] == 1.0
    assert primitive_similarity(["equil"] * 25, lie)["match"] == 0.0
    null = similarity_null(lie, ["+pitch", "+roll", "-pitch", "-roll", "equil"], n_draws=200)
    assert 0.2 < null["mean"] < 0.6


def test_cli_runs_tiny(tmp_path, capsys):
    from ionocraft.cli import main

    out = tmp_path / "cli"
    rc = main(["mbrl", "--robots", "2", "--trials", "1", "--steps", "20", "--candidates", "8",
               "--horizon", "2", "--hidden", "8", "--layers", "1", "--epochs", "1",
               "--references", "hover", "--out", str(out)])
    assert rc == 0 and (out / "trials.csv").is_file()
    assert (out / "figures" / "learning_curve.png").is_file()
    assert main(["mbrl", "--replot", str(out)]) == 0
    assert main(["mbrl", "--planner", "random", "--iterations", "3", "--out", str(out)]) == 2
    assert main(["mbrl", "--robot-workers", "0", "--out", str(tmp_path / "none")]) == 2
    assert "--robot-workers must be a positive integer" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()


def test_cli_resumes_an_interrupted_run_and_restart_starts_over(tmp_path):
    """The same command continues a run cut after trial 1 and ends with the uninterrupted
    run's numbers (resumed with its robots shared by two processes: the same numbers); a
    different configuration in the folder is refused; --restart starts over."""
    from ionocraft.cli import main

    args = ["mbrl", "--robots", "2", "--steps", "20", "--candidates", "8", "--horizon", "2",
            "--hidden", "8", "--layers", "1", "--epochs", "1", "--references", ""]
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main([*args, "--trials", "2", "--out", str(full)]) == 0
    assert main([*args, "--trials", "2", "--out", str(cut)]) == 0
    rows = read_csv(cut / "trials.csv")
    write_csv(cut / "trials.csv", [r for r in rows if r["trial"] <= 1])  # "killed" mid-run
    (cut / "flights" / "trial_2.npz").unlink()
    kept = (cut / "flights" / "trial_1.npz").stat().st_mtime_ns
    assert main([*args, "--trials", "2", "--out", str(cut), "--robot-workers", "2"]) == 0
    assert (cut / "flights" / "trial_1.npz").stat().st_mtime_ns == kept  # not flown again
    assert (cut / "flights" / "trial_2.npz").is_file()
    def numbers(path):  # every column but the wall-clock ones; NaN == NaN
        return json.dumps([{k: v for k, v in r.items() if k not in ("plan_ms", "train_s")}
                           for r in read_csv(path)])

    assert numbers(cut / "trials.csv") == numbers(full / "trials.csv")
    assert main(["mbrl", "--replot", str(full), str(cut)]) == 0  # compare two runs
    assert (full / "figures" / "mbrl_comparison.png").is_file()
    assert main([*args, "--trials", "3", "--out", str(cut)]) == 2  # different configuration
    assert main([*args, "--trials", "1", "--restart", "--out", str(cut)]) == 0
    assert max(r["trial"] for r in read_csv(cut / "trials.csv")) == 1
    assert not (cut / "flights" / "trial_2.npz").exists()
    other = tmp_path / "notarun"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    assert main([*args, "--trials", "1", "--restart", "--out", str(other)]) == 2
    assert (other / "keep.txt").exists()  # --restart deletes only an MBRL run's files


def test_transitions_reexported():
    assert len(Transitions.empty()) == 0


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["nominal", "variation"])
def test_paper_scale_sliding_run(tmp_path, condition):
    """The paper's settings at full scale (R = 25, 10 trials; about an hour on 2 cores): the
    oracle MPC and the level-keeping baseline never crash, and the black-box agents crash less
    as their data grows (they still crash often: see the report)."""
    out = run_experiment(MBRLConfig(condition=condition), tmp_path / condition,
                         references=["oracle", "level"])
    rows = read_csv(out / "trials.csv")
    assert len(rows) == 25 * 11
    refs = read_csv(out / "references.csv")
    assert not any(r["crashed"] for r in refs)
    early = np.mean([r["crashed"] for r in rows if 1 <= r["trial"] <= 3])
    late = np.mean([r["crashed"] for r in rows if r["trial"] >= 8])
    assert late < early


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["nominal", "variation"])
def test_paper_scale_kinematic_model_stops_crashing(tmp_path, condition):
    """Grey-box model (kinematic angles), paper planner: no crash once trained on >= 20 s of
    data, and more yaw than a robot that is only kept level under the same noise."""
    cfg = MBRLConfig(condition=condition, n_trials=4, model=ModelConfig(angles="kinematic"))
    out = run_experiment(cfg, tmp_path / condition, references=["level"])
    rows = read_csv(out / "trials.csv")
    late = [r for r in rows if r["model_data_s"] >= 20]
    assert late and not any(r["crashed"] for r in late)
    level = np.median([r["yaw_rate_deg_s"] for r in read_csv(out / "references.csv")])
    assert np.median([r["yaw_rate_deg_s"] for r in late]) > level


def test_run_digest_counts_trials_to_crash_free():
    from ionocraft.experiments.mbrl import run_digest

    def rec(trial, robot, yaw, crashed, data):
        return {"trial": trial, "robot": robot, "yaw_rate_deg_s": yaw, "crashed": crashed,
                "model_data_s": data}

    rows = [rec(0, 0, 50.0, True, 0.0), rec(0, 1, 40.0, True, 0.0),   # random trial: ignored
            rec(1, 0, 20.0, True, 5.0), rec(1, 1, 2.0, False, 5.0),
            rec(2, 0, 9.0, False, 12.0), rec(2, 1, 3.0, True, 12.0),
            rec(3, 0, 14.0, False, 25.0), rec(3, 1, 16.0, False, 22.0),
            rec(4, 0, 12.0, False, 35.0), rec(4, 1, 13.0, False, 32.0)]
    d = run_digest(rows)
    assert d["trials"] == 4 and d["crash_free_from"] == 3
    assert d["final_median"] == 12.5 and d["best_median"] == 15.0 and d["best_trial"] == 3
    assert d["max"] == 20.0 and d["final_crash_rate"] == 0.0
    assert d["trained_flights"] == 4 and d["trained_crash_rate"] == 0.0
    assert run_digest(rows[:6])["crash_free_from"] is None


def test_planner_ceiling_rows_and_bad_input():
    from ionocraft.experiments.ceiling import planner_ceiling

    cfg = MBRLConfig(n_robots=2, max_steps=20)
    rows = planner_ceiling(cfg, ["random", "mppi"], [3])
    assert [(r["planner"], r["horizon"]) for r in rows] == [("random", 3), ("mppi", 3)]
    again = planner_ceiling(cfg, ["random", "mppi"], [3])
    for a, b in zip(rows, again, strict=True):  # same seed, same numbers (but wall-clock)
        assert {k: v for k, v in a.items() if k != "plan_ms"} == {
            k: v for k, v in b.items() if k != "plan_ms"}
    with pytest.raises(ValueError, match="unknown planner"):
        planner_ceiling(cfg, ["gradient"], [3])
    with pytest.raises(ValueError, match="horizons"):
        planner_ceiling(cfg, ["random"], [0])


def test_mimic_similarity_scores_every_robot_against_chance(tmp_path):
    from ionocraft.control.lie_bracket import LieBracketController
    from ionocraft.experiments.mbrl import mimic_similarity
    from ionocraft.runs import save_flights

    cfg = MBRLConfig(condition="attitude", n_robots=3, n_trials=1, max_steps=30,
                     planner=PlannerConfig("constrained", horizon=2, n_candidates=0),
                     model=ModelConfig(hidden=8, layers=1), train=TrainConfig(epochs=1))
    out = run_experiment(cfg, tmp_path / "mimic", references=[])
    rows = mimic_similarity(out, starts=(0,), n_draws=200)
    assert len(rows) == 1 and rows[0]["trial"] == 1 and rows[0]["robots"] >= 1
    assert 0.25 < rows[0]["chance_mean"] < 0.5 and 0 <= rows[0]["match_mean"] <= 1
    # a robot that flies the bracket itself scores 1; the others are unchanged
    names = ["+pitch", "+roll", "-pitch", "-roll", "equil"]
    fl = load_flights(out / "flights" / "trial_1.npz")
    fl.steps[:] = 30
    fl.choices[:, :25] = [names.index(p) for p in LieBracketController(eps_s=0.05).sequence(25)]
    save_flights(out / "flights" / "trial_1.npz", fl)
    ideal = mimic_similarity(out, starts=(0,), n_draws=200)[0]
    assert ideal["robots"] == 3 and ideal["match_mean"] == 1.0
    assert ideal["above_chance_p95"] == 1.0 and ideal["neighbour_transitions"] == 1.0


def test_run_comparison_keeps_every_run_of_every_condition(tmp_path):
    from ionocraft.report.mbrl_plots import comparison_series, plot_run_comparison

    runs, labels = {}, {}
    for cond in ("nominal", "variation"):
        for name, yaw in (("paper", 5.0), ("grey", 12.0)):
            d = tmp_path / f"{name}_{cond}"
            d.mkdir()
            write_csv(d / "trials.csv", [
                {"condition": cond, "trial": t, "robot": r, "yaw_rate_deg_s": yaw + t + r,
                 "crashed": t == 1 and r == 0} for t in range(3) for r in range(3)])
            runs[f"mbrl/{name}/{cond}"] = d
            labels[f"mbrl/{name}/{cond}"] = name  # same label in both conditions
    series = comparison_series(runs, labels)
    assert sorted(series) == ["nominal", "variation"]
    for cond in series:
        assert [s[0] for s in series[cond]] == ["paper", "grey"]
        label, t, med, crash = series[cond][1]
        assert list(t) == [1, 2] and list(med) == [14.0, 15.0]  # trial 0 left out
        assert list(crash) == [1 / 3, 0.0]
    assert plot_run_comparison(runs, tmp_path / "cmp.png", labels=labels).stat().st_size > 0


def test_flight_phases_scores_long_flights_only(tmp_path):
    from ionocraft.experiments.mbrl import flight_phases
    from ionocraft.mbrl import Flights
    from ionocraft.rollout import StopReason
    from ionocraft.runs import save_flights

    t = np.arange(1001) * 0.01
    states = np.full((3, 1001, 12), np.nan)
    states[:, :, :] = 0.0
    for r, lag in enumerate((np.pi / 2, 0.0, 0.0)):  # robot 0 loops, robot 2 a line
        states[r, :, 4] = 0.1 * np.sin(2 * np.pi * 1.5 * t)
        states[r, :, 5] = 0.1 * np.sin(2 * np.pi * 1.5 * t + lag)
    steps = np.array([1000, 150, 1000])  # robot 1 crashed early: not scored
    stop = np.where(steps < 1000, StopReason.ATTITUDE, StopReason.TIME_LIMIT)
    fl = Flights(states, np.zeros((3, 1000, 4)), -np.ones((3, 1000), np.int64), steps, stop,
                 0.01, 1000)
    (tmp_path / "flights").mkdir()
    save_flights(tmp_path / "flights" / "trial_1.npz", fl)
    write_csv(tmp_path / "trials.csv", [{"trial": k, "robot": 0} for k in (0, 1)])
    st = flight_phases(tmp_path)
    assert st["trial"] == 1 and st["robots"] == 2 and st["coherent"] == 2
    assert st["quarter_share"] == 0.5  # one loop, one line (Welch bins are 0.4 Hz wide)
    assert abs(st["frequency_median_hz"] - 1.5) <= 0.2
    loop = 0.5 * 0.1**2 * 2 * np.pi * 1.5  # a^2 w / 2 for the loop, 0 for the line
    assert st["abs_loop_area_median"] == pytest.approx(np.median([loop, 0.0]), rel=0.05)


def test_reproduce_units_share_robots_as_their_resources_say(tmp_path, monkeypatch):
    """``reproduce --robot-workers N`` reaches the MBRL unit through its execution field
    (``Unit.resources``, handed to the unit by the executor; not through the environment),
    outside its fingerprint; the unit's result is unchanged."""
    from ionocraft.experiments.units import mbrl_unit
    from ionocraft.runtime.executor import Unit, run_unit
    from ionocraft.runtime.runner import unit_fingerprint
    from ionocraft.runtime.threads import ROBOT_WORKERS_ENV

    monkeypatch.delenv(ROBOT_WORKERS_ENV, raising=False)
    cfg = tiny(n_robots=2, n_trials=1).to_dict()
    unit = Unit("mbrl/x", "ionocraft.experiments.units:mbrl_unit",
                {"config": cfg, "references": [], "reference_trials": None})
    shared = dataclasses.replace(unit, resources=Resources(threads=2, robot_workers=2))
    assert unit_fingerprint(shared) == unit_fingerprint(unit)
    two = run_unit(shared, str(tmp_path / "two"))
    assert json.loads((tmp_path / "two" / "run_info.json").read_text())["robot_workers"] == 2
    assert ROBOT_WORKERS_ENV not in os.environ
    one = mbrl_unit(cfg, [], None, tmp_path / "one")
    assert json.loads((tmp_path / "one" / "run_info.json").read_text())["robot_workers"] == 1
    assert json.dumps(two, sort_keys=True) == json.dumps(one, sort_keys=True)


def test_a_failing_robot_group_stops_the_pool_and_names_the_error():
    """A group that fails (here: trial 1 with no data to train on) raises its own error in
    the parent, and no worker process is left behind; more workers than robots start one
    process per robot."""
    import multiprocessing
    import time

    from ionocraft.mbrl.trial import RobotPool

    cfg = tiny(n_robots=2, n_trials=1)
    pool = RobotPool(2)
    with pytest.raises(ValueError):
        pool.run_trial(cfg, 1, [Transitions.empty(), Transitions.empty()])
    for _ in range(50):
        if not multiprocessing.active_children():
            break
        time.sleep(0.1)
    assert not multiprocessing.active_children()
    run = run_mbrl(cfg, workers=8)
    assert sorted({r["robot"] for r in run.records}) == [0, 1]


def test_run_mbrl_prints_a_line_per_trial_by_default(capsys):
    """Issue 31: a run in Python shows its progress, one line per trial, unless told not to."""
    from ionocraft.mbrl import MBRLConfig, run_mbrl

    cfg = MBRLConfig.from_dict({"n_robots": 2, "n_trials": 1, "max_steps": 15,
                                "planner": {"n_candidates": 8, "horizon": 2},
                                "train": {"epochs": 1}})
    run_mbrl(cfg)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("trial 0/1 (random actions): median yaw ")
    assert lines[1].startswith("trial 1/1 (MPC): median yaw ") and "crashed" in lines[1]
    run_mbrl(cfg, report=False)
    assert capsys.readouterr().err == ""


def test_mbrl_console_prints_each_reference_once_with_its_label():
    """Issue 31: a reference flown over several trials is one labelled line, not one
    unlabelled line per trial."""
    from ionocraft.commands.mbrl import reference_line

    summary = [{"controller": "hover", "trial": t, "n": 4, "median": m, "max": m + 1,
                "crash_rate": c} for t, m, c in ((1, 2.0, 0.0), (2, 4.0, 0.5), (3, 3.0, 0.0))]
    line = reference_line(summary)
    assert line == ("reference hover (trials 1-3, 12 flights): median yaw rate 3.00 deg/s "
                    "(trial medians 2.00-4.00), max 5.00, crash rate 17%")
    assert reference_line(summary[:1]).startswith("reference hover (trial 1, 4 flights)")
