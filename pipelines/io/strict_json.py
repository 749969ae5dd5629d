"""Strict JSON (RFC 8259) of the pipeline's results: NaN and infinities become ``null``, numpy
scalars and arrays become numbers and lists. The CLI's ``--json`` output and the studio's JSON
API both go through :func:`plain`, so that the two print the same document for the same result."""

from __future__ import annotations

import enum
import json
import math
from typing import Any


def plain(value: Any) -> Any:
    """``value`` with NaN/infinities as None and numpy scalars/arrays as builtins, recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, str | bool | int) or value is None:
        return value
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy scalars and arrays
    if callable(tolist):
        return plain(tolist())
    if isinstance(value, enum.Enum):
        return plain(value.value)
    return str(value)


def dumps(value: Any, *, sort_keys: bool = False) -> str:
    """Strict JSON text of ``value`` (never ``NaN``, ``Infinity`` or ``"nan"``)."""
    return json.dumps(plain(value), indent=2, allow_nan=False, sort_keys=sort_keys)
