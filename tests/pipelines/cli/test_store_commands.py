"""The store commands end to end through CliRunner with a temporary store."""

import json
import os
import sqlite3

import pytest
from typer.testing import CliRunner

from workbench.datasets import SCHEMA_VERSION, Store
from workbench.pipelines.cli import output, store_commands
from workbench.pipelines.cli.app import app

WIDE = {"COLUMNS": "250"}


def _invoke(root, *args, env=None):
    result = CliRunner().invoke(app, ["--store", str(root), *args], env=env or WIDE)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def _one_line_error(result):
    assert result.exit_code == 1
    assert "Traceback" not in result.output + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_ls_table_and_json(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    result = _invoke(tmp_path, "ls")
    assert result.exit_code == 0
    for vid in [*ids, ident, design]:
        assert vid in result.stdout
    assert result.stderr == ""
    rows = json.loads(_invoke(tmp_path, "ls", "--json").stdout)
    assert [r["id"] for r in rows] == [*ids, ident, design]
    assert rows[3]["inputs"] == ids[:2] and rows[0]["params"] == {"seed": 0}
    only = json.loads(_invoke(tmp_path, "ls", "--stage", "identify", "--json").stdout)
    assert [r["id"] for r in only] == [ident]


def _invoke_on_a_terminal(root, *args):
    import unittest.mock

    with unittest.mock.patch.object(output, "is_terminal", lambda: True), \
            unittest.mock.patch.object(store_commands, "is_terminal", lambda: True):
        return _invoke(root, *args)


def test_show_and_lineage(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    shown = json.loads(_invoke(tmp_path, "show", design[:7], "--json").stdout)
    assert shown["id"] == design and shown["inputs"] == [ident]
    assert {a["name"] for a in shown["artefacts"]} == {"controller.json", "manifest.json"}
    text = _invoke(tmp_path, "show", "latest:identify").stdout
    assert ident in text and "family.json" in text and ids[0] in text
    tree = _invoke_on_a_terminal(tmp_path, "lineage", design)
    assert tree.exit_code == 0
    lines = tree.stdout.splitlines()
    assert design in lines[0] and any(ident in line for line in lines[1:])
    assert sum(any(a in line for a in ids[:2]) for line in lines) == 2 and ids[2] not in tree.stdout
    rows = json.loads(_invoke(tmp_path, "lineage", design, "--json").stdout)
    assert {r["id"]: r["depth"] for r in rows} == {design: 0, ident: 1, ids[0]: 2, ids[1]: 2}


def test_unknown_id_is_one_line_listing_candidates(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    for args in (["show", "acq-ffffffffffff"], ["lineage", "nothing"], ["verify", "zzz"], ["tag", "x", "t"]):
        line = _one_line_error(_invoke(tmp_path, *args))
        assert "no version matches" in line and "candidates:" in line
    line = _one_line_error(_invoke(tmp_path, "show", "acq-ffffffffffff"))
    assert any(vid in line for vid in ids)


def test_ambiguous_prefix_is_one_line_listing_the_matches(tmp_path, populate):
    ids, _, _ = populate(tmp_path)
    line = _one_line_error(_invoke(tmp_path, "show", "acq-"))
    assert "ambiguous" in line and all(vid in line for vid in ids)


@pytest.mark.parametrize("bad", ["../x", "a/b", "a\x01b", ".."])
def test_bad_ids_and_tags_are_rejected(tmp_path, bad, populate):
    ids, _, _ = populate(tmp_path)
    assert "invalid reference" in _one_line_error(_invoke(tmp_path, "show", bad))
    assert "invalid tag" in _one_line_error(_invoke(tmp_path, "tag", ids[0], bad))


def test_tag_then_use_it(tmp_path, populate):
    ids, ident, _ = populate(tmp_path)
    result = _invoke(tmp_path, "tag", ident, "baseline")
    assert result.exit_code == 0 and f"baseline -> {ident}" in result.stdout
    assert json.loads(_invoke(tmp_path, "show", "baseline", "--json").stdout)["id"] == ident
    assert "already points" in _one_line_error(_invoke(tmp_path, "tag", ids[0], "baseline"))
    assert _invoke(tmp_path, "tag", ids[0], "baseline", "--move").exit_code == 0
    assert json.loads(_invoke(tmp_path, "show", "baseline", "--json").stdout)["id"] == ids[0]
    assert "baseline" in _invoke(tmp_path, "ls").stdout


def test_verify_ok_then_tampered(tmp_path, populate):
    ids, ident, _ = populate(tmp_path)
    ok = _invoke(tmp_path, "verify")
    assert ok.exit_code == 0
    (summary,) = _blocks(ok.stdout)  # no findings: only the summary row
    assert summary.loc[0, "result"] == "ok" and int(summary.loc[0, "versions"]) == 5
    assert summary.loc[0, "unreferenced objects"] == "0"
    assert _invoke(tmp_path, "verify", ident).exit_code == 0
    path = Store(tmp_path).artefact_path(ident, "family.json")
    os.chmod(path, 0o644)
    path.write_bytes(path.read_bytes().replace(b"2", b"3"))
    bad = _invoke(tmp_path, "verify")
    assert bad.exit_code == 1
    findings, summary = _blocks(bad.stdout)
    assert list(findings.columns) == ["finding", "where", "detail"]
    assert findings.loc[0, "where"] == f"{ident}/family.json" and "content changed" in findings.loc[0, "detail"]
    assert summary.loc[0, "result"] == "1 problem(s)"
    report = json.loads(_invoke(tmp_path, "verify", "--json").stdout)
    assert not report["ok"] and report["problems"][0]["artefact"] == "family.json"
    assert _invoke(tmp_path, "verify", ids[0]).exit_code == 0


def test_gc_dry_run_then_for_real(tmp_path, populate):
    populate(tmp_path)
    orphan = tmp_path / "objects" / "ff" / ("0" * 62)
    orphan.parent.mkdir(exist_ok=True)
    orphan.write_bytes(b"orphan")
    dry = _invoke(tmp_path, "gc", "--dry-run")
    assert dry.exit_code == 0 and orphan.exists()
    entries, summary = _blocks(dry.stdout)
    assert entries.values.tolist() == [["object", "ff" + "0" * 62]]
    assert summary.loc[0, "action"] == "would remove" and summary.loc[0, "objects"] == "1"
    assert summary.loc[0, "size"] == "6 B"
    real = json.loads(_invoke(tmp_path, "gc", "--json").stdout)
    assert real["objects"] == ["ff" + "0" * 62] and not orphan.exists()
    assert real["sweep_chunks"]["chunks"] == []
    (summary,) = _blocks(_invoke(tmp_path, "gc").stdout)  # nothing left: only the summary row
    assert summary.loc[0, "action"] == "removed" and summary.loc[0, "objects"] == "0"
    assert _invoke(tmp_path, "verify").exit_code == 0


def test_rm_and_rebuild_print_tables(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    _invoke(tmp_path, "tag", design, "candidate")
    dry = _invoke(tmp_path, "rm", ident, "--cascade", "--dry-run")
    (table,) = _blocks(dry.stdout)
    assert table.values.tolist() == [["would remove", "version", design], ["would remove", "version", ident],
                                     ["would remove", "tag", "candidate"]]
    done = _invoke(tmp_path, "rm", design)
    assert _blocks(done.stdout)[0].values.tolist() == [["removed", "version", design], ["removed", "tag", "candidate"]]
    assert "workbench gc" in done.stderr  # the hint is context (the title), not data
    for suffix in ("", "-wal", "-shm"):
        (tmp_path / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
    rebuilt = _invoke(tmp_path, "rebuild")
    assert rebuilt.exit_code == 0, rebuilt.output
    (summary,) = _blocks(rebuilt.stdout)
    assert summary.loc[0, "result"] == "rebuilt" and summary.loc[0, "versions"] == "4"
    assert summary.loc[0, "removed with rm"] == "1"
    on_tty = _invoke_on_a_terminal(tmp_path, "verify")
    assert "\t" not in on_tty.stdout and any(ch in on_tty.stdout for ch in "┃│━─")


def test_newer_schema_is_refused_by_the_cli(tmp_path, populate):
    populate(tmp_path)
    db = sqlite3.connect(tmp_path / "catalog.sqlite")
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 5),))
    db.commit()
    db.close()
    line = _one_line_error(_invoke(tmp_path, "ls"))
    assert "newer" in line and str(SCHEMA_VERSION + 5) in line


def test_store_from_environment(tmp_path, monkeypatch, populate):
    ids, _, _ = populate(tmp_path)
    result = CliRunner().invoke(app, ["ls", "--json"], env={**WIDE, "WORKBENCH_STORE": str(tmp_path)})
    assert [r["id"] for r in json.loads(result.stdout)][:3] == ids


def _tsv(text):
    import io

    import pandas as pd

    return pd.read_csv(io.StringIO(text), sep="\t", dtype=str, keep_default_na=False)


def _blocks(text):
    """The tab-separated tables of a piped command's stdout (blank lines between them)."""
    return [_tsv(block + "\n") for block in text.strip("\n").split("\n\n")]


def test_piped_store_tables_are_tab_separated(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    _invoke(tmp_path, "tag", ident, "baseline")
    ls = _tsv(_invoke(tmp_path, "ls").stdout)
    assert list(ls.columns) == ["id", "stage", "status", "created (UTC)", "size", "tags"]
    assert list(ls["id"]) == [*ids, ident, design] and set(ls["status"]) == {"complete"}
    assert ls.set_index("id").loc[ident, "tags"] == "baseline, latest"
    shown = _invoke(tmp_path, "show", ident)
    assert shown.stderr.splitlines() == [f"version {ident}", f"artefacts of {ident}"]  # titles: not data
    head, arts = shown.stdout.split("\n\n")
    fields = _tsv(head).set_index("field")["value"]
    assert list(_tsv(head).columns) == ["field", "value"]
    assert fields["id"] == ident and fields["inputs"] == ", ".join(ids[:2]) and fields["used by"] == design
    arts = _tsv(arts)
    assert list(arts.columns) == ["artefact", "size", "sha256", "media type"]
    assert set(arts["artefact"]) == {"family.json", "manifest.json"} and (arts["sha256"].str.len() == 16).all()
    lin = _tsv(_invoke(tmp_path, "lineage", design).stdout)
    assert list(lin.columns) == ["id", "stage", "status", "depth", "inputs"]
    assert dict(zip(lin["id"], lin["depth"].astype(int), strict=True)) == {design: 0, ident: 1, ids[0]: 2, ids[1]: 2}
    assert lin.set_index("id").loc[ident, "inputs"] == ",".join(ids[:2])


def test_store_tables_on_a_terminal_are_rich_tables(tmp_path, populate):
    ids, _ident, _design = populate(tmp_path)
    text = _invoke_on_a_terminal(tmp_path, "ls").stdout
    assert "\t" not in text and all(vid in text for vid in ids)
    assert any(ch in text for ch in "┃│━─")


def test_gc_cleans_the_sweep_chunk_cache(tmp_path, populate):
    """Chunks no sweep version holds go (dry run lists them first); a published sweep's chunks stay
    unless --all-chunks; nothing is touched while a sweep holds the cache."""
    import pandas as pd

    from workbench.pipelines.stages import STAGE_PREFIXES
    from workbench.pipelines.stages.sweep import CACHE_DIR, chunk_cache_in_use

    populate(tmp_path)
    cache = tmp_path / CACHE_DIR
    cache.mkdir(parents=True)
    for i in range(3):
        pd.DataFrame({"sample": [i], "passed": [True]}).to_parquet(cache / f"{i:064x}.parquet", index=False)
    (cache / f".{0:064x}.parquet.123.tmp").write_bytes(b"half")  # a killed sweep's partial write
    live = cache / f"{0:064x}.parquet"
    store = Store(tmp_path, stage_prefixes=STAGE_PREFIXES)
    with store.draft("sweep", {"n": 1}, [], "0.1") as d:
        d.add_file("runs-00000.parquet", live)
    store.close()
    orphans = sorted([f"{1:064x}.parquet", f"{2:064x}.parquet", f".{0:064x}.parquet.123.tmp"])

    dry = _invoke(tmp_path, "gc", "--dry-run")
    entries, summary = _blocks(dry.stdout)
    assert sorted(entries[entries["kind"] == "sweep chunk"]["entry"]) == orphans
    assert summary.loc[0, "sweep chunks"] == "3" and summary.loc[0, "chunks kept"] == "1"
    assert sorted(p.name for p in cache.iterdir()) == sorted([*orphans, live.name])  # nothing removed, no lock taken
    with chunk_cache_in_use(cache):  # a sweep is running
        busy = json.loads(_invoke(tmp_path, "gc", "--json").stdout)["sweep_chunks"]
    assert busy["in_use"] and busy["chunks"] == [] and len(list(cache.glob("*.parquet"))) == 3
    done = json.loads(_invoke(tmp_path, "gc", "--json").stdout)["sweep_chunks"]
    assert sorted(done["chunks"]) == orphans and done["n_kept"] == 1
    assert [p.name for p in cache.glob("*.parquet")] == [live.name]
    assert _invoke(tmp_path, "verify").exit_code == 0
    everything = json.loads(_invoke(tmp_path, "gc", "--all-chunks", "--json").stdout)["sweep_chunks"]
    assert everything["chunks"] == [live.name] and not list(cache.glob("*.parquet"))
    assert _invoke(tmp_path, "verify").exit_code == 0  # the sweep version keeps its runs
