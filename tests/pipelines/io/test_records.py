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
