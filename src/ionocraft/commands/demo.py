"""``ionocraft demo``: a short flight that prints a summary and plots the Euler angles.

Writes ``flight.csv`` in the flight-log schema of :mod:`ionocraft.models.logs` (time, the 12
states with their units in the column names, the four thruster forces applied from each row
to the next), so ``ionocraft fit-model results/demo/flight.csv --out DIR`` fits a model to
it; ``euler_angles.png`` (angles against time) and ``attitude_loop.png`` (the (theta, phi)
loop whose area makes yaw).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

NAME = "demo"
HELP = "fly a short open-loop pitch/roll cycle and plot it"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--seconds", type=float, default=3.0, help="flight length cap (s)")
    p.add_argument("--hold", type=int, default=4,
                   help="control steps each pitch/roll primitive is held (default 4 = 40 ms)")
    p.add_argument("--out", default="results/demo", help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from ionocraft.env import IonocraftEnv
    from ionocraft.models.logs import write_flight_log
    from ionocraft.report.plots import plot_attitude_loop, plot_euler_angles
    from ionocraft.runtime.folders import check_output_dir

    out = check_output_dir(args.out, "demo output folder")  # before the flight
    env = IonocraftEnv(args.preset, noise_std=0.0)
    obs, _ = env.reset(seed=0)
    hi, lo = 0.5e-3, 0.25e-3
    # u+roll, u-pitch, u-roll, u+pitch (paper eq. lie-actions, 0.5/0.25 mN set)
    cycle = [[hi, hi, lo, lo], [lo, hi, hi, lo], [lo, lo, hi, hi], [hi, lo, lo, hi]]
    dt = env.params.control_dt_s
    rows = [(0.0, *obs)]
    actions = []
    steps = int(round(args.seconds / dt))
    end = "time limit"
    for k in range(steps):
        u = np.array(cycle[(k // args.hold) % 4])
        obs, _, crashed, truncated, _ = env.step(u)
        actions.append(u)
        rows.append(((k + 1) * dt, *obs))
        if crashed:
            end = "crash (|pitch| or |roll| > 45 deg)"
            break
        if truncated:
            break
    data = np.array(rows)
    log = write_flight_log(out / "flight.csv", data[:, 1:], np.array(actions).reshape(-1, 4),
                           dt)
    loop = plot_attitude_loop(data[:, 1:], out / "attitude_loop.png", dt_s=dt,
                              title=f"(pitch, roll) loop, hold {args.hold * dt:.2f} s")
    fig = plot_euler_angles(data[:, 0], data[:, 4], data[:, 5], data[:, 6],
                            out / "euler_angles.png",
                            title=f"open-loop pitch/roll cycle, hold {args.hold * dt:.2f} s "
                                  f"({args.preset} preset)")
    t_end = data[-1, 0]
    table = Table(title="ionocraft demo flight")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("preset", args.preset)
    table.add_row("flight time (s)", f"{t_end:.2f}")
    table.add_row("ended by", end)
    table.add_row("final yaw (deg)", f"{math.degrees(data[-1, 4]):.2f}")
    table.add_row("yaw rate (deg/s)", f"{abs(math.degrees(data[-1, 4])) / t_end:.2f}")
    table.add_row("max |pitch|, |roll| (deg)",
                  f"{np.degrees(np.abs(data[:, 5]).max()):.1f}, "
                  f"{np.degrees(np.abs(data[:, 6]).max()):.1f}")
    table.add_row("plots", f"{fig}\n{loop}")
    table.add_row("flight log", str(log))
    Console().print(table)
    return 0
