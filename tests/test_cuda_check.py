"""The CUDA check script runs end to end where there is no GPU (its CPU fallback, in CI)."""

import json
import runpy
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "cuda_check.py"


@pytest.mark.usefixtures("one_torch_thread")
def test_cuda_check_runs_its_cpu_fallback(tmp_path, capsys):
    import torch

    main = runpy.run_path(str(SCRIPT))["main"]
    out = tmp_path / "cuda.json"
    assert main(["--quick", "--device", "cpu", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["cpu_fallback"] is True and res["device"] == "cpu"
    assert res["passed"] and res["trial"]["returns_check"]["relative"] <= 1e-4
    assert [r["robots"] for r in res["planning"]] == [1, 4]
    assert res["machine"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    text = capsys.readouterr().out
    assert "the CPU fallback" in text and "returns agree" in text
