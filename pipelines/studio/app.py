"""The studio's web application: JSON endpoints (in the OpenAPI schema), the page and its files.

Every request needs the server's token: ``?token=`` once (the answer sets a cookie), then the
cookie, or the ``X-Workbench-Token`` header (a notebook's client). Anything else gets 401.
The numbers come from the same functions the CLI uses: the check endpoint returns the document
``workbench design check --json`` prints (:func:`workbench.pipelines.stages.design.check_controllers`
through the strict JSON of :mod:`workbench.pipelines.io.strict_json`), and "save" publishes a design
version through the design stage (:func:`workbench.pipelines.stages.design.design_by_hand`).
"""

from __future__ import annotations

import logging
import secrets
import threading
from importlib.resources import files
from pathlib import Path
from typing import Any, Literal

import numpy as np
from fastapi import FastAPI, HTTPException, Query, Request
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, Field

from workbench.pipelines.errors import PipelineError
from workbench.pipelines.io.strict_json import plain
from workbench.pipelines.studio.jobs import JobBusyError, Jobs, auto_shape
from workbench.pipelines.studio.problem import (
    ElementError,
    ProblemCache,
    _regions,
    elements_from_polys,
    polys_from_elements,
    problem_payload,
    response_of_elements,
    shape_start,
)

log = logging.getLogger(__name__)

TOKEN_COOKIE = "workbench_studio_token"
TOKEN_HEADER = "x-workbench-token"
#: the page's own files (package data of this package)
STATIC_FILES = {"studio.js": "text/javascript", "studio.css": "text/css"}


class Element(BaseModel):
    """One factor of a controller in Bode form (see :mod:`workbench.pipelines.studio.problem`)."""

    kind: Literal["gain", "integrator", "real_zero", "real_pole", "complex_zero", "complex_pole", "lead", "lag"]
    k: float | None = Field(None, description="gain (duty per N for G)")
    n: int | None = Field(None, description="integrator order (negative: differentiators)")
    w: float | None = Field(None, description="real zero/pole corner, or a lead/lag block's centre, rad/s")
    phi_deg: float | None = Field(None, description="a lead/lag block's largest phase, deg (0, 85]")
    wn: float | None = Field(None, description="complex pair natural frequency, rad/s")
    zeta: float | None = Field(None, description="complex pair damping ratio")


class TransferFunction(BaseModel):
    """A controller as ``elements`` or as ``num``/``den`` coefficients (highest power first)."""

    elements: list[Element] | None = Field(None, max_length=64)
    num: list[float] | None = Field(None, max_length=64)
    den: list[float] | None = Field(None, max_length=64)


class ProblemRef(BaseModel):
    family: str = Field("paper", max_length=1000, description="'paper', an identify version id, or a family "
                        "file on the server (a .toml plant expression or a .csv of measured responses)")
    spec: str = Field("paper", max_length=1000, description="'paper' or a spec TOML file on the server")


class CheckRequest(ProblemRef):
    G: TransferFunction
    F: TransferFunction | None = None
    n_omega: int = Field(600, ge=50, le=5000)


class ReadoutRequest(ProblemRef):
    G: TransferFunction


class SaveRequest(ProblemRef):
    G: TransferFunction
    F: TransferFunction | None = None


class ResponsesRequest(CheckRequest):
    """The dense check's request: the responses endpoint answers with the check and its curves."""


class ShapeRequest(ProblemRef):
    G: TransferFunction
    budget: Literal["quick", "full"] = Field("full", description="'full': the design stage's search; "
                                             "'quick': a reduced one that finishes in seconds")
    seed: int = Field(0, ge=0, le=2**31 - 1)


#: decoded recording channels kept by the server (version, recording, topic)
CHANNEL_CACHE = 8


def _polys(tf: TransferFunction) -> tuple[np.ndarray, np.ndarray]:
    if tf.elements is not None:
        return polys_from_elements([e.model_dump(exclude_none=True) for e in tf.elements])
    if tf.num is None or tf.den is None:
        raise ElementError("give a transfer function as 'elements' or as 'num' and 'den'")
    num, den = np.asarray(tf.num, dtype=float), np.asarray(tf.den, dtype=float)
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ElementError("num and den must be finite numbers")
    if not np.any(num) or not np.any(den):
        raise ElementError("num and den must each have a nonzero coefficient")
    if np.max(np.abs(num)) > 1e12 or np.max(np.abs(den)) > 1e12:
        raise ElementError("coefficients beyond 1e12: scale the transfer function")
    return num, den


def _tf(tf: TransferFunction):
    import control

    num, den = _polys(tf)
    return control.tf(num, den)


def _elements(tf: TransferFunction) -> list[dict[str, Any]]:
    if tf.elements is not None:
        return [e.model_dump(exclude_none=True) for e in tf.elements]
    return elements_from_polys(*_polys(tf))


def _json(value: Any, status_code: int = 200) -> JSONResponse:
    return JSONResponse(plain(value), status_code=status_code)


def _static_dir() -> Path:
    return Path(str(files("workbench.pipelines.studio") / "static"))


def plotly_js() -> Path:
    """Plotly.js as the ``plotly`` wheel ships it (MIT licence; vendored, no network at run time)."""
    path = Path(str(files("plotly") / "package_data" / "plotly.min.js"))
    if not path.is_file():
        raise PipelineError(f"plotly.min.js is missing from the plotly package ({path})")
    return path


def decimate(t: np.ndarray, cols: dict[str, np.ndarray], t0_s: float | None, t1_s: float | None,
             max_points: int) -> dict[str, Any]:
    """The samples between ``t0_s`` and ``t1_s``, at most ``max_points`` per field: all of them when
    they fit, else the minimum and the maximum of each of max_points/2 equal time buckets (in time
    order), so that no peak is lost."""
    lo = 0 if t0_s is None else int(np.searchsorted(t, t0_s, side="left"))
    hi = len(t) if t1_s is None else int(np.searchsorted(t, t1_s, side="right"))
    t_in = t[lo:hi]
    n = len(t_in)
    out: dict[str, Any] = {"n_in_range": n, "decimated": n > max_points, "fields": {}}
    if n <= max_points:
        for name, y in cols.items():
            out["fields"][name] = {"t_s": t_in.tolist(), "y": y[lo:hi].tolist()}
        return out
    n_b = max_points // 2
    edges = np.searchsorted(t_in, np.linspace(t_in[0], t_in[-1], n_b + 1)[1:-1])
    starts = np.unique(np.r_[0, edges])
    starts = starts[starts < n]
    for name, y in cols.items():
        y_in = y[lo:hi]
        finite = np.where(np.isfinite(y_in), y_in, np.nan)
        idx: list[int] = []
        for a, b in zip(starts, np.r_[starts[1:], n], strict=True):
            seg = finite[a:b]
            if np.all(np.isnan(seg)):
                idx.append(int(a))
                continue
            i_min, i_max = int(np.nanargmin(seg)) + a, int(np.nanargmax(seg)) + a
            idx += sorted({i_min, i_max})
        out["fields"][name] = {"t_s": t_in[idx].tolist(), "y": y_in[idx].tolist()}
    return out


def compare_side(store, v) -> dict[str, Any]:
    """One side of a comparison: a design's check, cost, controller, its combined bound (closed
    forbidden regions per design frequency, from its stored ``bounds`` table) and nominal loop on
    the Nichols chart, or a validation's summary rows."""
    side: dict[str, Any] = {"id": v.id, "label": v.info.get("reason") or "", "params": v.info["params"]}
    if v.stage == "validate":
        side["summary"] = v.json["summary"] if "summary" in v.json else []
        side["design"] = v.manifest.get("design")
        return side
    from workbench.pipelines.stages.design import controller_tfs, load_family

    ctrl = v.json["controller"]
    G, F = controller_tfs(ctrl)
    if "bounds" in v.tables:  # the combined bound the design was shaped against, as the chart draws it
        from workbench.pipelines.figures.design import intervals_from_frame

        omegas, phases, arr = intervals_from_frame(v.tables["bounds"], "combined")
        side["bounds"] = {"omegas_rad_s": omegas.tolist(), "regions": _regions(arr, phases)}
    side.update(check=v.json["check"] if "check" in v.json else None, cost=v.manifest.get("cost", {}).get("designed"),
                passed=v.manifest.get("passed"), structure=v.manifest.get("structure"),
                G={"num": ctrl["G"]["continuous"]["num"], "den": ctrl["G"]["continuous"]["den"]})
    family_ref = v.info["params"].get("family", "paper")
    if family_ref.startswith("file:"):  # a family file is named by its content only: no plant to draw L0 with
        return side
    from workbench.datasets import StoreError

    try:
        fam, _info, _ = load_family(store, family_ref)
    except (PipelineError, StoreError):  # the family's version was removed
        return side
    lo_w, hi_w = fam.response_range_rad_s()
    spec = v.json["spec"] if "spec" in v.json else {}
    w_design = np.asarray(spec.get("omegas_rad_s") or [1.0, 100.0], dtype=float)
    w = np.geomspace(max(w_design.min() / 10, lo_w), min(w_design.max() * 10, hi_w), 300)
    from workbench.design.family import continuous_phase_rad

    num, den = (np.asarray(c, dtype=float) for c in (G.num[0][0], G.den[0][0]))
    loop = np.polyval(num, 1j * w) / np.polyval(den, 1j * w) * fam.nominal_response(w)
    phase = np.degrees(fam.nominal_phase_rad(w) + continuous_phase_rad(num, den, w))
    phase -= 360.0 * np.ceil(phase[0] / 360.0)  # the first point in (-360, 0]
    with np.errstate(divide="ignore"):
        side["L0"] = {"omega_rad_s": w.tolist(), "phase_deg": phase.tolist(),
                      "mag_db": (20 * np.log10(np.abs(loop))).tolist()}
    return side


def check_problem_refs(store, family: str, spec: str, controller: str) -> None:
    """A clear :class:`PipelineError` now (not at the first request) for a family, spec or
    controller that does not exist: a missing file, an unknown version."""
    from workbench.pipelines.config.controller import controller_file_key, is_controller_file
    from workbench.pipelines.stages.design import design_version, family_source, spec_key

    family_source(store, family)
    spec_key(spec)
    if is_controller_file(controller):
        controller_file_key(controller)
    elif controller != "paper":
        design_version(store, controller)


def create_app(store_root: Path | str, token: str | None = None, *, family: str = "paper", spec: str = "paper",
               controller: str = "paper") -> FastAPI:
    """The studio on the store at ``store_root`` (created when missing), guarded by ``token``
    (a fresh ``secrets.token_urlsafe`` when None; ``app.state.token``). ``family``, ``spec`` and
    ``controller`` are the problem the shaping view opens with (``app.state.problem``), as
    ``workbench design check`` takes them: 'paper', an identify version or a family file; 'paper'
    or a spec TOML; 'paper', a controller TOML or a design version (its G and F are the start)."""
    from workbench.datasets import Store, StoreError
    from workbench.pipelines.stages import STAGE_PREFIXES

    token = token or secrets.token_urlsafe(24)
    app = FastAPI(title="workbench studio", version="1",
                  description="QFT loop shaping and store browsing for the workbench (JSON API).")
    app.state.token = token
    app.state.store_root = Path(store_root)
    problems = ProblemCache()
    channels: dict[tuple[str, str, str], tuple[Any, dict[str, str]]] = {}
    store_lock = threading.Lock()  # one request at a time works on the store (and on numba's kernels)
    first = Store(store_root, create=True, stage_prefixes=STAGE_PREFIXES)
    try:
        check_problem_refs(first, family, spec, controller)
    finally:
        first.close()
    defaults = {"family": family, "spec": spec, "controller": controller}
    app.state.problem = dict(defaults)
    # FastAPI runs plain ``def`` endpoints in a thread pool; an SQLite connection stays in its thread
    local = threading.local()

    def st() -> Store:
        if getattr(local, "store", None) is None:
            local.store = Store(store_root, create=False, stage_prefixes=STAGE_PREFIXES)
        return local.store

    def fresh() -> None:
        """A new catalog connection for the next request of this thread (a few ms): a connection
        kept from an earlier request can hold an old snapshot and miss versions that another
        process (``workbench report``, ``run``) published since."""
        old = getattr(local, "store", None)
        local.store = None
        if old is not None:
            old.close()

    def domain_errors() -> tuple[type[BaseException], ...]:
        from workbench.design import DesignError, SpecError

        return (PipelineError, StoreError, DesignError, SpecError, ValueError, KeyError)

    jobs = Jobs(domain_errors)
    app.state.jobs = jobs

    @app.middleware("http")
    async def require_token(request: Request, call_next):
        given = (request.query_params.get("token") or request.headers.get(TOKEN_HEADER)
                 or request.cookies.get(TOKEN_COOKIE) or "")
        if not secrets.compare_digest(given.encode(), token.encode()):
            return JSONResponse({"detail": "a token is needed: open the URL the studio printed"}, status_code=401)
        response = await call_next(request)
        if request.query_params.get("token"):
            response.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
        return response

    def guarded(fn, *args, **kwargs):
        try:
            with store_lock:
                fresh()
                return fn(*args, **kwargs)
        except domain_errors() as exc:
            code = 404 if "unknown" in type(exc).__name__.lower() else 409 if isinstance(exc, JobBusyError) else 400
            raise HTTPException(status_code=code, detail=str(exc)) from None

    # -- pages -------------------------------------------------------------------------------
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(_static_dir() / "index.html", media_type="text/html")

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def vendor_plotly() -> FileResponse:
        return FileResponse(plotly_js(), media_type="text/javascript")

    @app.get("/static/{name}", include_in_schema=False)
    def static(name: str) -> FileResponse:
        if name not in STATIC_FILES:  # a fixed set: no path from the request reaches the file system
            raise HTTPException(404, detail=f"no static file {name!r}")
        return FileResponse(_static_dir() / name, media_type=STATIC_FILES[name])

    # -- the store ---------------------------------------------------------------------------
    @app.get("/api/versions", summary="The catalog, oldest first (filter by stage, tag, status)")
    def versions(stage: str | None = Query(None, max_length=64), tag: str | None = Query(None, max_length=200),
                 status: str | None = Query(None, max_length=32)) -> JSONResponse:
        def work():
            df = st().catalog(stage=stage)
            if status is not None:
                df = df[df["status"] == status]
            if tag is not None:
                df = df[[tag in t or (tag == "latest" and bool(lt)) for t, lt in zip(df["tags"], df["latest"],
                                                                                     strict=True)]]
            df = df.assign(created=df["created"].map(lambda t: t.isoformat()))
            return df.to_dict(orient="records")
        return _json(guarded(work))

    @app.get("/api/versions/{ref}", summary="A version: catalog row, artefacts and manifest")
    def version(ref: str) -> JSONResponse:
        def work():
            info = st().show(ref)
            v = st().load(info["id"], verify=False)
            for a in info["artefacts"]:
                a.pop("path", None)  # server paths stay on the server
            info["manifest"] = v.manifest
            info["tables"] = sorted(v.tables)
            return info
        return _json(guarded(work))

    @app.get("/api/versions/{ref}/tables/{name}", summary="One table of a version, paginated, with units")
    def table(ref: str, name: str, offset: int = Query(0, ge=0), limit: int = Query(100, ge=1, le=2000)) -> JSONResponse:
        def work():
            v = st().load(ref)
            if name not in v.tables:
                raise PipelineError(f"{v.id} has no table {name!r}; tables: {', '.join(sorted(v.tables)) or 'none'}")
            df = v.tables[name]
            units = dict(df.attrs.get("units", {}))
            page = df.iloc[offset: offset + limit]
            rows = [[plain(x) for x in r] for r in page.astype(object).itertuples(index=False, name=None)]
            return {"version": v.id, "name": name, "columns": [str(c) for c in df.columns],
                    "units": units, "total": len(df), "offset": offset, "limit": limit, "rows": rows}
        return _json(guarded(work))

    @app.get("/api/versions/{ref}/files/{name}", summary="One artefact's bytes (a report, a figure)")
    def artefact(ref: str, name: str) -> FileResponse:
        def work():
            info = st().show(ref)
            for a in info["artefacts"]:
                if a["name"] == name:
                    return FileResponse(a["path"], media_type=a["media_type"] or "application/octet-stream")
            raise PipelineError(f"{info['id']} has no artefact {name!r}")
        return guarded(work)

    @app.get("/api/versions/{ref}/reports", summary="The report versions that cover this version (its descendants)")
    def reports(ref: str) -> JSONResponse:
        def work():
            info = st().show(ref)
            if info["stage"] == "report":
                return [info["id"]]
            seen, frontier, found = {info["id"]}, list(info["used_by"]), []
            while frontier:  # every descendant, breadth first
                nxt = []
                for u in frontier:
                    if u in seen:
                        continue
                    seen.add(u)
                    child = st().show(u)
                    if child["stage"] == "report":
                        found.append(u)
                    nxt += child["used_by"]
                frontier = nxt
            return sorted(found)
        return _json(guarded(work))

    @app.get("/api/versions/{ref}/lineage", summary="The lineage graph of a version: its ancestors and descendants")
    def lineage(ref: str) -> JSONResponse:
        def work():
            store = st()
            vid = store.resolve(ref)
            nodes: dict[str, dict[str, Any]] = {}
            edges: list[list[str]] = []
            for row in store.lineage(vid).to_dict(orient="records"):
                nodes[row["id"]] = {"id": row["id"], "stage": row["stage"], "status": row["status"],
                                    "depth": int(row["depth"])}
                edges += [[parent, row["id"]] for parent in row["inputs"]]
            frontier, depth = [vid], 0
            while frontier:  # the descendants, breadth first (negative depth)
                depth -= 1
                nxt = []
                for node in frontier:
                    for child in store.show(node)["used_by"]:
                        if [node, child] not in edges:
                            edges.append([node, child])
                        if child not in nodes:
                            info = store.show(child)
                            nodes[child] = {"id": child, "stage": info["stage"], "status": info["status"],
                                            "depth": depth}
                            nxt.append(child)
                frontier = nxt
            for n in nodes.values():
                n["label"] = store.show(n["id"]).get("reason") or ""
            return {"id": vid, "nodes": list(nodes.values()), "edges": edges}
        return _json(guarded(work))

    @app.get("/api/versions/{ref}/recordings", summary="A version's MCAP recordings: channels, fields, units, counts")
    def recordings(ref: str) -> JSONResponse:
        def work():
            v = st().load(ref)
            out = []
            for name in sorted(v.recordings):
                rec = v.recordings[name]
                chans = []
                for topic in rec:
                    props = (rec.schemas.get(topic) or {}).get("properties") or {}
                    chans.append({"topic": topic, "n_messages": int(rec.message_counts.get(topic, 0)),
                                  "fields": [k for k in props if k != "timestamp"] or sorted(rec.units.get(topic, {})),
                                  "units": rec.units.get(topic, {})})
                out.append({"name": name, "start_ns": int(rec.start_ns), "channels": chans})
            return {"version": v.id, "recordings": out}
        return _json(guarded(work))

    @app.get("/api/versions/{ref}/channel", summary="One recording channel against time, decimated (min/max per "
             "bucket) to at most max_points per field between t0_s and t1_s (s from the recording's start)")
    def channel(ref: str, recording: str = Query(..., max_length=200), topic: str = Query(..., max_length=300),
                t0_s: float | None = Query(None, allow_inf_nan=False),
                t1_s: float | None = Query(None, allow_inf_nan=False),
                max_points: int = Query(2000, ge=10, le=100_000)) -> JSONResponse:
        def work():
            v = st().load(ref, verify=False)
            key = (v.id, recording, topic)
            if key not in channels:
                if recording not in v.recordings:
                    raise PipelineError(f"{v.id} has no recording {recording!r}; recordings: "
                                        f"{', '.join(sorted(v.recordings)) or 'none'}")
                rec = v.recordings[recording]
                if topic not in rec:
                    raise PipelineError(f"{v.id}/{recording} has no channel {topic!r}")
                df = rec[topic]  # one channel decoded (the recording reads it lazily)
                t_ns = df["t_ns"].to_numpy(np.int64)
                # the recording's start (its session's); a channel logged before it starts at its first sample
                origin = int(rec.start_ns) if not len(t_ns) or int(rec.start_ns) <= int(t_ns[0]) else int(t_ns[0])
                t = (t_ns - origin) / 1e9
                cols = {c: df[c].to_numpy(float) for c in df.columns
                        if c != "t_ns" and df[c].dtype.kind in "fiub"}
                if len(channels) >= CHANNEL_CACHE:
                    channels.pop(next(iter(channels)))
                channels[key] = ((t, cols), dict(rec.units.get(topic, {})))
            (t, cols), units = channels[key]
            return {"version": v.id, "recording": recording, "topic": topic, "units": units, "n_total": len(t),
                    "t_range_s": [float(t[0]), float(t[-1])] if len(t) else None,
                    **decimate(t, cols, t0_s, t1_s, max_points)}
        return _json(guarded(work))

    @app.get("/api/compare", summary="Two designs (checks, controllers, nominal loops) or two validations "
             "(summaries) side by side")
    def compare(a: str = Query(..., max_length=200), b: str = Query(..., max_length=200)) -> JSONResponse:
        def work():
            va, vb = st().load(a, verify=False), st().load(b, verify=False)
            if va.stage != vb.stage or va.stage not in ("design", "validate"):
                raise PipelineError(f"compare takes two designs or two validations, not {va.stage} and {vb.stage}")
            return {"stage": va.stage, "a": compare_side(st(), va), "b": compare_side(st(), vb)}
        return _json(guarded(work))

    # -- the design problem ------------------------------------------------------------------
    def problem_of(family: str, spec: str):
        try:
            fresh()
            return problems.get(st(), family, spec)
        except domain_errors() as exc:
            raise HTTPException(400, detail=str(exc)) from None

    @app.get("/api/problem", summary="The design problem: bounds, templates, nominal plant P0, and the starting "
             "G/F (of a design version, or of a controller); unset parameters take the server's (workbench studio "
             "--family/--spec/--controller)")
    def problem(family: str | None = Query(None, max_length=1000), spec: str | None = Query(None, max_length=1000),
                controller: str | None = Query(None, max_length=1000),
                version: str | None = Query(None, max_length=200)) -> JSONResponse:
        from workbench.design import tf_coeffs

        if version is not None:
            def from_version():
                from workbench.pipelines.stages.design import (
                    controller_tfs,
                    design_version,
                    family_source,
                    spec_key,
                )

                if controller is not None:
                    raise PipelineError("give a design version or a controller, not both")
                v = design_version(st(), version)
                params = v.info["params"]
                fam, sp = params["family"], "paper" if params.get("spec") == "paper" else None
                # a version designed for files names them by content: the same files must be given
                if fam.startswith("file:"):
                    if family is None or family_source(st(), family)[0] != fam:
                        raise PipelineError(f"{v.id} was designed for the family file {fam.split(':')[1]}: "
                                            "give that file as the family")
                    fam = family
                elif family is not None and family_source(st(), family)[0] != fam:
                    raise PipelineError(f"{v.id} was designed for the family {fam}, not {family}")
                if sp is None:
                    want = {k: params.get(k) for k in ("spec_file", "spec_sha256")}
                    if spec is None or spec_key(spec) != want:
                        raise PipelineError(f"{v.id} was designed for the spec file {want['spec_file']}: "
                                            "give that file as the spec")
                    sp = spec
                elif spec is not None and spec != "paper":
                    raise PipelineError(f"{v.id} was designed for the paper's spec, not {spec}")
                return fam, sp, controller_tfs(v.json["controller"])
            family, spec, (G, F) = guarded(from_version)
            ctrl = None
        else:
            family = family or defaults["family"]
            spec = spec or defaults["spec"]
            ctrl = controller or defaults["controller"]
            from workbench.pipelines.stages.design import controller_pair

            G, F = guarded(lambda: controller_pair(st(), ctrl))
        p = problem_of(family, spec)
        coeffs = {name: tf_coeffs(tf) for name, tf in (("G", G), ("F", F)) if tf is not None}
        polys: dict[str, dict[str, list[float]] | None] = {"F": None}
        polys.update({name: {"num": c[0].tolist(), "den": c[1].tolist()} for name, c in coeffs.items()})
        g_el = guarded(elements_from_polys, *coeffs["G"])
        f_el = None if "F" not in coeffs else guarded(elements_from_polys, *coeffs["F"])
        return _json({**problem_payload(p), "G": g_el, "F": f_el, "coefficients": polys, "version": version,
                      "controller": ctrl})

    @app.post("/api/readouts", summary="Per spec and design frequency: the nominal loop's margin to its bound, dB")
    def readouts(req: ReadoutRequest) -> JSONResponse:
        p = problem_of(req.family, req.spec)
        def work():
            g = response_of_elements(_elements(req.G), p.bounds.omegas_rad_s)
            return {"omegas_rad_s": p.bounds.omegas_rad_s, "margin_db": p.readouts(g)}
        return _json(guarded(work))

    @app.post("/api/check", summary="The dense check over the family: what `workbench design check --json` prints")
    def check(req: CheckRequest) -> JSONResponse:
        from workbench.pipelines.stages.design import check_controllers

        def work():
            G = _tf(req.G)
            F = None if req.F is None else _tf(req.F)
            return check_controllers(st(), family=req.family, G=G, F=F, spec=req.spec,
                                     n_omega=req.n_omega).to_dict()
        return _json(guarded(work))

    @app.post("/api/cost", summary="The noise-to-duty cost of G over the family (rms and high-frequency gain)")
    def cost(req: ReadoutRequest) -> JSONResponse:
        from workbench.design import FeedbackCost

        p = problem_of(req.family, req.spec)
        def work():
            num, den = _polys(req.G)
            rms, hf = FeedbackCost(p.family, p.spec.ts_s)(num, den)
            return {"noise_rms_gain_duty_per_n": rms, "hf_gain_duty_per_n": hf}
        return _json(guarded(work))

    @app.post("/api/responses", summary="Closed-loop bands over the family from the dense check: |T| and |F T| "
              "against Tl/Tu, the step responses of F T against the step envelope, and the check itself")
    def responses(req: ResponsesRequest) -> JSONResponse:
        from workbench.pipelines.stages.design import check_controllers

        def work():
            G = _tf(req.G)
            F = None if req.F is None else _tf(req.F)
            report = check_controllers(st(), family=req.family, G=G, F=F, spec=req.spec, n_omega=req.n_omega)
            return {"check": report.to_dict(), "curves": {k: np.asarray(v).tolist() for k, v in report.curves.items()}}
        return _json(guarded(work))

    @app.post("/api/shape", summary="Start the loop-shaping search from this G (a background job)")
    def shape(req: ShapeRequest) -> JSONResponse:
        p = problem_of(req.family, req.spec)

        def work():
            elements = _elements(req.G)
            shape_start(elements)  # a G the search has no structure for is refused here, not in the job
            return jobs.start("shape", lambda progress: auto_shape(p, elements, req.budget, req.seed, progress))
        job = guarded(work)
        return _json(job.to_dict(), status_code=202)

    @app.get("/api/jobs/{job_id}", summary="A background job: state, step, fraction done, result")
    def job_state(job_id: str) -> JSONResponse:
        return _json(guarded(lambda: jobs.get(job_id).to_dict()))

    @app.delete("/api/jobs/{job_id}", summary="Cancel a background job")
    def job_cancel(job_id: str) -> JSONResponse:
        return _json(guarded(lambda: jobs.cancel(job_id).to_dict()))

    @app.post("/api/designs", summary="Save G and F as a new design version (checked like the design stage)")
    def save(req: SaveRequest) -> JSONResponse:
        from workbench.pipelines.stages.design import design_by_hand

        p = problem_of(req.family, req.spec)
        def work():
            G = _tf(req.G)
            F = None if req.F is None else _tf(req.F)
            params = {"G": _elements(req.G), "F": None if req.F is None else _elements(req.F)}
            result = design_by_hand(st(), req.family, req.spec, G, F, structure_params=params,
                                    problem=(p.templates, p.bounds))
            manifest = st().load(result.id, verify=False).manifest
            return {"id": result.id, "cached": result.cached, "status": result.status, "label": result.label,
                    "passed": manifest.get("passed"), "failed_specs": manifest.get("failed_specs", [])}
        return _json(guarded(work))

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception):  # no traceback leaves the server
        log.exception("studio: %s %s", request.method, request.url.path)
        return JSONResponse({"detail": f"internal error: {type(exc).__name__}"}, status_code=500)

    return app
