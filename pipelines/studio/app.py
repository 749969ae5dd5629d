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
from workbench.pipelines.studio.problem import (
    ElementError,
    ProblemCache,
    elements_from_polys,
    polys_from_elements,
    problem_payload,
    response_of_elements,
)

log = logging.getLogger(__name__)

TOKEN_COOKIE = "workbench_studio_token"
TOKEN_HEADER = "x-workbench-token"
#: the page's own files (package data of this package)
STATIC_FILES = {"studio.js": "text/javascript", "studio.css": "text/css"}


class Element(BaseModel):
    """One factor of a controller in Bode form (see :mod:`workbench.pipelines.studio.problem`)."""

    kind: Literal["gain", "integrator", "real_zero", "real_pole", "complex_zero", "complex_pole"]
    k: float | None = Field(None, description="gain (duty per N for G)")
    n: int | None = Field(None, description="integrator order (negative: differentiators)")
    w: float | None = Field(None, description="real zero/pole corner, rad/s")
    wn: float | None = Field(None, description="complex pair natural frequency, rad/s")
    zeta: float | None = Field(None, description="complex pair damping ratio")


class TransferFunction(BaseModel):
    """A controller as ``elements`` or as ``num``/``den`` coefficients (highest power first)."""

    elements: list[Element] | None = Field(None, max_length=64)
    num: list[float] | None = Field(None, max_length=64)
    den: list[float] | None = Field(None, max_length=64)


class ProblemRef(BaseModel):
    family: str = Field("paper", description="'paper' or an identify version id")
    spec: str = Field("paper", description="'paper' or a spec TOML file on the server")


class CheckRequest(ProblemRef):
    G: TransferFunction
    F: TransferFunction | None = None
    n_omega: int = Field(600, ge=50, le=5000)


class ReadoutRequest(ProblemRef):
    G: TransferFunction


class SaveRequest(ProblemRef):
    G: TransferFunction
    F: TransferFunction | None = None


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


def create_app(store_root: Path | str, token: str | None = None) -> FastAPI:
    """The studio on the store at ``store_root`` (created when missing), guarded by ``token``
    (a fresh ``secrets.token_urlsafe`` when None; ``app.state.token``)."""
    from workbench.datasets import Store, StoreError
    from workbench.pipelines.stages import STAGE_PREFIXES

    token = token or secrets.token_urlsafe(24)
    app = FastAPI(title="workbench studio", version="1",
                  description="QFT loop shaping and store browsing for the workbench (JSON API).")
    app.state.token = token
    app.state.store_root = Path(store_root)
    problems = ProblemCache()
    store_lock = threading.Lock()  # one request at a time works on the store (and on numba's kernels)
    Store(store_root, create=True, stage_prefixes=STAGE_PREFIXES).close()
    # FastAPI runs plain ``def`` endpoints in a thread pool; an SQLite connection stays in its thread
    local = threading.local()

    def st() -> Store:
        if getattr(local, "store", None) is None:
            local.store = Store(store_root, create=False, stage_prefixes=STAGE_PREFIXES)
        return local.store

    def domain_errors() -> tuple[type[BaseException], ...]:
        from workbench.design import DesignError, SpecError

        return (PipelineError, StoreError, DesignError, SpecError, ValueError, KeyError)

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
                return fn(*args, **kwargs)
        except domain_errors() as exc:
            raise HTTPException(status_code=404 if "unknown" in type(exc).__name__.lower() else 400,
                                detail=str(exc)) from None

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

    @app.get("/api/versions/{ref}/reports", summary="The report versions made of this version")
    def reports(ref: str) -> JSONResponse:
        def work():
            info = st().show(ref)
            if info["stage"] == "report":
                return [info["id"]]
            return [u for u in info["used_by"] if st().show(u)["stage"] == "report"]
        return _json(guarded(work))

    # -- the design problem ------------------------------------------------------------------
    def problem_of(family: str, spec: str):
        try:
            return problems.get(st(), family, spec)
        except domain_errors() as exc:
            raise HTTPException(400, detail=str(exc)) from None

    @app.get("/api/problem", summary="The design problem: bounds, templates, nominal plant P0, and G/F")
    def problem(family: str = Query("paper", max_length=200), spec: str = Query("paper", max_length=500),
                version: str | None = Query(None, max_length=200)) -> JSONResponse:
        g_el = f_el = None
        if version is not None:
            def from_version():
                from workbench.design import tf_coeffs
                from workbench.pipelines.stages.design import controller_tfs, design_version

                v = design_version(st(), version)
                if v.info["params"].get("spec") != "paper":
                    raise PipelineError(f"{v.id} was designed for a spec file: open it with family and spec")
                G, F = controller_tfs(v.json["controller"])
                return (v.info["params"]["family"], elements_from_polys(*tf_coeffs(G)),
                        None if F is None else elements_from_polys(*tf_coeffs(F)))
            family, g_el, f_el = guarded(from_version)
            spec = "paper"
        p = problem_of(family, spec)
        if g_el is None:
            from workbench.design import tf_coeffs
            from workbench.pipelines.stages.design import paper_controllers

            G, F = paper_controllers()
            g_el, f_el = elements_from_polys(*tf_coeffs(G)), elements_from_polys(*tf_coeffs(F))
        return _json({**problem_payload(p), "G": g_el, "F": f_el, "version": version})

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
