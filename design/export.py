"""A designed controller in the forms a rig's software takes: C99, IEC 61131-3 Structured Text,
MATLAB ``.mat`` and a python-control script.

Every export realises exactly :class:`~workbench.design.discrete.QftController` (the module
docstring of :mod:`workbench.design.discrete`): the prefilter ``rf = F(q) r``, the error
``e = rf - y``, the controller in observer form with anti-windup

    v_k = (b . [e_k, e_{k-1}, ...] - a[1:] . [u_{k-1}, ...]) + c[1:] . [(u - v)_{k-1}, ...],
    u_k = min(max(v_k, duty_min), duty_max),

with the same coefficients (:meth:`QftController.coefficients`), the same bumpless reset and the
same order of the sums, so that the C code reproduces the Python controller to rounding. Units are
stated in every file: the set-point and the measured force in newtons, the duty a fraction
(``duty_min`` .. ``duty_max``), the sample period in seconds; G maps force error (N) to duty
(duty per N), F is unit-free (force to force).

The functions here only build text and arrays; writing files is the caller's (the CLI's
``workbench export``).
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from workbench.design.discrete import QftController
from workbench.design.errors import SpecError

#: The export formats (``workbench export --format``) and their file suffixes.
FORMATS: dict[str, tuple[str, ...]] = {
    "json": (".json",), "mat": (".mat",), "c": (".h", ".c"), "st": (".st",), "python-control": (".py",)}

UNITS = {"r": "N (force set-point)", "y": "N (measured force)", "u": "1 (duty, a fraction)",
         "ts": "s", "G": "duty per N", "F": "1 (force to force)"}


def _c_name(name: str) -> str:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,30}", name):
        raise SpecError("name", name, "a C identifier (letters, digits, _; at most 31 characters)")
    return name


def _c_array(values: np.ndarray) -> str:
    return "{" + ", ".join(f"{float(v):.17g}" for v in values) + "}"


def to_c(controller: QftController, name: str = "qft", basename: str | None = None) -> dict[str, str]:
    """``{basename}.h`` and ``{basename}.c`` (default ``basename = name``): C99, fixed-size
    state, no allocation, libc only.

    API: ``void {name}_reset({name}_t *s, double r_n, double y_n, double u0)`` (bumpless, as
    :meth:`QftController.reset`) and ``double {name}_step({name}_t *s, double r_n, double y_n)``
    (one sample: set-point and measured force in N -> saturated duty)."""
    n = _c_name(name)
    base = n if basename is None else basename
    k = controller.coefficients()
    b, a, c, fb, fa = (np.asarray(k[x], dtype=float) for x in ("b", "a", "c", "fb", "fa"))
    lo, hi = controller.duty_limits
    N, NF, NFA = len(a), len(fb), len(fa)
    guard = n.upper() + "_H"
    header = f"""/* {base}.h -- QFT controller exported by workbench (generated; do not edit).
 * u = sat(G (F r - y)) with observer-form anti-windup, sample period {k['ts_s']:.17g} s.
 * Units: r, y in N (force); u is the duty (a fraction, {lo:g} .. {hi:g}); G in duty per N, F unit-free.
 */
#ifndef {guard}
#define {guard}

#define {n.upper()}_TS_S {k['ts_s']:.17g}
#define {n.upper()}_N {N}
#define {n.upper()}_NF {NF}
#define {n.upper()}_NFA {NFA}

typedef struct {{
    double r[{n.upper()}_NF];    /* r_k, r_{{k-1}}, ... (N) */
    double rf[{n.upper()}_NFA];  /* prefiltered set-point rf_k, ... (N) */
    double e[{n.upper()}_N];     /* error e_k, ... (N) */
    double u[{n.upper()}_N];     /* saturated duty u_k, ... */
    double v[{n.upper()}_N];     /* unsaturated duty v_k, ... */
    int saturated;               /* 1 when the last duty was clipped */
}} {n}_t;

void {n}_reset({n}_t *s, double r_n, double y_n, double u0);
double {n}_step({n}_t *s, double r_n, double y_n);

#endif
"""
    source = f"""/* {base}.c -- QFT controller exported by workbench (generated; do not edit). C99, libc only. */
#include "{base}.h"

static const double B[{n.upper()}_N] = {_c_array(b)};    /* G numerator, q^-1, duty per N */
static const double A[{n.upper()}_N] = {_c_array(a)};    /* G denominator, q^-1, A[0] = 1 */
static const double C[{n.upper()}_N] = {_c_array(c)};    /* anti-windup observer polynomial */
static const double FB[{n.upper()}_NF] = {_c_array(fb)};  /* F numerator, q^-1 */
static const double FA[{n.upper()}_NFA] = {_c_array(fa)};  /* F denominator, q^-1, FA[0] = 1 */
static const double DUTY_MIN = {lo:.17g};
static const double DUTY_MAX = {hi:.17g};

static void shift(double *x, int n) {{
    for (int i = n - 1; i > 0; --i) x[i] = x[i - 1];
}}

void {n}_reset({n}_t *s, double r_n, double y_n, double u0) {{
    double sb = 0.0, sa = 0.0;
    for (int i = 0; i < {n.upper()}_NF; ++i) sb += FB[i];
    for (int i = 0; i < {n.upper()}_NFA; ++i) sa += FA[i];
    double dc = sb / sa;
    double u0c = u0 < DUTY_MIN ? DUTY_MIN : (u0 > DUTY_MAX ? DUTY_MAX : u0);
    for (int i = 0; i < {n.upper()}_NF; ++i) s->r[i] = r_n;
    for (int i = 0; i < {n.upper()}_NFA; ++i) s->rf[i] = dc * r_n;
    for (int i = 0; i < {n.upper()}_N; ++i) {{
        s->e[i] = dc * r_n - y_n;
        s->u[i] = u0c;
        s->v[i] = u0c;
    }}
    s->saturated = 0;
}}

double {n}_step({n}_t *s, double r_n, double y_n) {{
    shift(s->r, {n.upper()}_NF);
    s->r[0] = r_n;
    shift(s->rf, {n.upper()}_NFA);
    double num = 0.0, den = 0.0;
    for (int i = 0; i < {n.upper()}_NF; ++i) num += FB[i] * s->r[i];
    for (int i = 1; i < {n.upper()}_NFA; ++i) den += FA[i] * s->rf[i];
    s->rf[0] = num - den;
    shift(s->e, {n.upper()}_N);
    s->e[0] = s->rf[0] - y_n;
    shift(s->u, {n.upper()}_N);
    shift(s->v, {n.upper()}_N);
    double be = 0.0, au = 0.0, aw = 0.0;
    for (int i = 0; i < {n.upper()}_N; ++i) be += B[i] * s->e[i];
    for (int i = 1; i < {n.upper()}_N; ++i) au += A[i] * s->u[i];
    for (int i = 1; i < {n.upper()}_N; ++i) aw += C[i] * (s->u[i] - s->v[i]);
    double v = (be - au) + aw;
    double u = v < DUTY_MIN ? DUTY_MIN : (v > DUTY_MAX ? DUTY_MAX : v);
    s->saturated = u != v;
    s->v[0] = v;
    s->u[0] = u;
    return u;
}}
"""
    return {f"{base}.h": header, f"{base}.c": source}


def _st_array(name: str, values: np.ndarray) -> str:
    items = ", ".join(f"{float(v):.17g}" for v in values)
    return f"    {name} : ARRAY[0..{len(values) - 1}] OF LREAL := [{items}];"


def to_structured_text(controller: QftController, name: str = "FB_Qft") -> str:
    """An IEC 61131-3 Structured Text function block (LREAL arithmetic) with inputs ``Reset``,
    ``R_N``, ``Y_N``, ``U0`` and outputs ``U`` (duty) and ``Saturated``; call it once per sample
    period. Same equations and coefficients as :func:`to_c`."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise SpecError("name", name, "an IEC 61131-3 identifier")
    k = controller.coefficients()
    b, a, c, fb, fa = (np.asarray(k[x], dtype=float) for x in ("b", "a", "c", "fb", "fa"))
    lo, hi = controller.duty_limits
    N, NF, NFA = len(a) - 1, len(fb) - 1, len(fa) - 1
    return f"""(* {name}: QFT controller exported by workbench (generated; do not edit).
   u = sat(G (F r - y)) with observer-form anti-windup; call once every {k['ts_s']:.17g} s.
   Units: R_N, Y_N in N (force); U is the duty (a fraction, {lo:g} .. {hi:g}); G in duty per N, F unit-free. *)
FUNCTION_BLOCK {name}
VAR_INPUT
    Reset : BOOL;       (* TRUE: bumpless reset to R_N, Y_N, U0 this call *)
    R_N : LREAL;        (* force set-point, N *)
    Y_N : LREAL;        (* measured force, N *)
    U0 : LREAL;         (* duty to hold at reset *)
END_VAR
VAR_OUTPUT
    U : LREAL;          (* saturated duty *)
    Saturated : BOOL;
END_VAR
VAR CONSTANT
{_st_array("B", b)}
{_st_array("A", a)}
{_st_array("C", c)}
{_st_array("FB", fb)}
{_st_array("FA", fa)}
    DUTY_MIN : LREAL := {lo:.17g};
    DUTY_MAX : LREAL := {hi:.17g};
END_VAR
VAR
    R : ARRAY[0..{NF}] OF LREAL;
    RF : ARRAY[0..{NFA}] OF LREAL;
    E : ARRAY[0..{N}] OF LREAL;
    UH : ARRAY[0..{N}] OF LREAL;
    V : ARRAY[0..{N}] OF LREAL;
    i : INT;
    dc, sb, sa, num, den, be, au, aw, vk, u0c : LREAL;
END_VAR

IF Reset THEN
    sb := 0.0; sa := 0.0;
    FOR i := 0 TO {NF} DO sb := sb + FB[i]; END_FOR;
    FOR i := 0 TO {NFA} DO sa := sa + FA[i]; END_FOR;
    dc := sb / sa;
    u0c := MIN(MAX(U0, DUTY_MIN), DUTY_MAX);
    FOR i := 0 TO {NF} DO R[i] := R_N; END_FOR;
    FOR i := 0 TO {NFA} DO RF[i] := dc * R_N; END_FOR;
    FOR i := 0 TO {N} DO E[i] := dc * R_N - Y_N; UH[i] := u0c; V[i] := u0c; END_FOR;
    U := u0c;
    Saturated := FALSE;
    RETURN;
END_IF;

FOR i := {NF} TO 1 BY -1 DO R[i] := R[i - 1]; END_FOR;
R[0] := R_N;
FOR i := {NFA} TO 1 BY -1 DO RF[i] := RF[i - 1]; END_FOR;
num := 0.0; den := 0.0;
FOR i := 0 TO {NF} DO num := num + FB[i] * R[i]; END_FOR;
FOR i := 1 TO {NFA} DO den := den + FA[i] * RF[i]; END_FOR;
RF[0] := num - den;
FOR i := {N} TO 1 BY -1 DO E[i] := E[i - 1]; UH[i] := UH[i - 1]; V[i] := V[i - 1]; END_FOR;
E[0] := RF[0] - Y_N;
be := 0.0; au := 0.0; aw := 0.0;
FOR i := 0 TO {N} DO be := be + B[i] * E[i]; END_FOR;
FOR i := 1 TO {N} DO au := au + A[i] * UH[i]; aw := aw + C[i] * (UH[i] - V[i]); END_FOR;
vk := (be - au) + aw;
U := MIN(MAX(vk, DUTY_MIN), DUTY_MAX);
Saturated := U <> vk;
V[0] := vk;
UH[0] := U;
END_FUNCTION_BLOCK
"""


def to_mat_dict(controller_json: dict[str, Any], controller: QftController) -> dict[str, Any]:
    """What ``scipy.io.savemat`` writes for MATLAB: continuous G and F as num/den (``tf(G_num,
    G_den)``) and zpk, the discrete coefficients in z (``tf(Gd_num, Gd_den, Ts)``), the
    anti-windup polynomial, the duty limits and the units."""
    import control

    out: dict[str, Any] = {"Ts": float(controller_json["ts_s"]),
                           "duty_limits": np.asarray(controller.duty_limits, dtype=float),
                           "aw_c": np.asarray(controller.coefficients()["c"], dtype=float),
                           "units": np.array([f"{k}: {v}" for k, v in UNITS.items()], dtype=object)}
    for key in ("G", "F"):
        if key not in controller_json:
            continue
        cont, disc = controller_json[key]["continuous"], controller_json[key]["discrete"]
        num, den = np.asarray(cont["num"], dtype=float), np.asarray(cont["den"], dtype=float)
        tf = control.tf(num, den)
        out[f"{key}_num"], out[f"{key}_den"] = num, den
        out[f"{key}_zeros"] = np.asarray(tf.zeros(), dtype=complex)
        out[f"{key}_poles"] = np.asarray(tf.poles(), dtype=complex)
        out[f"{key}_gain"] = float(num[np.nonzero(num)[0][0]] / den[np.nonzero(den)[0][0]])
        out[f"{key}d_num"] = np.asarray(disc["b"], dtype=float)   # q^-1 = z-polynomials of equal length
        out[f"{key}d_den"] = np.asarray(disc["a"], dtype=float)
    return out


def to_python_control(controller_json: dict[str, Any]) -> str:
    """A Python script that rebuilds G and F (continuous and discrete) with python-control."""
    ts = float(controller_json["ts_s"])
    lines = ['"""QFT controller exported by workbench (generated). G: duty per N (force error to duty);',
             'F: unit-free (force set-point to force set-point). Discrete forms at Ts = '
             f'{ts!r} s (coefficients in z, equal lengths)."""', "", "import control", "", f"TS_S = {ts!r}"]
    for key in ("G", "F"):
        if key not in controller_json:
            continue
        cont, disc = controller_json[key]["continuous"], controller_json[key]["discrete"]
        lines += [f"{key} = control.tf({[float(v) for v in cont['num']]!r}, {[float(v) for v in cont['den']]!r})",
                  f"{key}d = control.tf({[float(v) for v in disc['b']]!r}, {[float(v) for v in disc['a']]!r}, TS_S)"]
    return "\n".join(lines) + "\n"
