"""Strict loading of TOML configuration into frozen dataclasses.

Every campaign, scenario and stage option goes through :func:`from_mapping`, which rejects
unknown keys (naming the closest valid one) and checks declared ranges, so a typo such as
``stifness_n_per_m`` is an error, never silently ignored.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from workbench.pipelines.errors import CampaignError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar("T", bound="DataclassInstance")


def field(default: Any = dataclasses.MISSING, *, range: tuple[float, float] | None = None,  # noqa: A002
          unit: str = "", help: str = "", default_factory: Any = dataclasses.MISSING,  # noqa: A002
          choices: tuple[str, ...] | None = None):
    """A dataclass field with a declared range, unit, choices and help text."""
    meta = {"range": range, "unit": unit, "help": help, "choices": choices}
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def check_fields(obj: Any, where: str = "") -> None:
    """Validate every field of a dataclass instance against its declared range and choices."""
    prefix = f"{where}." if where else ""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        rng = f.metadata.get("range")
        unit = f.metadata.get("unit", "")
        choices = f.metadata.get("choices")
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if rng is not None and isinstance(v, int | float) and not isinstance(v, bool):
                lo, hi = rng
                if not (math.isfinite(v) and lo <= v <= hi):
                    raise CampaignError(
                        f"{prefix}{f.name} = {v!r} is out of range: expected {lo} to {hi}"
                        + (f" {unit}" if unit else ""))
            if choices is not None and isinstance(v, str) and v not in choices:
                raise CampaignError(f"{prefix}{f.name} = {v!r} is not one of {', '.join(choices)}")


def _coerce(tp: Any, value: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise CampaignError(f"{name} must be a table, got {type(value).__name__}")
        return from_mapping(tp, value, where=name)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise CampaignError(f"{name} must be a list, got {value!r}")
        inner = args[0]
        return tuple(_coerce(inner, v, f"{name}[{i}]") for i, v in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(members[0], value, name)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CampaignError(f"{name} must be a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CampaignError(f"{name} must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise CampaignError(f"{name} must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise CampaignError(f"{name} must be a string, got {value!r}")
        return value
    return value


def from_mapping(cls: type[T], data: dict[str, Any], where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from ``data``, rejecting unknown keys."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    kwargs = {}
    for key, value in data.items():
        full = f"{where}.{key}" if where else key
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CampaignError(f"unknown key {full!r}{hint}; valid keys: {', '.join(names)}")
        kwargs[key] = _coerce(hints[key], value, full)
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise CampaignError(f"{where or cls.__name__}: {exc}") from None
    check_fields(obj, where)
    return obj


def to_mapping(obj: Any) -> dict[str, Any]:
    """A JSON/TOML-safe dict of a (nested) dataclass; tuples become lists."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        return v
    return conv(obj)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing file or a syntax error becomes a :class:`CampaignError`."""
    p = Path(path)
    if not p.is_file():
        raise CampaignError(f"{p}: no such file")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CampaignError(f"{p}: not UTF-8 text (TOML files are UTF-8): byte {exc.start} is "
                            f"{exc.object[exc.start:exc.start + 1]!r}") from None
    except OSError as exc:
        raise CampaignError(f"{p}: cannot be read: {exc.strerror}") from None
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: not valid TOML: {exc}") from None
