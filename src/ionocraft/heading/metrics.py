"""Per-flight heading metrics (deg, s), from a flight's states and its command.

With e(t) = wrap(psi(t) - psi*(t)) in deg (wrapped to [-180, 180)), t_0 the command's start
and tol the tolerance (5 deg):

* ``time_to_tol_s``: the first t >= t_0 with |e(t)| <= tol, minus t_0 (NaN: never);
* ``overshoot_deg`` (commands that settle: hold, step): over ``overshoot_s`` (1 s) from that
  time, the largest excursion past the command on the far side from the one the robot came
  from, max(0, -s e), s = sign of e the step before arrival (a 180 deg step may be taken
  either way round); with no approach (within tol from t_0, as a hold) the largest |e|;
  later excursions are the drift that ``settled_rms_deg`` and ``held`` measure;
* ``settled_rms_deg``: sqrt(mean e^2) over t >= time_to_tol + ``settle_s`` (the steady-state
  error; NaN if the flight reaches tol too late to leave a sample);
* ``held``: |e| <= tol at every step from time_to_tol to the flight's end (False if never
  reached or crashed);
* ``max_attitude_deg``: the largest |theta| or |phi|; ``crashed``: the flight ended at the
  crash limit (or left the model's domain).

A crashed flight is measured over the part it flew. Samples are the control steps' states.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.heading.commands import HeadingCommand
from ionocraft.params import PSI
from ionocraft.rewards import wrap_angle

TOLERANCE_DEG = 5.0
SETTLE_S = 0.5
"""Time after first reaching the tolerance before the settled error is measured (s)."""
OVERSHOOT_S = 1.0
"""Time after first reaching the tolerance over which the overshoot is measured (s)."""

METRICS = ("time_to_tol_s", "overshoot_deg", "settled_rms_deg", "held", "max_attitude_deg",
           "crashed")


def heading_error_deg(psi_rad: NDArray[np.float64], command: HeadingCommand,
                      control_dt_s: float) -> NDArray[np.float64]:
    """e(t) (deg) for yaw samples psi (..., T + 1) rad at t = k dt."""
    t = np.arange(psi_rad.shape[-1]) * control_dt_s
    return np.degrees(wrap_angle(psi_rad - command.at(t)))


def flight_metrics(flight: Any, command: HeadingCommand | str, *,
                   tol_deg: float = TOLERANCE_DEG,
                   settle_s: float = SETTLE_S,
                   overshoot_s: float = OVERSHOOT_S) -> dict[str, NDArray[Any]]:
    """The metrics above per robot of a :class:`~ionocraft.rollout.Rollout`, each (R,)."""
    cmd = HeadingCommand.parse(command)
    dt = float(flight.control_dt_s)
    n = flight.n_robots
    last = flight.valid_steps()
    err = heading_error_deg(flight.states[:, :, PSI], cmd, dt)
    k0 = int(np.ceil(cmd.start_s / dt - 1e-9))
    settle_k = int(round(settle_s / dt))
    out: dict[str, NDArray[Any]] = {k: np.full(n, np.nan) for k in METRICS}
    out["held"] = np.zeros(n, dtype=bool)
    out["crashed"] = np.asarray(flight.crashed, dtype=bool)
    out["max_attitude_deg"] = np.degrees(flight.max_attitude_rad)
    for r in range(n):
        e = err[r, : last[r] + 1]
        inside = np.flatnonzero(np.abs(e[k0:]) <= tol_deg)
        if inside.size == 0:
            continue
        k = k0 + int(inside[0])
        out["time_to_tol_s"][r] = (k - k0) * dt
        after = e[k:]
        if cmd.settles:
            end = min(last[r], k + int(round(overshoot_s / dt))) + 1
            past = e[k:end]
            s0 = float(np.sign(e[k - 1])) if k > k0 else 0.0   # the side it came from
            out["overshoot_deg"][r] = (max(0.0, float((-s0 * past).max())) if s0
                                       else float(np.abs(past).max()))
        late = e[k + settle_k:]
        if late.size:
            out["settled_rms_deg"][r] = float(np.sqrt(np.mean(late * late)))
        out["held"][r] = bool(not out["crashed"][r] and np.all(np.abs(after) <= tol_deg))
    return out


RECORD_PREFIX = "heading_"


def record_columns(flight: Any, command: HeadingCommand | str) -> dict[str, NDArray[Any]]:
    """:func:`flight_metrics` as the MBRL records' columns (``heading_time_to_tol_s``, ...;
    ``crashed`` and the largest angle are columns of every record already)."""
    m = flight_metrics(flight, command)
    return {RECORD_PREFIX + k: v for k, v in m.items()
            if k not in ("crashed", "max_attitude_deg")}


def records_line(rows: Any) -> str:
    """One line over MBRL records with the ``heading_*`` columns (a trial's robots): the
    median time to 5 deg (and how many arrived), the median settled RMS error, the share
    held, the crashes."""
    t = np.array([float(r[RECORD_PREFIX + "time_to_tol_s"]) for r in rows])
    rms = np.array([float(r[RECORD_PREFIX + "settled_rms_deg"]) for r in rows])
    held = np.array([float(r[RECORD_PREFIX + "held"]) for r in rows])
    crashed = sum(bool(r.get("crashed")) for r in rows)
    ok = np.isfinite(t)
    med_t = f"{np.median(t[ok]):.2f} s" if ok.any() else "never"
    med_r = f"{np.median(rms[np.isfinite(rms)]):.2f} deg" if np.isfinite(rms).any() else "-"
    return (f"heading: median time to {TOLERANCE_DEG:g} deg {med_t} ({int(ok.sum())}/{len(t)} "
            f"arrived), median settled RMS {med_r}, held {100 * float(np.mean(held)):.0f} %, "
            f"crashed {crashed}/{len(t)}")


def summarise(metrics: dict[str, NDArray[Any]]) -> dict[str, float]:
    """Medians over flights (NaN-free parts), the share reaching tol and holding it, and the
    crash count."""
    t = metrics["time_to_tol_s"]
    reached = np.isfinite(t)

    def med(key: str) -> float:
        v = np.asarray(metrics[key], dtype=float)
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else float("nan")

    return {"flights": int(t.size), "reached": int(reached.sum()),
            "time_to_tol_s": med("time_to_tol_s"), "overshoot_deg": med("overshoot_deg"),
            "settled_rms_deg": med("settled_rms_deg"),
            "held_fraction": float(np.mean(metrics["held"])) if t.size else float("nan"),
            "max_attitude_deg": float(np.max(metrics["max_attitude_deg"])) if t.size
            else float("nan"),
            "crashes": int(np.sum(metrics["crashed"]))}


__all__ = ["METRICS", "RECORD_PREFIX", "SETTLE_S", "TOLERANCE_DEG", "flight_metrics",
           "heading_error_deg", "record_columns", "records_line", "summarise"]
