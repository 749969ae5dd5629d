"""Reading external input/output records (CSV, whitespace ``.dat``, MATLAB ``.mat``) into arrays.

>>> rec = read_record("dryer.dat", input_col=0, output_col=1, ts_s=0.08)   # doctest: +SKIP
>>> rec.u, rec.y, rec.ts_s

Columns are header names or 0-based indices for CSV, 0-based indices for ``.dat``, variable
names for ``.mat``. Errors are :class:`RecordError` (a ``ValueError``) naming the file and the
problem; the identification library itself never opens files.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class RecordError(ValueError):
    """An external record cannot be read: ``path``, ``problem`` (and ``column`` when relevant)."""

    def __init__(self, path: Path | str, problem: str, column: object = None) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = str(path)
        self.problem = problem
        self.column = column


@dataclass(frozen=True)
class ExternalRecord:
    """Input ``u`` and output ``y`` (read-only float arrays), sample period ``ts_s`` (s, or None
    when neither given nor derivable), optional time vector ``t_s``, and where it came from."""

    u: np.ndarray
    y: np.ndarray
    ts_s: float | None
    t_s: np.ndarray | None
    path: str
    input_col: str
    output_col: str

    def __post_init__(self) -> None:
        for name in ("u", "y", "t_s"):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, dtype=float)
                a.setflags(write=False)
                object.__setattr__(self, name, a)


def _column(table: np.ndarray, names: list[str] | None, col: str | int, path: Path) -> tuple[np.ndarray, str]:
    if isinstance(col, str) and not col.lstrip("-").isdigit():
        if names is None:
            raise RecordError(path, f"column {col!r} given by name but the file has no header", col)
        if col not in names:
            raise RecordError(path, f"no column named {col!r} (columns: {', '.join(names)})", col)
        idx = names.index(col)
    else:
        idx = int(col)
    if not 0 <= idx < table.shape[1]:
        raise RecordError(path, f"column index {idx} out of range (the file has {table.shape[1]} columns)", col)
    return table[:, idx], (names[idx] if names else str(idx))


def _read_text(path: Path, delimiter: str | None) -> tuple[np.ndarray, list[str] | None]:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark is not a header
    except UnicodeDecodeError as exc:
        raise RecordError(path, f"not a UTF-8 text file ({exc})") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith(("#", "%"))]
    if not lines:
        raise RecordError(path, "the file holds no data rows")
    split = (lambda s: next(csv.reader([s], delimiter=delimiter))) if delimiter else (lambda s: s.split())
    first = [c.strip() for c in split(lines[0])]
    names = None
    try:
        [float(c) for c in first if c != ""]
    except ValueError:
        names = first
        lines = lines[1:]
    repeated = sorted({n for n in names if names.count(n) > 1}) if names else []
    if repeated:
        raise RecordError(path, f"the header repeats column name(s) {', '.join(map(repr, repeated))}; "
                                "rename them or give columns by index")
    rows = []
    width = None
    for i, ln in enumerate(lines):
        cells = [c.strip() for c in split(ln)]
        cells = [c for c in cells if c != ""] if delimiter is None else cells
        if width is None:
            width = len(cells)
        elif len(cells) != width:
            raise RecordError(path, f"line {i + 1 + (names is not None)} has {len(cells)} columns, expected {width}")
        try:
            rows.append([float(c) if c != "" else np.nan for c in cells])
        except ValueError as exc:
            raise RecordError(path, f"line {i + 1 + (names is not None)} is not numeric: {exc}") from exc
    if not rows:
        raise RecordError(path, "the file holds a header but no data rows")
    return np.array(rows, dtype=float), names


def read_record(path: str | Path, *, input_col: str | int, output_col: str | int, ts_s: float | None = None,
                time_col: str | int | None = None) -> ExternalRecord:
    """Read one input/output record.

    Args:
        path: ``.csv`` (comma-separated, optional header), ``.dat``/``.txt`` (whitespace-separated,
            ``#``/``%`` comment lines skipped) or ``.mat`` (MATLAB v5-v7.2 via ``scipy.io.loadmat``).
        input_col, output_col: header name or 0-based index (CSV), index (``.dat``), variable name
            (``.mat``).
        ts_s: sample period in s; if None and ``time_col`` is given, the median time step.
        time_col: optional time column / variable (s).

    Raises:
        RecordError: missing file, unknown column or variable, ragged or non-numeric rows,
            variables of different lengths, unsupported extension.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordError(path, "no such file")
    if str(input_col) == str(output_col):
        raise RecordError(path, f"the input and the output are the same column ({input_col!r})", input_col)
    ext = path.suffix.lower()
    t = None
    if ext == ".mat":
        import scipy.io

        if path.stat().st_size == 0:
            raise RecordError(path, "the file is empty (expected a MATLAB .mat file)")
        try:
            data = scipy.io.loadmat(str(path))
        except Exception as exc:  # noqa: BLE001 - scipy raises IndexError, MatReadError, ... on non-MAT input
            raise RecordError(path, f"cannot read as a MATLAB file ({type(exc).__name__}: {exc}); "
                                    "is it a text file? save it as .csv or .dat") from None
        avail = sorted(k for k in data if not k.startswith("__"))

        def var(name: str | int) -> np.ndarray:
            if str(name) not in data:
                raise RecordError(path, f"no variable named {name!r} (variables: {', '.join(avail)})", name)
            a = np.asarray(data[str(name)])
            if a.ndim > 2 or (a.ndim == 2 and min(a.shape) != 1):
                raise RecordError(path, f"variable {name!r} has shape {a.shape}, expected a vector", name)
            try:
                return a.astype(float).ravel()
            except (TypeError, ValueError) as exc:
                raise RecordError(path, f"variable {name!r} is not numeric", name) from exc

        u, y = var(input_col), var(output_col)
        in_name, out_name = str(input_col), str(output_col)
        if time_col is not None:
            t = var(time_col)
    elif ext in (".csv", ".dat", ".txt"):
        table, names = _read_text(path, "," if ext == ".csv" else None)
        u, in_name = _column(table, names, input_col, path)
        y, out_name = _column(table, names, output_col, path)
        if time_col is not None:
            t, _ = _column(table, names, time_col, path)
    else:
        raise RecordError(path, f"unsupported extension {ext!r} (expected .csv, .dat, .txt or .mat)")
    if u.size != y.size:
        raise RecordError(path, f"input has {u.size} samples but output has {y.size}")
    if in_name == out_name:
        raise RecordError(path, f"the input and the output are the same column ({in_name!r})", input_col)
    if t is not None:
        if t.size != u.size:
            raise RecordError(path, f"time has {t.size} samples but input has {u.size}")
        if ts_s is None and t.size >= 2:
            ts_s = float(np.median(np.diff(t)))
    return ExternalRecord(u=u, y=y, ts_s=None if ts_s is None else float(ts_s), t_s=t, path=str(path),
                          input_col=in_name, output_col=out_name)
