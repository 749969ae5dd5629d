"""Replay a recording through the :class:`~workbench.rig.base.Rig` protocol.

:class:`ReplayRig` returns the recorded samples in order: ``start`` gives row 0, each ``step``
the next row. It does not simulate anything, so it answers exactly one experiment — the one
recorded:

* ``start(preload_n)`` checks that ``preload_n`` matches the recorded first force within
  ``preload_tol_n`` (the recorded force is a noisy measurement of the preload), else
  ``RigError(reason="preload_mismatch")``.
* With ``strict=True`` (default) each commanded duty must equal the recorded one within
  ``duty_tol`` (after saturation to [-1, 1], since a rig records the duty it applied), else
  ``RigError(reason="duty_mismatch")``: re-running an open-loop experiment through the same
  code path proves that the code still commands what was recorded. With ``strict=False`` the
  command is ignored (plain playback, e.g. to feed a recorded run to a dashboard).
* Past the last row: ``RigError(reason="end_of_recording")``.

``ts_s`` is the recording's uniform sample period (``RigParamError`` if ``t_s`` is not uniform in
the rows that are consecutive in ``k``); ``rig_id`` is ``replay-`` + a digest of the data unless
one is given.

**Metadata check.** A replay answers only the experiment that was recorded, so a caller that
knows what it asks for passes ``expect`` (and the recording's ``metadata``): the keys of
:data:`CHECKED_METADATA` — stiffness, sample period, PRBS plan, rig parameters — are compared
(:func:`metadata_mismatches`); any difference, or metadata that was not recorded, is refused with
``RigError(reason="replay_mismatch")`` naming each one, unless ``accept_mismatch=True``: then the
rig is usable and :attr:`ReplayRig.mismatches` lists them (for the caller's manifest).
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from workbench.rig.base import Recording, RigError, RigParamError, Sample

logger = logging.getLogger(__name__)

#: What a replay's metadata must agree on with the experiment asked for.
CHECKED_METADATA = ("stiffness_n_per_m", "ts_s", "prbs", "rig_params")


def _differences(name: str, recorded: Any, expected: Any, out: list[str], rel_tol: float) -> None:
    if isinstance(expected, Mapping):
        if not isinstance(recorded, Mapping):
            out.append(f"{name}: recorded {recorded!r}, expected {dict(expected)!r}")
            return
        for key in sorted(set(recorded) | set(expected), key=str):
            if key not in recorded:
                out.append(f"{name}.{key}: not recorded, expected {expected[key]!r}")
            elif key not in expected:
                out.append(f"{name}.{key}: recorded {recorded[key]!r}, not asked for")
            else:
                _differences(f"{name}.{key}", recorded[key], expected[key], out, rel_tol)
        return
    numbers = (int, float, np.integer, np.floating)
    if (isinstance(recorded, numbers) and isinstance(expected, numbers)
            and not isinstance(recorded, bool) and not isinstance(expected, bool)):
        if not math.isclose(float(recorded), float(expected), rel_tol=rel_tol, abs_tol=0.0):
            out.append(f"{name}: recorded {recorded!r}, expected {expected!r}")
    elif recorded != expected:
        out.append(f"{name}: recorded {recorded!r}, expected {expected!r}")


def metadata_mismatches(recorded: Mapping[str, Any] | None, expected: Mapping[str, Any], *,
                        rel_tol: float = 1e-9) -> list[str]:
    """One line per difference between a recording's metadata and the experiment asked for.

    Only the keys of ``expected`` are compared (normally :data:`CHECKED_METADATA`); nested
    mappings (PRBS plan, rig parameters) are compared field by field, numbers within ``rel_tol``.
    ``recorded`` None (nothing recorded) is one mismatch per expected key.
    """
    out: list[str] = []
    for key in expected:
        if recorded is None or key not in recorded:
            out.append(f"{key}: not recorded, expected {expected[key]!r}")
        else:
            _differences(key, recorded[key], expected[key], out, rel_tol)
    return out


class ReplayRig:
    """Play ``recording`` back (see the module doc).

    Parameters
    ----------
    recording : Recording or mapping of column arrays
        Needs every :class:`Sample` field (``k`` may be omitted: 0..n-1) and at least one row.
    strict : bool
        Check each commanded duty against the recorded one.
    duty_tol : float
        Tolerance of that check (duty fraction).
    preload_tol_n : float
        Tolerance of the preload check, N.
    rig_id : str, optional
        Identifier to report (e.g. the source rig's id); default a digest of the data.
    equilibrium_duty : float, optional
        Reported as ``equilibrium_duty`` for a bumpless closed loop; default the recorded duty of
        row 0 (by :class:`~workbench.rig.base.Sample`'s convention, the duty that held the rig at
        rest at the start).
    metadata : mapping, optional
        What the recording says about its experiment (keys of :data:`CHECKED_METADATA`).
    expect : mapping, optional
        What the caller's experiment is; checked against ``metadata`` (module doc).
    accept_mismatch : bool
        Use the replay despite mismatches (listed in :attr:`mismatches`).

    Attributes
    ----------
    mismatches : tuple of str
        The accepted metadata mismatches (empty when everything matched or nothing was checked).
    """

    def __init__(self, recording: Recording | Mapping[str, np.ndarray], *, strict: bool = True,
                 duty_tol: float = 1e-9, preload_tol_n: float = 25.0, rig_id: str | None = None,
                 equilibrium_duty: float | None = None, metadata: Mapping[str, Any] | None = None,
                 expect: Mapping[str, Any] | None = None, accept_mismatch: bool = False) -> None:
        columns = recording.columns if isinstance(recording, Recording) else dict(recording)
        names = Sample.field_names()
        n = len(next(iter(columns.values()))) if columns else 0
        if n == 0:
            raise RigParamError("recording", "empty", "at least one row")
        cols: dict[str, np.ndarray] = {}
        for name in names:
            if name == "k" and name not in columns:
                cols["k"] = np.arange(n, dtype=np.int64)
                continue
            if name not in columns:
                raise RigParamError("recording", f"no column {name!r}", f"all of {list(names)}")
            arr = np.asarray(columns[name])
            if arr.shape != (n,):
                raise RigParamError(name, f"shape {arr.shape}", f"shape ({n},)")
            cols[name] = arr.astype(np.int64) if name == "k" else arr.astype(float)
        k = cols["k"]
        t = cols["t_s"]
        consecutive = np.diff(k) == 1
        if n >= 2 and np.any(consecutive):
            dts = np.diff(t)[consecutive]
            ts = float(np.median(dts))
            if not (ts > 0 and np.allclose(dts, ts, rtol=1e-6, atol=1e-12)):
                raise RigParamError("t_s", "non-uniform", "a uniform sample period")
        elif n >= 2:
            ts = float((t[-1] - t[0]) / (k[-1] - k[0]))
        else:
            raise RigParamError("recording", "a single row", "at least two rows (to know Ts)")
        if not (math.isfinite(duty_tol) and duty_tol >= 0):
            raise RigParamError("duty_tol", duty_tol, "a finite tolerance >= 0")
        if not (math.isfinite(preload_tol_n) and preload_tol_n >= 0):
            raise RigParamError("preload_tol_n", preload_tol_n, "a finite tolerance >= 0", "N")
        self._cols = cols
        self._n = n
        self._ts_s = ts
        self.strict = strict
        self.duty_tol = float(duty_tol)
        self.preload_tol_n = float(preload_tol_n)
        if rig_id is None:
            h = hashlib.sha256()
            for name in names:
                h.update(np.ascontiguousarray(cols[name]).tobytes())
            rig_id = f"replay-{h.hexdigest()[:12]}"
        self._rig_id = rig_id
        if equilibrium_duty is None and math.isfinite(cols["duty"][0]):
            equilibrium_duty = float(cols["duty"][0])
        self._equilibrium_duty = equilibrium_duty
        self._i = -1
        self._closed = False
        self.metadata = dict(metadata) if metadata is not None else None
        self.mismatches: tuple[str, ...] = ()
        if expect is not None:
            found = metadata_mismatches(metadata, expect)
            if found and not accept_mismatch:
                raise RigError("the replay does not record the experiment asked for: " + "; ".join(found)
                               + " (accept_mismatch to use it anyway)", reason="replay_mismatch")
            if found:
                logger.warning("replay used despite metadata mismatches: %s", "; ".join(found))
            self.mismatches = tuple(found)

    @property
    def ts_s(self) -> float:
        return self._ts_s

    @property
    def rig_id(self) -> str:
        return self._rig_id

    @property
    def equilibrium_duty(self) -> float:
        if self._equilibrium_duty is None:
            raise AttributeError("no equilibrium duty was given to the replay")
        return self._equilibrium_duty

    def __len__(self) -> int:
        """Number of steps available after ``start`` (rows - 1)."""
        return self._n - 1

    def start(self, preload_n: float) -> Sample:
        if self._closed:
            raise RigError("ReplayRig is closed", reason="closed")
        f0 = float(self._cols["force_n"][0])
        if not abs(preload_n - f0) <= self.preload_tol_n:
            raise RigError(f"preload {preload_n} N does not match the recording's first force {f0} N "
                           f"(tolerance {self.preload_tol_n} N)", reason="preload_mismatch")
        self._i = 0
        return self._row(0)

    def step(self, duty: float) -> Sample:
        if self._closed:
            raise RigError("ReplayRig is closed", reason="closed")
        if self._i < 0:
            raise RigError("ReplayRig.step called before start()", reason="not_started")
        if self._i + 1 >= self._n:
            raise RigError(f"the recording has only {self._n - 1} steps", reason="end_of_recording")
        i = self._i + 1
        if self.strict:
            recorded = float(self._cols["duty"][i])
            clipped = min(max(duty, -1.0), 1.0) if math.isfinite(duty) else duty
            if not (abs(duty - recorded) <= self.duty_tol or abs(clipped - recorded) <= self.duty_tol):
                raise RigError(f"commanded duty {duty!r} differs from the recorded {recorded!r} at sample "
                               f"{int(self._cols['k'][i])} (tolerance {self.duty_tol})", reason="duty_mismatch")
        self._i = i
        return self._row(i)

    def close(self) -> None:
        self._closed = True

    def _row(self, i: int) -> Sample:
        c = self._cols
        return Sample(k=int(c["k"][i]), **{n: float(c[n][i]) for n in Sample.field_names() if n != "k"})
