"""A store that refuses to lose data: open modes, a lost catalog, rebuild, repair, rm, gc guards,
read-only stores, tag names, cross-filesystem moves and caller-registered stage prefixes."""

import errno
import hashlib
import json
import os
import sqlite3
import subprocess

import numpy as np
import pandas as pd
import pytest

from workbench.datasets import (
    CatalogLostError,
    GcRefusedError,
    InvalidNameError,
    NoStoreError,
    PublishError,
    ReadOnlyStoreError,
    Store,
    StoreError,
    VersionInUseError,
)
from workbench.datasets import store as store_module
from workbench.datasets.keys import cache_key

PREFIXES = {"acquire": "acq", "identify": "idn", "design": "dsg", "validate": "val"}
CATALOG_COLUMNS = ["stage", "id", "created_ns", "status", "reason", "code_version", "attempt", "params",
                   "inputs", "tags", "latest", "n_artefacts", "size_bytes"]


def _samples(seed):
    rng = np.random.default_rng(seed)
    return pd.DataFrame({"t_ns": np.arange(200, dtype=np.int64) * 1000, "force_n": rng.normal(size=200)})


def _acquire(store, seed, status=None):
    with store.draft("acquire", {"seed": seed}, [], "0.1") as d:
        d.write_table("samples", _samples(seed), units={"force_n": "N"})
        d.write_json("plan", {"seed": seed})
        if status is not None:
            d.status, d.reason = status, "force_limit"
    return d


def _build(root):
    """A store with two acquisitions (one aborted), identify, design and two tags; returns ids."""
    store = Store(root, stage_prefixes=PREFIXES)
    a1, a2 = _acquire(store, 1), _acquire(store, 2)
    bad = _acquire(store, 3, status="aborted")
    with store.draft("identify", {"order": 2}, [a1.id, a2.id], "0.1") as idn:
        idn.write_json("family", {"n": 2})
    with store.draft("design", {"spec": "paper"}, [idn.id], "0.1") as dsg:
        dsg.write_json("controller", {"g": [1.0, 2.0]})
        dsg.write_bytes("shared.txt", b"same bytes in two versions")
    with store.draft("validate", {}, [dsg.id], "0.1") as val:
        val.write_bytes("shared.txt", b"same bytes in two versions")
    store.tag(idn.id, "baseline")
    store.tag(a1.id, "first")
    store.tag(a2.id, "first", move=True)
    store.tag(bad.id, "gone")
    store.untag("gone")
    store.close()
    return {"a1": a1.id, "a2": a2.id, "bad": bad.id, "idn": idn.id, "dsg": dsg.id, "val": val.id}


def _objects(root):
    return sorted(p for p in (root / "objects").rglob("*") if p.is_file())


def _delete_catalog(root):
    for suffix in ("", "-wal", "-shm"):
        (root / f"catalog.sqlite{suffix}").unlink(missing_ok=True)


def _damage(path):
    os.chmod(path, 0o644)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


# -- 1. open modes ---------------------------------------------------------------------------

def test_open_mode_refuses_a_path_without_a_store_and_creates_nothing(tmp_path):
    target = tmp_path / "nothing" / "here"
    for call in (lambda: Store.open(target), lambda: Store(target, create=False)):
        with pytest.raises(NoStoreError, match="no store at") as info:
            call()
        assert isinstance(info.value, FileNotFoundError) and "\n" not in str(info.value)
    assert not (tmp_path / "nothing").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(NoStoreError):
        Store.open(empty)
    assert list(empty.iterdir()) == []
    Store.create(target).close()
    assert (target / "catalog.sqlite").is_file()
    assert Store.open(target).catalog().empty


# -- 2. a lost catalog is refused ----------------------------------------------------------------

@pytest.mark.parametrize("how", ["deleted", "emptied", "garbage", "no tables"])
def test_a_lost_catalog_is_refused_in_every_mode(tmp_path, how):
    _build(tmp_path)
    n = len(_objects(tmp_path))
    _delete_catalog(tmp_path)
    if how == "emptied":
        (tmp_path / "catalog.sqlite").write_bytes(b"")
    elif how == "garbage":
        (tmp_path / "catalog.sqlite").write_bytes(b"\x00garbage" * 512)
    elif how == "no tables":
        sqlite3.connect(tmp_path / "catalog.sqlite").execute("PRAGMA user_version = 1").connection.close()
    for create in (True, False):
        with pytest.raises(CatalogLostError) as info:
            Store(tmp_path, create=create)
        msg = str(info.value)
        assert "workbench rebuild" in msg and f"{n} object" in msg and "\n" not in msg
    assert len(_objects(tmp_path)) == n


def test_gc_deletes_nothing_when_the_catalog_goes_away_under_an_open_store(tmp_path):
    _build(tmp_path)
    store = Store(tmp_path)
    before = _objects(tmp_path)
    _delete_catalog(tmp_path)
    with pytest.raises(CatalogLostError, match="workbench rebuild"):
        store.gc()
    assert _objects(tmp_path) == before


# -- 3. rebuild ------------------------------------------------------------------------------

def _comparable(df):
    return df[CATALOG_COLUMNS].reset_index(drop=True)


def test_rebuild_restores_versions_lineage_status_and_tags(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    before = _comparable(store.catalog())
    lineage_before = store.lineage(ids["val"])
    store.close()
    _delete_catalog(tmp_path)
    report = Store.rebuild(tmp_path, stage_prefixes=PREFIXES)
    assert report.ok and report.unproven == [] and report.damaged == []
    assert report.versions == before["id"].tolist()
    assert report.tags == {"baseline": ids["idn"], "first": ids["a2"]}
    store = Store.open(tmp_path)
    pd.testing.assert_frame_equal(_comparable(store.catalog()), before)
    pd.testing.assert_frame_equal(store.lineage(ids["val"]), lineage_before)
    assert store.verify().ok and store.verify().unreferenced == []
    assert store.load(ids["bad"]).info["reason"] == "force_limit"
    pd.testing.assert_frame_equal(store.load(ids["a1"]).tables["samples"], _samples(1))
    # the rebuilt store goes on working: cache hits keep the same ids, new work gets the same prefixes
    assert _acquire(Store(tmp_path, stage_prefixes=PREFIXES), 1).cache_hit
    assert Store(tmp_path).version_id("acquire", {"seed": 9}, [], "0.1").startswith("acq-")


def test_rebuild_moves_a_damaged_catalog_aside_instead_of_deleting_it(tmp_path):
    _build(tmp_path)
    _delete_catalog(tmp_path)
    (tmp_path / "catalog.sqlite").write_bytes(b"not sqlite" * 100)
    report = Store.rebuild(tmp_path)
    assert len(report.moved_aside) == 1
    assert open(report.moved_aside[0], "rb").read() == b"not sqlite" * 100
    assert len(Store.open(tmp_path).catalog()) == 6


def test_rebuild_lists_what_it_cannot_prove_and_invents_nothing(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    _damage(store.artefact_path(ids["a1"], "samples.parquet"))  # a1 unproven -> idn, dsg, val too
    store.artefact_path(ids["a2"], "plan.json").unlink()  # a2 unproven
    store.close()
    _delete_catalog(tmp_path)
    report = Store.rebuild(tmp_path)
    assert not report.ok and report.versions == [ids["bad"]]
    why = {u["id"]: u["why"] for u in report.unproven}
    assert set(why) == {ids["a1"], ids["a2"], ids["idn"], ids["dsg"], ids["val"]}
    assert "samples.parquet is missing or damaged" in why[ids["a1"]]
    assert "plan.json is missing or damaged" in why[ids["a2"]]
    assert ids["a1"] in why[ids["idn"]] and "not recovered" in why[ids["idn"]]
    assert [d["object"][:2] for d in report.damaged] and "hashes to" in report.damaged[0]["problem"]
    assert report.tags_lost == {"baseline": ids["idn"], "first": ids["a2"]}
    store = Store.open(tmp_path)
    assert store.catalog()["id"].tolist() == [ids["bad"]] and store.verify().ok


def test_a_forged_manifest_does_not_make_a_version(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    manifest = json.loads(store.artefact_path(ids["a1"], "manifest.json").read_text())
    store.close()
    manifest["params"] = {"seed": 99}  # the id no longer follows from the key
    forged = json.dumps(manifest).encode()
    digest = hashlib.sha256(forged).hexdigest()
    dest = tmp_path / "objects" / digest[:2] / digest[2:]
    dest.parent.mkdir(exist_ok=True)
    dest.write_bytes(forged)
    _delete_catalog(tmp_path)
    report = Store.rebuild(tmp_path)
    assert sorted(report.versions) == sorted(ids.values())
    assert any("do not hash to its cache_key_sha256" in u["why"] for u in report.unproven)


def test_rebuild_refuses_a_healthy_catalog_and_a_path_without_a_store(tmp_path):
    _build(tmp_path)
    with pytest.raises(StoreError, match="nothing to rebuild"):
        Store.rebuild(tmp_path)
    with pytest.raises(NoStoreError):
        Store.rebuild(tmp_path / "none")
    assert not (tmp_path / "none").exists()


def test_a_store_without_a_journal_loses_only_its_tags(tmp_path):
    ids = _build(tmp_path)
    (tmp_path / "journal.jsonl").unlink()
    _delete_catalog(tmp_path)
    report = Store.rebuild(tmp_path)
    assert report.ok and len(report.versions) == len(ids) and report.tags == {}


# -- 4. verify and gc ------------------------------------------------------------------------

def test_verify_lists_unreferenced_objects_and_versions_missing_from_the_catalog(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    manifest = store.artefact_path(ids["val"], "manifest.json")
    store._db.execute("DELETE FROM artefacts WHERE version_id = ?", (ids["val"],))
    store._db.execute("DELETE FROM lineage WHERE version_id = ?", (ids["val"],))
    store._db.execute("DELETE FROM versions WHERE id = ?", (ids["val"],))
    report = store.verify()
    digest = manifest.parent.name + manifest.name
    assert report.ok and report.unreferenced == [digest]  # shared.txt is still used by dsg
    assert report.lost_versions == [ids["val"]]
    assert store.verify(ids["a1"]).unreferenced == []


def test_gc_refuses_to_delete_more_than_asked_and_deletes_nothing(tmp_path):
    _build(tmp_path)
    store = Store(tmp_path)
    for i in range(5):
        orphan = tmp_path / "objects" / "ff" / f"{i:062x}"
        orphan.parent.mkdir(exist_ok=True)
        orphan.write_bytes(b"orphan %d" % i)
    before = _objects(tmp_path)
    with pytest.raises(GcRefusedError, match="would delete 5 of the") as info:
        store.gc(max_objects=4)
    assert info.value.n_objects == 5 and "--yes" in str(info.value)
    with pytest.raises(GcRefusedError, match="more than 10%"):
        store.gc(max_fraction=0.1)
    assert _objects(tmp_path) == before
    assert len(store.gc(dry_run=True, max_objects=0).objects) == 5
    report = store.gc(max_objects=5, max_fraction=0.5)
    assert len(report.objects) == 5 and report.n_objects_total == len(before)
    assert store.verify().ok


# -- 5. read-only stores -----------------------------------------------------------------------

def test_a_store_that_is_not_writable_opens_read_only_and_still_reads(tmp_path, monkeypatch):
    ids = _build(tmp_path)
    Store(tmp_path).close()
    monkeypatch.setattr(store_module, "_writable", lambda root, catalog: False)
    store = Store(tmp_path)  # even the default create=True opens an existing store read-only
    assert store.readonly
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        store._db.execute("CREATE TABLE t (x)")
    assert len(store.catalog()) == 6 and store.show("baseline")["id"] == ids["idn"]
    assert store.verify().ok and store.lineage(ids["val"])["depth"].max() == 3
    pd.testing.assert_frame_equal(store.load(ids["a1"]).tables["samples"], _samples(1))
    assert store.gc(dry_run=True).objects == []
    for call, what in ((lambda: store.tag(ids["a1"], "x"), "tag"), (lambda: store.draft("acquire", {}, []), "publish"),
                       (lambda: store.gc(), "collect garbage"), (lambda: store.remove(ids["val"]), "remove")):
        with pytest.raises(ReadOnlyStoreError, match=what) as info:
            call()
        assert isinstance(info.value, PermissionError) and "read-only" in str(info.value)
    with pytest.raises(StoreError, match="not writable"):
        Store(tmp_path / "new")
    assert not (tmp_path / "new").exists()


def test_writable_follows_the_permission_bits():
    root = os.path.abspath(".")
    assert store_module._writable(store_module.Path(root), store_module.Path(root) / "x") == os.access(root, os.W_OK)


@pytest.fixture
def readonly_mount(tmp_path):
    """``tmp_path/ro``: a read-only bind mount of ``tmp_path/rw`` (skipped where mounting is not allowed)."""
    rw, ro = tmp_path / "rw", tmp_path / "ro"
    rw.mkdir()
    ro.mkdir()
    ok = subprocess.run(["mount", "--bind", str(rw), str(ro)], capture_output=True).returncode == 0
    ok = ok and subprocess.run(["mount", "-o", "remount,ro,bind", str(ro)], capture_output=True).returncode == 0
    if not ok:
        subprocess.run(["umount", str(ro)], capture_output=True)
        pytest.skip("cannot make a read-only bind mount here")
    try:
        yield rw, ro
    finally:
        if subprocess.run(["umount", str(ro)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(ro)], capture_output=True)


def test_a_store_on_a_read_only_mount_is_listed_shown_verified_and_loaded(readonly_mount):
    rw, ro = readonly_mount
    ids = _build(rw / "store")
    store = Store(ro / "store")
    assert store.readonly and not os.access(ro / "store", os.W_OK)
    assert len(store.catalog()) == 6 and store.verify().ok and store.show(ids["dsg"])["inputs"] == [ids["idn"]]
    assert store.load(ids["a2"]).json["plan"] == {"seed": 2}
    with pytest.raises(ReadOnlyStoreError):
        store.tag(ids["a1"], "x")
    store.close()
    assert sorted(p.name for p in (rw / "store").iterdir()) == ["catalog.sqlite", "journal.jsonl", "objects", "tmp"]


# -- 6. repair and removal ---------------------------------------------------------------------

def test_publishing_the_same_work_again_repairs_missing_and_damaged_objects(tmp_path):
    store = Store(tmp_path)
    first = _acquire(store, 1)
    samples = store.artefact_path(first.id, "samples.parquet")
    plan = store.artefact_path(first.id, "plan.json")
    _damage(samples)
    plan.unlink()
    assert len(store.verify().problems) == 2
    again = _acquire(store, 1)
    assert again.cache_hit and again.id == first.id
    assert sorted(again.repaired) == ["plan.json", "samples.parquet"]
    assert store.verify().ok and not samples.stat().st_mode & 0o222
    assert _acquire(store, 1).repaired == []  # nothing left to repair
    assert list((tmp_path / "tmp").iterdir()) == []


def test_a_publish_that_cannot_repair_says_so_and_names_rm(tmp_path):
    store = Store(tmp_path)
    first = _acquire(store, 1)
    _damage(store.artefact_path(first.id, "manifest.json"))
    with pytest.raises(PublishError, match=rf"manifest.json .*workbench rm {first.id}"):
        _acquire(store, 1)
    _damage(store.artefact_path(first.id, "plan.json"))
    with pytest.raises(PublishError, match="different bytes"):
        with store.draft("acquire", {"seed": 1}, [], "0.1") as d:
            d.write_table("samples", _samples(1), units={"force_n": "N"})
            d.write_json("plan", {"seed": "not the same"})


def test_a_new_version_rewrites_a_damaged_object_it_shares(tmp_path):
    store = Store(tmp_path)
    with store.draft("design", {"a": 1}, [], "0.1") as d1:
        d1.write_bytes("shared.txt", b"shared")
    _damage(store.artefact_path(d1.id, "shared.txt"))
    with store.draft("design", {"a": 2}, [], "0.1") as d2:
        d2.write_bytes("shared.txt", b"shared")
    assert d2.repaired == ["shared.txt"] and store.verify().ok


def test_rm_refuses_a_version_in_use_unless_cascade(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    with pytest.raises(VersionInUseError, match=rf"{ids['idn']}.*--cascade") as info:
        store.remove(ids["a1"])
    assert info.value.used_by == (ids["idn"],)
    dry = store.remove(ids["a1"], cascade=True, dry_run=True)
    assert dry.versions == [ids["val"], ids["dsg"], ids["idn"], ids["a1"]] and dry.tags == ["baseline"]
    assert len(store.catalog()) == 6
    report = store.remove(ids["a1"], cascade=True)
    assert report.versions == dry.versions
    assert store.catalog()["id"].tolist() == [ids["a2"], ids["bad"]] and "baseline" not in store.tags()
    assert store.verify().ok and len(store.verify().unreferenced) > 0
    collected = store.gc(max_objects=0)  # objects of removed versions are expected garbage
    assert store.verify().unreferenced == [] and len(collected.objects) > 0
    assert store.remove(ids["bad"]).versions == [ids["bad"]]
    # removed versions stay removed through a rebuild; the rest comes back
    store.close()
    _delete_catalog(tmp_path)
    rebuilt = Store.rebuild(tmp_path)
    assert rebuilt.versions == [ids["a2"]] and ids["bad"] in rebuilt.removed
    assert rebuilt.ok and rebuilt.tags == {"first": ids["a2"]}  # baseline went with idn


def test_a_removed_version_can_be_published_again(tmp_path):
    store = Store(tmp_path)
    first = _acquire(store, 1)
    store.remove(first.id)
    again = _acquire(store, 1)
    assert again.id == first.id and not again.cache_hit and store.verify().ok
    store.close()
    _delete_catalog(tmp_path)
    assert Store.rebuild(tmp_path).versions == [first.id]


# -- 7. names ------------------------------------------------------------------------------

@pytest.mark.parametrize("bad,rule", [
    ("acq-baseline", "stage prefix 'acq-'"), ("ac", "stage prefix 'acq-'"), ("idn", "stage prefix 'idn-'"),
    ("acquire_raw-x", "stage prefix 'acquire_raw-'"), ("acquire_r", "stage prefix 'acquire_raw-'"),
    ("base\u202eline", "bidirectional control U\\+202E"), ("x\u2066y", "bidirectional control U\\+2066"),
    ("\u200fabc", "bidirectional control U\\+200F"), ("a\x07b", "control character"),
])
def test_tags_that_could_be_read_as_ids_or_display_falsely_are_refused(tmp_path, bad, rule):
    store = Store(tmp_path, stage_prefixes=PREFIXES)
    d = _acquire(store, 1)
    with store.draft("acquire_raw", {}, [], "0.1") as raw:  # an unregistered stage: prefix 'acquire_raw'
        raw.write_bytes("x.bin", b"x")
    store.draft("identify", {}, [], "0.1").discard()
    with pytest.raises(InvalidNameError, match=rule) as info:
        store.tag(d.id, bad)
    assert "\n" not in str(info.value)


def test_no_prefix_of_an_existing_id_can_be_a_tag(tmp_path):
    store = Store(tmp_path, stage_prefixes={"acquire": "q"})
    d = _acquire(store, 1)
    for k in range(1, len(d.id)):
        with pytest.raises(InvalidNameError, match="stage prefix 'q-'|is a prefix of the version id"):
            store.tag(d.id, d.id[:k])
    hex_start = d.id.split("-")[1][:3]
    assert store.tag(d.id, hex_start) == d.id  # not the start of any id: fine
    assert store.resolve(hex_start) == d.id


# -- 8. objects on another filesystem ---------------------------------------------------------------

def test_publish_falls_back_to_copy_when_rename_crosses_filesystems(tmp_path, monkeypatch):
    real_replace = os.replace
    calls = []

    def replace(src, dst):
        if "objects" in str(dst) and ".copy-" not in str(src) and not calls:
            calls.append(dst)
            raise OSError(errno.EXDEV, "Invalid cross-device link")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    store = Store(tmp_path)
    d = _acquire(store, 1)
    assert len(calls) == 1
    assert store.verify().ok and store.verify().unreferenced == []
    assert not store.artefact_path(d.id, "samples.parquet").stat().st_mode & 0o222
    assert list((tmp_path / "tmp").iterdir()) == []
    assert not [p for p in (tmp_path / "objects").rglob(".*") if p.is_file()]
    pd.testing.assert_frame_equal(store.load(d.id).tables["samples"], _samples(1))


def test_other_rename_errors_are_not_swallowed(tmp_path, monkeypatch):
    def replace(src, dst):
        raise OSError(errno.EACCES, "Permission denied")

    store = Store(tmp_path)
    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(PermissionError):
        _acquire(store, 1)
    monkeypatch.undo()
    assert store.catalog().empty


# -- 9. stage prefixes come from the caller -------------------------------------------------------

def test_registered_prefixes_give_the_ids_of_the_former_built_in_table(tmp_path):
    key = cache_key("identify", {"order": 2}, [], "0.1")
    old_id = "idn-" + hashlib.sha256(key.encode()).hexdigest()[:12]  # what keys.py hard-coded before
    assert Store(tmp_path / "a", stage_prefixes=PREFIXES).version_id("identify", {"order": 2}, [], "0.1") == old_id
    assert Store(tmp_path / "b").version_id("identify", {"order": 2}, [], "0.1") == "identify-" + old_id[4:]


def test_a_store_keeps_the_prefix_its_versions_have(tmp_path):
    store = Store(tmp_path, stage_prefixes=PREFIXES)
    first = _acquire(store, 1)
    store.close()
    for prefixes in (None, {"acquire": "other"}):
        again = Store(tmp_path, stage_prefixes=prefixes)
        assert again.prefix("acquire") == "acq"
        assert _acquire(again, 1).id == first.id
        assert _acquire(again, 7).id.startswith("acq-")
    with pytest.raises(InvalidNameError, match="stage prefix"):
        Store(tmp_path, stage_prefixes={"acquire": "Bad-"})


def test_no_write_goes_to_a_catalog_deleted_under_an_open_store(tmp_path):
    ids = _build(tmp_path)
    store = Store(tmp_path)
    _delete_catalog(tmp_path)
    for call in (lambda: _acquire(store, 42), lambda: store.tag(ids["a1"], "late"),
                 lambda: store.remove(ids["val"])):
        with pytest.raises(CatalogLostError, match="workbench rebuild"):
            call()
    assert not (tmp_path / "catalog.sqlite").exists()
    assert len(Store.rebuild(tmp_path).versions) == len(ids)
