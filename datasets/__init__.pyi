"""Type stub of :mod:`workbench.datasets`: the public names, each loaded from its submodule on first use."""

from .errors import AmbiguousIdError as AmbiguousIdError
from .errors import CatalogLostError as CatalogLostError
from .errors import ExportError as ExportError
from .errors import FormatError as FormatError
from .errors import GcRefusedError as GcRefusedError
from .errors import InvalidNameError as InvalidNameError
from .errors import NoStoreError as NoStoreError
from .errors import ParamsError as ParamsError
from .errors import PublishError as PublishError
from .errors import ReadOnlyStoreError as ReadOnlyStoreError
from .errors import SchemaVersionError as SchemaVersionError
from .errors import StoreError as StoreError
from .errors import UnknownArtefactError as UnknownArtefactError
from .errors import UnknownIdError as UnknownIdError
from .errors import VersionInUseError as VersionInUseError
from .keys import cache_key as cache_key
from .keys import canonical_json as canonical_json
from .keys import make_version_id as make_version_id
from .mcap_io import McapData as McapData
from .mcap_io import McapRecorder as McapRecorder
from .mcap_io import McapRecording as McapRecording
from .mcap_io import open_mcap as open_mcap
from .mcap_io import read_mcap as read_mcap
from .parquet_io import read_table as read_table
from .parquet_io import write_table as write_table
from .store import LAYOUT_SUFFIX as LAYOUT_SUFFIX
from .store import SCHEMA_VERSION as SCHEMA_VERSION
from .store import Draft as Draft
from .store import ExportReport as ExportReport
from .store import GcReport as GcReport
from .store import RebuildReport as RebuildReport
from .store import RemoveReport as RemoveReport
from .store import Store as Store
from .store import StoredController as StoredController
from .store import VerifyReport as VerifyReport
from .store import Version as Version

__all__ = [
    "AmbiguousIdError",
    "CatalogLostError",
    "Draft",
    "ExportError",
    "ExportReport",
    "FormatError",
    "GcRefusedError",
    "GcReport",
    "InvalidNameError",
    "LAYOUT_SUFFIX",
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
    "StoredController",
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
