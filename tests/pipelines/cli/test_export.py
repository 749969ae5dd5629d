"""``workbench export``: every format written from a design version, with clear refusals."""

import json

from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.design import controller_dict
from workbench.design.paper import paper_f, paper_g
from workbench.pipelines.cli.app import app
from workbench.pipelines.stages import STAGE_PREFIXES


def _invoke(root, *args):
    return CliRunner().invoke(app, ["--store", str(root / "store"), *args])


def _design(root):
    store = Store(root / "store", stage_prefixes=STAGE_PREFIXES)
    with store.draft("design", {"hand": True}, [], "0.1") as d:
        d.write_json("controller", controller_dict(paper_g(), paper_f(), 0.01))
    store.close()
    return d.id


def test_every_format_from_a_design_version(tmp_path):
    vid = _design(tmp_path)
    for fmt, name, written in (("json", "c.json", ["c.json"]), ("mat", "c.mat", ["c.mat"]),
                               ("c", "ctl.c", ["ctl.h", "ctl.c"]), ("st", "c.st", ["c.st"]),
                               ("python-control", "c.py", ["c.py"])):
        res = _invoke(tmp_path, "export", vid, "--format", fmt, "-o", str(tmp_path / "out" / name), "--json")
        assert res.exit_code == 0, res.output
        info = json.loads(res.stdout, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
        assert info["source"] == vid and [p.rsplit("/", 1)[1] for p in info["files"]] == written
        for w in written:
            assert (tmp_path / "out" / w).stat().st_size > 100
    assert '#include "ctl.h"' in (tmp_path / "out" / "ctl.c").read_text()
    exported = json.loads((tmp_path / "out" / "c.json").read_text())
    assert exported["G"]["continuous"]["num"] == [float(v) for v in paper_g().num[0][0]]
    assert exported["units"]["G"] == "duty per N" and exported["duty_limits"] == [-1.0, 1.0]


def test_refusals_are_one_line(tmp_path):
    vid = _design(tmp_path)
    target = tmp_path / "c.st"
    assert _invoke(tmp_path, "export", vid, "-f", "st", "-o", str(target)).exit_code == 0
    again = _invoke(tmp_path, "export", vid, "-f", "st", "-o", str(target))
    assert again.exit_code == 1 and "--force" in again.output and "Traceback" not in again.output
    assert _invoke(tmp_path, "export", vid, "-f", "st", "-o", str(target), "--force").exit_code == 0
    assert _invoke(tmp_path, "export", vid, "-f", "pdf").exit_code == 2
    store = Store(tmp_path / "store", stage_prefixes=STAGE_PREFIXES)
    with store.draft("acquire", {"seed": 1}, [], "0.1") as d:
        d.write_json("plan", {})
    store.close()
    wrong = _invoke(tmp_path, "export", d.id, "-o", str(tmp_path / "x.json"))
    assert wrong.exit_code == 1 and "design version" in wrong.output


def test_paper_controller_exports_without_a_store(tmp_path):
    res = _invoke(tmp_path, "export", "paper", "-f", "c", "-o", str(tmp_path / "paper.c"), "--duty-max", "0.8")
    assert res.exit_code == 0, res.output
    assert "DUTY_MAX = 0.80000000000000004" in (tmp_path / "paper.c").read_text()
