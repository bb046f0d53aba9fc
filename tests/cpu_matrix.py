"""Run tests under every CPU kernel path this host offers (``make test-cpus``).

A bit-level assertion is a claim about the kernels that computed both sides, so it is run
under each ``ATEN_CPU_CAPABILITY`` this CPU supports (``default``, then ``avx2`` and
``avx512`` where present), on 1 and 2 threads, and with MKL held to AVX2
(``MKL_ENABLE_INSTRUCTIONS=AVX2``) where the CPU has AVX-512. A summary table follows; the
exit status is 1 if any configuration failed.

    python tests/cpu_matrix.py                 # the tests marked kernel_paths
    python tests/cpu_matrix.py --all -n 2      # the whole default suite, 2 pytest workers
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time


def host_capability() -> str:
    import torch

    return str(torch.backends.cpu.get_cpu_capability()).lower()


def configurations(capability: str) -> list[dict[str, str]]:
    """(environment overrides) per configuration, cheapest kernel path first."""
    caps = ["default"]
    if capability.startswith("avx"):
        caps.append("avx2")
    if capability.startswith("avx512"):
        caps.append("avx512")
    elif capability not in caps:
        caps.append(capability)
    out = [{"ATEN_CPU_CAPABILITY": cap, "IONOCRAFT_THREADS": str(t)}
           for cap in caps for t in (1, 2)]
    if capability.startswith("avx512"):
        out.append({"MKL_ENABLE_INSTRUCTIONS": "AVX2", "IONOCRAFT_THREADS": "2"})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--all", action="store_true",
                    help="the whole default suite instead of the kernel_paths tests")
    ap.add_argument("-n", default="0", help="pytest-xdist workers (default: 0, in process)")
    args = ap.parse_args(argv)
    cap = host_capability()
    marker = "not slow" if args.all else "kernel_paths and not slow"
    print(f"host capability: {cap.upper()}; tests: -m '{marker}'", flush=True)
    rows = []
    for extra in configurations(cap):
        env = {**os.environ, **extra}
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # IONOCRAFT_THREADS decides
            env.pop(var, None)
        label = " ".join(f"{k}={v}" for k, v in extra.items())
        print(f"\n== {label}", flush=True)
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "pytest", "-q", "-m", marker, "-p", "no:cacheprovider"]
        if args.n != "0":
            cmd += ["-n", args.n]
        rc = subprocess.call(cmd, env=env)
        rows.append((label, rc, time.perf_counter() - t0))
    print("\nconfiguration | result | seconds")
    for label, rc, sec in rows:
        print(f"{label} | {'passed' if rc == 0 else f'FAILED (exit {rc})'} | {sec:.0f}")
    return 0 if all(rc == 0 for _, rc, _ in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
