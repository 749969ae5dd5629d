"""Fixtures of the CLI tests."""

from __future__ import annotations

import pytest

from workbench.datasets import Store
from workbench.pipelines.stages import STAGE_PREFIXES


def _populate(root):
    """Three acquisitions, an identification of two, a design of that: (acq ids, idn id, dsg id)."""
    store = Store(root, stage_prefixes=STAGE_PREFIXES)
    ids = []
    for seed in range(3):
        with store.draft("acquire", {"seed": seed}, [], "0.1") as d:
            d.write_json("plan", {"seed": seed})
        ids.append(d.id)
    with store.draft("identify", {"order": 2}, ids[:2], "0.1") as ident:
        ident.write_json("family", {"n": 2})
    with store.draft("design", {}, [ident.id], "0.1") as design:
        design.write_json("controller", {})
    store.close()
    return ids, ident.id, design.id


@pytest.fixture
def populate():
    """``populate(root)`` makes the small store the store-command tests work on."""
    return _populate
