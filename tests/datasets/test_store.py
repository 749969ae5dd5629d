"""The store: publish, cache hits, retries, lineage, tags, references, verify, gc, schema version."""

import hashlib
import json
import os
import sqlite3

import numpy as np
import pandas as pd
import pytest

from workbench.datasets import (
    SCHEMA_VERSION,
    AmbiguousIdError,
    FormatError,
    InvalidNameError,
    PublishError,
    SchemaVersionError,
    Store,
    StoreError,
    UnknownArtefactError,
    UnknownIdError,
)
from workbench.datasets.keys import cache_key, make_version_id


def _samples(n=100):
    t = np.arange(n, dtype=np.int64) * 1_000_000
    return pd.DataFrame({"t_ns": t, "force_n": np.sin(t * 1e-9), "duty": np.full(n, 0.2)})


def _acquire(store, k=1e5, seed=0, code="0.1", status=None):
    with store.draft("acquire", {"stiffness_n_per_m": k, "seed": seed}, [], code) as d:
        d.write_table("samples", _samples(), units={"force_n": "N", "t_ns": "ns"}, meta={"seed": seed})
        with d.recording("recording", session={"rig": "sim"}, manifest={"note": "test"}) as rec:
            for i in range(50):
                rec.write("/rig/load_cell/force", i * 1_000_000, {"force_n": float(i)})
        d.write_json("plan", {"n": 50, "ts_s": 1e-3})
        d.write_bytes("note.txt", b"hello")
        d.manifest["operator"] = "test"
        if status is not None:
            d.status, d.reason = status, "force_limit: 1200 N > 1000 N"
    return d


def _object_files(store):
    return sorted(p for p in store.objects_dir.rglob("*") if p.is_file())


def test_publish_and_load_round_trip(tmp_path):
    store = Store(tmp_path)
    d = _acquire(store)
    assert d.published and not d.cache_hit
    v = store.load(d.id)
    pd.testing.assert_frame_equal(v.tables["samples"], _samples())
    assert v.tables["samples"].attrs["units"]["force_n"] == "N"
    assert v.tables["samples"].attrs["workbench"]["run_id"] == d.id
    rec = v.recordings["recording"]["/rig/load_cell/force"]
    assert rec["force_n"].tolist() == [float(i) for i in range(50)]
    assert v.mcap("recording").manifest["id"] == d.id and v.mcap("recording").manifest["note"] == "test"
    assert v.mcap("recording").session["version_id"] == d.id
    assert v.json["plan"] == {"n": 50, "ts_s": 1e-3}
    assert v.files["note.txt"].read_bytes() == b"hello"
    assert v.manifest["operator"] == "test" and v.manifest["id"] == d.id
    listed = {a["name"]: a["sha256"] for a in v.manifest["artefacts"]}
    assert listed["note.txt"] == hashlib.sha256(b"hello").hexdigest()
    for name, path in v.files.items():
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert path == store.objects_dir / digest[:2] / digest[2:], name
        assert not os.access(path, os.W_OK) or os.geteuid() == 0
        assert not path.stat().st_mode & 0o222
    assert v.info["status"] == "complete" and v.info["inputs"] == []


def test_version_id_is_the_cache_key_digest(tmp_path):
    store = Store(tmp_path)
    params = {"stiffness_n_per_m": 1e5, "seed": 0}
    expected = make_version_id("acquire", cache_key("acquire", params, [], "0.1"))
    assert store.version_id("acquire", params, [], "0.1") == expected
    assert _acquire(store).id == expected
    assert Store(tmp_path / "other").version_id("acquire", params, [], "0.1") == expected


def test_same_work_twice_is_one_version_and_nothing_is_overwritten(tmp_path):
    store = Store(tmp_path)
    first = _acquire(store)
    before = {p: (p.stat().st_ino, p.stat().st_mtime_ns, p.read_bytes()) for p in _object_files(store)}
    probe = store.draft("acquire", {"seed": 0, "stiffness_n_per_m": 1e5}, [], "0.1")
    assert probe.cache_hit and probe.id == first.id
    probe.discard()
    second = _acquire(store)
    assert second.id == first.id and second.cache_hit
    assert len(store.catalog()) == 1
    after = {p: (p.stat().st_ino, p.stat().st_mtime_ns, p.read_bytes()) for p in _object_files(store)}
    assert after == before
    assert store.find_cached("acquire", {"seed": 0, "stiffness_n_per_m": 1e5}, [], "0.1") == first.id
    assert list((tmp_path / "tmp").iterdir()) == []


def test_changed_params_or_code_version_is_a_new_version(tmp_path):
    store = Store(tmp_path)
    ids = {_acquire(store).id, _acquire(store, seed=1).id, _acquire(store, code="0.2").id}
    assert len(ids) == 3 and len(store.catalog()) == 3


def test_aborted_version_keeps_data_is_no_cache_hit_and_a_retry_gets_a_new_id(tmp_path):
    store = Store(tmp_path)
    params = {"stiffness_n_per_m": 1e5, "seed": 0}
    aborted = _acquire(store, status="aborted")
    assert store.find_cached("acquire", params, [], "0.1") is None
    kept = store.load(aborted.id)
    assert kept.status == "aborted" and kept.info["reason"].startswith("force_limit")
    assert len(kept.tables["samples"]) == 100
    incomplete = _acquire(store, status="incomplete")
    assert incomplete.id != aborted.id
    retry = _acquire(store)
    assert len({aborted.id, incomplete.id, retry.id}) == 3
    assert store.find_cached("acquire", params, [], "0.1") == retry.id
    assert _acquire(store).id == retry.id  # now a cache hit
    cat = store.catalog().set_index("id")
    assert cat.loc[aborted.id, "status"] == "aborted" and cat.loc[retry.id, "attempt"] == 2
    assert store.resolve("latest:acquire") == retry.id


def test_latest_ignores_aborted_versions(tmp_path):
    store = Store(tmp_path)
    good = _acquire(store)
    _acquire(store, seed=5, status="aborted")
    assert store.resolve("latest:acquire") == good.id
    assert store.tags()["latest:acquire"] == good.id
    cat = store.catalog().set_index("id")
    assert cat["latest"].sum() == 1 and cat.loc[good.id, "latest"]


def test_exception_in_the_block_discards_the_draft(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(RuntimeError, match="rig fell over"):
        with store.draft("acquire", {"a": 1}, [], "0.1") as d:
            d.write_bytes("x.bin", b"123")
            raise RuntimeError("rig fell over")
    assert store.catalog().empty and _object_files(store) == []
    assert list((tmp_path / "tmp").iterdir()) == []
    with pytest.raises(UnknownIdError):
        store.load(d.id)


def test_lineage_is_transitive_with_depth(tmp_path):
    store = Store(tmp_path)
    a1, a2 = _acquire(store, seed=1), _acquire(store, seed=2)
    with store.draft("identify", {"order": 2}, [a1.id, a2.id[:-4]], "0.1") as ident:
        ident.write_json("family", {"n": 2})
    with store.draft("design", {"spec": "x"}, [ident.id], "0.1") as design:
        design.write_json("controller", {"g": [1, 2]})
    with store.draft("validate", {}, [design.id, "latest:identify"], "0.1") as val:
        val.write_json("metrics", {})
    lin = store.lineage(val.id).set_index("id")
    assert lin.loc[val.id, "depth"] == 0
    assert lin.loc[design.id, "depth"] == 1 and lin.loc[ident.id, "depth"] == 1  # shortest path
    assert lin.loc[a1.id, "depth"] == 2 and lin.loc[a2.id, "depth"] == 2
    assert lin.loc[ident.id, "inputs"] == [a1.id, a2.id]
    assert store.catalog().set_index("id").loc[ident.id, "inputs"] == [a1.id, a2.id]
    assert store.show(a1.id)["used_by"] == [ident.id]


def test_unknown_input_is_refused(tmp_path):
    store = Store(tmp_path)
    with pytest.raises(UnknownIdError):
        store.draft("identify", {}, ["acq-000000000000"], "0.1")


def test_resolve_prefix_tag_latest_and_errors(tmp_path):
    store = Store(tmp_path)
    ids = [_acquire(store, seed=s).id for s in range(12)]
    assert store.resolve(ids[0]) == ids[0]
    unique = next(i for i in ids if sum(j.startswith(i[:10]) for j in ids) == 1)
    assert store.resolve(unique[:10]) == unique
    with pytest.raises(AmbiguousIdError) as info:
        store.resolve("acquire-")  # an unregistered stage: its ids start with the stage name
    msg = str(info.value)
    assert "\n" not in msg and "ambiguous" in msg and ids[0] in msg
    assert isinstance(info.value, LookupError) and isinstance(info.value, StoreError)
    assert set(info.value.candidates) == set(ids)
    store.tag(ids[3], "baseline")
    assert store.resolve("baseline") == ids[3]
    with pytest.raises(UnknownIdError) as info:
        store.resolve("baselin")
    assert "\n" not in str(info.value) and "baseline" in info.value.candidates
    with pytest.raises(UnknownIdError, match="latest:acquire"):
        store.resolve("latest:design")
    assert store.resolve("latest:acquire") == ids[-1]


@pytest.mark.parametrize("bad", ["acq/x", "../acq", "..", "a\x00b", "a\nb", "\x1b[2J", "a\\b"])
def test_refs_and_tags_with_separators_dots_or_controls_are_rejected(tmp_path, bad):
    store = Store(tmp_path)
    d = _acquire(store)
    for call in (lambda: store.resolve(bad), lambda: store.load(bad), lambda: store.tag(d.id, bad),
                 lambda: store.show(bad), lambda: store.lineage(bad)):
        with pytest.raises(InvalidNameError) as info:
            call()
        assert isinstance(info.value, StoreError) and "\n" not in str(info.value)
    with store.draft("acquire", {"q": 1}, [], "0.1") as draft:
        with pytest.raises(InvalidNameError):
            draft.write_bytes(bad, b"x")


def test_tags_move_only_when_asked(tmp_path):
    store = Store(tmp_path)
    a, b = _acquire(store, seed=1), _acquire(store, seed=2)
    store.tag(a.id, "baseline")
    store.tag(a.id, "baseline")  # same target: fine
    with pytest.raises(PublishError, match="already points"):
        store.tag(b.id, "baseline")
    store.tag(b.id, "baseline", move=True)
    assert store.tags()["baseline"] == b.id
    assert store.catalog().set_index("id").loc[b.id, "tags"] == ["baseline"]
    store.untag("baseline")
    assert "baseline" not in store.tags()


def test_reserved_and_duplicate_artefact_names(tmp_path):
    store = Store(tmp_path)
    with store.draft("acquire", {"x": 1}, [], "0.1") as d:
        with pytest.raises(InvalidNameError, match="reserved"):
            d.write_json("manifest", {})
        d.write_json("a", {})
        with pytest.raises(PublishError, match="already has"):
            d.write_json("a", {})
        d.manifest["id"] = "forged"
        with pytest.raises(PublishError, match="reserved"):
            d.publish()
    assert store.catalog().empty


def test_artefact_path_and_unknown_artefact(tmp_path):
    store = Store(tmp_path)
    d = _acquire(store)
    assert store.artefact_path(d.id, "note.txt").read_bytes() == b"hello"
    with pytest.raises(UnknownArtefactError, match="samples.parquet"):
        store.artefact_path(d.id, "nope.parquet")


def test_catalog_columns(tmp_path):
    store = Store(tmp_path)
    assert {"stage", "id", "created", "params", "inputs", "status", "code_version", "tags"} <= set(
        store.catalog().columns)
    d = _acquire(store)
    cat = store.catalog()
    row = cat.iloc[0]
    assert row["id"] == d.id and row["params"] == {"seed": 0, "stiffness_n_per_m": 1e5}
    assert row["created"].tzname() == "UTC" and row["n_artefacts"] == 5
    assert row["size_bytes"] == sum(p.stat().st_size for p in _object_files(store))
    assert store.catalog(stage="identify").empty


def test_verify_detects_a_tampered_byte_and_a_missing_object(tmp_path):
    store = Store(tmp_path)
    d = _acquire(store)
    assert store.verify().ok and store.verify(d.id).ok
    path = store.artefact_path(d.id, "samples.parquet")
    os.chmod(path, 0o644)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    report = store.verify()
    assert not report.ok
    assert [(p["version"], p["artefact"]) for p in report.problems] == [(d.id, "samples.parquet")]
    assert "content changed" in report.problems[0]["problem"]
    with pytest.raises(FormatError, match="samples.parquet.*changed"):
        store.load(d.id).tables["samples"]
    store.artefact_path(d.id, "note.txt").unlink()
    problems = {p["artefact"]: p["problem"] for p in store.verify(d.id).problems}
    assert problems["note.txt"] == "object file is missing"


def test_gc_removes_unreferenced_objects_and_stale_drafts_only(tmp_path):
    store = Store(tmp_path)
    d = _acquire(store)
    stray = store.objects_dir / "ab" / ("c" * 62)
    stray.parent.mkdir(exist_ok=True)
    stray.write_bytes(b"orphan")
    stale = tmp_path / "tmp" / "draft-acq-000000000000-dead"
    stale.mkdir()
    (stale / "half.parquet").write_bytes(b"x" * 10)
    live = store.draft("acquire", {"live": True}, [], "0.1")
    live.write_bytes("big.bin", b"y" * 100)
    dry = Store(tmp_path).gc(dry_run=True)
    assert dry.objects == ["ab" + "c" * 62] and str(stale) in dry.temp and stray.exists()
    report = Store(tmp_path).gc()
    assert report.objects == ["ab" + "c" * 62] and not stray.exists() and not stale.exists()
    assert live.dir.exists() and not any(str(live.dir) in t for t in report.temp)
    live.publish()
    assert store.load(live.id).files["big.bin"].read_bytes() == b"y" * 100
    assert store.verify().ok and store.load(d.id).tables["samples"] is not None
    again = store.gc()
    assert again.objects == [] and again.temp == []


def test_newer_schema_is_refused_with_a_message_saying_so(tmp_path):
    Store(tmp_path).close()
    db = sqlite3.connect(tmp_path / "catalog.sqlite")
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    db.commit()
    db.close()
    with pytest.raises(SchemaVersionError, match="newer") as info:
        Store(tmp_path)
    assert info.value.found == SCHEMA_VERSION + 1 and "upgrade" in str(info.value)


def test_store_root_that_is_a_file_is_a_store_error(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="cannot create"):
        Store(tmp_path / "file")


def test_catalog_that_is_not_sqlite_is_a_store_error(tmp_path):
    (tmp_path / "catalog.sqlite").write_bytes(b"not a database" * 100)
    with pytest.raises(StoreError, match="catalog"):
        Store(tmp_path)


def test_catalog_pragmas(tmp_path):
    store = Store(tmp_path)
    assert store._db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert store._db.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    meta = dict(store._db.execute("SELECT key, value FROM meta").fetchall())
    assert meta["schema_version"] == str(SCHEMA_VERSION)


def test_json_artefacts_refuse_nan(tmp_path):
    store = Store(tmp_path)
    with store.draft("design", {}, [], "0.1") as d:
        with pytest.raises(StoreError, match="not finite"):
            d.write_json("controller", {"g": float("nan")})
        d.write_json("controller", {"g": np.array([1.0, 2.0])})
    assert json.loads(store.load(d.id).files["controller.json"].read_text()) == {"g": [1.0, 2.0]}


@pytest.mark.parametrize("verify", [True, False])
def test_damaged_recording_in_the_store_names_version_artefact_and_file(tmp_path, verify):
    store = Store(tmp_path)
    d = _acquire(store)
    path = store.artefact_path(d.id, "recording.mcap")
    os.chmod(path, 0o644)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError) as info:
        store.load(d.id, verify=verify).recordings["recording"]
    message = str(info.value)
    assert d.id in message and "recording.mcap" in message and str(path) in message
    # the other artefacts of the version still load
    assert len(store.load(d.id, verify=verify).tables["samples"]) == 100


def test_manifest_nan_becomes_null_instead_of_losing_the_run(tmp_path):
    store = Store(tmp_path)
    with store.draft("acquire", {"nan": 1}, [], "0.1") as d:
        with d.recording("recording", manifest={"equilibrium_duty": float("nan")},
                         session={"k": np.float64(2.5)}) as rec:
            rec.write("/x", 0, {"v": 1.0})
        d.manifest.update({"wall_time_s": float("inf"), "n": np.int64(3)})
    v = store.load(d.id)
    assert v.manifest["wall_time_s"] is None and v.manifest["n"] == 3
    assert v.mcap("recording").manifest["equilibrium_duty"] is None
    assert v.mcap("recording").session["k"] == "2.5"


def test_export_file_checks_the_bytes_and_knows_recording_layouts(tmp_path):
    store = Store(tmp_path / "s")
    a = _acquire(store)
    assert "recording.layout" in store.exportable(a.id) and "samples.parquet" in store.exportable(a.id)
    with pytest.raises(UnknownArtefactError):  # a recording written without plots carries no layout
        store.export_file(a.id, "recording.layout", tmp_path)
    report = store.export_file(a.id, "note", tmp_path / "x.txt")
    assert (tmp_path / "x.txt").read_bytes() == b"hello" and report.size == 5
    obj = store.artefact_path(a.id, "samples.parquet")
    os.chmod(obj, 0o644)
    obj.write_bytes(obj.read_bytes()[:-1] + b"?")
    with pytest.raises(FormatError, match="changed since it was published"):
        store.export_file(a.id, "samples", tmp_path)
    assert not (tmp_path / "samples.parquet").exists()
