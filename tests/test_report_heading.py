"""The report's commanded-heading section, from small synthetic heading units and one real
fastest-turn unit (physical, 20 deg window, from the stored yaw-limit pattern)."""

import csv
import json
from pathlib import Path

import pytest

from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.heading_section import SECTION, heading_units, is_heading_run, targets
from ionocraft.report.sections import draw_sections

LIMIT = (Path(__file__).parents[1] / "docs" / "results" / "limit_study" / "units"
         / "yaw_limit__physical__free__substep__L20.json")
NAN = float("nan")


def _row(trial, robot, t, rms, *, held=0.0, crashed=False, data_s=25.0, ctrl="mpc",
         preset="paper", seed=0):
    return {"trial": trial, "robot": robot, "controller": ctrl, "crashed": crashed,
            "max_abs_theta_deg": 15.0 + robot, "max_abs_phi_deg": 12.0, "preset": preset,
            "model_data_s": data_s, "reward": "heading@20", "seed": seed, "condition": "x",
            "heading_time_to_tol_s": t, "heading_overshoot_deg": 2.0,
            "heading_settled_rms_deg": rms, "heading_held": held, "yaw_rate_deg_s": 9.0,
            "flight_time_s": 10.0, "published_metric_deg_s": 9.0, "psi_end_deg": 90.0}


def _unit(learned_t, oracle_t, *, learned_rms=3.0, oracle_rms=3.0, crash=False,
          held=(0.0, 0.0, 0.0, 0.0), command="step:90", preset="paper"):
    trials = [_row(0, r, NAN, NAN, data_s=0.0, ctrl="random_actions", preset=preset)
              for r in range(4)]
    # trial 2 (10 s of data) crashes and is slow: not judged
    trials += [_row(2, r, 9.0, 20.0, crashed=True, data_s=10.0, preset=preset)
               for r in range(4)]
    trials += [_row(3, r, learned_t, learned_rms, crashed=crash and r == 0, data_s=21.0,
                    preset=preset) for r in range(4)]
    refs = [_row(1, r, oracle_t, oracle_rms, held=held[r], ctrl="oracle", preset=preset)
            for r in range(4)]
    psi = [[min(90.0, 20.0 * k * 0.02) for k in range(500)] for _ in range(3)]
    return {"trials": trials, "references": refs,
            "heading_traces": {"dt_s": 0.02, "command": command, "trial": 3, "mpc": psi,
                               "oracle": psi}}


@pytest.fixture(scope="module")
def res():
    from ionocraft.heading.fastest import fastest_turn

    lim = json.loads(LIMIT.read_text())["result"]
    fast = fastest_turn("physical", 20.0, turns_deg=(90.0,), n_flights=2, traces=True,
                        limit=lim, duration_s=2.0)
    return {
        "mbrl/heading_step90_L20/nominal/seed0": _unit(4.0, 3.6),             # 1.11: met
        "mbrl/heading_step90_L20/variation/seed0": _unit(5.0, 3.6, crash=True),  # 1.39
        "mbrl/heading_ramp_L20/nominal/seed0": _unit(0.0, 0.0, learned_rms=13.0,
                                                     oracle_rms=10.0, command="ramp:19.6"),
        "mbrl/heading_hold_L20/nominal/seed0": _unit(0.0, 0.0, command="hold",
                                                     held=(1.0, 1.0, 1.0, 0.0)),
        "heading_fastest/physical/L20": fast,
    }


@pytest.fixture(scope="module")
def drawn(res, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    doc = Document("t")
    draw_sections(doc, [SECTION], res, out)
    return doc, out


def _text(doc):
    return "\n".join(b.text for b in doc.blocks if isinstance(b, Paragraph))


def test_targets_follow_the_numbers(res, tmp_path):
    rows = targets(heading_units(res), tmp_path)
    by = {(r["run"], r["condition"], r["target"].split(" <=")[0]): r for r in rows}
    t_nom = by[("heading_step90_L20", "nominal", "learned median time to 5 deg")]
    assert t_nom["met"] and t_nom["measured"] == pytest.approx(4.0 / 3.6)
    t_var = by[("heading_step90_L20", "variation", "learned median time to 5 deg")]
    assert not t_var["met"] and t_var["measured"] == pytest.approx(5.0 / 3.6)
    assert t_var["numbers"] == "5.0 s vs 3.6 s"
    crash = [r for r in rows if r["target"].startswith("no learned crash")]
    assert {r["condition"]: r["met"] for r in crash if r["run"] == "heading_step90_L20"} == {
        "nominal": True, "variation": False}          # trial 2's crashes are not counted
    assert next(r for r in crash if r["condition"] == "variation")["measured"] == 1
    ramp = [r for r in rows if r["run"] == "heading_ramp_L20"]
    assert [r["target"].split(" <=")[0] for r in ramp] == [
        "learned median settled RMS error", "no learned crash (>= 20 s of data)"]
    assert not ramp[0]["met"] and ramp[0]["measured"] == pytest.approx(1.3)
    assert not any(r["run"] == "heading_hold_L20" for r in rows)


def test_section_tables_statement_and_figure(drawn):
    doc, out = drawn
    tables = [b for b in doc.blocks if isinstance(b, Table)]
    assert any("**not met**" in row for t in tables for row in t.rows)
    metrics = next(t for t in tables if "median settled RMS (deg)" in t.header)
    assert len(metrics.rows) == 2 * 4                          # learned + oracle per unit
    fastest = next(t for t in tables if "noise-free (s)" in t.header)
    assert len(fastest.rows) == 1 and fastest.rows[0][1] == "90"
    assert "3/4 = 75 % of the exact-model (oracle) flights" in _text(doc)
    assert "sigma = 0.01 rad" in _text(doc)
    for name in ("heading_targets", "heading_metrics", "heading_fastest"):
        assert list(csv.DictReader((out / "tables" / f"{name}.csv").open()))
    fig = next(b for b in doc.blocks if isinstance(b, Figure))
    assert fig.path == out / "figures" / "heading_vs_time.png"
    assert fig.path.stat().st_size > 10_000


def test_not_run_without_units(tmp_path):
    doc = Document("t")
    draw_sections(doc, [SECTION], {"mbrl/learning_curve/nominal/seed0": {"trials": []}},
                  tmp_path)
    assert "Not run" in _text(doc)
    assert not (tmp_path / "figures" / "heading_vs_time.png").exists()


def test_heading_runs_leave_the_beyond_comparison_and_the_yaw_limit(res, tmp_path):
    from ionocraft.report.mbrl_section import _beyond_units
    from ionocraft.report.yaw_limit_section import _controller_rows

    plain = _unit(4.0, 3.6)
    plain.pop("heading_traces")
    for r in plain["trials"] + plain["references"]:
        r["reward"] = "progress@20"
    both = {"mbrl/heading_step90_L20/nominal/seed0": res["mbrl/heading_step90_L20/nominal/"
                                                         "seed0"],
            "mbrl/limit_tracking_L20/nominal/seed0": plain}
    for key, heading in (("mbrl/heading_step90_L20/nominal/seed0", "step:90"),
                         ("mbrl/limit_tracking_L20/nominal/seed0", None)):
        d = tmp_path / "work" / key.replace("/", "__")
        d.mkdir(parents=True)
        (d / "config.json").write_text(json.dumps({"mbrl": {
            "heading": heading, "preset": "paper", "planner": {"name": "tracking"}}}))
    _, keys, _ = _beyond_units(both, tmp_path)
    assert keys == ["mbrl/limit_tracking_L20/nominal/seed0"]
    names = {r["controller"].split(":")[0] for r in _controller_rows(both)}
    assert names == {"limit_tracking_L20"}
    assert is_heading_run("mbrl/x/nominal/seed0", None, {"heading": "hold"})
    assert not is_heading_run("mbrl/x/nominal/seed0", plain, {"heading": None})


def test_heading_students_are_tabled_against_their_teacher(tmp_path: Path) -> None:
    """A heading teacher's distillation unit gives one row per controller, the time ratio to
    the teacher's, in the heading section (not the yaw-task distillation section)."""
    from ionocraft.report.distill_section import distill_units
    from ionocraft.report.heading_section import student_rows

    def rows(ctrl: str, t: float) -> list[dict]:
        return [{"controller": ctrl, "robot": r, "crashed": False, "max_angle_deg": 19.0,
                 "heading_time_to_tol_s": t, "heading_settled_rms_deg": 3.0,
                 "heading_overshoot_deg": 1.0, "heading_held": 0.0} for r in range(3)]

    unit = {"heading": "step:90", "preset": "paper", "condition": "nominal", "seed": 0,
            "teacher": rows("teacher", 4.0), "students": rows("dagger_2x32", 5.0)}
    res = {"distill/heading_step90_L20/nominal/seed0": unit}
    got = {r["controller"]: r for r in student_rows(res)}
    assert got["teacher"]["time_to_tol_s"] == 4.0 and got["dagger_2x32"]["flights"] == 3
    assert distill_units(res) == {}
    doc = Document("t")
    (tmp_path / "tables").mkdir()
    (tmp_path / "figures").mkdir()
    draw_sections(doc, [SECTION], res, tmp_path)
    text = doc.to_markdown()
    assert "1.25" in text
