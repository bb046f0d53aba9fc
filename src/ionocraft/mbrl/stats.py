"""Summary statistics of MBRL records."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ionocraft.records import CRASHED, FLIGHT_TIME, PUBLISHED, YAW_RATE, SummaryRow


def summarize(records: Sequence[Mapping[str, Any]], key: str = YAW_RATE) -> list[SummaryRow]:
    """Per (controller, trial): median, 35/65/5/95th percentiles, max, crash rate
    (:class:`~ionocraft.records.SummaryRow`) of the ``key`` column of trial or reference rows
    (:class:`~ionocraft.records.TrialRow`, :class:`~ionocraft.records.ReferenceRow`)."""
    groups: dict[tuple[str, int], list[Mapping[str, Any]]] = {}
    for rec in records:
        groups.setdefault((str(rec["controller"]), int(rec["trial"])), []).append(rec)
    out: list[SummaryRow] = []
    for (ctrl, trial), recs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        v = np.array([float(r[key]) for r in recs])
        pub = np.array([float(r[PUBLISHED]) for r in recs])
        out.append({
            "controller": ctrl, "trial": trial, "n": len(recs),
            "median": float(np.nanmedian(v)), "p5": float(np.nanpercentile(v, 5)),
            "p35": float(np.nanpercentile(v, 35)), "p65": float(np.nanpercentile(v, 65)),
            "p95": float(np.nanpercentile(v, 95)), "max": float(np.nanmax(v)),
            "published_median": float(np.nanmedian(pub)),
            "published_max": float(np.nanmax(pub)),
            "crash_rate": float(np.mean([bool(r[CRASHED]) for r in recs])),
            "mean_flight_time_s": float(np.mean([float(r[FLIGHT_TIME]) for r in recs])),
            "model_data_s_median": float(np.median([float(r.get("model_data_s", 0.0) or 0.0)
                                                    for r in recs])),
        })
    return out
