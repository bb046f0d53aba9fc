"""Typed configs, atomic stores, executors."""

import json
import re
from dataclasses import dataclass, field
from typing import Literal

import pytest

from ionocraft.runtime.config import ConfigError, dumps_toml, from_dict, load_toml, to_dict
from ionocraft.runtime.executor import LocalExecutor, Unit, make_executor
from ionocraft.runtime.runner import run_units
from ionocraft.runtime.store import (
    CorruptFile,
    StoreMismatch,
    UnitStore,
    atomic_write_text,
    read_json,
)


@dataclass(frozen=True)
class Inner:
    robots: int = 2
    eps_s: list[float] = field(default_factory=lambda: [0.01, 0.02])

    def __post_init__(self):
        if self.robots < 1:
            raise ConfigError(f"inner.robots must be >= 1, got {self.robots}")


@dataclass(frozen=True)
class Outer:
    seed: int = 0
    planner: Literal["random", "cem"] = "random"
    name: str | None = None
    inner: Inner = field(default_factory=Inner)


def test_config_round_trip(tmp_path):
    cfg = from_dict(Outer, {"seed": 3, "inner": {"robots": 5, "eps_s": [1, 2.5]}})
    assert cfg.inner.eps_s == [1.0, 2.5] and cfg.seed == 3
    path = tmp_path / "c.toml"
    path.write_text(dumps_toml(to_dict(cfg)))
    assert from_dict(Outer, load_toml(path)) == cfg


@pytest.mark.parametrize("data, message", [
    ({"sed": 1}, r"unknown key\(s\) \['sed'\]"),
    ({"inner": {"robot": 1}}, r"unknown key\(s\) \['robot'\] in \[inner\]"),
    ({"seed": "1"}, "seed: expected an integer"),
    ({"seed": 1.5}, "seed: expected an integer"),
    ({"planner": "mppi"}, "planner: must be one of"),
    ({"inner": {"eps_s": [0.1, "x"]}}, r"inner.eps_s\[1\]: expected a number"),
    ({"inner": {"robots": 0}}, "inner.robots must be >= 1"),
    ({"inner": 3}, "inner: expected a table"),
])
def test_config_errors_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        from_dict(Outer, data)


def test_bad_toml_names_the_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("seed = = 1")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_toml(p)


def test_atomic_write_leaves_no_temporary_files(tmp_path):
    atomic_write_text(tmp_path / "a.txt", "one")
    atomic_write_text(tmp_path / "a.txt", "two")
    assert (tmp_path / "a.txt").read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_corrupt_json_is_reported(tmp_path):
    p = tmp_path / "r.json"
    p.write_text('{"key": 1, "res')
    with pytest.raises(CorruptFile, match="truncated or corrupt"):
        read_json(p)


def test_unit_store_resume_and_mismatch(tmp_path, monkeypatch):
    import ionocraft.runtime.store as store_mod

    calls = []
    real = store_mod.fingerprint

    def counting(obj, workdir=None):
        calls.append(obj)
        return {"hash": real(obj)}

    monkeypatch.setattr(store_mod, "fingerprint_unit", counting)
    units = [Unit(key=f"u/{i}", fn="ionocraft.runtime.store:fingerprint_unit",
                  kwargs={"obj": i}) for i in range(3)]
    store = UnitStore(tmp_path)
    first = run_units(units, store, LocalExecutor(), show_progress=False)
    assert len(calls) == 3
    again = run_units(units, store, LocalExecutor(), show_progress=False)
    assert again == first and len(calls) == 3  # nothing re-run
    changed = [Unit(key="u/0", fn=units[0].fn, kwargs={"obj": 99})]
    with pytest.raises(StoreMismatch, match="different configuration"):
        run_units(changed, store, LocalExecutor(), show_progress=False)
    rec = json.loads(store.path("u/1").read_text())
    assert rec["key"] == "u/1" and "config_fingerprint" in rec


def test_results_of_another_version_are_refused(tmp_path, monkeypatch):
    """The same function and arguments stored by older code (another RESULTS_VERSION, or none:
    the fingerprint before the version existed) are not mixed with new results."""
    import ionocraft.runtime.runner as runner
    from ionocraft.runtime.store import fingerprint

    unit = Unit(key="u/0", fn="ionocraft.runtime.store:fingerprint_unit", kwargs={"obj": 1})
    store = UnitStore(tmp_path)
    store.put("u/0", fingerprint({"fn": unit.fn, "kwargs": unit.kwargs}), {"hash": "old"})
    with pytest.raises(StoreMismatch, match="results version"):
        run_units([unit], store, LocalExecutor(), show_progress=False)
    store.path("u/0").unlink()
    run_units([unit], store, LocalExecutor(), show_progress=False)
    assert run_units([unit], store, LocalExecutor(), show_progress=False)  # same version: kept
    monkeypatch.setattr(runner, "RESULTS_VERSION", runner.RESULTS_VERSION + 1)
    with pytest.raises(StoreMismatch, match=re.escape(store.path("u/0").name)):
        run_units([unit], store, LocalExecutor(), show_progress=False)


def test_unknown_executor():
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("dask")


def test_ray_executor_matches_local(tmp_path):
    pytest.importorskip("ray")
    from ionocraft.runtime.executor import RayExecutor

    units = [Unit(key=f"fp/{i}", fn="ionocraft.runtime.store:fingerprint_unit",
                  kwargs={"obj": [i, "x"]}) for i in range(4)]
    local = run_units(units, UnitStore(tmp_path / "a"), LocalExecutor(), show_progress=False)
    ex = RayExecutor(num_cpus=2)
    try:
        remote = run_units(units, UnitStore(tmp_path / "b"), ex, show_progress=False)
    finally:
        ex.close()
    assert remote == local


def _probe(tag, workdir):
    """A unit for the process executor: what its worker process sees."""
    import os

    if tag == "boom":
        raise RuntimeError("unit boom failed")
    return {"tag": tag, "pid": os.getpid(), "omp": os.environ.get("OMP_NUM_THREADS"),
            "budget": os.environ.get("IONOCRAFT_THREADS"),
            "wait": os.environ.get("OMP_WAIT_POLICY")}


def test_process_executor_runs_units_in_workers_with_their_thread_share(tmp_path):
    from ionocraft.runtime.executor import ProcessExecutor

    units = [Unit(key=f"p/{i}", fn="test_runtime:_probe", kwargs={"tag": str(i)},
                  cost=float(i)) for i in range(4)]
    ex = ProcessExecutor(workers=2, threads=1)
    store = UnitStore(tmp_path)
    try:
        got = run_units(units, store, ex, show_progress=False)
    finally:
        ex.close()
    assert sorted(got) == [u.key for u in units]
    assert {r["tag"] for r in got.values()} == {"0", "1", "2", "3"}
    assert all(r["omp"] == "1" and r["budget"] == "1" and r["wait"] == "PASSIVE"
               for r in got.values())
    import os

    # each unit in a fresh process (its peak memory its own), never this one
    assert len({r["pid"] for r in got.values()}) == 4
    assert os.getpid() not in {r["pid"] for r in got.values()}
    timings = store.timings()["units"]
    assert set(timings) == set(got) and all(t["executor"] == "processes" and t["wall_s"] >= 0
                                            for t in timings.values())
    # the same units in this process give the same results (but the pid and thread env)
    local = run_units(units, UnitStore(tmp_path / "local"), LocalExecutor(),
                      show_progress=False)
    assert {k: r["tag"] for k, r in local.items()} == {k: r["tag"] for k, r in got.items()}


def test_process_executor_starts_the_costliest_first_and_reports_a_failure(tmp_path):
    from ionocraft.runtime.executor import ProcessExecutor

    units = [Unit(key=f"c/{i}", fn="test_runtime:_probe", kwargs={"tag": str(i)}, cost=c)
             for i, c in enumerate([1.0, 5.0, 3.0])]
    ex = ProcessExecutor(workers=1, threads=1)
    try:
        order = [u.key for u, _ in ex.map([(u, str(tmp_path / u.key)) for u in units])]
    finally:
        ex.close()
    assert order == ["c/1", "c/2", "c/0"]
    bad = [Unit(key="b/0", fn="test_runtime:_probe", kwargs={"tag": "boom"})]
    ex = ProcessExecutor(workers=1, threads=1)
    store = UnitStore(tmp_path / "bad")
    try:
        with pytest.raises(RuntimeError, match="unit boom failed"):
            run_units(bad, store, ex, show_progress=False)
    finally:
        ex.close()
    assert store.record("b/0") is None  # nothing stored for a failed unit


def test_make_executor_checks_its_options():
    with pytest.raises(ValueError, match="--workers only applies to --executor processes"):
        make_executor("local", workers=2)
    with pytest.raises(ValueError, match="--address only applies to --executor ray"):
        make_executor("processes", address="auto")
    with pytest.raises(ValueError, match="workers must be >= 1"):
        make_executor("processes", workers=0)


def test_process_executor_counts_robot_workers_against_the_thread_budget(monkeypatch):
    """Units that each start N robot processes: budget // N units at once, N threads each,
    so that units x robot workers do not outnumber the cores."""
    from ionocraft.runtime.executor import ProcessExecutor
    from ionocraft.runtime.resources import Resources

    monkeypatch.setenv("IONOCRAFT_THREADS", "4")
    ex = make_executor("processes", resources=Resources.resolve(robot_workers=2, cuda=False))
    assert isinstance(ex, ProcessExecutor) and (ex.workers, ex.threads) == (2, 2)
    ex = make_executor("processes", resources=Resources(threads=4, robot_workers=8))
    assert (ex.workers, ex.threads) == (1, 4)           # more robot workers than cores
    ex = make_executor("processes")
    assert (ex.workers, ex.threads) == (4, 1)
    with pytest.raises(ValueError, match="robot workers must be a positive integer"):
        ProcessExecutor(resources=Resources(threads=4, robot_workers=0))


def _with_helper(mib, workdir):
    """A unit that reports a helper process's peak memory (as robot workers do)."""
    from ionocraft.runtime.executor import note_child_peak

    note_child_peak(mib)
    return {"ok": True}


def test_a_units_peak_memory_counts_its_helper_processes(tmp_path):
    from ionocraft.runtime.executor import peak_rss_mib, timed_run_unit

    unit = Unit(key="h/0", fn="test_runtime:_with_helper", kwargs={"mib": 5000.0})
    _, timing = timed_run_unit(unit, str(tmp_path / "h0"), "local")
    assert 5000.0 + 0.9 * peak_rss_mib() <= timing.peak_rss_mib <= 5000.0 + peak_rss_mib()
    # the next unit in this process does not inherit it
    unit = Unit(key="h/1", fn="test_runtime:_with_helper", kwargs={"mib": 0.0})
    _, timing = timed_run_unit(unit, str(tmp_path / "h1"), "local")
    assert timing.peak_rss_mib <= peak_rss_mib()
