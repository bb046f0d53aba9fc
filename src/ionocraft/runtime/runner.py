"""Run a list of units with resume, atomic results, progress and a log file."""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ionocraft.runtime.executor import Executor, LocalExecutor, Unit
from ionocraft.runtime.store import UnitStore, fingerprint

log = logging.getLogger("ionocraft")

_current: dict[str, Any] = {}
"""The unit running in this process (local executor): its progress bar task and cost."""


def unit_progress(fraction: float, note: str = "") -> None:
    """Report progress inside the running unit (0..1) to the bar and the log.

    Called by long units (MBRL: after each trial). Without a bar (e.g. on a Ray worker) it
    only logs.
    """
    unit = _current.get("unit")
    if unit is None:       # outside the reproduction (e.g. ionocraft distill): no unit key
        log.info("%.0f %% %s", 100 * fraction, note)
    else:
        log.info("%s: %.0f %% %s", unit.key, 100 * fraction, note)
    progress, task = _current.get("progress"), _current.get("task")
    if progress is None or unit is None:
        return
    progress.update(task, completed=_current["base"] + unit.cost * min(max(fraction, 0), 1),
                    description=f"{_current['description']}: {unit.key} {note}")


def setup_logging(out: Path, verbose: bool = False) -> Path:
    """Log to ``<out>/run.log`` (always DEBUG) and stderr (WARNING unless verbose)."""
    from ionocraft.runtime.files import OutputPathError
    from ionocraft.runtime.folders import check_output_dir

    check_output_dir(out)
    path = out / "run.log"
    root = logging.getLogger("ionocraft")
    root.setLevel(logging.DEBUG)
    for h in list(root.handlers):
        if getattr(h, "_ionocraft", False):
            root.removeHandler(h)
            h.close()
    try:
        fh = logging.FileHandler(path)
    except OSError as exc:
        raise OutputPathError(f"cannot write the log {path}: {exc.strerror or exc}") from None
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    fh._ionocraft = True  # type: ignore[attr-defined]
    root.addHandler(fh)
    return path


RESULTS_VERSION = 2
"""The version of what a unit computes from its arguments; part of every unit's fingerprint.

Bumped when a change makes the same function and arguments give other numbers (a fixed bug,
a default that the arguments do not spell out), so that results stored by the older code are
refused (:class:`~ionocraft.runtime.store.StoreMismatch`, naming the file) instead of being
merged with new ones into one report. 1: results stored before the version existed; 2: the
one configuration path of ``ionocraft mbrl`` (issue 12: CEM's default of 100 candidates
everywhere, the Euler-angle singularity a stop reason in every experiment)."""


UNIT_VERSIONS: dict[str, int] = {"ionocraft.experiments.units:yaw_limit_unit": 3}
"""Functions whose numbers changed after :data:`RESULTS_VERSION`, with their own version, so
only their stored results are refused. 3 (the yaw limit): the robustness flights fly through
``rollout()`` with one noise stream per flight, where one generator served all flights (the
noise-free results are identical)."""


def results_version(fn: str) -> int:
    """The results version of unit function ``fn`` (``module:function``)."""
    return UNIT_VERSIONS.get(fn, RESULTS_VERSION)


def unit_fingerprint(unit: Unit) -> str:
    """The fingerprint a unit's stored result carries: its function, its arguments and
    its results version (:func:`results_version`)."""
    return fingerprint({"fn": unit.fn, "kwargs": unit.kwargs,
                        "version": results_version(unit.fn)})


def run_units(units: Sequence[Unit], store: UnitStore,
              executor: Executor, *, show_progress: bool = True,
              description: str = "units") -> dict[str, dict[str, Any]]:
    """Run every unit not already completed in ``store``; return all results by key.

    Completed units are skipped (their stored result is returned; a unit run now is
    returned as read back from the store, so both give the same report), so a rerun after an
    interruption resumes where the last run stopped. The progress bar's time estimate
    weighs units by their ``cost``.
    """
    keys = [u.key for u in units]
    if len(set(keys)) != len(keys):
        raise ValueError("unit keys must be unique")
    results: dict[str, dict[str, Any]] = {}
    todo: list[Unit] = []
    fps = {u.key: unit_fingerprint(u) for u in units}
    for u in units:
        prior = store.get(u.key, fps[u.key])
        if prior is None:
            todo.append(u)
        else:
            results[u.key] = prior
    log.info("%s: %d units, %d already complete, %d to run on %s", description, len(units),
             len(units) - len(todo), len(todo), executor.name)
    if not todo:
        return results
    jobs = [(u, str(store.workdir(u.key))) for u in todo]
    total = sum(u.cost for u in todo)
    progress = _progress(show_progress)
    with progress:
        done = 0
        task = progress.add_task(description, total=total, units=f"0/{len(todo)} units")
        base = 0.0
        local = isinstance(executor, LocalExecutor)
        jobs_iter = iter(jobs)

        def tracked() -> Any:  # tell unit_progress which unit runs (local executor only)
            for unit, workdir in jobs_iter:
                if local:
                    _current.update(unit=unit, progress=progress, task=task, base=base,
                                    description=description)
                yield unit, workdir

        for unit, result in executor.map(list(jobs) if not local else tracked()):
            done += 1
            base += unit.cost
            t = time.strftime("%H:%M:%S")
            store.put(unit.key, fps[unit.key], result)
            timing = getattr(executor, "timings", {}).get(unit.key)
            if timing is not None:
                store.put_timing(unit.key, {**dataclasses.asdict(timing),
                                             "finished": time.strftime("%Y-%m-%d %H:%M:%S")})
            # as stored (JSON, sorted keys): a report made now is the one `ionocraft report`
            # makes later from the store, tables byte for byte
            results[unit.key] = store.get(unit.key, fps[unit.key]) or result
            log.info("completed %s at %s", unit.key, t)
            progress.update(task, completed=base, units=f"{done}/{len(todo)} units",
                            description=f"{description}: {unit.key}")
        _current.clear()
    return results


def _progress(enabled: bool) -> Any:
    from rich.progress import (
        BarColumn,
        Progress,
        TaskProgressColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), TaskProgressColumn(),
                    TextColumn("{task.fields[units]}"), TimeElapsedColumn(), TextColumn("left"),
                    TimeRemainingColumn(), disable=not enabled, transient=False)
