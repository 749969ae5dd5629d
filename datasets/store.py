"""The versioned artefact store: content-addressed objects plus a SQLite catalog.

Layout under ``root``::

    catalog.sqlite          versions, artefacts, lineage, tags, meta(schema_version) — WAL, synchronous=FULL
    objects/ab/cdef…        immutable artefact bytes, named by their sha256 (read-only files); each
                            version's manifest.json is one of them, so the catalog can be rebuilt
    journal.jsonl           tag, untag and rm events (one JSON object a line, fsynced), for rebuild
    tmp/draft-<id>-<rnd>/   a draft being written (normally on the filesystem of objects/: rename is atomic)
    tmp/draft-<id>-<rnd>.lock   held (flock) by the process that owns the draft; gc skips locked drafts

Publishing (leaving a :meth:`Store.draft` block) hashes and fsyncs every draft file, writes
``manifest.json``, then inside one ``BEGIN IMMEDIATE`` transaction renames the files into
``objects/`` (fsyncing the folders) and inserts the version, its artefacts and its inputs;
``COMMIT`` is the only point at which the version becomes visible. A crash before it leaves only
unreferenced objects and a stale draft, which :meth:`Store.gc` removes.

Nothing is deleted that cannot be rebuilt: a store whose catalog is missing, empty or not SQLite
while ``objects/`` holds objects is refused (:class:`CatalogLostError`) by every constructor mode —
a fresh catalog would make every object garbage — until :meth:`Store.rebuild` reconstructs it from
the manifests (re-hashing every object; versions it cannot prove are listed, not invented).
:meth:`Store.gc` can be told how much it may delete (``max_objects``, ``max_fraction``).
``Store(root, create=False)`` / :meth:`Store.open` never create anything (:class:`NoStoreError`);
a store whose folder or catalog is not writable opens read-only (SQLite ``mode=ro``, or
``immutable=1`` when not even the WAL index can be created) and refuses writes with
:class:`ReadOnlyStoreError`. Publishing work that is already complete re-hashes that version's
objects and rewrites the missing or damaged ones from the new draft (``Draft.repaired``).
Moving files into ``objects/`` falls back to copy + fsync + rename when it is on another filesystem.

Version ids come from the cache key alone (see :mod:`workbench.datasets.keys`): the same stage,
parameters, inputs and code version give the same id, and publishing it again is a cache hit that
writes no new version. Only ``complete`` versions are cache hits; a retry of work whose earlier version was
``aborted`` or ``incomplete`` gets the id of the next attempt, so nothing is ever overwritten.
"""

from __future__ import annotations

import contextlib
import difflib
import errno
import fcntl
import hashlib
import json
import logging
import os
import secrets
import shutil
import sqlite3
import stat
import time
import urllib.parse
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from workbench.datasets import keys
from workbench.datasets.errors import (
    AmbiguousIdError,
    CatalogLostError,
    ExportError,
    FormatError,
    GcRefusedError,
    InvalidNameError,
    NoStoreError,
    PublishError,
    ReadOnlyStoreError,
    SchemaVersionError,
    StoreError,
    UnknownArtefactError,
    UnknownIdError,
    VersionInUseError,
)

if TYPE_CHECKING:  # pandas, pyarrow and mcap load only when a table or recording is touched
    import pandas as pd

    from workbench.datasets.mcap_io import McapData, McapRecorder, McapRecording

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
STATUSES = ("complete", "aborted", "incomplete")
MANIFEST_NAME = "manifest.json"
CATALOG_NAME = "catalog.sqlite"
JOURNAL_NAME = "journal.jsonl"
_HASH_BLOCK = 1 << 20
_STALE_NEW_LOCK_S = 3600.0
#: ``<recording>.layout`` names the Foxglove layout attached to ``<recording>.mcap`` (see :meth:`Store.export_file`).
LAYOUT_SUFFIX = ".layout"

MEDIA_TYPES = {
    ".parquet": "application/vnd.apache.parquet",
    ".mcap": "application/x-mcap",
    ".json": "application/json",
    ".png": "image/png",
    ".svg": "image/svg+xml",
    ".pdf": "application/pdf",
    ".html": "text/html",
    ".txt": "text/plain",
    ".toml": "application/toml",
    ".csv": "text/csv",
}

_SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS versions (
    id TEXT PRIMARY KEY,
    stage TEXT NOT NULL,
    cache_key TEXT NOT NULL,
    attempt INTEGER NOT NULL,
    params TEXT NOT NULL,
    code_version TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('complete', 'aborted', 'incomplete')),
    reason TEXT,
    created_ns INTEGER NOT NULL
);
CREATE INDEX IF NOT EXISTS versions_by_key ON versions (cache_key, attempt);
CREATE INDEX IF NOT EXISTS versions_by_stage ON versions (stage, created_ns);
CREATE TABLE IF NOT EXISTS artefacts (
    version_id TEXT NOT NULL REFERENCES versions (id),
    name TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    size INTEGER NOT NULL,
    media_type TEXT NOT NULL,
    PRIMARY KEY (version_id, name)
);
CREATE INDEX IF NOT EXISTS artefacts_by_object ON artefacts (sha256);
CREATE TABLE IF NOT EXISTS lineage (
    version_id TEXT NOT NULL REFERENCES versions (id),
    position INTEGER NOT NULL,
    input_id TEXT NOT NULL REFERENCES versions (id),
    PRIMARY KEY (version_id, position)
);
CREATE INDEX IF NOT EXISTS lineage_by_input ON lineage (input_id);
CREATE TABLE IF NOT EXISTS tags (
    name TEXT PRIMARY KEY,
    version_id TEXT NOT NULL REFERENCES versions (id),
    created_ns INTEGER NOT NULL
);
"""

_CATALOG_SQL = """
SELECT v.stage, v.id, v.created_ns, v.status, v.reason, v.code_version, v.attempt, v.params,
    (SELECT json_group_array(input_id) FROM
        (SELECT input_id FROM lineage l WHERE l.version_id = v.id ORDER BY position)) AS inputs,
    (SELECT json_group_array(name) FROM
        (SELECT name FROM tags t WHERE t.version_id = v.id ORDER BY name)) AS tags,
    (SELECT count(*) FROM artefacts a WHERE a.version_id = v.id) AS n_artefacts,
    (SELECT coalesce(sum(size), 0) FROM artefacts a WHERE a.version_id = v.id) AS size_bytes
FROM versions v {where} ORDER BY v.created_ns, v.rowid
"""


def _phase(name: str) -> None:
    """Test seam: called at fixed points of a publish (a child process under test replaces it)."""


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _hash_and_fsync(path: Path) -> tuple[str, int]:
    """sha256 hex and size of ``path``; fsyncs it on the way (it is about to be published)."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while block := f.read(_HASH_BLOCK):
            h.update(block)
            size += len(block)
        os.fsync(f.fileno())
    return h.hexdigest(), size


def _hash_file(path: Path) -> tuple[str, int]:
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while block := f.read(_HASH_BLOCK):
            h.update(block)
            size += len(block)
    return h.hexdigest(), size


def _object_ok(path: Path, digest: str, size: int) -> bool:
    """Whether the object file at ``path`` has exactly ``size`` bytes hashing to ``digest``."""
    try:
        if path.stat().st_size != size:
            return False
        return _hash_file(path)[0] == digest
    except OSError:
        return False


_NO_STORE_HINT = ("; point --store (or WORKBENCH_STORE) at an existing store, or run a command that writes "
                  "(e.g. `workbench acquire`) to create one here")
_MANIFEST_KEYS = {"id": str, "stage": str, "params": dict, "inputs": list, "code_version": str,
                  "cache_key_sha256": str, "attempt": int, "status": str, "created_ns": int, "artefacts": list}
_MAX_MANIFEST_BYTES = 64 << 20


def _read_manifest(path: Path) -> dict[str, Any] | None:
    """The manifest in object ``path`` if it is one (a JSON object with the manifest's fields), else None."""
    try:
        if path.stat().st_size > _MAX_MANIFEST_BYTES:
            return None
        with open(path, "rb") as f:
            if f.read(1) != b"{":
                return None
            data = json.loads(b"{" + f.read())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    for k, kind in _MANIFEST_KEYS.items():
        if not isinstance(data.get(k), kind) or (kind is int and isinstance(data.get(k), bool)):
            return None
    if not keys.is_version_id(data["id"]) or data["status"] not in STATUSES:
        return None
    return data


def _media_type(name: str) -> str:
    return MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def _json_bytes(obj: Any, what: str) -> bytes:
    try:
        return (json.dumps(keys.to_plain(obj, ""), sort_keys=True, indent=1, allow_nan=False,
                           ensure_ascii=False) + "\n").encode()
    except StoreError as exc:
        raise PublishError(f"{what}: {exc}") from exc


def _create_schema(db: sqlite3.Connection) -> None:
    for statement in _SCHEMA_SQL.split(";"):
        if statement.strip():
            db.execute(statement)
    db.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))


def _catalog_state(path: Path) -> str:
    """``ok`` (an SQLite file), ``missing``, ``empty`` (0 bytes) or ``unreadable`` (not SQLite)."""
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return "missing"
    except NotADirectoryError:
        return "missing"
    if size == 0:
        return "empty (0 bytes)"
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError:
        return "unreadable"
    return "ok" if head == b"SQLite format 3\x00" else "unreadable (not an SQLite database)"


def _object_files(objects_dir: Path) -> Iterator[Path]:
    """Every object file (``objects/ab/cdef…``), in name order."""
    try:
        subs = sorted(objects_dir.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return
    for sub in subs:
        if sub.is_dir() and len(sub.name) == 2:
            for obj in sorted(sub.iterdir()):
                if obj.is_file() and not obj.name.startswith("."):
                    yield obj


def _count_objects(objects_dir: Path) -> int:
    return sum(1 for _ in _object_files(objects_dir))


def _writable(root: Path, catalog_path: Path) -> bool:
    """Can this process write the store? (A seam: tests replace it, root ignores permission bits.)"""
    if not root.exists():
        return os.access(next((p for p in root.parents if p.exists()), Path("/")), os.W_OK)
    if not os.access(root, os.W_OK):
        return False
    return not catalog_path.exists() or os.access(catalog_path, os.W_OK)


def _connect(path: Path, readonly: bool) -> sqlite3.Connection:
    """The catalog connection; read-only stores open with ``mode=ro`` (``immutable=1`` if even the
    WAL index cannot be created next to it)."""
    if not readonly:
        db = sqlite3.connect(path, isolation_level=None, timeout=30.0)
    else:
        uri = "file:" + urllib.parse.quote(str(path.absolute()))
        db = sqlite3.connect(uri + "?mode=ro", uri=True, isolation_level=None, timeout=30.0)
        try:
            db.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except sqlite3.OperationalError:
            db.close()
            log.info("catalog %s: read-only WAL open failed, opening it as immutable", path)
            db = sqlite3.connect(uri + "?immutable=1", uri=True, isolation_level=None, timeout=30.0)
    db.row_factory = sqlite3.Row
    return db


def _move_into_place(src: Path, dest: Path) -> None:
    """``rename(src, dest)``; across filesystems (EXDEV) copy to a temp file beside ``dest``, fsync it
    and rename that into place, then remove ``src``. ``dest`` is replaced if it exists."""
    try:
        os.replace(src, dest)
        return
    except OSError as exc:
        if exc.errno != errno.EXDEV:
            raise
    log.debug("%s and %s are on different filesystems: copying", src, dest)
    tmp = dest.with_name(f".{dest.name}.copy-{secrets.token_hex(4)}")
    try:
        with open(src, "rb") as fin, open(tmp, "xb") as fout:
            shutil.copyfileobj(fin, fout, _HASH_BLOCK)
            fout.flush()
            os.fsync(fout.fileno())
        os.chmod(tmp, os.stat(src).st_mode & 0o777)
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    src.unlink()


def _count_versions(catalog_path: Path) -> int:
    """Versions in a catalog that opens (0 if it has no tables or cannot be read)."""
    try:
        db = sqlite3.connect("file:" + urllib.parse.quote(str(catalog_path.absolute())) + "?mode=ro", uri=True)
    except sqlite3.DatabaseError:
        return 0
    try:
        if db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'versions'").fetchone():
            return int(db.execute("SELECT count(*) FROM versions").fetchone()[0])
        return 0
    except sqlite3.DatabaseError:
        return 0
    finally:
        db.close()


def _read_journal(path: Path, report: RebuildReport | None = None) -> list[dict[str, Any]]:
    """The events of ``journal.jsonl`` that are well formed (others are noted in ``report.problems``)."""
    required = {"tag": ("name", "version", "ns"), "untag": ("name", "ns"), "rm": ("version", "created_ns", "ns")}
    events: list[dict[str, Any]] = []
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        return events
    for n, line in enumerate(lines, 1):
        try:
            e = json.loads(line)
        except ValueError:
            if report is not None:
                report.problems.append(f"{path.name} line {n}: not JSON (ignored)")
            continue
        if not isinstance(e, dict) or e.get("event") not in required or any(k not in e for k in required[e["event"]]):
            if report is not None:
                report.problems.append(f"{path.name} line {n}: not a tag, untag or rm event (ignored)")
            continue
        events.append(e)
    return events


def _unproven_because(m: Mapping[str, Any], ok_objects: Mapping[str, int]) -> str:
    """Why manifest ``m`` does not prove its version ('' when it does)."""
    try:
        key = keys.cache_key(m["stage"], m["params"], m["inputs"], m["code_version"])
        if keys.key_digest(key) != m["cache_key_sha256"]:
            return "its stage, params, inputs and code version do not hash to its cache_key_sha256"
        if keys.make_version_id(m["stage"], key, m["attempt"], keys.id_prefix(m["id"])) != m["id"]:
            return "its id does not follow from its cache key and attempt"
    except (StoreError, ValueError) as exc:
        return f"its cache key cannot be recomputed: {exc}"
    for a in m["artefacts"]:
        if not isinstance(a, dict) or not all(k in a for k in ("name", "sha256", "size", "media_type")):
            return "its artefact list is malformed"
        if ok_objects.get(a["sha256"]) != a["size"]:
            return f"artefact {a['name']} is missing or damaged (object {str(a['sha256'])[:16]}…)"
    return ""


def _read_table(path: Path, **kwargs: Any) -> pd.DataFrame:
    from workbench.datasets.parquet_io import read_table

    return read_table(path, **kwargs)


def _iso_utc(ns: int) -> str:
    """ISO 8601 of epoch nanoseconds in UTC, with the nanoseconds (what pandas' Timestamp writes)."""
    import datetime

    seconds, frac = divmod(int(ns), 1_000_000_000)
    base = datetime.datetime.fromtimestamp(seconds, tz=datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S")
    if frac:
        base += f".{frac:09d}" if frac % 1000 else f".{frac // 1000:06d}"
    return base + "+00:00"


class _Lazy(Mapping):
    """A read-only mapping whose values are loaded on first access and then kept."""

    def __init__(self, names: Sequence[str], loader: Callable[[str], Any]):
        self._names = list(names)
        self._loader = loader
        self._cache: dict[str, Any] = {}

    def __getitem__(self, name: str) -> Any:
        if name not in self._names:
            raise KeyError(name)
        if name not in self._cache:
            self._cache[name] = self._loader(name)
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __repr__(self) -> str:
        return f"{{{', '.join(repr(n) for n in self._names)}}} (loaded on access)"


@dataclass(frozen=True)
class Artefact:
    name: str
    sha256: str
    size: int
    media_type: str
    path: Path


class Version:
    """A published version, as :meth:`Store.load` returns it.

    ``info``: the catalog row (dict); ``manifest``: ``manifest.json``; ``files``: artefact name →
    path of the immutable object; ``tables`` (``*.parquet``), ``recordings`` (``*.mcap``, each a lazy
    :class:`~workbench.datasets.mcap_io.McapRecording`: topic → DataFrame, decoded per channel) and
    ``json`` (``*.json`` other than the manifest) are keyed by the name without
    its suffix and load on first access, re-hashing the object first when ``verify`` was asked.
    """

    def __init__(self, info: dict[str, Any], artefacts: Sequence[Artefact], verify: bool):
        self.info = info
        self.id: str = info["id"]
        self.stage: str = info["stage"]
        self.status: str = info["status"]
        self.artefacts = {a.name: a for a in artefacts}
        self.files = {a.name: a.path for a in artefacts}
        self._verify = verify
        self._mcap: dict[str, McapData] = {}

        def by_suffix(suffix: str) -> dict[str, str]:
            return {n[: -len(suffix)]: n for n in self.artefacts if n.endswith(suffix) and n != MANIFEST_NAME}

        self._tables = by_suffix(".parquet")
        self._recordings = by_suffix(".mcap")
        self._json = by_suffix(".json")
        self.tables = _Lazy(list(self._tables), lambda k: _read_table(self._checked(self._tables[k]),
                                                                     label=self._label(self._tables[k])))
        self.recordings = _Lazy(list(self._recordings), self._recording)
        self.json = _Lazy(list(self._json), lambda k: self._read_json(self._json[k]))
        self.manifest: dict[str, Any] = self._read_json(MANIFEST_NAME) if MANIFEST_NAME in self.artefacts else {}

    def _label(self, name: str) -> str:
        return f"{self.id}/{name} ({self.artefacts[name].path})"

    def _checked(self, name: str) -> Path:
        a = self.artefacts[name]
        if not a.path.exists():
            raise FormatError(self._label(name), "object file is missing from the store")
        if self._verify:
            digest, size = _hash_file(a.path)
            if digest != a.sha256:
                raise FormatError(self._label(name), f"object changed since it was published "
                                  f"(sha256 {digest[:12]}…, catalog says {a.sha256[:12]}…, {size} bytes)")
        return a.path

    def _read_json(self, name: str) -> Any:
        path = self._checked(name)
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            raise FormatError(self._label(name), f"not valid JSON: {exc}") from exc

    def _recording(self, key: str) -> McapRecording:
        """Recording ``key`` opened and checked; its channels decode one at a time, on access."""
        full = self._recordings[key]
        from workbench.datasets.mcap_io import open_mcap

        return open_mcap(self._checked(full), label=self._label(full))

    def mcap(self, name: str) -> McapData:
        """Everything in recording ``name`` (``name`` with or without ``.mcap``): channels, session, …"""
        key = name[:-5] if name.endswith(".mcap") else name
        if key not in self._recordings:
            raise UnknownArtefactError(self.id, name, sorted(self.artefacts))
        if key not in self._mcap:
            full = self._recordings[key]
            from workbench.datasets.mcap_io import read_mcap

            self._mcap[key] = read_mcap(self._checked(full), label=self._label(full))
        return self._mcap[key]

    def __repr__(self) -> str:
        return f"Version({self.id!r}, stage={self.stage!r}, status={self.status!r}, files={sorted(self.files)})"


@dataclass(frozen=True)
class StoredController:
    """A design version's controller as ``control.TransferFunction`` objects (:meth:`Store.controller`)."""

    id: str
    G: Any
    F: Any
    G_discrete: Any
    F_discrete: Any
    ts_s: float
    units: dict[str, str]


class Draft:
    """A version being written; see :meth:`Store.draft`. ``id`` is known from the start."""

    def __init__(self, store: Store, stage: str, params: Mapping[str, Any], inputs: list[str],
                 code_version: str, key: str, attempt: int, cached: bool = False, prefix: str | None = None):
        self.store = store
        self.stage = stage
        self.params = keys.to_plain(params, "")
        self.inputs = inputs
        self.code_version = code_version
        self.attempt = attempt
        self.cache_key = keys.key_digest(key)
        self.id = keys.make_version_id(stage, key, attempt, prefix)
        self.status = "complete"
        self.reason: str | None = None
        self.manifest: dict[str, Any] = {}
        self.cache_hit = cached  # True: this work is already complete, publishing writes no version
        self.repaired: list[str] = []  # on a cache hit: artefacts whose missing/damaged objects were rewritten
        self.published = False
        self._names: dict[str, str] = {}  # artefact name -> media type
        self._open_recordings: list[McapRecorder] = []
        tmp = store.root / "tmp"
        base = f"draft-{self.id}-{secrets.token_hex(4)}"
        new_lock = tmp / f".new-{base}.lock"
        self._lock_path = tmp / f"{base}.lock"
        self.dir = tmp / base
        self._lock_fd = os.open(new_lock, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(self._lock_fd, fcntl.LOCK_EX)
            os.rename(new_lock, self._lock_path)  # visible to gc only once locked
            self.dir.mkdir()
        except BaseException:
            os.close(self._lock_fd)
            raise
        self._closed = False

    # -- writing -----------------------------------------------------------------------------
    def _claim(self, name: str, suffix: str | None = None, media_type: str | None = None) -> Path:
        if self._closed:
            raise PublishError(f"draft {self.id} is already published or discarded")
        if suffix and not name.endswith(suffix):
            name = name + suffix
        keys.check_artefact_name(name)
        if name == MANIFEST_NAME:
            raise InvalidNameError("artefact name", name, "is reserved (written by publish from d.manifest)")
        if name in self._names:
            raise PublishError(f"draft {self.id} already has an artefact {name!r}")
        self._names[name] = media_type or _media_type(name)
        return self.dir / name

    def new_path(self, name: str, media_type: str | None = None) -> Path:
        """A path in the draft for a file the caller writes itself (e.g. ``fig.savefig(d.new_path(...))``)."""
        return self._claim(name, None, media_type)

    def write_table(self, name: str, df: pd.DataFrame, *, units: Mapping[str, str] | None = None,
                    meta: Mapping[str, Any] | None = None) -> Path:
        """``name.parquet`` from ``df`` (see :func:`workbench.datasets.parquet_io.write_table`)."""
        path = self._claim(name, ".parquet")
        with self._releasing_on_error(path):
            from workbench.datasets.parquet_io import write_table

            return write_table(path, df, units=units, run_id=self.id, stage=self.stage,
                               code_version=self.code_version, meta=meta)

    @contextlib.contextmanager
    def _releasing_on_error(self, path: Path) -> Iterator[None]:
        """A write that fails leaves no artefact behind, so the name can be used again."""
        try:
            yield
        except BaseException:
            self._names.pop(path.name, None)
            path.unlink(missing_ok=True)
            raise

    @contextlib.contextmanager
    def recording(self, name: str, *, session: Mapping[str, Any] | None = None,
                  manifest: Mapping[str, Any] | None = None, **options: Any) -> Iterator[McapRecorder]:
        """``name.mcap``, written through a :class:`McapRecorder` (finished even on an exception).

        The attachment ``manifest.json`` holds the version id, stage, params, inputs and code
        version, updated with ``manifest``.
        """
        path = self._claim(name, ".mcap")
        head = {"id": self.id, "stage": self.stage, "params": self.params, "inputs": self.inputs,
                "code_version": self.code_version, "attempt": self.attempt}
        head.update(dict(manifest or {}))
        session = {"version_id": self.id, "stage": self.stage, **dict(session or {})}
        from workbench.datasets.mcap_io import McapRecorder

        rec = McapRecorder(path, session=session, manifest=head, **options)
        self._open_recordings.append(rec)
        try:
            yield rec
        finally:
            rec.close()
            self._open_recordings.remove(rec)

    def write_json(self, name: str, obj: Any) -> Path:
        """``name.json``: sorted keys, NaN/inf refused, numpy and dataclasses accepted."""
        path = self._claim(name, ".json")
        with self._releasing_on_error(path):
            path.write_bytes(_json_bytes(obj, f"{self.id}/{path.name}"))
        return path

    def write_bytes(self, name: str, data: bytes, media_type: str | None = None) -> Path:
        path = self._claim(name, None, media_type)
        with self._releasing_on_error(path):
            path.write_bytes(bytes(data))
        return path

    def add_file(self, name: str, source: Path | str, media_type: str | None = None) -> Path:
        """Copy ``source`` into the draft as artefact ``name``."""
        source = Path(source)
        if not source.is_file():
            raise PublishError(f"draft {self.id}: {source} is not a file")
        path = self._claim(name, None, media_type)
        with self._releasing_on_error(path):
            shutil.copyfile(source, path)
        return path

    # -- ending ------------------------------------------------------------------------------
    def publish(self) -> str:
        """Make the version visible (or find it already is: ``cache_hit``); returns the id.

        The draft is closed afterwards whatever happens: a publish that fails discards it.
        """
        if self._closed:
            raise PublishError(f"draft {self.id} is already published or discarded")
        if self.status not in STATUSES:
            raise PublishError(f"draft {self.id}: status must be one of {STATUSES}, got {self.status!r}")
        if self._open_recordings:
            raise PublishError(f"draft {self.id}: recording still open")
        try:
            new_id = self.store._publish(self)
        finally:
            self._close()
        self.published = True
        return new_id

    def discard(self) -> None:
        """Throw the draft away (nothing becomes visible)."""
        if not self._closed:
            self._close()

    def _close(self) -> None:
        self._closed = True
        shutil.rmtree(self.dir, ignore_errors=True)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self._lock_path)
        os.close(self._lock_fd)

    def __enter__(self) -> Draft:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        if self._closed:  # published or discarded inside the block (or a publish failed)
            return
        if exc_type is None:
            self.publish()
        else:
            log.info("discarding draft %s after %s", self.id, exc_type.__name__)
            self.discard()

    def __repr__(self) -> str:
        return f"Draft({self.id!r}, stage={self.stage!r}, files={sorted(self._names)})"


@dataclass
class VerifyReport:
    """What :meth:`Store.verify` checked and every problem found (``ok`` when there is none)."""

    n_versions: int = 0
    n_artefacts: int = 0
    n_bytes: int = 0
    problems: list[dict[str, str]] = field(default_factory=list)
    unreferenced: list[str] = field(default_factory=list)  # object digests no version references
    lost_versions: list[str] = field(default_factory=list)  # ids whose manifest is unreferenced

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "n_versions": self.n_versions, "n_artefacts": self.n_artefacts,
                "n_bytes": self.n_bytes, "problems": list(self.problems),
                "unreferenced": list(self.unreferenced), "lost_versions": list(self.lost_versions)}


@dataclass
class GcReport:
    """What :meth:`Store.gc` removed (or would remove, with ``dry_run``)."""

    dry_run: bool
    objects: list[str] = field(default_factory=list)
    temp: list[str] = field(default_factory=list)
    n_bytes: int = 0
    n_objects_total: int = 0  # objects in the store before gc

    def as_dict(self) -> dict[str, Any]:
        return {"dry_run": self.dry_run, "objects": list(self.objects), "temp": list(self.temp),
                "n_bytes": self.n_bytes, "n_objects_total": self.n_objects_total}


@dataclass
class RemoveReport:
    """What :meth:`Store.remove` removed (or would, with ``dry_run``): ids dependents first, tags."""

    dry_run: bool
    versions: list[str] = field(default_factory=list)
    tags: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"dry_run": self.dry_run, "versions": list(self.versions), "tags": list(self.tags)}


@dataclass
class RebuildReport:
    """What :meth:`Store.rebuild` recovered and what it could not prove."""

    n_objects: int = 0
    versions: list[str] = field(default_factory=list)  # recovered, oldest first
    unproven: list[dict[str, str]] = field(default_factory=list)  # id, manifest (object), why
    damaged: list[dict[str, str]] = field(default_factory=list)  # object, problem
    removed: list[str] = field(default_factory=list)  # manifests of versions removed with rm
    tags: dict[str, str] = field(default_factory=dict)
    tags_lost: dict[str, str] = field(default_factory=dict)  # journalled tags on unrecovered versions
    moved_aside: list[str] = field(default_factory=list)  # the old catalog files, renamed
    problems: list[str] = field(default_factory=list)  # journal lines that were ignored
    n_unreferenced: int = 0  # objects no recovered version references (gc would remove them)

    @property
    def ok(self) -> bool:
        return not (self.unproven or self.damaged or self.tags_lost or self.problems)

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "n_objects": self.n_objects, "versions": list(self.versions),
                "unproven": list(self.unproven), "damaged": list(self.damaged), "removed": list(self.removed),
                "tags": dict(self.tags), "tags_lost": dict(self.tags_lost),
                "moved_aside": list(self.moved_aside), "problems": list(self.problems),
                "n_unreferenced": self.n_unreferenced}


@dataclass(frozen=True)
class ExportReport:
    """What :meth:`Store.export_file` wrote: which artefact of which version, where, and its digest."""

    version_id: str
    name: str
    path: str
    size: int
    sha256: str
    media_type: str

    def as_dict(self) -> dict[str, Any]:
        return {"version_id": self.version_id, "name": self.name, "path": self.path, "size": self.size,
                "sha256": self.sha256, "media_type": self.media_type}


class Store:
    """The artefact store at ``root``.

    ``create=True`` (the default, also :meth:`create`) makes the folders and catalog when there is
    no store yet; ``create=False`` (:meth:`open`) raises :class:`NoStoreError` instead and creates
    nothing. ``stage_prefixes`` (stage name → id prefix, e.g. ``{"acquire": "acq"}``) are the
    caller's short prefixes for stages this store has no versions of yet (default: the stage name).

    >>> store = Store(tmp_path)                                          # doctest: +SKIP
    >>> with store.draft("acquire", {"stiffness_n_per_m": 1e5}, [], "0.1.0") as d:
    ...     d.write_table("samples", df, units={"force_n": "N"})
    >>> store.load(d.id).tables["samples"]

    Raises :class:`SchemaVersionError` for a catalog written by a newer schema and
    :class:`CatalogLostError` for a missing, empty or unreadable catalog beside stored objects.
    """

    def __init__(self, root: Path | str, *, create: bool = True,
                 stage_prefixes: Mapping[str, str] | None = None):
        self.root = Path(root)
        self.objects_dir = self.root / "objects"
        self.tmp_dir = self.root / "tmp"
        self.catalog_path = self.root / CATALOG_NAME
        self.journal_path = self.root / JOURNAL_NAME
        self._create = create
        self.stage_prefixes: dict[str, str] = {
            keys.check_stage(k): keys.check_prefix(v) for k, v in dict(stage_prefixes or {}).items()}
        state = _catalog_state(self.catalog_path)
        if state != "ok":
            n_objects = _count_objects(self.objects_dir)
            if n_objects:
                raise CatalogLostError(self.catalog_path, state, n_objects)
            if state.startswith("unreadable"):
                raise StoreError(f"catalog {self.catalog_path} cannot be opened: it is not an SQLite "
                                 "database (and objects/ is empty: nothing to rebuild from)")
            if not create:
                raise NoStoreError(self.root, _NO_STORE_HINT)
        self.readonly = not _writable(self.root, self.catalog_path)
        if self.readonly and state != "ok":
            raise StoreError(f"cannot create the store at {self.root}: the folder is not writable")
        if not self.readonly:
            try:
                for d in (self.root, self.objects_dir, self.tmp_dir):
                    d.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise StoreError(f"cannot create the store at {self.root}: {exc.strerror or exc}") from exc
        try:
            self._db = _connect(self.catalog_path, self.readonly)
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"catalog {self.catalog_path} cannot be opened: {exc}") from exc
        try:
            if not self.readonly:
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=FULL")
            self._db.execute("PRAGMA foreign_keys=ON")
            self._catalog_inode: int | None = None
            self._init_schema()
            self._catalog_inode = os.stat(self.catalog_path).st_ino
        except sqlite3.DatabaseError as exc:
            self._db.close()
            if isinstance(exc, sqlite3.OperationalError) and "locked" in str(exc):
                raise StoreError(f"catalog {self.catalog_path} is locked by another process") from exc
            raise StoreError(f"catalog {self.catalog_path} cannot be opened: {exc}") from exc
        except BaseException:
            self._db.close()
            raise

    @classmethod
    def open(cls, root: Path | str, *, stage_prefixes: Mapping[str, str] | None = None) -> Store:
        """An existing store; raises :class:`NoStoreError` (and creates nothing) when there is none."""
        return cls(root, create=False, stage_prefixes=stage_prefixes)

    @classmethod
    def create(cls, root: Path | str, *, stage_prefixes: Mapping[str, str] | None = None) -> Store:
        """The store at ``root``, created (folders and catalog) if there is none yet."""
        return cls(root, create=True, stage_prefixes=stage_prefixes)

    def _init_schema(self) -> None:
        has_meta = self._db.execute(
            "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'").fetchone()
        if has_meta:
            self._check_schema_version()
            return
        n_objects = _count_objects(self.objects_dir)
        if n_objects:
            raise CatalogLostError(self.catalog_path, "empty (it has no tables)", n_objects)
        if not self._create:
            raise NoStoreError(self.root, _NO_STORE_HINT)
        if self.readonly:
            raise StoreError(f"cannot create the store at {self.root}: the folder is not writable")
        with self._transaction():
            _create_schema(self._db)
        self._check_schema_version()

    def _check_schema_version(self) -> None:
        row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        found = None if row is None else row["value"]
        try:
            number = int(str(found)) if found is not None else 0
        except ValueError:
            raise SchemaVersionError(self.catalog_path, found, SCHEMA_VERSION) from None
        if number > SCHEMA_VERSION:
            raise SchemaVersionError(self.catalog_path, number, SCHEMA_VERSION)
        if number < 1:
            raise SchemaVersionError(self.catalog_path, number, SCHEMA_VERSION)

    def _require_writable(self, what: str) -> None:
        if self.readonly:
            raise ReadOnlyStoreError(self.root, what)

    def _check_catalog_in_place(self) -> None:
        """Refuse to go on when the catalog file was deleted or replaced since this store opened it."""
        try:
            inode = os.stat(self.catalog_path).st_ino
        except FileNotFoundError:
            inode = -1
        if inode != self._catalog_inode or _catalog_state(self.catalog_path) != "ok":
            raise CatalogLostError(self.catalog_path, "missing or replaced since the store was opened",
                                   _count_objects(self.objects_dir))

    @contextlib.contextmanager
    def _transaction(self, what: str = "write the catalog") -> Iterator[sqlite3.Connection]:
        self._require_writable(what)
        self._db.execute("BEGIN IMMEDIATE")
        try:
            if self._catalog_inode is not None:
                self._check_catalog_in_place()
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({str(self.root)!r}{', readonly' if self.readonly else ''})"

    def prefix(self, stage: str) -> str:
        """The id prefix of ``stage`` in this store: the prefix its versions already have, else the
        one registered through ``stage_prefixes``, else the stage name (so ids never change)."""
        keys.check_stage(stage)
        row = self._db.execute("SELECT id FROM versions WHERE stage = ? ORDER BY rowid LIMIT 1",
                               (stage,)).fetchone()
        if row is not None:
            return keys.id_prefix(row["id"])
        return keys.stage_prefix(stage, self.stage_prefixes)

    def _known_prefixes(self) -> list[str]:
        found = {keys.id_prefix(r[0]) for r in self._db.execute(
            "SELECT min(id) FROM versions GROUP BY stage")}
        return sorted(found | set(self.stage_prefixes.values()))

    # -- keys and cache ----------------------------------------------------------------------
    def _key(self, stage: str, params: Mapping[str, Any], inputs: Sequence[str],
             code_version: str) -> tuple[str, list[str]]:
        if isinstance(inputs, str):
            raise TypeError("inputs must be a sequence of version references, not a str")
        resolved = [self.resolve(ref) for ref in inputs]
        return keys.cache_key(stage, params, resolved, code_version), resolved

    def _attempts(self, digest: str) -> list[sqlite3.Row]:
        return self._db.execute(
            "SELECT id, attempt, status FROM versions WHERE cache_key = ? ORDER BY attempt", (digest,)
        ).fetchall()

    def version_id(self, stage: str, params: Mapping[str, Any], inputs: Sequence[str] = (),
                   code_version: str = "0") -> str:
        """The id this work has (if complete) or would get if published now; writes nothing.

        ``inputs`` are references (ids, prefixes, tags, ``latest:<stage>``), resolved to full ids
        before they enter the key, in the order given.
        """
        key, _ = self._key(stage, params, inputs, code_version)
        return keys.make_version_id(stage, key, self._next_attempt(keys.key_digest(key)), self.prefix(stage))

    def _next_attempt(self, digest: str) -> int:
        rows = self._attempts(digest)
        for row in rows:
            if row["status"] == "complete":
                return int(row["attempt"])
        if not rows:
            return 0
        return int(rows[-1]["attempt"]) + 1

    def find_cached(self, stage: str, params: Mapping[str, Any], inputs: Sequence[str] = (),
                    code_version: str = "0") -> str | None:
        """The id of a ``complete`` version of exactly this work, or None."""
        key, _ = self._key(stage, params, inputs, code_version)
        row = self._db.execute(
            "SELECT id FROM versions WHERE cache_key = ? AND status = 'complete' ORDER BY attempt LIMIT 1",
            (keys.key_digest(key),)).fetchone()
        return None if row is None else row["id"]

    def draft(self, stage: str, params: Mapping[str, Any], inputs: Sequence[str] = (),
              code_version: str = "0") -> Draft:
        """A staging area for one version; publishing happens when its ``with`` block ends normally.

        An exception inside the block discards the draft. If the same work is already complete the
        draft's id is that version's and publishing is a cache hit (``d.cache_hit``): nothing is
        written. Set ``d.status = "aborted"`` / ``"incomplete"`` and ``d.reason`` to keep the data
        of a run that did not finish; a later draft of the same work then gets a new id.
        """
        key, resolved = self._key(stage, params, inputs, code_version)
        digest = keys.key_digest(key)
        attempt = self._next_attempt(digest)
        cached = any(r["status"] == "complete" for r in self._attempts(digest))
        self._require_writable(f"publish a {stage} version")
        return Draft(self, stage, params, resolved, code_version, key, attempt, cached, self.prefix(stage))

    def _publish(self, d: Draft) -> str:
        created_ns = time.time_ns()
        entries: list[tuple[str, str, int, str]] = []
        for name, media_type in sorted(d._names.items()):
            path = d.dir / name
            if not path.is_file():
                raise PublishError(f"draft {d.id}: artefact {name!r} was claimed but never written")
            digest, size = _hash_and_fsync(path)
            entries.append((name, digest, size, media_type))
        manifest = {
            "id": d.id, "stage": d.stage, "params": d.params, "inputs": d.inputs,
            "code_version": d.code_version, "cache_key_sha256": d.cache_key, "attempt": d.attempt, "status": d.status, "reason": d.reason,
            "created_ns": created_ns,
            "artefacts": [{"name": n, "sha256": h, "size": s, "media_type": m} for n, h, s, m in entries],
        }
        overlap = sorted(set(d.manifest) & set(manifest))
        if overlap:
            raise PublishError(f"draft {d.id}: manifest keys {overlap} are reserved")
        manifest.update(keys.to_plain(d.manifest, "", nonfinite="null"))
        (d.dir / MANIFEST_NAME).write_bytes(_json_bytes(manifest, f"{d.id}/{MANIFEST_NAME}"))
        digest, size = _hash_and_fsync(d.dir / MANIFEST_NAME)
        entries.append((MANIFEST_NAME, digest, size, "application/json"))
        _fsync_dir(d.dir)
        _phase("files-synced")
        with self._transaction() as db:
            existing = db.execute(
                "SELECT id, status FROM versions WHERE id = ? OR (cache_key = ? AND status = 'complete') "
                "ORDER BY status = 'complete' DESC", (d.id, d.cache_key)).fetchone()
            if existing is not None:
                if existing["status"] == "complete":
                    d.cache_hit = True
                    d.id = existing["id"]
                    self._repair(d, entries)
                    if not d.repaired:
                        log.info("%s is already complete: cache hit, nothing written", d.id)
                    return d.id
                raise PublishError(f"version {d.id} was published by another process meanwhile "
                                   f"(status {existing['status']}); run again for a new attempt")
            touched: set[Path] = set()
            for name, digest, size, _media in entries:
                dest = self._object_path(digest)
                if dest.exists():
                    if _object_ok(dest, digest, size):
                        continue
                    log.warning("object %s (%s of %s) was damaged: rewritten", digest[:16], name, d.id)
                    d.repaired.append(name)
                self._place(d.dir / name, dest, touched)
            for folder in sorted(touched):
                _fsync_dir(folder)
            _phase("objects-in-place")
            db.execute(
                "INSERT INTO versions (id, stage, cache_key, attempt, params, code_version, status, reason, "
                "created_ns) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (d.id, d.stage, d.cache_key, d.attempt, keys.canonical_json(d.params), d.code_version,
                 d.status, d.reason, created_ns))
            db.executemany(
                "INSERT INTO artefacts (version_id, name, sha256, size, media_type) VALUES (?, ?, ?, ?, ?)",
                [(d.id, n, h, s, m) for n, h, s, m in entries])
            db.executemany("INSERT INTO lineage (version_id, position, input_id) VALUES (?, ?, ?)",
                           [(d.id, i, ref) for i, ref in enumerate(d.inputs)])
            _phase("rows-inserted")
        _phase("committed")
        log.info("published %s (%s, %d artefacts)", d.id, d.status, len(entries))
        return d.id

    def _object_path(self, digest: str) -> Path:
        return self.objects_dir / digest[:2] / digest[2:]

    def _place(self, src: Path, dest: Path, touched: set[Path]) -> None:
        """Move a hashed, fsynced draft file into ``objects/`` as a read-only object."""
        if not dest.parent.exists():
            dest.parent.mkdir()
            touched.add(self.objects_dir)
        os.chmod(src, stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
        _move_into_place(src, dest)
        touched.add(dest.parent)

    def _repair(self, d: Draft, entries: Sequence[tuple[str, str, int, str]]) -> None:
        """On a cache hit: re-hash the objects of version ``d.id`` and rewrite each missing or damaged
        one from the draft's file with the same sha256 (``d.repaired`` lists them); raise
        :class:`PublishError` naming what this draft cannot rewrite (after rewriting the rest)."""
        source = {digest: name for name, digest, _s, _m in entries}
        touched: set[Path] = set()
        unrepaired: list[str] = []
        for a in self._artefacts(d.id):
            if a.path.is_file() and _object_ok(a.path, a.sha256, a.size):
                continue
            name = source.get(a.sha256)
            src = None if name is None else d.dir / name
            if src is None or not src.exists():
                if src is None or not (a.path.is_file() and _object_ok(a.path, a.sha256, a.size)):
                    unrepaired.append(a.name)
                continue
            self._place(src, a.path, touched)
            d.repaired.append(a.name)
        for folder in sorted(touched):
            _fsync_dir(folder)
        if d.repaired:
            log.warning("repaired %s: rewrote the missing or damaged object(s) of %s",
                        d.id, ", ".join(d.repaired))
        if unrepaired:
            why = ("manifest.json records the first publish and cannot be recomputed"
                   if unrepaired == [MANIFEST_NAME] else
                   "this run produced different bytes for them")
            raise PublishError(
                f"version {d.id} has missing or damaged objects this publish cannot rewrite: "
                f"{', '.join(unrepaired)} ({why}); remove the version with `workbench rm {d.id}` "
                "(add --cascade for what was made from it) and run the stage again")

    # -- references --------------------------------------------------------------------------
    def resolve(self, ref: str) -> str:
        """Full id for a full id, a unique id prefix, a tag, or ``latest:<stage>``.

        Raises :class:`UnknownIdError` / :class:`AmbiguousIdError` (one line listing candidates) and
        :class:`InvalidNameError` for a reference with a path separator, '..' or a control character.
        """
        keys.check_ref(ref)
        db = self._db
        if ref.startswith("latest:"):
            stage = keys.check_stage(ref[len("latest:"):])
            found = self._latest(stage)
            if found is None:
                stages = [r[0] for r in db.execute(
                    "SELECT DISTINCT stage FROM versions WHERE status = 'complete' ORDER BY stage")]
                raise UnknownIdError(ref, [f"latest:{s}" for s in stages])
            return found
        row = db.execute("SELECT id FROM versions WHERE id = ?", (ref,)).fetchone()
        if row is not None:
            return row["id"]
        row = db.execute("SELECT version_id FROM tags WHERE name = ?", (ref,)).fetchone()
        if row is not None:
            return row["version_id"]
        matches = [r[0] for r in db.execute(
            "SELECT id FROM versions WHERE substr(id, 1, ?) = ? ORDER BY id", (len(ref), ref))]
        if len(matches) == 1:
            return matches[0]
        if matches:
            raise AmbiguousIdError(ref, matches)
        raise UnknownIdError(ref, self._candidates(ref))

    def _candidates(self, ref: str) -> list[str]:
        ids = [r[0] for r in self._db.execute("SELECT id FROM versions ORDER BY created_ns DESC, rowid DESC")]
        tags = [r[0] for r in self._db.execute("SELECT name FROM tags ORDER BY name")]
        close = difflib.get_close_matches(ref, ids + tags, n=8, cutoff=0.5)
        return close or (tags + ids)[:8]

    def _latest(self, stage: str) -> str | None:
        row = self._db.execute(
            "SELECT id FROM versions WHERE stage = ? AND status = 'complete' "
            "ORDER BY created_ns DESC, rowid DESC LIMIT 1", (stage,)).fetchone()
        return None if row is None else row["id"]

    # -- tags --------------------------------------------------------------------------------
    def tag(self, ref: str, name: str, *, move: bool = False) -> str:
        """Point tag ``name`` at ``ref``; an existing tag elsewhere is moved only with ``move=True``.

        Refused (:class:`InvalidNameError`): names with controls or bidirectional controls, names
        shaped like an id, starting like an id of a known stage prefix, or a prefix of an existing id.
        Tags are also recorded in ``journal.jsonl`` so that :meth:`rebuild` can restore them.
        """
        keys.check_tag(name, self._known_prefixes())
        clash = self._db.execute("SELECT id FROM versions WHERE substr(id, 1, ?) = ? ORDER BY id LIMIT 1",
                                 (len(name), name)).fetchone()
        if clash is not None:
            raise InvalidNameError("tag", name, f"is a prefix of the version id {clash['id']} "
                                   "(a tag must not shadow an id prefix)")
        vid = self.resolve(ref)
        with self._transaction("tag a version") as db:
            row = db.execute("SELECT version_id FROM tags WHERE name = ?", (name,)).fetchone()
            if row is not None and row["version_id"] != vid and not move:
                raise PublishError(f"tag {name!r} already points to {row['version_id']}; "
                                   "move it explicitly (move=True, CLI --move)")
            now = time.time_ns()
            db.execute("INSERT INTO tags (name, version_id, created_ns) VALUES (?, ?, ?) "
                       "ON CONFLICT (name) DO UPDATE SET version_id = excluded.version_id, "
                       "created_ns = excluded.created_ns", (name, vid, now))
        self._journal({"event": "tag", "name": name, "version": vid, "ns": now})
        return vid

    def untag(self, name: str) -> None:
        keys.check_tag(name)
        with self._transaction("remove a tag") as db:
            if db.execute("DELETE FROM tags WHERE name = ?", (name,)).rowcount == 0:
                raise UnknownIdError(name, [r[0] for r in db.execute("SELECT name FROM tags ORDER BY name")])
        self._journal({"event": "untag", "name": name, "ns": time.time_ns()})

    def _journal(self, event: Mapping[str, Any]) -> None:
        """Append one event (tag, untag, rm) to ``journal.jsonl`` and fsync it.

        Written after the catalog commit: a crash in between loses the event for :meth:`rebuild`
        (a tag not restored, a removed version restored), never the data.
        """
        line = json.dumps(dict(event), sort_keys=True, ensure_ascii=True) + "\n"
        fd = os.open(self.journal_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            os.write(fd, line.encode())
            os.fsync(fd)
        finally:
            os.close(fd)

    def tags(self) -> dict[str, str]:
        """Tag name → version id, plus ``latest:<stage>`` → newest complete version of each stage."""
        out = {r["name"]: r["version_id"] for r in self._db.execute("SELECT name, version_id FROM tags ORDER BY name")}
        for (stage,) in self._db.execute("SELECT DISTINCT stage FROM versions ORDER BY stage").fetchall():
            latest = self._latest(stage)
            if latest is not None:
                out[f"latest:{stage}"] = latest
        return out

    # -- reading -----------------------------------------------------------------------------
    def catalog(self, stage: str | None = None) -> pd.DataFrame:
        import pandas as pd

        """One row per version, oldest first: stage, id, created (UTC), status, reason, code_version,
        attempt, params (dict), inputs (list of ids), tags (list), latest (bool), n_artefacts, size_bytes."""
        where = ""
        args_t: tuple[str, ...] = ()
        if stage is not None:
            keys.check_stage(stage)
            where, args_t = "WHERE v.stage = ?", (stage,)
        rows = self._db.execute(_CATALOG_SQL.format(where=where), args_t).fetchall()
        columns = ["stage", "id", "created_ns", "status", "reason", "code_version", "attempt", "params",
                   "inputs", "tags", "n_artefacts", "size_bytes"]
        df = pd.DataFrame([tuple(r) for r in rows], columns=columns)
        loads = json.loads
        df["params"] = [loads(p) for p in df["params"]]
        df["inputs"] = [loads(p) for p in df["inputs"]]
        df["tags"] = [loads(p) for p in df["tags"]]
        df["created_ns"] = df["created_ns"].astype("int64")
        df.insert(2, "created", pd.to_datetime(df["created_ns"], unit="ns", utc=True))
        complete = df[df["status"] == "complete"]
        df["latest"] = df["id"].isin(set(complete.groupby("stage")["id"].last()))  # rows are oldest first
        return df

    def _row(self, vid: str) -> dict[str, Any]:
        row = self._db.execute(_CATALOG_SQL.format(where="WHERE v.id = ?"), (vid,)).fetchone()
        info = dict(row)
        for k in ("params", "inputs", "tags"):
            info[k] = json.loads(info[k])
        info["created"] = _iso_utc(info["created_ns"])
        info["latest"] = self._latest(info["stage"]) == vid
        return info

    def _artefacts(self, vid: str) -> list[Artefact]:
        return [Artefact(r["name"], r["sha256"], r["size"], r["media_type"], self._object_path(r["sha256"]))
                for r in self._db.execute(
                    "SELECT name, sha256, size, media_type FROM artefacts WHERE version_id = ? ORDER BY name",
                    (vid,))]

    def load(self, ref: str, *, verify: bool = True) -> Version:
        """The version ``ref`` (see :meth:`resolve`) with lazily loaded tables, recordings and JSON."""
        vid = self.resolve(ref)
        return Version(self._row(vid), self._artefacts(vid), verify)

    def controller(self, ref: str) -> StoredController:
        """The controller of a design version ``ref`` (its ``controller.json``) as python-control
        transfer functions: ``G``, ``F`` continuous (s), ``G_discrete``, ``F_discrete`` in z at
        ``ts_s`` (the coefficients a rig runs); ``F``/``F_discrete`` are None without a prefilter.
        Units: G from force error in N to duty, F unit-free. Raises :class:`FormatError` for a
        version without a controller.json (not a design version)."""
        import control  # python-control only here: the store itself does not need it

        v = self.load(ref)
        if "controller" not in v.json:
            raise FormatError(f"{v.id}/controller.json", f"missing (a {v.info['stage']} version): give a design version")
        cj = v.json["controller"]
        try:
            ts = float(cj["ts_s"])
            tfs: dict[str, Any] = {}
            for part in ("G", "F"):
                if part not in cj:
                    tfs[part] = tfs[part + "_discrete"] = None
                    continue
                cont, disc = cj[part]["continuous"], cj[part]["discrete"]
                tfs[part] = control.tf(list(cont["num"]), list(cont["den"]))
                tfs[part + "_discrete"] = control.tf(list(disc["b"]), list(disc["a"]), float(disc["ts_s"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise FormatError(f"{v.id}/controller.json", f"not in the design stage's form ({exc!r})") from None
        return StoredController(id=v.id, ts_s=ts, units=dict(cj.get("units", {})), **tfs)

    def artefact_path(self, ref: str, name: str) -> Path:
        """Path of the immutable object holding artefact ``name`` of ``ref`` (do not write to it)."""
        vid = self.resolve(ref)
        for a in self._artefacts(vid):
            if a.name == name:
                return a.path
        raise UnknownArtefactError(vid, name, [a.name for a in self._artefacts(vid)])

    def exportable(self, ref: str) -> list[str]:
        """The names :meth:`export_file` accepts for ``ref``: every artefact, and ``<name>.layout``
        (its Foxglove layout) for every recording ``<name>.mcap``."""
        names = [a.name for a in self._artefacts(self.resolve(ref))]
        return sorted(names + [n[:-5] + LAYOUT_SUFFIX for n in names if n.endswith(".mcap")])

    def export_file(self, ref: str, name: str, dest: Path | str, *, overwrite: bool = False) -> ExportReport:
        """Write artefact ``name`` of ``ref`` to ``dest`` (a file, or a folder to write it into under
        its own name) and return what was written.

        ``name`` is an artefact's name (``recording.mcap``), or the name without its extension when
        that is unique (``recording``, ``models``), or ``<recording>.layout`` for the Foxglove layout
        attached to a recording (written as ``<recording>.layout.json``). A ``dest`` without an
        extension gets the artefact's; one with a different extension is refused
        (:class:`ExportError`), as is an existing file unless ``overwrite``. The bytes are checked
        against the catalog's sha256 on the way (:class:`FormatError` if the object changed); an
        unknown ``name`` raises :class:`UnknownArtefactError` listing :meth:`exportable`.
        """
        vid = self.resolve(ref)
        arts = {a.name: a for a in self._artefacts(vid)}
        available = self.exportable(vid)
        layout = name.endswith(LAYOUT_SUFFIX) and name[: -len(LAYOUT_SUFFIX)] + ".mcap" in arts
        if layout:  # the layout attached to this recording
            src = arts[name[: -len(LAYOUT_SUFFIX)] + ".mcap"]
            file_name, media_type = name + ".json", "application/json"
        else:
            stems = [n for n in arts if Path(n).stem == name or n.split(".", 1)[0] == name]
            found = arts.get(name) or (arts[stems[0]] if len(stems) == 1 else None)
            if found is None:
                raise UnknownArtefactError(vid, name, available)
            src, file_name, media_type = found, found.name, found.media_type
        label = f"{vid}/{src.name} ({src.path})"
        target = Path(dest)
        if target.is_dir() or str(dest).endswith(os.sep):
            target = target / file_name
        want = Path(file_name).suffix
        if want and not target.suffix:
            target = target.with_name(target.name + want)
        elif want and target.suffix.lower() != want.lower():
            raise ExportError(f"{target}: {file_name} is a {want} file; give a path ending in {want} "
                              "(or a folder)")
        if target.exists() and not overwrite:
            raise ExportError(f"{target} exists: not overwritten (overwrite=True, CLI --force, replaces it)")
        target.parent.mkdir(parents=True, exist_ok=True)
        data: bytes | None = None  # the layout; an artefact is copied from its object
        if layout:
            from workbench.datasets.mcap_io import LAYOUT_ATTACHMENT, open_mcap

            if not src.path.exists():
                raise FormatError(label, "object file is missing from the store")
            if _hash_file(src.path)[0] != src.sha256:
                raise FormatError(label, "object changed since it was published")
            data = open_mcap(src.path, label=label).attachments.get(LAYOUT_ATTACHMENT)
            if data is None:
                raise UnknownArtefactError(vid, name, [n for n in available if not n.endswith(LAYOUT_SUFFIX)])
            digest = hashlib.sha256(data).hexdigest()
        else:
            digest = src.sha256
            if not src.path.exists():
                raise FormatError(label, "object file is missing from the store")
        tmp = target.with_name(f".{target.name}.export-{secrets.token_hex(4)}")
        try:
            with open(tmp, "xb") as out:
                if data is not None:
                    out.write(data)
                else:
                    h = hashlib.sha256()
                    with open(src.path, "rb") as f:
                        while block := f.read(_HASH_BLOCK):
                            h.update(block)
                            out.write(block)
                    if h.hexdigest() != src.sha256:
                        raise FormatError(label, f"object changed since it was published (sha256 "
                                          f"{h.hexdigest()[:12]}…, catalog says {src.sha256[:12]}…)")
                out.flush()
                os.fsync(out.fileno())
            if overwrite:
                os.replace(tmp, target)
            else:
                try:
                    os.link(tmp, target)  # never replaces a file that appeared meanwhile
                except FileExistsError:
                    raise ExportError(f"{target} exists: not overwritten (overwrite=True, CLI --force, "
                                      "replaces it)") from None
                except OSError:  # a filesystem without hard links
                    if target.exists():
                        raise ExportError(f"{target} exists: not overwritten") from None
                    os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
        log.info("exported %s/%s to %s", vid, name, target)
        return ExportReport(vid, name if layout else file_name, str(target), target.stat().st_size, digest,
                            media_type)

    def show(self, ref: str) -> dict[str, Any]:
        """Catalog row, artefacts (name, sha256, size, media type, path) and the manifest, as a dict."""
        vid = self.resolve(ref)
        info = self._row(vid)
        info["artefacts"] = [{"name": a.name, "sha256": a.sha256, "size": a.size, "media_type": a.media_type,
                              "path": str(a.path)} for a in self._artefacts(vid)]
        info["used_by"] = [r[0] for r in self._db.execute(
            "SELECT DISTINCT version_id FROM lineage WHERE input_id = ? ORDER BY version_id", (vid,))]
        return info

    def lineage(self, ref: str) -> pd.DataFrame:
        import pandas as pd

        """``ref`` (depth 0) and all its ancestors (depth = shortest path), each with its inputs."""
        vid = self.resolve(ref)
        depth = {vid: 0}
        inputs: dict[str, list[str]] = {}
        frontier = [vid]
        while frontier:
            nxt = []
            for node in frontier:
                ins = [r[0] for r in self._db.execute(
                    "SELECT input_id FROM lineage WHERE version_id = ? ORDER BY position", (node,))]
                inputs[node] = ins
                for parent in ins:
                    if parent not in depth:
                        depth[parent] = depth[node] + 1
                        nxt.append(parent)
            frontier = nxt
        rows = []
        for node, d in depth.items():
            r = self._db.execute("SELECT stage, status, created_ns FROM versions WHERE id = ?", (node,)).fetchone()
            rows.append({"id": node, "stage": r["stage"], "status": r["status"],
                         "created": pd.Timestamp(r["created_ns"], unit="ns", tz="UTC"), "depth": d,
                         "inputs": inputs.get(node, [])})
        return pd.DataFrame(rows, columns=["id", "stage", "status", "created", "depth", "inputs"])

    # -- maintenance -------------------------------------------------------------------------
    def verify(self, ref: str | None = None) -> VerifyReport:
        """Re-hash the objects of ``ref`` (or of every version) and check the catalog.

        Problems (missing object, changed size or bytes, catalog damage) are listed in the report;
        nothing is raised for them and nothing is repaired. For the whole store, objects no version
        references are listed in ``unreferenced`` (what :meth:`gc` would remove), and those among
        them that are the manifest of a version the catalog does not have in ``lost_versions``.
        """
        report = VerifyReport()
        if ref is None:
            result = [r[0] for r in self._db.execute("PRAGMA integrity_check")]
            if result != ["ok"]:
                report.problems.append({"version": "", "artefact": "", "object": str(self.catalog_path),
                                        "problem": "sqlite integrity_check: " + "; ".join(result)})
            for r in self._db.execute("PRAGMA foreign_key_check"):
                report.problems.append({"version": "", "artefact": "", "object": str(self.catalog_path),
                                        "problem": f"dangling reference in table {r[0]} (row {r[1]})"})
            vids = [r[0] for r in self._db.execute("SELECT id FROM versions ORDER BY created_ns, rowid")]
        else:
            vids = [self.resolve(ref)]
        for vid in vids:
            report.n_versions += 1
            for a in self._artefacts(vid):
                report.n_artefacts += 1
                where = {"version": vid, "artefact": a.name, "object": str(a.path)}
                if not a.path.is_file():
                    report.problems.append({**where, "problem": "object file is missing"})
                    continue
                digest, size = _hash_file(a.path)
                report.n_bytes += size
                if size != a.size:
                    report.problems.append({**where, "problem": f"size is {size} bytes, catalog says {a.size}"})
                elif digest != a.sha256:
                    report.problems.append({**where, "problem": f"content changed: sha256 {digest[:16]}…, "
                                            f"catalog says {a.sha256[:16]}…"})
        if ref is None:
            referenced = {r[0] for r in self._db.execute("SELECT DISTINCT sha256 FROM artefacts")}
            known = {r[0] for r in self._db.execute("SELECT id FROM versions")}
            for obj in _object_files(self.objects_dir):
                digest = obj.parent.name + obj.name
                if digest in referenced:
                    continue
                report.unreferenced.append(digest)
                manifest = _read_manifest(obj)
                if manifest is not None and manifest["id"] not in known:
                    report.lost_versions.append(manifest["id"])
        return report

    def gc(self, *, dry_run: bool = False, max_objects: int | None = None,
           max_fraction: float | None = None) -> GcReport:
        """Remove objects no version references and drafts whose process is gone; report them.

        Runs inside a write transaction, so no publish can place objects meanwhile; a draft whose
        owner still holds its lock is left alone. Nothing is deleted (:class:`CatalogLostError`)
        when the catalog file was deleted, emptied or replaced since the store was opened, nor
        (:class:`GcRefusedError`) when more than ``max_objects`` objects or more than
        ``max_fraction`` of all objects would go (the CLI sets both unless ``--yes``); objects of
        versions removed with :meth:`remove` (found through the journal) do not count.
        """
        report = GcReport(dry_run=dry_run)
        tx = (contextlib.nullcontext(self._db) if dry_run and self.readonly
              else self._transaction("collect garbage"))
        with tx as db:
            self._check_catalog_in_place()  # (again: the read-only dry run has no transaction)
            referenced = {r[0] for r in db.execute("SELECT DISTINCT sha256 FROM artefacts")}
            doomed: list[Path] = []
            n_total = 0
            for sub in sorted(self.objects_dir.iterdir()):
                if not sub.is_dir():
                    report.temp.append(str(sub))
                    continue
                for obj in sorted(sub.iterdir()):
                    n_total += 1
                    digest = sub.name + obj.name
                    if digest in referenced:
                        continue
                    report.objects.append(digest)
                    report.n_bytes += obj.stat().st_size
                    doomed.append(obj)
            report.n_objects_total = n_total
            n = len(doomed) - len(self._removed_objects(doomed))
            if not dry_run and n:
                if max_objects is not None and n > max_objects:
                    raise GcRefusedError(n, n_total, f"more than {max_objects} objects")
                if max_fraction is not None and n > max_fraction * n_total:
                    raise GcRefusedError(n, n_total, f"more than {max_fraction:.0%} of the store")
            if not dry_run:
                for path in report.temp:
                    Path(path).unlink(missing_ok=True)
                for obj in doomed:
                    obj.unlink()
                for sub in {obj.parent for obj in doomed}:
                    if not any(sub.iterdir()):
                        sub.rmdir()
            self._gc_temp(report, dry_run)
        if not dry_run and (report.objects or report.temp):
            _fsync_dir(self.objects_dir)
        log.info("gc%s: %d objects (%d bytes), %d temp entries", " (dry run)" if dry_run else "",
                 len(report.objects), report.n_bytes, len(report.temp))
        return report

    def remove(self, ref: str, *, cascade: bool = False, dry_run: bool = False) -> RemoveReport:
        """Remove version ``ref`` from the catalog (its objects become garbage for :meth:`gc`).

        Refused with :class:`VersionInUseError` while other versions were made from it, unless
        ``cascade``: then those (transitively) go too. Tags on removed versions go with them. The
        report lists the removed ids, dependents first. Each removal is journalled so that
        :meth:`rebuild` does not bring the version back from its manifest.
        """
        vid = self.resolve(ref)
        order = [vid]
        seen = {vid}
        i = 0
        while i < len(order):
            users = [r[0] for r in self._db.execute(
                "SELECT DISTINCT version_id FROM lineage WHERE input_id = ? ORDER BY version_id", (order[i],))]
            if i == 0 and users and not cascade:
                raise VersionInUseError(vid, users)
            for u in users:
                if u not in seen:
                    seen.add(u)
                    order.append(u)
            i += 1
        order.reverse()  # dependents first
        marks = ",".join("?" * len(order))
        report = RemoveReport(dry_run=dry_run, versions=order, tags=[r[0] for r in self._db.execute(
            f"SELECT name FROM tags WHERE version_id IN ({marks}) ORDER BY name", order)])
        if dry_run:
            return report
        created = dict(self._db.execute(f"SELECT id, created_ns FROM versions WHERE id IN ({marks})", order).fetchall())
        with self._transaction("remove a version") as db:
            db.execute(f"DELETE FROM tags WHERE version_id IN ({marks})", order)
            db.execute(f"DELETE FROM lineage WHERE version_id IN ({marks})", order)
            db.execute(f"DELETE FROM artefacts WHERE version_id IN ({marks})", order)
            db.execute(f"DELETE FROM versions WHERE id IN ({marks})", order)
        now = time.time_ns()
        for v in order:
            self._journal({"event": "rm", "version": v, "created_ns": created[v], "ns": now})
        log.info("removed %s", ", ".join(order))
        return report

    @classmethod
    def rebuild(cls, root: Path | str, *, stage_prefixes: Mapping[str, str] | None = None,
                force: bool = False) -> RebuildReport:
        """Reconstruct a missing, empty or unreadable catalog from the manifests in ``objects/``.

        Every object is re-hashed. A manifest makes a version only when it is proven: its cache key
        hashes to the recorded digest, its id follows from that key, every artefact it lists is
        present with the recorded size and sha256, and its inputs were recovered too. Others are
        listed in ``unproven`` with the reason, never invented. Tags come from ``journal.jsonl``
        (stores written before the journal existed lose their tags); versions removed with
        :meth:`remove` stay removed. An existing catalog file is moved aside, never deleted.
        Refused (:class:`StoreError`) when the catalog is readable and holds versions, unless
        ``force`` (e.g. to restore versions :meth:`verify` lists in ``lost_versions``); no other
        process may use the store meanwhile.
        """
        root = Path(root)
        catalog_path = root / CATALOG_NAME
        objects_dir = root / "objects"
        state = _catalog_state(catalog_path)
        if state == "ok" and not force:
            n_versions = _count_versions(catalog_path)
            if n_versions:
                raise StoreError(f"catalog {catalog_path} is readable and holds {n_versions} version(s): "
                                 "nothing to rebuild (`workbench verify` checks the store; "
                                 "`workbench rebuild --force` rebuilds it anyway, moving it aside)")
        n_objects = _count_objects(objects_dir)
        if state == "missing" and n_objects == 0:
            raise NoStoreError(root, ": nothing to rebuild from")
        if not _writable(root, catalog_path):
            raise ReadOnlyStoreError(root, "rebuild the catalog")
        report = RebuildReport()
        ok_objects: dict[str, int] = {}
        manifests: list[tuple[str, int, dict[str, Any]]] = []
        for obj in _object_files(objects_dir):
            name = obj.parent.name + obj.name
            report.n_objects += 1
            try:
                digest, size = _hash_file(obj)
            except OSError as exc:
                report.damaged.append({"object": name, "problem": f"cannot be read: {exc.strerror or exc}"})
                continue
            if digest != name:
                report.damaged.append({"object": name, "problem": f"content hashes to {digest[:16]}…"})
                continue
            ok_objects[name] = size
            manifest = _read_manifest(obj)
            if manifest is not None:
                manifests.append((name, size, manifest))
        events = _read_journal(root / JOURNAL_NAME, report)
        removed = {(e["version"], e["created_ns"]) for e in events if e["event"] == "rm"}
        chosen: dict[str, tuple[str, int, dict[str, Any]]] = {}
        for digest, size, m in sorted(manifests, key=lambda t: (t[2]["created_ns"], t[0])):
            if (m["id"], m["created_ns"]) in removed:
                report.removed.append(m["id"])
                continue
            why = _unproven_because(m, ok_objects)
            if why:
                report.unproven.append({"id": m["id"], "manifest": digest, "why": why})
                continue
            if m["id"] in chosen:
                report.unproven.append({"id": m["id"], "manifest": chosen[m["id"]][0],
                                        "why": "superseded by a newer manifest of the same id"})
            chosen[m["id"]] = (digest, size, m)
        pending = sorted(chosen.values(), key=lambda t: (t[2]["created_ns"], t[0]))
        rows: list[tuple[str, int, dict[str, Any]]] = []
        done: set[str] = set()
        progress = True
        while pending and progress:
            progress, rest = False, []
            for item in pending:
                if all(i in done for i in item[2]["inputs"]):
                    rows.append(item)
                    done.add(item[2]["id"])
                    progress = True
                else:
                    rest.append(item)
            pending = rest
        for digest, _size, m in pending:
            missing = [i for i in m["inputs"] if i not in done]
            report.unproven.append({"id": m["id"], "manifest": digest,
                                    "why": f"its input(s) {', '.join(missing)} were not recovered"})
        tags: dict[str, tuple[str, int]] = {}
        for e in events:
            if e["event"] == "tag":
                tags[e["name"]] = (e["version"], e["ns"])
            elif e["event"] == "untag":
                tags.pop(e["name"], None)
            else:  # rm: its tags went with it
                tags = {n: t for n, t in tags.items() if t[0] != e["version"]}
        for name, (vid, _ns) in sorted(tags.items()):
            (report.tags if vid in done else report.tags_lost)[name] = vid

        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        for suffix in ("", "-wal", "-shm", "-journal"):
            old = Path(str(catalog_path) + suffix)
            if old.exists():
                aside = root / f"{CATALOG_NAME}{suffix}.lost-{stamp}-{secrets.token_hex(2)}"
                os.rename(old, aside)
                report.moved_aside.append(str(aside))
        tmp = root / f".{CATALOG_NAME}.rebuild-{secrets.token_hex(4)}"
        db = sqlite3.connect(tmp, isolation_level=None)
        try:
            db.execute("BEGIN")
            _create_schema(db)
            referenced: set[str] = set()
            for digest, size, m in rows:
                params = keys.to_plain(m["params"], "")
                db.execute(
                    "INSERT INTO versions (id, stage, cache_key, attempt, params, code_version, status, reason, "
                    "created_ns) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (m["id"], m["stage"], m["cache_key_sha256"], m["attempt"], keys.canonical_json(params),
                     m["code_version"], m["status"], m.get("reason"), m["created_ns"]))
                entries = [(a["name"], a["sha256"], a["size"], a["media_type"]) for a in m["artefacts"]]
                entries.append((MANIFEST_NAME, digest, size, "application/json"))
                db.executemany("INSERT INTO artefacts (version_id, name, sha256, size, media_type) "
                               "VALUES (?, ?, ?, ?, ?)", [(m["id"], *e) for e in entries])
                db.executemany("INSERT INTO lineage (version_id, position, input_id) VALUES (?, ?, ?)",
                               [(m["id"], i, ref) for i, ref in enumerate(m["inputs"])])
                referenced.update(e[1] for e in entries)
                report.versions.append(m["id"])
            db.executemany("INSERT INTO tags (name, version_id, created_ns) VALUES (?, ?, ?)",
                           [(n, tags[n][0], tags[n][1]) for n in report.tags])
            db.execute("COMMIT")
        finally:
            db.close()
        report.n_unreferenced = sum(1 for d in ok_objects if d not in referenced) + len(report.damaged)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.rename(tmp, catalog_path)
        _fsync_dir(root)
        cls(root, create=False, stage_prefixes=stage_prefixes).close()  # WAL mode, schema check
        log.info("rebuilt %s: %d versions, %d unproven", catalog_path, len(report.versions), len(report.unproven))
        return report

    def _removed_objects(self, doomed: Sequence[Path]) -> set[str]:
        """Digests among ``doomed`` that belong to versions removed with :meth:`remove`."""
        removed = {(e["version"], e["created_ns"]) for e in _read_journal(self.journal_path) if e["event"] == "rm"}
        out: set[str] = set()
        if not removed:
            return out
        for obj in doomed:
            m = _read_manifest(obj)
            if m is not None and (m["id"], m["created_ns"]) in removed:
                out.add(obj.parent.name + obj.name)
                out.update(str(a.get("sha256")) for a in m["artefacts"] if isinstance(a, dict))
        return out & {obj.parent.name + obj.name for obj in doomed}

    def _gc_temp(self, report: GcReport, dry_run: bool) -> None:
        now = time.time()
        for entry in sorted(self.tmp_dir.iterdir()):
            name = entry.name
            if name.startswith(".new-"):
                if now - entry.stat().st_mtime < _STALE_NEW_LOCK_S:
                    continue
                stale = True
            elif name.endswith(".lock"):
                stale = self._lock_is_stale(entry)
                if stale:
                    folder = entry.with_suffix("")
                    if folder.exists():
                        report.n_bytes += sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
                        report.temp.append(str(folder))
                        if not dry_run:
                            shutil.rmtree(folder, ignore_errors=True)
            else:
                lock = entry.with_name(name + ".lock")
                if lock.exists():
                    continue  # handled with its lock file
                stale = True
                if entry.is_dir():
                    report.n_bytes += sum(p.stat().st_size for p in entry.rglob("*") if p.is_file())
            if not stale:
                continue
            report.temp.append(str(entry))
            if dry_run:
                continue
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)

    @staticmethod
    def _lock_is_stale(lock_path: Path) -> bool:
        try:
            fd = os.open(lock_path, os.O_RDWR)
        except FileNotFoundError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        finally:
            os.close(fd)  # closing releases a lock we may have taken
        return True
