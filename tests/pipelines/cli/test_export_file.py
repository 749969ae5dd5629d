"""``workbench export-file``: any artefact by name, with its extension; the Foxglove layout too."""

from __future__ import annotations

import hashlib
import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from workbench.datasets import Store, open_mcap
from workbench.pipelines.cli.app import app
from workbench.pipelines.stages import STAGE_PREFIXES

ENV = {"COLUMNS": "250"}


@pytest.fixture
def store_with_recording(tmp_path):
    root = tmp_path / "store"
    store = Store(root, stage_prefixes=STAGE_PREFIXES)
    with store.draft("acquire", {"seed": 1}, [], "0.1") as d:
        with d.recording("recording") as rec:
            for i in range(5):
                rec.write("/rig/force", 1_700_000_000_000_000_000 + i * 10_000_000, {"force_n": float(i)})
            rec.add_plot("force", [["/rig/force.force_n"]])
        d.write_table("samples", pd.DataFrame({"t_s": [0.0, 0.01], "force_n": [1.0, 2.0]}), units={"t_s": "s"})
        d.write_json("plan", {"seed": 1})
        d.write_bytes("fig_force.png", b"\x89PNG\r\n\x1a\n" + b"0" * 16)
    store.close()
    return root, d.id


def _run(root, *args):
    res = CliRunner(env=ENV).invoke(app, ["--store", str(root), *args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def test_every_artefact_is_written_with_its_extension_and_bytes(tmp_path, store_with_recording):
    root, vid = store_with_recording
    store = Store(root)
    out = tmp_path / "out"
    out.mkdir()
    for name, file_name in (("recording", "recording.mcap"), ("samples", "samples.parquet"),
                            ("plan.json", "plan.json"), ("fig_force", "fig_force.png")):
        res = _run(root, "export-file", vid[:8], name, "-o", str(out))
        assert res.exit_code == 0, res.output
        path = out / file_name
        assert res.stdout.strip() == str(path)
        assert path.read_bytes() == store.artefact_path(vid, file_name).read_bytes()
    # a path without an extension gets the artefact's
    res = _run(root, "export-file", vid, "samples", "-o", str(tmp_path / "table"), "--json")
    written = json.loads(res.stdout, parse_constant=lambda c: pytest.fail(c))
    assert written["path"] == str(tmp_path / "table.parquet") and written["version_id"] == vid
    assert pd.read_parquet(written["path"])["force_n"].tolist() == [1.0, 2.0]
    assert written["sha256"] == hashlib.sha256((tmp_path / "table.parquet").read_bytes()).hexdigest()
    assert len(open_mcap(out / "recording.mcap")["/rig/force"]) == 5


def test_the_foxglove_layout_of_a_recording_is_exportable(tmp_path, store_with_recording):
    root, vid = store_with_recording
    res = _run(root, "export-file", vid, "recording.layout", "-o", str(tmp_path))
    assert res.exit_code == 0, res.output
    path = tmp_path / "recording.layout.json"
    assert res.stdout.strip() == str(path)
    layout = json.loads(path.read_text())
    assert layout == open_mcap(Store(root).artefact_path(vid, "recording.mcap")).layout
    assert "/rig/force.force_n" in path.read_text()
    res = _run(root, "export-file", vid, "recording", "--layout", "-o", str(tmp_path / "mine.json"))
    assert res.exit_code == 0 and (tmp_path / "mine.json").read_bytes() == path.read_bytes()


def test_an_unknown_name_lists_the_available_ones(tmp_path, store_with_recording):
    root, vid = store_with_recording
    res = _run(root, "export-file", vid, "nope", "-o", str(tmp_path))
    assert res.exit_code == 1 and "Traceback" not in res.output
    line = res.stderr.strip()
    assert len(line.splitlines()) == 1 and "'nope'" in line
    for name in ("recording.mcap", "recording.layout", "samples.parquet", "plan.json", "fig_force.png"):
        assert name in line
    assert list(tmp_path.iterdir()) == [root]


def test_an_existing_file_is_kept_unless_force(tmp_path, store_with_recording):
    root, vid = store_with_recording
    target = tmp_path / "plan.json"
    target.write_text("mine")
    res = _run(root, "export-file", vid, "plan", "-o", str(target))
    assert res.exit_code == 1 and "exists" in res.stderr and "--force" in res.stderr
    assert target.read_text() == "mine"
    assert _run(root, "export-file", vid, "plan", "-o", str(target), "--force").exit_code == 0
    assert json.loads(target.read_text()) == {"seed": 1}
    res = _run(root, "export-file", vid, "plan", "-o", str(tmp_path / "plan.csv"))
    assert res.exit_code == 1 and ".json" in res.stderr and not (tmp_path / "plan.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json", "store"]  # no temp file left
