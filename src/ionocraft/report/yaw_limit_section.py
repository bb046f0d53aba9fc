"""Report section: the yaw limit, and every controller we measured as a fraction of it.

Reads the ``yaw_limit/<preset>/<collective>/<enforce>/L<deg>`` units
(:func:`ionocraft.experiments.units.yaw_limit_unit`) and, where present, the stabilised
bracket and MBRL units. Writes ``tables/yaw_limit.csv``, ``tables/yaw_limit_fractions.csv``,
``figures/yaw_limit.png`` (limit against window, with the small-angle law) and
``figures/yaw_limit_loops.png`` (the optimal loops in the (theta, phi) plane).

Fractions. A controller that flew with at most |theta|, |phi| <= L_used (the largest over
its flights' median) is compared with the limit *of that window*, interpolated in log-log
between the measured windows (the limit grows as L^1.5, eq. (4) of
``docs/yaw_limit.md``); below the smallest or above the largest window it is extrapolated
with the L^1.5 law from the nearest one. All rates are |psi_end - psi_0| / T; for MBRL
flights T is the full flight length (10 s) also for a robot that crashed, which keeps the
yaw it made before the crash.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, cast

import numpy as np

from ionocraft.records import YAW_RATE, YawLimitRow
from ionocraft.report.document import Document, Figure, Heading, Paragraph, Table
from ionocraft.report.heading_section import is_heading_run
from ionocraft.report.plots import note_if_sparse, plt, save_figure
from ionocraft.report.sections import Section, with_prefix
from ionocraft.rewards import reward_window_deg
from ionocraft.runs import write_csv

PREFIX = "yaw_limit/"
ABOVE_LIMIT = (
    "Above 100 % of the limit is no contradiction: the limit is the best yaw flown "
    "noise-free from rest with |theta|, |phi| <= L, and a controller beyond it either flew "
    "outside the window L (see its largest angle: the limit of the wider window is higher) or "
    "gained yaw from the preset's noise (an unsigned |psi_end - psi_0| / T counts the noise's "
    "drift, as the level-holding null shows).")
"""The explanation every table and figure showing a fraction of the limit gives for values
above 100 %."""


def _rows(res: dict[str, dict[str, Any]]) -> list[YawLimitRow]:
    """The yaw-limit units' rows (:class:`~ionocraft.records.YawLimitRow`), in table order."""
    rows = [cast(YawLimitRow, r) for k, r in res.items() if k.startswith(PREFIX)]
    order = {"paper": 0, "physical": 1, "free": 0, "hover": 1, "substep": 0, "control": 1}
    return sorted(rows, key=lambda r: (order.get(r["preset"], 9), order[r["enforce"]],
                                       order[r["collective"]], r["window_deg"]))


def limit_at(rows: list[YawLimitRow], preset: str, collective: str, window_deg: float,
             enforce: str = "substep") -> float | None:
    """The verified limit (deg/s) at ``window_deg``: log-log interpolation between the
    measured windows, the L^1.5 law beyond them; None without a measured row."""
    pts = sorted((r["window_deg"], r[YAW_RATE]) for r in rows
                 if r["preset"] == preset and r["collective"] == collective
                 and r["enforce"] == enforce and r[YAW_RATE] > 0)
    if not pts or not window_deg > 0:
        return None
    ws, ys = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    x = math.log(window_deg)
    if x <= ws[0]:
        return float(math.exp(ys[0] + 1.5 * (x - ws[0])))
    if x >= ws[-1]:
        return float(math.exp(ys[-1] + 1.5 * (x - ws[-1])))
    return float(math.exp(np.interp(x, ws, ys)))


def _limit_table(doc: Document, rows: list[YawLimitRow], out: Path) -> None:
    flat = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        body = []
        for r in (r for r in rows if r["preset"] == preset):
            rb = r.get("robustness") or {}
            tr, nu = rb.get("tracked", {}), rb.get("null", {})
            held = ("substep" if r["respected_substep"] else
                    "control only" if r["respected_control"] else "NO")
            body.append([f"{r['window_deg']:g}", r["collective"], r["enforce"],
                         f"{r['period_steps']} ({r['period_s']:.2f} s)",
                         f"{r['theta_amp_deg']:.1f} / {r['phi_amp_deg']:.1f}",
                         f"{r['phase_deg']:+.0f}", f"**{r['yaw_rate_deg_s']:.1f}**",
                         f"{r['orbit_yaw_rate_deg_s']:.1f}", f"{r['predicted_deg_s']:.1f}",
                         f"{r['predicted_zoh_deg_s']:.1f}", held,
                         f"{r['max_attitude_substep_deg']:.1f}",
                         f"{r['altitude_change_m']:+.0f}",
                         f"{100 * tr['crash_rate']:.0f} %" if tr else "-",
                         f"{tr['yaw_deg_s_survivors']:.1f}" if tr else "-",
                         f"{nu['yaw_deg_s_all']:.1f}" if nu else "-"])
            flat.append({k: v for k, v in r.items()
                         if k not in ("pattern", "loop", "robustness", "notes",
                                      "rates_by_period_deg_s", "periods_searched")}
                        | {"tracked_crash_rate": tr.get("crash_rate"),
                           "tracked_yaw_deg_s": tr.get("yaw_deg_s_survivors"),
                           "null_yaw_deg_s": nu.get("yaw_deg_s_all"),
                           "noise_flights": rb.get("n_flights", 0)})
        n_noise = next(((r.get("robustness") or {}).get("n_flights") for r in rows
                        if r["preset"] == preset and r.get("robustness")), 0)
        doc.add(Table(
            ["L (deg)", "collective", "window at", "period", "max |theta| / |phi| (deg)",
             "phase (deg)", "yaw (deg/s)", "orbit", "law (4)", "ZOH QP", "held at",
             "max substep (deg)", "dz (m)", "crashed, noise", "yaw kept", "null"], body,
            caption=f"Preset `{preset}`, nominal robot, forces in the planner range, from "
                    "rest. yaw: |psi_end - psi_0| / 10 s of the verified BatchSimulator "
                    "flight (start-up plus the period repeated, noise 0); orbit: yaw per "
                    "period / period; law (4): C(gamma) L^1.5 alpha^0.5 (small angles, "
                    "continuous time); ZOH QP: the small-angle optimum at the control rate. "
                    f"Noise columns: {n_noise} flights under the preset's state noise with "
                    "PD tracking of the pattern (yaw kept: mean over survivors), and the "
                    "noise-only null (the same loop holding level)."))
    write_csv(out / "tables" / "yaw_limit.csv", flat)


def _plot_limits(rows: list[YawLimitRow], path: Path) -> Path:
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    fig, axes = plt.subplots(1, len(presets), figsize=(4.6 * len(presets), 3.6),
                             constrained_layout=True, squeeze=False)
    for ax, preset in zip(axes[0], presets, strict=True):
        for i, (coll, enf) in enumerate(sorted({(r["collective"], r["enforce"]) for r in rows
                                                if r["preset"] == preset})):
            sel = [r for r in rows if (r["preset"], r["collective"], r["enforce"])
                   == (preset, coll, enf)]
            w = [r["window_deg"] for r in sel]
            color = f"C{i}"
            ax.plot(w, [r[YAW_RATE] for r in sel], "o-", color=color,
                    label=f"{coll} collective, window at {enf}s")
            ax.plot(w, [r["predicted_deg_s"] for r in sel], "--", color=color, alpha=0.6,
                    lw=1, label=f"law (4), {coll}")
        ax.set(xscale="log", yscale="log", xlabel="window L (deg)",
               ylabel="verified yaw rate (deg/s)", title=f"{preset} preset")
        ws = sorted({r["window_deg"] for r in rows})
        ax.set_xticks(ws, [f"{x:g}" for x in ws])
        ax.minorticks_off()
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, frameon=False, loc="upper left")
        note_if_sparse(ax, "one window measured, no curve; the table gives its limit")
    return save_figure(fig, path, dpi=130)


def _plot_loops(rows: list[YawLimitRow], path: Path) -> Path:
    keys = list(dict.fromkeys((r["preset"], r["collective"]) for r in rows
                              if r["enforce"] == "substep" and r.get("loop")))
    ncol = min(2, len(keys))  # two panels a row: the legends stay legible on the page
    nrow = -(-len(keys) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 3.5 * nrow),
                             constrained_layout=True, squeeze=False)
    for ax in axes.flat[len(keys):]:
        ax.set_visible(False)
    for ax, (preset, coll) in zip(axes.flat, keys, strict=False):
        sel = [r for r in rows if (r["preset"], r["collective"], r["enforce"])
               == (preset, coll, "substep") and r.get("loop")]
        for i, r in enumerate(sel):
            th, ph = np.asarray(r["loop"]["theta_deg"]), np.asarray(r["loop"]["phi_deg"])
            ax.plot(np.append(th, th[0]), np.append(ph, ph[0]), color=f"C{i}", lw=1.2,
                    label=f"L = {r['window_deg']:g}: {r['yaw_rate_deg_s']:.0f} deg/s")
            big = r["window_deg"]
            ax.plot([-big, big, big, -big, -big], [-big, -big, big, big, -big], ":",
                    color=f"C{i}", lw=0.7)
        ax.set(xlabel="pitch theta (deg)", ylabel="roll phi (deg)", aspect="equal",
               title=f"{preset}, {coll} collective")
        ax.title.set_fontsize(9)
        ax.legend(fontsize=7, frameon=False, loc="center")
        ax.grid(alpha=0.3)
    return save_figure(fig, path, dpi=130)


def _flown(sel: list[dict[str, Any]], t_full: float, signed: bool) -> dict[str, float]:
    """Median yaw over the full T (deg/s; a crashed robot keeps the yaw made before the
    crash; ``signed``: psi_end itself, positive = the commanded direction, else |psi_end|),
    crash rate and median largest |theta| or |phi| (deg) of some MBRL flights."""
    def yaw(t: dict[str, Any]) -> float:
        v = float(t["psi_end_deg"])
        return (v if signed else abs(v)) / t_full

    return {"yaw_deg_s": float(np.median([yaw(t) for t in sel])), "signed": signed,
            "crash_rate": float(np.mean([str(t["crashed"]).lower() in ("true", "1")
                                         for t in sel])),
            "window_deg": float(np.median([max(float(t["max_abs_theta_deg"]),
                                               float(t["max_abs_phi_deg"])) for t in sel]))}


FROM_TRIAL = 3
"""Learned agents are judged from this trial on (the aim of the limit study)."""


def _controller_rows(res: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every measured controller: name, condition, median yaw, crash rate, window used and
    the window its reward commands (None: no window reward). Commanded-heading runs are
    left out: their yaw rate is not their objective."""
    out: list[dict[str, Any]] = []
    for k, r in sorted(res.items()):
        if k.startswith("stabilised/") and r.get("noise_std", 0) == 0:
            cond = "variation" if r["variation"] else "nominal"
            best = max(r["rows"], key=lambda x: x[YAW_RATE]["median"])
            out.append({"controller": f"stabilised bracket, best eps = {best['eps_s']:g} s",
                        "preset": r["preset"], "condition": cond, "noise": "none",
                        "reward_window_deg": None,
                        "yaw_deg_s": best[YAW_RATE]["median"],
                        "crash_rate": best["crash_fraction"],
                        "window_deg": best["max_attitude_deg"]["median"]})
        elif k.startswith("mbrl/") and not is_heading_run(k, r):
            run = k.split("/")[1]
            trials = r.get("trials", [])
            refs = [t for t in r.get("references", []) if t["controller"] == "oracle"]
            if not trials:
                continue
            t_full = max(float(t["flight_time_s"]) for t in trials + refs)
            last = max(int(t["trial"]) for t in trials)
            first = min(FROM_TRIAL, last)
            # records written before the preset was recorded are the paper preset's
            base = {"preset": str(trials[0].get("preset", "paper")),
                    "condition": str(trials[0]["condition"]),
                    "seed": int(trials[0]["seed"]), "noise": "preset's",
                    "reward_window_deg": reward_window_deg(trials[0]["reward"])}
            groups = [(f"{run}: learned, trials {first}-{last}",
                       [t for t in trials if int(t["trial"]) >= max(first, 1)]),
                      (f"{run}: " + ("oracle, exact inertia (true model)"
                                     if any(t["controller"] == "mbrl_tracking" for t in trials)
                                     else "oracle MPC (true model)"), refs)]
            # the progress reward commands positive yaw: its runs are judged signed
            signed = str(trials[0]["reward"]).startswith("progress")
            out += [base | {"controller": name} | _flown(sel, t_full, signed)
                    for name, sel in groups if sel]
    return out


def _fractions(doc: Document, rows: list[YawLimitRow], res: dict[str, dict[str, Any]],
               out: Path) -> None:
    body, flat = [], []
    for c in _controller_rows(res):
        lim_used = limit_at(rows, c["preset"], "free", c["window_deg"])
        w_cmd = c["reward_window_deg"]
        lim_cmd = limit_at(rows, c["preset"], "free", w_cmd) if w_cmd else None
        if lim_used is None:
            continue
        f_used = c["yaw_deg_s"] / lim_used
        f_cmd = c["yaw_deg_s"] / lim_cmd if lim_cmd else None
        flat.append(c | {"limit_at_window_used_deg_s": lim_used, "fraction_at_window_used":
                         f_used, "limit_at_reward_window_deg_s": lim_cmd,
                         "fraction_at_reward_window": f_cmd})
        body.append([c["controller"], c["condition"] + (f", seed {c['seed']}"
                                                        if "seed" in c else ""),
                     c["noise"], f"{c['yaw_deg_s']:.1f}", f"{100 * c['crash_rate']:.0f} %",
                     f"{w_cmd:g}" if w_cmd else "-",
                     f"{lim_cmd:.1f}" if lim_cmd else "-",
                     f"{100 * f_cmd:.0f} %" if f_cmd is not None else "-",
                     f"{c['window_deg']:.1f}", f"{lim_used:.1f}", f"{100 * f_used:.0f} %"])
    if not body:
        return
    write_csv(out / "tables" / "yaw_limit_fractions.csv", flat)
    doc.add(Heading("Measured controllers as fractions of the limit", 3))
    doc.add(Table(["controller", "condition", "noise", "median yaw (deg/s)", "crashed",
                   "reward window (deg)", "limit there (deg/s)", "fraction",
                   "median max angle flown (deg)", "limit there", "fraction"], body,
                  caption="Every controller of this run against the limit (free "
                          "collective, window at substeps, preset `paper`): at the window "
                          "its reward commands, and at the largest angle it actually flew "
                          "(the median over robots of max(|theta|, |phi|) over the flight). "
                          "Limits between measured windows are interpolated, beyond them "
                          "extrapolated with the L^1.5 law. MBRL yaw: |psi_end - psi_0| / T "
                          "with T the full flight length, so a robot that crashed keeps only "
                          "the yaw it made before the crash; learned agents pooled over "
                          f"trials {FROM_TRIAL} to the last. The limit is noise-free from "
                          "rest; MBRL flights fly under the preset's noise. " + ABOVE_LIMIT))


def _color(controller: str) -> str:
    """One colour per kind of controller in the fractions figure."""
    for key, color in (("(null)", "0.6"), ("learned", "C0"), ("oracle", "C1"),
                       ("stabilised", "C4"), ("limit", "C2")):
        if key in controller:
            return color
    return "C7"


def _plot_fractions(flat: list[dict[str, Any]], path: Path) -> Path:
    """Horizontal bars: fraction of the limit per controller, one panel per window."""
    keys = list(dict.fromkeys((r["preset"], r["window_deg"]) for r in flat))
    counts = [sum(1 for r in flat if (r["preset"], r["window_deg"]) == k) for k in keys]
    fig, axes = plt.subplots(len(keys), 1, figsize=(8.5, sum(0.9 + 0.3 * n for n in counts)),
                             gridspec_kw={"height_ratios": counts},
                             constrained_layout=True, squeeze=False)
    for ax, (preset, w) in zip(axes[:, 0], keys, strict=True):
        sel = [r for r in flat if (r["preset"], r["window_deg"]) == (preset, w)]
        y = np.arange(len(sel))[::-1]
        frac = [100 * r["fraction_of_limit"] for r in sel]
        crashed = [bool(r["crash_rate"]) for r in sel]
        colors = [_color(r["controller"]) for r in sel]
        ax.barh(y, frac, color=colors)
        for yi, f, c in zip(y, frac, crashed, strict=True):
            if c:
                ax.barh(yi, f, color="none", edgecolor="k", hatch="//", lw=0)
        for yi, f in zip(y, frac, strict=True):
            if f > 100:
                ax.text(f + 1, yi, f"{f:.0f} %", va="center", fontsize=6)
        ax.set_yticks(y, [f"{r['controller']} ({r['condition']})" for r in sel], fontsize=6)
        ax.axvline(80, ls="--", color="k", lw=0.8)
        ax.set_xlim(min(0.0, min(frac) - 5), max(130.0, max(frac) + 15))
        ax.set_title(f"{preset} preset, window {w:g} deg", fontsize=9)
        ax.set_xlabel("fraction of the limit (%)", fontsize=8)
        ax.grid(alpha=0.3, axis="x")
    return save_figure(fig, path, dpi=130)


def _by_window(doc: Document, rows: list[YawLimitRow], res: dict[str, dict[str, Any]],
               out: Path) -> None:
    """Issue table: per window and condition the limit, the limit pattern with feedback
    under noise, the stabilised bracket inside the window, and the MBRL runs whose reward
    commands that window (oracle MPC and learned, pooled over seeds)."""
    ctl = _controller_rows(res)
    body: list[list[str]] = []
    flat: list[dict[str, Any]] = []
    for preset in dict.fromkeys(r["preset"] for r in rows):
        windows = sorted({r["window_deg"] for r in rows if r["preset"] == preset
                          and r["collective"] == "free" and r["enforce"] == "substep"})
        for w in windows:
            lim = limit_at(rows, preset, "free", w)
            if lim is None:
                continue
            lr = next(r for r in rows if (r["preset"], r["collective"], r["enforce"],
                                          r["window_deg"]) == (preset, "free", "substep", w))
            entries: list[tuple[str, str, str, float, float | None, float | None]] = [
                ("limit (noise 0, from rest)", "nominal", "-", lim, 0.0,
                 lr["max_attitude_substep_deg"])]
            rb = lr.get("robustness")
            if rb:
                for key, name in (("tracked", "limit pattern + PD, preset's noise"),
                                  ("null", "PD holding level, preset's noise (null)")):
                    entries.append((name, "nominal", f"{rb['n_flights']} flights",
                                    rb[key].get("signed_yaw_deg_s_all",
                                                rb[key]["yaw_deg_s_all"]),
                                    rb[key]["crash_rate"],
                                    rb[key].get("max_attitude_deg_median")))
            for k, r in sorted(res.items()):
                if not (k.startswith("stabilised/") and r["preset"] == preset):
                    continue
                inside = [x for x in r["rows"] if x["max_attitude_deg"]["median"] <= w]
                if inside:
                    b = max(inside, key=lambda x: x[YAW_RATE]["median"])
                    entries.append((f"stabilised bracket (eps = {b['eps_s']:g} s, noise "
                                    f"{r.get('noise_std', 0):g})",
                                    "variation" if r["variation"] else "nominal", "-",
                                    b[YAW_RATE]["median"], b["crash_fraction"],
                                    b["max_attitude_deg"]["median"]))
            groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
            for c in ctl:
                rw = c.get("reward_window_deg")
                if c["preset"] == preset and "seed" in c and rw is not None and abs(
                        rw - w) < 1e-9:
                    groups.setdefault((c["controller"], c["condition"]), []).append(c)
            for (name, cond), cs in sorted(groups.items()):
                used = sorted(c["seed"] for c in cs)
                entries.append((name, cond, f"{len(used)} ({', '.join(map(str, used))})",
                                float(np.median([c["yaw_deg_s"] for c in cs])),
                                float(np.mean([c["crash_rate"] for c in cs])),
                                float(np.median([c["window_deg"] for c in cs]))))
            for name, cond, seeds, yaw, crash, ang in entries:
                flat.append({"preset": preset, "window_deg": w, "controller": name,
                             "condition": cond, "seeds": seeds, "yaw_deg_s": yaw,
                             "fraction_of_limit": yaw / lim, "crash_rate": crash,
                             "max_angle_deg": ang})
                body.append([f"{preset}, {w:g}", cond, name, seeds, f"{yaw:.1f}",
                             f"{100 * yaw / lim:.0f} %",
                             "-" if crash is None else f"{100 * crash:.0f} %",
                             "-" if ang is None else f"{ang:.1f}"])
    if not body:
        return
    write_csv(out / "tables" / "yaw_limit_by_window.csv", flat)
    fig = _plot_fractions(flat, out / "figures" / "yaw_limit_fractions.png")
    doc.add(Heading("Learned control against the limit, by window", 3))
    doc.add(Table(["preset, window (deg)", "condition", "controller", "seeds",
                   "yaw (deg/s)", "fraction of the limit", "crashed", "max angle (deg)"],
                  body, caption=(
                      "The limit of the window (free collective), the limit's pattern flown "
                      "with PD tracking under the preset's noise, the stabilised bracket at "
                      "its best hold time inside the window, and every MBRL run whose reward "
                      "commands this window (its oracle MPC and its learned agent from trial "
                      f"{FROM_TRIAL} on; yaw: median over seeds of the per-seed medians, "
                      "crashes: mean over seeds). Yaw is signed (positive: the commanded "
                      "direction) for the limit pattern, its null and the `progress` reward "
                      "runs, |psi_end - psi_0| / T for the others; under the `paper` "
                      "preset's noise the level-holding null drifts in yaw (its omega_z "
                      "noise integrates, and nothing can torque yaw back), so unsigned "
                      "numbers there include that drift. Aim: learned, >= 80 % of the "
                      "limit, no crash. " + ABOVE_LIMIT)))
    doc.add(Figure(fig, "Each controller as a fraction of the limit of the window, per "
                        "window and condition (bars; hatched: some flights crashed). The "
                        "dashed line is the aim, 80 %; bars above 100 % carry their "
                        "value. " + ABOVE_LIMIT))


HORIZONS = (1, 5, 10, 20)
"""Steps at which the horizon-error table scores the learned models (20 = the planner's H)."""


def _horizon_table(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    """Where the yaw is lost: each limit-study run's last model, rolled out open loop on its
    own last flights and on its oracle's (:func:`ionocraft.runs.analyses.horizon_errors`),
    beside persistence and the noise floor."""
    from ionocraft.runs import RunLayout, load_config
    from ionocraft.runs.analyses import horizon_errors
    from ionocraft.runtime.store import UnitStore

    body, flat = [], []
    store = UnitStore(out)
    sigma = None
    for k, r in sorted(res.items()):
        trials = r.get("trials", []) if k.startswith("mbrl/") else []
        if not trials or not str(trials[0]["reward"]).startswith("progress"):
            continue
        run_dir = store.work_path(k)
        layout = RunLayout(run_dir)
        if not (layout.models_dir / "last.json").is_file():
            continue
        try:
            sigma = load_config(layout.config).params.noise_std
        except (OSError, ValueError):
            pass
        sources = ["trial"] + (["oracle"] if layout.reference_flights("oracle").is_file()
                               else [])
        for src in sources:
            try:
                e = horizon_errors(run_dir, src, horizons=HORIZONS)
            except (OSError, ValueError):
                continue
            g = e["groups"].get("angles")
            if not g or not e["robots"] or "psi" not in g["per_state"]:
                continue
            psi = g["per_state"]["psi"]
            name = "its own last trial" if src == "trial" else "its oracle MPC's flights"
            body.append([k.removeprefix("mbrl/"), name, str(e["robots"])]
                        + [f"{m:.1f}" for m in psi]
                        + [f"{g['model'][-1]:.1f} / {g['persistence'][-1]:.1f}"])
            flat.append({"unit": k, "flights": src, "robots": e["robots"]}
                        | {f"psi_model_k{h}_deg": m for h, m in zip(HORIZONS, psi, strict=True)}
                        | {f"angles_model_k{h}_deg": m for h, m in zip(HORIZONS, g["model"],
                                                                      strict=True)}
                        | {f"angles_persistence_k{h}_deg": p
                           for h, p in zip(HORIZONS, g["persistence"], strict=True)})
    if not body:
        return
    if sigma:
        body.append(["noise floor", "sigma sqrt(k)", "-"]
                    + [f"{math.degrees(sigma * math.sqrt(h)):.1f}" for h in HORIZONS] + ["-"])
    write_csv(out / "tables" / "yaw_limit_horizon_errors.csv", flat)
    doc.add(Heading("Where the yaw is lost: the learned model over the horizon", 3))
    doc.add(Table(["run", "flights scored", "robots"]
                  + [f"psi error, k = {h} (deg)" for h in HORIZONS]
                  + [f"psi, theta, phi at k = {HORIZONS[-1]}: model / persistence (deg)"],
                  body,
                  caption="Each run's last learned model rolled out open loop k control "
                          "steps with the flown forces, its own predictions fed back; RMSE "
                          "over every start of every flight, pooled over robots. Persistence "
                          "predicts x_(s+k) = x_s. The noise floor is the RMSE of the state "
                          "noise itself over k steps (it is added to every state every "
                          "step, so no model can predict it). Its oracle's flights are the "
                          "loops the planner is trying to fly: a yaw error over the horizon "
                          "larger than the yaw the loop makes in that time (the limit times "
                          "k dt) cannot rank the candidates."))


def yaw_limit_section(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    rows = _rows(res)
    doc.add(Paragraph(
        "The highest yaw rate the robot sustains from rest over 10 s with |theta|, |phi| <= L, "
        "its thrusters in the planner's force range and zero-order hold at the control rate: "
        "periodic force patterns optimised on the simulator's own physics (SLSQP with exact "
        "gradients of a torch rollout, multiple shooting, several periods and starts), then "
        "flown in BatchSimulator; every number is that flight's |psi_end - psi_0| / T. "
        "`free`: collective thrust free (the robot climbs, dz); `hover`: the mean thrust over "
        "every period held at m g. Method and theory: `docs/yaw_limit.md` of the project."))
    _limit_table(doc, rows, out)
    notes = [f"L = {r['window_deg']:g} ({r['preset']}, {r['collective']}, {r['enforce']}): "
             + "; ".join(r["notes"]) for r in rows if r.get("notes")]
    if notes:
        doc.add(Paragraph("Optimiser notes: " + " | ".join(notes)))
    doc.add(Figure(_plot_limits(rows, out / "figures" / "yaw_limit.png"),
                   "Verified limit against the window (points) and the small-angle law (4) "
                   "(dashed), log-log: the limit grows as L^1.5."))
    if any(r.get("loop") for r in rows):
        doc.add(Figure(_plot_loops(rows, out / "figures" / "yaw_limit_loops.png"),
                       "One period of each optimal loop in the (theta, phi) plane, at every "
                       "1 ms substep; dotted squares: the windows. Yaw per period is the "
                       "loop's (sec-weighted) enclosed area."))
    _by_window(doc, rows, res, out)
    _horizon_table(doc, res, out)
    _fractions(doc, rows, res, out)


SECTION = Section("The yaw limit: how fast this robot can yaw", yaw_limit_section,
                  with_prefix(PREFIX))
"""The report's yaw-limit section (:mod:`ionocraft.report.sections`)."""

__all__ = ["SECTION", "limit_at", "reward_window_deg", "yaw_limit_section"]
