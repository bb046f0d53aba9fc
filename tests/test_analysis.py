"""Nonholonomic analysis: bracket identities, the paper's bracket, accessibility, ranks."""

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest
import sympy as sp

from ionocraft.analysis import controllability as ctl
from ionocraft.analysis import lie
from ionocraft.analysis.symbolic import symbolic_model
from ionocraft.dynamics import state_derivative
from ionocraft.params import PAPER, PHYSICAL, TABLE_I

PRESETS = [PAPER, PHYSICAL]


# ------------------------------------------------------------------ general bracket algebra
def _fields_r3():
    x = sp.symbols("x1 x2 x3", real=True)
    x1, x2, x3 = x
    f = sp.Matrix([sp.sin(x2), x1 * x3, sp.Integer(1)])
    g = sp.Matrix([x3 ** 2, sp.cos(x1), x1 * x2])
    h = sp.Matrix([sp.exp(x2), x3, x1])
    return x, f, g, h


def test_bracket_antisymmetric_and_jacobi():
    x, f, g, h = _fields_r3()
    z = sp.zeros(3, 1)
    assert sp.simplify(lie.lie_bracket(f, g, x) + lie.lie_bracket(g, f, x)) == z
    jac = (lie.lie_bracket(f, lie.lie_bracket(g, h, x), x)
           + lie.lie_bracket(g, lie.lie_bracket(h, f, x), x)
           + lie.lie_bracket(h, lie.lie_bracket(f, g, x), x))
    assert sp.simplify(jac) == z


def test_bracket_convention_and_iterated():
    x, f, g, _ = _fields_r3()
    expected = g.jacobian(sp.Matrix(x)) * f - f.jacobian(sp.Matrix(x)) * g
    assert sp.simplify(lie.lie_bracket(f, g, x) - expected) == sp.zeros(3, 1)
    ffg = lie.iterated_bracket([f, f, g], x)
    assert sp.simplify(ffg - lie.lie_bracket(f, lie.lie_bracket(f, g, x), x)) == sp.zeros(3, 1)
    assert lie.iterated_bracket([g], x) == g


def test_accessibility_unicycle_and_linear_systems():
    # unicycle: x' = cos(th) v1, y' = sin(th) v1, th' = v2: rank 3 through [g1, g2]
    px, py, th = sp.symbols("px py th", real=True)
    x = (px, py, th)
    g1 = sp.Matrix([sp.cos(th), sp.sin(th), 0])
    g2 = sp.Matrix([0, 0, 1])
    r = lie.accessibility({"g1": g1, "g2": g2}, x, dict.fromkeys(x, 0), depth=2)
    assert (r.rank, r.satisfied, r.basis) == (3, True, ["g1", "g2", "[g1,g2]"])
    # double integrator with drift: rank 2 via [f0, g]
    q, v = sp.symbols("q v", real=True)
    r = lie.accessibility({"f0": sp.Matrix([v, 0]), "g": sp.Matrix([0, 1])}, (q, v),
                          {q: 0, v: 0}, depth=3)
    assert r.rank == 2 and r.satisfied
    # an unreachable coordinate: q' = 0, v' = u
    r = lie.accessibility({"g": sp.Matrix([0, 1])}, (q, v), {q: 0, v: 0}, depth=4)
    assert r.rank == 1 and r.missing == ["q"]


def test_bracket_of_flows_is_eps_squared_bracket():
    """x(4 eps) = x0 + eps^2 [f, g](x0) + O(eps^3), integrated through the simulator's rhs.

    Body rates are imposed as inputs: with zero forces and one non-zero rate component,
    omega x (I omega) = 0, so the simulator keeps that rate constant over each segment.
    """
    errors = []
    for eps in (0.04, 0.02, 0.01):
        x = np.zeros(12)
        n_sub = 200
        h = eps / n_sub
        for w in ([1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]):
            x[9:12] = w
            for _ in range(n_sub):  # RK4 on the simulator's state derivative
                k1 = state_derivative(x, np.zeros(4), PAPER)
                k2 = state_derivative(x + h / 2 * k1, np.zeros(4), PAPER)
                k3 = state_derivative(x + h / 2 * k2, np.zeros(4), PAPER)
                k4 = state_derivative(x + h * k3, np.zeros(4), PAPER)
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                x[9:12] = w
        disp = x[3:6] / eps ** 2  # (psi, theta, phi) displacement / eps^2
        errors.append(np.abs(disp - [1.0, 0.0, 0.0]).max())
    assert errors[-1] < 0.02
    # the error is O(eps): halving eps roughly halves it
    assert errors[1] / errors[0] < 0.6 and errors[2] / errors[1] < 0.6


# ------------------------------------------------------------------ the paper's bracket
def test_euler_rate_fields_from_simulator():
    fields = lie.euler_rate_fields()
    paper = lie.paper_expressions()
    _, th, ph = lie.attitude_symbols()
    assert sp.simplify(fields["f"] - paper["f"]) == sp.zeros(3, 1)
    assert sp.simplify(fields["g"] - paper["g"]) == sp.zeros(3, 1)
    # h: the columns of W^-1; the paper's third entry cos(phi) is a misprint of cos*tan
    w_inv_h = sp.Matrix([sp.cos(ph) / sp.cos(th), -sp.sin(ph), sp.cos(ph) * sp.tan(th)])
    assert sp.simplify(fields["h"] - w_inv_h) == sp.zeros(3, 1)
    assert sp.simplify(fields["h"][:2, 0] - paper["h"][:2, 0]) == sp.zeros(2, 1)


def test_bracket_fg_equals_paper_expression():
    fields = lie.euler_rate_fields()
    paper = lie.paper_expressions()
    x = lie.attitude_symbols()
    f, g = fields["f"], fields["g"]
    assert f.jacobian(sp.Matrix(x)) == sp.zeros(3, 3)  # df/dx = 0
    # [f, g] = -(dg/dx) f (df/dx = 0): the third column of dg/dx, negated per eq. (lie) ...
    dg = g.jacobian(sp.Matrix(x))
    assert sp.simplify(dg[:, 2] - paper["dg_dx"][:, 2]) == sp.zeros(3, 1)
    br = lie.lie_bracket(f, g, x)
    assert sp.simplify(br - paper["bracket_fg"]) == sp.zeros(3, 1)
    assert br.subs(dict.fromkeys(x, 0)) == sp.Matrix([1, 0, 0])
    assert sp.simplify(lie.lie_bracket(g, f, x) + br) == sp.zeros(3, 1)


def test_bracket_report_flags_misprints_only_where_wrong():
    rep = lie.bracket_report()
    c = rep["checks"]
    assert c["bracket_fg_matches_paper"] and c["bracket_fg_hover_matches_paper"]
    assert c["f_matches_paper"] and c["g_matches_paper"] and c["df_dx_is_zero"]
    assert not c["h_matches_paper"] and not c["dg_dx_matches_paper"]
    assert rep["bracket_fg_at_hover"] == [1.0, 0.0, 0.0]
    assert len(rep["misprints"]) == 3


def test_attitude_accessibility_full_rank_at_hover():
    r = lie.attitude_accessibility()
    assert (r.rank, r.n, r.basis) == (3, 3, ["f", "g", "[f,g]"])


# ------------------------------------------------------------------ linearisation and rank
def test_symbolic_model_is_the_simulator(rng):
    model = symbolic_model(PAPER)
    fn = sp.lambdify([*model.x, *model.u], list(model.rhs), "numpy")
    x = rng.uniform(-0.5, 0.5, size=(5, 12))
    u = rng.uniform(0, 0.7e-3, size=(5, 4))
    got = np.array([fn(*xi, *ui) for xi, ui in zip(x, u, strict=True)], dtype=float)
    np.testing.assert_allclose(got, state_derivative(x, u, PAPER), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_linearisation_matches_finite_differences_and_structure(params):
    a, b = ctl.linearize(params)
    a_fd, b_fd = ctl.linearize(params, method="finite_difference")
    np.testing.assert_allclose(a_fd, a, atol=1e-8)
    np.testing.assert_allclose(b_fd, b, rtol=1e-8, atol=1e-8 * np.abs(b).max())
    g, m, arm = params.gravity_m_s2, params.mass_kg, params.torque_arm_m
    ixx, iyy = params.inertia[0, 0], params.inertia[1, 1]
    assert a[6, 4] == pytest.approx(g) and a[7, 5] == pytest.approx(-g)
    assert a[3, 11] == 1 and a[4, 10] == 1 and a[5, 9] == 1
    np.testing.assert_allclose(b[8], 1 / m)
    np.testing.assert_allclose(b[9], arm / ixx * np.array([-1, 1, 1, -1]))
    np.testing.assert_allclose(b[10], arm / iyy * np.array([-1, -1, 1, 1]))
    assert not a[11].any() and not b[11].any()  # omega_z' = 0 near hover


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_controllability_rank_and_uncontrollable_yaw(params):
    """Kalman rank n - 2 (psi, omega_z); Hautus rank n - 1: the paper's one yaw mode."""
    r = ctl.hover_controllability(params)
    assert r.n_states == 12
    assert r.rank == 10 and r.rank_exact == 10
    assert r.uncontrollable_states == ["psi", "omega_z"]
    assert r.left_null_basis == [{"psi": 1.0}, {"omega_z": 1.0}]
    assert len(r.hautus) == 1  # A is nilpotent: the only eigenvalue is 0
    h = r.hautus[0]
    assert h["eigenvalue"] == 0 and h["rank"] == 11  # = n - 1, the paper's number
    assert h["uncontrollable_left_eigenvectors"] == [{"omega_z": 1.0}]
    # the tolerance sits in a gap of >10 decades
    s = np.array(r.singular_values)
    assert s[r.rank - 1] > 1e-3 * s[0] and s[r.rank] < 1e-14 * s[0]


def test_full_model_accessibility_symmetric_and_asymmetric():
    sym = ctl.full_model_accessibility(PAPER)
    assert sym.rank == 11 and sym.missing == ["omega_z"]
    asym = ctl.full_model_accessibility(PAPER,
                                        inertia=TABLE_I["imu_5mm_x_error"].inertia_kg_m2)
    assert asym.rank == 12 and asym.satisfied


def test_analyze_cli_json():
    from ionocraft.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["analyze", "--json", "--skip-full"]) == 0
    out = json.loads(buf.getvalue())
    assert out["n_states"] == 12
    assert out["linear_controllability_rank"] == 10
    assert out["hautus_rank_at_uncontrollable_eigenvalue"] == 11
    assert out["uncontrollable_direction"] == ["psi", "omega_z"]
    assert out["bracket_fg_at_hover"] == [1.0, 0.0, 0.0]
    assert out["bracket_fg_symbolic"] == ["cos(phi)/cos(theta)", "-sin(phi)",
                                          "cos(phi)*tan(theta)"]
    assert out["accessibility_rank_at_hover"] == 3


def test_analyze_cli_prints_the_paper_checks_as_a_table(capsys):
    """One row per printed expression of the paper, yes or NO, not a key=value line."""
    from ionocraft.cli import main

    assert main(["analyze", "--skip-full"]) == 0
    out = capsys.readouterr().out
    assert "matches the paper" in out and "=yes" not in out
    rows = {line.split("\u2502")[1].strip(): line.split("\u2502")[2].strip()
            for line in out.splitlines() if line.count("\u2502") == 3}
    assert rows["bracket fg"] == "yes" and rows["f"] == "yes"
    assert rows["h"].startswith("NO")  # the paper's misprint in h(x)[2]


def test_attitude_phase_reads_quarter_period_and_in_phase_motion():
    from ionocraft.analysis.oscillation import attitude_phase

    t = np.arange(1000) * 0.01
    w = 2 * np.pi * 2.0
    loop = attitude_phase(0.1 * np.sin(w * t), 0.1 * np.cos(w * t))
    assert abs(loop["frequency_hz"] - 2.0) < 0.1 and abs(abs(loop["phase_deg"]) - 90) < 2
    assert loop["coherence"] > 0.99
    assert loop["phase_deg"] > 0  # phi leads theta: the direction of positive yaw
    assert loop["loop_area_rad2"] == pytest.approx(0.5 * 0.01 * w, rel=0.02)  # a^2 w / 2
    # psi' ~ phi theta' (omega_z = 0): the loop area is the yaw rate the loop makes
    th, ph = 0.1 * np.sin(w * t), 0.1 * np.cos(w * t)
    assert np.mean(ph * np.gradient(th, 0.01)) == pytest.approx(loop["loop_area_rad2"],
                                                                rel=0.02)
    rng = np.random.default_rng(0)  # unrelated random walks: low coherence, also when short
    for n in (120, 400, 1000):
        walk = rng.normal(size=(2, n)).cumsum(axis=1) * 0.01
        assert attitude_phase(walk[0], walk[1])["coherence"] < 0.8
    line = attitude_phase(0.1 * np.sin(w * t), 0.05 * np.sin(w * t))
    assert abs(line["phase_deg"]) < 2 and abs(line["loop_area_rad2"]) < 1e-4
    with pytest.raises(ValueError, match="finite"):
        attitude_phase([0.0, np.nan] * 10, [0.0] * 20)
    with pytest.raises(ValueError, match="equal length"):
        attitude_phase([0.0] * 20, [0.0] * 19)
