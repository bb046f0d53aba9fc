"""``ionocraft analyze``: the nonholonomic analysis of the paper, redone from the simulator.

Prints the Euler-rate vector fields f, g, h, the Lie bracket [f, g] (checked against the
paper's expression) and its value at hover, the Lie algebra rank at hover of the paper's
reduced system and of the full 12-state model, and the Kalman / Hautus controllability of
the 12-state hover linearisation (python-control ``ctrb``).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ionocraft.analysis.summary import analyze

NAME = "analyze"
HELP = "Lie brackets, accessibility and linear controllability"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.add_argument("--depth", type=int, default=4,
                   help="bracket depth for the 12-state accessibility (default 4)")
    p.add_argument("--skip-full", action="store_true",
                   help="skip the 12-state accessibility computation (~5-30 s)")
    p.set_defaults(func=run)


def _analyze_with_progress(args: argparse.Namespace) -> dict[str, Any]:
    """:func:`analyze`, with a spinner and elapsed time on stderr (a terminal) or one line
    saying what runs (otherwise); nothing with ``-q``."""
    import sys
    import time

    from rich.console import Console

    full = not args.skip_full
    what = ("Lie brackets, hover linearisation and controllability"
            + (f", 12-state accessibility to depth {args.depth} (twice)" if full else ""))
    err = Console(stderr=True, highlight=False)
    if getattr(args, "quiet", 0):
        return analyze(args.preset, args.depth, full)
    if not err.is_terminal:
        print(f"ionocraft analyze: {what} ({'10-40' if full else '3-10'} s) ...",
              file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        result = analyze(args.preset, args.depth, full)
        print(f"ionocraft analyze: done in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        return result
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=err, transient=True) as progress:
        progress.add_task(what, total=None)
        return analyze(args.preset, args.depth, full)


def run(args: argparse.Namespace) -> int:
    result = _analyze_with_progress(args)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console(markup=False, highlight=False)
    t = Table(title="Euler-rate vector fields (from the simulator's rhs)")
    t.add_column("state")
    for name in ("f (omega_x)", "g (omega_y)", "h (omega_z)", "[f, g]"):
        t.add_column(name)
    vf = result["vector_fields"]
    for i, s in enumerate(vf["state"]):
        t.add_row(s, vf["f"][i], vf["g"][i], vf["h"][i], result["bracket_fg_symbolic"][i])
    con.print(t)
    con.print(f"[f, g] at hover: {result['bracket_fg_at_hover']}   "
              f"(convention {result['bracket_convention']})")
    checks = Table(title="our derivation against the paper's printed expressions")
    checks.add_column("expression")
    checks.add_column("matches the paper")
    for k, v in result["paper_checks"].items():
        checks.add_row(k.removesuffix("_matches_paper").replace("_", " "),
                       "yes" if v else "NO (see the misprints below)")
    con.print(checks)
    for m in result["paper_misprints"]:
        con.print(f"  - misprint: {m}")
    con.print(f"Lie algebra rank at hover ({result['accessibility_system']}): "
              f"{result['accessibility_rank_at_hover']} of {result['accessibility_n']}, "
              f"basis {result['accessibility_basis']}")
    if "full_model_accessibility" in result:
        fm = result["full_model_accessibility"]
        for key in ("symmetric", "imu_5mm_x_error"):
            r = fm[key]
            con.print(f"12-state accessibility at hover, {r['inertia']}: rank {r['rank']} of "
                      f"{r['n']} (depth {fm['depth']}), missing {r['missing'] or 'none'}")
    c = Table(title=f"linear controllability about hover ({result['preset']} preset)")
    c.add_column("quantity")
    c.add_column("value")
    c.add_row("n states / inputs", f"{result['n_states']} / {result['n_inputs']}")
    c.add_row("rank W_c (python-control ctrb)", str(result["linear_controllability_rank"]))
    c.add_row("rank W_c (exact)", str(result["linear_controllability_rank_exact"]))
    c.add_row("uncontrollable direction", ", ".join(result["uncontrollable_direction"]))
    c.add_row("Hautus rank at lambda = 0",
              str(result["hautus_rank_at_uncontrollable_eigenvalue"]))
    sv = result["ctrb_singular_values_equilibrated"]
    c.add_row("singular values (row-equilibrated)",
              f"{sv[result['linear_controllability_rank'] - 1]:.3g} (smallest kept) vs "
              f"{sv[result['linear_controllability_rank']]:.3g} (largest dropped), "
              f"tol {result['ctrb_rank_tolerance']:.2g}")
    lin = result["linearization_fd_vs_symbolic_max_abs_diff"]
    c.add_row("finite-difference vs symbolic A, B",
              f"{lin['A']:.1e} (A, abs), {lin['B_relative']:.1e} (B, rel)")
    con.print(c)
    con.print(f"paper claim: {result['paper_claim']}")
    return 0
