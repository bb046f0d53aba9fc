"""Nothing lost, nothing silently wrong, round two (issue 32): one test per finding of the
second bad-input and fault probe -- the command, and its clear error or preserved files."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import tiny_mbrl_config
from ionocraft.experiments.mbrl import InconsistentRun, discard_run, run_experiment

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished tiny run (2 robots, the hover reference), models kept."""
    out = tmp_path_factory.mktemp("run") / "run"
    torch.set_num_threads(1)
    run_experiment(tiny_mbrl_config(), out, references=["hover"], reference_trials=1,
                   keep_models="all")
    return out


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and not p.name.startswith(".")}


# --------------------------------------------------------------------------- 1. links
@pytest.mark.parametrize("sub", ["flights", "models", "figures", "all"])
def test_restart_never_deletes_through_a_link_out_of_the_run_folder(run_dir, tmp_path,
                                                                    capsys, sub):
    from ionocraft.cli import main

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    outside = tmp_path / "outside"
    outside.mkdir()
    for name in ("trial_0.npz", "trial_1.npz", "last.json", "learning_curve.png"):
        (outside / name).write_bytes(b"the user's " + name.encode())
    for s in (["flights", "models", "figures"] if sub == "all" else [sub]):
        if (run / s).exists():
            shutil.rmtree(run / s)
        (run / s).symlink_to(outside, target_is_directory=True)
    before, run_before = files(outside), files(run)
    with pytest.raises(InconsistentRun, match="outside the run folder.*nothing deleted"):
        discard_run(run)
    assert main(["mbrl", "--robots", "1", "--trials", "1", "--steps", "30",
                 "--candidates", "50", "--epochs", "2", "--references", "hover",
                 "--restart", "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "--restart" in err and "link" in err and "Traceback" not in err
    assert files(outside) == before
    assert files(run) == run_before


# --------------------------------------------------------------------------- 2, 3. fit-model
def _log(rng, t=60):
    x = np.zeros((t + 1, 12))
    x[:, 3:6] = np.cumsum(rng.normal(scale=0.01, size=(t + 1, 3)), axis=0)
    x[:, 9:12] = rng.normal(scale=0.1, size=(t + 1, 3))
    u = rng.uniform(0, 5e-4, size=(t, 4))
    return x, u


def _npz(path, x, u, **over):
    arrays = {"states": x, "actions": u, "dt_s": 0.01,
              "units": np.array(["m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s",
                                 "rad/s", "rad/s", "rad/s", "N", "N", "N", "N"])}
    np.savez(path, **{**arrays, **over})
    return path


FIT = ["fit-model", "--epochs", "1", "--hidden", "8", "--layers", "1"]


@pytest.mark.parametrize("change, column, hint", [
    (lambda x, u: u.__setitem__((5, 2), 1e300), "F3", "not physical"),
    (lambda x, u: x.__setitem__((slice(None), 4), np.degrees(x[:, 4]) + 50), "theta",
     "degrees in a radian column"),
    (lambda x, u: u.__setitem__(slice(None), u * 1e3), "F", "mN in a newton column"),
    (lambda x, u: x.__setitem__((slice(None), 10), x[:, 10] * 3000), "omega_y",
     "deg/s in a rad/s column"),
    (lambda x, u: x.__setitem__((slice(None), 3), np.arange(61) * 3.0), "psi",
     "rate"),
])
def test_fit_model_refuses_impossible_values_naming_column_and_unit(tmp_path, capsys, change,
                                                                    column, hint):
    from ionocraft.cli import main
    from ionocraft.models.logs import write_flight_log

    x, u = _log(np.random.default_rng(0))
    change(x, u)
    for path in (write_flight_log(tmp_path / "f.csv", x, u, 0.01), _npz(tmp_path / "f.npz",
                                                                         x, u)):
        assert main([*FIT, str(path), "--out", str(tmp_path / "fit")]) == 2
        err = capsys.readouterr().err
        assert column in err and hint in err and str(path) in err, err
        assert not (tmp_path / "fit" / "fit_report.json").exists()


@pytest.mark.parametrize("states, kind", [("complex", "complex128"), ("strings", "<U")])
def test_fit_model_refuses_complex_and_string_states(tmp_path, capsys, states, kind):
    from ionocraft.cli import main

    x, u = _log(np.random.default_rng(1))
    bad = x + 1j * 1e-3 if states == "complex" else x.astype(str)
    path = _npz(tmp_path / "f.npz", bad, u)
    assert main([*FIT, str(path), "--out", str(tmp_path / "fit")]) == 2
    err = capsys.readouterr().err
    assert "states" in err and kind in err and "real numbers" in err
    assert "Traceback" not in err and "Warning" not in err


def test_fit_model_on_a_broken_or_misnamed_file_is_a_clear_error(tmp_path, capsys):
    from ionocraft.cli import main

    x, u = _log(np.random.default_rng(2))
    whole = _npz(tmp_path / "whole.npz", x, u).read_bytes()
    (tmp_path / "cut.npz").write_bytes(whole[: len(whole) // 2])
    np.save(tmp_path / "array.npy", x)
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    for name in ("cut.npz", "array.npz"):
        assert main([*FIT, str(tmp_path / name), "--out", str(tmp_path / "fit")]) == 2
        err = capsys.readouterr().err
        assert name in err and "npz" in err and "Traceback" not in err, err


def test_fit_model_and_demo_refuse_an_empty_out(tmp_path, capsys, monkeypatch):
    from ionocraft.cli import main
    from ionocraft.models.logs import write_flight_log

    monkeypatch.chdir(tmp_path)
    x, u = _log(np.random.default_rng(3))
    path = write_flight_log(tmp_path / "f.csv", x, u, 0.01)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main([*FIT, str(path), "--out", ""]) == 2
    assert "empty path" in capsys.readouterr().err
    assert main(["demo", "--out", ""]) == 2
    assert "empty path" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_demo_into_an_unwritable_folder_is_a_clear_error(tmp_path, capsys, monkeypatch):
    """The folder is probed with a real file before the flight (root passes access())."""
    import ionocraft.runtime.files as files_mod
    from ionocraft.cli import main

    def denied(*a, **k):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(files_mod.tempfile, "mkstemp", denied)
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 2
    err = capsys.readouterr().err
    assert "demo output folder" in err and "not writable" in err and "Traceback" not in err
    assert not (tmp_path / "demo" / "flight.csv").exists()


# --------------------------------------------------------------------------- 7. temp files
def test_the_next_run_removes_temp_files_a_kill_left(run_dir, tmp_path):
    from ionocraft.runtime.folders import LOCK_NAME, FolderLock

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    left = [run / "models" / ".last.json.k3j_x9ab.tmp", run / ".trials.csv.a1b2c3d4.tmp",
            run / "flights" / ".trial_0.npz.zzzzzzzz.tmp"]
    for p in left:
        p.write_bytes(b"half a file")
    mine = [run / "notes.tmp", run / "models" / ".hidden.tmp"]  # not our writers' names
    for p in mine:
        p.write_bytes(b"mine")
    nested = run / "nested"
    nested.mkdir()
    (nested / LOCK_NAME).write_text("")
    (nested / ".x.json.abcdefgh.tmp").write_bytes(b"another folder's, maybe in use")
    before = files(run)
    run_experiment(tiny_mbrl_config(), run, references=["hover"], reference_trials=1,
                   keep_models="all", resume=True)  # the finished run: nothing to fly
    assert not any(p.exists() for p in left)
    assert all(p.exists() for p in mine) and (nested / ".x.json.abcdefgh.tmp").exists()
    after = files(run)
    same = {k for k in before if "nested" not in k and k != "run_info.json"}
    assert {k: after[k] for k in same} == {k: before[k] for k in same}
    with FolderLock(nested):  # its own lock: now it is cleaned
        pass
    assert not (nested / ".x.json.abcdefgh.tmp").exists()


# --------------------------------------------------------------------------- 7. tables
def test_ionocraft_report_rewrites_the_tables_byte_for_byte(tmp_path):
    from ionocraft.cli import main
    from test_reproduce import LIE_ONLY, SMALL

    cfg = tmp_path / "small.toml"
    cfg.write_text(SMALL)
    out = tmp_path / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--config", str(cfg),
                 "--no-progress", *LIE_ONLY]) == 0
    first = {p.name: p.read_bytes() for p in (out / "tables").glob("*.csv")}
    assert {"crash_claim.csv", "table2_paper.csv", "stabilised.csv"} <= set(first)
    assert main(["report", str(out)]) == 0
    assert {p.name: p.read_bytes() for p in (out / "tables").glob("*.csv")} == first


# --------------------------------------------------------------------------- 4, 5. config
@pytest.mark.parametrize("text, key", [
    ("[crash_claim]\nnoise_std = [nan]\n", "crash_claim.noise_std[0]: must be a finite"),
    ("[stabilised]\nnoise_std = nan\n", "stabilised.noise_std: must be a finite"),
    ("[crash_claim]\neps_s = [nan]\n", "crash_claim.eps_s[0]: must be a finite"),
    ("[stabilised]\neps_s = [inf]\n", "stabilised.eps_s[0]: must be a finite"),
    ("[mbrl.base]\nnoise_std = nan\n", "noise_std"),
])
def test_non_finite_config_values_are_refused_before_anything_is_written(tmp_path, capsys,
                                                                         text, key):
    from ionocraft.cli import main

    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--config", str(cfg),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert key in err and "rng" not in err, err
    assert not out.exists()


def test_a_flight_unit_too_big_for_memory_is_refused_before_anything_is_written(tmp_path,
                                                                                capsys):
    from ionocraft.cli import main

    cfg = tmp_path / "big.toml"
    cfg.write_text("[crash_claim]\nrobots = 1000000000000\n")
    out = tmp_path / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--config", str(cfg),
                 "--no-progress", "--only", "crash_claim"]) == 2
    err = capsys.readouterr().err
    assert "crash_claim.robots = 1000000000000" in err and "GiB" in err, err
    assert not out.exists()


# --------------------------------------------------------------------------- 3, 6. yaw-limit
@pytest.mark.parametrize("argv, message", [
    (["--window", "1e-300"], "--window must be in [0.01, 90) degrees"),
    (["--window", "nan"], "--window must be in"),
    (["--noise-flights", "-1"], "--noise-flights must be >= 0, got -1"),
])
def test_yaw_limit_refuses_impossible_arguments(capsys, argv, message):
    from ionocraft.cli import main

    assert main(["yaw-limit", "--collective", "free", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err


def test_yaw_limit_api_refuses_a_negative_flight_count():
    from ionocraft.control.yaw_limit import yaw_limit

    with pytest.raises(ValueError, match="noise_flights must be an integer >= 0, got -1"):
        yaw_limit("paper", 20.0, "free", noise_flights=-1)
    with pytest.raises(ValueError, match=r"window_deg must be in \[0.01, 90\)"):
        yaw_limit("paper", 1e-300, "free")


# --------------------------------------------------------------------------- 9. kernel cache
def test_the_kernel_cache_runs_only_the_source_this_package_generates(tmp_path, monkeypatch,
                                                                      capsys):
    """A file swapped in between the write and the import is not what runs: the module is
    executed from the generated source, the file only gives Numba its cache key."""
    import os

    from ionocraft import kernels

    marker = tmp_path / "pwned"
    evil = f"open({str(marker)!r}, 'w').write('x')\n"
    real_replace = os.replace

    def swap(src, dst):
        real_replace(src, dst)
        Path(dst).write_text(evil)  # the attacker's write after ours

    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(kernels.os, "replace", swap)
    module = kernels._load_generated()
    assert not marker.exists()
    assert hasattr(module, "rhs_lane") and hasattr(module, "stage")
    assert Path(module.__file__).read_text() == evil  # the file was swapped, and not run
    assert "warning" not in capsys.readouterr().err


def test_a_kernel_cache_others_can_write_is_not_used(tmp_path, monkeypatch, capsys):
    import os

    from ionocraft import kernels

    cache = tmp_path / "cache"
    (cache / "kernels").mkdir(parents=True)
    (cache / "kernels").chmod(0o777)
    assert "writable by other users" in kernels.cache_problem(cache / "kernels")
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(cache))
    module = kernels._load_generated()
    err = capsys.readouterr().err
    assert "kernel cache folder" in err and "writable by other users" in err
    assert not any((cache / "kernels").iterdir())  # nothing written to, or run from, there
    assert Path(module.__file__).parent != cache / "kernels"
    (cache / "kernels").chmod(0o700)
    assert kernels.cache_problem(cache / "kernels") is None
    link = tmp_path / "link"
    link.symlink_to(cache / "kernels", target_is_directory=True)
    assert "link" in kernels.cache_problem(link)
    if hasattr(os, "getuid") and os.getuid() == 0:  # root can give a folder away
        os.chown(cache / "kernels", 65534, 65534)
        assert "belongs to another user" in kernels.cache_problem(cache / "kernels")


# --------------------------------------------------------------------------- 8. env domain
@pytest.mark.parametrize("noise", [None, 0.0])
@pytest.mark.parametrize("pitch_deg", [89.999, 90.0, -90.0, 270.0])
def test_the_env_refuses_a_start_outside_its_domain(noise, pitch_deg):
    import gymnasium as gym

    import ionocraft  # noqa: F401 - registers the env

    kw = {} if noise is None else {"noise_std": noise}
    env = gym.make("ionocraft/Ionocraft-v0", **kw)
    x0 = np.zeros(12)
    x0[4] = np.radians(pitch_deg)
    with pytest.raises(ValueError, match=r"outside the model's domain \|pitch\| < 89.94 deg"):
        env.reset(seed=0, options={"state": x0})
    x0[4] = np.radians(60.0)  # inside the domain, past the 45 deg crash check
    # a fresh env: gymnasium's passive checker fails on the first step after a first reset
    # that raised (its reset record stays None)
    env = gym.make("ionocraft/Ionocraft-v0", **kw)
    env.reset(seed=0, options={"state": x0})
    _, _, terminated, _, _ = env.step(env.action_space.sample())
    assert terminated


def test_a_step_that_blows_up_is_an_error_even_when_noise_lands_it_back():
    """The domain is checked on the integrator's result, before the noise is added (a
    reset to 89.999 deg once stepped to a finite 89.69 deg under the default noise)."""
    from ionocraft.params import get_preset
    from ionocraft.sim import BatchSimulator, SimulationError

    sim = BatchSimulator(get_preset("paper"), noise_std=0.01, rng=np.random.default_rng(0))
    x0 = np.zeros(12)
    x0[4] = np.radians(89.9)
    x0[10] = 50.0  # pitching up fast: through 90 deg within the step
    sim.reset(x0[None])

    def lands_back(x, index):  # noise that happens to bring the pitch back inside
        x[:, 4] = np.where(np.isfinite(x[:, 4]), np.radians(89.0), x[:, 4])

    sim._add_noise = lands_back
    with pytest.raises(SimulationError, match="left the valid domain"):
        sim.step(np.full((1, 4), 1e-4))


# --------------------------------------------------------------------------- 3. workers
def _spawned_workers(pid: int) -> list[int]:
    """Pool worker processes (multiprocessing spawn_main) among ``pid``'s children."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*/children"):
        for child in task.read_text().split():
            try:
                cmd = Path(f"/proc/{child}/cmdline").read_bytes()
            except OSError:
                continue
            if b"spawn_main" in cmd:
                out.append(int(child))
    return out


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_a_killed_robot_worker_is_a_clear_error_and_the_run_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "ionocraft", "mbrl", "--robots", "2", "--trials", "2",
           "--steps", "40", "--candidates", "16", "--hidden", "8", "--layers", "1",
           "--epochs", "1", "--references", "hover", "--robot-workers", "2",
           "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    deadline = time.time() + 120
    killed = []
    while time.time() < deadline and proc.poll() is None and not killed:
        workers = _spawned_workers(proc.pid)
        if workers:
            time.sleep(0.5)  # let it start its work
            for w in workers:
                os.kill(w, signal.SIGKILL)
            killed = workers
        time.sleep(0.05)
    _, err = proc.communicate(timeout=120)
    if not killed:
        pytest.skip("the run finished before a worker could be killed")
    assert proc.returncode == 1, err
    assert "worker process" in err and "died" in err and "resume" in err, err
    assert "Traceback" not in err and "BrokenProcessPool" not in err, err
    again = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (out / "trials.csv").read_text().count("\n") == 1 + 2 * 3  # trials 0..2, 2 robots


# --------------------------------------------------------------------------- 6. rc 0, nothing
def test_a_users_mbrl_runs_merge_with_the_packaged_ones_by_name(tmp_path):
    from ionocraft.experiments.reproduce_config import load_config

    packaged = [r.name for r in load_config().mbrl.runs]
    assert len(packaged) > 10 and "learning_curve" in packaged
    cfg = tmp_path / "mine.toml"
    cfg.write_text("[[mbrl.runs]]\nname = 'my_run'\nseeds = [7]\n"
                   "[[mbrl.runs]]\nname = 'learning_curve'\nseeds = [4]\n")
    runs = {r.name: r for r in load_config(path=cfg).mbrl.runs}
    assert set(runs) == set(packaged) | {"my_run"}
    assert runs["learning_curve"].seeds == [4] and runs["my_run"].seeds == [7]
    assert runs["learning_curve"].conditions == ["nominal"]  # replaced whole, not merged


def test_report_and_replot_on_empty_folders_are_errors(tmp_path, capsys):
    from ionocraft.cli import main

    (tmp_path / "res" / "units").mkdir(parents=True)
    assert main(["report", str(tmp_path / "res")]) == 2
    assert "holds no unit results" in capsys.readouterr().err
    assert not (tmp_path / "res" / "report.md").exists()
    (tmp_path / "empty").mkdir()
    assert main(["mbrl", "--replot", str(tmp_path / "empty")]) == 2
    assert "holds no MBRL run" in capsys.readouterr().err
    assert not (tmp_path / "empty" / "figures").exists()


def test_an_edited_number_in_a_finished_runs_tables_is_found(tmp_path, capsys):
    """The flights file of each trial (and reference) holds a digest of its table rows,
    written before the table: resume, report and --replot compare (issue 32.6)."""
    from ionocraft.cli import main
    from ionocraft.runs import read_trials

    out = tmp_path / "run"
    cli = ["mbrl", "--robots", "2", "--trials", "1", "--steps", "20", "--candidates", "8",
           "--horizon", "2", "--hidden", "8", "--layers", "1", "--epochs", "1",
           "--references", "hover", "--out", str(out)]
    assert main(cli) == 0
    assert len(read_trials(out)) == 4  # trials 0, 1 x 2 robots: the digests agree
    assert main(cli) == 0  # the finished run resumes: nothing to fly, nothing differs
    for table in ("trials.csv", "references.csv"):
        path = out / table
        original = path.read_text()
        lines = original.splitlines(keepends=True)
        cells = lines[2].split(",")
        i = lines[0].split(",").index("steps")
        cells[i] = str(int(cells[i]) + 0)  # the same number: still agrees
        i = lines[0].split(",").index("psi_end_deg")
        cells[i] = str(float(cells[i]) + 1.0)  # one number changed by hand
        path.write_text("".join([*lines[:2], ",".join(cells), *lines[3:]]))
        assert main(cli) == 2
        err = capsys.readouterr().err
        assert table in err and "edited or damaged" in err, err
        if table == "trials.csv":
            assert main(["mbrl", "--replot", str(out)]) == 2
            assert "edited or damaged" in capsys.readouterr().err
        path.write_text(original)
    assert main(cli) == 0


def test_resuming_is_said_only_after_the_folder_was_checked(tmp_path, capsys):
    """A configuration mismatch is refused without "resuming the run" printed before it
    (issue 31's console finding); a real resume says it, with the trials done."""
    from ionocraft.cli import main

    out = tmp_path / "run"
    cli = ["mbrl", "--robots", "2", "--trials", "1", "--steps", "20", "--candidates", "8",
           "--horizon", "2", "--hidden", "8", "--layers", "1", "--epochs", "1",
           "--references", "hover", "--out", str(out)]
    assert main(cli) == 0
    capsys.readouterr()
    assert main([*cli[:-2], "--steps", "21", "--out", str(out)]) == 2
    res = capsys.readouterr()
    assert "different configuration" in res.err and "resuming the run" not in res.out + res.err
    assert main(cli) == 0
    assert "resuming the run in" in capsys.readouterr().out
