"""Parquet tables: round trip, sorting by t_ns, units, damaged files."""

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.datasets import FormatError, StoreError, read_table, write_table

TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=8)


@st.composite
def frames(draw):
    n = draw(st.integers(0, 40))
    rows = st.lists(st.integers(-(2**62), 2**62), min_size=n, max_size=n)
    return pd.DataFrame({
        "t_ns": np.array(draw(rows), dtype=np.int64),
        "force_n": np.array(draw(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=n,
                                          max_size=n)), dtype=np.float64),
        "n_steps": np.array(draw(rows), dtype=np.int64),
        "saturated": np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)), dtype=bool),
        "label": pd.array(draw(st.lists(TEXT, min_size=n, max_size=n)), dtype="str"),
    })


@settings(derandomize=True, deadline=None, max_examples=40)
@given(frames())
def test_round_trip_is_the_identity_up_to_sorting_by_t_ns(tmp_path_factory, df):
    path = tmp_path_factory.mktemp("pq") / "t.parquet"
    units = {"force_n": "N", "t_ns": "ns"}
    write_table(path, df, units=units, run_id="acq-0123456789ab", stage="acquire", code_version="9.9")
    back = read_table(path)
    expected = df.sort_values("t_ns", kind="stable").reset_index(drop=True)
    pd.testing.assert_frame_equal(back, expected)
    assert back["t_ns"].dtype == np.int64
    assert back.attrs["units"] == units
    info = back.attrs["workbench"]
    assert (info["run_id"], info["stage"], info["code_version"]) == ("acq-0123456789ab", "acquire", "9.9")


def test_units_are_in_field_and_schema_metadata(tmp_path):
    path = write_table(tmp_path / "s.parquet", pd.DataFrame({"t_ns": [2, 1], "pressure_a_pa": [1.0, 2.0]}),
                       units={"pressure_a_pa": "Pa"}, meta={"seed": 3})
    schema = pq.read_schema(path)
    assert schema.field("pressure_a_pa").metadata[b"unit"] == b"Pa"
    info = json.loads(schema.metadata[b"workbench"])
    assert info["units"] == {"pressure_a_pa": "Pa"} and info["meta"] == {"seed": 3}
    assert pq.read_table(path).column("t_ns").to_pylist() == [1, 2]


def test_units_survive_a_pandas_round_trip_and_rewrite(tmp_path):
    first = write_table(tmp_path / "a.parquet", pd.DataFrame({"force_n": [1.0]}), units={"force_n": "N"})
    df = read_table(first)
    second = write_table(tmp_path / "b.parquet", df * 2, units=df.attrs["units"])
    assert pq.read_schema(second).field("force_n").metadata[b"unit"] == b"N"


def test_bad_columns_are_refused(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        write_table(tmp_path / "x.parquet", pd.DataFrame({"a": [1]}), units={"nope": "N"})
    with pytest.raises(ValueError, match="t_ns must be integer"):
        write_table(tmp_path / "x.parquet", pd.DataFrame({"t_ns": [0.5]}))


def _sample(tmp_path):
    n = 5000
    rng = np.random.default_rng(0)
    df = pd.DataFrame({"t_ns": np.arange(n, dtype=np.int64) * 1_000_000, "force_n": rng.normal(size=n)})
    return write_table(tmp_path / "samples.parquet", df, units={"force_n": "N"})


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_flipped_byte_in_a_column_chunk_names_the_file(tmp_path, fraction):
    path = _sample(tmp_path)
    column = pq.ParquetFile(path).metadata.row_group(0).column(1)
    start = column.dictionary_page_offset if column.has_dictionary_page else column.data_page_offset
    offset = start + int(column.total_compressed_size * fraction)
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(FormatError, match="samples.parquet") as info:
        read_table(path)
    assert isinstance(info.value, StoreError) and info.value.path == path


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_truncated_file_names_the_file(tmp_path, keep):
    path = _sample(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(FormatError, match="samples.parquet"):
        read_table(path)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FormatError, match="does not exist"):
        read_table(tmp_path / "none.parquet")
