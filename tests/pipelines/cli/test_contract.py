"""The CLI's contract: readable tables that do not wrap when piped, strict JSON, distinct exit codes."""

from __future__ import annotations

import json
import math

import pytest
from typer.testing import CliRunner

from workbench.pipelines.cli import output
from workbench.pipelines.cli.app import app
from workbench.pipelines.cli.output import ExitCode

runner = CliRunner()


@pytest.fixture(scope="module")
def check_runs(tmp_path_factory):
    store = tmp_path_factory.mktemp("store")
    table = runner.invoke(app, ["--store", str(store), "design", "check"])
    as_json = runner.invoke(app, ["--store", str(store), "design", "check", "--json"])
    return table, as_json


def test_design_check_prints_a_readable_table(check_runs):
    table, as_json = check_runs
    # the paper's own G/F fail their spec over their family: exit 3, and the table says where
    assert table.exit_code == ExitCode.SPEC_FAILED, table.output
    lines = table.stdout.splitlines()
    header = lines[0].split("\t")
    assert header == ["spec", "result", "worst", "limit", "margin", "unit", "where", "plant"]
    rows = {ln.split("\t")[0]: ln.split("\t") for ln in lines[1:] if "\t" in ln}
    report = json.loads(as_json.stdout)
    for row in report["rows"]:
        cells = rows[row["spec"]]
        assert len(cells) == len(header)
        assert cells[1] == ("pass" if row["passed"] else "FAIL" if row["checked"] else "not checked")
        if row["value"] is not None and math.isfinite(row["value"]):
            assert math.isclose(float(cells[2]), row["value"], rel_tol=1e-3, abs_tol=1e-9)
    assert lines[-1].startswith("FAILED: ") and "robust_stability" in lines[-1]


def test_json_is_strict(check_runs):
    _table, as_json = check_runs
    text = as_json.stdout
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert '"nan"' not in text.lower() and "Infinity" not in text


def test_plain_turns_every_non_finite_number_into_null():
    import numpy as np

    value = {"a": float("nan"), "b": [np.float64("inf"), 1.5, np.int64(3)], "c": np.array([1.0, np.nan])}
    assert output.plain(value) == {"a": None, "b": [None, 1.5, 3], "c": [1.0, None]}
    assert json.loads(output.dumps(value)) == {"a": None, "b": [None, 1.5, 3], "c": [1.0, None]}


def test_piped_tables_are_tab_separated_and_never_wrap(monkeypatch, capsys):
    long_id = "dsg-" + "0123456789ab" * 3
    monkeypatch.setattr(output, "is_terminal", lambda: False)
    output.emit_table(("id", "label"), [(long_id, "a label with\ta tab")], title="title")
    out, err = capsys.readouterr()
    assert out.splitlines() == ["id\tlabel", f"{long_id}\ta label with a tab"]
    assert err.strip() == "title"


def test_exit_codes_are_distinct():
    # an IntEnum silently makes a repeated value an alias: count the names, not the members
    assert len({int(c) for c in ExitCode}) == len(ExitCode.__members__)
    assert (ExitCode.USER_ERROR, ExitCode.USAGE, ExitCode.SPEC_FAILED, ExitCode.SAFETY_STOP,
            ExitCode.INTERNAL) == (1, 2, 3, 4, 70)


def test_a_usage_error_exits_2(tmp_path):
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "check", "--no-such-option"])
    assert res.exit_code == ExitCode.USAGE


def test_a_user_error_exits_1_with_one_line(tmp_path):
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "check", "--spec", "missing.toml"])
    assert res.exit_code == ExitCode.USER_ERROR
    assert res.output.startswith("error:") and "Traceback" not in res.output


def test_an_internal_error_exits_70_with_a_hint(tmp_path, monkeypatch):
    import workbench.pipelines.stages.design as stage

    def broken(*_a, **_k):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(stage, "check_command", broken)
    monkeypatch.delenv("WORKBENCH_RAISE", raising=False)
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "check"])
    assert res.exit_code == ExitCode.INTERNAL
    assert "internal error" in res.output and "please report" in res.output
    assert "Traceback" in res.output  # the bug keeps its traceback, on stderr


def test_the_help_lists_the_exit_codes():
    res = runner.invoke(app, ["--help"])
    assert res.exit_code == 0
    for code in ("0 ok", "1 user error", "2 usage", "3 a spec failed", "4 a safety stop", "70 an internal"):
        assert code in " ".join(res.output.split()), code


def _strict(text: str):
    """``json.loads`` that fails on NaN/Infinity (Python's default accepts them)."""
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))


def test_report_json_names_the_report_version_and_the_html(tmp_path, populate):
    _ids, _ident, design = populate(tmp_path)
    res = runner.invoke(app, ["--store", str(tmp_path), "report", design, "--json"])
    assert res.exit_code == 0, res.output
    out = _strict(res.stdout)
    assert out["stage"] == "report" and out["of"] == design and out["status"] == "complete"
    assert out["id"].startswith("report-") and out["path"].endswith(f"{design}.html")
    assert "<html" in open(out["path"], encoding="utf-8").read(2000).lower()
    again = _strict(runner.invoke(app, ["--store", str(tmp_path), "report", design, "--json"]).stdout)
    assert again["id"] == out["id"] and again["cached"] and not out["cached"]


def test_tag_json_names_the_tag_and_its_version(tmp_path, populate):
    ids, _ident, _design = populate(tmp_path)
    res = runner.invoke(app, ["--store", str(tmp_path), "tag", ids[1][:8], "baseline", "--json"])
    assert res.exit_code == 0, res.output
    assert _strict(res.stdout) == {"tag": "baseline", "version_id": ids[1]}


def test_every_command_that_produces_a_result_has_json():
    import typer.main

    group = typer.main.get_command(app)
    no_result = {"rig serve", "studio"}  # servers: they print their URL and run until stopped

    def walk(cmd, prefix=""):
        for name, sub in cmd.commands.items():
            full = f"{prefix}{name}"
            if hasattr(sub, "commands"):  # a group (typer may vendor click: match by interface)
                yield from walk(sub, full + " ")
            else:
                yield full, sub

    commands = dict(walk(group))
    assert {"report", "tag", "export-file", "export", "sweep", "design check", "design new", "ls"} <= set(commands)
    missing = [name for name, cmd in commands.items() if name not in no_result
               and not any("--json" in getattr(p, "opts", ()) for p in cmd.params)]
    assert missing == []
