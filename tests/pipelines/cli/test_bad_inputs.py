"""Every bad input is one line on stderr and a non-zero exit, never a traceback; a campaign is
checked before anything runs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli.app import app

runner = CliRunner()


def _run(tmp_path: Path, *args: str):
    return runner.invoke(app, ["--store", str(tmp_path / "store"), *args])


def _one_line_error(result, *needles: str) -> str:
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert lines and lines[0].startswith("error:"), result.output
    text = " ".join(lines)
    for needle in needles:
        assert needle in text, (needle, text)
    return text


# -- identify --import -----------------------------------------------------------------------------

def test_a_mat_file_that_is_text(tmp_path):
    bad = tmp_path / "record.mat"
    bad.write_text("time,u,y\n0,1,2\n")
    _one_line_error(_run(tmp_path, "identify", "--import", str(bad), "--ts-s", "0.1", "--input-col", "u",
                         "--output-col", "y"), "cannot read as a MATLAB file")


def test_an_empty_mat_file(tmp_path):
    bad = tmp_path / "record.mat"
    bad.write_bytes(b"")
    _one_line_error(_run(tmp_path, "identify", "--import", str(bad), "--ts-s", "0.1", "--input-col", "u",
                         "--output-col", "y"), "empty")


def test_duplicate_column_names(tmp_path):
    bad = tmp_path / "record.csv"
    bad.write_text("u,y,y\n" + "".join(f"{i % 2},{i},{i}\n" for i in range(50)))
    _one_line_error(_run(tmp_path, "identify", "--import", str(bad), "--ts-s", "0.1", "--input-col", "u",
                         "--output-col", "y"), "repeats column name", "'y'")


def test_the_same_column_for_input_and_output(tmp_path):
    bad = tmp_path / "record.csv"
    bad.write_text("u,y\n" + "".join(f"{i % 2},{i}\n" for i in range(50)))
    _one_line_error(_run(tmp_path, "identify", "--import", str(bad), "--ts-s", "0.1", "--input-col", "y",
                         "--output-col", "y"), "same column")
    _one_line_error(_run(tmp_path, "identify", "--import", str(bad), "--ts-s", "0.1", "--input-col", "1",
                         "--output-col", "y"), "same column")


def test_a_byte_order_mark_in_a_csv_header_is_stripped(tmp_path):
    from workbench.pipelines.io.records import read_record

    path = tmp_path / "excel.csv"
    path.write_bytes("\ufeffu,y\n".encode() + "".join(f"{i % 2},{2 * i}\n" for i in range(20)).encode())
    rec = read_record(path, input_col="u", output_col="y", ts_s=0.1)
    assert rec.input_col == "u" and rec.y[3] == 6.0


# -- campaigns -------------------------------------------------------------------------------------

def test_a_campaign_that_is_not_utf8(tmp_path):
    bad = tmp_path / "campaign.toml"
    bad.write_bytes(b'name = "caf\xe9"\n')
    _one_line_error(_run(tmp_path, "run", str(bad)), "not UTF-8")
    assert not (tmp_path / "store").exists() or not any((tmp_path / "store").rglob("*.mcap"))


@pytest.mark.parametrize(("toml", "needle"), [
    ('[validate]\nscenarios = "ladders-typo"\n', "ladders-typo"),
    ('[validate]\nbaselines = ["pid99"]\n', "pid99"),
    ('[design]\nspec = "no-such-spec.toml"\n', "no-such-spec.toml"),
    ('[design]\nstructure = "pid_laed"\n', "pid_laed"),
    ('[acquire]\nrig = "tcp://127.0.0.1"\n', "tcp://HOST:PORT"),
    ('[acquire]\nrig = "replay:missing.mcap"\n', "missing.mcap"),
    ('[acquire]\nrig_params = "missing-rig.toml"\n', "missing-rig.toml"),
])
def test_a_typo_in_a_campaign_fails_before_anything_runs(tmp_path, toml, needle):
    path = tmp_path / "campaign.toml"
    path.write_text('name = "typo"\n' + toml)
    result = _run(tmp_path, "run", str(path))
    _one_line_error(result, needle)
    # nothing was acquired: the store holds no version at all
    if (tmp_path / "store" / "catalog.sqlite").exists():
        assert Store(tmp_path / "store").catalog().empty


def test_a_prbs_in_range_per_field_that_needs_gigabytes(tmp_path):
    path = tmp_path / "campaign.toml"
    path.write_text('name = "huge"\n[acquire.prbs]\nn_bits = 16\nbit_period_s = 10.0\nn_periods = 20\n')
    text = _one_line_error(_run(tmp_path, "run", str(path)), "GiB", "PRBS of")
    assert "samples" in text


# -- design check and validate ---------------------------------------------------------------------

def test_design_check_refuses_a_grid_that_needs_more_memory_than_the_machine_has(tmp_path):
    _one_line_error(_run(tmp_path, "design", "check", "--n-omega", "100000000"), "GiB", "frequencies")


def test_validate_given_an_identify_version(tmp_path):
    store = Store(tmp_path / "store")
    with store.draft("identify", {"structure": "P2"}, []) as d:
        d.write_json("family", {"envelope": {}})
    _one_line_error(_run(tmp_path, "validate", d.id), "validate takes a design version")


# -- native output never reaches stdout ------------------------------------------------------------

def test_native_writes_to_stdout_land_on_stderr(tmp_path):
    code = (
        "import os, sys\n"
        "from workbench.pipelines.cli.app import _results_only_on_stdout\n"
        "_results_only_on_stdout()\n"
        "os.write(1, b'** On entry to DGESDD parameter 5 had an illegal value\\n')\n"
        "print('result-id')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert out.returncode == 0, out.stderr
    assert out.stdout == "result-id\n"
    assert "DGESDD" in out.stderr


def test_rig_serve_refuses_a_port_out_of_range(tmp_path):
    res = _run(tmp_path, "rig", "serve", "--port", "99999")
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "--port" in res.output and "65535" in res.output
