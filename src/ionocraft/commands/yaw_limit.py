"""``ionocraft yaw-limit``: the highest yaw rate the robot sustains inside an attitude window.

For each window L (deg) and collective mode, periodic force patterns are optimised with
exact gradients of the simulator's own physics (SLSQP on a torch rollout), then flown for
10 s from rest in ``BatchSimulator``: every rate printed is |psi_end - psi_0| / T of that
flight. ``--enforce substep`` holds the window at every 1 ms substep, ``control`` only at
the 10 ms control steps (the ``physical`` preset overshoots a lot in between). "predicted"
is the small-angle scaling law C(gamma) L^1.5 alpha^0.5; "ZOH" the small-angle optimum at the
preset's control rate. See ``docs/yaw_limit.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any

from ionocraft.control.yaw_limit import (
    COLLECTIVES,
    DEFAULT_WINDOWS_DEG,
    ENFORCE_MODES,
    FORCE_RANGES,
    yaw_limit_rows,
)

NAME = "yaw-limit"
HELP = ("highest sustainable yaw rate inside an attitude window (trajectory optimisation, "
        "verified in BatchSimulator)")
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--window", type=float, nargs="+", default=list(DEFAULT_WINDOWS_DEG),
                   metavar="DEG", help="attitude windows L in degrees (default: 10 20 30 45)")
    p.add_argument("--collective", nargs="+", choices=COLLECTIVES, default=list(COLLECTIVES),
                   help="collective thrust: free, or mean held at m g (default: both)")
    p.add_argument("--enforce", nargs="+", choices=ENFORCE_MODES, default=["substep"],
                   help="where the window holds: every substep (default) or control step")
    p.add_argument("--periods", type=int, nargs="+", metavar="P",
                   help="even periods in control steps to search (default: around the "
                        "small-angle optimum, extended while the best is at an edge)")
    p.add_argument("--starts", type=int, default=2,
                   help="optimiser starts at the best period (default 2)")
    p.add_argument("--maxiter", type=int, default=60, help="SLSQP iterations (default 60)")
    p.add_argument("--force-range", choices=FORCE_RANGES, default="planner",
                   help="thruster range: the preset's planner range (default) or 0..F_max")
    p.add_argument("--noise-flights", type=int, default=0, metavar="N",
                   help="also fly the pattern N times under the preset's noise with PD "
                        "tracking (crash rate, yaw kept, noise-only null)")
    p.add_argument("--authority", type=float, default=1.0, metavar="K",
                   help="share of the force range the pattern may use (0 < K <= 1; the "
                        "noisy flights' feedback keeps the whole range) (default 1)")
    p.add_argument("--feedback", type=float, metavar="W_N",
                   help="natural frequency (rad/s) of the noisy flights' PD tracking "
                        "(default 4 for paper, 40 for physical)")
    p.add_argument("--turns", type=float, nargs="+", metavar="DEG",
                   help="also the fastest turns of these angles inside each window "
                        "(ionocraft.heading.fastest_turn: the limit pattern from rest, braked "
                        "at 5 deg; noise-free and in --turn-flights noisy flights)")
    p.add_argument("--turn-flights", type=int, default=20, metavar="N",
                   help="noisy flights per turn with --turns (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON only (with the patterns)")
    p.set_defaults(func=run)


def _where(row: Mapping[str, Any]) -> str:
    if row["respected_substep"]:
        return "substep"
    if row["respected_control"]:
        return "control only"
    return "NO"


@contextlib.contextmanager
def _bar(args: argparse.Namespace) -> Iterator[Any]:
    """A rich progress bar on stderr over every window x collective x enforce: one step per
    orbit solved and per later stage (start-up, verification, noisy flights), with the
    elapsed and the estimated remaining time; the total grows when the search extends."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    per_row = (len(args.periods) if args.periods else 3 + 1) + max(args.starts - 1, 0) + 2 + (
        1 if args.noise_flights > 0 else 0)
    rows = len(args.window) * len(args.collective) * len(args.enforce)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                   TextColumn("left"), TimeRemainingColumn(),
                   console=Console(stderr=True), transient=False)
    task = bar.add_task("yaw limit", total=rows * per_row)
    state = {"done": 0}

    def progress(event: str, info: dict[str, Any]) -> None:
        state["done"] += 1
        total = bar.tasks[0].total or 0
        if state["done"] >= total:       # the search extended past the estimate
            bar.update(task, total=state["done"] + 1)
        what = (f"period {info['period_steps']}: {info['rate_deg_s']:.1f} deg/s"
                if event == "period" else info["stage"])
        bar.update(task, advance=1,
                   description=f"yaw limit L={info['window_deg']:g} deg, {what}")

    with bar:
        yield progress


def run(args: argparse.Namespace) -> int:
    from ionocraft.control.yaw_limit import MIN_WINDOW_DEG

    for w in args.window:
        if not MIN_WINDOW_DEG <= w < 90:
            raise ValueError(f"--window must be in [{MIN_WINDOW_DEG:g}, 90) degrees, got {w}")
    if args.noise_flights < 0:
        raise ValueError(f"--noise-flights must be >= 0, got {args.noise_flights}")
    if args.turns and (any(not 0 < a <= 180 for a in args.turns) or args.turn_flights < 1):
        raise ValueError(f"--turns must be in (0, 180] degrees and --turn-flights >= 1, got "
                         f"{args.turns}, {args.turn_flights}")
    t0 = time.perf_counter()
    with _bar(args) as progress:
        rows = yaw_limit_rows(args.preset, tuple(args.window), tuple(args.collective),
                              args.seed, enforce=tuple(args.enforce),
                              noise_flights=args.noise_flights, periods=args.periods,
                              starts=args.starts, maxiter=args.maxiter,
                              force_range=args.force_range, authority=args.authority,
                              feedback_rad_s=args.feedback, progress=progress)
    turns = _turns(args, rows) if args.turns else []
    wall = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"preset": args.preset, "seed": args.seed, "wall_s": wall,
                          "rows": rows, **({"fastest_turns": turns} if turns else {})},
                         indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console(markup=False, highlight=False)
    t = Table(title=f"yaw limit, {args.preset} preset (verified 10 s flights from rest, "
                    f"noise 0; deg/s)")
    for name in ("L deg", "collective", "enforced", "period", "|theta|, |phi| max deg",
                 "phase deg", "yaw deg/s", "orbit", "predicted", "ZOH", "window held at",
                 "dz m", "wall s"):
        t.add_column(name)
    noisy = args.noise_flights > 0
    if noisy:
        for name in ("crash", "signed yaw deg/s", "median max angle deg", "null deg/s"):
            t.add_column(name)
    for r in rows:
        cells = [f"{r['window_deg']:g}", r["collective"], r["enforce"],
                 f"{r['period_steps']} ({r['period_s']:.2f} s)",
                 f"{r['theta_amp_deg']:.1f}, {r['phi_amp_deg']:.1f}", f"{r['phase_deg']:+.0f}",
                 f"{r['yaw_rate_deg_s']:.1f}", f"{r['orbit_yaw_rate_deg_s']:.1f}",
                 f"{r['predicted_deg_s']:.1f}", f"{r['predicted_zoh_deg_s']:.1f}",
                 _where(r), f"{r['altitude_change_m']:+.1f}", f"{r['wall_s']:.0f}"]
        if noisy:
            rb = r["robustness"]
            assert rb is not None  # noise flights were flown
            cells += [f"{rb['tracked']['crash_rate']:.0%}",
                      f"{rb['tracked']['signed_yaw_deg_s_all']:+.1f}",
                      f"{rb['tracked']['max_attitude_deg_median']:.1f}",
                      f"{rb['null']['yaw_deg_s_all']:.1f}"]
        t.add_row(*cells)
    con.print(t)
    for r in rows:
        for note in r["notes"]:
            print(f"note (L={r['window_deg']:g}, {r['collective']}, {r['enforce']}): {note}",
                  file=sys.stderr)
    if turns:
        con.print(_turn_table(turns))
    con.print(f"total wall time {wall:.0f} s")
    return 0


def _turns(args: argparse.Namespace, rows: list[Any]) -> list[dict[str, Any]]:
    """:func:`~ionocraft.heading.fastest_turn` on each row's pattern (progress on stderr)."""
    from ionocraft.heading.fastest import fastest_turn

    out = []
    for r in rows:
        print(f"fastest turns, L={r['window_deg']:g} deg, {r['collective']}, {r['enforce']}: "
              f"{', '.join(f'{a:g}' for a in args.turns)} deg ...", file=sys.stderr)
        out.append(fastest_turn(args.preset, r["window_deg"], turns_deg=tuple(args.turns),
                                n_flights=args.turn_flights, seed=args.seed, limit=r))
    return out


def _turn_table(turns: list[dict[str, Any]]) -> Any:
    from rich.table import Table

    t = Table(title="fastest turns: time to within 5 deg (s), the limit pattern from rest, "
                    "braked at 5 deg")
    for name in ("L deg", "turn deg", "ideal s", "noise-free s", "overshoot deg",
                 "max angle deg", "noisy median s (10-90 %)", "reached", "crashes"):
        t.add_column(name)
    for f in turns:
        for row in f["turns"]:
            t.add_row(f"{f['window_deg']:g}", f"{row['turn_deg']:g}", f"{row['ideal_s']:.2f}",
                      f"{row['noise_free_s']:.2f}", f"{row['noise_free_overshoot_deg']:.1f}",
                      f"{row['noise_free_max_attitude_deg']:.1f}",
                      f"{row['noisy_median_s']:.2f} ({row['noisy_p10_s']:.2f}-"
                      f"{row['noisy_p90_s']:.2f})",
                      f"{row['noisy_reached']}/{f['n_flights']}", f"{row['noisy_crashes']}")
    return t
