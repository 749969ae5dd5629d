"""MCAP recordings: JSON messages with a JSON Schema per channel, zstd chunks, every CRC on.

Writing (:class:`McapRecorder`)::

    with McapRecorder(path, session={"rig": "sim", "stiffness_n_per_m": 1e5}, manifest={...}) as rec:
        rec.write("/rig/load_cell/force", t_ns, {"force_n": 12.5})

- the ``session`` metadata record and the ``manifest.json`` attachment are written right after
  ``start()`` (a crash loses only what was never flushed, never the description of the run);
- chunk CRCs, the summary CRC and the data-section CRC (``enable_data_crcs=True``) are all on;
- the writer flushes a chunk at least every ``flush_interval_ns`` of recorded time (default 0.2 s)
  and every ``flush_every_n`` messages, so a killed recorder keeps all but the last fraction;
- session values and the manifest accept numpy values and dataclasses; NaN/inf there become null;
- each message gets a ``timestamp`` field ``{"sec", "nsec"}`` equal to its log time (what Foxglove
  plots; epoch nanoseconds as a JSON number lose precision in JavaScript), so ``timestamp`` is a
  reserved key; NaN is written as ``null`` (reads back as NaN), infinities are refused.

Reading (:func:`read_mcap`) is one linear :class:`mcap.stream_reader.StreamReader` pass with
``validate_crcs=True`` that checks every chunk CRC and the data-section CRC, then the summary CRC;
a corrupted or truncated file raises :class:`~workbench.datasets.errors.FormatError` naming the
file and what is wrong — never a silent partial read. Channels come back as DataFrames with an
int64 ``t_ns`` column (the log time) and the message fields flattened (``a.b`` for nested objects).
"""

from __future__ import annotations

import json
import logging
import math
import os
import struct
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
import zstandard
from mcap.exceptions import McapError
from mcap.records import (
    Attachment,
    Channel,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType, Writer

from workbench.datasets.errors import FormatError
from workbench.datasets.keys import to_plain

log = logging.getLogger(__name__)

LIBRARY = "workbench.datasets.mcap_io"
PROFILE = ""  # JSON messages: no ROS profile
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
TIMESTAMP_KEY = "timestamp"
SESSION_METADATA = "session"
MANIFEST_ATTACHMENT = "manifest.json"
NS_PER_S = 1_000_000_000
INT64_MAX = 2**63 - 1  # t_ns is int64 everywhere, although MCAP log times are uint64
FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4
MAGIC_SIZE = 8

TIME_SCHEMA = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1},
    },
}


def _json_type(value: Any) -> dict[str, Any]:
    if isinstance(value, bool | np.bool_):
        return {"type": "boolean"}
    if isinstance(value, int | float | np.integer | np.floating) or value is None:
        return {"type": ["number", "null"]} if value is None or isinstance(value, float) else {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, Mapping):
        return {"type": "object", "properties": {str(k): _json_type(v) for k, v in value.items()}}
    if isinstance(value, list | tuple | np.ndarray):
        return {"type": "array"}
    raise TypeError(f"cannot write a {type(value).__name__} in a JSON message")


def infer_schema(topic: str, message: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON Schema for messages shaped like ``message`` (plus the ``timestamp`` time field)."""
    properties = {TIMESTAMP_KEY: TIME_SCHEMA}
    properties.update({str(k): _json_type(v) for k, v in message.items()})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": topic, "type": "object",
            "properties": properties}


def _jsonable(value: Any, topic: str, key: str) -> Any:
    if value is None or isinstance(value, bool | str | int):
        return value
    if isinstance(value, float):
        if math.isnan(value):
            return None
        if math.isinf(value):
            raise ValueError(f"{topic}: field {key!r} is {value}; JSON messages cannot hold infinities")
        return value
    if isinstance(value, np.generic):
        return _jsonable(value.item(), topic, key)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v, topic, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v, topic, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist(), topic, key)
    raise ValueError(f"{topic}: field {key!r} is a {type(value).__name__}, which JSON cannot hold")


class McapRecorder:
    """Write one MCAP recording (see the module docstring). Use as a context manager.

    ``output``: a path (opened, fsynced and closed here) or a binary stream (left open).
    ``session``: values that are not str are written as JSON text (MCAP metadata is str → str).
    ``manifest``: JSON object written as the ``manifest.json`` attachment right after start.
    Leaving the ``with`` block finishes the file (summary, indexes, CRCs) even on an exception, so an
    aborted run keeps a valid recording; the exception then propagates.
    """

    def __init__(
        self,
        output: Path | str | BinaryIO,
        *,
        session: Mapping[str, Any] | None = None,
        manifest: Mapping[str, Any] | None = None,
        flush_interval_ns: int = 200_000_000,
        flush_every_n: int = 5000,
        chunk_size: int = 1024 * 1024,
        fsync: bool = True,
    ):
        if flush_interval_ns <= 0:
            raise ValueError(f"flush_interval_ns must be > 0, got {flush_interval_ns}")
        if flush_every_n <= 0:
            raise ValueError(f"flush_every_n must be > 0, got {flush_every_n}")
        if isinstance(output, str | Path):
            self.path: Path | None = Path(output)
            self._stream: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            self._owns_stream = True
        else:
            self.path = None
            self._stream = output
            self._owns_stream = False
        self._fsync = fsync
        self._flush_interval_ns = int(flush_interval_ns)
        self._flush_every_n = int(flush_every_n)
        self._writer = Writer(
            self._stream,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._since_flush = 0
        self._last_flush_t_ns: int | None = None
        self.n_messages = 0
        self.n_flushes = 0
        self.closed = False
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._writer.add_metadata(
            SESSION_METADATA,
            {str(k): v if isinstance(v, str) else json.dumps(to_plain(v, f"session[{k!r}]", nonfinite="null"),
                                                            sort_keys=True)
             for k, v in (session or {}).items()},
        )
        if manifest is not None:
            plain = to_plain(dict(manifest), "manifest", nonfinite="null")
            data = json.dumps(plain, sort_keys=True, indent=1).encode()
            self._writer.add_attachment(0, 0, MANIFEST_ATTACHMENT, "application/json", data)
        self._writer.flush()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def register(self, topic: str, schema: Mapping[str, Any]) -> int:
        """Declare ``topic`` with a JSON Schema (optional: ``write`` infers one from the first message)."""
        if topic in self._channels:
            raise ValueError(f"channel {topic!r} is already registered")
        if not topic:
            raise ValueError("a topic must be a non-empty string")
        schema_id = self._writer.register_schema(
            name=topic, encoding=SCHEMA_ENCODING, data=json.dumps(dict(schema), sort_keys=True).encode()
        )
        channel_id = self._writer.register_channel(
            topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id
        )
        self._channels[topic] = channel_id
        self._sequence[topic] = 0
        return channel_id

    def write(self, topic: str, t_ns: int, message: Mapping[str, Any]) -> None:
        """Append one message: ``t_ns`` (int ns, the MCAP log time) and a flat or nested JSON object."""
        if self.closed:
            raise ValueError("the recording is closed")
        if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
            raise TypeError(f"{topic}: t_ns must be an int of nanoseconds, got {type(t_ns).__name__}")
        t_ns = int(t_ns)
        if not 0 <= t_ns <= INT64_MAX:
            raise ValueError(f"{topic}: t_ns={t_ns} is outside the log time range [0, 2**63) of int64 t_ns")
        if TIMESTAMP_KEY in message:
            raise ValueError(f"{topic}: {TIMESTAMP_KEY!r} is reserved (it is written from t_ns)")
        body = {TIMESTAMP_KEY: {"sec": t_ns // NS_PER_S, "nsec": t_ns % NS_PER_S}}
        body.update({str(k): _jsonable(v, topic, str(k)) for k, v in message.items()})
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self.register(topic, infer_schema(topic, message))
        data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(
            channel_id=channel_id, log_time=t_ns, publish_time=t_ns, data=data, sequence=self._sequence[topic]
        )
        self._sequence[topic] += 1
        self.n_messages += 1
        self._since_flush += 1
        if self._last_flush_t_ns is None:
            self._last_flush_t_ns = t_ns
        if self._since_flush >= self._flush_every_n or t_ns - self._last_flush_t_ns >= self._flush_interval_ns:
            self.flush(t_ns)

    def flush(self, t_ns: int | None = None) -> None:
        """End the chunk in progress and push it to the file (what a crash after this keeps)."""
        self._writer.flush()
        self._since_flush = 0
        self._last_flush_t_ns = t_ns
        self.n_flushes += 1

    def close(self) -> None:
        """Write summary, indexes and CRCs; fsync and close the file if this recorder opened it."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._stream.flush()
            if self._owns_stream and self._fsync:
                os.fsync(self._stream.fileno())
        finally:
            if self._owns_stream:
                self._stream.close()


@dataclass(frozen=True)
class McapData:
    """What :func:`read_mcap` found: one DataFrame per topic plus the session and attachments."""

    path: Path
    channels: dict[str, pd.DataFrame]
    schemas: dict[str, dict[str, Any]]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    message_counts: dict[str, int]
    library: str
    data_section_crc: int
    n_chunks: int = 0
    session: dict[str, str] = field(default_factory=dict)

    @property
    def manifest(self) -> dict[str, Any] | None:
        raw = self.attachments.get(MANIFEST_ATTACHMENT)
        return None if raw is None else json.loads(raw)


def _flatten(obj: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> None:
    for k, v in obj.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            _flatten(v, name + ".", out)
        else:
            out[name] = v


def _frame(topic: str, times: list[int], rows: list[dict[str, Any]], schema: Mapping[str, Any]) -> pd.DataFrame:
    if rows:
        df = pd.DataFrame.from_records(rows)
    else:
        props = {k: v for k, v in (schema.get("properties") or {}).items() if k != TIMESTAMP_KEY}
        df = pd.DataFrame({k: pd.Series(dtype=object) for k in props})
    for column in list(df.columns):
        if df[column].dtype == object and df[column].map(lambda v: v is None or isinstance(v, float | int)
                                                         and not isinstance(v, bool)).all():
            # JSON null is how NaN travels: a numeric column with nulls reads back as float NaN
            if len(df) and df[column].notna().any():
                df[column] = df[column].astype(float)
    df.insert(0, "t_ns", np.asarray(times, dtype=np.int64))
    df.attrs["topic"] = topic
    return df


def read_mcap(
    path: Path | str,
    *,
    topics: Iterable[str] | None = None,
    label: str | None = None,
    require_data_crc: bool = True,
) -> McapData:
    """Read and fully validate an MCAP file written by :class:`McapRecorder`.

    ``topics``: only decode these (all are still CRC-checked). ``label`` names the file in errors.
    Raises :class:`FormatError` for a missing, truncated or corrupted file, a bad CRC, a file written
    without the data-section CRC (unless ``require_data_crc=False``) or a message that is not JSON.
    """
    path = Path(path)
    name = label or str(path)
    wanted = None if topics is None else set(topics)
    try:
        size = path.stat().st_size
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:
        raise FormatError(name, "file does not exist") from None
    except OSError as exc:
        raise FormatError(name, f"cannot open: {exc.strerror}") from exc
    schemas_by_id: dict[int, dict[str, Any]] = {}
    channels_by_id: dict[int, Channel] = {}
    times: dict[int, list[int]] = {}
    rows: dict[int, list[dict[str, Any]]] = {}
    counts: dict[int, int] = {}
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    library = ""
    data_end: DataEnd | None = None
    footer: Footer | None = None
    in_summary = False
    n_chunks = 0
    where = "the header"  # the last record read whole, for the error message
    try:
        with stream:
            reader = StreamReader(stream, validate_crcs=True, record_size_limit=max(size, 1))
            for record in reader.records:
                if isinstance(record, Header):
                    library = record.library
                elif isinstance(record, Schema):
                    if record.id not in schemas_by_id:
                        schemas_by_id[record.id] = (
                            json.loads(record.data) if record.encoding == SCHEMA_ENCODING else {}
                        )
                elif isinstance(record, Channel):
                    if record.id not in channels_by_id:
                        channels_by_id[record.id] = record
                        times[record.id], rows[record.id], counts[record.id] = [], [], 0
                elif isinstance(record, Message):
                    if in_summary:
                        raise FormatError(name, "a message record after the data section")
                    channel = channels_by_id.get(record.channel_id)
                    if channel is None:
                        raise FormatError(name, f"message on unknown channel id {record.channel_id}")
                    where = f"a message on {channel.topic} at log time {record.log_time}"
                    counts[record.channel_id] += 1
                    if wanted is None or channel.topic in wanted:
                        body = json.loads(record.data)
                        body.pop(TIMESTAMP_KEY, None)
                        flat: dict[str, Any] = {}
                        _flatten(body, "", flat)
                        times[record.channel_id].append(record.log_time)
                        rows[record.channel_id].append(flat)
                elif isinstance(record, Metadata):
                    if not in_summary:
                        metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    attachments[record.name] = bytes(record.data)
                elif isinstance(record, DataEnd):
                    data_end = record
                    in_summary = True
                    where = "the summary section"
                elif isinstance(record, Footer):
                    footer = record
                n_chunks += type(record).__name__ == "ChunkIndex"
    except FormatError:
        raise
    except CRCValidationError as exc:
        raise FormatError(name, f"CRC mismatch: {exc}") from exc
    except McapError as exc:
        text = str(exc) or type(exc).__name__
        if type(exc).__name__ == "EndOfFile":
            text = f"truncated: the file ends after {where} ({size} bytes)"
        elif type(exc).__name__ == "RecordLengthLimitExceeded":
            text = f"truncated or corrupted after {where}: {text} (the file has {size} bytes)"
        raise FormatError(name, text) from exc
    except zstandard.ZstdError as exc:
        raise FormatError(name, f"corrupted zstd chunk: {exc}") from exc
    except struct.error as exc:
        raise FormatError(name, f"truncated: the file ends after {where} ({size} bytes)") from exc
    except (ValueError, UnicodeDecodeError, OverflowError, KeyError, IndexError, MemoryError) as exc:
        raise FormatError(name, f"corrupted near {where}: {type(exc).__name__}: {exc}") from exc
    if footer is None or data_end is None:
        raise FormatError(name, "truncated: no data-end or footer record")
    if require_data_crc and data_end.data_section_crc == 0:
        raise FormatError(name, "written without a data-section CRC")
    _check_summary_crc(path, name, footer, size)
    topic_of = {cid: ch.topic for cid, ch in channels_by_id.items()}
    schema_of = {cid: schemas_by_id.get(ch.schema_id, {}) for cid, ch in channels_by_id.items()}
    frames = {
        topic_of[cid]: _frame(topic_of[cid], times[cid], rows[cid], schema_of[cid])
        for cid in channels_by_id
        if wanted is None or topic_of[cid] in wanted
    }
    return McapData(
        path=path,
        channels=frames,
        schemas={topic_of[cid]: schema_of[cid] for cid in channels_by_id},
        metadata=metadata,
        attachments=attachments,
        message_counts={topic_of[cid]: counts[cid] for cid in channels_by_id},
        library=library,
        data_section_crc=data_end.data_section_crc,
        n_chunks=n_chunks,
        session=metadata.get(SESSION_METADATA, {}),
    )


def _check_summary_crc(path: Path, name: str, footer: Footer, size: int) -> None:
    if footer.summary_crc == 0:
        raise FormatError(name, "written without a summary CRC")
    footer_start = size - MAGIC_SIZE - FOOTER_RECORD_SIZE
    start = footer.summary_start or footer_start
    if not 0 < start <= footer_start:
        raise FormatError(name, f"footer points to summary offset {start} outside the file")
    with open(path, "rb") as f:
        f.seek(start)
        covered = f.read(size - MAGIC_SIZE - 4 - start)
    crc = zlib.crc32(covered)
    if crc != footer.summary_crc:
        raise FormatError(name, f"summary CRC mismatch: expected {footer.summary_crc}, computed {crc}")
