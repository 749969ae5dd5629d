"""Cache keys, canonical JSON and the names the store accepts.

A version id is derived from its cache key only::

    key  = canonical_json({"stage": stage, "params": params, "inputs": [ids...], "code_version": cv})
    id   = f"{prefix}-{sha256(key)[:12]}"              (first attempt)
    id   = f"{prefix}-{sha256(key + '#' + str(n))[:12]}" (retry n >= 1 of an aborted/incomplete key)

The prefix is the stage name unless the caller registers a shorter one (the store takes
``stage_prefixes={"acquire": "acq", ...}`` from the application; a store that already holds versions
of a stage keeps the prefix those versions have, so ids never change). This module knows no stage
names of its own.

Canonical JSON: keys sorted, no whitespace, UTF-8, floats written with ``repr`` (the shortest string
that reads back to the same double, so two floats give the same key exactly when they are equal bit
for bit), NaN and infinities refused. numpy scalars and arrays, tuples and dataclasses are accepted
and written as their plain JSON equivalents.

This module does not import numpy: a value can only be a numpy scalar or array if numpy is already
loaded, so :func:`to_plain` looks for numpy in ``sys.modules`` and handles its types only then. A
cache hit (plain-Python parameters) computes its key without loading numpy, and the key is the same
text as with numpy loaded (``tests/datasets/test_keys.py`` checks it in a fresh interpreter).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import PurePath
from typing import Any

from workbench.datasets.errors import InvalidNameError, ParamsError

ID_HEX_CHARS = 12

_STAGE_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
_ID_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}-[0-9a-f]{12}$")
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f-\x9f]")
# Unicode bidirectional controls (embeddings, overrides, isolates, marks): they make a name display
# as something else than it is ("Trojan Source", CVE-2021-42574).
_BIDI_RE = re.compile("[\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def to_plain(value: Any, where: str = "", *, nonfinite: str = "raise") -> Any:
    """``value`` as JSON-ready builtins (raises ParamsError naming the key path ``where`` + key).

    ``nonfinite="null"`` writes NaN and infinities as None instead of raising (for manifests, where
    a NaN must not cost the run its data).
    """
    if nonfinite not in ("raise", "null"):
        raise ValueError(f"nonfinite must be 'raise' or 'null', got {nonfinite!r}")

    def inner(v: Any, w: str) -> Any:
        return to_plain(v, w, nonfinite=nonfinite)

    if value is None or isinstance(value, bool | str):
        return value
    np = sys.modules.get("numpy")  # None: numpy was never imported, so no value is a numpy object
    if np is not None and isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, int) or (np is not None and isinstance(value, np.integer)):
        return int(value)
    if isinstance(value, float) or (np is not None and isinstance(value, np.floating)):
        f = float(value)
        if not math.isfinite(f):
            if nonfinite == "null":
                return None
            raise ParamsError(where, f"{f!r} is not finite; canonical JSON has no NaN or infinity")
        return f
    if np is not None and isinstance(value, np.ndarray):
        return [inner(v, f"{where}[{i}]") for i, v in enumerate(value.tolist())]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return inner({f.name: getattr(value, f.name) for f in dataclasses.fields(value)}, where)
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ParamsError(f"{where}[{k!r}]", f"keys must be str, got {type(k).__name__}")
            out[k] = inner(v, f"{where}[{k!r}]")
        return out
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, Sequence):
        return [inner(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise ParamsError(where, f"cannot write a {type(value).__name__} as canonical JSON")


def canonical_json(value: Any) -> str:
    """The one JSON text of ``value`` (sorted keys, no spaces, floats exact); raises ParamsError."""
    return json.dumps(to_plain(value, ""), sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def cache_key(stage: str, params: Mapping[str, Any], inputs: Sequence[str], code_version: str) -> str:
    """The canonical JSON text that identifies a piece of work (inputs are full version ids)."""
    check_stage(stage)
    if not isinstance(code_version, str) or not code_version:
        raise ParamsError(".code_version", f"must be a non-empty str, got {code_version!r}")
    if not isinstance(params, Mapping):
        raise ParamsError("", f"params must be a mapping, got {type(params).__name__}")
    return canonical_json(
        {"stage": stage, "params": params, "inputs": list(inputs), "code_version": code_version}
    )


def key_digest(key: str) -> str:
    """sha256 hex of a cache key."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def check_prefix(prefix: str) -> str:
    """An id prefix: the same rule as a stage name (``[a-z][a-z0-9_]{0,31}``)."""
    _check_safe("stage prefix", prefix)
    if not _STAGE_RE.match(prefix):
        raise InvalidNameError("stage prefix", prefix, "must match [a-z][a-z0-9_]{0,31}")
    return prefix


def stage_prefix(stage: str, prefixes: Mapping[str, str] | None = None) -> str:
    """The id prefix of ``stage``: ``prefixes[stage]`` when given there, else the stage name."""
    check_stage(stage)
    if prefixes and stage in prefixes:
        return check_prefix(prefixes[stage])
    return stage


def make_version_id(stage: str, key: str, attempt: int = 0, prefix: str | None = None) -> str:
    """``<prefix>-<12 hex>`` for attempt ``attempt`` (0 = the first) of the work ``key``.

    ``prefix`` defaults to the stage name.
    """
    if attempt < 0:
        raise ValueError(f"attempt must be >= 0, got {attempt}")
    check_stage(stage)
    text = key if attempt == 0 else f"{key}#{attempt}"
    return f"{check_prefix(prefix) if prefix is not None else stage}-{key_digest(text)[:ID_HEX_CHARS]}"


def id_prefix(version_id: str) -> str:
    """The prefix part of a version id (``acq`` of ``acq-0123456789ab``)."""
    return version_id.rsplit("-", 1)[0]


def _check_safe(kind: str, name: str) -> None:
    if not isinstance(name, str) or not name:
        raise InvalidNameError(kind, str(name), "must be a non-empty string")
    if _CONTROL_RE.search(name):
        raise InvalidNameError(kind, name, "contains a control character")
    bidi = _BIDI_RE.search(name)
    if bidi:
        raise InvalidNameError(kind, name, f"contains the bidirectional control U+{ord(bidi.group()):04X} "
                               "(it would make the name display differently from what it is)")
    if "/" in name or "\\" in name:
        raise InvalidNameError(kind, name, "contains a path separator")
    if ".." in name:
        raise InvalidNameError(kind, name, "contains '..'")
    if name.strip() != name:
        raise InvalidNameError(kind, name, "starts or ends with white space")
    if len(name) > 128:
        raise InvalidNameError(kind, name, f"is {len(name)} characters long, the limit is 128")


def check_stage(stage: str) -> str:
    _check_safe("stage", stage)
    if not _STAGE_RE.match(stage):
        raise InvalidNameError("stage", stage, "must match [a-z][a-z0-9_]{0,31}")
    return stage


def check_ref(ref: str) -> str:
    """A reference typed by a user (id, prefix, tag, ``latest:<stage>``): no separators, '..' or controls."""
    _check_safe("reference", ref)
    return ref


def check_tag(name: str, prefixes: Sequence[str] = ()) -> str:
    """A tag name: safe (see :func:`check_ref`), not ``latest``, no ':', not shaped like a version id,
    and not starting like an id of one of the stage ``prefixes`` (``acq-…``, or ``ac`` for ``acq-``)."""
    _check_safe("tag", name)
    if ":" in name:
        raise InvalidNameError("tag", name, "contains ':' (reserved for latest:<stage>)")
    if name == "latest":
        raise InvalidNameError("tag", name, "'latest' is computed per stage (use latest:<stage>)")
    if _ID_RE.match(name):
        raise InvalidNameError("tag", name, "looks like a version id")
    for prefix in prefixes:
        stem = prefix + "-"
        if name.startswith(stem) or stem.startswith(name):
            raise InvalidNameError("tag", name, f"could be read as an id of stage prefix {stem!r} "
                                   "(tags must not start like a version id)")
    return name


def check_artefact_name(name: str) -> str:
    _check_safe("artefact name", name)
    if name.startswith("."):
        raise InvalidNameError("artefact name", name, "starts with '.'")
    return name


def is_version_id(text: str) -> bool:
    return bool(_ID_RE.match(text))
