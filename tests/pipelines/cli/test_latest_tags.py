"""Which version ``latest:<stage>`` names: an imported identification never moves ``latest:identify``."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli.app import app
from workbench.pipelines.stages import STAGE_PREFIXES
from workbench.pipelines.stages.design import family_source

ENV = {"COLUMNS": "250"}


def test_an_import_gets_its_own_latest_and_design_latest_identify_still_finds_the_family(
        tmp_path, populate, prbs, ref_sim):
    _ids, ident, _design = populate(tmp_path)
    u = prbs(6, 4, 3)
    y = ref_sim(2.0, 0.3, 0.05, u, 0.01) + np.random.default_rng(0).normal(0, 0.01, u.size)
    record = tmp_path / "record.csv"
    record.write_text("u,y\n" + "".join(f"{a:.6f},{b:.6f}\n" for a, b in zip(u, y, strict=True)))
    res = CliRunner(env=ENV).invoke(app, ["--store", str(tmp_path), "-q", "identify", "--import", str(record),
                                          "--ts-s", "0.01", "--input-col", "u", "--output-col", "y"])
    assert res.exit_code == 0, res.output
    imported = res.stdout.split()[0]
    store = Store(tmp_path, stage_prefixes=STAGE_PREFIXES)
    assert store.resolve(imported) == imported  # the import's id is what the command printed
    assert imported.startswith("imp-") and store.load(imported).stage == "identify_import"
    assert store.resolve("latest:identify") == ident
    assert store.resolve("latest:identify_import") == imported
    # what `workbench design latest:identify` does first: find a family there
    assert family_source(store, "latest:identify") == (ident, [ident])
    shown = json.loads(CliRunner(env=ENV).invoke(app, ["--store", str(tmp_path), "show", "latest:identify",
                                                       "--json"]).stdout)
    assert shown["id"] == ident and "family.json" in {a["name"] for a in shown["artefacts"]}
