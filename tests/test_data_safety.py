"""Nothing lost, nothing silently wrong (issue 15): --restart keeps foreign files, resume
refuses incomplete runs, reproduce validates before it writes and reports every stored
unit, one atomic writer and a folder lock, every reader names the damaged file, output
paths give clear errors, files are created 0644."""

import json
import os
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import tiny_mbrl_config
from ionocraft.experiments.mbrl import (
    InconsistentRun,
    RunLayout,
    discard_run,
    load_config,
    load_flights,
    read_csv,
    read_run_config,
    run_experiment,
    write_csv,
)
from ionocraft.runtime.config import ConfigError, load_toml
from ionocraft.runtime.files import (
    CorruptFile,
    OutputPathError,
    atomic_write_bytes,
    atomic_write_text,
)
from ionocraft.runtime.folders import LOCK_NAME, FolderLock, FolderLocked, check_output_dir
from ionocraft.runtime.readers import read_csv_rows, read_json, read_npz
from ionocraft.runtime.store import StoreMismatch, UnitStore, read_unit

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


pytestmark = pytest.mark.usefixtures("one_torch_thread")


tiny = tiny_mbrl_config


CLI = ["mbrl", "--robots", "2", "--trials", "1", "--steps", "20", "--candidates", "8",
       "--horizon", "2", "--hidden", "8", "--layers", "1", "--epochs", "1",
       "--references", "hover"]


def listing(root: Path, lock: bool = False) -> dict[str, bytes]:
    """Every file's bytes (the lock file's holder line changes with each run: left out)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and (lock or p.name != LOCK_NAME)}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished tiny run (2 robots, trials 0..2, the hover and Lie-bracket references)."""
    out = tmp_path_factory.mktemp("run") / "run"
    torch.set_num_threads(1)
    run_experiment(tiny(), out, references=["hover", "lie_bracket"], reference_trials=2,
                   keep_models="all")
    return out


def copy_run(run_dir, tmp_path):
    import shutil

    dst = tmp_path / "run"
    shutil.copytree(run_dir, dst)
    return dst


# --------------------------------------------------------------------------- 1. --restart
def test_restart_deletes_only_the_runs_files(tmp_path, capsys):
    from ionocraft.cli import main

    out = tmp_path / "run"
    assert main([*CLI, "--out", str(out)]) == 0
    written = set(listing(out, lock=True))
    assert {"config.json", "trials.csv", "flights/trial_1.npz", "models/last.json",
            "figures/learning_curve.png", LOCK_NAME} <= written
    # every file the run and its figures wrote is one the layout knows (no drift)
    assert {str(p.relative_to(out)) for p in RunLayout(out).run_files()} == written - {
        LOCK_NAME}
    mine = {"flights/my_flight.npz": b"mine", "figures/my_plot.png": b"png",
            "models/notes.txt": b"notes", "notes.md": b"# mine", "flights/trial_x.npz": b"x"}
    for name, data in mine.items():
        (out / name).write_bytes(data)
    assert main([*CLI, "--restart", "--out", str(out)]) == 0
    after = listing(out)
    for name, data in mine.items():
        assert after[name] == data, f"--restart deleted or changed the user's {name}"
    assert "trials.csv" in after and "flights/trial_1.npz" in after  # the run again


def test_restart_refuses_a_foreign_folder_and_deletes_nothing(tmp_path, capsys):
    from ionocraft.cli import main

    for i, cfg in enumerate(({"mbrl": {"n_robots": "many"}},
                             {"mbrl": {}, "comment": "not ours"},
                             {"mbrl": {}, "references": ["hover"], "reference_trials": 1,
                              "oracle_trials": 1},
                             ["mbrl"])):
        other = tmp_path / f"foreign{i}"
        (other / "models").mkdir(parents=True)
        (other / "figures").mkdir()
        (other / "config.json").write_text(json.dumps(cfg))
        (other / "models" / "last.json").write_text("{}")
        (other / "models" / "trial_1.safetensors").write_bytes(b"weights")
        (other / "figures" / "learning_curve.png").write_bytes(b"png")
        before = listing(other, lock=True)
        assert main([*CLI, "--restart", "--out", str(other)]) == 2
        err = capsys.readouterr().err
        assert "--restart" in err and "config.json" in err and "nothing deleted" in err
        assert listing(other, lock=True) == before  # not a byte changed, no lock file
    with pytest.raises(InconsistentRun, match="missing"):
        discard_run(tmp_path / "foreign0" / "models")
    assert discard_run(tmp_path / "does_not_exist") == []


def test_read_run_config_checks_the_whole_shape(run_dir, tmp_path):
    cfg, d = read_run_config(run_dir)
    assert cfg == tiny() and load_config(run_dir / "config.json") == cfg
    bad = tmp_path / "config.json"
    for change, message in ((lambda d: d.pop("params"), r"no \['params'\] entries"),
                            (lambda d: d.update(extra=1), r"unknown entries \['extra'\]"),
                            (lambda d: d.update(references=["wind"]), "'references'"),
                            (lambda d: d.update(reference_trials=0), "reference_trials"),
                            (lambda d: d["mbrl"].update(n_robots=True), "n_robots"),
                            (lambda d: d["mbrl"].update(robots=2), "robots")):
        dd = json.loads(json.dumps(d))
        change(dd)
        bad.write_text(json.dumps(dd))
        with pytest.raises(CorruptFile, match=message):
            read_run_config(bad)


# --------------------------------------------------------------------------- 2. resume
def _resume(out, refs=("hover", "lie_bracket")):
    return run_experiment(tiny(), out, references=list(refs), reference_trials=2,
                          keep_models="all", resume=True)


def test_resume_of_a_complete_or_cleanly_cut_run_continues(run_dir, tmp_path):
    out = copy_run(run_dir, tmp_path)
    rows = read_csv(out / "trials.csv")
    write_csv(out / "trials.csv", [r for r in rows if r["trial"] <= 1])  # cut after trial 1
    _resume(out)  # trial_2.npz is still there (written before the table): flown again
    strip = [{k: v for k, v in r.items() if k not in ("plan_ms", "train_s")} for r in rows]
    again = [{k: v for k, v in r.items() if k not in ("plan_ms", "train_s")}
             for r in read_csv(out / "trials.csv")]
    assert json.dumps(again) == json.dumps(strip)


@pytest.mark.parametrize("damage, culprit, message", [
    ("drop_trial_row", "trials.csv", "rows of trial 1, expected one per robot"),
    ("drop_reference_row", "references.csv", "rows of reference 'hover'"),
    ("drop_noise_free", "references.csv", "lie_bracket_noise_free"),
    ("drop_middle_trial", "trials.csv", "without gaps"),
    ("delete_flights", "trial_1.npz", "is missing"),
    ("delete_ref_flights", "ref_hover.npz", "is missing"),
    ("steps_differ", "trial_1.npz", "does not match trials.csv"),
    ("other_seed_rows", "trials.csv", "seed"),
    ("truncated_csv", "trials.csv", "truncated"),
    ("truncated_npz", "trial_1.npz", "truncated or corrupt"),
])
def test_resume_refuses_incomplete_runs_naming_the_file(run_dir, tmp_path, damage, culprit,
                                                       message):
    out = copy_run(run_dir, tmp_path)
    rows, refs = read_csv(out / "trials.csv"), read_csv(out / "references.csv")
    if damage == "drop_trial_row":
        write_csv(out / "trials.csv", [r for r in rows if not (r["trial"] == 1
                                                               and r["robot"] == 1)])
    elif damage == "drop_reference_row":
        write_csv(out / "references.csv", refs[1:])
    elif damage == "drop_noise_free":
        write_csv(out / "references.csv", [r for r in refs
                                           if r["controller"] != "lie_bracket_noise_free"])
    elif damage == "drop_middle_trial":
        write_csv(out / "trials.csv", [r for r in rows if r["trial"] != 1])
    elif damage == "delete_flights":
        (out / "flights" / "trial_1.npz").unlink()
    elif damage == "delete_ref_flights":
        (out / "flights" / "ref_hover.npz").unlink()
    elif damage == "steps_differ":
        with np.load(out / "flights" / "trial_1.npz") as d:
            arrays = {k: d[k] for k in d.files}
        arrays["steps"] = arrays["steps"].copy()
        arrays["steps"][0] -= 3
        np.savez_compressed(out / "flights" / "trial_1.npz", **arrays)
    elif damage == "other_seed_rows":
        write_csv(out / "trials.csv", [dict(r, seed=7) for r in rows])
    elif damage == "truncated_csv":
        text = (out / "trials.csv").read_text()
        (out / "trials.csv").write_text(text[: len(text) // 2])
    elif damage == "truncated_npz":
        p = out / "flights" / "trial_1.npz"
        p.write_bytes(p.read_bytes()[:200])
    before = listing(out)
    with pytest.raises(CorruptFile, match=message) as info:
        _resume(out)
    assert culprit in str(info.value)
    assert listing(out) == before  # nothing was run or rewritten


def test_cli_resume_of_a_damaged_run_exits_2_naming_the_file(tmp_path, capsys):
    from ionocraft.cli import main

    out = tmp_path / "run"
    assert main([*CLI, "--out", str(out)]) == 0
    rows = read_csv(out / "trials.csv")
    write_csv(out / "trials.csv", rows[:-1])
    assert main([*CLI, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "trials.csv" in err and "Traceback" not in err


# --------------------------------------------------------------------------- 3. reproduce
SMALL = """
[controllability]
presets = ["paper"]
depth = 0
[lie_table]
presets = ["paper"]
eps_s = [0.02, 0.08]
phases = [1]
[crash_claim]
eps_s = [0.08]
robots = 2
noise_std = [0.0]
[stabilised]
eps_s = [0.12]
robots = 2
variation = [false]
"""


def test_reproduce_validates_before_writing_and_reports_every_stored_unit(tmp_path):
    from ionocraft.experiments.reproduce import (
        RunMismatch,
        read_run_meta,
        reproduce,
        run_is_quick,
    )

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    reproduce(out, quick=True, config=cfg, show_progress=False, only=["lie_table"])
    reproduce(out, quick=True, config=cfg, show_progress=False, only=["crash_claim"])
    report = (out / "report.md").read_text()
    table2 = report.split("Table II", 1)[1].split("\n## ", 1)[0]
    assert "Not run" not in table2  # --only crash_claim kept the stored Table II
    assert "Quick run" in report
    meta = read_run_meta(out)
    assert meta["quick"] is True and len(meta["runs"]) == 2 and run_is_quick(out)
    assert meta["runs"][1]["only"] == ["crash_claim"]
    assert (out / "config.toml").read_text().startswith("# quick = true\n")
    before = listing(out)

    bad = tmp_path / "bad.toml"
    for text, error, message in (
            ("[crash_claim]\nrobots = 0\n", ConfigError, "crash_claim.robots"),
            ("[mbrl.base]\nn_robots = true\n", ConfigError, "n_robots"),
            (SMALL.replace("eps_s = [0.02, 0.08]", "eps_s = [0.03]"), StoreMismatch,
             "lie_table__paper.json")):
        bad.write_text(text)
        with pytest.raises(error, match=message):
            reproduce(out, quick=True, config=bad, show_progress=False,
                      only=["lie_table"])
        assert listing(out) == before  # the old config.toml (and everything else) intact
    # a full-size --only into a --quick folder: refused, nothing changed
    with pytest.raises(RunMismatch, match="holds a --quick run"):
        reproduce(out, quick=False, config=cfg, show_progress=False, only=["lie_table"])
    with pytest.raises(ValueError, match="matches no unit"):
        reproduce(out, quick=True, config=cfg, show_progress=False, only=["nothing"])
    assert listing(out) == before
    # a damaged unit file is named before anything is written
    unit = out / "units" / "lie_table__paper.json"
    rec = json.loads(unit.read_text())
    rec["result"]["preset"] = "edited"
    unit.write_text(json.dumps(rec))
    with pytest.raises(CorruptFile, match="lie_table__paper.json: fails its checksum"):
        reproduce(out, quick=True, config=cfg, show_progress=False, only=["crash_claim"])


def test_reproduce_refuses_mbrl_units_that_cannot_run_here(tmp_path, monkeypatch):
    from ionocraft.experiments.reproduce import reproduce

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfg = tmp_path / "gpu.toml"
    cfg.write_text("[mbrl.base]\ndevice = 'cuda:99'\n")
    with pytest.raises(ConfigError, match="device: 'cuda:99' is not available"):
        reproduce(tmp_path / "out", quick=True, config=cfg, show_progress=False,
                  only=["mbrl/learning_curve/nominal"])
    assert not (tmp_path / "out").exists()


def test_legacy_quick_comment_is_still_read(tmp_path):
    from ionocraft.experiments.reproduce import read_run_meta, run_is_quick

    (tmp_path / "config.toml").write_text("# quick = true\nseed = 0\n")
    assert read_run_meta(tmp_path)["legacy"] and run_is_quick(tmp_path)
    (tmp_path / "run_meta.json").write_text('{"quick": "yes"}')
    with pytest.raises(CorruptFile, match="run_meta.json"):
        read_run_meta(tmp_path)


# --------------------------------------------------------------------------- 4. writes, lock
_HOLDER = """
import sys, time
from ionocraft.runtime.folders import FolderLock
lock = FolderLock(sys.argv[1]); lock.acquire()
print("locked", flush=True)
time.sleep(120)
"""


def test_second_process_on_a_folder_is_refused_naming_the_holder(tmp_path, capsys):
    from ionocraft.cli import main

    out = tmp_path / "shared"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], env=ENV,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(FolderLocked, match=rf"in use by another ionocraft process \(pid "
                                               rf"{holder.pid} on .*, started "):
            run_experiment(tiny(n_trials=0), out, references=[])
        assert main([*CLI, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"pid {holder.pid}" in err and "Traceback" not in err
        assert not (out / "config.json").exists()  # the refused run wrote nothing
    finally:
        holder.kill()
        holder.wait()
    with FolderLock(out), FolderLock(out):  # free once the holder is gone; re-entrant
        pass


_SECOND = """
import sys, time
from pathlib import Path
from ionocraft.cli import build_parser, main
import ionocraft.experiments.mbrl, ionocraft.report.mbrl_plots  # noqa: E401
build_parser()  # every import done before the trigger: the run starts at once
trigger = Path(sys.argv[1])
while not trigger.exists():
    time.sleep(0.01)
sys.exit(main(sys.argv[2:]))
"""


def test_two_cli_runs_on_one_folder_second_refuses(tmp_path):
    out = tmp_path / "run"
    args = [*CLI, "--steps", "300", "--trials", "2", "--out", str(out)]
    trigger = tmp_path / "go"
    second = subprocess.Popen([sys.executable, "-c", _SECOND, str(trigger), *args], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    first = subprocess.Popen([sys.executable, "-m", "ionocraft", *args], env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (out / "config.json").exists():
        time.sleep(0.01)
    trigger.write_text("go")
    second_err = second.communicate(timeout=300)[1]
    first_err = first.communicate(timeout=300)[1]
    assert first.returncode == 0, first_err
    assert second.returncode == 2, second_err
    assert f"pid {first.pid}" in second_err and "Traceback" not in second_err, second_err
    assert len(read_csv(out / "trials.csv")) == 2 * 3  # the first run's files are whole


_WRITER = """
import sys
from ionocraft.runtime.files import atomic_write_bytes
path, tag, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
for i in range(n):
    atomic_write_bytes(path, (f"{tag}:{i}:" * (200 + 37 * (i % 50))).encode() + b"END")
"""


def _whole(data: bytes) -> bool:
    if not data.endswith(b"END"):
        return False
    body = data[:-3].decode()
    unit = body[: body.index(":", body.index(":") + 1) + 1]
    return body == unit * (len(body) // len(unit))


def test_concurrent_writers_leave_only_whole_files(tmp_path):
    path = tmp_path / "shared.txt"
    atomic_write_bytes(path, b"start:0:END")
    errors, bad_reads, reads = [], [], [0]
    stop = threading.Event()

    def writer(tag):
        try:
            for i in range(150):
                atomic_write_bytes(path, (f"{tag}:{i}:" * (200 + 37 * (i % 50))).encode()
                                   + b"END")
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    def reader():
        while not stop.is_set():
            data = path.read_bytes()
            reads[0] += 1
            if not _whole(data):
                bad_reads.append(data[:40])

    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(path), f"p{k}", "150"],
                              env=ENV, stderr=subprocess.PIPE) for k in range(2)]
    threads = [threading.Thread(target=writer, args=(f"t{k}",)) for k in range(4)]
    rd = threading.Thread(target=reader)
    rd.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    stop.set()
    rd.join()
    assert not errors and not bad_reads and reads[0] > 0
    assert _whole(path.read_bytes())
    assert [p.name for p in tmp_path.iterdir()] == ["shared.txt"]  # no temporary left


def test_atomic_write_failure_leaves_old_file_and_no_temp(tmp_path, monkeypatch):
    path = tmp_path / "a.json"
    atomic_write_text(path, "old")

    def fail(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OutputPathError, match="a.json: No space left"):
        atomic_write_text(path, "new")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.json"]


# --------------------------------------------------------------------------- 5. readers
def _damage(path: Path, kind: str) -> None:
    data = path.read_bytes()
    if kind == "truncated":
        path.write_bytes(data[: max(1, len(data) * 2 // 3)])
    elif kind == "garbled":
        rng = np.random.default_rng(0)
        b = bytearray(data)
        for i in rng.choice(len(b), size=max(8, len(b) // 20), replace=False):
            b[i] = (b[i] + 1 + int(rng.integers(200))) % 256
        path.write_bytes(bytes(b))
    elif kind == "non_utf8":
        path.write_bytes(data[: len(data) // 2] + b"\xff\xfe\xc3(" + data[len(data) // 2:])


def _wrong_shape(path: Path, reader: str) -> None:
    if reader == "npz":
        np.savez(path, states=np.zeros((2, 5, 12)), actions=np.zeros((2, 4, 4)),
                 choices=np.zeros((3, 4), dtype=np.int64), steps=np.zeros(2, dtype=np.int64),
                 crashed=np.zeros(2, dtype=bool), plan_ms=np.asarray(1.0))
    elif reader == "csv":
        path.write_text("trial,robot,controller,steps\n1,0,x,5\n2,1\n")
    elif reader == "model_json":
        meta = json.loads(path.read_text())
        meta["spec"] = [1, 2]
        path.write_text(json.dumps(meta))
    elif reader == "safetensors":
        from safetensors.torch import save_file

        save_file({"weights.0": torch.zeros(3)}, str(path))
    elif reader in ("unit", "config", "run_meta", "json"):
        path.write_text(json.dumps(["a", "list", "not", "an", "object"]))
    elif reader == "toml":
        path.write_text("seed = [[[")


@pytest.fixture(scope="module")
def sample_files(run_dir, tmp_path_factory):
    """One good file per reader (copied per test)."""
    from ionocraft.experiments.reproduce import _write_run_meta

    root = tmp_path_factory.mktemp("samples")
    store = UnitStore(root)
    store.put("lie_table/paper", "abc", {"rows": [1.5, float("nan")], "preset": "paper"})
    _write_run_meta(root, None, quick=True, beyond=False, config=None, only=None,
                    executor="local")
    (root / "c.toml").write_text("seed = 0\n[lie_table]\neps_s = [0.01, 0.02]\n")
    return {"csv": run_dir / "trials.csv", "npz": run_dir / "flights" / "trial_1.npz",
            "unit": store.path("lie_table/paper"), "config": run_dir / "config.json",
            "model_json": run_dir / "models" / "trial_1.json",
            "safetensors": run_dir / "models" / "trial_1.safetensors",
            "run_meta": root / "run_meta.json", "json": run_dir / "run_info.json",
            "toml": root / "c.toml"}


def _read(reader: str, path: Path):
    from ionocraft.experiments.reproduce import read_run_meta
    from ionocraft.models import load_dynamics

    if reader == "csv":
        return read_csv(path, ("trial", "robot", "controller", "steps"))
    if reader == "npz":
        return load_flights(path)
    if reader == "unit":
        return read_unit(path)
    if reader == "config":
        return load_config(path)
    if reader in ("model_json", "safetensors"):
        return load_dynamics(path.with_suffix(""))
    if reader == "run_meta":
        return read_run_meta(path.parent)
    if reader == "json":
        return read_json(path)
    if reader == "toml":
        return load_toml(path)
    raise AssertionError(reader)


READERS = ["csv", "npz", "unit", "config", "model_json", "safetensors", "run_meta", "json",
           "toml"]


@pytest.mark.parametrize("kind", ["truncated", "garbled", "wrong_shape", "non_utf8"])
@pytest.mark.parametrize("reader", READERS)
def test_every_reader_names_the_damaged_file(sample_files, tmp_path, reader, kind):
    import shutil

    src = sample_files[reader]
    folder = tmp_path / "f"
    if reader in ("model_json", "safetensors"):
        shutil.copytree(src.parent, folder)
    else:
        folder.mkdir()
        shutil.copy(src, folder / src.name)
    path = folder / src.name
    _read(reader, path)  # the intact copy reads
    if kind == "wrong_shape" and reader == "json":
        pytest.skip("read_json is the generic reader: any JSON value has its shape")
    if kind == "wrong_shape":
        _wrong_shape(path, reader)
    else:
        _damage(path, kind)
    expected = ConfigError if reader == "toml" else CorruptFile
    try:
        _read(reader, path)
    except expected as exc:
        assert path.name in str(exc), f"{reader} x {kind}: the error does not name the file"
        return
    except Exception as exc:  # noqa: BLE001 - the point of the test
        pytest.fail(f"{reader} x {kind}: {type(exc).__name__}: {exc}")
    # (a single changed digit in a CSV or JSON table that still parses is the one damage
    # no reader without a checksum can see; 5 % garbled bytes never leave such a file)
    pytest.fail(f"{reader} x {kind}: the damage was read silently")


def test_unit_checksums(tmp_path):
    store = UnitStore(tmp_path)
    result = {"x": [1.0, float("nan"), float("inf")], "n": np.int64(3), "f": np.float32(0.5)}
    store.put("a/b", "fp", result)
    rec = json.loads(store.path("a/b").read_text())
    assert rec["checksum"].startswith("sha256:")
    assert store.get("a/b", "fp")["n"] == 3
    assert store.load_all() == {"a/b": store.get("a/b", "fp")}
    rec["result"]["n"] = 4
    store.path("a/b").write_text(json.dumps(rec))
    with pytest.raises(CorruptFile, match="fails its checksum"):
        store.get("a/b", "fp")
    del rec["checksum"]  # records written before checksums existed still read
    store.path("a/b").write_text(json.dumps(rec))
    assert store.get("a/b", "fp")["n"] == 4
    rec["key"] = "c/d"  # a record copied under another unit's name
    store.path("a/b").write_text(json.dumps(rec))
    with pytest.raises(CorruptFile, match="not of the unit its name says"):
        store.get("a/b", "fp")


def test_csv_reader_cases(tmp_path):
    p = tmp_path / "t.csv"
    for text, message in (("a,b\n1,2\n3", "truncated"), ("a,b\n1,2\n3\n", "row 2 has 1"),
                          ("a,a\n1,2\n", "bad header"), ("a,b\n1,\x00\n", "NUL"),
                          ("a,b\n1,2\n", r"lacks the column\(s\) \['c'\]")):
        p.write_text(text)
        with pytest.raises(CorruptFile, match=message):
            read_csv_rows(p, ("c",) if "lacks" in message else ())
    p.write_text("\n")
    assert read_csv(p) == []
    with pytest.raises(CorruptFile, match="is a folder"):
        read_npz(tmp_path)


# --------------------------------------------------------------------------- 7. output paths
def test_output_paths_give_clear_errors(tmp_path, capsys, monkeypatch):
    from ionocraft.cli import main

    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    cases = [("", "empty path"), (str(a_file), "exists and is not a folder"),
             (str(a_file / "sub"), "is a file, not a folder")]
    for out, message in cases:
        assert main([*CLI, "--out", out]) == 2, out
        assert message in capsys.readouterr().err
        assert main(["reproduce", "--quick", "--no-progress", "--only", "lie_table",
                     "--out", out]) == 2, out
        assert message in capsys.readouterr().err
    assert a_file.read_text() == "x"
    with pytest.raises(OutputPathError, match="empty path"):
        run_experiment(tiny(), "", references=[])
    with pytest.raises(OutputPathError, match="file.txt is a file"):
        atomic_write_text(a_file / "x.json", "{}")

    import tempfile

    real = tempfile.mkstemp

    def read_only(*args, **kwargs):  # root ignores chmod: emulate a read-only folder
        if str(kwargs.get("dir", "")).endswith("ro"):
            raise PermissionError(13, "Permission denied")
        return real(*args, **kwargs)

    (tmp_path / "ro").mkdir()
    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(OutputPathError, match="ro is not writable: Permission denied"):
        check_output_dir(tmp_path / "ro")
    assert main([*CLI, "--out", str(tmp_path / "ro")]) == 2
    assert "not writable" in capsys.readouterr().err


def test_files_are_created_0644_under_umask_022(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
        os.chmod(tmp_path / "a.txt", 0o600)  # a replaced file keeps its permissions
        atomic_write_text(tmp_path / "a.txt", "y")
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o600
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.txt", "x")
        assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600
        os.umask(0o022)
        UnitStore(tmp_path).put("u/1", "fp", {"a": 1})
        assert stat.S_IMODE(UnitStore(tmp_path).path("u/1").stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_report_files_are_0644(tmp_path):
    from ionocraft.experiments.reproduce import reproduce

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    old = os.umask(0o022)
    try:
        out = reproduce(tmp_path / "out", quick=True, config=cfg, show_progress=False,
                        only=["lie_table"])
    finally:
        os.umask(old)
    for name in ("report.html", "report.md", "config.toml", "run_meta.json",
                 "units/lie_table__paper.json"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o644, name


def test_a_fresh_run_never_overwrites_files_it_did_not_write(run_dir, tmp_path):
    out = copy_run(run_dir, tmp_path)
    (out / "config.json").unlink()  # a run's files without their configuration
    before = listing(out)
    with pytest.raises(InconsistentRun, match="config.json: missing, but the folder holds"):
        run_experiment(tiny(), out, references=[], resume=True)
    assert listing(out) == before
    out2 = copy_run(run_dir, tmp_path / "b")  # resume=False: the earlier run is discarded
    (out2 / "flights" / "mine.txt").write_text("keep")
    run_experiment(tiny(n_trials=1), out2, references=[], keep_models="none")
    names = set(listing(out2))
    assert "flights/trial_2.npz" not in names and "models/trial_1.json" not in names
    assert "flights/mine.txt" in names and "flights/ref_hover.npz" not in names


def test_a_unit_run_by_another_process_is_refused(tmp_path):
    from ionocraft.experiments.reproduce import reproduce

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    unit_dir = out / "work" / "lie_table__paper"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(unit_dir)], env=ENV,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(FolderLocked, match=f"unit lie_table/paper .*pid {holder.pid}"):
            reproduce(out, quick=True, config=cfg, show_progress=False, only=["lie_table"])
    finally:
        holder.kill()
        holder.wait()
    reproduce(out, quick=True, config=cfg, show_progress=False, only=["lie_table"])
    assert (out / "units" / "lie_table__paper.json").is_file()


@pytest.mark.slow  # compiles the kernels from scratch (no cache): a minute or more
def test_a_kernel_cache_path_that_is_a_file_is_a_clear_warning(tmp_path):
    """An unusable kernel cache (here a file where the folder should be) does not stop a
    command: one warning line naming the folder and IONOCRAFT_CACHE_DIR, no traceback, and
    the kernels compile into a temporary folder instead."""
    a_file = tmp_path / "cache"
    a_file.write_text("x")
    env = {**ENV, "IONOCRAFT_CACHE_DIR": str(a_file)}
    proc = subprocess.run([sys.executable, "-m", "ionocraft", "lie-table", "--json"], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "kernel cache folder" in proc.stderr and "IONOCRAFT_CACHE_DIR" in proc.stderr
    assert a_file.read_text() == "x"
