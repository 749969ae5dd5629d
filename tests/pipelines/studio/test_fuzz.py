"""A bounded fuzz of the studio's JSON API from its own OpenAPI schema (schemathesis): whatever a
client sends, the answer is never a 500 and never carries a traceback. The dense check and save
run the family's full verification per request, so they are fuzzed with few examples."""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402

from tests.pipelines.studio.conftest import TOKEN, small_store  # noqa: E402


def _app(tmp_path_factory):
    from workbench.pipelines.studio.app import create_app

    root = tmp_path_factory.mktemp("studio_fuzz") / "store"
    small_store(root)
    return create_app(root, TOKEN)


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory):
    return _app(tmp_path_factory)


@pytest.fixture(scope="module")
def schema(fuzz_app):
    from fastapi.testclient import TestClient

    app = fuzz_app
    # the paper problem (templates, bounds: seconds) is built once before the fuzz, as a page would
    assert TestClient(app, headers={"X-Workbench-Token": TOKEN}).get("/api/problem").status_code == 200
    yield schemathesis.openapi.from_asgi("/openapi.json?token=" + TOKEN, app)
    app.state.jobs.cancel_all()  # a fuzzed shaping search must not outlive the test


CHEAP = ("GET /api/versions", "GET /api/versions/{ref}", "GET /api/versions/{ref}/tables/{name}",
         "GET /api/versions/{ref}/files/{name}", "GET /api/versions/{ref}/reports",
         "GET /api/versions/{ref}/lineage", "GET /api/versions/{ref}/recordings", "GET /api/versions/{ref}/channel",
         "GET /api/compare", "GET /api/jobs/{job_id}", "DELETE /api/jobs/{job_id}")


def _run(schema, label: str, n: int) -> None:
    op = schema[label.split(" ", 1)[1]][label.split(" ", 1)[0]]

    @settings(max_examples=n, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(case=op.as_strategy())
    def fuzz(case):
        response = case.call(headers={"X-Workbench-Token": TOKEN}, timeout=600)
        assert response.status_code < 500, (case.method, case.path, response.text)
        assert "Traceback" not in response.text

    fuzz()


@pytest.mark.parametrize("label", CHEAP)
def test_read_endpoints_never_500(schema, label):
    _run(schema, label, 40)


@pytest.mark.parametrize("label", ["POST /api/readouts", "POST /api/cost", "GET /api/problem"])
def test_problem_endpoints_never_500(schema, label):
    _run(schema, label, 15)


@pytest.mark.parametrize("label", ["POST /api/responses", "POST /api/shape"])
def test_heavy_endpoints_never_500(schema, fuzz_app, label):
    """The dense check with its step responses, and the shaping search (each valid request starts
    a job; the others get 409 while it runs): few examples."""
    _run(schema, label, 5)
    fuzz_app.state.jobs.cancel_all()
