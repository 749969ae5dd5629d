"""MCAP recordings: round trip, session + manifest up front, flush period, damaged files, Foxglove's reader."""

import io
import json
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from workbench.datasets import FormatError, McapRecorder, StoreError, mcap_io, open_mcap, read_mcap

JS_DIR = Path(__file__).resolve().parents[1] / "js"
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6)
FIELDS = {
    "/rig/load_cell/force": {"force_n": st.floats(allow_nan=False, allow_infinity=False)},
    "/rig/command/duty": {"duty": st.floats(-1, 1), "saturated": st.booleans()},
    "/rig/events": {"event": TEXT, "code": st.integers(-(2**63), 2**63 - 1)},
}


@st.composite
def message_lists(draw):
    n = draw(st.integers(0, 60))
    out = []
    for _ in range(n):
        topic = draw(st.sampled_from(sorted(FIELDS)))
        t_ns = draw(st.integers(0, 2**63 - 1))
        out.append((topic, t_ns, {k: draw(s) for k, s in FIELDS[topic].items()}))
    return out


def _expected(messages):
    frames = {}
    for topic in sorted({m[0] for m in messages}):
        rows = [(t, body) for tp, t, body in messages if tp == topic]
        df = pd.DataFrame.from_records([b for _, b in rows])
        df.insert(0, "t_ns", np.array([t for t, _ in rows], dtype=np.int64))
        frames[topic] = df
    return frames


@settings(derandomize=True, deadline=None, max_examples=40)
@given(message_lists())
def test_round_trip_is_the_identity(tmp_path_factory, messages):
    path = tmp_path_factory.mktemp("mcap") / "r.mcap"
    with McapRecorder(path, session={"rig": "sim", "seed": 7}, manifest={"id": "acq-x"},
                      flush_interval_ns=10**9, start_ns=1_700_000_000 * 10**9) as rec:
        for topic, t_ns, body in messages:
            rec.write(topic, t_ns, body)
    data = read_mcap(path)
    expected = _expected(messages)
    assert sorted(data.channels) == sorted(expected)
    for topic, df in expected.items():
        pd.testing.assert_frame_equal(data.channels[topic], df, check_dtype=True)
    assert data.session == {"rig": "sim", "seed": "7", "start_ns": str(1_700_000_000 * 10**9)}
    assert data.manifest == {"id": "acq-x"}


def test_messages_carry_foxglove_time_and_a_json_schema(tmp_path):
    path = tmp_path / "r.mcap"
    t_ns = 1_700_000_000_123_456_789
    with McapRecorder(path) as rec:
        rec.write("/rig/load_cell/force", t_ns, {"force_n": 1.5, "nested": {"a": 1}})
    with open(path, "rb") as f:
        schema, channel, message = next(iter(make_reader(f, validate_crcs=True).iter_messages()))
    body = json.loads(message.data)
    assert body["timestamp"] == {"sec": t_ns // 10**9, "nsec": t_ns % 10**9}
    assert message.log_time == t_ns and channel.message_encoding == "json"
    assert schema.encoding == "jsonschema"
    assert json.loads(schema.data)["properties"]["timestamp"]["properties"].keys() == {"sec", "nsec"}
    df = read_mcap(path).channels["/rig/load_cell/force"]
    assert list(df.columns) == ["t_ns", "force_n", "nested.a"] and df["t_ns"].iloc[0] == t_ns


def test_nan_travels_as_null_and_infinity_is_refused(tmp_path):
    path = tmp_path / "r.mcap"
    with McapRecorder(path) as rec:
        rec.write("/x", 0, {"v": 1.0})
        rec.write("/x", 1, {"v": float("nan")})
        with pytest.raises(ValueError, match="infinit"):
            rec.write("/x", 2, {"v": float("inf")})
        with pytest.raises(ValueError, match="reserved"):
            rec.write("/x", 3, {"timestamp": 1})
        for bad in (-1, 2**63):
            with pytest.raises(ValueError, match="log time range"):
                rec.write("/x", bad, {"v": 1.0})
    v = read_mcap(path).channels["/x"]["v"]
    assert v.dtype == np.float64 and v.iloc[0] == 1.0 and np.isnan(v.iloc[1]) and len(v) == 2


def test_session_and_manifest_come_right_after_the_header(tmp_path):
    path = tmp_path / "r.mcap"
    with McapRecorder(path, session={"stiffness_n_per_m": 1e5}, manifest={"stage": "acquire"}) as rec:
        for i in range(10):
            rec.write("/x", i, {"v": i})
    kinds = [type(r).__name__ for r in StreamReader(str(path), validate_crcs=True).records]
    assert kinds[:3] == ["Header", "Metadata", "Attachment"]


def test_flushes_at_least_every_0_2_s_of_recorded_time(tmp_path):
    path = tmp_path / "r.mcap"
    ts_s = 0.001
    n = 2000  # 2 s at 1 kHz
    with McapRecorder(path) as rec:
        for i in range(n):
            rec.write("/rig/load_cell/force", int(round(i * ts_s * 1e9)), {"force_n": float(i)})
    with open(path, "rb") as f:
        chunks = make_reader(f, validate_crcs=True).get_summary().chunk_indexes
    spans_ns = [c.message_end_time - c.message_start_time for c in chunks]
    assert len(chunks) >= 2.0 / 0.2
    assert max(spans_ns) <= 200_000_000


def test_a_killed_recorder_keeps_what_was_flushed(tmp_path):
    """The bytes on disk before finish() (what SIGKILL leaves) hold every flushed message."""
    buffer = io.BytesIO()
    rec = McapRecorder(buffer, flush_interval_ns=10**8)
    for i in range(1000):
        rec.write("/x", i * 1_000_000, {"v": i})
    on_disk = buffer.getvalue()  # never finished
    path = tmp_path / "killed.mcap"
    path.write_bytes(on_disk)
    with pytest.raises(FormatError, match="truncated"):
        read_mcap(path)
    messages = []
    stream = StreamReader(io.BytesIO(on_disk), validate_crcs=True)
    with pytest.raises(Exception):  # noqa: B017 - the stream ends without a footer
        for r in stream.records:
            if type(r).__name__ == "Message":
                messages.append(r)
    assert len(messages) >= 900


def _recording(tmp_path, n=3000):
    path = tmp_path / "recording.mcap"
    with McapRecorder(path, session={"rig": "sim"}, manifest={"id": "acq-x"}) as rec:
        for i in range(n):
            rec.write("/rig/load_cell/force", i * 1_000_000, {"force_n": float(i) * 0.25})
            rec.write("/rig/command/duty", i * 1_000_000, {"duty": 0.1})
    return path


def test_flipped_byte_in_a_chunk_names_the_file(tmp_path):
    path = _recording(tmp_path)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="recording.mcap") as info:
        read_mcap(path)
    assert isinstance(info.value, StoreError) and isinstance(info.value, ValueError)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 7))
def test_any_flipped_bit_anywhere_is_caught(tmp_path_factory, where, bit):
    folder = tmp_path_factory.mktemp("flip")
    path = _recording(folder, n=300)
    data = bytearray(path.read_bytes())
    data[int(where * len(data))] ^= 1 << bit
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="recording.mcap"):
        read_mcap(path)


@pytest.mark.parametrize("keep", [0.0, 0.1, 0.5, 0.9, 0.999])
def test_truncated_file_names_the_file(tmp_path, keep):
    path = _recording(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(FormatError, match=r"recording\.mcap.*(truncated|magic|length)"):
        read_mcap(path)


def test_file_without_data_section_crc_is_refused(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "plain.mcap"
    with open(path, "wb") as f:
        w = Writer(f)  # the mcap default: no data-section CRC
        w.start()
        w.finish()
    with pytest.raises(FormatError, match="data-section CRC"):
        read_mcap(path)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="does not exist"):
        read_mcap(tmp_path / "none.mcap")


def test_independent_reader_agrees(tmp_path):
    """@mcap/core (the reader Foxglove uses) validates the CRCs and counts the same messages."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the independent MCAP reader check needs node 20")
    if not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        pytest.skip(f"{JS_DIR}/node_modules is missing: run `npm ci --prefix {JS_DIR}`")
    path = _recording(tmp_path)
    ours = read_mcap(path)
    run = subprocess.run([node, str(JS_DIR / "read_mcap.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120, cwd=JS_DIR)
    assert run.returncode == 0, run.stdout + run.stderr
    theirs = json.loads(run.stdout)
    assert theirs["ok"]
    assert theirs["indexed"]["messages_per_topic"] == ours.message_counts
    assert theirs["stream"]["messages_per_topic"] == ours.message_counts
    assert theirs["stream"]["data_section_crc"] == ours.data_section_crc != 0
    assert theirs["indexed"]["metadata"] == [{"name": "session", "metadata": ours.session}]
    assert [a["name"] for a in theirs["indexed"]["attachments"]] == ["manifest.json"]
    assert all(s == {"encoding": "jsonschema", "message_encoding": "json"}
               for s in theirs["indexed"]["schemas"].values())
    assert int(theirs["indexed"]["last_log_time_ns"]) == int(ours.channels["/rig/load_cell/force"]["t_ns"].max())

    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0x01
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    run = subprocess.run([node, str(JS_DIR / "read_mcap.mjs"), str(bad)], capture_output=True, text=True,
                         timeout=120, cwd=JS_DIR)
    assert run.returncode == 1 and not json.loads(run.stdout)["ok"]


# -- column channels (ros2msg / CDR, written in bulk) ------------------------------------------
T0_NS = 1_765_000_000_000_000_000  # 2025-12-06, an acquisition clock


def _columns_recording(path, n=3000, chunk_size=1024 * 1024, runs=("/a", "/b")):
    t = T0_NS + np.arange(n, dtype=np.int64) * 1_000_000
    rng = np.random.default_rng(3)
    force = rng.normal(size=n) * 1e4
    force[7] = np.nan
    force[8] = np.inf
    with McapRecorder(path, session={"rig": "sim"}, manifest={"id": "val-x"}, start_ns=T0_NS,
                      chunk_size=chunk_size) as rec:
        for run in runs:
            rec.write_columns(run + "/rig/load_cell/force", t, {"force_n": force},
                              message_type="workbench_msgs/msg/Force", units={"force_n": "N"},
                              metadata={"rig_id": "sim-1"})
            rec.write_columns(run + "/rig/actuator/state", t,
                              {"pressure_a_pa": force * 10, "k": np.arange(n), "ok": force > 0,
                               "f32": force.astype(np.float32)},
                              message_type="workbench_msgs/msg/State")
            rec.write(run + "/rig/events", int(t[5]), {"kind": "limit", "detail": "force", "k": 5},
                      message_type="workbench_msgs/msg/Event")
            rec.add_plot(run, [[run + "/rig/load_cell/force.force_n"]])
    return path, t, force


def test_columns_round_trip_bit_for_bit(tmp_path):
    path, t, force = _columns_recording(tmp_path / "c.mcap", chunk_size=4096)
    rec = open_mcap(path)
    df = rec["/a/rig/load_cell/force"]
    assert list(df.columns) == ["t_ns", "force_n"] and df["t_ns"].dtype == np.int64
    assert np.array_equal(df["t_ns"].to_numpy(), t)
    assert np.array_equal(df["force_n"].to_numpy(), force, equal_nan=True)  # NaN and inf travel as they are
    st_ = rec["/b/rig/actuator/state"]
    assert st_.dtypes.to_dict() == {"t_ns": np.int64, "pressure_a_pa": np.float64, "k": np.int64,
                                    "ok": np.bool_, "f32": np.float32}
    assert np.array_equal(st_["k"], np.arange(len(t))) and np.array_equal(st_["ok"], force > 0)
    assert rec.n_chunks > 2 * 2 * 10  # 4 KiB chunks: a channel spans many
    assert rec.message_counts["/a/rig/actuator/state"] == len(t)
    assert rec["/a/rig/events"].to_dict("records") == [{"t_ns": int(t[5]), "kind": "limit", "detail": "force", "k": 5}]
    full = read_mcap(path)
    assert sorted(full.channels) == sorted(rec)
    pd.testing.assert_frame_equal(full.channels["/a/rig/load_cell/force"], df)


def test_columns_share_one_schema_per_type_and_carry_units_and_start(tmp_path):
    path, t, _ = _columns_recording(tmp_path / "c.mcap", runs=("/a", "/b", "/c"))
    rec = open_mcap(path)
    with open(path, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert len(summary.schemas) == 3 and len(summary.channels) == 9
    assert {s.name for s in summary.schemas.values()} == {"workbench_msgs/msg/Force", "workbench_msgs/msg/State",
                                                         "workbench_msgs/msg/Event"}
    assert rec.units["/c/rig/load_cell/force"] == {"force_n": "N"}
    assert rec.channel_metadata["/c/rig/load_cell/force"]["rig_id"] == "sim-1"
    assert rec.start_ns == T0_NS and rec.session["start_ns"] == str(T0_NS)
    assert summary.statistics.message_start_time == T0_NS  # Foxglove shows the acquisition date, not 1970
    layout = rec.layout
    tabs = layout["configById"][layout["layout"]]["tabs"]
    assert [tab["title"] for tab in tabs] == ["/a", "/b", "/c"]
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    assert paths == [f"{r}/rig/load_cell/force.force_n" for r in ("/a", "/b", "/c")]


def test_messages_are_ros2_cdr_with_the_log_time_in_the_header(tmp_path):
    path, t, force = _columns_recording(tmp_path / "c.mcap", n=10)
    with open(path, "rb") as f:
        schema, channel, message = next(m for m in make_reader(f, validate_crcs=True).iter_messages(
            topics=["/a/rig/load_cell/force"]))
    assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
    assert schema.data.decode().startswith("std_msgs/Header header\nfloat64 force_n\n")
    sec, nanosec, frame_len = struct.unpack_from("<iII", message.data, 4)
    assert message.data[:4] == b"\x00\x01\x00\x00" and frame_len == 1
    assert sec * 10**9 + nanosec == message.log_time == message.publish_time == t[0]
    assert struct.unpack_from("<d", message.data, 20)[0] == force[0]


def test_reading_one_topic_decompresses_only_its_chunks(tmp_path, monkeypatch):
    path, _, _ = _columns_recording(tmp_path / "c.mcap", n=20000)
    rec = open_mcap(path)
    sizes = []
    real = mcap_io.zstandard.ZstdDecompressor

    class Counting:
        def decompress(self, data, max_output_size=0):
            out = real().decompress(data, max_output_size=max_output_size)
            sizes.append(len(out))
            return out

    monkeypatch.setattr(mcap_io.zstandard, "ZstdDecompressor", Counting)
    df = rec["/b/rig/load_cell/force"]
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    cid = next(c.id for c in summary.channels.values() if c.topic == "/b/rig/load_cell/force")
    own = [ci.uncompressed_size for ci in summary.chunk_indexes if cid in ci.message_index_offsets]
    assert sorted(sizes) == sorted(own) and len(df) == 20000
    assert sum(sizes) < sum(ci.uncompressed_size for ci in summary.chunk_indexes) / 4


def test_old_json_recordings_still_read(tmp_path):
    """A file as the earlier per-message writer made it (mcap.Writer, schemas inside mixed chunks)."""
    from mcap.writer import CompressionType, Writer

    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2000, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start(profile="", library="workbench.datasets.mcap_io")
        w.add_metadata("session", {"rig": "sim"})
        w.add_attachment(0, 0, "manifest.json", "application/json", b'{"id": "old"}')
        ids = {}
        for topic in ("/rig/load_cell/force", "/rig/command/duty"):
            sid = w.register_schema(topic, "jsonschema", json.dumps({"title": topic}).encode())
            ids[topic] = w.register_channel(topic, "json", sid)
        for i in range(500):
            w.add_message(ids["/rig/load_cell/force"], i * 10**7, json.dumps(
                {"timestamp": {"sec": 0, "nsec": i * 10**7}, "force_n": i * 0.5}).encode(), i * 10**7)
            w.add_message(ids["/rig/command/duty"], i * 10**7, json.dumps(
                {"timestamp": {"sec": 0, "nsec": i * 10**7}, "duty": None if i == 3 else 0.1}).encode(), i * 10**7)
        w.finish()
    rec = open_mcap(path)
    assert rec.manifest == {"id": "old"} and rec.start_ns == 0 and rec.n_chunks > 5
    force = rec["/rig/load_cell/force"]
    assert list(force.columns) == ["t_ns", "force_n"]
    assert np.array_equal(force["force_n"], np.arange(500) * 0.5)
    duty = rec["/rig/command/duty"]["duty"]
    assert duty.dtype == np.float64 and np.isnan(duty.iloc[3]) and duty.iloc[4] == 0.1


@pytest.mark.parametrize("bad", ["decreasing", "2038", "name", "length", "dtype", "refields", "retype"])
def test_write_columns_refuses_what_it_cannot_write(tmp_path, bad):
    t = T0_NS + np.arange(5, dtype=np.int64)
    with McapRecorder(tmp_path / "x.mcap") as rec:
        rec.write_columns("/ok", t, {"v": np.zeros(5)}, message_type="m/msg/V")
        with pytest.raises((ValueError, TypeError)):
            if bad == "decreasing":
                rec.write_columns("/x", t[::-1], {"v": np.zeros(5)})
            elif bad == "2038":
                rec.write_columns("/x", t + 2**31 * 10**9, {"v": np.zeros(5)})
            elif bad == "name":
                rec.write_columns("/x", t, {"Force N": np.zeros(5)})
            elif bad == "length":
                rec.write_columns("/x", t, {"v": np.zeros(4)})
            elif bad == "dtype":
                rec.write_columns("/x", t, {"v": np.array(["a"] * 5)})
            elif bad == "refields":
                rec.write_columns("/ok", t, {"w": np.zeros(5)})
            else:
                rec.write_columns("/y", t, {"w": np.zeros(5)}, message_type="m/msg/V")
    assert list(open_mcap(tmp_path / "x.mcap")) == ["/ok"]


@settings(derandomize=True, deadline=None, max_examples=40)
@given(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 7))
def test_any_flipped_bit_in_a_column_recording_is_caught(tmp_path_factory, where, bit):
    path, _, _ = _columns_recording(tmp_path_factory.mktemp("flipc") / "recording.mcap", n=300, chunk_size=2048)
    data = bytearray(path.read_bytes())
    data[int(where * len(data))] ^= 1 << bit
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="recording.mcap"):
        read_mcap(path)


def test_independent_reader_decodes_column_recordings(tmp_path):
    """Foxglove's reader and deserialiser: CRCs, values, absolute log times, one schema per type."""
    node = shutil.which("node")
    if node is None or not (JS_DIR / "node_modules" / "@foxglove" / "rosmsg2-serialization").is_dir():
        pytest.skip(f"node or {JS_DIR}/node_modules is missing: run `npm ci --prefix {JS_DIR}`")
    path, t, force = _columns_recording(tmp_path / "c.mcap", chunk_size=8192)
    ours = read_mcap(path)
    run = subprocess.run([node, str(JS_DIR / "read_mcap.mjs"), str(path)], capture_output=True, text=True,
                         timeout=120, cwd=JS_DIR)
    assert run.returncode == 0, run.stdout + run.stderr
    theirs = json.loads(run.stdout)["indexed"]
    assert theirs["messages_per_topic"] == ours.message_counts
    assert theirs["log_times_absolute"] is True and theirs["first_log_time_ns"] == str(T0_NS)
    assert theirs["schema_count"] == 3 and theirs["duplicate_schemas"] == 0
    first = theirs["first_message"]["/a/rig/actuator/state"]
    assert first["header"]["stamp"] == {"sec": T0_NS // 10**9, "nanosec": T0_NS % 10**9}
    assert first["pressure_a_pa"] == force[0] * 10 and first["k"] == "0" and first["ok"] == bool(force[0] > 0)
    assert np.float32(first["f32"]) == np.float32(force[0])
    assert theirs["channel_metadata"]["/b/rig/load_cell/force"]["rig_id"] == "sim-1"
    assert [a["name"] for a in theirs["attachments"]] == ["manifest.json", "foxglove_layout.json"]


def test_cdr_channels_sharing_chunks_decode(tmp_path):
    """CDR messages of two channels interleaved in one chunk (as another writer may make them)."""
    from mcap.writer import CompressionType, Writer

    fields = [("force_n", "float64")]
    dtype = mcap_io._record_dtype(fields)
    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
        w.start()
        sid = w.register_schema("m/msg/Force", "ros2msg", mcap_io.ros2_schema(fields).encode())
        a, b = (w.register_channel(topic, "cdr", sid) for topic in ("/a", "/b"))
        for i in range(100):
            for cid, value in ((a, i * 1.5), (b, -i * 1.0)):
                t = T0_NS + i * 10**7
                rec = np.zeros(1, dtype)
                rec["encapsulation"], rec["frame_id_length"] = mcap_io.CDR_LE, 1
                rec["sec"], rec["nanosec"], rec["force_n"] = t // 10**9, t % 10**9, value
                w.add_message(cid, t, rec.tobytes()[mcap_io.MESSAGE_HEADER_SIZE:], t)
        w.finish()
    rec = open_mcap(path)
    assert rec.n_chunks == 1
    assert np.array_equal(rec["/a"]["force_n"], np.arange(100) * 1.5)
    assert np.array_equal(rec["/b"]["t_ns"], T0_NS + np.arange(100) * 10**7)


def test_the_mcap_library_validates_column_recordings(tmp_path):
    """The mcap package's own readers (indexed and linear, CRCs on) accept the hand-built chunks."""
    path, t, _ = _columns_recording(tmp_path / "c.mcap", chunk_size=8192)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        counts: dict[str, int] = {}
        for _, channel, _message in reader.iter_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        summary = reader.get_summary()
    assert counts == open_mcap(path).message_counts
    assert summary.statistics.message_count == sum(counts.values())
    kinds = [type(r).__name__ for r in StreamReader(str(path), validate_crcs=True).records]
    assert kinds[:3] == ["Header", "Metadata", "Attachment"] and kinds[-1] == "Footer"
    assert kinds.count("Message") == sum(counts.values()) and "DataEnd" in kinds  # chunks unpacked, CRCs checked
