"""What every stage shares: the cache lookup, the draft, publishing, progress and the result record.

A stage is a :class:`Stage` (its name and the module whose import closure is its code version) and,
for each run, its parameters, its input version ids and a ``compute`` function that returns
:class:`Artefacts` — tables, JSON documents, files, streamed recordings and the manifest — without
touching the store. :func:`execute` does the rest, once for every stage:

1. the code version (:func:`workbench.pipelines.stages.provenance.code_version`) and the cache
   lookup: an unchanged stage is a hit and ``compute`` never runs (nor do its imports);
2. ``compute()``;
3. one draft in the store with every artefact, the manifest (plus wall time and environment), and
   the outcome (``complete``, or ``aborted``/``incomplete`` with the reason: the data is kept);
4. publishing (one catalog transaction; a failure discards the draft and nothing is visible).

Stages never import the CLI: progress bars are handed in as a ``progress_factory(description)``
context manager yielding a ``callback(done, total)`` or ``None`` (:func:`no_progress`). A stage made
of several steps reports them through :func:`steps`: one progress line per named step.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

ProgressFn = Callable[[int, int], None]


class ProgressFactory(Protocol):
    """``with factory("acquire 30 kN/m") as callback: callback(done, total)`` (callback may be None)."""

    def __call__(self, description: str, /) -> contextlib.AbstractContextManager[ProgressFn | None]: ...


@contextlib.contextmanager
def no_progress(_description: str) -> Iterator[None]:
    """The ``progress_factory`` to use when none is given: no bar, the runners get ``None``."""
    yield None


StepFn = Callable[[str, float], None]


class _Steps:
    """``step(name, fraction)``: a new progress line (``"<prefix>: <name>"``) when ``name`` changes,
    the line's bar at ``fraction`` (0 to 1) otherwise; the previous line is completed first."""

    def __init__(self, factory: ProgressFactory | None, prefix: str):
        self._factory: ProgressFactory = factory or no_progress
        self._prefix = prefix
        self._name: str | None = None
        self._cm: contextlib.AbstractContextManager[ProgressFn | None] | None = None
        self._cb: ProgressFn | None = None
        self.names: list[str] = []

    def __call__(self, name: str, fraction: float = 0.0) -> None:
        if name != self._name:
            self.close()
            self._name = name
            self.names.append(name)
            log.debug("%s: %s", self._prefix, name)
            self._cm = self._factory(f"{self._prefix}: {name}")
            self._cb = self._cm.__enter__()
        if self._cb is not None:
            self._cb(min(max(round(100 * fraction), 0), 100), 100)

    def close(self, failed: bool = False) -> None:
        """End the current line (completed unless ``failed``)."""
        if self._cm is None:
            return
        if self._cb is not None and not failed:
            self._cb(100, 100)
        cm, self._cm, self._cb, self._name = self._cm, None, None, None
        cm.__exit__(None, None, None)


@contextlib.contextmanager
def steps(progress_factory: ProgressFactory | None, prefix: str) -> Iterator[StepFn]:
    """``with steps(factory, "design") as step: step("templates"); ...; step("loop shaping", 0.4)``.

    Every step gets its own progress line from ``progress_factory`` (none when it is ``None``);
    a library that reports ``progress(step, fraction)`` can be handed ``step`` (or a wrapper) directly.
    """
    tracker = _Steps(progress_factory, prefix)
    try:
        yield tracker
    except BaseException:
        tracker.close(failed=True)
        raise
    tracker.close()


@dataclass(frozen=True)
class StageResult:
    """What a stage run produced: the version id, whether it was a cache hit, and its status."""

    stage: str
    id: str
    cached: bool
    status: str = "complete"
    reason: str = ""
    label: str = ""


@dataclass(frozen=True)
class Stage:
    """A pipeline stage: the name its versions carry and the module that computes it.

    The code version is the digest of ``module``'s import closure, so it must be the module that
    holds (or imports, possibly inside functions) everything the stage's results depend on.
    """

    name: str
    module: str

    def code_version(self) -> str:
        from workbench.pipelines.stages.provenance import code_version

        return code_version(self.module)


@dataclass
class Artefacts:
    """What one run of a stage produced, before it is written: the store writes it in one draft."""

    tables: dict[str, tuple[Any, dict[str, str]]] = field(default_factory=dict)
    json: dict[str, Any] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    #: Artefacts streamed into the draft (recordings): ``write(draft)`` is called first.
    writers: list[Callable[[Any], None]] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    status: str = "complete"
    reason: str = ""
    label: str = ""

    def table(self, name: str, df: Any, units: Mapping[str, str] | None = None) -> None:
        """A pandas DataFrame stored as ``name.parquet`` with units in its schema metadata."""
        self.tables[name] = (df, dict(units or {}))

    def figure(self, name: str, data: bytes, caption: str) -> None:
        """A figure with the caption the report shows under it: ``name.png`` (PNG bytes) or
        ``name.svg`` (an SVG document, :func:`workbench.pipelines.figures.png.figure_svg`: the
        report embeds it inline, zoomable; for long traces)."""
        self.files[name] = data
        self.manifest.setdefault("figures", {})[name] = caption


def available_memory_bytes() -> int:
    """Memory the machine can give now (``MemAvailable``; total physical memory where unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import os

    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def require_memory(what: str, need_bytes: float, *, fraction: float = 0.5) -> None:
    """Refuse (before allocating anything) work whose estimated memory exceeds ``fraction`` of
    what is available, with the estimate in the message."""
    from workbench.pipelines.errors import PipelineError

    have = available_memory_bytes()
    if need_bytes > fraction * have:
        raise PipelineError(f"{what} would need about {need_bytes / 2**30:.1f} GiB of memory; "
                            f"{have / 2**30:.1f} GiB are available (limit {100 * fraction:.0f} %): "
                            "make it smaller")


def execute(store: Store, stage: Stage, params: Mapping[str, Any], inputs: Sequence[str],
            compute: Callable[[], Artefacts], *, force: bool = False, cacheable: bool = True,
            label: str = "") -> StageResult:
    """Find ``stage`` with ``params`` and ``inputs`` in the cache, or compute and publish it.

    ``force`` recomputes (and a publish of the same key repairs missing or damaged objects);
    ``cacheable=False`` never looks the key up (an experiment on a real rig: the world may have
    changed). Errors raised by ``compute`` propagate and leave nothing in the store.
    """
    cv = stage.code_version()
    if cacheable and not force:
        hit = store.find_cached(stage.name, params, list(inputs), cv)
        if hit:
            log.info("%s %s: cache hit %s", stage.name, label, hit)
            return StageResult(stage.name, hit, True, label=label)
    t0 = time.perf_counter()
    art = compute()
    with store.draft(stage.name, params, list(inputs), cv) as d:
        for write in art.writers:
            write(d)
        for name, (df, units) in art.tables.items():
            d.write_table(name, df, units=units)
        for name, obj in art.json.items():
            d.write_json(name, obj)
        for name, data in art.files.items():
            d.write_bytes(name, data)
        d.manifest.update(art.manifest)
        d.manifest.setdefault("wall_time_s", time.perf_counter() - t0)
        if "environment" not in d.manifest:
            from workbench.pipelines.stages.provenance import environment

            d.manifest["environment"] = environment()
        if art.status != "complete":
            d.status = art.status
        if art.reason:
            d.reason = art.reason
    log.info("%s %s: %s %s", stage.name, art.label or label, d.id, art.status)
    return StageResult(stage.name, d.id, False, art.status, art.reason, art.label or label)
