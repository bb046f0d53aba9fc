"""The report's distillation section, drawn from three real unit files (tests/data/distill)."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from ionocraft.report.distill_section import SECTION, TRACE_EVERY, distill_units, targets
from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.sections import draw_sections

DATA = Path(__file__).parent / "data" / "distill"
LIMIT = (Path(__file__).parents[1] / "docs" / "results" / "limit_study" / "units"
         / "yaw_limit__paper__free__substep__L20.json")


def _load(*paths):
    res = {}
    for p in paths:
        d = json.loads(Path(p).read_text())
        res[d["key"]] = d["result"]
    return res


@pytest.fixture(scope="module")
def res():
    return _load(*sorted(DATA.glob("*.json")))


@pytest.fixture(scope="module")
def drawn(res, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    doc = Document("t")
    draw_sections(doc, [SECTION], res | _load(LIMIT), out)
    return doc, out


def _tables(doc):
    return [b for b in doc.blocks if isinstance(b, Table)]


def test_table_has_a_row_per_controller_with_pooled_medians(res, drawn):
    doc, out = drawn
    key = "distill/tracking_L20/variation/seed0"
    assert key in res and "distill/tracking_L20/nominal/seed0" in res
    units = [r for k, r in res.items() if k.startswith("distill/tracking_L20/variation/")]
    names = ["teacher"] + sorted({row["controller"] for r in units for row in r["students"]})
    table = next(t for t in _tables(doc) if "`variation`" in t.caption
                 and t.header[0] == "controller" and "median yaw (deg/s)" in t.header)
    assert len(table.rows) == len(names) == 9
    limit = _load(LIMIT)["yaw_limit/paper/free/substep/L20"]["yaw_rate_deg_s"]
    by_label = {row[0]: row for row in table.rows}
    for name in names:
        flights = [f for r in units for f in r["teacher"] + r["students"]
                   if f["controller"] == name]
        assert len(flights) == 10 * len(units)
        yaw = np.median([f["yaw_rate_deg_s"] for f in flights])
        if name == "teacher":
            label = "**teacher**"
        else:
            m, size = name.rsplit("_", 1)
            label = f"{m.removesuffix('_int8')} {size} {'int8' if '_int8' in m else 'float32'}"
        row = by_label[label]
        assert row[1] == f"{yaw:.1f}"
        assert row[2] == f"{np.median([f['published_metric_deg_s'] for f in flights]):.1f}"
        ratio = np.median([np.median([f["yaw_rate_deg_s"] for f in r["students"] + r["teacher"]
                                      if f["controller"] == name])
                           / np.median([f["yaw_rate_deg_s"] for f in r["teacher"]])
                           for r in units])
        assert row[3] == f"{100 * ratio:.0f} %"
        assert row[4] == f"{sum(f['crashed'] for f in flights)}/{len(flights)}"
        assert row[5] == f"{max(f['max_angle_deg'] for f in flights):.1f}"
        assert row[6] == f"{100 * yaw / limit:.0f} % of {limit:.1f}"
    rows = list(csv.DictReader((out / "tables" / "distill.csv").open()))
    assert len(rows) == 2 * 9 and json.loads((out / "tables" / "distill.json").read_text())


def test_without_a_yaw_limit_unit_the_fraction_is_a_dash(res, tmp_path):
    doc = Document("t")
    draw_sections(doc, [SECTION], res, tmp_path)
    table = next(t for t in _tables(doc) if t.header[0] == "controller"
                 and "median yaw (deg/s)" in t.header)
    assert all(row[-1] == "-" for row in table.rows)


def _row(controller, of_teacher, crashed, flights=100, size="2x32", yaw=20.0):
    return {"teacher": "t", "condition": "variation", "controller": controller,
            "method": controller.split("_")[0], "size": size, "int8": "_int8" in controller,
            "of_teacher": of_teacher, "crashed": crashed, "flights": flights,
            "median_yaw_deg_s": yaw}


def test_targets_met_and_not_met():
    flat = [_row("teacher", 1.0, 1, size=""),
            _row("dagger_2x32", 0.95, 2), _row("dagger_2x64", 0.85, 3, size="2x64"),
            _row("dagger_int8_2x64", 0.5, 50, size="2x64"),   # int8 is not a target row
            _row("bc_2x32", 0.90, 0)]
    got = {(r["controller"], r["target"].split()[0]): r["met"] for r in targets(flat)}
    assert got == {("dagger_2x32", "student"): True, ("dagger_2x32", "crash"): True,
                   ("dagger_2x64", "student"): False, ("dagger_2x64", "crash"): False,
                   ("bc_2x32", "student"): True, ("bc_2x32", "crash"): True}
    numbers = {(r["controller"], r["target"].split()[0]): r["numbers"] for r in targets(flat)}
    assert numbers[("dagger_2x64", "crash")] == "3/100 vs 1/100"
    assert numbers[("dagger_2x64", "student")].startswith("85 %")


def test_target_rows_in_the_report_follow_the_numbers(drawn):
    doc, _ = drawn
    table = next(t for t in _tables(doc) if t.header[2] == "target")
    assert {row[1] for row in table.rows} == {"dagger 2x32", "dagger 2x64", "bc 2x32",
                                              "bc 2x64"}
    for row in table.rows:
        if row[2].startswith("student"):
            pct = float(row[4].split(" %")[0])
            assert (row[3] == "met") == (pct >= 90)


def test_figures_labels_and_costs(drawn):
    doc, out = drawn
    figs = [b.path for b in doc.blocks if isinstance(b, Figure)]
    assert [p.name for p in figs] == ["distill_curves.png", "distill_robots.png",
                                      "distill_traces.png"]
    for p in figs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    labels = next(t for t in _tables(doc) if t.header[-1] == "teacher labels needed")
    assert len(labels.rows) == 2 * 2 * 2        # conditions x methods x sizes
    costs = next(t for t in _tables(doc) if t.header[1] == "MACs per step")
    assert costs.rows[0][1].startswith("0 ")    # tracking: a law, no network
    assert [r[0] for r in costs.rows[1:]] == ["student 2x32 (DAgger or BC)",
                                              "student 2x64 (DAgger or BC)"]
    assert costs.rows[1][1] == "1,568" and costs.rows[1][3] == f"{322.5e6 / 1568:,.0f}"
    assert "ionocraft bench distill" in costs.caption


def test_not_run_without_distill_units(tmp_path):
    doc = Document("t")
    draw_sections(doc, [SECTION], {"yaw_limit/paper/free/substep/L20": {}}, tmp_path)
    assert [b.text for b in doc.blocks if isinstance(b, Paragraph)] == [
        "*Not run (`ionocraft reproduce --beyond`).*"]


def test_units_grouped_and_section_registered(res):
    from ionocraft.experiments import distill
    from ionocraft.report.reproduction import sections

    assert TRACE_EVERY == distill.TRACE_EVERY
    groups = distill_units(res)
    assert list(groups) == [("tracking_L20", "nominal"), ("tracking_L20", "variation")]
    assert [r["seed"] for r in groups[("tracking_L20", "variation")]] == [0, 1]
    titles = [s.title for s in sections()]
    assert titles[titles.index("The yaw limit: how fast this robot can yaw") + 1] == \
        SECTION.title
