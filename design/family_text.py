"""Plant families written as text: an expression in ``s`` over interval parameters, or measured
responses in columns.

A family table (the parsed TOML of a family file)::

    name = "my-plant"
    plant = "k*(s + a)/(s*(s^2 + 2*z*wn*s + wn^2))"
    delay_s = "tau"            # optional dead time e^{-s tau}: a parameter or a number (s)
    nominal = { k = 10, a = 2, z = 0.2, wn = 30, tau = 0 }
    allow_unstable = false     # optional: accept poles in Re s > 0
    allow_improper = false     # optional: accept deg num > deg den
    [params]
    k = [10, 40]               # an interval [lo, hi], or one number (a fixed value)
    a = [1, 2]

The expression is parsed without ``eval``: Python's :mod:`ast` reads it (``^`` is a power) and
only numbers, the names ``s`` and the declared parameters, ``+ - * / ^ **`` and parentheses are
accepted; everything else is an error naming the key. sympy then brings it to one fraction
(``together``/``fraction``) and gives the coefficients of the numerator and the denominator in
``s`` as expressions in the parameters (``Poly.all_coeffs``), evaluated for arrays of parameter
values. The result is a :class:`~workbench.design.family.ParametricFamily`, sampled like every
other (box corners, edges, interior points).

Measured responses (:func:`frf_family_from_columns`): an ``omega_rad_s`` column and, per
experiment ``E``, either ``mag_E`` (linear, the plant's unit) or ``mag_db_E``, with ``phase_deg_E``
or ``phase_rad_E``; or ``re_E`` and ``im_E``.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping

import numpy as np

from workbench.design.errors import SpecError
from workbench.design.family import FrfFamily, ParametricFamily, Params

#: The keys of a family table.
FAMILY_KEYS = ("name", "plant", "delay_s", "nominal", "params", "allow_unstable", "allow_improper", "frf_csv",
               "nominal_experiment")

_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow)


def parse_expression(text: object, names: tuple[str, ...], key: str):
    """A sympy expression of ``text`` in the symbols ``names`` (see the module docstring).

    Raises :class:`SpecError` naming ``key`` for anything but numbers, those names, ``+ - * / ^ **``
    and parentheses."""
    import sympy

    if not isinstance(text, str) or not text.strip():
        raise SpecError(key, text, "an expression (a string) in s and the parameters")
    symbols = {n: sympy.Symbol(n, real=True) for n in names}
    try:
        tree = ast.parse(text.replace("^", "**").strip(), mode="eval")
    except SyntaxError as exc:
        raise SpecError(key, text, f"a valid expression ({exc.msg} at column {exc.offset})") from None

    def build(node: ast.AST):
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.BinOp) and isinstance(node.op, _BINOPS):
            a, b = build(node.left), build(node.right)
            if isinstance(node.op, ast.Add):
                return a + b
            if isinstance(node.op, ast.Sub):
                return a - b
            if isinstance(node.op, ast.Mult):
                return a * b
            if isinstance(node.op, ast.Div):
                return a / b
            return a ** b
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = build(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) \
                and not isinstance(node.value, bool):
            if isinstance(node.value, int):
                return sympy.Integer(node.value)
            if not math.isfinite(node.value):
                raise SpecError(key, text, "finite numbers")
            return sympy.Float(node.value)
        if isinstance(node, ast.Name):
            if node.id not in symbols:
                raise SpecError(key, text, f"only s and the declared parameters ({', '.join(names[1:]) or 'none'}); "
                                           f"unknown name {node.id!r}")
            return symbols[node.id]
        what = type(node).__name__
        raise SpecError(key, text, f"numbers, s, the parameters, + - * / ^ and parentheses only (not {what})")

    return build(tree), symbols


def _coefficient_functions(coeffs, params: tuple[str, ...]) -> list[Callable[[Params], np.ndarray]]:
    import sympy

    def constant(value: float) -> Callable[[Params], np.ndarray]:
        return lambda p: np.full(len(next(iter(p.values()))), value)

    def function(f: Callable[..., object], free: list[str]) -> Callable[[Params], np.ndarray]:
        return lambda p: np.broadcast_to(np.asarray(f(*[p[n] for n in free]), dtype=float), (len(p[free[0]]),))

    out: list[Callable[[Params], np.ndarray]] = []
    for c in coeffs:
        free = sorted(str(v) for v in c.free_symbols)
        if not free:
            out.append(constant(float(c)))
        else:
            out.append(function(sympy.lambdify([sympy.Symbol(n, real=True) for n in free], c, modules="numpy"),
                                free))
    del params
    return out


def plant_polynomials(text: str, params: tuple[str, ...], key: str = "plant"):
    """Coefficient functions (num, den) of the plant expression ``text``, highest power of s first:
    each a list of ``f(params) -> array`` (one value per plant)."""
    import sympy

    expr, symbols = parse_expression(text, ("s", *params), key)
    s = symbols["s"]
    num, den = sympy.fraction(sympy.together(expr))
    try:
        pn = sympy.Poly(sympy.expand(num), s)
        pd = sympy.Poly(sympy.expand(den), s)
    except sympy.PolynomialError as exc:
        raise SpecError(key, text, f"a rational function of s ({exc})") from None
    if pd.is_zero:
        raise SpecError(key, text, "a plant with a non-zero denominator")
    if pn.is_zero:
        raise SpecError(key, text, "a plant that is not identically zero")
    return (_coefficient_functions(pn.all_coeffs(), params), _coefficient_functions(pd.all_coeffs(), params))


def _interval(key: str, value: object) -> tuple[float, float]:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value), float(value)
    if isinstance(value, list | tuple) and len(value) == 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        lo, hi = float(value[0]), float(value[1])
        if math.isfinite(lo) and math.isfinite(hi) and lo <= hi:
            return lo, hi
    raise SpecError(f"params.{key}", value, "an interval [lo, hi] with finite lo <= hi, or one number")


def _check_keys(d: Mapping, allowed: tuple[str, ...]) -> None:
    if not isinstance(d, Mapping):
        raise SpecError("family", d, "a table of keys")
    for key in d:
        if key not in allowed:
            raise SpecError(key, d[key], f"one of the keys {', '.join(allowed)}")


def _flag(d: Mapping, key: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        raise SpecError(key, v, "true or false")
    return v


def family_from_dict(d: Mapping, *, default_name: str = "family") -> ParametricFamily:
    """The :class:`ParametricFamily` of a family table with a ``plant`` (see the module docstring).

    Raises :class:`SpecError` naming the key for a bad table or expression, and
    :class:`~workbench.design.errors.DesignError` (its reason) for an unstable or improper plant
    at a corner or the nominal point, unless ``allow_unstable`` / ``allow_improper``."""
    _check_keys(d, FAMILY_KEYS)
    if "frf_csv" in d or "nominal_experiment" in d:
        raise SpecError("frf_csv", d.get("frf_csv"), "a measured family read by the pipelines (not with plant)")
    if "plant" not in d:
        raise SpecError("plant", None, "an expression in s (required)")
    name = d.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SpecError("name", name, "a non-empty string")
    raw = d.get("params")
    if not isinstance(raw, Mapping) or not raw:
        raise SpecError("params", raw, "a table of parameter intervals, e.g. [params] k = [1, 2]")
    ranges: dict[str, tuple[float, float]] = {}
    for key, value in raw.items():
        if not key.isidentifier() or key == "s" or key.startswith("_"):
            raise SpecError(f"params.{key}", value, "a parameter name (an identifier other than s)")
        ranges[key] = _interval(key, value)
    names = tuple(ranges)
    num_f, den_f = plant_polynomials(d["plant"], names, "plant")

    def build(p: Params) -> tuple[np.ndarray, np.ndarray]:
        return np.stack([f(p) for f in num_f], axis=1), np.stack([f(p) for f in den_f], axis=1)

    delay: Callable[[Params], np.ndarray] | None = None
    if "delay_s" in d:
        tau = d["delay_s"]
        if isinstance(tau, int | float) and not isinstance(tau, bool):
            if not (math.isfinite(tau) and tau >= 0):
                raise SpecError("delay_s", tau, "a delay >= 0 s, or an expression in the parameters")
            if float(tau) > 0:
                import sympy

                (delay,) = _coefficient_functions([sympy.Float(float(tau))], names)
        else:
            expr, _ = parse_expression(tau, names, "delay_s")
            (f_tau,) = _coefficient_functions([expr], names)
            delay = f_tau
    nominal = d.get("nominal")
    if nominal is not None:
        if not isinstance(nominal, Mapping) or set(nominal) != set(ranges) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in nominal.values()):
            raise SpecError("nominal", nominal, f"a number for each of the parameters {', '.join(names)}")
        for k, v in nominal.items():
            lo, hi = ranges[k]
            if not lo <= v <= hi:
                raise SpecError(f"nominal.{k}", v, f"a value inside params.{k} = [{lo:g}, {hi:g}]")
        nominal = {k: float(nominal[k]) for k in names}
    fam = ParametricFamily(name, ranges, build=build, nominal=nominal,
                           allow_unstable=_flag(d, "allow_unstable"), allow_improper=_flag(d, "allow_improper"),
                           delay=delay, meta={"plant": d["plant"], "delay_s": d.get("delay_s")})
    if delay is not None:
        fam.delays_s(fam.corners())   # a negative delay expression at a corner is refused here
    return fam


def frf_family_from_columns(columns: Mapping[str, np.ndarray], *, name: str = "measured",
                            nominal_experiment: str | None = None) -> FrfFamily:
    """An :class:`FrfFamily` from named columns (see the module docstring); experiments in the
    order their first column appears."""
    if "omega_rad_s" not in columns:
        raise SpecError("omega_rad_s", sorted(columns), "an omega_rad_s column (rad/s)")
    omega = np.asarray(columns["omega_rad_s"], dtype=float)
    kinds = {"mag_db_": "mag_db", "mag_": "mag", "phase_deg_": "phase_deg", "phase_rad_": "phase_rad",
             "re_": "re", "im_": "im"}
    exps: dict[str, dict[str, np.ndarray]] = {}
    for col, values in columns.items():
        if col == "omega_rad_s":
            continue
        for prefix, kind in kinds.items():
            if col.startswith(prefix) and len(col) > len(prefix):
                exps.setdefault(col[len(prefix):], {})[kind] = np.asarray(values, dtype=float)
                break
        else:
            raise SpecError(f"column {col}", col, "omega_rad_s, mag_E or mag_db_E with phase_deg_E or "
                                                  "phase_rad_E, or re_E with im_E (E names the experiment)")
    if not exps:
        raise SpecError("columns", sorted(columns), "at least one experiment (e.g. mag_E and phase_deg_E)")
    responses: list[np.ndarray] = []
    for label, parts in exps.items():
        if set(parts) == {"re", "im"}:
            responses.append(np.asarray(parts["re"] + 1j * parts["im"], dtype=complex))
            continue
        mags = [k for k in ("mag", "mag_db") if k in parts]
        phases = [k for k in ("phase_deg", "phase_rad") if k in parts]
        if len(mags) != 1 or len(phases) != 1 or len(parts) != 2:
            raise SpecError(f"experiment {label}", sorted(parts),
                            "one magnitude (mag_ or mag_db_) and one phase (phase_deg_ or phase_rad_) column, "
                            "or re_ and im_")
        mag = parts["mag"] if mags[0] == "mag" else 10 ** (parts["mag_db"] / 20)
        ph = np.radians(parts["phase_deg"]) if phases[0] == "phase_deg" else parts["phase_rad"]
        responses.append(np.asarray(mag * np.exp(1j * ph), dtype=complex))
    labels = tuple(exps)
    idx = 0
    if nominal_experiment is not None:
        if nominal_experiment not in labels:
            raise SpecError("nominal_experiment", nominal_experiment, f"one of the experiments {', '.join(labels)}")
        idx = labels.index(nominal_experiment)
    return FrfFamily(name, omega, np.array(responses), nominal_index=idx, labels=labels)
