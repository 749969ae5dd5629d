"""MCAP recordings: channels written from column arrays in bulk, read back lazily, every CRC on.

Writing (:class:`McapRecorder`)::

    with McapRecorder(path, session={"rig": "sim"}, manifest={...}, start_ns=time.time_ns()) as rec:
        rec.write_columns("/rig/load_cell/force", t_ns, {"force_n": force},
                          message_type="workbench_msgs/msg/Force", units={"force_n": "N"},
                          metadata={"rig_id": "sim"})
        rec.write("/rig/events", t_ns_event, {"kind": "limit", "detail": "..."})   # one JSON message
        rec.add_plot("run", [["/rig/load_cell/force.force_n"], ["/rig/command/duty.duty"]])

Encoding. A channel of numeric columns (:meth:`McapRecorder.write_columns`) is written as ROS 2
messages (schema encoding ``ros2msg``, message encoding ``cdr``): a ``std_msgs/Header header``
(stamp = log time, empty frame id) followed by one fixed-size field per column (float64, int64, …,
bool). Every message of a channel then has the same size, so a whole channel is one numpy structured
array (MCAP message record header + CDR body) built in a few vectorised assignments, cut into
chunks of about ``chunk_size`` bytes (1 MiB), zstd-compressed, and on reading one chunk is one
``np.frombuffer``. Foxglove (and Lichtblick) decode ``ros2msg``/``cdr`` natively, with the schema
text carried in the file.

Measured on this machine (2 cores shared with other work; the numbers are for choosing,
benchmarks/datasets_store.py re-measures). At load 1.3, encoding 1 M one-float messages takes 0.5 s
as numpy CDR, 3.4 s as vectorised JSON (pyarrow string kernels), 11.3 s with ``orjson`` per message
and 29.3 s with ``json.dumps`` per message (the old writer, before ``Writer.add_message``). Protobuf
was not taken: its varint fields (and ``google.protobuf.Timestamp``) make message sizes vary, which
rules out the one-structured-array build and read. 1 M samples on 3 channels (3 M messages, CRCs on,
load 10): write 304 000 messages/s, read every channel 537 000 messages/s. The default validation
recording (16 runs, 128 channels, 268 928 messages), at load 11: written in 2.0 s (the per-message
JSON writer: 64 s at the same load), 11.9 MB (JSON: 12.7 MB; zstd level 1, as small as level 3 here
and twice as fast), every channel read in 1.9 s (JSON: 36 s), one channel in 0.17 s; 4 schemas
(JSON: 128).

One schema per message type: schemas are shared by name (``message_type``), so the 16 runs of a
validation recording carry 4 schemas (5 with events), not one per topic. Channel metadata carries
``units`` (JSON field → unit) and whatever ``metadata`` the caller gives (the rig id).

Times. ``log_time`` = ``publish_time`` = the message time in epoch nanoseconds: the caller passes
absolute times (the acquisition clock; ``start_ns``, the recording's start, is written to the
``session`` metadata as ``start_ns``), so Foxglove shows the real date. The CDR header stamp holds an
int32 ``sec``: column channels accept times in [0, 2**31 s) (until 2038); JSON messages any int64.

Per-message JSON (:meth:`McapRecorder.write`, for events with strings) keeps the earlier format: JSON
Schema, a ``timestamp`` ``{sec, nsec}`` field, NaN as ``null``, infinities refused, a flush at least
every ``flush_interval_ns`` of recorded time and every ``flush_every_n`` messages. The ``session``
metadata and the ``manifest.json`` attachment are written right after the header; the Foxglove
layout (``foxglove_layout.json``, one tab per :meth:`~McapRecorder.add_plot`) at close. Chunk CRCs,
the data-section CRC, attachment CRCs and the summary CRC are all written.

Reading (:func:`open_mcap` → :class:`McapRecording`, a lazy mapping topic → DataFrame) checks at open,
without decompressing anything: both magics, the footer, the summary CRC, the data-section CRC (one
``zlib.crc32`` pass over the raw bytes), the framing of every top-level record, attachment CRCs and
that the chunk index matches the chunks in the file. ``rec[topic]`` then decompresses only the chunks
that hold that channel, checks their CRCs and decodes them in bulk (CDR) or per message (JSON, as
written by the earlier per-message writer: old recordings keep reading). :func:`read_mcap` decodes
every channel into an :class:`McapData`. A corrupted or truncated file raises
:class:`~workbench.datasets.errors.FormatError` naming the file and what is wrong.
"""

from __future__ import annotations

import json
import logging
import math
import mmap
import os
import re
import struct
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
import zstandard
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from workbench.datasets.errors import FormatError
from workbench.datasets.keys import to_plain

log = logging.getLogger(__name__)

LIBRARY = "workbench.datasets.mcap_io"
PROFILE = ""  # no ROS profile: JSON and ros2msg/cdr channels side by side
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
CDR_MESSAGE_ENCODING = "cdr"
ROS2_SCHEMA_ENCODING = "ros2msg"
TIMESTAMP_KEY = "timestamp"
SESSION_METADATA = "session"
START_KEY = "start_ns"
MANIFEST_ATTACHMENT = "manifest.json"
LAYOUT_ATTACHMENT = "foxglove_layout.json"
NS_PER_S = 1_000_000_000
INT64_MAX = 2**63 - 1  # t_ns is int64 everywhere, although MCAP log times are uint64
CDR_SEC_MAX = 2**31 - 1  # builtin_interfaces/Time.sec is int32
MAGIC = b"\x89MCAP0\r\n"
MAGIC_SIZE = len(MAGIC)
FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4
DATA_END_RECORD_SIZE = 1 + 8 + 4
MESSAGE_HEADER_SIZE = 1 + 8 + 2 + 4 + 8 + 8
CDR_LE = 0x00000100  # encapsulation header 00 01 00 00 read as a little-endian uint32
CDR_HEADER_SIZE = 16  # std_msgs/Header with an empty frame id: sec, nanosec, len=1, "\0", 3 pad bytes
_ZSTD_LEVEL = 1  # as small as level 3 on these records (within 2 %), twice as fast
_CRC_BLOCK = 1 << 24
_FIELD_NAME = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")
_TYPE_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")

#: numpy dtype → ROS 2 primitive (fixed-size, so a channel is one structured array)
ROS2_TYPES: dict[str, str] = {
    "float64": "float64", "float32": "float32", "int64": "int64", "int32": "int32", "int16": "int16",
    "int8": "int8", "uint64": "uint64", "uint32": "uint32", "uint16": "uint16", "uint8": "uint8",
    "bool": "bool",
}
_NUMPY_OF_ROS2 = {v: k for k, v in ROS2_TYPES.items()}
_ROS2_DEPENDENCIES = (
    "================================================================================\n"
    "MSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
)

TIME_SCHEMA = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1},
    },
}


# -- CDR layout --------------------------------------------------------------------------------
def _record_dtype(fields: Sequence[tuple[str, str]]) -> np.dtype:
    """Structured dtype of one MCAP message record holding a CDR message with ``fields`` after the header.

    CDR aligns each primitive to its size, counted from the byte after the encapsulation header.
    """
    base = MESSAGE_HEADER_SIZE + 4  # record header, then the encapsulation header
    names = ["op", "length", "channel", "sequence", "log_time", "publish_time", "encapsulation",
             "sec", "nanosec", "frame_id_length", "frame_id_end"]
    formats = ["u1", "<u8", "<u2", "<u4", "<u8", "<u8", "<u4", "<i4", "<u4", "<u4", "u1"]
    offsets = [0, 1, 9, 11, 15, 23, 31, base + 0, base + 4, base + 8, base + 12]
    pos = CDR_HEADER_SIZE
    for name, ros_type in fields:
        dt = np.dtype(_NUMPY_OF_ROS2[ros_type]).newbyteorder("<")
        pos = -(-pos // dt.itemsize) * dt.itemsize
        names.append(name)
        formats.append(dt.str)
        offsets.append(base + pos)
        pos += dt.itemsize
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": base + pos})


def ros2_schema(fields: Sequence[tuple[str, str]]) -> str:
    """The ``ros2msg`` text of a message: ``std_msgs/Header header`` then ``fields`` (name, ROS type)."""
    lines = ["std_msgs/Header header", *(f"{ros_type} {name}" for name, ros_type in fields)]
    return "\n".join(lines) + "\n" + _ROS2_DEPENDENCIES


def _parse_ros2_schema(text: str) -> list[tuple[str, str]] | None:
    """Fields after the header of a schema written by :func:`ros2_schema`; None for any other shape."""
    main = text.split("\n====")[0]
    lines = [ln.split("#")[0].strip() for ln in main.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or lines[0].split() != ["std_msgs/Header", "header"]:
        return None
    out = []
    for ln in lines[1:]:
        parts = ln.split()
        if len(parts) != 2 or parts[0] not in _NUMPY_OF_ROS2:
            return None
        out.append((parts[1], parts[0]))
    return out


# -- JSON messages (per message) ---------------------------------------------------------------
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


def infer_schema(title: str, message: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON Schema for messages shaped like ``message`` (plus the ``timestamp`` time field)."""
    properties = {TIMESTAMP_KEY: TIME_SCHEMA}
    properties.update({str(k): _json_type(v) for k, v in message.items()})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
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


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return bytes(builder.end())


def foxglove_layout(plots: Sequence[tuple[str, Sequence[Sequence[str]]]]) -> dict[str, Any]:
    """A Foxglove layout: one tab per ``(title, panels)``, each panel a Plot of message paths.

    ``panels`` is a list of path lists (``"/rig/load_cell/force.force_n"``), stacked in the tab; a
    single plot needs no tabs. Import it in Foxglove (Layouts → Import) from the attachment.
    """
    config: dict[str, Any] = {}

    def plot(paths: Sequence[str]) -> str:
        pid = f"Plot!wb{len(config)}"
        config[pid] = {"paths": [{"value": p, "enabled": True, "timestampMethod": "receiveTime"} for p in paths],
                       "showLegend": True, "legendDisplay": "floating", "showXAxisLabels": True,
                       "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp"}
        return pid

    def stack(ids: list[str]) -> Any:
        if len(ids) == 1:
            return ids[0]
        return {"direction": "column", "first": ids[0], "second": stack(ids[1:]),
                "splitPercentage": 100.0 / len(ids)}

    tabs = [{"title": title, "layout": stack([plot(p) for p in panels])} for title, panels in plots if panels]
    if len(tabs) == 1:
        root: Any = tabs[0]["layout"]
    else:
        root = "Tab!wb"
        config[root] = {"activeTabIdx": 0, "tabs": tabs}
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "linkedGlobalVariables": [],
            "playbackConfig": {"speed": 1, "messageOrder": "receiveTime"}, "layout": root}


# -- writing -----------------------------------------------------------------------------------
class McapRecorder:
    """Write one MCAP recording (see the module docstring). Use as a context manager.

    ``output``: a path (opened, fsynced and closed here) or a binary stream at offset 0 (left open).
    ``session``: values that are not str are written as JSON text (MCAP metadata is str → str).
    ``manifest``: JSON object written as the ``manifest.json`` attachment right after start.
    ``start_ns``: the recording's start on the acquisition clock (epoch ns; default: now), written
    to the session metadata as ``start_ns``.
    Leaving the ``with`` block finishes the file (summary, indexes, CRCs) even on an exception, so an
    aborted run keeps a valid recording; the exception then propagates.
    """

    def __init__(
        self,
        output: Path | str | BinaryIO,
        *,
        session: Mapping[str, Any] | None = None,
        manifest: Mapping[str, Any] | None = None,
        start_ns: int | None = None,
        flush_interval_ns: int = 200_000_000,
        flush_every_n: int = 5000,
        chunk_size: int = 1024 * 1024,
        fsync: bool = True,
    ):
        if flush_interval_ns <= 0:
            raise ValueError(f"flush_interval_ns must be > 0, got {flush_interval_ns}")
        if flush_every_n <= 0:
            raise ValueError(f"flush_every_n must be > 0, got {flush_every_n}")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0, got {chunk_size}")
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        if not 0 <= self.start_ns <= INT64_MAX:
            raise ValueError(f"start_ns={self.start_ns} is outside [0, 2**63)")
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
        self._chunk_size = int(chunk_size)
        self._zstd = zstandard.ZstdCompressor(level=_ZSTD_LEVEL)
        self._offset = 0
        self._data_crc = 0
        self._schemas: dict[int, Schema] = {}
        self._schema_by_name: dict[str, int] = {}
        self._channels: dict[str, Channel] = {}
        self._fields: dict[str, list[tuple[str, str]] | None] = {}  # topic → CDR fields (None: JSON)
        self._sequence: dict[int, int] = {}
        self._counts: dict[int, int] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._plots: list[tuple[str, list[list[str]]]] = []
        self._t_min: int | None = None
        self._t_max: int | None = None
        self._pending: list[tuple[int, int, int, bytes]] = []  # JSON messages: channel, seq, t, data
        self._pending_bytes = 0
        self._last_flush_t_ns: int | None = None
        self.n_messages = 0
        self.n_flushes = 0
        self.closed = False
        try:
            self._emit(MAGIC)
            self._emit(_record_bytes(Header(profile=PROFILE, library=LIBRARY)))
            plain_session = {str(k): v if isinstance(v, str) else
                             json.dumps(to_plain(v, f"session[{k!r}]", nonfinite="null"), sort_keys=True)
                             for k, v in (session or {}).items()}
            plain_session.setdefault(START_KEY, str(self.start_ns))
            self._metadata(SESSION_METADATA, plain_session)
            if manifest is not None:
                plain = to_plain(dict(manifest), "manifest", nonfinite="null")
                self.attach(MANIFEST_ATTACHMENT, json.dumps(plain, sort_keys=True, indent=1).encode(),
                            "application/json")
            self._stream.flush()
        except BaseException:
            if self._owns_stream:
                self._stream.close()
            raise

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- low level -----------------------------------------------------------------------------
    def _emit(self, data: bytes | memoryview) -> int:
        """Append bytes to the data section; returns their offset."""
        offset = self._offset
        self._stream.write(data)
        self._data_crc = zlib.crc32(data, self._data_crc)
        self._offset += len(data)
        return offset

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError("the recording is closed")

    def _metadata(self, name: str, values: Mapping[str, str]) -> None:
        data = _record_bytes(Metadata(name=name, metadata=dict(values)))
        offset = self._emit(data)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(data), name=name))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream",
               log_time: int | None = None) -> None:
        """Write an attachment record now (with its CRC), e.g. a configuration file of the run."""
        self._check_open()
        self._flush_pending()
        t = self.start_ns if log_time is None else int(log_time)
        data = bytes(data)
        record = _record_bytes(Attachment(create_time=time.time_ns(), log_time=t, name=name,
                                          media_type=media_type, data=data))
        offset = self._emit(record)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(record), log_time=t, create_time=struct.unpack_from("<Q", record, 17)[0],
            data_size=len(data), name=name, media_type=media_type))

    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schema_by_name.get(name)
        if sid is not None:
            known = self._schemas[sid]
            if known.encoding != encoding or known.data != data:
                raise ValueError(f"message type {name!r} is already registered with a different definition")
            return sid
        if not name:
            raise ValueError("a message type must be a non-empty string")
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = schema
        self._schema_by_name[name] = sid
        self._emit(_record_bytes(schema))
        return sid

    def _channel(self, topic: str, schema_id: int, encoding: str, metadata: Mapping[str, str]) -> Channel:
        if topic in self._channels:
            raise ValueError(f"channel {topic!r} is already registered")
        if not topic:
            raise ValueError("a topic must be a non-empty string")
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=encoding,
                          metadata={str(k): str(v) for k, v in metadata.items()}, schema_id=schema_id)
        self._channels[topic] = channel
        self._sequence[channel.id] = 0
        self._counts[channel.id] = 0
        self._emit(_record_bytes(channel))
        return channel

    def _write_chunk(self, records: bytes | memoryview, t_start: int, t_end: int,
                     indexes: Mapping[int, bytes], n_messages: int) -> None:
        """A zstd chunk of ``records`` followed by its message index records (``indexes``: channel → entries)."""
        compressed = self._zstd.compress(records)
        crc = zlib.crc32(records)
        head = struct.pack("<BQQQQI", Opcode.CHUNK, 8 + 8 + 8 + 4 + 4 + 4 + 8 + len(compressed),
                           t_start, t_end, len(records), crc) + struct.pack("<I", 4) + b"zstd" + \
            struct.pack("<Q", len(compressed))
        chunk_start = self._emit(head)
        self._emit(compressed)
        chunk_length = self._offset - chunk_start
        index_start = self._offset
        offsets = {}
        for cid, entries in indexes.items():
            offsets[cid] = self._emit(struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(entries), cid,
                                                  len(entries)) + entries)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t_start, message_end_time=t_end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets,
            message_index_length=self._offset - index_start, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(records)))
        self._t_min = t_start if self._t_min is None else min(self._t_min, t_start)
        self._t_max = t_end if self._t_max is None else max(self._t_max, t_end)
        self.n_messages += n_messages
        self.n_flushes += 1

    # -- column channels -----------------------------------------------------------------------
    def write_columns(
        self,
        topic: str,
        t_ns: np.ndarray | Sequence[int],
        columns: Mapping[str, np.ndarray | Sequence[float]],
        *,
        message_type: str | None = None,
        units: Mapping[str, str] | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Write a whole channel: ``t_ns`` (absolute epoch ns, non-decreasing) and one array per field.

        The channel is registered on the first call (later calls append to it and must give the same
        fields). ``message_type`` names the schema (default ``workbench_msgs/msg/<Fields>``); channels
        with the same fields share it. ``units`` and ``metadata`` go into the channel metadata.
        Returns the number of messages written. NaN and infinities travel as they are (float fields).
        """
        self._check_open()
        t = np.asarray(t_ns)
        if t.ndim != 1 or not (np.issubdtype(t.dtype, np.integer) or (t.size == 0 and t.dtype == float)):
            raise TypeError(f"{topic}: t_ns must be a 1-d integer array of nanoseconds, got {t.dtype} {t.shape}")
        t = t.astype(np.int64, copy=False)
        n = len(t)
        if n and (t.min() < 0 or t.max() > CDR_SEC_MAX * NS_PER_S + NS_PER_S - 1):
            raise ValueError(f"{topic}: t_ns outside the log time range [0, 2**31 s) of the CDR header stamp")
        if n > 1 and (np.diff(t) < 0).any():
            raise ValueError(f"{topic}: t_ns must be non-decreasing")
        if not columns:
            raise ValueError(f"{topic}: no value columns")
        fields: list[tuple[str, str]] = []
        arrays: list[np.ndarray] = []
        for name, values in columns.items():
            if not _FIELD_NAME.match(name):
                raise ValueError(f"{topic}: field name {name!r} is not a ROS 2 field name (lower_snake_case)")
            a = np.asarray(values)
            if a.shape != (n,):
                raise ValueError(f"{topic}: column {name!r} has shape {a.shape}, t_ns has {n} samples")
            if a.dtype.name not in ROS2_TYPES:
                raise TypeError(f"{topic}: column {name!r} is {a.dtype}; supported: {sorted(ROS2_TYPES)}")
            fields.append((name, ROS2_TYPES[a.dtype.name]))
            arrays.append(a)
        channel = self._channels.get(topic)
        if channel is None:
            type_name = message_type or "workbench_msgs/msg/" + "".join(
                part.capitalize() for name, _ in fields for part in name.split("_"))
            if not _TYPE_NAME.match(type_name):
                raise ValueError(f"{topic}: message type {type_name!r} is not a valid type name")
            sid = self._schema_id(type_name, ROS2_SCHEMA_ENCODING, ros2_schema(fields).encode())
            meta = {"units": json.dumps({name: (units or {}).get(name, "") for name, _ in fields}, sort_keys=True)}
            meta.update(metadata or {})
            channel = self._channel(topic, sid, CDR_MESSAGE_ENCODING, meta)
            self._fields[topic] = fields
        elif self._fields.get(topic) != fields:
            raise ValueError(f"{topic}: fields {fields} differ from the channel's {self._fields.get(topic)}")
        if n == 0:
            return 0
        self._flush_pending()
        dtype = _record_dtype(fields)
        template = np.zeros((), dtype)  # the bytes every message of the channel shares (padding zero)
        template["op"] = Opcode.MESSAGE
        template["length"] = dtype.itemsize - 9
        template["channel"] = channel.id
        template["encapsulation"] = CDR_LE
        template["frame_id_length"] = 1
        rec = np.empty(n, dtype)
        rec.view(np.uint8).reshape(n, dtype.itemsize)[:] = np.frombuffer(template.tobytes(), np.uint8)
        seq0 = self._sequence[channel.id]
        rec["sequence"] = (np.arange(seq0, seq0 + n, dtype=np.uint64) & 0xFFFFFFFF).astype(np.uint32)
        rec["log_time"] = t
        rec["publish_time"] = t
        sec, nanosec = np.divmod(t, NS_PER_S)
        rec["sec"] = sec
        rec["nanosec"] = nanosec
        for (name, _), a in zip(fields, arrays, strict=True):
            rec[name] = a
        raw = rec.view(np.uint8).reshape(-1).data
        per_chunk = max(1, self._chunk_size // dtype.itemsize)
        index_dtype = np.dtype([("t", "<u8"), ("offset", "<u8")])
        for lo in range(0, n, per_chunk):
            hi = min(n, lo + per_chunk)
            entries = np.empty(hi - lo, index_dtype)
            entries["t"] = t[lo:hi]
            entries["offset"] = np.arange(hi - lo, dtype=np.uint64) * dtype.itemsize
            self._write_chunk(raw[lo * dtype.itemsize: hi * dtype.itemsize], int(t[lo]), int(t[hi - 1]),
                              {channel.id: entries.tobytes()}, hi - lo)
        self._sequence[channel.id] = seq0 + n
        self._counts[channel.id] += n
        self._stream.flush()
        return n

    def add_plot(self, title: str, panels: Sequence[Sequence[str]]) -> None:
        """Add a tab to the Foxglove layout attached at close: stacked Plot panels of message paths."""
        self._check_open()
        self._plots.append((str(title), [list(p) for p in panels]))

    # -- JSON messages -------------------------------------------------------------------------
    def register(self, topic: str, schema: Mapping[str, Any], *, message_type: str | None = None) -> int:
        """Declare a JSON ``topic`` with a JSON Schema (optional: ``write`` infers one from the first message)."""
        self._check_open()
        name = message_type or str(schema.get("title") or topic)
        sid = self._schema_id(name, SCHEMA_ENCODING, json.dumps(dict(schema), sort_keys=True).encode())
        channel = self._channel(topic, sid, MESSAGE_ENCODING, {})
        self._fields[topic] = None
        return channel.id

    def write(self, topic: str, t_ns: int, message: Mapping[str, Any], *, message_type: str | None = None) -> None:
        """Append one JSON message: ``t_ns`` (int ns, the MCAP log time) and a flat or nested JSON object.

        ``message_type`` names the inferred schema (shared by every topic that gives the same name).
        """
        self._check_open()
        if isinstance(t_ns, bool) or not isinstance(t_ns, int | np.integer):
            raise TypeError(f"{topic}: t_ns must be an int of nanoseconds, got {type(t_ns).__name__}")
        t_ns = int(t_ns)
        if not 0 <= t_ns <= INT64_MAX:
            raise ValueError(f"{topic}: t_ns={t_ns} is outside the log time range [0, 2**63) of int64 t_ns")
        if TIMESTAMP_KEY in message:
            raise ValueError(f"{topic}: {TIMESTAMP_KEY!r} is reserved (it is written from t_ns)")
        body = {TIMESTAMP_KEY: {"sec": t_ns // NS_PER_S, "nsec": t_ns % NS_PER_S}}
        body.update({str(k): _jsonable(v, topic, str(k)) for k, v in message.items()})
        channel = self._channels.get(topic)
        if channel is None:
            cid = self.register(topic, infer_schema(message_type or topic, message), message_type=message_type)
        elif self._fields.get(topic) is not None:
            raise ValueError(f"{topic} is a column (CDR) channel: write it with write_columns")
        else:
            cid = channel.id
        data = json.dumps(body, separators=(",", ":"), allow_nan=False).encode()
        seq = self._sequence[cid]
        self._pending.append((cid, seq & 0xFFFFFFFF, t_ns, data))
        self._pending_bytes += MESSAGE_HEADER_SIZE + len(data)
        self._sequence[cid] = seq + 1
        self._counts[cid] += 1
        if self._last_flush_t_ns is None:
            self._last_flush_t_ns = t_ns
        if (len(self._pending) >= self._flush_every_n or self._pending_bytes >= self._chunk_size
                or t_ns - self._last_flush_t_ns >= self._flush_interval_ns):
            self.flush(t_ns)

    def _flush_pending(self) -> None:
        if not self._pending:
            return
        parts = []
        index: dict[int, list[tuple[int, int]]] = {}
        offset = 0
        for cid, seq, t, data in self._pending:
            parts.append(struct.pack("<BQHIQQ", Opcode.MESSAGE, MESSAGE_HEADER_SIZE - 9 + len(data), cid, seq, t, t))
            parts.append(data)
            index.setdefault(cid, []).append((t, offset))
            offset += MESSAGE_HEADER_SIZE + len(data)
        times = [p[2] for p in self._pending]
        entries = {cid: b"".join(struct.pack("<QQ", t, o) for t, o in sorted(e)) for cid, e in index.items()}
        n = len(self._pending)
        self._pending = []
        self._pending_bytes = 0
        self._write_chunk(b"".join(parts), min(times), max(times), entries, n)

    def flush(self, t_ns: int | None = None) -> None:
        """End the chunk of JSON messages in progress and push it to the file (what a crash keeps)."""
        self._check_open()
        self._flush_pending()
        self._stream.flush()
        self._last_flush_t_ns = t_ns

    # -- finishing -----------------------------------------------------------------------------
    def close(self) -> None:
        """Write the layout, summary, indexes and CRCs; fsync and close the file if this recorder opened it."""
        if self.closed:
            return
        try:
            self._flush_pending()
            if self._plots:
                self.attach(LAYOUT_ATTACHMENT, json.dumps(foxglove_layout(self._plots), indent=1).encode(),
                            "application/json")
            self.closed = True
            self._finish()
            self._stream.flush()
            if self._owns_stream and self._fsync:
                os.fsync(self._stream.fileno())
        finally:
            self.closed = True
            if self._owns_stream:
                self._stream.close()

    def _finish(self) -> None:
        self._emit(_record_bytes(DataEnd(data_section_crc=self._data_crc)))
        summary_start = self._offset
        groups: list[tuple[int, list[McapRecord]]] = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                message_count=self.n_messages, schema_count=len(self._schemas),
                channel_count=len(self._channels), attachment_count=len(self._attachment_indexes),
                metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
                message_start_time=self._t_min or 0, message_end_time=self._t_max or 0,
                channel_message_counts=dict(self._counts))]),
            (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes)),
            (Opcode.METADATA_INDEX, list(self._metadata_indexes)),
        ]
        summary = bytearray()
        offsets = []
        for opcode, records in groups:
            start = len(summary)
            for r in records:
                summary += _record_bytes(r)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=len(summary) - start))
        summary_offset_start = summary_start + len(summary)
        for so in offsets:
            summary += _record_bytes(so)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._stream.write(bytes(summary) + footer_head + struct.pack("<I", crc) + MAGIC)


# -- reading -----------------------------------------------------------------------------------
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
    channel_metadata: dict[str, dict[str, str]] = field(default_factory=dict)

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


def _json_frame(topic: str, times: list[int], rows: list[dict[str, Any]], schema: Mapping[str, Any]) -> pd.DataFrame:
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


_READERS: dict[int, Callable[[ReadDataStream], Any]] = {
    Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read, Opcode.STATISTICS: Statistics.read,
    Opcode.CHUNK_INDEX: ChunkIndex.read, Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
    Opcode.METADATA_INDEX: MetadataIndex.read, Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    Opcode.METADATA: Metadata.read, Opcode.HEADER: Header.read,
}


def _parse(opcode: int, body: bytes) -> Any:
    return _READERS[opcode](ReadDataStream(BytesIO(body)))


class McapRecording(Mapping[str, pd.DataFrame]):
    """An MCAP recording opened and checked (see the module docstring); ``rec[topic]`` decodes one channel.

    Attributes: ``path``, ``library``, ``session``, ``metadata`` (name → dict), ``attachments``
    (name → bytes), ``manifest``, ``layout``, ``schemas`` (topic → JSON Schema, or for ``ros2msg``
    ``{"title", "ros2msg"}``), ``schema_names``, ``channel_metadata``, ``units`` (topic → field →
    unit), ``message_counts``, ``data_section_crc``, ``n_chunks``, ``start_ns`` (the session's, else
    the first log time). Decoded channels are cached.
    """

    def __init__(self, path: Path | str, *, label: str | None = None, require_data_crc: bool = True):
        self.path = Path(path)
        self.label = label or str(self.path)
        self._cache: dict[str, pd.DataFrame] = {}
        try:
            self._open(require_data_crc)
        except FormatError:
            raise
        except (McapError, struct.error, KeyError, IndexError, ValueError, UnicodeDecodeError,
                OverflowError, MemoryError, EOFError) as exc:
            raise FormatError(self.label, f"corrupted: {type(exc).__name__}: {exc}") from exc

    def _fail(self, problem: str) -> FormatError:
        return FormatError(self.label, problem)

    def _open(self, require_data_crc: bool) -> None:
        try:
            size = self.path.stat().st_size
            f = open(self.path, "rb")  # noqa: SIM115 - closed below
        except FileNotFoundError:
            raise self._fail("file does not exist") from None
        except OSError as exc:
            raise self._fail(f"cannot open: {exc.strerror}") from exc
        minimum = 2 * MAGIC_SIZE + DATA_END_RECORD_SIZE + FOOTER_RECORD_SIZE
        with f:
            if size < minimum:
                raise self._fail(f"truncated: {size} bytes, an MCAP file has at least {minimum}")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                self._check_file(mm, size, require_data_crc)

    def _check_file(self, mm: mmap.mmap, size: int, require_data_crc: bool) -> None:
        if mm[:MAGIC_SIZE] != MAGIC:
            raise self._fail("not an MCAP file (bad magic at the start)")
        if mm[size - MAGIC_SIZE:] != MAGIC:
            raise self._fail("truncated or corrupted: no MCAP magic at the end")
        footer_at = size - MAGIC_SIZE - FOOTER_RECORD_SIZE
        op, length, summary_start, summary_offset_start, summary_crc = struct.unpack_from("<BQQQI", mm, footer_at)
        if op != Opcode.FOOTER or length != 20:
            raise self._fail("truncated or corrupted: no footer record before the end magic")
        if summary_crc == 0:
            raise self._fail("written without a summary CRC")
        if not MAGIC_SIZE < summary_start <= footer_at:
            raise self._fail(f"footer points to summary offset {summary_start} outside the file")
        crc = zlib.crc32(mm[summary_start: size - MAGIC_SIZE - 4])
        if crc != summary_crc:
            raise self._fail(f"summary CRC mismatch: expected {summary_crc}, computed {crc}")
        # summary section
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        chunk_indexes: list[ChunkIndex] = []
        stats: Statistics | None = None
        for opcode, body, _ in self._records(mm, summary_start, footer_at, "the summary"):
            if opcode == Opcode.SCHEMA:
                s = _parse(opcode, body)
                schemas[s.id] = s
            elif opcode == Opcode.CHANNEL:
                c = _parse(opcode, body)
                channels[c.id] = c
            elif opcode == Opcode.CHUNK_INDEX:
                chunk_indexes.append(_parse(opcode, body))
            elif opcode == Opcode.STATISTICS:
                stats = _parse(opcode, body)
        # data end and the data-section CRC
        data_end_at = summary_start - DATA_END_RECORD_SIZE
        op, length, data_crc = struct.unpack_from("<BQI", mm, data_end_at)
        if op != Opcode.DATA_END or length != 4:
            raise self._fail("truncated or corrupted: no data-end record before the summary")
        if require_data_crc and data_crc == 0:
            raise self._fail("written without a data-section CRC")
        if data_crc:
            crc = 0
            for lo in range(0, data_end_at, _CRC_BLOCK):
                crc = zlib.crc32(mm[lo: min(data_end_at, lo + _CRC_BLOCK)], crc)
            if crc != data_crc:
                raise self._fail(f"data-section CRC mismatch: expected {data_crc}, computed {crc}")
        # top-level records of the data section: framing, header, metadata, attachments, chunk offsets
        library = ""
        metadata: dict[str, dict[str, str]] = {}
        attachments: dict[str, bytes] = {}
        chunk_offsets = []
        first = True
        for opcode, body, offset in self._records(mm, MAGIC_SIZE, data_end_at, "the data section"):
            if first and opcode != Opcode.HEADER:
                raise self._fail("the first record is not a header")
            first = False
            if opcode == Opcode.HEADER:
                library = _parse(opcode, body).library
            elif opcode == Opcode.METADATA:
                m = _parse(opcode, body)
                metadata[m.name] = dict(m.metadata)
            elif opcode == Opcode.ATTACHMENT:
                a = Attachment.read(ReadDataStream(BytesIO(body)))
                (stored,) = struct.unpack_from("<I", body, len(body) - 4)
                if stored and stored != zlib.crc32(body[:-4]):
                    raise self._fail(f"attachment {a.name!r}: CRC mismatch")
                attachments[a.name] = bytes(a.data)
            elif opcode == Opcode.CHUNK:
                chunk_offsets.append(offset)
            elif opcode == Opcode.SCHEMA:
                s = _parse(opcode, body)
                schemas.setdefault(s.id, s)
            elif opcode == Opcode.CHANNEL:
                c = _parse(opcode, body)
                channels.setdefault(c.id, c)
            elif opcode == Opcode.MESSAGE:
                raise self._fail("a message outside any chunk (this reader expects chunked files)")
        if sorted(chunk_offsets) != sorted(ci.chunk_start_offset for ci in chunk_indexes):
            raise self._fail(f"the chunk index lists {len(chunk_indexes)} chunks, the data section holds "
                             f"{len(chunk_offsets)}")
        for c in channels.values():
            if c.schema_id and c.schema_id not in schemas:
                raise self._fail(f"channel {c.topic!r} refers to unknown schema id {c.schema_id}")
        self.library = library
        self.metadata = metadata
        self.session = metadata.get(SESSION_METADATA, {})
        self.attachments = attachments
        self.data_section_crc = data_crc
        self.n_chunks = len(chunk_indexes)
        self._chunk_indexes = sorted(chunk_indexes, key=lambda ci: ci.chunk_start_offset)
        self._channels = {c.topic: c for c in sorted(channels.values(), key=lambda c: c.id)}
        self._schemas = schemas
        counts = stats.channel_message_counts if stats is not None else {}
        self.message_counts = {c.topic: int(counts.get(c.id, 0)) for c in self._channels.values()}
        self.schema_names = {t: schemas[c.schema_id].name if c.schema_id else "" for t, c in self._channels.items()}
        self.schemas = {t: self._schema_dict(c) for t, c in self._channels.items()}
        self.channel_metadata = {t: dict(c.metadata) for t, c in self._channels.items()}
        self.units: dict[str, dict[str, str]] = {}
        for t, meta in self.channel_metadata.items():
            try:
                self.units[t] = {str(k): str(v) for k, v in json.loads(meta.get("units", "{}")).items()}
            except ValueError:
                self.units[t] = {}
        start = self.session.get(START_KEY)
        first_t = stats.message_start_time if stats is not None and stats.message_count else 0
        self.start_ns = int(start) if start is not None and start.isdigit() else int(first_t)

    def _schema_dict(self, channel: Channel) -> dict[str, Any]:
        schema = self._schemas.get(channel.schema_id)
        if schema is None:
            return {}
        if schema.encoding == SCHEMA_ENCODING:
            return dict(json.loads(schema.data))
        return {"title": schema.name, schema.encoding: bytes(schema.data).decode(errors="replace")}

    def _records(self, buf: Any, start: int, stop: int, where: str) -> Iterator[tuple[int, bytes, int]]:
        """(opcode, body, offset) of each record in ``buf[start:stop]``, checking that they tile it."""
        pos = start
        while pos < stop:
            if pos + 9 > stop:
                raise self._fail(f"truncated or corrupted record framing in {where} at offset {pos}")
            opcode, length = struct.unpack_from("<BQ", buf, pos)
            if pos + 9 + length > stop:
                raise self._fail(f"truncated or corrupted: a record at offset {pos} in {where} has length "
                                 f"{length}, past the end of {where}")
            yield opcode, bytes(buf[pos + 9: pos + 9 + length]) if opcode != Opcode.CHUNK else b"", pos
            pos += 9 + length

    # -- Mapping -----------------------------------------------------------------------------
    def __getitem__(self, topic: str) -> pd.DataFrame:
        if topic not in self._channels:
            raise KeyError(topic)
        if topic not in self._cache:
            self._cache[topic] = self._decode(self._channels[topic])
        return self._cache[topic]

    def __iter__(self) -> Iterator[str]:
        return iter(self._channels)

    def __len__(self) -> int:
        return len(self._channels)

    def __repr__(self) -> str:
        return f"McapRecording({str(self.path)!r}, {len(self)} channels, {sum(self.message_counts.values())} messages)"

    @property
    def channels(self) -> McapRecording:
        """This mapping itself (so code written for :class:`McapData` ``.channels`` keeps working)."""
        return self

    @property
    def manifest(self) -> dict[str, Any] | None:
        raw = self.attachments.get(MANIFEST_ATTACHMENT)
        return None if raw is None else json.loads(raw)

    @property
    def layout(self) -> dict[str, Any] | None:
        raw = self.attachments.get(LAYOUT_ATTACHMENT)
        return None if raw is None else json.loads(raw)

    # -- decoding ----------------------------------------------------------------------------
    def _chunks_of(self, channel_id: int) -> Iterator[bytes]:
        """Decompressed, CRC-checked records of every chunk holding ``channel_id``, in file order."""
        with open(self.path, "rb") as f:
            for ci in self._chunk_indexes:
                if channel_id not in ci.message_index_offsets:
                    continue
                raw = os.pread(f.fileno(), ci.chunk_length, ci.chunk_start_offset)
                where = f"the chunk at offset {ci.chunk_start_offset}"
                if len(raw) != ci.chunk_length:
                    raise self._fail(f"truncated: {where} ends early")
                op, length, _, _, usize, ucrc, clen_name = struct.unpack_from("<BQQQQII", raw, 0)
                if op != Opcode.CHUNK or 9 + length != ci.chunk_length:
                    raise self._fail(f"corrupted: no chunk record at offset {ci.chunk_start_offset}")
                name_end = 41 + clen_name
                compression = raw[41:name_end].decode()
                (dlen,) = struct.unpack_from("<Q", raw, name_end)
                data = memoryview(raw)[name_end + 8: name_end + 8 + dlen]
                if len(data) != dlen:
                    raise self._fail(f"corrupted: {where} is shorter than its data length")
                if compression == "zstd":
                    try:
                        records = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
                    except zstandard.ZstdError as exc:
                        raise self._fail(f"corrupted zstd chunk at offset {ci.chunk_start_offset}: {exc}") from exc
                elif compression == "":
                    records = bytes(data)
                else:
                    raise self._fail(f"{where} uses compression {compression!r}; this reader knows zstd")
                if len(records) != usize:
                    raise self._fail(f"{where} decompresses to {len(records)} bytes, its header says {usize}")
                if ucrc == 0:
                    raise self._fail(f"{where} was written without a CRC")
                if zlib.crc32(records) != ucrc:
                    raise self._fail(f"CRC mismatch in {where}")
                yield records

    def _messages(self, records: bytes, channel_id: int) -> Iterator[tuple[int, bytes]]:
        """(log time, data) of the messages of one channel in decompressed chunk records."""
        pos, stop = 0, len(records)
        while pos < stop:
            if pos + 9 > stop:
                raise self._fail("corrupted record framing inside a chunk")
            opcode, length = struct.unpack_from("<BQ", records, pos)
            if pos + 9 + length > stop:
                raise self._fail("corrupted record framing inside a chunk")
            if opcode == Opcode.MESSAGE:
                cid, _, log_time = struct.unpack_from("<HIQ", records, pos + 9)
                if cid == channel_id:
                    yield log_time, records[pos + MESSAGE_HEADER_SIZE: pos + 9 + length]
            pos += 9 + length

    def _decode(self, channel: Channel) -> pd.DataFrame:
        topic = channel.topic
        schema = self._schemas.get(channel.schema_id)
        if channel.message_encoding == CDR_MESSAGE_ENCODING and schema is not None \
                and schema.encoding == ROS2_SCHEMA_ENCODING:
            fields = _parse_ros2_schema(bytes(schema.data).decode(errors="replace"))
            if fields is None:
                raise self._fail(f"{topic}: ros2msg schema {schema.name!r} is not a fixed-size workbench message")
            return self._decode_cdr(channel, fields)
        if channel.message_encoding != MESSAGE_ENCODING:
            raise self._fail(f"{topic}: message encoding {channel.message_encoding!r} cannot be decoded here")
        times: list[int] = []
        rows: list[dict[str, Any]] = []
        for records in self._chunks_of(channel.id):
            for log_time, data in self._messages(records, channel.id):
                try:
                    body = json.loads(data)
                except ValueError as exc:
                    raise self._fail(f"a message on {topic} at log time {log_time} is not JSON: {exc}") from exc
                if not isinstance(body, dict):
                    raise self._fail(f"a message on {topic} at log time {log_time} is not a JSON object")
                body.pop(TIMESTAMP_KEY, None)
                flat: dict[str, Any] = {}
                _flatten(body, "", flat)
                times.append(log_time)
                rows.append(flat)
        return _json_frame(topic, times, rows, self.schemas[topic])

    def _decode_cdr(self, channel: Channel, fields: list[tuple[str, str]]) -> pd.DataFrame:
        dtype = _record_dtype(fields)
        size = dtype.itemsize
        template = np.zeros((), dtype)
        template["op"] = Opcode.MESSAGE
        template["length"] = size - 9
        template["channel"] = channel.id
        template["encapsulation"] = CDR_LE
        template["frame_id_length"] = 1
        # bytes every record of the channel must have: opcode, length, channel id, CDR encapsulation,
        # frame id length and terminator (not the padding, which other writers may fill)
        fixed = np.r_[0:11, 31:35, 43:48]
        expected = np.frombuffer(template.tobytes(), np.uint8)[fixed]
        views = []
        for records in self._chunks_of(channel.id):
            n, rest = divmod(len(records), size)
            raw = np.frombuffer(records, np.uint8)
            if rest or not (raw.reshape(n, size)[:, fixed] == expected).all():
                # a chunk shared with other channels (or damaged): pick this channel's records one by one
                picked = bytearray()
                for log_time, data in self._messages(records, channel.id):
                    if len(data) != size - MESSAGE_HEADER_SIZE:
                        raise self._fail(f"{channel.topic}: a message of {len(data)} bytes, the schema says "
                                         f"{size - MESSAGE_HEADER_SIZE}")
                    picked += struct.pack("<BQHIQQ", Opcode.MESSAGE, size - 9, channel.id, 0, log_time, log_time)
                    picked += data
                raw = np.frombuffer(bytes(picked), np.uint8)
                n = len(raw) // size
                if not (raw.reshape(n, size)[:, fixed] == expected).all():
                    raise self._fail(f"{channel.topic}: a message is not little-endian CDR with an empty frame id")
            views.append(raw.view(dtype))
        total = sum(len(v) for v in views)
        cols: dict[str, np.ndarray] = {"t_ns": np.empty(total, np.int64)}
        for name, _ in fields:
            cols[name] = np.empty(total, dtype[name].newbyteorder("="))
        pos = 0
        for v in views:
            cols["t_ns"][pos: pos + len(v)] = v["log_time"]
            for name, _ in fields:
                cols[name][pos: pos + len(v)] = v[name]
            pos += len(v)
        df = pd.DataFrame(cols, copy=False)
        df.attrs["topic"] = channel.topic
        df.attrs["units"] = self.units.get(channel.topic, {})
        return df


def open_mcap(path: Path | str, *, label: str | None = None, require_data_crc: bool = True) -> McapRecording:
    """Open and check an MCAP file (footer, summary CRC, data-section CRC); channels decode on access."""
    return McapRecording(path, label=label, require_data_crc=require_data_crc)


def read_mcap(
    path: Path | str,
    *,
    topics: Iterable[str] | None = None,
    label: str | None = None,
    require_data_crc: bool = True,
) -> McapData:
    """Read and validate an MCAP file: every channel (or only ``topics``) decoded into a DataFrame.

    ``label`` names the file in errors. Raises :class:`FormatError` for a missing, truncated or
    corrupted file, a bad CRC, a file written without the data-section CRC (unless
    ``require_data_crc=False``) or a message that cannot be decoded. Chunks of channels not asked
    for are still CRC-checked (their bytes through the data-section CRC, their contents decoded
    only with ``topics=None``).
    """
    rec = open_mcap(path, label=label, require_data_crc=require_data_crc)
    wanted = list(rec) if topics is None else [t for t in topics if t in rec]
    return McapData(
        path=rec.path,
        channels={t: rec[t] for t in wanted},
        schemas=dict(rec.schemas),
        metadata=rec.metadata,
        attachments=rec.attachments,
        message_counts=dict(rec.message_counts),
        library=rec.library,
        data_section_crc=rec.data_section_crc,
        n_chunks=rec.n_chunks,
        session=dict(rec.session),
        channel_metadata=dict(rec.channel_metadata),
    )
