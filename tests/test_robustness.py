"""The robustness study: its units, the nominal-robot reference and its report section."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.experiments.reproduce import build_units
from ionocraft.experiments.reproduce_config import load_config
from ionocraft.experiments.robustness import RobustnessController, RobustnessSection
from ionocraft.runtime.config import ConfigError


def test_every_unit_flies_its_effects_robot_table_in_the_variation_condition():
    units = {u.key: u for u in build_units(load_config(beyond=True))
             if u.key.startswith("robustness/")}
    u = units["robustness/physical/tether_mid/tracking/seed0"]
    c = u.kwargs["config"]
    assert c["condition"] == "variation" and c["preset"] == "physical"
    assert c["robot"]["tether_stiffness_N_m_rad"] == pytest.approx(3e-9)
    assert "stabilised" in u.kwargs["references"]
    none = units["robustness/paper/none/black_box/seed0"]
    assert none.kwargs["config"].get("robot", {}) == {}
    com = units["robustness/paper/com_mid/grey_box/seed0"].kwargs["config"]["robot"]
    assert com["com_offset_m"][1] < 7.07e-5  # a fraction of the paper preset's torque arm


def test_bad_sections_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match="robustness.effects"):
        RobustnessSection(effects=["wind"])
    with pytest.raises(ConfigError, match="strengths"):
        RobustnessController("x", strengths=["huge"])
    with pytest.raises(ConfigError, match="each preset once"):
        RobustnessSection(controllers=[RobustnessController("a"), RobustnessController("a")])


def test_stabilised_reference_is_designed_on_the_nominal_preset():
    """The reference's feedback uses the preset's nominal inertia whatever the robot table."""
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.mbrl.references import reference_controller
    from ionocraft.mbrl.streams import build_robots
    from ionocraft.params import get_preset

    cfg = MBRLConfig.from_dict({"preset": "paper", "n_robots": 3, "n_trials": 1,
                                "robot": {"inertia_set": "imu_5mm_x_error"}})
    ctrl = reference_controller("stabilised", cfg, 1, build_robots(cfg))
    assert ctrl.ctrl._ixx == pytest.approx(get_preset("paper").inertia[0, 0])
    assert cfg.params.inertia[0, 0] != pytest.approx(get_preset("paper").inertia[0, 0])
    ctrl.reset()
    x = np.zeros((3, 12))
    x[1, 5] = 0.1  # robot 1 rolled: the feedback differs for it alone
    u = ctrl.act(x[[0, 1]], np.array([0, 1]))
    assert u.shape == (2, 4) and not np.allclose(u[0], u[1])


def test_stabilised_reference_flies_the_paper_robot_without_crashing():
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.mbrl.references import run_reference

    cfg = MBRLConfig.from_dict({"preset": "paper", "n_robots": 4, "n_trials": 1,
                                "max_steps": 300, "condition": "variation"})
    rows, _ = run_reference("stabilised", cfg)
    assert len(rows) == 4 and not any(r["crashed"] for r in rows)
    assert min(r["yaw_rate_deg_s"] for r in rows) > 2.0  # the bracket's yaw, kept level


def _unit(yaws, crashes, trial_yaw=None, refs=("stabilised",)):
    trials = [{"trial": 0, "yaw_rate_deg_s": 1.0, "crashed": True, "controller": "random"}]
    trials += [{"trial": 3, "yaw_rate_deg_s": y, "crashed": False, "controller": "mbrl",
                "model_data_s": 21.0} for y in (trial_yaw or yaws)]
    references = [{"trial": 1, "controller": ref, "yaw_rate_deg_s": y, "crashed": c}
                  for ref in refs for y, c in zip(yaws, crashes, strict=True)]
    return {"trials": trials, "references": references}


def test_report_section_compares_each_controller_with_itself_on_the_nominal_robot(tmp_path):
    from ionocraft.report.document import Document
    from ionocraft.report.robustness_section import SECTION, table_rows, targets

    res = {"robustness/paper/none/tracking/seed0": _unit([10, 10, 10], [False] * 3),
           "robustness/paper/tether_mid/tracking/seed0": _unit(
               [4, 4, 4], [False, True, False], trial_yaw=[9, 9, 9]),
           "robustness/paper/tether_high/tracking/seed0": _unit([2, 2, 2], [False] * 3)}
    rows = {(r["robot"], r["line"]): r for r in table_rows(res)}
    assert rows[("tether_mid", "stabilised")]["yaw_share"] == pytest.approx(0.4)
    assert rows[("tether_mid", "tracking")]["yaw_share"] == pytest.approx(0.9)
    tg = targets(table_rows(res))
    assert [(t["line"], t["yaw_met"], t["crash_met"]) for t in tg] == [("tracking", True, True)]
    (tmp_path / "tables").mkdir()
    doc = Document("t")
    SECTION.draw(doc, res, tmp_path)
    text = doc.to_markdown(tmp_path)
    assert "stabilised bracket (nominal design) loses at mid (40 % of its yaw, crashed 1/3)" in text
    assert "learned keeps it at mid (tracking (learned): 90 %)" in text
    assert (tmp_path / "figures" / "robustness_paper.png").exists()
    assert (tmp_path / "tables" / "robustness_targets.csv").exists()


def test_an_effect_every_controller_loses_to_is_called_a_limit_of_the_robot():
    """... only where an exact-model planner (the oracle MPC) flew and lost too."""
    from ionocraft.report.robustness_section import effect_statements, table_rows

    refs = ("stabilised", "oracle")
    res = {"robustness/paper/none/tracking/seed0": _unit([10, 10], [False] * 2, refs=refs),
           "robustness/paper/tether_mid/tracking/seed0": _unit([1, 1], [False] * 2,
                                                               refs=refs)}
    text = " ".join(effect_statements(table_rows(res)))
    assert "learned loses at mid (tracking (learned): 10 %" in text
    assert "limits what this robot" not in text  # the tracking law's oracle knows no effect
    res["robustness/paper/none/black_box/seed0"] = _unit([10, 10], [False] * 2,
                                                         refs=("oracle",))
    res["robustness/paper/tether_mid/black_box/seed0"] = _unit([1, 1], [False] * 2,
                                                               refs=("oracle",))
    assert "the effect limits what this robot can do" in " ".join(
        effect_statements(table_rows(res)))
    res["robustness/paper/tether_mid/black_box/seed0"] = _unit([1, 1], [False] * 2,
                                                               trial_yaw=[9, 9],
                                                               refs=("oracle",))
    assert "limits what this robot" not in " ".join(effect_statements(table_rows(res)))
