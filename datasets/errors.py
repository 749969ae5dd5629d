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
