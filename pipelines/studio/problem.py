"""The design problem the shaping view works on, and a controller as a list of elements.

A problem is a family and a spec (``paper`` or an identify version, ``paper`` or a spec TOML
file): its templates and bounds at the design frequencies (computed once per server and kept),
the nominal plant P0, and the dense check grid. :func:`problem_payload` is what the page draws:
the bounds of every spec and their combination per design frequency as raw forbidden intervals
(for the readouts, computed in the page exactly as :meth:`workbench.design.Bounds.violation_db`
computes them) and as closed forbidden regions (for the chart), decimated templates, and P0 at
the design frequencies and on a dense grid.

A controller ``G`` is a list of elements in Bode form, each equal to 1 at s = 0 except the gain:
``gain`` (k), ``integrator`` (1/s^n), ``real_zero`` (s/w + 1), ``real_pole`` (1/(s/w + 1)),
``complex_zero`` (s^2/wn^2 + 2 zeta s/wn + 1), ``complex_pole`` (its inverse), and the
``lead`` and ``lag`` blocks by the frequency ``w`` of their largest phase and that phase
``phi_deg`` (0 < phi < 90): with a = (1 + sin phi) / (1 - sin phi), the lead is
(s/wz + 1) / (s/wp + 1) with wz = w / sqrt(a), wp = w sqrt(a) (+phi at w, +20 log10 a dB at high
frequency) and the lag its inverse (-phi at w). :func:`shape_start` turns a list of elements
into the loop-shaping search's structure and shape (lead and lag as their zero and pole).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.pipelines.errors import PipelineError

if TYPE_CHECKING:
    from workbench.datasets import Store

ELEMENT_KINDS = ("gain", "integrator", "real_zero", "real_pole", "complex_zero", "complex_pole", "lead", "lag")

#: the Nichols chart's magnitude range; open forbidden intervals are closed at its edges
CHART_DB = (-120.0, 120.0)
#: points of P0 on the dense grid the page draws the loop on
N_DENSE = 400
#: templates are drawn with at most this many points per frequency
MAX_TEMPLATE_POINTS = 300


class ElementError(PipelineError):
    """A controller element that cannot be built (unknown kind, a non-finite or zero value)."""


def _finite(value: Any, name: str, *, positive: bool = False, nonzero: bool = False) -> float:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ElementError(f"{name}: {value!r} is not a finite number")
    if positive and value <= 0:
        raise ElementError(f"{name}: {value!r} must be > 0")
    if nonzero and value == 0:
        raise ElementError(f"{name}: must not be 0")
    return float(value)


def check_element(e: dict[str, Any]) -> dict[str, Any]:
    """``e`` validated: its kind and the finite values it needs (a clean copy)."""
    kind = e.get("kind")
    if kind not in ELEMENT_KINDS:
        raise ElementError(f"element kind {kind!r}: one of {', '.join(ELEMENT_KINDS)}")
    if kind == "gain":
        return {"kind": kind, "k": _finite(e.get("k"), "gain k", nonzero=True)}
    if kind == "integrator":
        n = e.get("n", 1)
        if not isinstance(n, int) or isinstance(n, bool) or not -4 <= n <= 4:
            raise ElementError(f"integrator n: {n!r} must be an integer in [-4, 4]")
        return {"kind": kind, "n": n}
    if kind in ("real_zero", "real_pole"):
        w = _finite(e.get("w"), f"{kind} w", nonzero=True)
        if abs(w) > 1e8 or abs(w) < 1e-8:
            raise ElementError(f"{kind} w: {w!r} rad/s is outside 1e-8 .. 1e8")
        return {"kind": kind, "w": w}
    if kind in ("lead", "lag"):
        w = _finite(e.get("w"), f"{kind} w", positive=True)
        if w > 1e8 or w < 1e-8:
            raise ElementError(f"{kind} w: {w!r} rad/s is outside 1e-8 .. 1e8")
        phi = _finite(e.get("phi_deg"), f"{kind} phi_deg")
        if not 0.0 < phi <= 85.0:
            raise ElementError(f"{kind} phi_deg: {phi!r} must be in (0, 85] degrees")
        return {"kind": kind, "w": w, "phi_deg": phi}
    wn = _finite(e.get("wn"), f"{kind} wn", positive=True)
    if wn > 1e8 or wn < 1e-8:
        raise ElementError(f"{kind} wn: {wn!r} rad/s is outside 1e-8 .. 1e8")
    zeta = _finite(e.get("zeta"), f"{kind} zeta")
    if abs(zeta) > 1e3:
        raise ElementError(f"{kind} zeta: {zeta!r} is outside -1000 .. 1000")
    return {"kind": kind, "wn": wn, "zeta": zeta}


def polys_from_elements(elements: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator coefficients (highest power first) of the product of ``elements``."""
    num, den = np.array([1.0]), np.array([1.0])
    if not elements:
        raise ElementError("a controller needs at least one element (a gain)")
    for raw in elements:
        e = check_element(raw)
        kind = e["kind"]
        if kind == "gain":
            num = num * e["k"]
        elif kind == "integrator":
            if e["n"] > 0:
                den = np.polymul(den, np.r_[1.0, np.zeros(e["n"])])
            elif e["n"] < 0:
                num = np.polymul(num, np.r_[1.0, np.zeros(-e["n"])])
        elif kind in ("real_zero", "real_pole"):
            f = np.array([1.0 / e["w"], 1.0])
            num, den = (np.polymul(num, f), den) if kind == "real_zero" else (num, np.polymul(den, f))
        elif kind in ("lead", "lag"):
            wz, wp = lead_corners(e["w"], e["phi_deg"])
            z, p = np.array([1.0 / wz, 1.0]), np.array([1.0 / wp, 1.0])
            if kind == "lag":
                z, p = p, z
            num, den = np.polymul(num, z), np.polymul(den, p)
        else:
            wn, zeta = e["wn"], e["zeta"]
            f = np.array([1.0 / wn**2, 2.0 * zeta / wn, 1.0])
            num, den = (np.polymul(num, f), den) if kind == "complex_zero" else (num, np.polymul(den, f))
    return num, den


def lead_corners(w: float, phi_deg: float) -> tuple[float, float]:
    """(zero, pole) corners in rad/s of the lead block with largest phase ``phi_deg`` at ``w``."""
    sin = math.sin(math.radians(phi_deg))
    a = (1.0 + sin) / (1.0 - sin)
    return w / math.sqrt(a), w * math.sqrt(a)


def shape_start(elements: list[dict[str, Any]]):
    """(structure, shape) of the loop-shaping search for the controller ``elements`` (the gain is
    the search's own unknown): integrators, real zeros and poles (lead and lag blocks as their
    zero and pole), complex pairs. Differentiators and negative corners have no structure."""
    from workbench.design.loopshape_structure import ControllerStructure, ShapeParams

    n_int = 0
    rz: list[float] = []
    rp: list[float] = []
    cz: list[tuple[float, float]] = []
    cp: list[tuple[float, float]] = []
    for raw in elements:
        e = check_element(raw)
        kind = e["kind"]
        if kind == "integrator":
            n_int += e["n"]
        elif kind == "real_zero":
            rz.append(e["w"])
        elif kind == "real_pole":
            rp.append(e["w"])
        elif kind in ("lead", "lag"):
            wz, wp = lead_corners(e["w"], e["phi_deg"])
            rz.append(wz if kind == "lead" else wp)
            rp.append(wp if kind == "lead" else wz)
        elif kind == "complex_zero":
            cz.append((e["wn"], e["zeta"]))
        elif kind == "complex_pole":
            cp.append((e["wn"], e["zeta"]))
    if n_int < 0:
        raise ElementError("the loop-shaping search has no structure with differentiators (integrator n < 0)")
    if any(w <= 0 for w in (*rz, *rp)):
        raise ElementError("the loop-shaping search takes zeros and poles in the left half plane (w > 0)")
    if any(z <= 0 for _, z in (*cz, *cp)):
        raise ElementError("the loop-shaping search takes complex pairs with zeta > 0")
    st = ControllerStructure("studio", n_int, len(rz), len(cz), len(rp), len(cp))
    return st, ShapeParams(tuple(rz), tuple(cz), tuple(rp), tuple(cp))


def tf_from_elements(elements: list[dict[str, Any]]):
    import control

    num, den = polys_from_elements(elements)
    return control.tf(num, den)


def elements_from_polys(num: np.ndarray, den: np.ndarray, *, tol: float = 1e-9) -> list[dict[str, Any]]:
    """The elements of the transfer function ``num/den`` (its roots grouped as the page edits them)."""
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")
    den = np.trim_zeros(np.asarray(den, dtype=float), "f")
    if num.size == 0 or den.size == 0:
        raise ElementError("a transfer function with a zero numerator or denominator has no elements")
    nz_num = np.trim_zeros(num, "b")
    nz_den = np.trim_zeros(den, "b")
    n_int = (len(den) - len(nz_den)) - (len(num) - len(nz_num))
    out: list[dict[str, Any]] = [{"kind": "gain", "k": float(nz_num[-1] / nz_den[-1])}]
    if n_int:
        out.append({"kind": "integrator", "n": int(n_int)})
    for roots, real_kind, cplx_kind in ((np.roots(nz_num), "real_zero", "complex_zero"),
                                        (np.roots(nz_den), "real_pole", "complex_pole")):
        for r in sorted(roots, key=lambda z: (abs(z), z.imag)):
            if abs(r.imag) <= tol * max(abs(r), 1.0):
                out.append({"kind": real_kind, "w": float(-r.real)})
            elif r.imag > 0:
                wn = float(abs(r))
                out.append({"kind": cplx_kind, "wn": wn, "zeta": float(-r.real / wn)})
    return out


def response_of_elements(elements: list[dict[str, Any]], omega_rad_s: np.ndarray) -> np.ndarray:
    """G(j omega) of ``elements``, evaluated factor by factor (as the page does)."""
    num, den = polys_from_elements(elements)
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    return np.polyval(num, s) / np.polyval(den, s)


@dataclass
class Problem:
    """A family and spec with their templates and bounds (immutable once built)."""

    family_ref: str
    spec_ref: str
    family: Any
    family_info: dict[str, Any]
    spec: Any
    templates: Any
    bounds: Any
    _payload: dict[str, Any] | None = field(default=None, repr=False)

    def readouts(self, G_response_design: np.ndarray) -> dict[str, list[float | None]]:
        """Per spec (and ``combined``) and design frequency: the margin in dB of the nominal loop
        L0 = G P0 to its bound (> 0: outside the forbidden region by so many dB; None: no bound at
        that phase). ``-margin`` is :meth:`Bounds.violation_db`."""
        loop = np.asarray(G_response_design) * self.bounds.nominal_response
        out: dict[str, list[float | None]] = {}
        for name in (*self.bounds.specs, "combined"):
            v = self.bounds.violation_db(loop, name)
            out[name] = [None if not math.isfinite(x) else float(-x) for x in v]
        return out


class ProblemCache:
    """Problems by (family, spec), built once per server (templates and bounds take seconds)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._problems: dict[tuple[str, ...], Problem] = {}

    def get(self, store: Store, family_ref: str, spec_ref: str) -> Problem:
        """The problem of ``family_ref`` ('paper', an identify version, a family file) and
        ``spec_ref`` ('paper' or a spec TOML file), resolved as ``workbench design`` resolves them;
        kept by what they name (an identify id, a file's content hash: an edited file is a new
        problem). A family file keeps its path as ``family_ref``, an identify version its full id."""
        import json

        from workbench.design import bounds, templates
        from workbench.pipelines.stages.design import family_source, load_family, load_spec, spec_key

        source, _ = family_source(store, family_ref)
        shown = family_ref if source.startswith("file:") else source  # a file by its path, a version by its id
        key = (source, shown, spec_ref, json.dumps(spec_key(spec_ref), sort_keys=True))
        with self._lock:  # one build at a time: a second request for the same problem waits for it
            hit = self._problems.get(key)
            if hit is not None:
                return hit
            family, info, _ = load_family(store, family_ref)
            spec = load_spec(spec_ref)
            tpl = templates(family, spec.omegas_rad_s)
            bnd = bounds(tpl, spec)
            problem = Problem(shown, spec_ref, family, info, spec, tpl, bnd)
            self._problems[key] = problem
            return problem


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20 * np.log10(np.abs(x))


def _intervals(arr: np.ndarray) -> list[list[list[list[float | None]]]]:
    """(n_omega, n_phase, K, 2) NaN-padded -> per omega, per phase, the list of [lo, hi]
    (None for an open end: lo -inf, hi +inf)."""
    out = []
    for i in range(arr.shape[0]):
        per_phase = []
        for j in range(arr.shape[1]):
            row = []
            for lo, hi in arr[i, j]:
                if np.isnan(lo):
                    continue
                row.append([None if lo == -np.inf else float(lo), None if hi == np.inf else float(hi)])
            per_phase.append(row)
        out.append(per_phase)
    return out


def _regions(arr: np.ndarray, phases: np.ndarray) -> list[list[list[float]]]:
    """Per omega, closed forbidden regions as polygons [[phase...], [mag...]] (NaN separated) built
    from runs of phases that hold an interval in the same slot; open ends closed at :data:`CHART_DB`."""
    lo_db, hi_db = CHART_DB
    out = []
    for i in range(arr.shape[0]):
        xs: list[float] = []
        ys: list[float] = []
        for k in range(arr.shape[2]):
            have = ~np.isnan(arr[i, :, k, 0])
            if not have.any():
                continue
            edges = np.flatnonzero(np.diff(np.r_[0, have.astype(int), 0]))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                lo = np.clip(arr[i, a:b, k, 0], lo_db, hi_db)
                hi = np.clip(arr[i, a:b, k, 1], lo_db, hi_db)
                ph = phases[a:b]
                xs += [*ph.tolist(), *ph[::-1].tolist(), float(ph[0]), math.nan]
                ys += [*hi.tolist(), *lo[::-1].tolist(), float(hi[0]), math.nan]
        out.append([xs, ys])
    return out


def problem_payload(problem: Problem) -> dict[str, Any]:
    """What the shaping view draws and computes its readouts from (strict JSON after ``plain``)."""
    if problem._payload is not None:
        return problem._payload
    bnd, tpl, fam = problem.bounds, problem.templates, problem.family
    w_design = np.asarray(bnd.omegas_rad_s, dtype=float)
    lo_w, hi_w = fam.response_range_rad_s()
    w_dense = np.geomspace(max(w_design.min() / 10, lo_w), min(w_design.max() * 10, hi_w), N_DENSE)
    nominal = {k: np.array([v]) for k, v in bnd.nominal_params.items()}
    p_dense = fam.response(w_dense, nominal)[:, 0]
    # the dense P0's phase unwrapped, on the same branch as the bounds' nominal phase
    ph_dense = np.degrees(np.unwrap(np.angle(p_dense)))
    i0 = int(np.argmin(np.abs(np.log(w_dense) - np.log(w_design[0]))))
    ph_dense += 360.0 * np.round((float(bnd.nominal_phase_deg[0]) - ph_dense[i0]) / 360.0)
    tpl_phase, tpl_mag = tpl.phase_deg(), tpl.mag_db()
    step = max(1, tpl.n_points // MAX_TEMPLATE_POINTS)
    specs = list(bnd.specs) + ["combined"]
    payload = {
        "family": problem.family_ref,
        "spec": problem.spec_ref,
        "family_info": problem.family_info,
        "specs": specs,
        "omegas_rad_s": w_design.tolist(),
        "phases_deg": np.asarray(bnd.phases_deg, dtype=float).tolist(),
        "chart_db": list(CHART_DB),
        "intervals": {name: _intervals(bnd.intervals[name]) for name in specs},
        "regions": {name: _regions(bnd.intervals[name], np.asarray(bnd.phases_deg, dtype=float)) for name in specs},
        "nominal": {
            "params": dict(bnd.nominal_params),
            "design": {"re": bnd.nominal_response.real.tolist(), "im": bnd.nominal_response.imag.tolist(),
                       "mag_db": _db(bnd.nominal_response).tolist(),
                       "phase_deg": np.asarray(bnd.nominal_phase_deg, dtype=float).tolist()},
            "dense": {"omega_rad_s": w_dense.tolist(), "re": p_dense.real.tolist(), "im": p_dense.imag.tolist(),
                      "mag_db": _db(p_dense).tolist(), "phase_deg": ph_dense.tolist()},
        },
        "templates": [{"omega_rad_s": float(w), "phase_deg": tpl_phase[i, ::step].tolist(),
                       "mag_db": tpl_mag[i, ::step].tolist()} for i, w in enumerate(tpl.omegas_rad_s)],
        "units": {"omegas_rad_s": "rad/s", "phases_deg": "deg", "intervals": "dB", "G": "duty per N",
                  "P0": "N per duty", "F": "1"},
        "element_kinds": list(ELEMENT_KINDS),
    }
    problem._payload = payload
    return payload
