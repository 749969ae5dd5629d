"""The store's refusals and repairs through the CLI: no store, a lost catalog, rebuild, gc --yes, rm."""

import json
import os

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli import app
from workbench.pipelines.cli.store_commands import GC_CONFIRM_FRACTION, GC_CONFIRM_OBJECTS

WIDE = {"COLUMNS": "250"}
READ_COMMANDS = [["ls"], ["ls", "--json"], ["show", "acq-0"], ["lineage", "acq-0"], ["verify"], ["gc"],
                 ["gc", "--dry-run"], ["tag", "acq-0", "t"], ["rm", "acq-0"], ["report", "acq-0"]]


def _invoke(root, *args):
    result = CliRunner().invoke(app, ["--store", str(root), *args], env=WIDE)
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def _one_line_error(result):
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def _blocks(text):
    """The tab-separated tables of a piped command's stdout (blank lines between them)."""
    import io

    import pandas as pd

    return [pd.read_csv(io.StringIO(b + "\n"), sep="\t", dtype=str, keep_default_na=False)
            for b in text.strip("\n").split("\n\n")]


def _summary(text):
    """The last table (the summary row) of a piped command, as a dict."""
    return _blocks(text)[-1].iloc[0].to_dict()


def _objects(root):
    return sorted(p for p in (root / "objects").rglob("*") if p.is_file())


@pytest.mark.parametrize("args", READ_COMMANDS, ids=lambda a: "-".join(a))
def test_read_commands_on_a_path_without_a_store_create_nothing(tmp_path, args):
    root = tmp_path / "no-store"
    line = _one_line_error(_invoke(root, *args))
    assert "no store at" in line and str(root) in line
    assert not root.exists()


@pytest.mark.parametrize("args", READ_COMMANDS + [["rebuild", "--json"]], ids=lambda a: "-".join(a))
def test_every_command_refuses_an_emptied_catalog_and_names_rebuild(tmp_path, args, populate):
    ids, ident, _ = populate(tmp_path)
    args = [a.replace("acq-0", ids[0]) for a in args]
    before = _objects(tmp_path)
    (tmp_path / "catalog.sqlite").write_bytes(b"")
    for suffix in ("-wal", "-shm"):
        (tmp_path / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
    if args[0] == "rebuild":
        return  # rebuild is the way out; tested below
    line = _one_line_error(_invoke(tmp_path, *args))
    assert "workbench rebuild" in line and "empty" in line
    assert _objects(tmp_path) == before and (tmp_path / "catalog.sqlite").stat().st_size == 0


def test_delete_the_catalog_rebuild_and_everything_is_back(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    assert _invoke(tmp_path, "tag", ident, "baseline").exit_code == 0
    listed = json.loads(_invoke(tmp_path, "ls", "--json").stdout)
    for suffix in ("", "-wal", "-shm"):
        (tmp_path / f"catalog.sqlite{suffix}").unlink(missing_ok=True)
    line = _one_line_error(_invoke(tmp_path, "ls"))
    assert "missing" in line and "workbench rebuild" in line
    gc = _invoke(tmp_path, "gc", "--yes")
    assert gc.exit_code == 1 and len(_objects(tmp_path)) == 10
    rebuilt = _invoke(tmp_path, "rebuild")
    assert rebuilt.exit_code == 0, rebuilt.output
    assert {k: _summary(rebuilt.stdout)[k] for k in ("result", "versions", "tags")} == \
        {"result": "rebuilt", "versions": "5", "tags": "1"}
    assert _invoke(tmp_path, "verify").exit_code == 0
    again = json.loads(_invoke(tmp_path, "ls", "--json").stdout)
    assert [r["id"] for r in again] == [r["id"] for r in listed]
    assert [(r["inputs"], r["tags"], r["status"], r["params"]) for r in again] == \
        [(r["inputs"], r["tags"], r["status"], r["params"]) for r in listed]
    assert json.loads(_invoke(tmp_path, "show", "baseline", "--json").stdout)["id"] == ident
    assert "nothing to rebuild" in _one_line_error(_invoke(tmp_path, "rebuild"))


def test_rebuild_lists_versions_it_cannot_prove_and_exits_1(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    store = Store(tmp_path)
    store.artefact_path(ids[0], "plan.json").unlink()
    store.close()
    (tmp_path / "catalog.sqlite").unlink()
    result = _invoke(tmp_path, "rebuild")
    assert result.exit_code == 1
    findings = _blocks(result.stdout)[0]
    assert set(findings[findings["finding"] == "not recovered"]["entry"]) == {ids[0], ident, design}
    assert _summary(result.stdout)["versions"] == "2" and _summary(result.stdout)["not recovered"] == "3"
    assert {r["id"] for r in json.loads(_invoke(tmp_path, "ls", "--json").stdout)} == {ids[1], ids[2]}


def test_verify_reports_unreferenced_objects(tmp_path, populate):
    populate(tmp_path)
    orphan = tmp_path / "objects" / "ff" / ("0" * 62)
    orphan.parent.mkdir(exist_ok=True)
    orphan.write_bytes(b"orphan")
    result = _invoke(tmp_path, "verify")
    assert result.exit_code == 0 and _summary(result.stdout)["unreferenced objects"] == "1"
    assert json.loads(_invoke(tmp_path, "verify", "--json").stdout)["unreferenced"] == ["ff" + "0" * 62]


def test_gc_asks_for_yes_before_deleting_more_than_a_healthy_store_leaves(tmp_path, populate):
    populate(tmp_path)
    n_orphans = GC_CONFIRM_OBJECTS + 1
    for i in range(n_orphans):
        orphan = tmp_path / "objects" / "ff" / f"{i:062x}"
        orphan.parent.mkdir(exist_ok=True)
        orphan.write_bytes(b"orphan %d" % i)
    before = _objects(tmp_path)
    line = _one_line_error(_invoke(tmp_path, "gc"))
    assert f"would delete {n_orphans} of the {len(before)} object(s)" in line and "--yes" in line
    assert _objects(tmp_path) == before
    dry = _invoke(tmp_path, "gc", "--dry-run")
    entries = _blocks(dry.stdout)[0]
    assert dry.exit_code == 0 and (entries["kind"] == "object").sum() == n_orphans
    assert entries["entry"].str.startswith("ff").all()
    assert _objects(tmp_path) == before
    done = _invoke(tmp_path, "gc", "--yes")
    summary = _summary(done.stdout)
    assert done.exit_code == 0 and summary["action"] == "removed"
    assert (summary["objects"], summary["of objects"]) == (str(n_orphans), str(len(before)))
    assert len(_objects(tmp_path)) == len(before) - n_orphans and _invoke(tmp_path, "verify").exit_code == 0


def test_gc_refuses_a_share_of_the_store_above_the_fraction(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    # emptying the versions by hand (not through rm) leaves every object unreferenced
    import sqlite3
    db = sqlite3.connect(tmp_path / "catalog.sqlite")
    for table in ("tags", "lineage", "artefacts", "versions"):
        db.execute(f"DELETE FROM {table}")
    db.commit()
    db.close()
    n = len(_objects(tmp_path))
    assert n <= GC_CONFIRM_OBJECTS and n > GC_CONFIRM_FRACTION * n
    line = _one_line_error(_invoke(tmp_path, "gc"))
    assert f"would delete {n} of the {n}" in line and "25%" in line
    assert len(_objects(tmp_path)) == n
    assert "not in the catalog" in set(_blocks(_invoke(tmp_path, "verify").stdout)[0]["finding"])
    assert _invoke(tmp_path, "rebuild").exit_code == 0  # an empty catalog: no --force needed
    assert [r["id"] for r in json.loads(_invoke(tmp_path, "ls", "--json").stdout)] == [*ids, ident, design]


def test_rebuild_force_restores_versions_lost_from_a_readable_catalog(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    import sqlite3
    db = sqlite3.connect(tmp_path / "catalog.sqlite")
    for table in ("lineage", "artefacts", "versions"):
        db.execute(f"DELETE FROM {table} WHERE {'id' if table == 'versions' else 'version_id'} = ?", (design,))
    db.commit()
    db.close()
    findings = _blocks(_invoke(tmp_path, "verify").stdout)[0]
    assert findings.values.tolist()[0][:2] == ["not in the catalog", design]
    assert "--force" in _one_line_error(_invoke(tmp_path, "rebuild"))
    result = _invoke(tmp_path, "rebuild", "--force")
    assert result.exit_code == 0 and _blocks(result.stdout)[0].loc[0, "finding"] == "moved aside"
    assert [r["id"] for r in json.loads(_invoke(tmp_path, "ls", "--json").stdout)] == [*ids, ident, design]
    assert _summary(_invoke(tmp_path, "verify").stdout)["unreferenced objects"] == "0"


def test_rm_refuses_while_used_then_cascades_listing_what_goes(tmp_path, populate):
    ids, ident, design = populate(tmp_path)
    _invoke(tmp_path, "tag", design, "candidate")
    line = _one_line_error(_invoke(tmp_path, "rm", ids[0]))
    assert ident in line and "--cascade" in line
    dry = _invoke(tmp_path, "rm", ids[0], "--cascade", "--dry-run")
    assert _blocks(dry.stdout)[0].values.tolist() == [
        ["would remove", "version", design], ["would remove", "version", ident],
        ["would remove", "version", ids[0]], ["would remove", "tag", "candidate"]]
    done = _invoke(tmp_path, "rm", ids[0], "--cascade")
    assert done.exit_code == 0 and "workbench gc" in done.stderr
    assert [r["id"] for r in json.loads(_invoke(tmp_path, "ls", "--json").stdout)] == ids[1:]
    assert _invoke(tmp_path, "gc").exit_code == 0 and _invoke(tmp_path, "verify").exit_code == 0
    assert "no version matches" in _one_line_error(_invoke(tmp_path, "rm", ids[0]))


@pytest.mark.parametrize("bad,rule", [("acq-mine", "stage prefix 'acq-'"), ("id", "stage prefix 'idn-'"),
                                      ("good\u202etxt", "bidirectional control U+202E")])
def test_tag_names_that_mislead_are_refused_in_one_line(tmp_path, bad, rule, populate):
    ids, _, _ = populate(tmp_path)
    line = _one_line_error(_invoke(tmp_path, "tag", ids[0], bad))
    assert rule in line and "invalid tag" in line


def test_a_read_only_store_still_lists_shows_and_verifies(tmp_path, monkeypatch, populate):
    from workbench.datasets import store as store_module

    ids, ident, _ = populate(tmp_path)
    monkeypatch.setattr(store_module, "_writable", lambda root, catalog: False)
    assert _invoke(tmp_path, "ls").exit_code == 0
    assert json.loads(_invoke(tmp_path, "show", ident, "--json").stdout)["inputs"] == ids[:2]
    assert _invoke(tmp_path, "verify").exit_code == 0 and _invoke(tmp_path, "lineage", ident).exit_code == 0
    assert "read-only" in _one_line_error(_invoke(tmp_path, "tag", ident, "baseline"))
    assert "read-only" in _one_line_error(_invoke(tmp_path, "gc"))
    assert os.access(tmp_path, os.W_OK)  # (root: the permission bits would not have stopped us)


def test_force_on_a_stage_repairs_what_it_can_and_names_rm_for_the_rest(tmp_path):
    """``acquire --force`` after damage: the parquet table comes back bit for bit and is rewritten;
    the recording carries the run's wall time, so a rerun cannot reproduce it and says so."""
    short = ["-q", "acquire", "--prbs-bits", "5", "--prbs-periods", "2", "-k", "50000"]
    first = _invoke(tmp_path, *short)
    assert first.exit_code == 0, first.output
    vid = first.stdout.split()[0]
    store = Store(tmp_path)
    samples = store.artefact_path(vid, "samples.parquet")
    samples.unlink()
    assert not store.verify().ok
    cached = _invoke(tmp_path, *short)  # without --force: a cache hit that reads nothing
    assert cached.exit_code == 0 and "cached" in cached.stdout and not samples.exists()
    forced = _invoke(tmp_path, *short, "--force")
    assert forced.exit_code == 0, forced.output
    assert forced.stdout.split()[0] == vid and samples.is_file() and store.verify().ok
    recording = store.artefact_path(vid, "recording.mcap")
    os.chmod(recording, 0o644)
    recording.write_bytes(recording.read_bytes()[:-10])
    line = _one_line_error(_invoke(tmp_path, *short, "--force"))
    assert "recording.mcap" in line and f"workbench rm {vid}" in line
    assert _invoke(tmp_path, "rm", vid).exit_code == 0
    again = _invoke(tmp_path, *short)
    assert again.exit_code == 0 and again.stdout.split()[0] == vid and store.verify().ok
