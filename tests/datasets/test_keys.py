"""Cache keys, canonical JSON and name checks."""

import dataclasses
import hashlib
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.datasets import InvalidNameError, ParamsError, StoreError
from workbench.datasets.keys import (
    cache_key,
    canonical_json,
    check_artefact_name,
    check_ref,
    check_tag,
    make_version_id,
)

BAD_NAMES = ["a/b", "/abs", "a\\b", "..", "a..b", "../etc", "x\x00y", "tab\there", "new\nline", "esc\x1b[31m",
             "del\x7f", "", " padded"]


def test_canonical_json_sorts_keys_and_drops_spaces():
    assert canonical_json({"b": 1, "a": [1, 2.5, "x"]}) == '{"a":[1,2.5,"x"],"b":1}'


@settings(derandomize=True, deadline=None, max_examples=200)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_floats_are_written_exactly(x):
    text = canonical_json({"x": x})
    back = json.loads(text)["x"]
    assert back == x and np.signbit(back) == np.signbit(x)


def test_nearby_floats_give_different_keys():
    x = 0.1
    y = np.nextafter(x, 1.0)
    assert cache_key("acquire", {"x": x}, [], "1") != cache_key("acquire", {"x": float(y)}, [], "1")


def test_numpy_tuples_and_dataclasses_are_plain_json():
    @dataclasses.dataclass(frozen=True)
    class Cfg:
        gain: float
        n_bits: int

    a = canonical_json({"v": np.array([1.0, 2.0]), "t": (1, 2), "c": Cfg(np.float64(0.5), np.int64(7)),
                        "b": np.bool_(True)})
    b = canonical_json({"v": [1.0, 2.0], "t": [1, 2], "c": {"gain": 0.5, "n_bits": 7}, "b": True})
    assert a == b


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_params_are_refused_naming_the_key(bad):
    with pytest.raises(ParamsError, match=r"\['inner'\]\['x'\]"):
        canonical_json({"inner": {"x": bad}})


def test_unserialisable_params_are_refused():
    with pytest.raises(ParamsError, match="object"):
        canonical_json({"x": object()})
    with pytest.raises(ParamsError, match="keys must be str"):
        canonical_json({1: 2})


def test_version_id_is_prefix_and_sha256_of_the_key():
    key = cache_key("acquire", {"k": 1}, ["acq-000000000000"], "0.1")
    expected = hashlib.sha256(key.encode()).hexdigest()[:12]
    assert make_version_id("acquire", key) == f"acquire-{expected}"  # default prefix: the stage name
    assert make_version_id("acquire", key, prefix="acq") == f"acq-{expected}"
    retry = hashlib.sha256((key + "#1").encode()).hexdigest()[:12]
    assert make_version_id("acquire", key, 1, "acq") == f"acq-{retry}"


def test_key_depends_on_every_part():
    base = cache_key("identify", {"a": 1}, ["acq-1"], "v1")
    assert len({base,
                cache_key("design", {"a": 1}, ["acq-1"], "v1"),
                cache_key("identify", {"a": 2}, ["acq-1"], "v1"),
                cache_key("identify", {"a": 1}, ["acq-2"], "v1"),
                cache_key("identify", {"a": 1}, ["acq-1"], "v2")}) == 5
    assert base == cache_key("identify", {"a": 1}, ("acq-1",), "v1")


@pytest.mark.parametrize("bad", BAD_NAMES)
def test_bad_refs_tags_and_artefact_names_are_rejected(bad):
    for check in (check_ref, check_tag, check_artefact_name):
        with pytest.raises(InvalidNameError) as info:
            check(bad)
        assert isinstance(info.value, StoreError) and isinstance(info.value, ValueError)
        assert "\n" not in str(info.value)


@pytest.mark.parametrize("bad", ["latest", "latest:acquire", "acq-0123456789ab"])
def test_reserved_tag_names_are_rejected(bad):
    with pytest.raises(InvalidNameError):
        check_tag(bad)


def test_bad_stage_is_rejected():
    with pytest.raises(InvalidNameError):
        cache_key("Acquire!", {}, [], "1")


_KEY_SCRIPT = """
import dataclasses, sys
from workbench.datasets.keys import cache_key

@dataclasses.dataclass(frozen=True)
class Plan:
    n_bits: int = 8
    amplitude: float = 0.5
    offset: float = 0.45

params = {"plan": Plan(), "k": 30e3, "ts_s": 0.01, "leak": 1e-10, "third": 1 / 3, "neg": -0.0,
          "levels": (2000.0, 4000.0), "seeds": [0, 1, 2**40], "flag": True, "none": None, "name": "x"}
key = cache_key("acquire", params, ["acq-0123456789ab"], "0.1.0+abc")
assert "numpy" not in sys.modules, "computing a key imported numpy"
print(key)
"""


def test_a_key_computed_without_numpy_equals_the_key_of_the_same_numpy_values(tmp_path):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _KEY_SCRIPT], cwd=tmp_path, capture_output=True, text=True,
                         check=True)
    plain_key = out.stdout.strip()

    @dataclasses.dataclass(frozen=True)
    class Plan:
        n_bits: object = np.int64(8)
        amplitude: object = np.float64(0.5)
        offset: object = 0.45

    params = {"plan": Plan(), "k": np.float64(30e3), "ts_s": np.float64(0.01), "leak": np.float64(1e-10),
              "third": np.float64(1) / np.float64(3), "neg": np.float64(-0.0),
              "levels": np.array([2000.0, 4000.0]), "seeds": np.array([0, 1, 2**40], dtype=np.int64),
              "flag": np.bool_(True), "none": None, "name": np.str_("x")}
    assert cache_key("acquire", params, ["acq-0123456789ab"], "0.1.0+abc") == plain_key
