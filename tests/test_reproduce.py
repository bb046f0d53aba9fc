"""The reproduction pipeline: configuration errors, resume after SIGKILL, Ray == local."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ionocraft.experiments.reproduce import build_units
from ionocraft.experiments.reproduce_config import load_config
from ionocraft.runtime.config import ConfigError

SMALL = """
[controllability]
presets = ["paper"]
depth = 0
[lie_table]
presets = ["paper"]
eps_s = [0.02, 0.08]
[crash_claim]
eps_s = [0.02, 0.08]
robots = 6
noise_std = [0.0, 0.01]
[stabilised]
eps_s = [0.12]
robots = 4
variation = [false, true]
"""
TINY_MBRL = """
[mbrl]
references = ["hover"]
reference_trials = 1
[mbrl.base]
n_robots = 2
n_trials = 2
max_steps = 60
[mbrl.base.planner]
n_candidates = 64
[mbrl.base.train]
epochs = 3
"""
LIE_ONLY = ["--only", "lie_table", "--only", "crash_claim", "--only", "stabilised",
            "--only", "controllability"]


def _unit_results(out: Path) -> dict:
    """Unit results as canonical JSON text (NaN-safe equality)."""
    return {p.name: json.dumps(json.loads(p.read_text())["result"], sort_keys=True)
            for p in (out / "units").glob("*.json")}


def test_packaged_config_and_quick_profile():
    full = load_config()
    quick = load_config(quick=True)
    assert full.crash_claim.robots == 100 and quick.crash_claim.robots < 100
    assert full.mbrl.base["n_robots"] == 25 and full.mbrl.base["n_trials"] == 10
    keys = [u.key for u in build_units(full)]
    assert "lie_table/paper" in keys and "mbrl/learning_curve/variation/seed0" in keys
    assert len(keys) == len(set(keys))
    extra = set(u.key for u in build_units(load_config(beyond=True))) - set(keys)
    distilled = {k for k in extra if k.startswith("distill/")}
    extra -= distilled
    assert distilled == {f"distill/{t}/{c}/seed{s}" for t in (
        "tracking_L20", "tracking_L10", "tracking_physical_L20", "tracking_physical_L10")
        for c in ("nominal", "variation") for s in range(3)} | {
        f"distill/grey_box_L{w}/{c}/seed0" for w in (10, 20) for c in ("nominal", "variation")
    } | {"distill/tracking_clock_L20/variation/seed0"} | {
        f"distill/heading_step90_L20/{c}/seed0" for c in ("nominal", "variation")}
    assert {k for k in keys if k.startswith("mbrl/learning_curve/")} == {
        f"mbrl/learning_curve/{c}/seed{s}" for c in ("nominal", "variation") for s in range(3)}
    three_seeds = {f"mbrl/{run}/{c}/seed{s}" for run in ("full_state", "grey_box",
                                                          "limit_pattern_L20",
                                                          "limit_pattern_L10",
                                                          "limit_pattern_grey_L20",
                                                          "limit_pattern_grey_L10",
                                                          "limit_tracking_L20",
                                                          "limit_tracking_L10",
                                                          "limit_tracking_physical_L20",
                                                          "limit_tracking_physical_trim_L20",
                                                          "limit_tracking_physical_online_L20",
                                                          "limit_tracking_physical_online_L10")
                   for c in ("nominal", "variation") for s in range(3)}
    heading = {f"mbrl/heading_{task}/{c}/seed{s}" for task in (
        "step90_L20", "ramp_L20", "hold_L20", "physical_step90_L20", "physical_step180_L20",
        "physical_ramp_L20", "physical_hold_L20") for c in ("nominal", "variation")
        for s in range(3)} | {f"mbrl/heading_{p}_grey_L20/{c}/seed0" for p in ("rs", "cem")
                              for c in ("nominal", "variation")} | {
        f"heading_fastest/{p}/L{w}" for p in ("paper", "physical") for w in (10, 20)}
    effects = ("beta", "drag", "com", "thruster", "tether")
    robustness = {f"robustness/{p}/{e}_{s}/tracking/seed0" for p in ("paper", "physical")
                  for e in effects for s in ("low", "mid", "high")} | {
        f"robustness/{p}/none/tracking/seed0" for p in ("paper", "physical")} | {
        f"robustness/paper/{r}/{c}/seed0" for c in ("black_box", "grey_box")
        for r in ("none", *(f"{e}_mid" for e in effects))}
    assert {k for k in extra if k.startswith("robustness/")} == robustness
    extra -= robustness
    model_free = {f"model_free/{a}/{c}/seed{s}" for a in ("ppo", "sac")
                  for c in ("nominal", "variation") for s in range(3)}
    assert {k for k in extra if k.startswith("model_free/")} == model_free
    extra -= model_free
    assert extra == heading | {"planner_ceiling/nominal", "planner_ceiling/variation",
                     "mbrl/grey_box_cem/nominal/seed0", "mbrl/grey_box_mppi/nominal/seed0",
                     "mbrl/grey_box_ensemble/nominal/seed0",
                     "mbrl/long_learning_curve/nominal/seed0",
                     "mbrl/long_learning_curve/variation/seed0"} | three_seeds
    quick_keys = [u.key for u in build_units(load_config(quick=True))]
    assert {k for k in quick_keys if k.startswith("mbrl/learning_curve/")} == {
        "mbrl/learning_curve/nominal/seed0", "mbrl/learning_curve/variation/seed0"}


@pytest.mark.parametrize("text, message", [
    ("[lie_table]\nepsilon = [0.1]\n", r"unknown key\(s\) \['epsilon'\] in \[lie_table\]"),
    ("[crash_claim]\nrobots = 'many'\n", "crash_claim.robots: expected an integer"),
    ("[crash_claim]\nrobots = 0\n", "crash_claim.robots must be >= 1"),
    ("[lie_table]\npresets = ['fast']\n", "lie_table.presets: unknown preset 'fast'"),
    ("[mbrl.base]\nn_robts = 3\n", "n_robts"),
    ("[mbrl.base]\nreward = 'speed'\n", "speed"),
])
def test_bad_user_config_names_the_key(tmp_path, text, message):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(path=p)


def _cmd(out: Path, cfg: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "ionocraft", "reproduce", "--quick", "--out", str(out),
            "--config", str(cfg), "--no-progress", *LIE_ONLY, *extra]


def test_sigkill_then_rerun_resumes_and_matches_uninterrupted(tmp_path):
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    subprocess.run(_cmd(ref, cfg), check=True, capture_output=True, timeout=600)
    proc = subprocess.Popen(_cmd(cut, cfg), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if (cut / "units").is_dir() and len(list((cut / "units").glob("*.json"))) >= 2:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = set(p.name for p in (cut / "units").glob("*.json"))
    assert 2 <= len(done_before) < len(list((ref / "units").glob("*.json")))
    assert not list((cut / "units").glob(".*.tmp"))  # no half-written file became a result
    log = subprocess.run(_cmd(cut, cfg), check=True, capture_output=True, text=True,
                         timeout=600)
    assert _unit_results(cut) == _unit_results(ref)
    assert "already complete" in (cut / "run.log").read_text()
    assert (cut / "report.html").stat().st_size > 10_000, log.stdout


@pytest.mark.kernel_paths
def test_mbrl_unit_resumes_mid_run_after_sigkill(tmp_path):
    """Killed after trial 1 of an MBRL unit, the rerun continues at trial 2 and ends with
    exactly the numbers of an uninterrupted run."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_MBRL)
    only = ["--only", "mbrl/learning_curve/nominal"]
    base = [sys.executable, "-m", "ionocraft", "reproduce", "--quick", "--config", str(cfg),
            "--no-progress", *only]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    subprocess.run([*base, "--out", str(ref)], check=True, capture_output=True, timeout=600)
    proc = subprocess.Popen([*base, "--out", str(cut)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    log = cut / "run.log"

    def trial_1_done() -> bool:  # logged once trial 1's files are all written
        return log.exists() and "trial 1/2" in log.read_text()

    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not trial_1_done():
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert trial_1_done() and not list((cut / "units").glob("*.json"))
    subprocess.run([*base, "--out", str(cut)], check=True, capture_output=True, timeout=600)
    assert _unit_results(cut) == _unit_results(ref)
    second = log.read_text().rsplit("reproduce: 1 units", 1)[1]
    assert "trial 2/2" in second and "trial 1/2" not in second  # trials 0, 1 not re-run
    # a paper run without --beyond: the beyond section says how to get it, shows no table
    report = (cut / "report.md").read_text()
    beyond = report.split("## Beyond the paper", 1)[1]
    assert "Not run (`ionocraft reproduce --beyond`)" in beyond and "| run |" not in beyond


def test_ray_executor_gives_identical_results(tmp_path):
    pytest.importorskip("ray")
    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL + TINY_MBRL)
    local, remote = tmp_path / "local", tmp_path / "ray"
    only = ["--only", "lie_table", "--only", "crash_claim", "--only",
            "mbrl/learning_curve/nominal"]
    base = [sys.executable, "-m", "ionocraft", "reproduce", "--quick", "--config", str(cfg),
            "--no-progress", *only]
    subprocess.run([*base, "--out", str(local)], check=True, capture_output=True, timeout=600)
    subprocess.run([*base, "--out", str(remote), "--executor", "ray"], check=True,
                   capture_output=True, timeout=600)
    assert _unit_results(local) == _unit_results(remote)
    assert len(_unit_results(local)) == 4


def test_beyond_section_compares_runs_and_planner_ceilings(tmp_path):
    """The 'beyond the paper' units (grey-box MBRL run, planner ceilings) run and the report
    compares them with the paper's run in a table, a CSV and figures."""
    from ionocraft.experiments.mbrl import read_csv
    from ionocraft.experiments.reproduce import reproduce

    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_MBRL + """
[planner_ceiling]
conditions = ["nominal"]
planners = ["random", "cem"]
horizons = [2, 4]
base = { n_robots = 2, max_steps = 30 }
""")
    assert not any(u.key.startswith(("planner_ceiling", "mbrl/grey_box"))
                   for u in build_units(load_config(quick=True, path=cfg)))  # opt-in only
    out = reproduce(tmp_path / "out", quick=True, beyond=True, config=cfg, show_progress=False,
                    only=["planner_ceiling", "mbrl/learning_curve/nominal",
                          "mbrl/grey_box/nominal"])
    ceiling = read_csv(out / "tables" / "planner_ceiling.csv")
    assert [(r["planner"], r["horizon"]) for r in ceiling] == [
        ("random", 2), ("random", 4), ("cem", 2), ("cem", 4)]
    assert all(r["n"] == 2 and 0 <= r["crash_rate"] <= 1 for r in ceiling)
    runs = read_csv(out / "tables" / "mbrl_comparison.csv")
    assert {(r["run"], r["model"]) for r in runs} == {("learning_curve", "black box"),
                                                      ("grey_box", "grey box")}
    report = (out / "report.md").read_text()
    assert "Beyond the paper" in report and "figures/planner_ceiling.png" in report
    assert (out / "figures" / "mbrl_comparison.png").is_file()


def test_planner_ceiling_config_errors(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[planner_ceiling]\nplanners = ['gradient']\n")
    with pytest.raises(ConfigError, match="planner_ceiling.planners: unknown"):
        load_config(path=p)
    p.write_text("[planner_ceiling]\nbase = { n_robots = 0 }\n")
    with pytest.raises(ConfigError, match="planner_ceiling.*n_robots"):
        load_config(path=p)
    for text, message in (("horizons = []", "horizons must be a non-empty list"),
                          ("horizons = [5, 5]", "without repeats"),
                          ("horizons = [0]", r"horizons must be integers >= 1, got \[0\]"),
                          ("base = { planner = { horizon = 9 } }", "base.planner")):
        p.write_text(f"[planner_ceiling]\n{text}\n")
        with pytest.raises(ConfigError, match=message):
            load_config(path=p)


def test_bad_robot_workers_fail_before_anything_is_written(tmp_path, monkeypatch):
    from ionocraft.cli import main
    from ionocraft.experiments.reproduce import reproduce
    from ionocraft.runtime.resources import Resources
    from ionocraft.runtime.threads import ROBOT_WORKERS_ENV

    monkeypatch.delenv(ROBOT_WORKERS_ENV, raising=False)
    with pytest.raises(ValueError, match="--robot-workers must be a positive integer"):
        Resources.resolve(robot_workers=0)
    assert main(["reproduce", "--quick", "--robot-workers", "0", "--out",
                 str(tmp_path / "a")]) == 2
    monkeypatch.setenv(ROBOT_WORKERS_ENV, "many")
    with pytest.raises(ValueError, match="IONOCRAFT_ROBOT_WORKERS must be a positive"):
        reproduce(tmp_path / "b", quick=True, show_progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    monkeypatch.delenv(ROBOT_WORKERS_ENV)
    with pytest.raises(ValueError, match="matches no unit"):
        reproduce(tmp_path / "c", quick=True, only=["nothing"], show_progress=False,
                  resources=Resources.resolve(robot_workers=2))
    assert ROBOT_WORKERS_ENV not in os.environ  # settings travel explicitly, not by env
