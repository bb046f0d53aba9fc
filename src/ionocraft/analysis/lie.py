"""Lie brackets, iterated brackets and the accessibility (Lie algebra rank) condition.

General tools work on any control-affine system given symbolically,

    dx/dt = f_0(x) + sum_k g_k(x) v_k,          x in R^n,

with vector fields as (n, 1) ``sympy.Matrix`` objects over a tuple of state symbols.

Convention. The Lie bracket is

    [f, g](x) = (dg/dx) f(x) - (df/dx) g(x),

the convention of Khalil (2002) and of the paper's Appendix, for which the four-step sequence
v = [1, 0], [0, 1], [-1, 0], [0, -1] (each held eps, paper eq. lie-control) gives
``x(4 eps) = x_0 + eps^2 [f, g](x_0) + O(eps^3)``. The paper's eq. (lie) prints the opposite sign,
``df/dx g - dg/dx f``; its displayed result ``[f, g] = -(...) `` and the hover value
[1, 0, 0] agree with the Appendix convention used here (see :func:`paper_expressions`).

Ionocraft specifics (paper Sec. "Analytical Control: Lie Bracket"): the attitude
x = [psi, theta, phi] with body rates as inputs,

    [psi', theta', phi']^T = f(x) omega_x + g(x) omega_y + h(x) omega_z,

where f, g, h are the columns of W^-1. :func:`euler_rate_fields` reads them off the
simulator's own dynamics (:mod:`ionocraft.analysis.symbolic`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
import sympy as sp

Field: TypeAlias = sp.Matrix


def jacobian(vector_field: Field, x: Sequence[sp.Symbol]) -> sp.Matrix:
    """d field / dx, shape (n, n)."""
    return sp.Matrix(vector_field).jacobian(sp.Matrix(x))


def lie_bracket(f: Field, g: Field, x: Sequence[sp.Symbol]) -> sp.Matrix:
    """[f, g] = (dg/dx) f - (df/dx) g, shape (n, 1) (Khalil / paper Appendix convention)."""
    f = sp.Matrix(f)
    g = sp.Matrix(g)
    return jacobian(g, x) * f - jacobian(f, x) * g


def iterated_bracket(fields: Sequence[Field], x: Sequence[sp.Symbol]) -> sp.Matrix:
    """Left-normed iterated bracket [X_1, [X_2, [ ... [X_{k-1}, X_k] ... ]]].

    ``iterated_bracket([f, g], x)`` is [f, g]; ``iterated_bracket([f, f, g], x)`` is
    [f, [f, g]] (ad_f^2 g). One field returns it unchanged.
    """
    if not fields:
        raise ValueError("need at least one vector field")
    out = sp.Matrix(fields[-1])
    for vf in reversed(fields[:-1]):
        out = lie_bracket(vf, out, x)
    return out


def _evaluate(vector_field: Field, subs: Mapping[Any, Any]) -> sp.Matrix:
    return sp.Matrix(vector_field).subs(subs)


def _rank(columns: list[sp.Matrix], tol: float) -> int:
    if not columns:
        return 0
    m = sp.Matrix.hstack(*columns)
    if all(entry.is_Rational for entry in m):
        return int(m.rank())
    a = np.array(m.evalf(), dtype=float)
    s = np.linalg.svd(a, compute_uv=False)
    return int((s > tol * max(s.max(), 1.0)).sum()) if s.size else 0


_DPS = 50
"""Working precision (decimal digits) of the zero test."""


def _probe_points(x: Sequence[sp.Symbol], n_points: int, seed: int,
                  scale: float) -> list[list[sp.Float]]:
    rng = np.random.default_rng(seed)
    return [[sp.Float(v, _DPS) for v in rng.uniform(-scale, scale, size=len(x))]
            for _ in range(n_points)]


class _ZeroTest:
    """Is a vector field identically zero?

    Structurally zero entries are zero. Otherwise the field is evaluated in 50-digit
    arithmetic (mpmath) at a few random points near the origin: a non-zero analytic field
    vanishes only on a measure-zero set, so "zero at every probe, to within 1e-25 of the
    generators' own magnitude" is exact with probability one. This avoids ``simplify`` on
    large trigonometric expressions.
    """

    def __init__(self, x: Sequence[sp.Symbol], params: Mapping[Any, Any],
                 generators: Sequence[sp.Matrix], seed: int, probe_scale: float) -> None:
        self.x = list(x)
        self.params = dict(params)
        self.probes = _probe_points(x, 3, seed, probe_scale)
        mags = [self._values(g) for g in generators]
        self.scale = 1.0 + max((float(abs(v)) for vals in mags for v in vals), default=0.0)

    def _values(self, vf: sp.Matrix) -> list[Any]:
        import mpmath

        expr = sp.Matrix(vf).subs(self.params)
        extra = expr.free_symbols - set(self.x)
        if extra:
            raise ValueError(f"vector field has free symbols {sorted(map(str, extra))} that are "
                             "neither states nor in params; pass their values in params")
        fn = sp.lambdify(self.x, list(expr), "mpmath")
        vals: list[Any] = []
        with mpmath.workdps(_DPS):
            for pt in self.probes:
                vals.extend(fn(*pt))
        return vals

    def __call__(self, vf: sp.Matrix) -> bool:
        if all(entry == 0 for entry in vf):
            return True
        tol = 10.0 ** (-_DPS // 2) * self.scale
        return all(abs(v) < tol for v in self._values(vf))


@dataclass
class BracketTerm:
    """One iterated bracket: its ``label`` (e.g. ``"[f,[f,g]]"``), depth, field and value."""

    label: str
    depth: int
    field: sp.Matrix
    value: sp.Matrix


@dataclass
class AccessibilityResult:
    """Lie algebra rank condition at one point.

    Attributes:
        rank: dim span{brackets up to ``depth``} at the point; ``n``: state dimension.
        satisfied: ``rank == n`` (the system is locally accessible there).
        basis: labels of brackets that, in order, raised the rank (a spanning set).
        depth: bracket depth searched; ``missing``: coordinate directions (by name) that the
            span does not contain (empty when satisfied).
        terms: every non-zero bracket generated, with its value at the point.
    """

    rank: int
    n: int
    depth: int
    basis: list[str]
    missing: list[str]
    terms: list[BracketTerm] = field(repr=False, default_factory=list)

    @property
    def satisfied(self) -> bool:
        return self.rank == self.n


def lie_algebra_brackets(generators: Mapping[str, Field], x: Sequence[sp.Symbol],
                         depth: int, *, params: Mapping[Any, Any] | None = None,
                         probe_scale: float = 0.3, seed: int = 0) -> list[tuple[str, int,
                                                                              sp.Matrix]]:
    """All non-zero left-normed brackets of the generators up to ``depth``.

    Level 1 is the generators; level k+1 is {[X, Y] : X a generator, Y in level k, Y != X}
    (at level 2 only one of [X, Y], [Y, X]).
    Left-normed brackets of the generators span the Lie algebra they generate, so this
    enumerates a spanning set of the accessibility distribution truncated at ``depth``.
    Identically zero brackets are dropped (they contribute nothing at any deeper level).
    ``params`` substitutes numbers for parameter symbols in the zero test only.
    """
    if depth < 1:
        raise ValueError("depth must be >= 1")
    gens = {name: sp.Matrix(vf) for name, vf in generators.items()}
    order = {name: k for k, name in enumerate(gens)}
    is_zero = _ZeroTest(x, params or {}, list(gens.values()), seed, probe_scale)
    out: list[tuple[str, int, sp.Matrix]] = []
    level: list[tuple[str, sp.Matrix]] = []
    for name, vf in gens.items():
        if not is_zero(vf):
            level.append((name, vf))
            out.append((name, 1, vf))
    for d in range(2, depth + 1):
        nxt: list[tuple[str, sp.Matrix]] = []
        for gname, gvf in gens.items():
            for lname, lvf in level:
                if lname == gname:
                    continue
                if d == 2 and order[gname] > order[lname]:
                    continue  # [Y, X] = -[X, Y]: same span
                br = lie_bracket(gvf, lvf, x)
                if is_zero(br):
                    continue
                label = f"[{gname},{lname}]"
                nxt.append((label, br))
                out.append((label, d, br))
        level = nxt
        if not level:
            break
    return out


def accessibility(generators: Mapping[str, Field], x: Sequence[sp.Symbol],
                  point: Mapping[sp.Symbol, Any], depth: int = 3, *,
                  params: Mapping[Any, Any] | None = None, tol: float = 1e-9,
                  names: Sequence[str] | None = None) -> AccessibilityResult:
    """Lie algebra rank condition for dx/dt = f_0 + sum g_k v_k at ``point``.

    Args:
        generators: named vector fields {f_0 (drift, optional), g_1, ..., g_m}; the
            accessibility algebra is the Lie algebra they generate.
        x: state symbols; point: {symbol: value} (all states).
        depth: longest bracket considered (level 1 = the fields themselves).
        params: {parameter symbol: value} substituted before evaluating at ``point``.
        tol: relative singular-value tolerance, used only when values are not exact rationals
            (exact values get an exact rank).
        names: state names for ``missing`` (default: the symbols' names).

    Returns:
        :class:`AccessibilityResult`. Ranks are computed incrementally, so ``basis`` lists
        the brackets that raised the rank, in the order generated.
    """
    params = dict(params or {})
    subs = {**params, **dict(point)}
    names = list(names) if names is not None else [str(s) for s in x]
    n = len(x)
    terms: list[BracketTerm] = []
    basis_cols: list[sp.Matrix] = []
    basis: list[str] = []
    rank = 0
    for label, d, vf in lie_algebra_brackets(generators, x, depth, params=params):
        value = _evaluate(vf, subs)
        terms.append(BracketTerm(label, d, vf, value))
        if rank < n:
            r = _rank([*basis_cols, value], tol)
            if r > rank:
                rank = r
                basis_cols.append(value)
                basis.append(label)
    missing: list[str] = []
    if rank < n and basis_cols:
        span = sp.Matrix.hstack(*basis_cols)
        for i, name in enumerate(names):
            e = sp.zeros(n, 1)
            e[i] = 1
            if _rank([span, e], tol) > rank:
                missing.append(name)
    elif not basis_cols:
        missing = names
    return AccessibilityResult(rank, n, depth, basis, missing, terms)


# ----------------------------------------------------------------------------- ionocraft
ATTITUDE_NAMES = ("psi", "theta", "phi")
"""Reduced state of the paper's bracket analysis: yaw, pitch, roll (rad)."""


def attitude_symbols() -> tuple[sp.Symbol, sp.Symbol, sp.Symbol]:
    """(psi, theta, phi), the same symbols as :func:`ionocraft.analysis.symbolic.state_symbols`."""
    from ionocraft.analysis.symbolic import state_symbols

    s = state_symbols()
    return s[3], s[4], s[5]


def euler_rate_fields() -> dict[str, sp.Matrix]:
    """f, g, h of [psi', theta', phi'] = f omega_x + g omega_y + h omega_z, from the simulator.

    The Euler-rate rows (3, 4, 5) of :func:`ionocraft.dynamics.rhs_into`, evaluated on SymPy
    symbols, are linear in the body rates; f, g, h are their coefficients (the columns of
    W^-1):

        f = [0, 0, 1],
        g = [sin(phi)/cos(theta), cos(phi), sin(phi) tan(theta)],
        h = [cos(phi)/cos(theta), -sin(phi), cos(phi) tan(theta)].
    """
    from ionocraft.analysis.symbolic import symbolic_model

    model = symbolic_model()
    rates = model.rhs[3:6, 0]
    wx, wy, wz = model.x[9], model.x[10], model.x[11]
    out = {}
    for name, w in (("f", wx), ("g", wy), ("h", wz)):
        out[name] = sp.simplify(rates.diff(w))
    # linear in omega: nothing left over
    rest = rates - out["f"] * wx - out["g"] * wy - out["h"] * wz
    assert sp.simplify(rest) == sp.zeros(3, 1)
    return out


def paper_expressions() -> dict[str, sp.Matrix]:
    """The paper's printed expressions (Sec. "Analytical Control: Lie Bracket"), verbatim.

    Keys: ``f``, ``g``, ``h`` (vector fields), ``dg_dx`` (Jacobian of g), ``bracket_fg``
    (the displayed result ``[f, g] = -[-cos(phi)/cos(theta), sin(phi), -cos(phi)tan(theta)]``)
    and ``bracket_fg_hover`` ([1, 0, 0]). Two misprints are kept as printed and reported by
    :func:`bracket_report`: ``h``'s third entry (``cos(phi)``, W^-1 gives
    ``cos(phi) tan(theta)``) and ``dg_dx[2, 1]`` (``sin(phi) cos^2(theta)``, the derivative is
    ``sin(phi) / cos^2(theta)``).
    """
    _, th, ph = attitude_symbols()
    s, c, t = sp.sin, sp.cos, sp.tan
    return {
        "f": sp.Matrix([0, 0, 1]),
        "g": sp.Matrix([s(ph) / c(th), c(ph), s(ph) * t(th)]),
        "h": sp.Matrix([c(ph) / c(th), -s(ph), c(ph)]),
        "dg_dx": sp.Matrix([
            [0, 2 * s(ph) * s(th) / (c(2 * th) + 1), c(ph) / c(th)],
            [0, 0, -s(ph)],
            [0, s(ph) * c(th) ** 2, c(ph) * t(th)],
        ]),
        "bracket_fg": -sp.Matrix([-c(ph) / c(th), s(ph), -c(ph) * t(th)]),
        "bracket_fg_hover": sp.Matrix([1, 0, 0]),
    }


def _equal(a: sp.Matrix, b: sp.Matrix) -> bool:
    return sp.simplify(sp.Matrix(a) - sp.Matrix(b)) == sp.zeros(*sp.Matrix(a).shape)


def bracket_report() -> dict[str, Any]:
    """The paper's bracket derivation, redone from the simulator's Euler rates and checked.

    Returns plain data: the fields and bracket as strings, the bracket at hover, which printed
    expressions agree (``sympy.simplify`` of the difference is zero) and the misprints found.
    """
    psi, th, ph = attitude_symbols()
    x = (psi, th, ph)
    fields = euler_rate_fields()
    paper = paper_expressions()
    f, g, h = fields["f"], fields["g"], fields["h"]
    dg = sp.simplify(jacobian(g, x))
    br = sp.simplify(lie_bracket(f, g, x))
    br_gf = sp.simplify(lie_bracket(g, f, x))
    br_paper_eq = sp.simplify(jacobian(f, x) * g - dg * f)  # eq. (lie) as printed
    hover = {th: 0, ph: 0, psi: 0}
    br_hover = br.subs(hover)
    checks = {
        "f_matches_paper": _equal(f, paper["f"]),
        "g_matches_paper": _equal(g, paper["g"]),
        "h_matches_paper": _equal(h, paper["h"]),
        "df_dx_is_zero": jacobian(f, x) == sp.zeros(3, 3),
        "dg_dx_matches_paper": _equal(dg, paper["dg_dx"]),
        "bracket_fg_matches_paper": _equal(br, paper["bracket_fg"]),
        "bracket_fg_hover_matches_paper": _equal(br_hover, paper["bracket_fg_hover"]),
        "paper_eq_lie_sign_matches_paper_result": _equal(br_paper_eq, paper["bracket_fg"]),
    }
    misprints = []
    if not checks["h_matches_paper"]:
        misprints.append(
            "h(x)[2]: the paper prints cos(phi); W^-1 (and the simulator) give "
            f"{sp.sstr(h[2])}. Only h's third entry is affected; h plays no part in [f, g]."
        )
    if not checks["dg_dx_matches_paper"]:
        misprints.append(
            "dg/dx[2, 1] (d(sin(phi) tan(theta))/d theta): the paper prints "
            f"sin(phi)*cos(theta)**2; it is {sp.sstr(sp.simplify(dg[2, 1]))}. The bracket "
            "uses only the third column (f = e_phi), so [f, g] is unaffected."
        )
    if not checks["paper_eq_lie_sign_matches_paper_result"]:
        misprints.append(
            "eq. (lie) prints [f, g] = df/dx g - dg/dx f; the paper's displayed result and "
            "its hover value [1, 0, 0] follow the Appendix convention dg/dx f - df/dx g "
            "(used here). With eq. (lie)'s sign the hover value would be [-1, 0, 0]."
        )
    return {
        "state": list(ATTITUDE_NAMES),
        "inputs": ["omega_x", "omega_y", "omega_z"],
        "convention": "[f,g] = (dg/dx) f - (df/dx) g",
        "f": [sp.sstr(e) for e in f],
        "g": [sp.sstr(e) for e in g],
        "h": [sp.sstr(e) for e in h],
        "dg_dx": [[sp.sstr(e) for e in dg.row(i)] for i in range(3)],
        "bracket_fg_symbolic": [sp.sstr(e) for e in br],
        "bracket_fg_at_hover": [float(e) for e in br_hover],
        "bracket_gf_symbolic": [sp.sstr(e) for e in br_gf],
        "checks": checks,
        "misprints": misprints,
    }


def attitude_accessibility(depth: int = 2) -> AccessibilityResult:
    """Lie algebra rank of the paper's reduced system x' = f omega_x + g omega_y at hover.

    The paper's assumptions (I_xx = I_yy, start at rest, tau_z = 0) give omega_z = 0 for all
    time, so only f and g are inputs. span{f, g, [f, g]} at hover = span{e_phi, e_theta,
    e_psi}: rank 3, yaw is reachable through the bracket although no input drives it.
    """
    fields = euler_rate_fields()
    x = attitude_symbols()
    point = dict.fromkeys(x, 0)
    return accessibility({"f": fields["f"], "g": fields["g"]}, x, point, depth,
                         names=ATTITUDE_NAMES)
