"""Exports of a controller: C99 compiled and run against QftController, Structured Text, .mat,
python-control."""

import re
import shutil
import subprocess
import sys

import control
import numpy as np
import pytest
from scipy.io import loadmat, savemat

from workbench.design import QftController, controller_dict, discretise_filter
from workbench.design import export as ex
from workbench.design.paper import paper_f, paper_g

TS = 0.01

DRIVER = r"""
#include <stdio.h>
#include "ctl.h"
int main(void) {
    ctl_t s;
    double r, y, u0;
    if (scanf("%lf %lf %lf", &r, &y, &u0) != 3) return 2;
    ctl_reset(&s, r, y, u0);
    while (scanf("%lf %lf", &r, &y) == 2) {
        double u = ctl_step(&s, r, y);
        printf("%.17g %d\n", u, s.saturated);
    }
    return 0;
}
"""


def _controller(anti_windup=True):
    return QftController(discretise_filter(paper_g(), TS), discretise_filter(paper_f(), TS),
                         duty_limits=(-0.6, 0.9), anti_windup=anti_windup)


def _inputs():
    """A set-point step then a PRBS-like switching set-point, against a measured force that lags it:
    the duty saturates on both limits and recovers (anti-windup at work)."""
    rng = np.random.default_rng(3)
    n = 1500
    r = np.r_[np.full(300, 2000.0), np.full(600, 6000.0), np.repeat(np.where(rng.random(20) < 0.5, 1500.0, 7000.0), 30)]
    y = np.full(n, 2000.0)
    for k in range(1, n):
        y[k] = y[k - 1] + 0.05 * (r[k - 1] - y[k - 1]) + rng.normal(0, 5.0)
    return r, y


@pytest.fixture(scope="module")
def cc():
    exe = shutil.which("cc") or shutil.which("gcc")
    assert exe, "a C compiler is needed (tests/system-deps.sh installs one)"
    return exe


@pytest.mark.parametrize("anti_windup", [True, False])
def test_c_export_compiled_reproduces_the_controller(tmp_path, cc, anti_windup):
    ctrl = _controller(anti_windup)
    for fname, text in ex.to_c(ctrl, "ctl").items():
        (tmp_path / fname).write_text(text)
    (tmp_path / "main.c").write_text(DRIVER)
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-o", "drv",
                    "main.c", "ctl.c"], cwd=tmp_path, check=True, capture_output=True, text=True)
    r, y = _inputs()
    u0 = 0.3
    feed = f"{r[0]:.17g} {y[0]:.17g} {u0:.17g}\n" + "".join(f"{a:.17g} {b:.17g}\n" for a, b in zip(r, y, strict=True))
    out = subprocess.run([str(tmp_path / "drv")], input=feed, capture_output=True, text=True, check=True).stdout
    got = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
    ctrl.reset(r[0], y[0], u0)
    want, sat = [], []
    for a, b in zip(r, y, strict=True):
        want.append(ctrl.step(a, b))
        sat.append(ctrl.saturated)
    want = np.array(want)
    assert got.shape == (len(r), 2)
    assert np.all(got[:, 1] == np.array(sat, dtype=float))
    assert 0 < np.mean(sat) < 0.9, "the test must drive the duty into and out of saturation"
    # 1e-9 relative to the duty's scale: v = (b.e - a.u) + c.(u - v) sums terms of a few hundred
    # that cancel to a duty below 1, so the order of the sums (BLAS dot in Python, a loop in C)
    # shows up as ~1e-13 x those terms; pointwise relative error is meaningless where v crosses 0
    np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-9 * np.max(np.abs(want)))


def test_c_export_refuses_a_bad_identifier():
    with pytest.raises(ValueError, match="C identifier"):
        ex.to_c(_controller(), "9bad-name")


def _st_arrays(text):
    return {m.group(1): np.array([float(v) for v in m.group(3).split(",")])
            for m in re.finditer(r"^\s+(\w+) : ARRAY\[0\.\.(\d+)\] OF LREAL := \[([^\]]*)\];", text, re.M)}


def test_structured_text_carries_the_exact_coefficients():
    ctrl = _controller()
    text = ex.to_structured_text(ctrl, "FB_Force")
    assert text.count("FUNCTION_BLOCK FB_Force") == 1 and "END_FUNCTION_BLOCK" in text
    arrays = _st_arrays(text)
    k = ctrl.coefficients()
    for st_name, key in (("B", "b"), ("A", "a"), ("C", "c"), ("FB", "fb"), ("FA", "fa")):
        assert arrays[st_name].tolist() == list(k[key]), st_name   # %.17g round-trips a double
    # the state arrays have the lengths the loops index
    assert f"E : ARRAY[0..{len(k['a']) - 1}] OF LREAL" in text
    assert f"R : ARRAY[0..{len(k['fb']) - 1}] OF LREAL" in text
    assert "N (force)" in text


def test_mat_export_reads_back_as_the_same_transfer_functions(tmp_path):
    ctrl = _controller()
    cj = controller_dict(paper_g(), paper_f(), TS)
    savemat(tmp_path / "c.mat", ex.to_mat_dict(cj, ctrl))
    m = loadmat(tmp_path / "c.mat", squeeze_me=True)
    w = np.geomspace(0.01, 300, 50)
    for key, tf in (("G", paper_g()), ("F", paper_f())):
        back = control.tf(m[f"{key}_num"], m[f"{key}_den"])
        np.testing.assert_allclose(control.frequency_response(back, w).complex.ravel(),
                                   control.frequency_response(tf, w).complex.ravel(), rtol=1e-12)
        zpk = control.zpk(m[f"{key}_zeros"], m[f"{key}_poles"], m[f"{key}_gain"])
        np.testing.assert_allclose(control.frequency_response(zpk, w).complex.ravel(),
                                   control.frequency_response(tf, w).complex.ravel(), rtol=1e-9)
        d = cj[key]["discrete"]
        assert m[f"{key}d_num"].tolist() == d["b"] and m[f"{key}d_den"].tolist() == d["a"]
    assert m["Ts"] == TS and m["duty_limits"].tolist() == [-0.6, 0.9]


def test_python_control_script_rebuilds_g_and_f(tmp_path):
    cj = controller_dict(paper_g(), paper_f(), TS)
    script = tmp_path / "ctl.py"
    script.write_text(ex.to_python_control(cj) + "\nimport json\nprint(json.dumps({k: [list(map(float, v.num[0][0])), "
                      "list(map(float, v.den[0][0])), v.dt] for k, v in (('G', G), ('Gd', Gd), ('F', F), ('Fd', Fd))}))\n")
    import json
    out = json.loads(subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True).stdout)
    assert out["G"][:2] == [cj["G"]["continuous"]["num"], cj["G"]["continuous"]["den"]] and out["G"][2] == 0
    assert out["Fd"][:2] == [cj["F"]["discrete"]["b"], cj["F"]["discrete"]["a"]] and out["Fd"][2] == TS
