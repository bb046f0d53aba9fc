"""Nothing lost, nothing silently wrong, round two (issue 32): one test per finding of the
second bad-input and fault probe -- the command, and its clear error or preserved files."""

import json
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
