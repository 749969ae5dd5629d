"""Type stub of :mod:`workbench.datasets`: the public names, each loaded from its submodule on first use."""

from .errors import (
    AmbiguousIdError as AmbiguousIdError,
    CatalogLostError as CatalogLostError,
    FormatError as FormatError,
    GcRefusedError as GcRefusedError,
    InvalidNameError as InvalidNameError,
    NoStoreError as NoStoreError,
    ParamsError as ParamsError,
    PublishError as PublishError,
    ReadOnlyStoreError as ReadOnlyStoreError,
    SchemaVersionError as SchemaVersionError,
    StoreError as StoreError,
    UnknownArtefactError as UnknownArtefactError,
    UnknownIdError as UnknownIdError,
    VersionInUseError as VersionInUseError,
)
from .keys import (
    cache_key as cache_key,
    canonical_json as canonical_json,
    make_version_id as make_version_id,
)
from .mcap_io import (
    McapData as McapData,
    McapRecorder as McapRecorder,
    McapRecording as McapRecording,
    open_mcap as open_mcap,
    read_mcap as read_mcap,
)
from .parquet_io import (
    read_table as read_table,
    write_table as write_table,
)
from .store import (
    Draft as Draft,
    GcReport as GcReport,
    RebuildReport as RebuildReport,
    RemoveReport as RemoveReport,
    SCHEMA_VERSION as SCHEMA_VERSION,
    Store as Store,
    VerifyReport as VerifyReport,
    Version as Version,
)

__all__ = [
    "AmbiguousIdError",
    "CatalogLostError",
    "Draft",
    "FormatError",
    "GcRefusedError",
    "GcReport",
    "InvalidNameError",
    "McapData",
    "McapRecorder",
    "McapRecording",
    "NoStoreError",
    "ParamsError",
    "PublishError",
    "ReadOnlyStoreError",
    "RebuildReport",
    "RemoveReport",
    "SCHEMA_VERSION",
    "SchemaVersionError",
    "Store",
    "StoreError",
    "UnknownArtefactError",
    "UnknownIdError",
    "VerifyReport",
    "Version",
    "VersionInUseError",
    "cache_key",
    "canonical_json",
    "make_version_id",
    "open_mcap",
    "read_mcap",
    "read_table",
    "write_table",
]
