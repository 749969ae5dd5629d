"""The versioned artefact store and its file formats (MCAP recordings, parquet tables, manifests).

>>> from workbench.datasets import Store
>>> store = Store("./workbench-data")                                  # doctest: +SKIP
>>> store.catalog()                                                    # doctest: +SKIP
"""

from workbench.datasets.errors import (
    AmbiguousIdError,
    FormatError,
    InvalidNameError,
    ParamsError,
    PublishError,
    SchemaVersionError,
    StoreError,
    UnknownArtefactError,
    UnknownIdError,
)
from workbench.datasets.keys import cache_key, canonical_json, make_version_id
from workbench.datasets.mcap_io import McapData, McapRecorder, McapRecording, open_mcap, read_mcap
from workbench.datasets.parquet_io import read_table, write_table
from workbench.datasets.store import SCHEMA_VERSION, Draft, GcReport, Store, VerifyReport, Version

__all__ = [
    "SCHEMA_VERSION",
    "AmbiguousIdError",
    "Draft",
    "FormatError",
    "GcReport",
    "InvalidNameError",
    "McapData",
    "McapRecorder",
    "McapRecording",
    "ParamsError",
    "PublishError",
    "SchemaVersionError",
    "Store",
    "StoreError",
    "UnknownArtefactError",
    "UnknownIdError",
    "VerifyReport",
    "Version",
    "cache_key",
    "canonical_json",
    "make_version_id",
    "open_mcap",
    "read_mcap",
    "read_table",
    "write_table",
]
