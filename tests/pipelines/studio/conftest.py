"""Fixtures of the studio's tests: one small store (one hand-made version, written with the store
API) and one application on it whose paper problem (templates, bounds) is built once per session."""

from __future__ import annotations

import pandas as pd
import pytest

TOKEN = "test-token-0123456789"


def small_store(root):
    """A store holding one acquire-like version with a table that has units."""
    from workbench.datasets import Store
    from workbench.pipelines.stages import STAGE_PREFIXES

    store = Store(root, create=True, stage_prefixes=STAGE_PREFIXES)
    with store.draft("acquire", {"note": "studio test"}, [], "test") as d:
        d.write_table("steps", pd.DataFrame({"t_s": [0.0, 0.01, 0.02], "force_n": [0.0, 1.5, 2.5]}),
                      units={"t_s": "s", "force_n": "N"})
    store.close()
    return d.id


@pytest.fixture(scope="session")
def studio_store(tmp_path_factory):
    root = tmp_path_factory.mktemp("studio") / "store"
    vid = small_store(root)
    return root, vid


@pytest.fixture(scope="session")
def client(studio_store):
    from fastapi.testclient import TestClient

    from workbench.pipelines.studio.app import create_app

    app = create_app(studio_store[0], TOKEN)
    with TestClient(app, headers={"X-Workbench-Token": TOKEN}) as c:
        yield c


@pytest.fixture(scope="session")
def paper_problem(client):
    r = client.get("/api/problem", params={"family": "paper", "spec": "paper"})
    assert r.status_code == 200, r.text
    return r.json()
