"""``ionocraft lie-table``: the paper's Table II, its crash claim, and the stabilised bracket.

Default mode: for each eps, the open-loop Lie-bracket yaw rate (deg/s) and simulation-stop
time (s) under the Table II conditions (no noise, at rest, nominal robot), the paper's
numbers beside them, the same at every starting phase of the cycle, and the crash claim
(N robots with inertia variation and random initial attitude, seeded; with the preset's noise
and without). ``--json`` prints a list with one object per eps (``eps_s``,
``yaw_rate_deg_s``, ``stop_time_s``, ...).

``--stabilised``: the bracket plus PD attitude feedback, per eps: sustained yaw rate and crash
rate with and without assembly variation, and under noise beside a feedback-only baseline.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ionocraft.records import YAW_RATE

NAME = "lie-table"
HELP = "paper Table II: Lie-bracket eps vs yaw rate vs stop"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.add_argument("--eps", type=float, nargs="+", default=None,
                   help="hold times eps (s) (default: Table II's; --stabilised: up to 0.2)")
    p.add_argument("--phase", type=int, default=None,
                   help="starting position in the cycle (default 1 = u+roll first)")
    p.add_argument("--primitives", default="published", choices=["published", "text"],
                   help="primitive set: published (0.5/0.25 mN, default) or text (0.15/0.05)")
    p.add_argument("--trials", type=int, default=100,
                   help="robots for the crash claim / stabilised runs (0 skips the claim)")
    p.add_argument("--seed", type=int, default=0, help="seed of the robot draw and noise")
    p.add_argument("--stabilised", action="store_true",
                   help="report the stabilised bracket instead of Table II")
    p.add_argument("--wn", type=float, default=4.0,
                   help="stabilised: attitude-loop natural frequency (rad/s, default 4)")
    p.add_argument("--zeta", type=float, default=0.7, help="stabilised: damping (default 0.7)")
    p.set_defaults(func=run)


def table_rows(preset: str, eps: list[float] | None, phase: int | None, primitives: str,
               trials: int, seed: int) -> list[dict[str, Any]]:
    """Table II rows with the paper beside them, all phases, and the crash claim."""
    from ionocraft.control.lie_bracket import DEFAULT_PHASE
    from ionocraft.experiments import lie_table as lt
    from ionocraft.params import get_preset

    params = get_preset(preset)
    eps_list = list(eps) if eps else list(lt.TABLE_EPS)
    ph = DEFAULT_PHASE if phase is None else phase
    by_phase = lt.lie_table_phases(params, eps_list, phases=(0, 1, 2, 3),
                                   primitive_set=primitives)
    rows = lt.compare_with_paper(by_phase[ph % 4])
    crash: dict[float, list[dict[str, Any]]] = {}
    if trials > 0:
        for sigma in (None, 0.0):
            for r in lt.crash_rate(params, eps_list, trials, seed, noise_std=sigma, phase=ph,
                                   primitive_set=primitives):
                crash.setdefault(r["eps_s"], []).append(r)
    for i, row in enumerate(rows):
        row["preset"] = params.name
        row["primitive_set"] = primitives
        row["by_phase"] = {str(p): {YAW_RATE: by_phase[p][i][YAW_RATE],
                                    "stop_time_s": by_phase[p][i]["stop_time_s"]}
                           for p in sorted(by_phase)}
        if trials > 0:
            row["crash_claim"] = crash[row["eps_s"]]
    return rows


def stabilised_rows(preset: str, eps: list[float] | None, phase: int | None,
                    primitives: str, trials: int, seed: int, wn: float,
                    zeta: float) -> list[dict[str, Any]]:
    """Per eps: the stabilised bracket nominal, with variation, and with variation + noise."""
    from ionocraft.control.lie_bracket import DEFAULT_PHASE
    from ionocraft.experiments import lie_table as lt
    from ionocraft.params import get_preset

    params = get_preset(preset)
    eps_list = list(eps) if eps else list(lt.STABILISED_EPS)
    ph = DEFAULT_PHASE if phase is None else phase
    n = max(trials, 1)
    common: dict[str, Any] = {"natural_frequency_rad_s": wn, "damping": zeta,
                              "primitive_set": primitives, "phase": ph}
    cases = {
        "nominal": lt.stabilised_performance(params, eps_list, 1, seed, variation=False,
                                             **common),
        "variation": lt.stabilised_performance(params, eps_list, n, seed, variation=True,
                                               **common),
        "variation_noise": lt.stabilised_performance(params, eps_list, n, seed,
                                                     variation=True,
                                                     noise_std=params.noise_std, **common),
    }
    rows = []
    for i, e in enumerate(eps_list):
        row: dict[str, Any] = {"eps_s": float(e), "preset": params.name,
                               "primitive_set": primitives, "phase": ph % 4,
                               "natural_frequency_rad_s": wn, "damping": zeta}
        for name, res in cases.items():
            r = dict(res[i])
            for k in ("eps_s", "natural_frequency_rad_s", "damping"):
                r.pop(k)
            row[name] = r
        rows.append(row)
    return rows


def _f(v: Any, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def _pct(v: Any) -> str:
    return "-" if v is None else f"{100 * v:+.1f}%"


def run(args: argparse.Namespace) -> int:
    if args.stabilised:
        rows = stabilised_rows(args.preset, args.eps, args.phase, args.primitives,
                               args.trials, args.seed, args.wn, args.zeta)
    else:
        rows = table_rows(args.preset, args.eps, args.phase, args.primitives, args.trials,
                          args.seed)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    con = Console(markup=False, highlight=False)
    if args.stabilised:
        _print_stabilised(con, Table, rows)
        return 0
    t = Table(title=f"Table II: Lie bracket eps vs yaw rate vs simulation stop "
                    f"({rows[0]['preset']} preset, {rows[0]['primitive_set']} primitives, "
                    f"phase {rows[0]['phase']}, no noise, from rest)")
    for col in ("eps (s)", "yaw (deg/s)", "paper", "dev", "stop (s)", "paper", "dev",
                "ph. 0 yaw", "ph. 0 stop"):
        t.add_column(col, justify="right")
    for r in rows:
        p0 = r["by_phase"]["0"]
        t.add_row(f"{r['eps_s']:.2f}", _f(r[YAW_RATE]),
                  _f(r["paper_yaw_rate_deg_s"], ".1f"), _pct(r["yaw_rate_rel_dev"]),
                  _f(r["stop_time_s"]) + ("" if r["crashed"] else " (no stop)"),
                  _f(r["paper_stop_time_s"]), _pct(r["stop_time_rel_dev"]),
                  _f(p0[YAW_RATE]), _f(p0["stop_time_s"]))
    con.print(t)
    ok = [r["within_tolerance"] for r in rows if r["within_tolerance"] is not None]
    if ok:
        con.print(f"rows within 5 % of the paper: {sum(ok)} of {len(ok)}")
    if "crash_claim" in rows[0]:
        c0 = rows[0]["crash_claim"]
        c = Table(title=f"crash claim: stop (|pitch| or |roll| > 45 deg) before "
                        f"{c0[0]['max_steps']} steps, N = {c0[0]['n_robots']} robots with "
                        f"inertia variation and random initial attitude, seed {c0[0]['seed']}")
        c.add_column("eps (s)", justify="right")
        for cc in c0:
            c.add_column(f"crashed, noise {cc['noise_std']:g}", justify="right")
            c.add_column("mean stop (s)", justify="right")
        for r in rows:
            cells = [f"{r['eps_s']:.2f}"]
            for cc in r["crash_claim"]:
                mark = "" if cc["claim_holds"] else " (<= 90 %)"
                cells += [f"{cc['n_crashed']}/{cc['n_robots']}{mark}",
                          _f(cc["mean_stop_time_s"])]
            c.add_row(*cells)
        con.print(c)
    return 0


def _print_stabilised(con: Any, table_cls: Any, rows: list[dict[str, Any]]) -> None:
    r0 = rows[0]
    con.print(f"stabilised Lie bracket ({r0['preset']} preset, {r0['primitive_set']} "
              f"primitives, w_n = {r0['natural_frequency_rad_s']:g} rad/s, zeta = "
              f"{r0['damping']:g}); yaw rate = |psi_end - psi_0| / flight time")
    for name in ("nominal", "variation", "variation_noise"):
        case = r0[name]
        label = {"nominal": "nominal robot at rest, no noise",
                 "variation": "inertia variation + random initial attitude, no noise",
                 "variation_noise": "inertia variation + random initial attitude, noise "
                                    f"{case['noise_std']:g}"}[name]
        t = table_cls(title=f"{label} (N = {case['n_robots']}, seed {case['seed']})")
        for col in ("eps (s)", "yaw mean", "yaw median", "signed mean", "late-half",
                    "crashed", "max |att.|"):
            t.add_column(col, justify="right")
        for r in rows:
            c = r[name]
            t.add_row(f"{r['eps_s']:.2f}", _f(c[YAW_RATE]["mean"]),
                      _f(c[YAW_RATE]["median"]),
                      _f(c["signed_yaw_rate_deg_s"]["mean"], "+.2f"),
                      _f(c["late_yaw_rate_deg_s"]["mean"]),
                      f"{round(c['crash_fraction'] * c['n_robots'])}/{c['n_robots']}",
                      _f(c["max_attitude_deg"]["max"], ".1f"))
        con.print(t)
        base = case["null_baseline"]
        con.print(f"  null baseline (feedback only, no bracket): yaw "
                  f"{base['yaw_rate_deg_s']['mean']:.2f} deg/s mean, signed mean "
                  f"{base['signed_yaw_rate_deg_s']['mean']:+.2f}, crashed "
                  f"{base['crash_fraction']:.0%}")
    con.print("yaw rates in deg/s over robots (yaw = |psi_end - psi_0| / flight time; "
              "signed: with its sign; late-half: last 5 s of full flights); max |att.|: "
              "largest |pitch| or |roll| (deg). Under noise, |yaw| at the null baseline's "
              "level is noise, not control; the signed mean is not fooled by it.")
