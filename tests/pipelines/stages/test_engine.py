"""The stage engine: the cache lookup, draft, publish and outcome written once for every stage."""

from __future__ import annotations

import pandas as pd
import pytest

from workbench.datasets import Store
from workbench.pipelines.stages.engine import Artefacts, Stage, execute

STAGE = Stage("design", "workbench.pipelines.stages.design")


def _artefacts(n_calls: list[int], status: str = "complete", reason: str = "") -> Artefacts:
    n_calls.append(1)
    art = Artefacts(status=status, reason=reason, label="lbl")
    art.table("t", pd.DataFrame({"x_m": [1.0, 2.0]}), units={"x_m": "m"})
    art.json["doc"] = {"a": 1}
    art.figure("fig.png", b"\x89PNG fake", "a caption")
    art.manifest["note"] = "hello"
    art.writers.append(lambda d: d.write_json("streamed", {"b": 2}))
    return art


def test_compute_runs_once_then_the_cache_answers(tmp_path):
    store = Store(tmp_path)
    calls: list[int] = []
    first = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls))
    again = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls))
    assert (first.cached, again.cached, again.id, len(calls)) == (False, True, first.id, 1)
    v = store.load(first.id)
    assert list(v.tables["t"]["x_m"]) == [1.0, 2.0]
    assert v.json["doc"] == {"a": 1} and v.json["streamed"] == {"b": 2}
    assert v.manifest["note"] == "hello" and v.manifest["figures"] == {"fig.png": "a caption"}
    assert v.manifest["wall_time_s"] >= 0 and "python" in v.manifest["environment"]
    assert v.info["code_version"] == STAGE.code_version()


def test_other_params_or_inputs_are_other_versions(tmp_path):
    store = Store(tmp_path)
    calls: list[int] = []
    a = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls))
    b = execute(store, STAGE, {"p": 2}, [], lambda: _artefacts(calls))
    c = execute(store, STAGE, {"p": 1}, [a.id], lambda: _artefacts(calls))
    assert len({a.id, b.id, c.id}) == 3 and len(calls) == 3


def test_force_and_not_cacheable_compute_again(tmp_path):
    store = Store(tmp_path)
    calls: list[int] = []
    execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls))
    forced = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls), force=True)
    live = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls), cacheable=False)
    assert len(calls) == 3 and not forced.cached and not live.cached


def test_an_error_in_compute_leaves_nothing_in_the_store(tmp_path):
    store = Store(tmp_path)

    def broken() -> Artefacts:
        raise ValueError("the fit diverged")

    with pytest.raises(ValueError, match="diverged"):
        execute(store, STAGE, {"p": 1}, [], broken)
    assert store.catalog().empty


def test_an_aborted_outcome_keeps_the_data_and_says_why(tmp_path):
    store = Store(tmp_path)
    res = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts([], status="aborted", reason="force_limit"))
    assert (res.status, res.reason, res.label) == ("aborted", "force_limit", "lbl")
    v = store.load(res.id)
    assert v.info["status"] == "aborted" and v.info["reason"] == "force_limit"
    assert list(v.tables["t"]["x_m"]) == [1.0, 2.0]
    # an aborted version is never a cache hit: the next run computes again
    calls: list[int] = []
    again = execute(store, STAGE, {"p": 1}, [], lambda: _artefacts(calls))
    assert not again.cached and again.id != res.id and calls == [1]


def _recording_factory(lines: list):
    """A ``progress_factory`` that records each line's description and the (done, total) it saw."""
    import contextlib

    @contextlib.contextmanager
    def factory(description):
        seen: list = []
        lines.append((description, seen))
        yield lambda done, total: seen.append((done, total))

    return factory


def test_steps_give_one_progress_line_per_named_step_each_completed():
    from workbench.pipelines.stages.engine import steps

    lines: list = []
    with steps(_recording_factory(lines), "design") as step:
        step("templates")
        step("loop shaping round 1: search", 0.25)
        step("loop shaping round 1: search", 0.75)
        step("figures")
    assert [d for d, _ in lines] == ["design: templates", "design: loop shaping round 1: search", "design: figures"]
    assert lines[1][1] == [(25, 100), (75, 100), (100, 100)]
    assert all(seen[-1] == (100, 100) for _, seen in lines)
    with steps(None, "design") as step:  # no factory: nothing to drive, nothing fails
        step("templates", 0.5)


def test_a_failing_step_is_left_incomplete():
    from workbench.pipelines.stages.engine import steps

    lines: list = []
    with pytest.raises(ZeroDivisionError), steps(_recording_factory(lines), "design") as step:
        step("bounds", 0.5)
        raise ZeroDivisionError
    assert lines == [("design: bounds", [(50, 100)])]
