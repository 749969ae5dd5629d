"""MCAP recordings: round trip, session + manifest up front, flush period, damaged files, Foxglove's reader."""

import io
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from workbench.datasets import FormatError, McapRecorder, StoreError, read_mcap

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
                      flush_interval_ns=10**9) as rec:
        for topic, t_ns, body in messages:
            rec.write(topic, t_ns, body)
    data = read_mcap(path)
    expected = _expected(messages)
    assert sorted(data.channels) == sorted(expected)
    for topic, df in expected.items():
        pd.testing.assert_frame_equal(data.channels[topic], df, check_dtype=True)
    assert data.session == {"rig": "sim", "seed": "7"}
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
