"""Errors of the store and of the file formats.

Every error derives from :class:`StoreError`, which the CLI turns into one line on stderr and exit
code 1; each also inherits the builtin that matches what went wrong (``LookupError`` for an unknown
reference, ``ValueError`` for a bad name or a damaged file, ``RuntimeError`` for a store this code
cannot open). Messages are one line.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

_MAX_LISTED = 12


def _listing(candidates: Sequence[str]) -> str:
    if not candidates:
        return "none"
    shown = ", ".join(candidates[:_MAX_LISTED])
    more = len(candidates) - _MAX_LISTED
    return shown + (f", … ({more} more)" if more > 0 else "")


class StoreError(RuntimeError):
    """Base of every ``workbench.datasets`` error (the CLI prints it as one line, exit code 1)."""

    exit_code = 1


class InvalidNameError(StoreError, ValueError):
    """An id, tag, stage or artefact name that could escape its folder or confuse a terminal."""

    def __init__(self, kind: str, name: str, why: str):
        self.kind = kind
        self.name = name
        self.why = why
        super().__init__(f"invalid {kind} {name!r}: {why}")


class UnknownIdError(StoreError, LookupError):
    """A reference that matches no version (``candidates``: nearby ids, tags, stages)."""

    def __init__(self, ref: str, candidates: Sequence[str] = ()):
        self.ref = ref
        self.candidates = tuple(candidates)
        super().__init__(f"no version matches {ref!r}; candidates: {_listing(self.candidates)}")

    def __str__(self) -> str:  # LookupError would repr() a single argument
        return self.args[0]


class AmbiguousIdError(StoreError, LookupError):
    """A prefix that matches more than one version (``candidates``: the matching ids)."""

    def __init__(self, ref: str, candidates: Sequence[str]):
        self.ref = ref
        self.candidates = tuple(candidates)
        super().__init__(
            f"{ref!r} is ambiguous: it matches {len(self.candidates)} versions: {_listing(self.candidates)}"
        )

    def __str__(self) -> str:
        return self.args[0]


class UnknownArtefactError(StoreError, LookupError):
    """A version has no artefact of that name (``available``: the names it has)."""

    def __init__(self, version_id: str, name: str, available: Sequence[str]):
        self.version_id = version_id
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"version {version_id} has no artefact {name!r}; it has: {_listing(self.available)}"
        )

    def __str__(self) -> str:
        return self.args[0]


class SchemaVersionError(StoreError):
    """The catalog was written by a newer (or unknown) schema than this code understands."""

    def __init__(self, path: Path, found: object, supported: int):
        self.path = Path(path)
        self.found = found
        self.supported = supported
        super().__init__(
            f"catalog {self.path} has schema version {found}, newer than version {supported} that this "
            "workbench understands: it was written by a newer workbench; upgrade workbench to open it"
        )


class FormatError(StoreError, ValueError):
    """A damaged, truncated or malformed MCAP, parquet or JSON file (``path`` names it)."""

    def __init__(self, path: Path | str, what: str):
        self.path = Path(path)
        self.what = what
        super().__init__(f"{self.path}: {what}")


class ParamsError(StoreError, ValueError):
    """Cache-key parameters that cannot be written as canonical JSON (``key_path`` names where)."""

    def __init__(self, key_path: str, why: str):
        self.key_path = key_path
        self.why = why
        super().__init__(f"params{key_path}: {why}")


class PublishError(StoreError):
    """A draft could not be published (bad status, a concurrent publisher, a missing file)."""


class NoStoreError(StoreError, FileNotFoundError):
    """A path that holds no store, opened by a command that only reads (nothing was created)."""

    def __init__(self, root: Path | str, hint: str = ""):
        self.root = Path(root)
        super().__init__(f"no store at {self.root} (no catalog.sqlite and no objects){hint}")

    def __str__(self) -> str:
        return self.args[0]


class CatalogLostError(StoreError):
    """The catalog is missing, empty or unreadable while ``objects/`` holds objects.

    Every command refuses such a store (a fresh catalog would make every object look unreferenced);
    :meth:`Store.rebuild` (CLI ``workbench rebuild``) reconstructs the catalog from the manifests.
    """

    def __init__(self, catalog_path: Path | str, state: str, n_objects: int):
        self.catalog_path = Path(catalog_path)
        self.state = state
        self.n_objects = n_objects
        super().__init__(
            f"catalog {self.catalog_path} is {state} but objects/ holds {n_objects} object(s): refusing to "
            "use the store; run `workbench rebuild` to reconstruct the catalog from the manifests"
        )


class ReadOnlyStoreError(StoreError, PermissionError):
    """A write (publish, tag, rm, gc, rebuild) asked of a store opened read-only."""

    def __init__(self, root: Path | str, what: str):
        self.root = Path(root)
        self.what = what
        super().__init__(f"the store {self.root} is read-only (its folder or catalog is not writable): "
                         f"cannot {what}")

    def __str__(self) -> str:
        return self.args[0]


class GcRefusedError(StoreError):
    """gc would delete more objects than a healthy store leaves behind; nothing was deleted."""

    def __init__(self, n_objects: int, n_total: int, why: str):
        self.n_objects = n_objects
        self.n_total = n_total
        super().__init__(
            f"gc would delete {n_objects} of the {n_total} object(s) in the store ({why}); nothing was "
            "deleted: list them with `workbench gc --dry-run`, run `workbench verify`, and if they really "
            "are garbage run `workbench gc --yes`"
        )


class VersionInUseError(StoreError):
    """``rm`` of a version that other versions were made from (``used_by`` lists them)."""

    def __init__(self, version_id: str, used_by: Sequence[str]):
        self.version_id = version_id
        self.used_by = tuple(used_by)
        super().__init__(f"version {version_id} is an input of {_listing(self.used_by)}: not removed; "
                         "remove them all with `workbench rm --cascade` (it lists what it removes)")


class ExportError(StoreError, OSError):
    """An artefact cannot be exported there: the file exists (and overwriting was not asked for),
    or the path's extension contradicts the artefact's."""
