"""`design new` / `design check` with a family file, a toolbox-style spec and a hand-written
controller TOML (continuous, discrete, zeros/poles/gain); `validate` and `Store.controller` with
them; every refusal is one line on stderr and exit 1, naming the key."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest
from typer.testing import CliRunner

from workbench.datasets import Store, StoreError
from workbench.design import Spec, check
from workbench.pipelines.cli.app import app
from workbench.pipelines.io.families import load_family_file
from workbench.pipelines.stages import STAGE_PREFIXES

runner = CliRunner()

FAMILY = """\
name = "lag2"
plant = "k/((s + a)*(0.1*s + 1))"
nominal = { k = 20, a = 1 }
[params]
k = [20, 60]
a = [1, 2]
"""
SPEC = """\
omegas_rad_s = [0.1, 1, 10]
robust_stability_m = 1.5
sensitivity = { value = 0.5, omegas_rad_s = [0.1, 1] }
ts_s = 0.01
"""
G_NUM, G_DEN = [0.05, 0.5], [0.02, 1.0, 0.0]      # G = (0.05 s + 0.5) / (s (0.02 s + 1))


def _cli(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "WORKBENCH_STORE": str(tmp_path / "store")}
    return subprocess.run([sys.executable, "-m", "workbench.pipelines", *args], capture_output=True, text=True,
                          env=env, timeout=600)


def _files(tmp_path: Path, g_toml: str) -> tuple[Path, Path, Path]:
    fam, spec, g = tmp_path / "family.toml", tmp_path / "spec.toml", tmp_path / "g.toml"
    fam.write_text(FAMILY)
    spec.write_text(SPEC)
    g.write_text(g_toml)
    return fam, spec, g


def _rows(result: subprocess.CompletedProcess) -> dict[str, dict]:
    assert result.returncode in (0, 3), result.stderr
    return {r["spec"]: r for r in json.loads(result.stdout)["rows"]}


def test_design_check_with_a_family_toml_and_a_controller_toml(tmp_path):
    fam, spec, g = _files(tmp_path, f"[G]\nnum = {G_NUM}\nden = {G_DEN}\n")
    rows = _rows(_cli(tmp_path, "design", "check", "--family", str(fam), "--spec", str(spec),
                      "--controller", str(g), "--n-omega", "200", "--json"))
    # the same check in-process, from the library
    family, _ = load_family_file(str(fam))
    report = check(family, control.tf(G_NUM, G_DEN), None, Spec.from_toml(spec), n_omega=200)
    for r in report.rows:
        assert rows[r.spec]["passed"] == r.passed
        if np.isfinite(r.value):
            assert rows[r.spec]["value"] == pytest.approx(r.value, rel=1e-12)
    # the sensitivity row looks only where the bound applies (up to 1 rad/s)
    assert rows["sensitivity"]["omega_rad_s"] <= 1.0 + 1e-9


def test_a_discrete_controller_is_checked_through_its_inverse_tustin(tmp_path):
    ts = 0.01
    gd = control.sample_system(control.tf(G_NUM, G_DEN), ts, method="tustin")
    num_z, den_z = (np.asarray(c[0][0], dtype=float) for c in (gd.num, gd.den))
    zpk = control.tf(G_NUM, G_DEN)
    zeros, poles = np.roots(G_NUM), np.roots(G_DEN)
    gain = G_NUM[0] / G_DEN[0]
    results = {}
    for name, text in (
        ("tf", f"[G]\nnum = {G_NUM}\nden = {G_DEN}\n"),
        ("discrete", f"[G]\nnum = {num_z.tolist()}\nden = {den_z.tolist()}\nts_s = {ts}\n"),
        ("zpk", f"[G]\nzeros = {zeros.real.tolist()}\npoles = {poles.real.tolist()}\ngain = {gain}\n"),
    ):
        fam, spec, g = _files(tmp_path, text)
        results[name] = _rows(_cli(tmp_path, "design", "check", "--family", str(fam), "--spec", str(spec),
                                   "--controller", str(g), "--n-omega", "120", "--json"))
    del zpk
    for other in ("discrete", "zpk"):
        for spec_name, row in results["tf"].items():
            assert results[other][spec_name]["passed"] == row["passed"]
            assert results[other][spec_name]["value"] == pytest.approx(row["value"], rel=1e-7, abs=1e-9), \
                (other, spec_name)


def _one_line_error(result, *needles: str) -> str:
    assert result.exit_code == 1, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


_PARAMS = "[params]\nk = [1, 2]\na = [1, 2]\n"


@pytest.mark.parametrize("family, needles", [
    ('plant = "k/(s + a) + __import__(\'os\').getcwd()"\n' + _PARAMS, ("plant", "Call")),
    ('plant = "k/(s + b)"\n' + _PARAMS, ("plant", "unknown name 'b'")),
    ('plant = "k/(s + a"\n' + _PARAMS, ("plant", "valid expression")),
    ('plant = "k/(s - a)"\n' + _PARAMS, ("unstable plant",)),
    ('plant = "k*s^2/(s + a)"\n' + _PARAMS, ("improper plant",)),
    ('plant = "k/(s + a)"\ncolour = 1\n' + _PARAMS, ("colour", "one of the keys")),
    ('plant = "k/(s + a)"\n[params]\nk = [3, 1]\na = [1, 2]\n', ("params.k",)),
    ('plant = "k/(s + a)"\ndelay_s = "-k"\n' + _PARAMS, ("delay",)),
    ('plant = "k/(s + a)"\n[params\n', ("not valid TOML",)),
    ('[params]\nk = [1, 2]\n', ("plant", "required")),
])
@pytest.mark.parametrize("command", ["check", "new"])
def test_bad_family_files_are_one_line(tmp_path, family, needles, command):
    fam, spec, g = _files(tmp_path, f"[G]\nnum = {G_NUM}\nden = {G_DEN}\n")
    fam.write_text(family)
    args = (["design", "check", "--family", str(fam), "--controller", str(g)] if command == "check"
            else ["design", "new", str(fam)])
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), *args, "--spec", str(spec)]),
                    *needles)


@pytest.mark.parametrize("controller, needles", [
    ("[G]\nnums = [1.0]\nden = [1.0, 1.0]\n", ("G.nums", "one of the keys")),
    ("[F]\nnum = [1.0]\nden = [1.0]\n", ("G is missing",)),
    ("[G]\nnum = [1.0, 0.0, 0.0]\nden = [1.0, 1.0]\n", ("deg num 2 > deg den 1",)),
    ("[G]\nnum = [1.0]\n", ("G.den is missing",)),
    ("[G]\nnum = [1.0]\nden = [1.0, 1.0]\nzeros = [1.0]\n", ("num and den, or zeros",)),
    ("[G]\nzeros = [-1.0]\npoles = [0.0]\n", ("G.gain",)),
    ("[G]\nzeros = ['a']\npoles = [0.0]\ngain = 1\n", ("G.zeros",)),
    ("[G]\nnum = [1.0]\nden = [1.0, 1.0]\nts_s = 0.01\n[F]\nnum = [1.0]\nden = [1.0]\n", ("different ts_s",)),
    ("[G]\nnum = [1.0]\nden = [1.0, 1.0]\nts_s = -1\n", ("G.ts_s",)),
    ("[G]\nnum = [1.0]\nden = [1.0, 1.0]\nts_s = 0.01\n", ("z = -1",)),
    ("[G]\nnum = [1.0]\nden = [1.0, 1.0]\n[H]\nnum = [1.0]\n", ("H is not allowed",)),
    ("[G\n", ("not valid TOML",)),
])
def test_bad_controller_files_are_one_line(tmp_path, controller, needles):
    fam, spec, g = _files(tmp_path, controller)
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), "design", "check", "--family", str(fam),
                                        "--spec", str(spec), "--controller", str(g)]), *needles)


@pytest.mark.parametrize("spec, needles", [
    ("omegas_rad_s = [1.0]\nsensitivity = { value = 0.5 }\n", ("sensitivity",)),
    ("omegas_rad_s = [1.0]\nsensitivity = 0.5\n", ("sensitivity", "omegas_rad_s")),
    ("omegas_rad_s = [1.0]\nsensitivity = { points = [[1, 2]] }\n", ("sensitivity.points",)),
    ("omegas_rad_s = [1.0]\nsensitivity = { num = [1], den = [1], omegas_rad_s = [0] }\n",
     ("sensitivity.omegas_rad_s",)),
    ("sensitivity = 2.0\n", ("omegas_rad_s", "required")),
])
def test_bad_toolbox_specs_are_one_line(tmp_path, spec, needles):
    fam, spec_path, g = _files(tmp_path, f"[G]\nnum = {G_NUM}\nden = {G_DEN}\n")
    spec_path.write_text(spec)
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), "design", "check", "--family", str(fam),
                                        "--spec", str(spec_path), "--controller", str(g)]), *needles)


def test_a_missing_family_file_is_one_line(tmp_path):
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), "design", "new",
                                        str(tmp_path / "nope.toml")]), "no such file")


def test_an_frf_csv_family_is_checked(tmp_path):
    w = np.geomspace(0.01, 100.0, 80)
    lines = ["omega_rad_s,mag_lo,phase_deg_lo,re_hi,im_hi"]
    for om in w:
        p_lo = 20 / ((1j * om + 1) * (0.1j * om + 1))
        p_hi = 60 / ((1j * om + 2) * (0.1j * om + 1))
        vals = (om, abs(p_lo), np.degrees(np.angle(p_lo)), p_hi.real, p_hi.imag)
        lines.append(",".join(repr(float(v)) for v in vals))
    csv_path = tmp_path / "measured.csv"
    csv_path.write_text("# two measured responses\n" + "\n".join(lines) + "\n")
    _, spec, g = _files(tmp_path, f"[G]\nnum = {G_NUM}\nden = {G_DEN}\n")
    rows = _rows(_cli(tmp_path, "design", "check", "--family", str(csv_path), "--spec", str(spec),
                      "--controller", str(g), "--n-omega", "100", "--json"))
    assert rows["closed_loop_stability"]["checked"] is False     # measured responses: no poles
    assert np.isfinite(rows["robust_stability"]["value"])
    bad = tmp_path / "bad.csv"
    bad.write_text("omega_rad_s,gain_x\n1,2\n3,4\n5,6\n")
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), "design", "check", "--family", str(bad),
                                        "--spec", str(spec), "--controller", str(g)]), "gain_x")


def test_validate_runs_a_controller_toml_and_store_controller_reads_a_design(tmp_path):
    ts = 0.01
    # the paper's G and F (acting on N), discrete, as a user would write them from another tool
    from workbench.design.paper import paper_f, paper_g

    gd = control.sample_system(paper_g(), ts, method="tustin")
    fd = control.sample_system(paper_f(), ts, method="tustin")
    g = tmp_path / "paper_discrete.toml"
    g.write_text("".join(f"[{n}]\nnum = {list(map(float, d.num[0][0]))}\nden = {list(map(float, d.den[0][0]))}\n"
                         f"ts_s = {ts}\n" for n, d in (("G", gd), ("F", fd))))
    r = _cli(tmp_path, "validate", str(g), "--scenarios", "short", "--baselines", "", "--json")
    assert r.returncode == 0, r.stderr
    (res,) = json.loads(r.stdout)
    assert res["stage"] == "validate" and res["status"] == "complete"
    store = Store(tmp_path / "store", stage_prefixes=STAGE_PREFIXES)
    v = store.load(res["id"])
    assert v.manifest["controllers"] == ["qft"]
    assert set(v.tables["summary"]["controller"]) == {"qft"}
    # the same file again is a cache hit; a spec is taken only with a controller file
    r2 = _cli(tmp_path, "validate", str(g), "--scenarios", "short", "--baselines", "", "--json")
    assert json.loads(r2.stdout)[0]["id"] == res["id"] and json.loads(r2.stdout)[0]["cached"]
    with pytest.raises(StoreError, match="controller.json"):
        store.controller(res["id"])


def test_store_controller_returns_continuous_and_discrete_transfer_functions(tmp_path):
    from workbench.design import controller_dict
    from workbench.design.paper import paper_f, paper_g

    ts = 0.01
    store = Store(tmp_path / "store", stage_prefixes=STAGE_PREFIXES)
    with store.draft("design", {"by": "test"}, [], "0.1") as d:
        d.write_json("controller", controller_dict(paper_g(), paper_f(), ts))
    c = store.controller(d.id)
    assert c.id == d.id and c.ts_s == ts and c.units["G"] == "duty per N"
    w = np.array([0.1, 1.0, 10.0, 100.0])
    for tf, ref in ((c.G, paper_g()), (c.F, paper_f())):
        np.testing.assert_allclose(tf(1j * w), ref(1j * w), rtol=1e-12)
    for tf, ref in ((c.G_discrete, paper_g()), (c.F_discrete, paper_f())):
        assert tf.dt == ts
        ref_d = control.sample_system(ref, ts, method="tustin")
        z = np.exp(1j * w * ts)
        np.testing.assert_allclose(tf(z), ref_d(z), rtol=1e-9)
    with store.draft("design", {"by": "test", "no": "F"}, [], "0.1") as d2:
        d2.write_json("controller", controller_dict(paper_g(), None, ts))
    c2 = store.controller(d2.id)
    assert c2.F is None and c2.F_discrete is None


def test_an_frf_family_toml_names_its_csv_and_nominal_experiment(tmp_path):
    w = np.geomspace(0.1, 10.0, 5)
    rows = ["omega_rad_s,re_a,im_a,re_b,im_b"] + [
        ",".join(repr(float(v)) for v in (om, (1 / (1j * om + 1)).real, (1 / (1j * om + 1)).imag,
                                          (2 / (1j * om + 1)).real, (2 / (1j * om + 1)).imag)) for om in w]
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "r.csv").write_text("\n".join(rows) + "\n")
    toml = tmp_path / "measured.toml"
    toml.write_text('name = "m"\nfrf_csv = "data/r.csv"\nnominal_experiment = "b"\n')
    fam, info = load_family_file(str(toml))
    assert info["kind"] == "frf" and info["experiments"] == ["a", "b"]
    np.testing.assert_allclose(fam.nominal_response(w), 2 / (1j * w + 1), rtol=1e-12)
    key = info["family_sha256"]
    (tmp_path / "data" / "r.csv").write_text("\n".join(rows[:-1]) + "\n")   # the CSV is part of the key
    assert load_family_file(str(toml))[1]["family_sha256"] != key
    toml.write_text('frf_csv = "data/r.csv"\nplant = "k/s"\n')
    _one_line_error(runner.invoke(app, ["--store", str(tmp_path / "store"), "design", "new", str(toml)]),
                    "plant is not allowed with frf_csv")
