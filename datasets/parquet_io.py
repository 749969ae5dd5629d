"""Parquet tables: pyarrow, zstd, page checksums, sorted by ``t_ns``, units in the schema.

Schema-level metadata key ``workbench`` holds JSON ``{"run_id", "stage", "code_version", "units",
"meta"}``; units are also written as field metadata (``unit``) on every write, because a pandas round
trip drops field metadata. The reader returns a DataFrame with ``df.attrs["units"]`` and
``df.attrs["workbench"]`` and verifies page checksums; a damaged or truncated file raises
:class:`~workbench.datasets.errors.FormatError` naming it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from workbench.datasets.errors import FormatError

log = logging.getLogger(__name__)

METADATA_KEY = b"workbench"
TIME_COLUMN = "t_ns"


def write_table(
    path: Path | str,
    df: pd.DataFrame,
    *,
    units: Mapping[str, str] | None = None,
    run_id: str | None = None,
    stage: str | None = None,
    code_version: str | None = None,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``df`` to ``path`` as zstd parquet (the index is not written; reset it first if it matters).

    ``units``: column → unit string (e.g. ``{"force_n": "N"}``); every key must be a column.
    ``t_ns``, when present, must be integer nanoseconds; it is written as int64 and rows are sorted
    by it (stable, so equal times keep their order). Raises ``ValueError`` on a bad column.
    """
    path = Path(path)
    if not isinstance(df, pd.DataFrame):
        raise TypeError(f"write_table wants a pandas DataFrame, got {type(df).__name__}")
    columns = [str(c) for c in df.columns]
    if len(set(columns)) != len(columns):
        raise ValueError(f"{path.name}: duplicate column names {columns}")
    units = dict(units or {})
    missing = sorted(set(units) - set(columns))
    if missing:
        raise ValueError(f"{path.name}: units given for columns that do not exist: {missing}; columns: {columns}")
    for column, unit in units.items():
        if not isinstance(unit, str):
            raise ValueError(f"{path.name}: unit of {column!r} must be a str, got {unit!r}")
    df = df.copy(deep=False)
    df.columns = columns
    if TIME_COLUMN in df.columns:
        t = df[TIME_COLUMN]
        if not pd.api.types.is_integer_dtype(t.dtype):
            raise ValueError(f"{path.name}: column t_ns must be integer nanoseconds, got dtype {t.dtype}")
        df[TIME_COLUMN] = t.astype(np.int64)
        df = df.sort_values(TIME_COLUMN, kind="stable")
    df = df.reset_index(drop=True)
    table = pa.Table.from_pandas(df, preserve_index=False)
    fields = []
    for field in table.schema:
        md = dict(field.metadata or {})
        if field.name in units:
            md[b"unit"] = units[field.name].encode()
        fields.append(field.with_metadata(md) if md else field)
    info = {
        "run_id": run_id,
        "stage": stage,
        "code_version": code_version,
        "units": units,
        "meta": dict(meta or {}),
    }
    schema_md = dict(table.schema.metadata or {})
    schema_md[METADATA_KEY] = json.dumps(info, sort_keys=True, allow_nan=False, default=_json_default).encode()
    table = table.cast(pa.schema(fields, metadata=schema_md))
    pq.write_table(table, path, compression="zstd", write_page_checksum=True)
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write a {type(value).__name__} in parquet metadata")


def read_table(path: Path | str, *, label: str | None = None) -> pd.DataFrame:
    """Read a table written by :func:`write_table` (page checksums verified).

    ``label`` names the file in errors (defaults to the path). Returns a DataFrame whose
    ``attrs["units"]`` maps column → unit and ``attrs["workbench"]`` is the schema metadata.
    """
    path = Path(path)
    name = label or str(path)
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        df = table.to_pandas()
    except FileNotFoundError:
        raise FormatError(name, "file does not exist") from None
    except (pa.ArrowException, OSError, ValueError, EOFError) as exc:
        raise FormatError(name, f"damaged or truncated parquet: {_one_line(exc)}") from exc
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    info: dict[str, Any] = {}
    if raw is not None:
        try:
            info = json.loads(raw)
        except ValueError as exc:
            raise FormatError(name, f"schema metadata 'workbench' is not JSON: {_one_line(exc)}") from exc
    units = dict(info.get("units") or {})
    for field in table.schema:
        unit = (field.metadata or {}).get(b"unit")
        if unit is not None:
            units.setdefault(field.name, unit.decode())
    df.attrs["units"] = units
    df.attrs["workbench"] = info
    return df


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
