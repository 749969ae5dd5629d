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
def schema(tmp_path_factory):
    from fastapi.testclient import TestClient

    app = _app(tmp_path_factory)
    # the paper problem (templates, bounds: seconds) is built once before the fuzz, as a page would
    assert TestClient(app, headers={"X-Workbench-Token": TOKEN}).get("/api/problem").status_code == 200
    return schemathesis.openapi.from_asgi("/openapi.json?token=" + TOKEN, app)


CHEAP = ("GET /api/versions", "GET /api/versions/{ref}", "GET /api/versions/{ref}/tables/{name}",
         "GET /api/versions/{ref}/files/{name}", "GET /api/versions/{ref}/reports")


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
