"""The thread policy: CPUs from affinity and cgroup quota, env overrides, shares."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ionocraft.runtime import threads


def test_cgroup_quota_parsing(tmp_path):
    (tmp_path / "cpu.max").write_text("150000 100000\n")
    assert threads.cgroup_cpu_limit(tmp_path) == 1.5
    (tmp_path / "cpu.max").write_text("max 100000\n")
    assert threads.cgroup_cpu_limit(tmp_path) is None
    v1 = tmp_path / "v1"
    (v1 / "cpu").mkdir(parents=True)
    (v1 / "cpu" / "cpu.cfs_quota_us").write_text("300000")
    (v1 / "cpu" / "cpu.cfs_period_us").write_text("100000")
    assert threads.cgroup_cpu_limit(v1) == 3.0
    assert threads.cgroup_cpu_limit(tmp_path / "missing") is None


def test_available_cpus_respects_affinity():
    n = threads.available_cpus()
    assert 1 <= n <= len(os.sched_getaffinity(0))


def test_requested_threads_and_share(monkeypatch):
    monkeypatch.setenv("IONOCRAFT_THREADS", "3")
    assert threads.requested_threads() == 3
    assert threads.share(2) == 1 and threads.share(2, 8) == 4 and threads.share(16, 2) == 1
    monkeypatch.setenv("IONOCRAFT_THREADS", "many")
    with pytest.raises(ValueError, match="IONOCRAFT_THREADS"):
        threads.requested_threads()
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="positive integer"):
            threads.requested_threads(bad)
    assert threads.worker_env(2)["OMP_WAIT_POLICY"] == "PASSIVE"


def test_import_sets_a_yielding_policy_and_user_settings_win():
    code = ("import os, ionocraft, torch\n"
            "print(os.environ['OMP_WAIT_POLICY'], os.environ['OMP_NUM_THREADS'],"
            " torch.get_num_threads())\n")
    clean = {k: v for k, v in os.environ.items()
             if k not in threads.THREAD_VARS + ("OMP_WAIT_POLICY", "IONOCRAFT_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**clean, "IONOCRAFT_THREADS": "1"}, timeout=120, check=True)
    assert out.stdout.split() == ["PASSIVE", "1", "1"]
    mine = {**clean, "OMP_NUM_THREADS": "2", "OMP_WAIT_POLICY": "ACTIVE"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=mine, timeout=120, check=True)
    assert out.stdout.split()[:2] == ["ACTIVE", "2"]


def test_contention_benchmark_reports_ratios():
    from ionocraft.bench.contention import bench_contention

    res = bench_contention(figures=("sim_25x1000",), policies=("ionocraft",), busy=(1,))
    (row,) = res["rows"]
    assert row["quiet_ms"] > 0 and row["busy1_ms"] > 0
    assert row["busy1_ratio"] == row["busy1_ms"] / row["quiet_ms"]
    with pytest.raises(ValueError, match="unknown figure"):
        from ionocraft.bench.contention import measure
        measure("nope")


def test_bench_table_names_machine_profile_and_reference(monkeypatch, capsys):
    """The printed table says which CPU, kernel path and model profile a figure is for, and
    puts the training engine beside its reference with the ratio and the identity check."""
    import argparse

    from ionocraft.commands import bench

    res = {"machine": {"cpu": "Test CPU 9000", "cpu_capability": "AVX512",
                       "cpu_flags": ["avx2", "avx512f", "avx512_bf16"], "usable_cpus": 2},
           "train": {"rows": [{"profile": "published", "models": 25, "samples_per_s": 50000.0,
                               "reference_samples_per_s": 25000.0, "ratio": 2.0,
                               "bit_identical": True}]},
           "gemm": {"threads": 1, "peak_gflops": 190.0, "peak_path": "onednn",
                    "chosen_path": {"path": "onednn", "source": "cache"},
                    "paths": {"mkl": {"best_gflops": 86.0, "relative_error": 2.9e-7,
                                      "float32_accurate": True},
                              "bfloat16": {"best_gflops": 330.0, "relative_error": 4.2e-3,
                                           "float32_accurate": False}}},
           "planning": {"profile": "published", "random_shooting": [
               {"robots": 1, "ms_per_step": 8.0, "gflops": 80.0, "gemm_path": "onednn",
                "fraction_of_gemm_peak": 0.45}]}}
    monkeypatch.setattr(bench, "collect", lambda args: res)
    assert bench.run(argparse.Namespace(json=False)) == 0
    out = capsys.readouterr().out
    assert "Test CPU 9000" in out
    assert "capability AVX512 (avx2 avx512f avx512_bf16)" in out
    assert "training, published, 25 model(s)" in out
    assert "25,000 (autograd loop)" in out and "2.00x, bit-identical" in out
    assert "1 robot(s), published" in out and "GFLOP/s, onednn)" in out and "0.45" in out
    # the peak is the fastest float32 path's, and the reduced-precision rate is labelled so
    assert "190 GFLOP/s (onednn)" in out and "planning: onednn" in out and "choice: cache" in out
    assert "GEMM, bfloat16 (reduced precision)" in out and "error 4.2e-03" in out


def test_robot_workers_from_flag_or_environment(monkeypatch):
    monkeypatch.delenv(threads.ROBOT_WORKERS_ENV, raising=False)
    assert threads.robot_workers() == 1
    assert threads.robot_workers(3) == 3
    monkeypatch.setenv(threads.ROBOT_WORKERS_ENV, "2")
    assert threads.robot_workers() == 2
    assert threads.robot_workers(4) == 4  # the flag wins
    monkeypatch.setenv(threads.ROBOT_WORKERS_ENV, "two")
    with pytest.raises(ValueError, match="IONOCRAFT_ROBOT_WORKERS must be a positive integer"):
        threads.robot_workers()
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="--robot-workers must be a positive integer"):
            threads.robot_workers(bad)


def test_robot_workers_benchmark_times_both_and_checks_the_flights():
    from ionocraft.bench.robots import bench_robot_workers

    res = bench_robot_workers(workers=2, steps=5, robots=3)
    assert res["identical"] is True  # a robot's trial does not depend on its process
    assert res["one_process_s"] > 0 and res["workers_s"] > 0
    assert res["speedup"] == res["one_process_s"] / res["workers_s"]
    assert res["threads_per_worker"] >= 1 and res["robots"] == 3
