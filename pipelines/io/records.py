"""Reading external input/output records (CSV, ``.dat``, ``.mat``, parquet, MCAP) into arrays.

>>> rec = read_record("dryer.dat", input_col=0, output_col=1, ts_s=0.08)   # doctest: +SKIP
>>> rec.u, rec.y, rec.ts_s
>>> rec = read_record("recording.mcap", input_col="/rig/command/duty",     # doctest: +SKIP
...                   output_col="/rig/load_cell/force")

Columns are header names or 0-based indices for CSV and parquet, 0-based indices for ``.dat``,
variable names for ``.mat``, and for MCAP a channel (topic) with one numeric field, or
``channel:field`` (``channel.field``, Foxglove's message path, works too). MCAP records are timed by
their log times; the others by ``time_col`` when given. A time base must be uniform to
``time_tolerance`` (a fraction of the step): otherwise the record is refused with the measured
jitter, unless ``resample`` (scipy: the input held, as the models assume, the output linearly
interpolated onto the uniform grid). The workbench's own rig recordings (MCAP or ``samples``
parquet of an acquisition) hold ``duty[k]`` over the period *ending* at sample k; when their duty is
the input they are aligned as the identify stage aligns them (``align_rig_convention``).

:func:`parse_split` reads the ``--estimate``/``--validate`` ranges (``0:500``, ``500:``, ``0s:20s``).
Errors are :class:`RecordError` (a ``ValueError``) naming the file and the problem; the
identification library itself never opens files.
"""

from __future__ import annotations

import csv
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


class RecordError(ValueError):
    """An external record cannot be read: ``path``, ``problem`` (and ``column`` when relevant)."""

    def __init__(self, path: Path | str, problem: str, column: object = None) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = str(path)
        self.problem = problem
        self.column = column


class NonUniformTimeError(RecordError):
    """The time base's steps deviate from the sample period by more than the tolerance."""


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
    #: where the time came from: ``""`` (none), ``"column NAME"``, ``"variable NAME"`` or ``"mcap log time"``
    time_source: str = ""
    #: largest deviation of a time step from ``ts_s`` (s) before any resampling; 0 without a time base
    jitter_s: float = 0.0
    resampled: bool = False
    #: ``"rig convention"`` when a workbench recording was aligned (u = duty[1:], y = force[:-1])
    aligned: str = ""
    #: samples read from the file (before resampling or alignment)
    n_read: int = 0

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


#: Default ``time_tolerance``: a time step may differ from the sample period by 1 % of it.
TIME_TOLERANCE = 0.01

_TIME_SCALES = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0}


def _time_scale(name: str, unit: str | None) -> float:
    """Seconds per unit of a time column: its stored unit (parquet), else its name's suffix
    (``t_ns``, ``time_ms``, ``t_us``), else seconds."""
    if unit in _TIME_SCALES:
        return _TIME_SCALES[str(unit)]
    for suffix in ("ns", "us", "ms"):
        if name.lower().endswith("_" + suffix):
            return _TIME_SCALES[suffix]
    return 1.0


def _read_parquet(path: Path, cols: dict[str, str | int | None]) -> tuple[dict[str, tuple[np.ndarray, str]], dict]:
    from workbench.datasets import FormatError, read_table

    try:
        df = read_table(path)
    except FormatError as exc:
        raise RecordError(path, f"cannot read as parquet ({exc})") from None
    names = [str(c) for c in df.columns]
    out = {}
    for role, col in cols.items():
        if col is None:
            continue
        if isinstance(col, str) and not col.lstrip("-").isdigit():
            if col not in names:
                raise RecordError(path, f"no column named {col!r} (columns: {', '.join(names)})", col)
            name = col
        else:
            idx = int(col)
            if not 0 <= idx < len(names):
                raise RecordError(path, f"column index {idx} out of range (the file has {len(names)} columns)", col)
            name = names[idx]
        try:
            values = df[name].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise RecordError(path, f"column {name!r} is not numeric (dtype {df[name].dtype})", col) from None
        out[role] = (values, name)
    info = {"units": df.attrs.get("units", {}), "workbench": df.attrs.get("workbench", {})}
    return out, info


def _mcap_field(path: Path, rec, spec: str) -> tuple[str, str]:
    """(topic, field) named by ``spec``: a topic with one numeric field, ``topic:field`` or ``topic.field``."""
    topics = sorted(rec)

    def numeric(topic: str) -> list[str]:
        df = rec[topic]
        return [c for c in df.columns if c != "t_ns" and np.issubdtype(df[c].dtype, np.number)
                and not np.issubdtype(df[c].dtype, np.bool_)]

    if spec in rec:
        fields = numeric(spec)
        if len(fields) == 1:
            return spec, fields[0]
        if not fields:
            raise RecordError(path, f"channel {spec!r} has no numeric field", spec)
        raise RecordError(path, f"channel {spec!r} has fields {', '.join(fields)}: name one as {spec}:FIELD", spec)
    for sep in (":", "."):
        topic, _, name = spec.rpartition(sep)
        if topic in rec:
            fields = numeric(topic)
            if name not in fields:
                raise RecordError(path, f"channel {topic!r} has no numeric field {name!r} (fields: "
                                        f"{', '.join(fields) or 'none'})", spec)
            return topic, name
    raise RecordError(path, f"no channel {spec!r} (channels: {', '.join(topics)})", spec)


def _read_mcap(path: Path, input_spec: str, output_spec: str):
    """u, y and the log time (s from the first common message) of two MCAP fields joined on time."""
    from workbench.datasets import FormatError, open_mcap

    try:
        rec = open_mcap(path)
    except FormatError as exc:
        raise RecordError(path, f"cannot read as MCAP ({exc})") from None
    (ti, fi), (to, fo) = _mcap_field(path, rec, input_spec), _mcap_field(path, rec, output_spec)
    if (ti, fi) == (to, fo):
        raise RecordError(path, f"the input and the output are the same field ({ti}:{fi})", input_spec)
    a = rec[ti][["t_ns", fi]].rename(columns={fi: "u"})
    b = rec[to][["t_ns", fo]].rename(columns={fo: "y"})
    for name, df in ((ti, a), (to, b)):
        if df["t_ns"].duplicated().any():
            raise RecordError(path, f"channel {name!r} has several messages at one log time; cannot pair it")
    joined = a.merge(b, on="t_ns", how="inner").sort_values("t_ns")
    if len(joined) == 0:
        raise RecordError(path, f"channels {ti!r} and {to!r} share no log time: the input and the output "
                                "cannot be paired sample by sample")
    if len(joined) < max(len(a), len(b)):
        log.warning("%s: %d of %d/%d messages paired on their log times", path, len(joined), len(a), len(b))
    t_ns = joined["t_ns"].to_numpy(dtype=np.int64)
    t = (t_ns - t_ns[0]).astype(float) * 1e-9
    workbench_acq = rec.session.get("stage") == "acquire"
    return (joined["u"].to_numpy(dtype=float), f"{ti}:{fi}", joined["y"].to_numpy(dtype=float), f"{to}:{fo}", t,
            workbench_acq and ti.endswith("/rig/command/duty"))


def _sniff(path: Path) -> str | None:
    """``.mcap`` or ``.parquet`` when the file starts with that format's magic (a store object has no
    extension), else None."""
    with path.open("rb") as f:
        magic = f.read(8)
    if magic == b"\x89MCAP0\r\n":
        return ".mcap"
    if magic[:4] == b"PAR1":
        return ".parquet"
    return None


def _median_step(t: np.ndarray) -> float:
    """The median time step, to 12 significant digits (a time base in float seconds, or in ns
    scaled to seconds, is not exact: 0.01 s must not become 0.009999999999999787 s)."""
    return float(f"{float(np.median(np.diff(t))):.12g}")


def uniform_step(t: np.ndarray, ts_s: float | None, tolerance: float, *, where: str) -> tuple[float, float]:
    """(sample period, jitter) of time vector ``t`` (s): the period is ``ts_s`` or the median step,
    the jitter the largest deviation of a step from it. Raises :class:`RecordError` (naming
    ``where``) for a time base that is not increasing or whose jitter exceeds ``tolerance`` times
    the period."""
    dt = np.diff(t)
    if dt.size == 0:
        raise RecordError(where, "the time base has a single sample")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise RecordError(where, f"the time base has a non-finite value at sample {i}")
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise RecordError(where, f"the time base is not increasing: t[{i + 1}] = {t[i + 1]:.9g} s after "
                                 f"t[{i}] = {t[i]:.9g} s")
    step = _median_step(t)
    if ts_s is not None and abs(step - ts_s) > tolerance * ts_s:
        raise NonUniformTimeError(where, f"--ts-s {ts_s:g} s disagrees with the time base (median step {step:.6g} s)")
    period = float(ts_s) if ts_s is not None else step
    dev = np.abs(dt - period)
    jitter = float(dev.max())
    if jitter > tolerance * period:
        i = int(np.argmax(dev))
        raise NonUniformTimeError(where, f"the time base is not uniform: jitter {jitter:.3g} s ({100 * jitter / period:.3g} % "
                                 f"of the {period:.6g} s step, tolerance {100 * tolerance:g} %; step {dt[i]:.6g} s "
                                 f"after sample {i}, {int(np.sum(dev > tolerance * period))} irregular steps); "
                                 "pass --resample to interpolate onto a uniform grid")
    return period, jitter


def resample_uniform(t: np.ndarray, u: np.ndarray, y: np.ndarray, ts_s: float) -> tuple[np.ndarray, ...]:
    """(t, u, y) on the uniform grid ``t[0] + k ts_s`` inside ``t`` (scipy ``interp1d``): the
    input held (``previous``, a zero-order hold, as the models assume), the output linear."""
    from scipy.interpolate import interp1d

    n = int(np.floor((t[-1] - t[0]) / ts_s + 1e-9)) + 1
    grid = t[0] + np.arange(n) * ts_s
    grid = grid[grid <= t[-1]]
    u_r = interp1d(t, u, kind="previous", assume_sorted=True)(grid)
    y_r = interp1d(t, y, kind="linear", assume_sorted=True)(grid)
    return grid, u_r, y_r


def read_record(path: str | Path, *, input_col: str | int, output_col: str | int, ts_s: float | None = None,
                time_col: str | int | None = None, time_tolerance: float = TIME_TOLERANCE,
                resample: bool = False) -> ExternalRecord:
    """Read one input/output record.

    Args:
        path: ``.csv`` (comma-separated, optional header), ``.dat``/``.txt`` (whitespace-separated,
            ``#``/``%`` comment lines skipped), ``.mat`` (MATLAB v5-v7.2 via ``scipy.io.loadmat``),
            ``.parquet`` (any parquet file, the workbench's tables included) or ``.mcap``.
        input_col, output_col: header name or 0-based index (CSV, parquet), index (``.dat``),
            variable name (``.mat``), channel, ``channel:field`` or ``channel.field`` (MCAP).
        ts_s: sample period in s; None: taken from the time base (the median step).
        time_col: optional time column / variable: seconds, or the unit its parquet metadata or its
            name's suffix (``_ns``, ``_us``, ``_ms``) says. MCAP uses its log times (no ``time_col``).
        time_tolerance: largest deviation of a time step from the period, a fraction of the period.
        resample: interpolate a non-uniform time base onto a uniform grid instead of refusing it.

    Raises:
        RecordError: missing file, unknown column, variable or channel, ragged or non-numeric rows,
            variables of different lengths, a non-uniform time base, unsupported extension.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordError(path, "no such file")
    if str(input_col) == str(output_col):
        raise RecordError(path, f"the input and the output are the same column ({input_col!r})", input_col)
    if not 0.0 < time_tolerance < 0.5:
        raise RecordError(path, f"time tolerance {time_tolerance!r} is not allowed: expected 0 < tolerance < 0.5")
    ext = _sniff(path) or path.suffix.lower()
    t = None
    time_source = ""
    rig_duty = False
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
            t = var(time_col) * _time_scale(str(time_col), None)
            time_source = f"variable {time_col}"
    elif ext in (".csv", ".dat", ".txt"):
        table, names = _read_text(path, "," if ext == ".csv" else None)
        u, in_name = _column(table, names, input_col, path)
        y, out_name = _column(table, names, output_col, path)
        if time_col is not None:
            t, t_name = _column(table, names, time_col, path)
            t = t * _time_scale(t_name, None)
            time_source = f"column {t_name}"
    elif ext == ".parquet":
        got, info = _read_parquet(path, {"u": input_col, "y": output_col, "t": time_col})
        (u, in_name), (y, out_name) = got["u"], got["y"]
        if "t" in got:
            t, t_name = got["t"]
            t = t * _time_scale(t_name, info["units"].get(t_name))
            time_source = f"column {t_name}"
        rig_duty = (info["workbench"] or {}).get("stage") == "acquire" and in_name == "duty"
    elif ext == ".mcap":
        if time_col is not None:
            raise RecordError(path, "an MCAP record is timed by its log times: drop --time")
        u, in_name, y, out_name, t, rig_duty = _read_mcap(path, str(input_col), str(output_col))
        time_source = "mcap log time"
    else:
        raise RecordError(path, f"unsupported extension {ext!r} (expected .csv, .dat, .txt, .mat, .parquet "
                                "or .mcap)")
    if u.size != y.size:
        raise RecordError(path, f"input has {u.size} samples but output has {y.size}")
    if in_name == out_name:
        raise RecordError(path, f"the input and the output are the same column ({in_name!r})", input_col)
    n_read = int(u.size)
    jitter = 0.0
    resampled = False
    if t is not None:
        if t.size != u.size:
            raise RecordError(path, f"time has {t.size} samples but input has {u.size}")
        t = t - t[0] if t.size else t
        try:
            ts_s, jitter = uniform_step(t, ts_s, time_tolerance, where=str(path))
        except NonUniformTimeError:
            if not resample:
                raise
            step = _median_step(t) if ts_s is None else float(ts_s)
            jitter = float(np.max(np.abs(np.diff(t) - step)))
            t, u, y = resample_uniform(t, u, y, step)
            ts_s, resampled = step, True
    elif resample:
        raise RecordError(path, "--resample needs a time base (--time COL, or an MCAP record)")
    aligned = ""
    if rig_duty:
        from workbench.ident import align_rig_convention

        u, y = align_rig_convention(u, y)
        t = None if t is None else t[:-1]
        aligned = "rig convention"
    return ExternalRecord(u=u, y=y, ts_s=None if ts_s is None else float(ts_s), t_s=t, path=str(path),
                          input_col=in_name, output_col=out_name, time_source=time_source, jitter_s=jitter,
                          resampled=resampled, aligned=aligned, n_read=n_read)


def parse_split(text: str, n: int, ts_s: float, *, option: str) -> tuple[int, int]:
    """``[start, stop)`` sample indices of a range written ``START:STOP``.

    Each end is empty (the record's start or end), a sample index (``500``) or a time in seconds
    from the first sample (``20s``, ``12.5s``); a time end takes the first sample at or after that
    time. Raises :class:`RecordError` (naming ``option``) for bad syntax, an empty range or a
    range outside the ``n`` samples."""
    import re

    end = "(?:[0-9]+(?:\\.[0-9]*)?s|[0-9]+)?"
    m = re.fullmatch(f"\\s*({end})\\s*:\\s*({end})\\s*", text)
    if m is None:
        raise RecordError(option, f"{text!r} is not START:STOP (sample indices like 0:500 or 500:, or seconds "
                                  "like 0s:20s; either end may be empty)")
    span = f"the record has {n} samples (indices 0:{n}, times 0s:{n * ts_s:.6g}s)"

    def index(s: str, default: int) -> int:
        if s == "":
            return default
        if s.endswith("s"):
            return int(np.ceil(float(s[:-1]) / ts_s - 1e-9))
        return int(s)

    start, stop = index(m.group(1), 0), index(m.group(2), n)
    if start > n or stop > n:
        raise RecordError(option, f"{text} is out of range: {span}")
    if start >= stop:
        raise RecordError(option, f"{text} is empty (samples {start}:{stop}); {span}")
    return start, stop
