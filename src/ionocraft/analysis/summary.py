"""All of the nonholonomic analysis as plain data (what ``ionocraft analyze --json`` prints)."""

from __future__ import annotations

from typing import Any


def analyze(preset: str = "paper", depth: int = 4, full: bool = True) -> dict[str, Any]:
    """All results as plain data (what ``--json`` prints)."""
    import numpy as np

    from ionocraft.analysis.controllability import (
        full_model_accessibility,
        hover_controllability,
        linearize,
    )
    from ionocraft.analysis.lie import attitude_accessibility, bracket_report
    from ionocraft.params import TABLE_I, get_preset

    params = get_preset(preset)
    br = bracket_report()
    acc = attitude_accessibility()
    ctrl = hover_controllability(params)
    a_sym, b_sym = linearize(params)
    a_fd, b_fd = linearize(params, method="finite_difference")
    hautus = ctrl.hautus
    pbh_rank = min((h["rank"] for h in hautus), default=ctrl.n_states)
    out: dict[str, Any] = {
        "preset": params.name,
        "n_states": ctrl.n_states,
        "n_inputs": ctrl.n_inputs,
        "linear_controllability_rank": ctrl.rank,
        "linear_controllability_rank_exact": ctrl.rank_exact,
        "uncontrollable_direction": ctrl.uncontrollable_states,
        "uncontrollable_functionals": ctrl.left_null_basis,
        "hautus_rank_at_uncontrollable_eigenvalue": pbh_rank,
        "hautus": hautus,
        "ctrb_singular_values_equilibrated": ctrl.singular_values,
        "ctrb_rank_tolerance": ctrl.tol,
        "linearization_fd_vs_symbolic_max_abs_diff": {
            "A": float(np.abs(a_sym - a_fd).max()),
            "B_relative": float(np.abs(b_sym - b_fd).max() / np.abs(b_sym).max()),
        },
        "paper_claim": (
            "rank n - 1 with the yaw mode uncontrollable: holds for the Hautus test "
            f"(rank [A - 0 I, B] = {pbh_rank}, one uncontrollable eigenvalue 0 with left "
            "eigenvector omega_z, psi on its Jordan chain); the Kalman matrix W_c has rank "
            f"{ctrl.rank} = n - {ctrl.deficit} because that mode is the double integrator "
            "psi'' = 0, so both psi and omega_z are beyond the inputs' reach"
        ),
        "bracket_fg_symbolic": br["bracket_fg_symbolic"],
        "bracket_fg_at_hover": br["bracket_fg_at_hover"],
        "bracket_gf_symbolic": br["bracket_gf_symbolic"],
        "bracket_convention": br["convention"],
        "vector_fields": {"state": br["state"], "f": br["f"], "g": br["g"], "h": br["h"]},
        "dg_dx": br["dg_dx"],
        "paper_checks": br["checks"],
        "paper_misprints": br["misprints"],
        "accessibility_rank_at_hover": acc.rank,
        "accessibility_n": acc.n,
        "accessibility_basis": acc.basis,
        "accessibility_system": "[psi, theta, phi]' = f(x) omega_x + g(x) omega_y",
    }
    if full:
        sym = full_model_accessibility(params, depth)
        asym_set = TABLE_I["imu_5mm_x_error"]
        asym = full_model_accessibility(params, depth, inertia=asym_set.inertia_kg_m2)
        out["full_model_accessibility"] = {
            "depth": depth,
            "symmetric": {"inertia": "preset (I_xx = I_yy)", "rank": sym.rank, "n": sym.n,
                          "basis": sym.basis, "missing": sym.missing},
            "imu_5mm_x_error": {"inertia": "Table I, IMU 5 mm x-error (I_xx != I_yy)",
                                "rank": asym.rank, "n": asym.n, "basis": asym.basis,
                                "missing": asym.missing},
        }
    return out
