"""The typed rows of :mod:`ionocraft.records` match what the code writes and the committed
units hold, and the module stays on the ground floor (standard library only)."""

from __future__ import annotations

import ast
import json
import sys
from pathlib import Path
from typing import get_args

from ionocraft import records

ROOT = Path(__file__).resolve().parents[1]
UNITS = sorted((ROOT / "docs" / "results").glob("*/units/*.json"))


def test_records_imports_only_the_standard_library():
    tree = ast.parse((ROOT / "src" / "ionocraft" / "records.py").read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}
    names |= {(n.module or "").split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom)}
    assert names <= set(sys.stdlib_module_names), names


def test_the_column_tuples_keep_their_order():
    key = ("condition", "seed", "trial", "robot", "controller", "steps")
    assert records.TRIAL_COLUMNS == key
    assert records.REFERENCE_COLUMNS == key
    assert get_args(records.FlightMetric) == records.FLIGHT_COLUMNS
    for cols in (records.TRIAL_ROW_COLUMNS, records.REFERENCE_ROW_COLUMNS):
        it = iter(cols)
        assert all(c in it for c in records.FLIGHT_COLUMNS), "flight metrics out of order"


def _unit_results(prefix: str) -> list[dict]:
    return [json.loads(p.read_text())["result"] for p in UNITS if p.name.startswith(prefix)]


def test_committed_mbrl_rows_hold_the_typed_columns():
    units = _unit_results("mbrl__")
    assert units
    must = set(records.TRIAL_COLUMNS) | set(records.FLIGHT_COLUMNS)  # older units lack some
    for res in units:
        for row in res["trials"]:
            assert must <= set(row), sorted(row)
        for row in res["references"]:
            assert must <= set(row) <= (set(records.REFERENCE_ROW_COLUMNS)
                                        | set(records.HEADING_COLUMNS)), sorted(row)


def test_heading_columns_are_the_heading_metrics():
    import numpy as np

    from ionocraft.heading.metrics import record_columns
    from ionocraft.rollout import Rollout

    fl = Rollout(np.zeros((1, 3, 12)), np.zeros((1, 2, 4)), np.full((1, 2), -1),
                 np.array([2]), np.array([3]), 0.01, 2)
    assert tuple(record_columns(fl, "step:90")) == records.HEADING_COLUMNS


def test_committed_yaw_limit_rows_are_yaw_limit_rows():
    units = _unit_results("yaw_limit__")
    assert units
    keys = records.YawLimitRow.__annotations__
    required = records.YawLimitRow.__required_keys__
    for row in units:
        assert set(row) <= set(keys), sorted(set(row) - set(keys))
        assert required <= set(row), sorted(required - set(row))


def test_a_flight_and_its_records_carry_the_typed_columns():
    import numpy as np

    from ionocraft.mbrl import MBRLConfig, run_reference, summarize

    cfg = MBRLConfig(n_robots=2, n_trials=1, max_steps=20)
    refs, flights = run_reference("hover", cfg, [1])
    assert tuple(flights[0].metrics()) == records.FLIGHT_COLUMNS
    assert tuple(refs[0]) == records.REFERENCE_ROW_COLUMNS
    (summary,) = summarize(refs)
    assert tuple(summary) == records.SUMMARY_COLUMNS
    assert np.isfinite(summary["median"])
