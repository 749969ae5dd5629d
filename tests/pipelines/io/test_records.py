"""pipelines.io.records.read_record: CSV, whitespace .dat, MATLAB .mat, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from workbench.pipelines.io.records import RecordError, read_record


def test_csv_by_name_and_index(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("t,duty,force\n0,0.1,5\n0.5,0.2,6\n1.0,0.3,7\n")
    r = read_record(p, input_col="duty", output_col="force", time_col="t")
    np.testing.assert_array_equal(r.u, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(r.y, [5, 6, 7])
    assert r.ts_s == pytest.approx(0.5)
    r2 = read_record(p, input_col=1, output_col=2, ts_s=0.5)
    np.testing.assert_array_equal(r2.y, r.y)
    assert r.u.flags.writeable is False


def test_dat_whitespace(tmp_path):
    p = tmp_path / "r.dat"
    p.write_text("% comment\n 1.0\t2.0  3.0\n4.0 5.0 6.0\n")
    r = read_record(p, input_col=0, output_col=2, ts_s=1.0)
    np.testing.assert_array_equal(r.u, [1.0, 4.0])
    np.testing.assert_array_equal(r.y, [3.0, 6.0])


def test_mat(tmp_path):
    p = tmp_path / "r.mat"
    scipy.io.savemat(p, {"u": np.arange(5.0).reshape(-1, 1), "p": np.arange(5.0) * 2})
    r = read_record(p, input_col="u", output_col="p")
    np.testing.assert_array_equal(r.y, np.arange(5.0) * 2)
    assert r.ts_s is None
    with pytest.raises(RecordError, match="no variable named 'x'.*variables: p, u"):
        read_record(p, input_col="x", output_col="p")


def test_errors_name_file_and_problem(tmp_path):
    with pytest.raises(RecordError, match="no such file"):
        read_record(tmp_path / "missing.csv", input_col=0, output_col=1)
    p = tmp_path / "r.csv"
    p.write_text("a,b\n1,2\n3\n")
    with pytest.raises(RecordError, match=r"r\.csv: line 3 has 1 columns"):
        read_record(p, input_col=0, output_col=1)
    p.write_text("a,b\n1,2\n3,4\n")
    with pytest.raises(RecordError, match="no column named 'c'"):
        read_record(p, input_col="c", output_col="b")
    with pytest.raises(RecordError, match="out of range"):
        read_record(p, input_col=0, output_col=5)
    q = tmp_path / "r.xyz"
    q.write_text("1 2\n")
    with pytest.raises(RecordError, match="unsupported extension"):
        read_record(q, input_col=0, output_col=1)
    d = tmp_path / "bad.dat"
    d.write_text("1 2\n3 x\n")
    with pytest.raises(RecordError, match="not numeric"):
        read_record(d, input_col=0, output_col=1)
    with pytest.raises(RecordError) as ei:
        read_record(d, input_col=0, output_col=1)
    assert isinstance(ei.value, ValueError) and ei.value.path.endswith("bad.dat")


# -- splits, time bases, parquet and MCAP ---------------------------------------------------------

def test_parse_split_in_samples_and_seconds():
    from workbench.pipelines.io.records import parse_split

    assert parse_split("0:500", 1000, 0.08, option="--estimate") == (0, 500)
    assert parse_split("500:", 1000, 0.08, option="--validate") == (500, 1000)
    assert parse_split(":", 1000, 0.08, option="--validate") == (0, 1000)
    # seconds from the first sample: a time end is the first sample at or after it
    assert parse_split("0s:40s", 1000, 0.08, option="--estimate") == (0, 500)
    assert parse_split("40s:", 1000, 0.08, option="--validate") == (500, 1000)
    assert parse_split("0.1s:1s", 1000, 0.08, option="--estimate") == (2, 13)  # 0.16 s and 1.04 s
    assert parse_split(" 10 : 20s ", 1000, 0.08, option="--estimate") == (10, 250)
    for bad in ("0-500", "a:b", "0:500:2", "-1:10", "1e2:", "5ms:", ""):
        with pytest.raises(RecordError, match="START:STOP"):
            parse_split(bad, 1000, 0.08, option="--estimate")
    with pytest.raises(RecordError, match=r"out of range: the record has 1000 samples \(indices 0:1000, times 0s:80s\)"):
        parse_split("0:1001", 1000, 0.08, option="--estimate")
    with pytest.raises(RecordError, match="out of range"):
        parse_split("81s:", 1000, 0.08, option="--validate")
    with pytest.raises(RecordError, match="empty"):
        parse_split("500:500", 1000, 0.08, option="--validate")


def test_a_time_column_is_checked_and_resampled_only_on_request(tmp_path):
    from workbench.pipelines.io.records import NonUniformTimeError

    n, ts = 200, 0.01
    t = np.arange(n) * ts
    t[50:] += 0.004  # one step 40 % long
    u = (np.arange(n) // 10 % 2).astype(float)
    y = np.cumsum(u) * ts
    p = tmp_path / "r.csv"
    p.write_text("t,u,y\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)))
    with pytest.raises(NonUniformTimeError, match=r"jitter 0\.004 s \(40 % of the 0\.01 s step, tolerance 1 %"):
        read_record(p, input_col="u", output_col="y", time_col="t")
    r = read_record(p, input_col="u", output_col="y", time_col="t", time_tolerance=0.5 - 1e-9)
    assert r.ts_s == ts and not r.resampled and r.jitter_s == pytest.approx(0.004)
    r = read_record(p, input_col="u", output_col="y", time_col="t", resample=True)
    assert r.resampled and r.ts_s == ts and r.u.size == int(round(t[-1] / ts)) + 1
    np.testing.assert_allclose(np.diff(r.t_s), ts, rtol=1e-9)
    # the input is held (zero-order hold), the output interpolated linearly
    k = 52  # t = 0.52 s lies between the read samples 51 (0.514 s) and 52 (0.524 s)
    assert r.u[k] == u[51]
    assert r.y[k] == pytest.approx(y[51] + (y[52] - y[51]) * (0.52 - t[51]) / (t[52] - t[51]))
    # --ts-s that disagrees with the time base
    with pytest.raises(RecordError, match="disagrees"):
        read_record(p, input_col="u", output_col="y", time_col="t", ts_s=0.02, time_tolerance=0.45)
    q = tmp_path / "back.csv"
    q.write_text("t,u,y\n0,0,0\n0.1,1,0\n0.05,0,1\n")
    with pytest.raises(RecordError, match="not increasing"):
        read_record(q, input_col="u", output_col="y", time_col="t", resample=True)


def test_parquet_and_mcap_by_column_channel_and_field(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from workbench.datasets import McapRecorder

    n = 100
    t_ns = 1_000_000_000 + np.arange(n, dtype=np.int64) * 2_000_000
    u, y = np.sin(np.arange(n) * 0.1), np.cos(np.arange(n) * 0.1)
    pq.write_table(pa.table({"time_ms": (t_ns - t_ns[0]) / 1e6, "u": u, "y": y}), tmp_path / "a.parquet")
    r = read_record(tmp_path / "a.parquet", input_col="u", output_col=2, time_col="time_ms")
    assert r.ts_s == 0.002 and r.time_source == "column time_ms" and r.output_col == "y"
    np.testing.assert_array_equal(r.y, y)
    with pytest.raises(RecordError, match="no column named 'v'.*columns: time_ms, u, y"):
        read_record(tmp_path / "a.parquet", input_col="v", output_col="y")
    with McapRecorder(tmp_path / "b.mcap") as rec:
        rec.write_columns("/in", t_ns, {"a": u, "b": 2 * u}, message_type="t/msg/In")
        rec.write_columns("/out", t_ns[10:], {"y": y[10:]}, message_type="t/msg/Out")  # starts later
    for spec in ("/in:b", "/in.b"):
        r = read_record(tmp_path / "b.mcap", input_col=spec, output_col="/out")
        assert r.input_col == "/in:b" and r.output_col == "/out:y" and r.ts_s == 0.002
        np.testing.assert_array_equal(r.u, 2 * u[10:])  # paired on the log times
        np.testing.assert_array_equal(r.y, y[10:])
    with pytest.raises(RecordError, match="channel '/in' has fields a, b: name one as /in:FIELD"):
        read_record(tmp_path / "b.mcap", input_col="/in", output_col="/out")
    with pytest.raises(RecordError, match=r"no channel '/nope' \(channels: /in, /out\)"):
        read_record(tmp_path / "b.mcap", input_col="/nope", output_col="/out")
    # a file without its extension (a store object) is read by its content
    (tmp_path / "b.mcap").rename(tmp_path / "object")
    assert read_record(tmp_path / "object", input_col="/in:a", output_col="/out").u.size == n - 10
