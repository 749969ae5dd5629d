"""The versioned artefact store and its file formats (MCAP recordings, parquet tables, manifests).

>>> from workbench.datasets import Store
>>> store = Store("./workbench-data")                                  # doctest: +SKIP
>>> store.catalog()                                                    # doctest: +SKIP
"""

from workbench.datasets.errors import (
    AmbiguousIdError,
    CatalogLostError,
    FormatError,
    GcRefusedError,
    InvalidNameError,
    NoStoreError,
    ParamsError,
    PublishError,
    ReadOnlyStoreError,
    SchemaVersionError,
    StoreError,
    UnknownArtefactError,
    UnknownIdError,
    VersionInUseError,
)
from workbench.datasets.keys import cache_key, canonical_json, make_version_id
from workbench.datasets.mcap_io import McapData, McapRecorder, McapRecording, open_mcap, read_mcap
from workbench.datasets.parquet_io import read_table, write_table
from workbench.datasets.store import (
    SCHEMA_VERSION,
    Draft,
    GcReport,
    RebuildReport,
    RemoveReport,
    Store,
    VerifyReport,
    Version,
)

__all__ = [
    "SCHEMA_VERSION",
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
